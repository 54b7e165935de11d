"""The particle filter's resampler is an argument of ``start``, not a module global to patch.

ablation.pf_speed times the filter with filterpy's resampler passed in; these tests check that a
passed resampler is the one called, and that leaving it out is the default ``resample``.
"""

from __future__ import annotations

import numpy as np

from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.estimators import particle_filter as pfm


def _blind():
    ds = SimulatedDataset(n_users=1, sessions=("free_form",), free_form_s=5.0, cache=False, seed=5)
    trace = ds.load(ds.trace_ids()[0])
    view = OracleOrientation().torso_view(trace, np.random.default_rng(0))
    return trace.without_truth().with_torso(view)


def _run(est, x, **kw):
    state = est.start(x, np.random.default_rng(7), **kw)
    return np.array([e for k in range(len(est.output_times(x))) for _, e, _ in state.step(k)])


def test_a_passed_resampler_is_called_and_the_default_is_resample():
    x = _blind()
    est = pfm.ParticleFilter(particles=200, ess_threshold=1.0, grid_spacing_cm=8.0)  # resample each step
    calls = []

    def counting(scheme, weights, rng):
        calls.append(scheme)
        return pfm.resample(scheme, weights, rng)

    default = _run(est, x)
    counted = _run(est, x, resampler=counting)
    assert len(calls) >= len(est.output_times(x)) - 1 and set(calls) == {est.resampling}
    np.testing.assert_array_equal(counted, default)  # same draws, same indices: same track
    batch = est.estimate(x, np.random.default_rng(7))
    np.testing.assert_array_equal(batch.elbow, default)

    # keeping only particle 0 changes the track: the argument is really used
    def first_only(scheme, weights, rng):
        pfm.resample(scheme, weights, rng)  # keep the rng's draws aligned
        return np.zeros(len(weights), dtype=np.intp)

    assert not np.array_equal(_run(est, x, resampler=first_only), default)
