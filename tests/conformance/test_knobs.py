"""One source of truth for every knob (issue 16): the dataclass.

1. A yaml of conf/ carries its ``_target_`` and only the values that deliberately differ from the
   class, each marked on its line (or on a parent key's line) with ``# differs: why``. A value
   that restates the class default, or differs without a stated reason, fails here.
2. Every knob of every config (estimator, dataset, orientation, faults transforms, suite and
   experiment entries, nested nodes such as orientation.fdm and dataset.imu) can be set from the
   command line with a plain ``group.knob=value``: the CLI's pre-check composes each config, and
   the rewritten command line it hands to Hydra composes with every knob set and builds.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, ListConfig, OmegaConf

from armtrak_bench import registry

from armtrak_bench.commands import cli
from armtrak_bench.paths import CONF_DIR

MARKER = "# differs:"
KNOB_GROUPS = ("estimator", "dataset", "orientation", "faults")


# ---------------------------------------------------------------------------------------------
# 1. yaml against class


def _same(a, b) -> bool:
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        a = dataclasses.asdict(a)
    if dataclasses.is_dataclass(b) and not isinstance(b, type):
        b = dataclasses.asdict(b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def _check_node(node, cls, defaults, lines, marked, where, problems):
    """Compare a yaml mapping node with the knobs of ``cls`` (``defaults``: the values the class
    gives them); ``marked``: a parent line carries the marker."""
    for key_node, value_node in node.value:
        key = key_node.value
        line = lines[key_node.start_mark.line]
        here = marked or MARKER in line
        if key == "_target_":
            continue
        if key not in registry.knob_names(cls):
            problems.append(f"{where}: '{key}' is not a knob of {cls.__name__}")
            continue
        value = yaml.safe_load(yaml.serialize(value_node))
        default = defaults[key] if key in defaults else dataclasses.MISSING
        if isinstance(value, dict) and "_target_" in value:
            inner = registry.resolve_target(value["_target_"], where, None)
            _check_node(value_node, inner, registry.class_defaults(inner), lines, here, f"{where}.{key}", problems)
        elif isinstance(value, dict) and registry.nested_class(cls, key) is not None:
            inner_defaults = {f.name: getattr(default, f.name) for f in dataclasses.fields(default)}
            _check_node(value_node, type(default), inner_defaults, lines, here, f"{where}.{key}", problems)
        elif default is not dataclasses.MISSING and _same(value, default):
            problems.append(f"{where}: '{key}: {value!r}' restates the default of {cls.__name__}; drop it "
                            "(the class is the one source of truth)")
        elif not here:
            problems.append(f"{where}: '{key}: {value!r}' differs from {cls.__name__}'s default "
                            f"{default!r} without a reason: add '{MARKER} why' on its line")


def yaml_problems(text: str, where: str, group: str) -> list[str]:
    """What is wrong in one config file's text (empty: it conforms)."""
    lines = text.splitlines()
    root = yaml.compose(text)
    problems: list[str] = []
    if root is None:
        return [f"{where}: is empty"]
    if group == "faults":
        for key_node, value_node in root.value:
            if key_node.value != "transforms":
                continue
            for i, item in enumerate(value_node.value):
                target = yaml.safe_load(yaml.serialize(item)).get("_target_")
                cls = registry.resolve_target(target, where, None)
                _check_node(item, cls, registry.class_defaults(cls), lines, False, f"{where} transforms[{i}]",
                            problems)
        return problems
    target = yaml.safe_load(text).get("_target_")
    cls = registry.resolve_target(target, where, group)
    _check_node(root, cls, registry.class_defaults(cls), lines, False, where, problems)
    return problems


CONFIG_FILES = [(g, p.stem) for g in KNOB_GROUPS for p in sorted((CONF_DIR / g).glob("*.yaml"))]


@pytest.mark.parametrize("group, name", CONFIG_FILES, ids=[f"{g}/{n}" for g, n in CONFIG_FILES])
def test_yaml_sets_only_what_differs_from_the_class_with_a_reason(group, name):
    path = CONF_DIR / group / f"{name}.yaml"
    assert yaml_problems(path.read_text(), f"conf/{group}/{name}.yaml", group) == []


def test_the_yaml_check_catches_each_kind_of_disagreement():
    """The check above is not vacuous: a silent difference, a restated default and an unknown
    key are each reported; a marked difference, also on a parent key, passes."""
    head = "_target_: armtrak_bench.estimators.smoother.Smoother\n"
    assert yaml_problems(head, "t", "estimator") == []
    assert yaml_problems(head + "lag_steps: 5   # differs: online\n", "t", "estimator") == []
    [silent] = yaml_problems(head + "sigma_accel: 1.3\n", "t", "estimator")
    assert "without a reason" in silent and "sigma_accel" in silent
    [restated] = yaml_problems(head + "grid_spacing_cm: 4.0   # the grid\n", "t", "estimator")
    assert "restates the default" in restated
    [unknown] = yaml_problems(head + "sigma_acel: 1.0\n", "t", "estimator")
    assert "not a knob" in unknown
    sim = "_target_: armtrak_bench.datasets.simulated.SimulatedDataset\n"
    assert yaml_problems(sim + "imu:   # differs: quiet\n  accel_noise_ug: 0.0\n", "t", "dataset") == []
    [nested] = yaml_problems(sim + "imu:\n  accel_noise_ug: 0.0\n", "t", "dataset")
    assert "accel_noise_ug" in nested
    faults = ("transforms:\n  - _target_: armtrak_bench.datasets.faults.ClockJitter\n    start_s: 4.0\n"
              "    sigma_ms: 2.0\n")
    assert len(yaml_problems(faults, "t", "faults")) == 2


