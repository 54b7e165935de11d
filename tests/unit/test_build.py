"""registry.build: the one way to build a component from conf/GROUP/NAME.yaml with overrides."""

from __future__ import annotations

import pytest

from armtrak_bench import registry
from armtrak_bench.errors import ConfigError
from armtrak_bench.estimators.averaging import Averaging
from armtrak_bench.estimators.viterbi import Viterbi


def test_build_is_the_yaml_plus_the_overrides():
    assert registry.build("estimator", "viterbi") == registry.instantiate(
        registry.load_config("estimator", "viterbi"), "estimator 'viterbi'", "estimator")
    est = registry.build("estimator", "viterbi", {"grid_spacing_cm": 6.0})
    assert isinstance(est, Viterbi) and est.grid_spacing_cm == 6.0


def test_dotted_overrides_reach_nested_configs():
    ds = registry.build("dataset", "sim_quick", {"fused.kind": "game_rotation_vector"})
    assert ds.fused.kind == "game_rotation_vector"
    assert registry.build("dataset", "sim_quick").fused.kind != "game_rotation_vector"


def test_an_unknown_name_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="there is no estimator called 'nope'.*viterbi"):
        registry.build("estimator", "nope")


def test_an_unknown_knob_is_refused_unless_known_only():
    with pytest.raises(ConfigError, match="sigma_accel"):
        registry.build("estimator", "averaging", {"sigma_accel": 2.0})
    est = registry.build("estimator", "averaging", {"sigma_accel": 2.0, "grid_spacing_cm": 6.0},
                         known_only=True)
    assert isinstance(est, Averaging) and est.grid_spacing_cm == 6.0


@pytest.mark.parametrize("suite", registry.group_names("suite"))
def test_suite_members_are_what_hydra_composes(suite):
    """registry.suite_members reads a suite's estimator configs as Hydra does (the CLI's suite=)."""
    from hydra import compose, initialize_config_dir

    from armtrak_bench.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"suite={suite}"])
    composed = {label: registry.current_target(est["_target_"]) for label, est in cfg.suite.estimators.items()}
    members = registry.suite_members(suite)
    assert len(members) == len(composed)
    for config, (label, target) in zip(members, composed.items()):
        assert registry.current_target(registry.load_config("estimator", config)["_target_"]) == target


def test_a_suite_naming_a_missing_config_is_refused(tmp_path):
    (tmp_path / "suite").mkdir()
    (tmp_path / "estimator").mkdir()
    (tmp_path / "estimator" / "averaging.yaml").write_text("_target_: armtrak_bench.estimators.averaging.Averaging\n")
    (tmp_path / "suite" / "s.yaml").write_text("defaults:\n  - /estimator@estimators.a: averaging\n"
                                               "  - /estimator@estimators.b: nope\n")
    with pytest.raises(ConfigError, match="names estimator config 'nope'.*averaging"):
        registry.suite_members("s", tmp_path)


def test_resolution_knobs_are_float_knobs_of_their_class():
    """What the fault table's --grid-cm sets: each class's own declaration, knobs it really has."""
    for name in registry.group_names("estimator"):
        cls = registry.resolve_target(registry.load_config("estimator", name)["_target_"], name, "estimator")
        for knob in cls.resolution_knobs:
            assert knob in registry.knob_names(cls), (name, knob)
            assert isinstance(registry.knob_default(cls, knob), float), (name, knob)
        # the grid spacings of today's estimators are all declared (a spacing left out would
        # silently keep its default in the fault table)
        spacings = {k for k in registry.knob_names(cls) if k.endswith("spacing_cm")}
        assert spacings <= set(cls.resolution_knobs), (name, spacings)


def test_an_integer_for_a_float_knob_is_the_same_estimator_and_the_same_result_key():
    """Hydra reads estimator.cloud_tolerance_deg=25 as an int: it must hash as 25.0 does, or a
    sweep recomputes cells it already has (and two result keys name one estimator)."""
    from armtrak_bench.evaluation.runner import knob_hash

    as_int = registry.build("estimator", "smoother", {"cloud_tolerance_deg": 25, "sigma_accel": 4})
    as_float = registry.build("estimator", "smoother", {"cloud_tolerance_deg": 25.0, "sigma_accel": 4.0})
    assert as_int == as_float and type(as_int.cloud_tolerance_deg) is float
    assert knob_hash(as_int) == knob_hash(as_float)
    # an int knob stays an int; a bool is not a number here
    est = registry.build("estimator", "fixed_lag_viterbi", {"lag_steps": 3})
    assert type(est.lag_steps) is int
    assert registry.float_knobs(Averaging, {"grid_spacing_cm": True}) == {"grid_spacing_cm": True}
    # nested dataclass knobs too (orientation.fdm.window_s=1 on the command line)
    src = registry.build("orientation", "complementary", {"fdm.window_s": 1})
    assert type(src.fdm.window_s) is float and src == registry.build("orientation", "complementary",
                                                                     {"fdm.window_s": 1.0})


def test_the_knob_annotations_of_a_class_are_read_once(monkeypatch):
    """The type check and the float conversion of an instantiation share one read of the class's
    annotations (registry.knob_hints), and a second build of the class reads them no more."""
    import dataclasses
    import typing

    @dataclasses.dataclass(frozen=True)
    class Knobbed:
        spacing_cm: float = 2.0
        steps: int = 1

    reads = []
    real = typing.get_type_hints
    monkeypatch.setattr(typing, "get_type_hints", lambda cls, *a, **k: reads.append(cls) or real(cls, *a, **k))
    for _ in range(2):
        registry.check_knob_types(Knobbed, {"spacing_cm": 3, "steps": 2}, "test")
        out = registry.float_knobs(Knobbed, {"spacing_cm": 3, "steps": 2})
        assert out == {"spacing_cm": 3.0, "steps": 2} and type(out["spacing_cm"]) is float
    assert reads == [Knobbed]
    with pytest.raises(ConfigError, match="steps.*not an integer"):
        registry.check_knob_types(Knobbed, {"steps": 1.5}, "test")
    assert registry.knob_hints(int) == {}  # not a dataclass: nothing to check or convert
