"""Soft point clouds (issue 14 item 2): per-step log weights in the HMM and every cloud-based
estimator, exact in the compiled decoders, and the hard cloud as the limit of zero width."""

from __future__ import annotations


import numpy as np
import pytest

from armtrak_bench.hmm import compiled as hmm_fast
from armtrak_bench.arm.model import ArmLengths, forward_kinematics, sample_in_range
from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.problem import HmmProblem, make_problem, path_score, viterbi_reference
from armtrak_bench.hmm.family import (
    beam_search,
    decode_online,
    smooth,
    smooth_online,
    synthetic_problem,
    truncated,
)
from armtrak_bench.hmm.compiled import viterbi_fast
from tiny_hmm import scored_paths, tiny_problem
from armtrak_bench.hmm.pipeline import HmmKnobs
from armtrak_bench.arm.point_cloud import (
    cloud_distance_deg,
    exact_cloud,
    soft_cloud,
    soft_log_weight,
)
from armtrak_bench.arm.sphere_grid import make_elbow_grid

ARM = ArmLengths(upper_arm=0.30, forearm=0.25)
TINY_WIDTH = 1e-9  # degrees: far below any grid point's distance from a cloud's boundary


def _soften(p: HmmProblem, rng: np.random.Generator, scale: float) -> HmmProblem:
    """The same problem with random per-step log weights on the allowed points."""
    lw = np.where(p.allowed, -rng.exponential(scale, p.allowed.shape), -np.inf)
    return make_problem(p.points, p.allowed, p.accel, p.dt, p.v_max, p.sigma_accel,
                        log_prior=p.log_prior, prior_weight=p.prior_weight, step_log_weight=lw)


def _tiny_soft(seed, n_points=9, n_steps=5, scale=2.0):
    return tiny_problem(seed, n_points, n_steps, transform=lambda p, rng: _soften(p, rng, scale))


def _brute_score(p, path):
    """The objective written out independently of path_score: transitions, prior, step weights."""
    pts = p.points[path]
    if not all(p.allowed[k, path[k]] for k in range(p.n_steps)):
        return -np.inf
    if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) > p.radius):
        return -np.inf
    s = 0.0
    for k in range(1, p.n_steps - 1):
        r = (pts[k + 1] - 2 * pts[k] + pts[k - 1]) / p.dt**2 - p.accel[k]
        s -= r @ r / (2 * p.sigma_accel**2)
    lp = np.zeros(p.n_points) if p.log_prior is None else p.prior_weight * p.log_prior
    return s + sum(lp[path[k]] + p.step_log_weight[k, path[k]] for k in range(p.n_steps))


# --- the soft cloud itself ---------------------------------------------------------------------


def _postures(seed, n):
    rng = np.random.default_rng(seed)
    post = forward_kinematics(sample_in_range(rng, n), ARM)
    return post.elbow / ARM.upper_arm, post.r_watch


