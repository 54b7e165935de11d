"""The package layout by role (issue 16 item 3): result identity does not depend on where code
lives, configs written for the flat layout keep loading, and the import rules hold."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from armtrak_bench import registry
from armtrak_bench.estimator import Estimator
from armtrak_bench.evaluation.runner import knob_hash
from armtrak_bench.paths import CONF_DIR, PROJECT_ROOT

GROUPS = ("estimator", "dataset", "orientation")


def _targets(group: str) -> list[tuple[str, str]]:
    out = []
    for path in sorted((CONF_DIR / group).glob("*.yaml")):
        cfg = yaml.safe_load(path.read_text()) or {}
        if "_target_" in cfg:
            out.append((path.stem, cfg["_target_"]))
    return out


def _flat_layout(target: str) -> str | None:
    """The name the class had before the move (None if it did not move)."""
    module, _, attr = target.rpartition(".")
    for old, new in registry.MOVED_MODULES.items():
        if module == new or module.startswith(new + "."):
            return f"{old}{module[len(new):]}.{attr}"
    return None


def test_estimator_identity_ignores_the_module_path():
    """The same estimator class defined in another module gets the same knob hash."""
    from armtrak_bench.estimators.viterbi import Viterbi

    moved = dataclasses.dataclass(frozen=True)(type("Viterbi", (Viterbi,), {"__module__": "somewhere.else"}))
    assert moved.__module__ != Viterbi.__module__
    assert knob_hash(moved()) == knob_hash(Viterbi())
    assert knob_hash(Viterbi(grid_spacing_cm=6.0)) != knob_hash(Viterbi())


def test_estimator_names_are_distinct():
    """The identity uses the class's registered ``name``: two classes must not share one."""
    classes = {registry.resolve_target(t, name, "estimator") for name, t in _targets("estimator")}
    names = [cls.name for cls in classes]
    assert "estimator" not in names, "an estimator class does not set its own name"
    assert len(set(names)) == len(names), sorted(names)
    assert all(issubclass(cls, Estimator) for cls in classes)


@pytest.mark.parametrize("group", GROUPS)
def test_flat_layout_targets_resolve_to_the_same_classes(group):
    moved = 0
    for name, target in _targets(group):
        old = _flat_layout(target)
        if old is None:
            continue
        moved += 1
        assert registry.resolve_target(old, name, group) is registry.resolve_target(target, name, group)
    if group != "dataset":  # datasets did not move
        assert moved > 0


def test_old_estimator_target_builds_the_same_estimator():
    old = registry.instantiate({"_target_": "estimators.smoother.Smoother", "grid_spacing_cm": 6.0},
                               "test", "estimator")
    new = registry.instantiate({"_target_": "armtrak_bench.estimators.smoother.Smoother",
                                "grid_spacing_cm": 6.0}, "test", "estimator")
    assert old == new and knob_hash(old) == knob_hash(new)


