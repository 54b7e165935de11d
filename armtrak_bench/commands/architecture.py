"""Generator of docs/ARCHITECTURE.md: every module of armtrak_bench/ with its role.

    python -m armtrak_bench.commands.architecture            # rewrite docs/ARCHITECTURE.md
    python -m armtrak_bench.commands.architecture --check    # exit 1 if the committed file is stale

The page is a hand-written preamble (layers, data flow, contracts: everything above
``GENERATED_MARKER``, kept as it is) followed by the generated module listing. Each module's role
is the first paragraph of its docstring; modules are grouped by the role table ``GROUPS`` below
(a subpackage is listed as a whole under the group of its name). A module that has no docstring,
or that no group claims, is an error, so a new module cannot land undocumented
(tests/unit/test_architecture.py runs the check).
"""

from __future__ import annotations

import argparse
import ast
import sys
from dataclasses import dataclass
from pathlib import Path

from armtrak_bench.paths import PROJECT_ROOT

PACKAGES = ("armtrak_bench",)
"""Top-level packages whose modules are listed."""

ARCHITECTURE_MD = Path("docs") / "ARCHITECTURE.md"
"""The generated page, relative to the project root."""

GENERATED_MARKER = "<!-- Generated below by `python -m armtrak_bench.commands.architecture`: edit the preamble above, not this part. -->"
"""Everything above this line is hand-written and kept; everything below is regenerated."""

GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("Contracts", "the types, errors, digests and base classes every other module builds on",
     ("armtrak_bench", "armtrak_bench.errors", "armtrak_bench.types", "armtrak_bench.estimator",
      "armtrak_bench.registry", "armtrak_bench.paths", "armtrak_bench.hashing", "armtrak_bench.datasets.base")),
    ("Arm model and geometry", "arm/: frames, the five-angle arm, the elbow grid, point clouds, posture priors",
     ("armtrak_bench.arm", "armtrak_bench.arm.*")),
    ("Pair-state HMM", "hmm/: the problem, its reference and compiled decoders, observations, the shared front end",
     ("armtrak_bench.hmm", "armtrak_bench.hmm.*")),
    ("Orientation", "orientation/: raw IMU -> watch orientation in the torso frame, the facing direction",
     ("armtrak_bench.orientation", "armtrak_bench.orientation.*")),
    ("Simulation", "simulation/: synthetic motion and IMU",
     ("armtrak_bench.simulation", "armtrak_bench.simulation.*")),
    ("Datasets", "datasets/: simulated and recorded data behind one reader interface, clocks, calibration, faults",
     ("armtrak_bench.datasets", "armtrak_bench.datasets.*")),
    ("Estimators", "estimators/: one module per estimator, registered by conf/estimator/NAME.yaml",
     ("armtrak_bench.estimators", "armtrak_bench.estimators.*")),
    ("Evaluation", "evaluation/: running cells, metrics and scores, the results store, leaderboards, tuning",
     ("armtrak_bench.evaluation", "armtrak_bench.evaluation.*")),
    ("Reporting and experiments", "reporting/: tables, figures and measurements built on evaluation",
     ("armtrak_bench.reporting", "armtrak_bench.reporting.*")),
    ("Commands", "commands/: the console scripts and every python -m entry point (parse, call, print)",
     ("armtrak_bench.commands", "armtrak_bench.commands.*")),
)
"""(group, what it holds, claimed names): a dotted module name claims that module; ``pkg.*``
claims every module under pkg that no exact name claims (armtrak_bench.datasets.base is a
contract, the other dataset modules are datasets)."""


@dataclass(frozen=True)
class ModuleInfo:
    name: str
    """Dotted module name (a package by its own name, not ``pkg.__init__``)."""
    path: str
    """Path relative to the project root, with forward slashes."""
    role: str
    """The first paragraph of the docstring, on one line ('' when there is none)."""
    command: str
    """How to run it ('python -m NAME'), or '' when it has no main()."""


def _role(doc: str | None) -> str:
    if not doc:
        return ""
    first = doc.strip().split("\n\n", 1)[0]
    return " ".join(line.strip() for line in first.splitlines())


