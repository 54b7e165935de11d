"""Every registered estimator (conf/estimator/*.yaml) obeys the estimator contract on a tiny trace.

For each config: it instantiates through the safe registry; on a 5-second simulated trace, handed
over exactly as the runner does (truth removed, oracle TorsoView attached), it returns Estimates
of the right shapes with finite values at increasing times inside the trace, emitted no earlier
than the time they refer to; the same seed gives the same estimates even when the trace is
renamed (so nothing is looked up by trace id, e.g. ground truth from a cache); and its knobs hash
stably for the results store.

Each estimator runs with the cheap knob values its class declares in ``test_settings`` (an 8 cm
grid, a 20-degree lookup step for the grid-based ones), so that the whole file takes seconds;
every other knob is the shipped default. The test knows no estimator's knob names.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from omegaconf import OmegaConf

from armtrak_bench import registry
from armtrak_bench.estimator import Estimator
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.paths import CONF_DIR
from armtrak_bench.evaluation.runner import knob_hash, trace_rngs
from armtrak_bench.types import Estimates

NAMES = registry.group_names("estimator")


@pytest.fixture(scope="module")
def tiny():
    """(trace with truth, what the estimator is given) for one 5-s free-form trace."""
    from armtrak_bench.datasets.simulated import SimulatedDataset

    ds = SimulatedDataset(n_users=1, sessions=("free_form",), free_form_s=5.0, cache=False, seed=3)
    trace = ds.load(ds.trace_ids()[0])
    _, orient_rng = trace_rngs(0, trace.trace_id)
    view = OracleOrientation().torso_view(trace, orient_rng)
    return trace, trace.without_truth().with_torso(view)


def build_cheap(cfg: dict, where: str) -> Estimator:
    """The estimator of a config, with its class's ``test_settings`` laid over it."""
    cls = registry.resolve_target(cfg["_target_"], where, "estimator")
    unknown = sorted(set(cls.test_settings) - set(registry.knob_names(cls)))
    assert not unknown, f"{cls.__name__}.test_settings names {unknown}, which are not knobs"
    return registry.instantiate({**cfg, **cls.test_settings}, where, "estimator")


def _build(name: str) -> Estimator:
    cfg = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "estimator" / f"{name}.yaml"), resolve=True)
    return build_cheap(cfg, f"estimator '{name}'")


def test_there_are_registered_estimators():
    assert {"double_integration", "averaging", "viterbi"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_estimator_contract(name, tiny):
    check_estimator_contract(_build(name), _build(name), tiny)


def check_estimator_contract(est: Estimator, twin: Estimator, tiny) -> None:
    """The contract checks on one estimator (``twin``: an equal one built separately)."""
    trace, blind = tiny
    assert blind.truth is None and blind.torso is not None
    assert isinstance(est, Estimator)
    out = est.estimate(blind, np.random.default_rng([0, 1]))
    assert isinstance(out, Estimates)
    k = len(out.t)
    assert k >= 2
    assert out.elbow.shape == (k, 3) and out.wrist.shape == (k, 3) and out.emitted_at.shape == (k,)
    for arr in (out.t, out.elbow, out.wrist, out.emitted_at):
        assert np.all(np.isfinite(arr))
    t_start, t_end = trace.accel.t[0], trace.accel.t[-1]
    assert np.all(np.diff(out.t) > 0)
    assert out.t[0] >= t_start - 1e-9 and out.t[-1] <= t_end + 1e-9
    assert np.all(out.emitted_at >= out.t - 1e-9), "an estimate was emitted before its own time"
    assert np.all(out.emitted_at <= t_end + 1e-9)
    # Positions are in metres in TCS around the shoulder (a cm/m mix-up shows here).
    assert np.all(np.linalg.norm(out.elbow[:3], axis=1) < 2.0)

    # Same seed, same data under another trace id: identical output.
    renamed = replace(blind, trace_id=blind.trace_id + "-renamed")
    again = est.estimate(renamed, np.random.default_rng([0, 1]))
    np.testing.assert_array_equal(again.t, out.t)
    np.testing.assert_array_equal(again.elbow, out.elbow)
    np.testing.assert_array_equal(again.wrist, out.wrist)
    np.testing.assert_array_equal(again.emitted_at, out.emitted_at)

    # Knobs are JSON-able and hash the same for an equal estimator.
    assert knob_hash(est) == knob_hash(twin)