# ---------------------------------------------------------------------------------------------
# 2. every knob from the command line


def hydra_value(v) -> str:
    """A Python value as a Hydra override value."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return "'" + v.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(hydra_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{hydra_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no override syntax for {v!r}")


def knob_overrides(prefix: str, node, cls) -> dict[str, object]:
    """{'group.knob': value} for every knob of ``cls`` (through dataclass-valued knobs), the value
    being the composed config's where it sets one, else the class default."""
    out = {}
    node = OmegaConf.to_container(node, resolve=True) if isinstance(node, (DictConfig, ListConfig)) else node
    node = node or {}
    for name in registry.knob_names(cls):
        default = registry.knob_default(cls, name)
        given = node.get(name, dataclasses.MISSING)
        inner = registry.nested_class(cls, name)
        if isinstance(given, dict) and "_target_" in given:
            out.update(knob_overrides(f"{prefix}.{name}", given,
                                      registry.resolve_target(given["_target_"], prefix, None)))
        elif inner is not None:
            base = {f.name: getattr(default, f.name) for f in dataclasses.fields(default)}
            out.update(knob_overrides(f"{prefix}.{name}", {**base, **(given if isinstance(given, dict) else {})},
                                      inner))
        else:
            value = given if given is not dataclasses.MISSING else default
            assert value is not dataclasses.MISSING, f"{prefix}.{name} has no default and no value"
            out[f"{prefix}.{name}"] = list(value) if isinstance(value, tuple) else value
    return out


def _nodes(cfg) -> list[tuple[str, object]]:
    """(key prefix, config node) of every object a composed config builds."""
    out = []
    if cfg.get("estimator") is not None:
        out.append(("estimator", cfg.estimator))
    else:
        for name, node in (OmegaConf.select(cfg, "suite.estimators") or {}).items():
            out.append((f"suite.estimators.{name}", node))
    out += [(k, cfg.get(k)) for k in ("dataset", "orientation") if cfg.get(k) is not None]
    for i, node in enumerate(OmegaConf.select(cfg, "faults.transforms") or []):
        out.append((f"faults.transforms.{i}", node))
    return out


def _choices(group: str) -> list[list[str]]:
    return [[f"{group}={p.stem}"] for p in sorted((CONF_DIR / group).glob("*.yaml"))]


CASES = [c for g in ("estimator", "dataset", "orientation", "faults", "suite", "experiment") for c in _choices(g)]


@pytest.mark.parametrize("choice", CASES, ids=[c[0] for c in CASES])
def test_every_knob_of_every_config_is_overridable_without_plus(choice, tmp_path, monkeypatch):
    monkeypatch.setenv("ARMTRAK_CACHE", str(tmp_path / "cache"))
    group = choice[0].split("=", 1)[0]
    extra = [f"results_dir={tmp_path / 'cells'}", f"hydra.run.dir={tmp_path / 'run'}"]
    path = []
    if choice == ["dataset=recorded"]:  # its path must name a folder (the test sets it plainly below)
        (tmp_path / "rec").mkdir()
        path = [f"++dataset.path={tmp_path / 'rec'}"]
    if group in KNOB_GROUPS:  # the file itself (a suite or experiment needs Hydra's defaults lists)
        node = OmegaConf.load(CONF_DIR / group / f"{choice[0].split('=', 1)[1]}.yaml")
        base = OmegaConf.create({"dataset": None, "orientation": None, group: node})
        if path:
            base.dataset.path = path[0].split("=", 1)[1]
    else:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="knobs"):
            base = compose("config", overrides=choice + extra + path)
    # the knobs of the chosen group's objects only (a suite or experiment: its estimators)
    keep = {"estimator": ("estimator",), "dataset": ("dataset",), "orientation": ("orientation",),
            "faults": ("faults.",), "suite": ("suite.", "estimator"), "experiment": ("suite.", "estimator")}[group]
    knobs = {}
    for prefix, node in _nodes(base):
        if prefix.startswith(keep):
            cls = registry.resolve_target(node.get("_target_"), prefix, None)
            knobs.update(knob_overrides(prefix, node, cls))
    if group == "faults":  # the chain's own keys (datasets.transformed.from_config reads them)
        knobs.update({f"faults.{k}": base.faults[k] for k in ("name", "seed")})
    assert knobs, f"{choice}: no knobs found"
    argv = choice + extra + [f"{k}={hydra_value(v)}" for k, v in knobs.items()]
    assert not any(a.startswith("+") for a in argv)
    composed = []
    rewritten = cli.precheck(argv, composed)  # ConfigError if any knob is refused
    [cfg] = composed  # what Hydra composes from the rewritten command line
    for key, value in knobs.items():
        got = OmegaConf.select(cfg, key, default="<absent>")
        got = OmegaConf.to_container(got, resolve=True) if isinstance(got, (DictConfig, ListConfig)) else got
        assert _same(got, value), f"{key}: composed {got!r}, set {value!r}"