def test_no_top_level_estimators_package():
    """Estimators are installed under the project's namespace, not as a top-level package that
    could clash with another distribution's ``estimators``."""
    # Sources, not the folder: a checkout updated across the move keeps an untracked
    # estimators/__pycache__ that git does not remove.
    assert not list((PROJECT_ROOT / "estimators").glob("*.py"))


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` on the package under ``root`` (it imports armtrak_bench from the working
    directory, so a copy under tmp_path is checked instead of the installed package)."""
    beside = Path(sys.executable).with_name("lint-imports")
    exe = str(beside) if beside.is_file() else shutil.which("lint-imports")
    if not exe:
        pytest.fail("lint-imports is not installed: pip install -c constraints.txt -e '.[test]'")
    return subprocess.run([exe, "--config", str(root / "pyproject.toml"), "--no-cache"], cwd=root,
                          capture_output=True, text=True, timeout=300)


def _contract_status(output: str) -> dict[str, str]:
    """{contract name: 'KEPT' | 'BROKEN'} from lint-imports' summary lines."""
    names = {c["name"] for c in _contracts()}
    status = {}
    for line in output.splitlines():
        head, _, word = line.strip().rpartition(" ")
        if head in names and word in ("KEPT", "BROKEN"):
            status[head] = word
    return status


def _contracts() -> list[dict]:
    import tomllib

    return tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def test_import_contracts_hold():
    """The layered architecture (pyproject.toml [tool.importlinter]) checked by import-linter."""
    run = _lint_imports(PROJECT_ROOT)
    assert run.returncode == 0, run.stdout + run.stderr
    status = _contract_status(run.stdout)
    assert len(status) == len(_contracts()) >= 5 and set(status.values()) == {"KEPT"}, run.stdout


# (file of the package, the import appended to it, the contract it must break)
VIOLATIONS = [
    ("estimators/averaging.py", "import armtrak_bench.evaluation.runner",
     "Estimators never import the runner, metrics, results, datasets or reporting"),
    ("estimators/viterbi.py", "import armtrak_bench.datasets.simulated",
     "Estimators never import the runner, metrics, results, datasets or reporting"),
    ("hmm/compiled.py", "import armtrak_bench.estimators.viterbi", "The compiled HMM kernels import no estimator"),
    ("types.py", "import armtrak_bench.orientation.sources", "The contract modules import nothing above the arm model"),
    ("datasets/sync.py", "import armtrak_bench.registry", "Layers: a subpackage imports only the layers below it"),
    ("orientation/facing.py", "import armtrak_bench.hmm.problem", "Layers: a subpackage imports only the layers below it"),
    ("arm/frames.py", "import armtrak_bench.types",
     "No import cycle between the subpackages and top-level modules of armtrak_bench"),
]


@pytest.mark.parametrize("module, line, contract", VIOLATIONS, ids=[v[0] for v in VIOLATIONS])
def test_each_import_rule_catches_a_violation(tmp_path, module, line, contract):
    """Every rule can fail: one forbidden import added to a copy of the package breaks it."""
    shutil.copytree(PROJECT_ROOT / "armtrak_bench", tmp_path / "armtrak_bench",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(PROJECT_ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "armtrak_bench" / module
    target.write_text(target.read_text() + f"\n{line}  # injected by the test\n")
    run = _lint_imports(tmp_path)
    assert run.returncode != 0, run.stdout
    assert _contract_status(run.stdout).get(contract) == "BROKEN", run.stdout


# ---------------------------------------------------------------------------------------------
# The commands together in one place (armtrak_bench/commands/)

COMMAND_RE = re.compile(r"""python -m\s+(armtrak_bench(?:\.\w+)+)|"-m",\s*"(armtrak_bench(?:\.\w+)+)\"""")


def _documented_commands() -> dict[str, list[str]]:
    """{module run with ``python -m``: [files that say so]} over the code, docs, configs, tests and
    stored tables (their headers hold the commands that made them)."""
    files = [PROJECT_ROOT / "README.md", *(PROJECT_ROOT / "docs").rglob("*.md"),
             *(PROJECT_ROOT / "conf").rglob("*.yaml"), *(PROJECT_ROOT / "results").glob("*/*.md"),
             *(PROJECT_ROOT / "armtrak_bench").rglob("*.py"), *(PROJECT_ROOT / "tests").rglob("*.py")]
    found: dict[str, list[str]] = {}
    for path in files:
        for m in COMMAND_RE.finditer(path.read_text(encoding="utf-8")):
            module = m.group(1) or m.group(2)
            if module.islower():  # not a placeholder such as armtrak_bench.commands.NAME
                found.setdefault(module, []).append(str(path.relative_to(PROJECT_ROOT)))
    return found


def test_every_documented_command_is_runnable_from_commands():
    import importlib.util

    found = _documented_commands()
    assert len(found) >= 10, sorted(found)
    for module, where in sorted(found.items()):
        assert module.startswith("armtrak_bench.commands."), f"{module} (in {sorted(set(where))}) is not a command module"
        spec = importlib.util.find_spec(module)
        assert spec is not None and spec.origin, f"{module} (in {sorted(set(where))}) does not exist"
        assert 'if __name__ == "__main__":' in Path(spec.origin).read_text(), f"{module} cannot be run with -m"


def test_console_scripts_are_commands():
    import tomllib

    scripts = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts and all(v.startswith("armtrak_bench.commands.") and v.endswith(":main") for v in scripts.values()), scripts


def test_no_command_line_outside_commands():
    """The library keeps the work; parsing arguments is the commands' job only."""
    for path in sorted((PROJECT_ROOT / "armtrak_bench").rglob("*.py")):
        if path.parent.name == "commands":
            continue
        text = path.read_text()
        assert "import argparse" not in text and "\ndef main(" not in text and "__main__" not in text, path


ARGPARSE_COMMANDS = sorted(p.stem for p in (PROJECT_ROOT / "armtrak_bench" / "commands").glob("*.py")
                           if p.stem not in ("__init__", "cli"))  # cli is a Hydra app (tests/unit/test_cli.py)


@pytest.mark.parametrize("name", ARGPARSE_COMMANDS)
def test_every_command_prints_its_help(name, capsys):
    import importlib

    module = importlib.import_module(f"armtrak_bench.commands.{name}")
    with pytest.raises(SystemExit) as exc:
        module.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ") and len(out.splitlines()) > 3, out