def _rotate(rng, r, angle_deg):
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=(len(r), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return Rotation.from_rotvec(axis * np.radians(angle_deg)).as_matrix() @ r


@pytest.mark.parametrize("tol", [0.0, 10.0])
def test_zero_width_is_the_hard_cloud_and_tiny_widths_converge_to_it(tol):
    g = make_elbow_grid(spacing_deg=8.0)
    _, r = _postures(1, 12)
    hard = exact_cloud(g, r, tol)
    for w in (0.0, TINY_WIDTH):
        soft = soft_cloud(g, r, w, tolerance_deg=tol)
        np.testing.assert_array_equal(soft.mask, hard)
        np.testing.assert_array_equal(soft.log_weight[hard], 0.0)
        assert np.all(soft.log_weight[~hard] == -np.inf)


@pytest.mark.parametrize("width,tol,cutoff", [(2.0, 0.0, 3.0), (5.0, 10.0, 2.0), (20.0, 0.0, 3.0)])
def test_the_support_is_the_cloud_widened_by_tolerance_plus_cutoff_widths(width, tol, cutoff):
    g = make_elbow_grid(spacing_deg=8.0)
    _, r = _postures(2, 10)
    r = _rotate(np.random.default_rng(0), r, 8.0)  # misaligned: many directions just outside
    soft = soft_cloud(g, r, width, tolerance_deg=tol, cutoff_widths=cutoff)
    np.testing.assert_array_equal(soft.mask, exact_cloud(g, r, tol + cutoff * width))
    assert np.all(np.isfinite(soft.log_weight[soft.mask]))
    assert np.all(soft.log_weight[~soft.mask] == -np.inf)
    # Inside the tolerance cloud the membership is 1; beyond it strictly below.
    inner = exact_cloud(g, r, tol)
    np.testing.assert_array_equal(soft.log_weight[inner], 0.0)
    assert np.all(soft.log_weight[soft.mask & ~inner] < 0.0)
    assert np.all(soft.log_weight[soft.mask] >= -0.5 * cutoff**2 - 1e-9)
    assert (soft.mask & ~inner).sum() > 0  # the test exercises the soft part


def test_the_weight_is_the_gaussian_of_the_distance():
    g = make_elbow_grid(spacing_deg=10.0)
    _, r = _postures(3, 6)
    r = _rotate(np.random.default_rng(1), r, 12.0)
    w, tol, c = 6.0, 4.0, 3.0
    d = cloud_distance_deg(g, r, tol + c * w)
    soft = soft_cloud(g, r, w, tolerance_deg=tol, cutoff_widths=c)
    fin = np.isfinite(d)
    np.testing.assert_array_equal(fin, soft.mask)
    expect = -0.5 * (np.maximum(d[fin] - tol, 0.0) / w) ** 2
    np.testing.assert_allclose(soft.log_weight[fin], expect, rtol=0, atol=1e-12)
    # and the plain function's own edge cases
    assert soft_log_weight(np.array([0.0, 3.0]), 0.0, 3.0).tolist() == [0.0, 0.0]
    assert soft_log_weight(np.array([3.0 + 1e-9]), 0.0, 3.0)[0] == -np.inf
    assert soft_log_weight(np.array([13.0, 13.1]), 5.0, 3.0, 2.0).tolist() == [-2.0, -np.inf]


def test_distance_is_zero_on_the_cloud_and_bounds_a_perturbed_truth():
    # The true posture is in range and e degrees from the perturbed orientation: its elbow's
    # distance from feasibility is at most e (the search finds a posture at least that close).
    rng = np.random.default_rng(5)
    u, r = _postures(4, 200)
    np.testing.assert_array_equal([cloud_distance_deg(u[i:i + 1], r[i], 5.0)[0] for i in range(20)],
                                  0.0)
    for e in (3.0, 10.0, 25.0):
        r_obs = _rotate(rng, r, e)
        d = np.array([cloud_distance_deg(u[i:i + 1], r_obs[i], 60.0)[0] for i in range(len(u))])
        assert np.all(d <= e * (1 + 1e-6))
        if e >= 10:  # some perturbed truths leave the exact cloud (most stay: clouds are wide)
            assert (d > 0).any()


def test_distance_is_finite_exactly_on_the_widened_cloud():
    g = make_elbow_grid(spacing_deg=10.0)
    _, r = _postures(6, 20)
    d = cloud_distance_deg(g, r, 90.0)
    assert np.all(d[exact_cloud(g, r)] == 0.0)
    assert np.all(np.isfinite(d) == exact_cloud(g, r, 90.0))


def test_bad_soft_knobs_are_refused():
    g = make_elbow_grid(spacing_deg=10.0)
    _, r = _postures(7, 2)
    with pytest.raises(ConfigError, match="width_deg"):
        soft_cloud(g, r, -1.0)
    with pytest.raises(ConfigError, match="cutoff_widths"):
        soft_cloud(g, r, 1.0, cutoff_widths=0.0)
    with pytest.raises(ConfigError, match="tolerance_deg"):
        soft_cloud(g, r, 50.0, cutoff_widths=4.0)  # support beyond 180 degrees
    for bad in ({"cloud_softness_deg": -1.0}, {"cloud_softness_deg": float("nan")},
                {"cloud_softness_cutoff": 0.1}, {"cloud_softness_deg": 5.0, "cloud_method": "lookup"},
                {"cloud_softness_deg": 50.0, "cloud_tolerance_deg": 40.0}):
        with pytest.raises(ConfigError, match="cloud_softness"):
            HmmKnobs(**bad)


# --- the HMM with per-step weights ---------------------------------------------------------


def test_problem_validates_and_broadcasts_the_step_weights():
    rng = np.random.default_rng(0)
    p = synthetic_problem(rng, n_points=20, n_steps=6, empty_prob=0.3)
    assert p.step_log_weight is None
    np.testing.assert_array_equal(p.step_log_priors(), np.broadcast_to(p.point_log_prior(), (6, 20)))
    allowed = p.allowed.copy()
    allowed[2] = False  # becomes the whole grid: its weights must become 0
    lw = np.where(allowed, -1.5, -np.inf)
    q = make_problem(p.points, allowed, p.accel, p.dt, p.v_max, p.sigma_accel, p.log_prior,
                     p.prior_weight, step_log_weight=lw)
    assert 2 in q.empty_steps
    np.testing.assert_array_equal(q.step_log_weight[2], 0.0)
    np.testing.assert_allclose(q.step_log_priors()[q.allowed], (p.point_log_prior()[None, :]
                                                                + q.step_log_weight)[q.allowed])
    with pytest.raises(ValueError, match="step_log_priors"):
        q.point_log_prior()
    bad = lw.copy()
    bad[0, np.flatnonzero(allowed[0])[0]] = -np.inf
    with pytest.raises(ValueError, match="-inf at allowed"):
        make_problem(p.points, allowed, p.accel, p.dt, p.v_max, p.sigma_accel, step_log_weight=bad)
    with pytest.raises(ValueError, match="shape"):
        make_problem(p.points, allowed, p.accel, p.dt, p.v_max, p.sigma_accel,
                     step_log_weight=lw[:-1])
    with pytest.raises(ValueError, match="NaN"):
        make_problem(p.points, allowed, p.accel, p.dt, p.v_max, p.sigma_accel,
                     step_log_weight=np.full_like(lw, np.nan))
    np.testing.assert_array_equal(truncated(q, 3).step_log_weight, q.step_log_weight[:4])


@pytest.mark.parametrize("seed", range(6))
def test_decoders_find_the_brute_force_optimum_of_soft_problems(seed):
    p = _tiny_soft(seed)
    scored = [(path, _brute_score(p, path)) for path, _ in scored_paths(p)]
    for path, s in scored:
        assert path_score(p, path) == pytest.approx(s, abs=1e-9)
    best_path, best = max(scored, key=lambda ps: ps[1])
    # The weights change the answer on some of these problems (else the test proves little).
    for dec in (viterbi_reference(p), viterbi_fast(p), beam_search(p, 10**6)):
        assert dec.score == pytest.approx(best, abs=1e-9)
        np.testing.assert_array_equal(dec.path, best_path)
    path, _ = decode_online(p, lag=p.n_steps)
    np.testing.assert_array_equal(path, best_path)


def test_the_weights_matter_on_the_tiny_problems():
    changed = 0
    for seed in range(6):
        p = _tiny_soft(seed)
        hard = make_problem(p.points, p.allowed, p.accel, p.dt, p.v_max, p.sigma_accel,
                            log_prior=p.log_prior, prior_weight=p.prior_weight)
        changed += not np.array_equal(viterbi_reference(p).path, viterbi_reference(hard).path)
    assert changed >= 2


def test_smoother_marginals_of_a_soft_problem_match_brute_force():
    p = _tiny_soft(300, n_points=9, n_steps=5)
    paths = list(scored_paths(p))
    scores = np.array([_brute_score(p, path) for path, _ in paths])
    w = np.exp(scores - scores.max())
    w /= w.sum()
    for ours in (smooth(p), smooth(p, reference=True)):
        for k in range(p.n_steps):
            idx = list(p.step_indices(k))
            expect = np.zeros(len(idx))
            for (path, _), wi in zip(paths, w):
                expect[idx.index(path[k])] += wi
            np.testing.assert_allclose(ours[k], expect, atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("scale", [0.5, 30.0])
def test_fast_decoders_are_exact_on_random_soft_problems(seed, scale):
    rng = np.random.default_rng(40 + seed)
    p = _soften(synthetic_problem(rng, n_points=250, n_steps=14, cap=0.4, jump_prob=0.1,
                                  empty_prob=0.1), rng, scale)
    ref = viterbi_reference(p)
    for dec in (viterbi_fast(p), viterbi_fast(p, memory_budget_bytes=1), beam_search(p, 10**9)):
        np.testing.assert_array_equal(dec.path, ref.path)
        assert dec.score == ref.score  # bit for bit, as without weights
        assert dec.resets == ref.resets
    path, _ = decode_online(p, lag=p.n_steps)
    np.testing.assert_array_equal(path, ref.path)
    assert path_score(p, ref.path) == pytest.approx(ref.score, abs=1e-9 * abs(ref.score)) or ref.resets
    for a, b in zip(smooth(p), smooth(p, reference=True)):
        np.testing.assert_allclose(a, b, atol=1e-10)
    lagged, _ = smooth_online(p, lag=3)
    for k in (5, 9):
        np.testing.assert_allclose(lagged[k - 3], smooth(truncated(p, k))[k - 3], atol=1e-10)


@pytest.mark.parametrize("leaf,l2_min", [(4, 0), (9, 2)])
def test_pruning_stays_exact_with_strong_step_weights_and_small_leaves(monkeypatch, leaf, l2_min):
    # Small leaves reach many blocks and the sub-block test; weights of tens of nats per point
    # would break any pruning that compared scores after adding them.
    monkeypatch.setattr(hmm_fast, "LEAF", leaf)
    monkeypatch.setattr(hmm_fast, "L2_MIN", l2_min)
    for seed in range(3):
        rng = np.random.default_rng(70 + seed)
        p = _soften(synthetic_problem(rng, n_points=300, n_steps=10, cap=0.5), rng, 40.0)
        ref, fast = viterbi_reference(p), viterbi_fast(p)
        np.testing.assert_array_equal(fast.path, ref.path)
        assert fast.score == ref.score


# --- estimators: zero-width limit equal to the hard cloud, and the soft cloud in use ----------


@pytest.fixture(scope="module")
def noisy_view():
    """A 4-s free-form trace seen through an oracle orientation with 8 degrees of error."""
    from test_observation import analytic_trace, with_oracle

    trace = analytic_trace(duration_s=4.0, seed=2, amp_scale=1.6)
    return trace, with_oracle(trace, noise_deg=8.0, seed=3)


def _estimators():
    from armtrak_bench.estimators.averaging import Averaging
    from armtrak_bench.estimators.beam_search import BeamSearch
    from armtrak_bench.estimators.fixed_lag_viterbi import FixedLagViterbi
    from armtrak_bench.estimators.particle_filter import ParticleFilter
    from armtrak_bench.estimators.particle_filter_joint import JointParticleFilter
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    kw = {"grid_spacing_cm": 6.0}
    return [Averaging(**kw), Viterbi(**kw), FixedLagViterbi(**kw), BeamSearch(**kw), Smoother(**kw),
            Smoother(lag_steps=3, **kw), ParticleFilter(particles=300, **kw),
            JointParticleFilter(particles=300, **kw)]


def test_every_cloud_estimator_at_a_tiny_width_equals_the_hard_cloud(noisy_view):
    from dataclasses import replace

    _, view = noisy_view
    for est in _estimators():
        hard = est.estimate(view, np.random.default_rng(0))
        tiny = replace(est, cloud_softness_deg=TINY_WIDTH).estimate(view, np.random.default_rng(0))
        np.testing.assert_array_equal(tiny.elbow, hard.elbow, err_msg=est.name)
        np.testing.assert_array_equal(tiny.wrist, hard.wrist, err_msg=est.name)
        if "score" in hard.info:
            assert tiny.info["score"] == hard.info["score"], est.name


def test_hmm_problem_at_a_tiny_width_is_the_hard_problem(noisy_view):
    _, view = noisy_view
    for tol in (0.0, 10.0):
        hard, _, _ = HmmKnobs(grid_spacing_cm=6.0, cloud_tolerance_deg=tol).build_problem(view)
        tiny, _, _ = HmmKnobs(grid_spacing_cm=6.0, cloud_tolerance_deg=tol,
                              cloud_softness_deg=TINY_WIDTH).build_problem(view)
        np.testing.assert_array_equal(tiny.allowed, hard.allowed)
        assert tiny.empty_steps == hard.empty_steps
        np.testing.assert_array_equal(tiny.step_log_weight, 0.0)
        a, b = viterbi_reference(hard), viterbi_reference(tiny)
        np.testing.assert_array_equal(a.path, b.path)
        assert a.score == b.score


def test_soft_estimators_use_the_membership(noisy_view):
    from dataclasses import replace

    trace, view = noisy_view
    problem, obs, grid = HmmKnobs(grid_spacing_cm=6.0, cloud_softness_deg=5.0).build_problem(view)
    soft = soft_cloud(grid, obs.r_watch, 5.0)
    ok = ~np.isin(np.arange(problem.n_steps), problem.empty_steps)
    np.testing.assert_array_equal(problem.allowed[ok], soft.mask[ok])
    np.testing.assert_array_equal(problem.step_log_weight[ok][soft.mask[ok]],
                                  soft.log_weight[ok][soft.mask[ok]])
    assert (problem.step_log_weight < 0).any()
    # Averaging: the membership-weighted centroid of the support, step by step.
    from armtrak_bench.estimators.averaging import Averaging

    est = Averaging(grid_spacing_cm=6.0, cloud_softness_deg=5.0).estimate(view, np.random.default_rng(0))
    pts = grid.points(trace.arm.upper_arm)
    w = np.exp(soft.log_weight)
    k = np.flatnonzero(soft.mask.any(axis=1))[:5]
    np.testing.assert_allclose(est.elbow[k], (w[k] @ pts) / w[k].sum(axis=1, keepdims=True),
                               atol=1e-12)
    changed = set()
    for e in _estimators():
        out = replace(e, cloud_softness_deg=5.0).estimate(view, np.random.default_rng(0))
        assert np.all(np.isfinite(out.elbow)), e.name
        if not np.array_equal(out.elbow, e.estimate(view, np.random.default_rng(0)).elbow):
            changed.add(e.name)
    assert {"averaging", "smoother", "particle_filter"} <= changed, changed


def test_sweep_settings_parse_and_the_summary_picks_on_training_users():
    from armtrak_bench.reporting.soft_sweep import family, setting_knobs, summary_table

    assert setting_knobs("hard") == {}
    assert setting_knobs("t25") == {"cloud_tolerance_deg": 25.0}
    assert setting_knobs("w6") == {"cloud_softness_deg": 6.0}
    assert setting_knobs("t10_w5") == {"cloud_tolerance_deg": 10.0, "cloud_softness_deg": 5.0}
    assert [family(s) for s in ("hard", "t3", "w3", "t1_w2")] == ["hard", "tolerance", "soft", "soft"]
    with pytest.raises(ConfigError, match="settings"):
        setting_knobs("soft")

    def row(setting, train, test):
        return {"estimator": "e", "setting": setting, "train_elbow_median": train,
                **{f"test_{j}_{q}": test for j in ("elbow", "wrist") for q in ("median", "p90")}}

    # The held-out numbers never decide: w6 is better held out, w3 on training.
    table = summary_table({"d": [row("hard", 5.0, 9.0), row("t10", 6.0, 1.0), row("w3", 4.0, 8.0),
                                 row("w6", 4.5, 2.0)]})
    line = table.splitlines()[-1]
    assert "t10: 1.0" in line and "w3: 8.0" in line and "w6" not in line


def test_paired_bootstrap_of_two_settings():
    from armtrak_bench.reporting.soft_sweep import paired_bootstrap

    rng = np.random.default_rng(0)
    base = [rng.uniform(5, 20, 12) for _ in range(30)]

    def rows(shift):
        return {"estimator": "e", "setting": f"s{shift}",
                "traces": [{"trace_id": str(i), "part": "test", "elbow_cm": list(e),
                            "wrist_cm": list(e + shift)} for i, e in enumerate(base)]
                + [{"trace_id": "x", "part": "train", "elbow_cm": [99.0], "wrist_cm": [99.0]}]}

    a, b = rows(0), rows(2)
    b["traces"] = [{**t, "elbow_cm": [v - 1.0 for v in t["elbow_cm"]]} for t in b["traces"]]
    out = paired_bootstrap([a, b], "e", "s0", "s2", joint="elbow", n_boot=300)
    # Every held-out step is 1 cm lower: the difference is exactly -1 in every resample.
    assert out["diff_cm"] == pytest.approx(-1.0) and out["ci95_cm"] == pytest.approx([-1.0, -1.0])
    assert out["traces"] == 30 and out["share_b_better"] == 1.0
    out = paired_bootstrap([a, b], "e", "s0", "s2", joint="wrist", n_boot=300)
    assert out["diff_cm"] == pytest.approx(2.0)