# ---------------------------------------------------------------------------------------------
# 3. the issue's command lines, end to end through cli.main (the work replaced)


@pytest.fixture
def captured(monkeypatch, tmp_path):
    """cli.main(argv) with the run replaced: the composed configs Hydra's jobs receive."""
    jobs = []
    monkeypatch.setattr(cli, "run_from_config", lambda cfg, choices, run_dir, **kw: jobs.append((cfg, choices)))
    monkeypatch.setattr("sys.argv", ["armtrak-bench"])
    monkeypatch.setenv("ARMTRAK_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)

    def run(*argv):
        jobs.clear()
        cli.main([*argv, f"results_dir={tmp_path / 'cells'}", f"hydra.run.dir={tmp_path / 'run'}",
                  f"hydra.sweep.dir={tmp_path / 'sweep'}"])
        return list(jobs)

    return run


def test_issue_command_lines_run_without_plus(captured):
    [(cfg, _)] = captured("estimator=fixed_lag_viterbi", "estimator.lookup_shoulder=grid")
    assert cfg.estimator.lookup_shoulder == "grid"
    assert registry.instantiate(cfg.estimator, "e", "estimator").lookup_shoulder == "grid"
    [(cfg, _)] = captured("orientation=a3", "orientation.still_s=0.2", "orientation.agree_deg=3",
                          "orientation.agree_growth_deg_s=1.5", "orientation.fdm.window_s=1.0")
    src = registry.instantiate(cfg.orientation, "o", "orientation")
    assert (src.still_s, src.agree_deg, src.agree_growth_deg_s) == (0.2, 3, 1.5)
    assert src.fdm.window_s == 1.0 and src.fdm.hang_tol_deg == type(src.fdm)().hang_tol_deg
    [(cfg, _)] = captured("dataset=utd_mhad", "orientation=complementary", "dataset.flip_sensor_yz=false",
                          "dataset.truth_orientation=skeleton", "estimator=averaging")
    assert cfg.dataset.flip_sensor_yz is False and cfg.dataset.truth_orientation == "skeleton"
    [(cfg, _)] = captured("dataset.fused.kind=game_rotation_vector", "dataset.imu.accel_noise_ug=0",
                          "estimator=averaging")
    ds = registry.instantiate(cfg.dataset, "d", "dataset")
    assert ds.fused.kind == "game_rotation_vector" and ds.imu.accel_noise_ug == 0
    assert ds.imu.gyro_noise_dps == type(ds.imu)().gyro_noise_dps  # the others keep the class's


def test_a_sweep_of_an_absent_knob_over_estimators_runs_each_value(captured):
    jobs = captured("-m", "estimator=fixed_lag_viterbi,smoother", "estimator.lookup_shoulder=angles,grid")
    got = sorted((c["estimator"], cfg.estimator.lookup_shoulder) for cfg, c in jobs)
    assert got == [("fixed_lag_viterbi", "angles"), ("fixed_lag_viterbi", "grid"),
                   ("smoother", "angles"), ("smoother", "grid")]
    # a plain knob next to a sweep of the group itself (Hydra first composes without the group)
    jobs = captured("-m", "estimator=viterbi,fixed_lag_viterbi", "estimator.sigma_accel=0.7,1.0",
                    "estimator.grid_spacing_cm=6")
    got = sorted((c["estimator"], cfg.estimator.sigma_accel, cfg.estimator.grid_spacing_cm) for cfg, c in jobs)
    assert got == [("fixed_lag_viterbi", 0.7, 6), ("fixed_lag_viterbi", 1.0, 6), ("viterbi", 0.7, 6),
                   ("viterbi", 1.0, 6)]


def test_an_unknown_knob_is_still_refused_with_the_valid_ones(captured, capsys):
    for argv in (["estimator=smoother", "estimator.lookup_shoulderr=grid"],
                 ["orientation=a3", "orientation.fdm.windows=1"], ["dataset.imu.accel_noise=0"]):
        with pytest.raises(SystemExit) as info:
            captured(*argv)
        err = " ".join(capsys.readouterr().err.split())  # one paragraph, wrapped
        assert info.value.code == 2 and "is not a knob of" in err and "Fix: use one of:" in err, (argv, err)
