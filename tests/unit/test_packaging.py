"""The lock file and the ranges agree: every locked version is one that pyproject.toml allows, and
every dependency (with the test extras) is locked, so the README's commands install exactly it."""

from __future__ import annotations

import tomllib

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from armtrak_bench.paths import PROJECT_ROOT


def _locked() -> dict[str, str]:
    out = {}
    for line in (PROJECT_ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not pinned with =="
            out[canonicalize_name(name)] = version
    return out


def _requirements() -> list[Requirement]:
    project = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    reqs = list(project["dependencies"]) + list(project["optional-dependencies"]["test"])
    return [Requirement(r) for r in reqs]


def test_every_dependency_is_locked_within_its_range():
    locked = _locked()
    for req in _requirements():
        name = canonicalize_name(req.name)
        assert name in locked, f"{req.name} is a dependency but not in constraints.txt: run bash .ci/lock"
        assert req.specifier.contains(locked[name], prereleases=True), (
            f"constraints.txt pins {req.name}=={locked[name]}, outside pyproject.toml's {req.specifier}: "
            "run bash .ci/lock")


def test_the_readme_and_ci_install_from_the_lock():
    readme = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    commands = [line for line in readme[:8] if "pip install" in line]
    assert len(commands) == 2 and all("-c constraints.txt" in c for c in commands), commands
    assert "-c constraints.txt" in (PROJECT_ROOT / ".ci" / "run").read_text(encoding="utf-8")
