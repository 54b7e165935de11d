"""The posture knob (issue 14 item 5): the free-form knots' walk in the free coordinate x whose
stationary law is measured from people (motion.PostureSpec, SimulatedDataset.posture), and the
measurement's inverse kinematics (reporting.posture_measurements)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, ArmLengths, forward_kinematics, sample_in_range
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError
from armtrak_bench.reporting.posture_measurements import circular_distances_outside, joint_angles_from_truth
from armtrak_bench.simulation import motion
from armtrak_bench.simulation.motion import (BELOW_SHOULDER_BOUNDS_DEG, FULL_BOUNDS_DEG, PostureSpec,
                                             _free_form_knots, free_form, posture_step)

ARM = ArmLengths(0.30, 0.25)

# The numbers of conf/dataset/sim_real.yaml (measured from people): a realistic case.
MEASURED = PostureSpec(
    mean_x=(-0.514, -0.343, -0.542, -0.155, 0.395),
    cov_x=((0.746, 0.112, 0.290, -0.126, 0.261), (0.112, 0.196, 0.077, -0.017, 0.083),
           (0.290, 0.077, 0.482, 0.076, 0.004), (-0.126, -0.017, 0.076, 0.248, -0.139),
           (0.261, 0.083, 0.004, -0.139, 0.477)))


def _specs(mean_range: float, max_scale: float):
    """PostureSpec strategy: means in +-mean_range, covariances up to max_scale."""

    @st.composite
    def spec(draw):
        mean = draw(st.lists(st.floats(-mean_range, mean_range), min_size=5, max_size=5))
        a = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=25, max_size=25))).reshape(5, 5)
        cov = draw(st.floats(0.05, max_scale)) * (a @ a.T / 5.0 + 0.05 * np.eye(5))
        cov = 0.5 * (cov + cov.T)
        return PostureSpec(mean_x=tuple(mean), cov_x=tuple(map(tuple, cov)),
                           step_x=draw(st.floats(0.1, 1.0)))

    return spec()


def posture_specs():
    return _specs(1.5, 1.5)


def narrow_posture_specs():
    """Laws whose tails stay inside |x| < 2.65, where to_free's margin clip (0.5 % of each
    range) starts."""
    return _specs(0.8, 0.35)


def _placed_knots_x(spec: PostureSpec, n: int, seed: int, below: bool = False) -> np.ndarray:
    """The free coordinate x of the knots free_form places (after the fold and the clip), about n
    of them, the first two (the starting hang) left out."""
    _, knots, _ = _free_form_knots(0.95 * n, np.random.default_rng(seed), below_shoulder=below, posture=spec)
    return motion.to_free(knots[2:], FULL_BOUNDS_DEG)


@settings(max_examples=25, deadline=None)
@given(spec=posture_specs(), seed=st.integers(0, 2**31 - 1), below=st.booleans())
def test_knots_and_trajectories_stay_inside_the_joint_bounds(spec, seed, below):
    bounds = BELOW_SHOULDER_BOUNDS_DEG if below else FULL_BOUNDS_DEG
    traj = free_form(12.0, ARM, np.random.default_rng(seed), below_shoulder=below, posture=spec)
    lo, hi = bounds[:, 0], bounds[:, 1]
    assert np.all(traj.theta_deg > lo) and np.all(traj.theta_deg < hi)
    if below:  # the elbow stays below the shoulder
        assert np.all(forward_kinematics(traj.theta_deg, ARM).elbow[:, 2] < 0.0)
    # and the knots it splines through
    _, knots, _ = _free_form_knots(12.0, np.random.default_rng(seed), below_shoulder=below, posture=spec)
    assert np.all(knots > lo) and np.all(knots < hi)


@settings(max_examples=5, deadline=None)
@given(spec=narrow_posture_specs(), seed=st.integers(0, 2**31 - 1))
def test_the_knots_free_form_places_have_the_configured_moments_and_step(spec, seed):
    x = _placed_knots_x(spec, 20000, seed)
    n = len(x)
    mean, cov, a = np.asarray(spec.mean_x), np.asarray(spec.cov_x), spec.reversion
    # An AR(1) of coefficient a: the sample mean's variance is cov_jj / n * (1 + a) / (1 - a), and a
    # sample (co)variance's about (cov_ii cov_jj + cov_ij^2) / n * (1 + a^2) / (1 - a^2).
    ess = n * (1.0 - a) / (1.0 + a)
    sd_mean = np.sqrt(np.diag(cov) / ess)
    assert np.all(np.abs(x.mean(axis=0) - mean) < 5.0 * sd_mean)
    ess2 = n * (1.0 - a * a) / (1.0 + a * a)
    d = np.diag(cov)
    sd_cov = np.sqrt((np.outer(d, d) + cov ** 2) / ess2)
    assert np.all(np.abs(np.cov(x, rowvar=False) - cov) < 5.0 * sd_cov + 1e-12)
    # the stationary step: mean over joints of E|dx|^2 = 2 (1 - a) tr(cov) / 5, which is step_x^2
    # unless the law is too narrow for that step (then a = 0 and the step is smaller)
    step2 = float(np.mean(np.diff(x, axis=0) ** 2))
    expected = 2.0 * (1.0 - a) * np.trace(cov) / 5.0
    assert step2 == pytest.approx(expected, rel=0.1)
    if a > 0:
        assert expected == pytest.approx(spec.step_x ** 2, rel=1e-6)
    else:
        assert expected <= spec.step_x ** 2 + 1e-12


def test_below_shoulder_folds_the_knot_placed_not_the_walk_s_state():
    # the same draws in both sessions (the hang and the knot times draw alike): the below-shoulder
    # knots are the full-range knots folded into its bounds, knot by knot, so the walk's state (the
    # unfolded x) is the full-range walk's, whose law is N(m, S); folding the state instead would
    # make the two walks part after the first fold
    spec = PostureSpec(mean_x=(0.6, 0.6, 0.0, 0.0, 0.0), cov_x=tuple(map(tuple, 0.3 * np.eye(5))))
    _, full, _ = _free_form_knots(600.0, np.random.default_rng(2), posture=spec)
    _, below, bounds = _free_form_knots(600.0, np.random.default_rng(2), below_shoulder=True, posture=spec)
    lo, hi = bounds[:, 0], bounds[:, 1]
    assert np.mean(np.any(full > hi, axis=1)) > 0.2  # the fold is exercised
    np.testing.assert_allclose(below, motion._clip_inside(motion._reflect(full, lo, hi), bounds), atol=1e-9)


def test_today_s_step_in_x_is_the_measured_one():
    # a second, independent walk of today's steps (seed 1; the constant was read off seed 0)
    assert motion.today_rms_knot_step_x(seed=1) == pytest.approx(motion.TODAY_STEP_X, abs=0.01)


def test_the_posture_walk_steps_as_far_as_today_s_walk():
    today = motion.today_knot_walk(20000, np.random.default_rng(7))
    # default step_x: the knots free_form places step as far in x as today's walk's
    x = _placed_knots_x(MEASURED, 20000, 8)
    got = float(np.sqrt(np.mean(np.diff(x, axis=0) ** 2)))
    assert got == pytest.approx(motion.rms_knot_step_x(today), rel=0.03)
    # the wrist-matched step: the placed knots move the wrist as far per knot as today's walk
    step = motion.wrist_matched_step_x(MEASURED, ARM)
    _, knots, _ = _free_form_knots(0.95 * 20000, np.random.default_rng(8),
                                   posture=dataclasses.replace(MEASURED, step_x=step))
    assert motion.rms_knot_step_wrist_m(knots[2:], ARM) == pytest.approx(motion.rms_knot_step_wrist_m(today, ARM),
                                                                         rel=0.03)
    # and the two criteria differ for the measured law (it sits mid-range, where x is steep)
    assert step < 0.8 * motion.TODAY_STEP_X


def test_rms_knot_steps_by_hand():
    knots = np.array([[0.0, 0, 0, 0, 90], [10.0, 0, 0, 0, 90], [10.0, 0, 0, 30, 90]])
    x = motion.to_free(knots, FULL_BOUNDS_DEG)
    want = np.sqrt((np.sum((x[1] - x[0]) ** 2) + np.sum((x[2] - x[1]) ** 2)) / 10.0)
    assert motion.rms_knot_step_x(knots) == pytest.approx(want, rel=1e-12)
    w = forward_kinematics(knots, ARM).wrist
    want_w = np.sqrt((np.sum((w[1] - w[0]) ** 2) + np.sum((w[2] - w[1]) ** 2)) / 2.0)
    assert motion.rms_knot_step_wrist_m(knots, ARM) == pytest.approx(want_w, rel=1e-12)


def test_the_walk_keeps_its_stationary_law_exactly():
    # one step from N(m, S) gives N(m, a^2 S + (1 - a^2) S) = N(m, S): checked on 20000 parallel
    # draws started from the stationary law (no chain correlation: a tight, independent check)
    rng = np.random.default_rng(3)
    m, s = np.asarray(MEASURED.mean_x), np.asarray(MEASURED.cov_x)
    x0 = rng.multivariate_normal(m, s, 20000)
    x1 = np.array([posture_step(x, MEASURED, rng) for x in x0])
    assert np.abs(x1.mean(axis=0) - m).max() < 5 * np.sqrt(np.diag(s).max() / 20000)
    assert np.abs(np.cov(x1, rowvar=False) - s).max() < 0.05


def test_off_by_default():
    # today's draws with the knob given off explicitly: tests/unit/test_sim_real.py's OFF digests
    assert not SimulatedDataset().posture.active
    assert "posture" not in SimulatedDataset().knobs()  # the knob hash of the versions before it


def test_the_knob_moves_the_free_form_sessions_only():
    base = SimulatedDataset(n_users=1, cache=False, gestures=("eating",))
    on = SimulatedDataset(n_users=1, cache=False, gestures=("eating",),
                          posture={"mean_x": MEASURED.mean_x, "cov_x": MEASURED.cov_x})
    assert on.posture == MEASURED and on.version != base.version
    g0, g1 = base.generate("u01-gestures-eating-r00"), on.generate("u01-gestures-eating-r00")
    np.testing.assert_array_equal(g0.truth.elbow, g1.truth.elbow)
    for tid in ("u01-free_form-r00", "u01-below_shoulder-r00"):
        assert not np.allclose(base.generate(tid).truth.elbow[500:], on.generate(tid).truth.elbow[500:])


def test_the_walk_concentrates_where_people_are():
    # today's walk moves each joint on its own; the measured law correlates some (theta1 and theta3:
    # 0.48): the sample correlation of x1, x3 follows the configured one
    x = []
    for k in range(6):
        traj = free_form(120.0, ARM, np.random.default_rng([9, k]), posture=MEASURED)
        x.append(motion.to_free(traj.theta_deg[::10], FULL_BOUNDS_DEG))
    x = np.concatenate(x)
    c = np.asarray(MEASURED.cov_x)
    want = c[0, 2] / np.sqrt(c[0, 0] * c[2, 2])
    got = np.corrcoef(x[:, 0], x[:, 2])[0, 1]
    assert got == pytest.approx(want, abs=0.2)
    today = np.concatenate([motion.to_free(free_form(120.0, ARM, np.random.default_rng([9, k])).theta_deg[::10],
                                           FULL_BOUNDS_DEG) for k in range(6)])
    assert abs(np.corrcoef(today[:, 0], today[:, 2])[0, 1]) < 0.2


@pytest.mark.parametrize("kw, field", [
    ({"mean_x": (0.0,) * 4, "cov_x": tuple(map(tuple, np.eye(5)))}, "mean_x"),
    ({"mean_x": (0.0,) * 5}, "cov_x"),
    ({"mean_x": (0.0,) * 5, "cov_x": tuple(map(tuple, np.eye(4)))}, "cov_x"),
    ({"mean_x": (0.0,) * 5, "cov_x": tuple(map(tuple, np.eye(5) + np.triu(np.ones((5, 5)), 1)))}, "cov_x"),
    ({"mean_x": (0.0,) * 5, "cov_x": tuple(map(tuple, np.diag([1.0, 1, 1, 1, -1])))}, "cov_x"),
    ({"mean_x": (float("nan"),) + (0.0,) * 4, "cov_x": tuple(map(tuple, np.eye(5)))}, "mean_x"),
    ({"cov_x": tuple(map(tuple, np.eye(5)))}, "mean_x"),
    ({"step_x": 0.0}, "step_x"),
    ({"step_x": True}, "step_x"),
    ({"mean_x": ("a",) + (0.0,) * 4, "cov_x": tuple(map(tuple, np.eye(5)))}, "mean_x"),
    ({"mean_x": (0.0,) * 5, "cov_x": ((None,) * 5,) * 5}, "cov_x"),
    ({"mean_x": 3.0, "cov_x": tuple(map(tuple, np.eye(5)))}, "mean_x"),
])
def test_a_bad_spec_is_refused_with_the_field_named(kw, field):
    with pytest.raises(ConfigError, match=field) as err:
        PostureSpec(**kw)
    assert f"dataset.posture.{field}" in str(err.value)  # the fix names the config path


def test_an_unknown_posture_knob_is_refused():
    with pytest.raises(ConfigError, match="posture.mean"):
        SimulatedDataset(posture={"mean": (0.0,) * 5})


def test_inverse_kinematics_of_the_truth_reproduces_the_posture():
    rng = np.random.default_rng(0)
    lo, hi = RANGE_OF_MOTION_DEG[:, 0], RANGE_OF_MOTION_DEG[:, 1]
    theta = sample_in_range(rng, 400)
    theta = np.clip(theta, lo + 2.0, hi - 2.0)
    theta[:, 3] = np.maximum(theta[:, 3], 5.0)  # away from the straight elbow (theta3 + theta5 only)
    post = forward_kinematics(theta, ARM)
    out = joint_angles_from_truth(post.elbow, post.r_watch)
    back = forward_kinematics(out["theta"], ARM)
    # the same arm (elbow, wrist, watch) whichever in-range branch was taken
    np.testing.assert_allclose(back.elbow, post.elbow, atol=1e-9)
    np.testing.assert_allclose(back.wrist, post.wrist, atol=1e-9)
    np.testing.assert_allclose(back.r_watch, post.r_watch, atol=1e-9)
    assert np.all(out["out_of_range_deg"] < 1e-6)
    # and mostly the very angles (a second in-range branch exists only for a raised, abducted arm)
    assert np.mean(np.all(np.abs(out["theta"] - theta) < 1e-6, axis=1)) > 0.8


@pytest.mark.parametrize("joint, past, bound", [(1, -45.0, -40.0), (0, -70.0, -60.0), (2, -35.0, -30.0),
                                                (4, -5.0, 0.0), (1, 125.0, 120.0), (2, 130.0, 120.0)])
def test_inverse_kinematics_clips_a_posture_out_of_range_to_the_nearer_bound(joint, past, bound):
    # a joint a few degrees past a bound comes back AT that bound, the rest of the posture untouched
    # (the inverse wraps -45 to 315: scored as 195 deg above 120 it was clipped to the far bound)
    theta = np.array([30.0, 20.0, 20.0, 60.0, 90.0])
    theta[joint] = past
    post = forward_kinematics(theta[None], ARM)
    out = joint_angles_from_truth(post.elbow, post.r_watch)
    want = theta.copy()
    want[joint] = bound
    np.testing.assert_allclose(out["theta"][0], want, atol=1e-6)
    assert out["out_of_range_deg"][0] == pytest.approx(abs(past - bound), abs=1e-6)


def test_circular_distances_outside_the_range():
    lo, hi = np.array([-40.0]), np.array([120.0])
    below, above = circular_distances_outside(np.array([[315.0], [-45.0], [125.0], [0.0], [-40.0], [200.0]]), lo, hi)
    np.testing.assert_allclose(below[:, 0], [5.0, 5.0, 195.0, 0.0, 0.0, 120.0])
    np.testing.assert_allclose(above[:, 0], [195.0, 195.0, 5.0, 0.0, 0.0, 80.0])


def test_with_the_knob_the_arm_does_not_return_to_the_hang():
    # today 8 % of the knots return to the relaxed hang (elbow nearly straight, held 0.8-2 s); the
    # measured law holds whatever rests people took, so the walk leaves those returns out
    def straight_share(posture):
        th = np.concatenate([free_form(120.0, ARM, np.random.default_rng([4, k]), posture=posture).theta_deg[400:]
                             for k in range(4)])
        return float(np.mean(th[:, 3] < 5.0))

    assert straight_share(None) > 0.05
    assert straight_share(MEASURED) < 0.03


def test_the_held_out_pooled_median_rebuilt_from_per_trace_quantiles_is_close_to_the_exact_one():
    # held_out_rank_correlation pools clips through evaluation.tuning.pooled_quantiles: per-trace
    # records as the runner stores them (21 levels, n_scored), one without quantiles left out
    from armtrak_bench.evaluation.tuning import pooled_quantiles

    rng = np.random.default_rng(1)
    samples = [rng.gamma(2.0, 4.0, 901) + 3.0, rng.normal(20.0, 3.0, 301), rng.lognormal(2.0, 0.5, 1501)]
    q = np.linspace(0.0, 1.0, 21)
    traces = [{"n_scored": len(s), "error_quantiles": {"q": list(q), "elbow_cm": list(np.quantile(s, q))}}
              for s in samples]
    broken = {"n_scored": 500, "error_quantiles": {"q": list(q), "elbow_cm": [None] * 21}}
    exact = float(np.median(np.concatenate(samples)))
    got = float(pooled_quantiles(traces + [broken], "elbow", [0.5])[0])
    assert got == pytest.approx(exact, abs=0.15)
    # unweighted pooling would be about 3 cm off: the weights are the scored steps
    unweighted = [{**t, "n_scored": 301} for t in traces]
    assert abs(float(pooled_quantiles(unweighted, "elbow", [0.5])[0]) - exact) > 1.0
