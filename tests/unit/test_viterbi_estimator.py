"""The full-Viterbi estimator and the shared HMM front end (hmm_pipeline)."""

from __future__ import annotations

import numpy as np
import pytest

from armtrak_bench.errors import ConfigError, DataError, MemoryBudgetError
from armtrak_bench.hmm.problem import path_score
from armtrak_bench.hmm.pipeline import HmmKnobs, path_to_estimates, unlink_inconsistent_clouds
from armtrak_bench.estimators.averaging import Averaging
from armtrak_bench.estimators.viterbi import Viterbi
from test_observation import analytic_trace, with_oracle


@pytest.fixture(scope="module")
def free_form():
    """A 4-s noiseless free-form trace with brisk motion (peak elbow ~1.5 m/s)."""
    trace = analytic_trace(duration_s=4.0, seed=2, amp_scale=1.6)
    return trace, with_oracle(trace)


@pytest.fixture(scope="module")
def decoded(free_form):
    trace, view = free_form
    return Viterbi(grid_spacing_cm=4.0).estimate(view, np.random.default_rng(0))


def _errors_cm(trace, est):
    k = np.searchsorted(trace.truth.t, est.t - 1e-9)
    return (100 * np.linalg.norm(est.elbow - trace.truth.elbow[k], axis=1),
            100 * np.linalg.norm(est.wrist - trace.truth.wrist[k], axis=1))


def test_viterbi_recovers_the_truth_to_about_the_grid_spacing(free_form, decoded):
    trace, _ = free_form
    elbow_cm, wrist_cm = _errors_cm(trace, decoded)
    assert np.median(elbow_cm) < 4.0, np.median(elbow_cm)
    assert np.median(wrist_cm) < 4.0, np.median(wrist_cm)
    np.testing.assert_allclose(np.linalg.norm(decoded.elbow, axis=1), trace.arm.upper_arm)
    assert decoded.info["lattice_resets"] == 0 and decoded.info["empty_clouds"] == 0


def test_viterbi_scores_at_least_as_well_as_the_snapped_truth(free_form, decoded):
    # MAP invariant: the decoded path's score is the maximum, so no feasible path (the true
    # elbow snapped to the grid, where it is feasible) may score higher.
    trace, view = free_form
    problem, obs, grid = Viterbi().build_problem(view)
    k = np.searchsorted(trace.truth.t, obs.t - 1e-9)
    snapped = grid.nearest(trace.truth.elbow[k] / trace.arm.upper_arm)
    truth_score = path_score(problem, snapped)
    assert np.isfinite(truth_score)
    assert decoded.info["score"] >= truth_score - 1e-9
    path = grid.nearest(decoded.elbow / trace.arm.upper_arm)
    assert path_score(problem, path) == pytest.approx(decoded.info["score"], rel=1e-9)


def test_viterbi_beats_averaging_on_free_form_motion(free_form, decoded):
    trace, view = free_form
    avg = Averaging(grid_spacing_cm=4.0).estimate(view, np.random.default_rng(0))
    assert np.median(_errors_cm(trace, decoded)[1]) < 0.5 * np.median(_errors_cm(trace, avg)[1])


def test_viterbi_is_offline(free_form, decoded):
    _, view = free_form
    np.testing.assert_allclose(decoded.emitted_at, view.torso.t[-1])
    np.testing.assert_allclose(decoded.t, 0.2 * np.arange(21))


def test_wrist_is_the_elbow_plus_the_forearm_vector(free_form):
    trace, view = free_form
    knobs = HmmKnobs()
    obs = knobs.observations(view)
    grid = knobs.grid_for(view)
    path = np.arange(obs.n_steps) % grid.n
    est = path_to_estimates(path, obs, grid, view, emitted_at=obs.t)
    np.testing.assert_allclose(est.elbow, grid.points(trace.arm.upper_arm)[path])
    np.testing.assert_allclose(est.wrist, est.elbow + obs.forearm)
    with pytest.raises(ValueError, match="path"):
        path_to_estimates(path[:-1], obs, grid, view, emitted_at=obs.t)


def test_unreachable_clouds_are_cleared():
    # Points on a line, 1 m apart; radius 1.5 links neighbours only.
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    allowed = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0], [1, 0, 0, 0]], bool)
    out = unlink_inconsistent_clouds(allowed, pts, 1.5)
    # step 2 ({3}) cannot be reached from {1}: cleared; step 3 stays empty; step 4 follows an
    # empty cloud (the whole grid), so it stays.
    np.testing.assert_array_equal(out, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0],
                                        [1, 0, 0, 0]])
    assert allowed[2, 3]  # the input is not modified



