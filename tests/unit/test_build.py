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