def _has_main(tree: ast.Module) -> bool:
    return any(isinstance(node, ast.FunctionDef) and node.name == "main" for node in tree.body)


def scan(root: Path = PROJECT_ROOT, packages: tuple[str, ...] = PACKAGES) -> list[ModuleInfo]:
    """Every module (``*.py``) under the packages, sorted by dotted name."""
    found = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root)
            parts = list(rel.with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join(parts)
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(rel))
            command = f"python -m {name}" if _has_main(tree) else ""
            found.append(ModuleInfo(name, rel.as_posix(), _role(ast.get_docstring(tree)), command))
    return sorted(found, key=lambda m: m.name)


def group_of(name: str) -> str | None:
    """The group that claims a module: its exact name in ``GROUPS``, else the longest ``pkg.*``."""
    best, best_len = None, -1
    for group, _, names in GROUPS:
        for claimed in names:
            if claimed == name:
                return group
            if claimed.endswith(".*") and name.startswith(claimed[:-1]) and len(claimed) > best_len:
                best, best_len = group, len(claimed)
    return best


def problems(modules: list[ModuleInfo]) -> list[str]:
    """What keeps the listing from being complete (empty: every module has a role and a group)."""
    out = []
    for m in modules:
        if not m.role:
            out.append(f"{m.path}: no module docstring; its first paragraph is the module's role "
                       "in docs/ARCHITECTURE.md, so write one")
        if group_of(m.name) is None:
            out.append(f"{m.path}: no group of armtrak_bench.commands.architecture.GROUPS claims {m.name}; "
                       "add it to the group of its role")
    names = {m.name for m in modules}
    for _, _, claimed in GROUPS:
        for name in claimed:
            if not name.endswith(".*") and name not in names:
                out.append(f"armtrak_bench.commands.architecture.GROUPS names {name}, which is not a module; "
                           "drop it or fix the name")
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_listing(modules: list[ModuleInfo]) -> str:
    lines = ["## Modules by role", "",
             f"{len(modules)} modules. The role of each is the first paragraph of its docstring; a module "
             "with a `main()` runs as `python -m NAME` (the console scripts of pyproject.toml call "
             "some of them).", ""]
    for group, what, _ in GROUPS:
        members = [m for m in modules if group_of(m.name) == group]
        if not members:
            continue
        lines += [f"### {group}", "", f"{what[0].upper()}{what[1:]}.", "",
                  "| module | role | command |", "|---|---|---|"]
        for m in members:
            command = f"`{m.command}`" if m.command else ""
            lines.append(f"| `{m.path}` | {_cell(m.role)} | {command} |")
        lines.append("")
    return "\n".join(lines)


def preamble(text: str) -> str:
    """The hand-written part of an existing page: everything up to and including the marker."""
    head, marker, _ = text.partition(GENERATED_MARKER)
    if not marker:
        raise ValueError(f"{ARCHITECTURE_MD} has no generated-part marker; put this line after the "
                         f"hand-written preamble:\n{GENERATED_MARKER}")
    return head.rstrip("\n") + "\n\n" + GENERATED_MARKER + "\n\n"


def render(root: Path = PROJECT_ROOT) -> str:
    """The whole page as it should be: the committed preamble plus today's listing."""
    modules = scan(root)
    bad = problems(modules)
    if bad:
        raise ValueError("cannot list every module:\n" + "\n".join(bad))
    current = (root / ARCHITECTURE_MD).read_text(encoding="utf-8")
    return preamble(current) + render_listing(modules)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.architecture", description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/ARCHITECTURE.md is stale")
    args = parser.parse_args(argv)
    try:
        text = render()
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    target = PROJECT_ROOT / ARCHITECTURE_MD
    if args.check:
        if target.read_text(encoding="utf-8") != text:
            print(f"{ARCHITECTURE_MD} is stale: run python -m armtrak_bench.commands.architecture", file=sys.stderr)
            return 1
        return 0
    target.write_text(text, encoding="utf-8")
    print(f"wrote {ARCHITECTURE_MD}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