def _unlink_brute_force(allowed, points, radius):
    """Every pair of every two consecutive clouds, no shortcut: the oracle of the overlap test."""
    out = np.array(allowed, bool, copy=True)
    for k in range(1, len(out)):
        prev = out[k - 1] if out[k - 1].any() else np.ones(out.shape[1], bool)
        if out[k].any():
            d2 = ((points[prev][:, None, :] - points[out[k]][None, :, :]) ** 2).sum(-1)
            out[k] = out[k] if (d2 <= radius**2).any() else False
    return out


def test_unlinking_equals_the_brute_force_with_overlapping_and_disjoint_clouds():
    rng = np.random.default_rng(3)
    cleared = kept_disjoint = 0
    for _ in range(200):
        n, t = int(rng.integers(2, 12)), int(rng.integers(2, 8))
        pts = rng.normal(size=(n, 3))
        allowed = rng.random((t, n)) < rng.uniform(0.05, 0.6)
        radius = float(rng.uniform(0.2, 2.0))
        out = unlink_inconsistent_clouds(allowed, pts, radius)
        np.testing.assert_array_equal(out, _unlink_brute_force(allowed, pts, radius))
        cleared += int((allowed.any(1) & ~out.any(1)).sum())
        kept_disjoint += sum(int(out[k].any() and out[k - 1].any() and not (out[k] & out[k - 1]).any())
                             for k in range(1, t))
    assert cleared > 20 and kept_disjoint > 20  # both branches of the test were exercised

class FlatPrior:
    def __init__(self, value):
        self.value = value

    def log_prior(self, directions):
        return np.full(len(directions), self.value)


def test_prior_reaches_the_problem(free_form):
    _, view = free_form
    problem, _, grid = HmmKnobs(grid_spacing_cm=6.0, prior=FlatPrior(-2.0), prior_weight=0.5
                                ).build_problem(view)
    np.testing.assert_allclose(problem.point_log_prior(), np.full(grid.n, -1.0))
    problem0, _, _ = HmmKnobs(grid_spacing_cm=6.0, prior=FlatPrior(-2.0)).build_problem(view)
    assert problem0.log_prior is None  # weight 0: the prior is not used


@pytest.mark.parametrize("decoder, spacing_cm", [("reference", 4.0), ("fast", 2.0)])
def test_a_lattice_over_the_memory_budget_is_refused_before_decoding(free_form, decoder, spacing_cm):
    # The fast decoder checkpoints, so it is refused only when even that does not fit.
    _, view = free_form
    with pytest.raises(MemoryBudgetError, match="memory_budget_gb"):
        Viterbi(decoder=decoder, grid_spacing_cm=spacing_cm, memory_budget_gb=0.001
                ).estimate(view, np.random.default_rng(0))


def test_a_trace_without_a_torso_view_is_refused(free_form):
    trace, _ = free_form
    with pytest.raises(DataError, match="torso"):
        Viterbi().estimate(trace.without_truth(), np.random.default_rng(0))


def test_fast_decoder_is_refused_clearly_until_it_exists():
    try:
        from armtrak_bench.hmm.compiled import viterbi_fast  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match="decoder.*hmm_fast"):
            Viterbi(decoder="fast")
    else:
        assert Viterbi(decoder="fast").decoder == "fast"


@pytest.mark.parametrize("knob,value", [
    ("decoder", "magic"), ("v_max", 0.0), ("v_max", -1.0), ("sigma_accel", 0.0),
    ("sigma_accel", float("inf")), ("prior_weight", -1.0),
    ("memory_budget_gb", 0.0), ("dt_s", 10.0), ("grid_spacing_cm", "4"), ("cloud_method", None),
])
def test_bad_knobs_are_refused(knob, value):
    with pytest.raises(ConfigError, match=knob):
        Viterbi(**{knob: value})


def test_a_prior_weight_without_a_prior_is_refused_when_decoding(free_form):
    # Allowed at construction (the runner injects leave-one-user-out priors later), refused at
    # estimate time: it would otherwise silently do nothing.
    _, view = free_form
    with pytest.raises(ConfigError, match="prior_weight"):
        Viterbi(grid_spacing_cm=6.0, prior_weight=1.0).estimate(view, np.random.default_rng(0))
