"""Probabilistic scores (issue 17): each score against a closed form on a Gaussian posterior, the
posterior contract of every estimator that declares one, and NaN for estimators without one."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from armtrak_bench.evaluation import scoring as S
from armtrak_bench.errors import DataError
from armtrak_bench.evaluation.metrics import METRICS, TraceRun, compute_metrics, pooled_aggregates
from armtrak_bench.types import Estimates, Posterior, PosteriorBuilder, thin_support


def _gauss(rng, k, s_pts, mu, sd):
    return mu[:, None, :] + sd * rng.standard_normal((k, s_pts, 3))


def _noncentral_mean_dist(lam, sd):
    """E|X - y| for X ~ N(mu, sd^2 I_3), |y - mu| = lam * sd (mean of a noncentral chi, 3 dof)."""
    if lam == 0:
        return sd * 2 * math.sqrt(2 / math.pi)
    return sd * (math.sqrt(2 / math.pi) * math.exp(-lam**2 / 2) + (lam + 1 / lam) * math.erf(lam / math.sqrt(2)))


def test_energy_score_hand_computed_two_points():
    x = np.array([[[0.0, 0, 0], [2.0, 0, 0]]])
    w = np.array([[0.25, 0.75]])
    y = np.array([[0.0, 1.0, 0.0]])
    # E|X - y| = 0.25 * 1 + 0.75 * sqrt(5); E|X - X'| = 2 * 0.25 * 0.75 * 2
    want = 0.25 + 0.75 * math.sqrt(5) - 0.5 * (2 * 0.25 * 0.75 * 2)
    assert S.energy_score(x, w, y)[0] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("lam", [0.0, 0.7, 2.5])
def test_energy_score_of_gaussian_samples_matches_closed_form(lam):
    rng = np.random.default_rng(1)
    k, n, sd = 16, 1500, 2.0
    mu = rng.normal(0, 10, (k, 3))
    x = _gauss(rng, k, n, mu, sd)
    w = np.full((k, n), 1.0 / n)
    d = rng.normal(size=(k, 3))
    y = mu + lam * sd * d / np.linalg.norm(d, axis=1, keepdims=True)
    # ES = E|X - y| - 1/2 E|X - X'|, X - X' ~ N(0, 2 sd^2 I): E|X - X'| = 4 sd / sqrt(pi)
    want = _noncentral_mean_dist(lam, sd) - 2 * sd / math.sqrt(math.pi)
    got = S.energy_score(x, w, y)
    # Monte Carlo error of a 1500-sample ES, averaged over 16 steps: well under 1% of sd.
    assert got.mean() == pytest.approx(want, abs=0.02 * sd)


def test_calibrated_gaussian_covers_at_nominal_and_overconfident_one_does_not():
    rng = np.random.default_rng(2)
    k, n, sd = 3000, 300, 3.0
    mu = rng.normal(0, 20, (k, 3))
    truth = mu + sd * rng.standard_normal((k, 3))
    w = np.full((k, n), 1.0 / n)
    cal = S.score_joint(_gauss(rng, k, n, mu, sd) / 100, w, mu / 100, truth / 100, 0.01)
    tight = S.score_joint(_gauss(rng, k, n, mu, sd / 2) / 100, w, mu / 100, truth / 100, 0.01)
    summ = S.summarise({"elbow": cal, "wrist": cal}, levels=(0.5, 0.9))
    # Binomial std of a coverage over 3000 steps: <= 0.009; 0.035 is ~4 std.
    assert summ["elbow_cov50"] == pytest.approx(0.5, abs=0.035)
    assert summ["elbow_cov90"] == pytest.approx(0.9, abs=0.035)
    assert summ["elbow_calib_ratio"] == pytest.approx(1.0, abs=0.05)
    over = S.summarise({"elbow": tight, "wrist": tight})
    assert over["elbow_cov90"] < 0.6 and over["elbow_calib_ratio"] > 1.8


def test_credible_radius_and_spread_match_chi_distribution():
    rng = np.random.default_rng(3)
    k, n, sd = 200, 2000, 1.5
    mu = np.zeros((k, 3))
    sc = S.score_joint(_gauss(rng, k, n, mu, sd) / 100, np.full((k, n), 1 / n), mu / 100, mu / 100, 0.01)
    assert sc.radius50_cm.mean() == pytest.approx(sd * math.sqrt(stats.chi2.ppf(0.5, 3)), rel=0.01)
    assert sc.radius90_cm.mean() == pytest.approx(sd * math.sqrt(stats.chi2.ppf(0.9, 3)), rel=0.01)
    assert sc.spread_cm.mean() == pytest.approx(sd * 2 * math.sqrt(2 / math.pi), rel=0.01)


def test_credible_radius_on_discrete_support():
    dist = np.array([[3.0, 1.0, 2.0, 4.0]])
    w = np.array([[0.1, 0.4, 0.3, 0.2]])
    assert S.credible_radius(dist, w, 0.4)[0] == 1.0  # exactly 0.4 within r = 1
    assert S.credible_radius(dist, w, 0.5)[0] == 2.0
    assert S.credible_radius(dist, w, 0.9)[0] == 4.0
    # u < alpha <=> covered: truth at distance 2 has 0.4 strictly inside
    assert S.mass_inside(dist, w, np.array([2.0]))[0] == pytest.approx(0.4)


def test_log_score_of_one_point_is_the_gaussian_log_density():
    h = 0.7
    y = np.array([[0.3, -0.2, 1.1]])
    got = S.log_score(np.zeros((1, 1, 3)), np.ones((1, 1)), y, h)[0]
    assert got == pytest.approx(-stats.multivariate_normal(np.zeros(3), h**2 * np.eye(3)).logpdf(y[0]), rel=1e-12)


def test_log_score_of_gaussian_kde_approaches_convolved_density():
    rng = np.random.default_rng(4)
    k, n, sd, h = 50, 4000, 2.0, 1.0
    mu = np.zeros((k, 3))
    y = rng.normal(0, 1.5, (k, 3))
    got = S.log_score(_gauss(rng, k, n, mu, sd), np.full((k, n), 1 / n), y, h)
    # A Gaussian KDE of N(0, sd^2) samples with kernel N(0, h^2) estimates N(0, (sd^2 + h^2) I).
    want = -stats.multivariate_normal(np.zeros(3), (sd**2 + h**2) * np.eye(3)).logpdf(y)
    assert np.mean(got - want) == pytest.approx(0.0, abs=0.02)


def test_posterior_rejects_unnormalised_or_bad_shapes():
    e = np.zeros((2, 3, 3))
    with pytest.raises(DataError, match="sums to"):
        Posterior(elbow=e, weight=np.full((2, 3), 0.5), kind="cloud", bandwidth_m=0.04, forearm=np.zeros((2, 3)))
    with pytest.raises(DataError, match="shape"):
        Posterior(elbow=e, weight=np.full((2, 2), 0.5), kind="cloud", bandwidth_m=0.04, forearm=np.zeros((2, 3)))
    p = Posterior(elbow=e, weight=np.full((2, 3), 1 / 3), kind="cloud", bandwidth_m=0.04, forearm=np.zeros((2, 3)))
    with pytest.raises(DataError, match="posterior"):
        Estimates(t=np.arange(3.0), elbow=np.zeros((3, 3)), wrist=np.zeros((3, 3)), emitted_at=np.arange(3.0),
                  posterior=p)


def test_thinning_top_keeps_heaviest_and_systematic_keeps_the_mean():
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(5000, 3))
    w = rng.random(5000)
    p, tw, src = thin_support(pts, w, 10, "top")
    assert set(src) == set(np.argsort(-w)[:10]) and tw.sum() == pytest.approx(1.0)
    p, tw, src = thin_support(pts, w, 1000, "systematic")
    assert tw.sum() == pytest.approx(1.0) and len(tw) <= 1000
    # Systematic sampling: each point gets floor or ceil of cap * w of the cap evenly spaced draws.
    cap_w = 1000 * w / w.sum()
    got = np.zeros(5000)
    got[src] = np.round(tw * 1000)
    assert np.all((got >= np.floor(cap_w)) & (got <= np.ceil(cap_w)))
    # Equal weights sorted by position (what systematic resampling leaves): 'systematic' spreads
    # over all of them, where 'top' would take the first ones.
    pts_sorted = np.sort(pts, axis=0)
    p, tw, _ = thin_support(pts_sorted, np.ones(5000), 256, "systematic")
    assert abs(tw @ p[:, 0] - pts_sorted[:, 0].mean()) < 0.02


def test_builder_trims_padding_and_copies_rows():
    b = PosteriorBuilder(3, 8)
    b.set(0, np.eye(3), np.array([1.0, 2.0, 1.0]))
    b.copy_row(1, 0)
    b.set(2, np.eye(3)[:2], np.ones(2))
    post = b.build("cloud", 0.04, forearm=np.zeros((3, 3)))
    assert post.elbow.shape == (3, 3, 3) and np.allclose(post.weight.sum(axis=1), 1)
    assert np.array_equal(post.weight[0], post.weight[1])


# ---------------------------------------------------------------------------------------------
# Estimators

@pytest.fixture(scope="module")
def blind_and_truth():
    from armtrak_bench.datasets.simulated import SimulatedDataset
    from armtrak_bench.orientation.sources import OracleOrientation

    ds = SimulatedDataset(name="t_scoring", n_users=1, sessions=("free_form",), free_form_s=8.0, seed=3,
                          cache=False)
    tr = ds.load(ds.trace_ids()[0])
    view = OracleOrientation().torso_view(tr, np.random.default_rng(0))
    return tr, tr.without_truth().with_torso(view)


def _posterior_estimators():
    from armtrak_bench.estimators.averaging import Averaging
    from armtrak_bench.estimators.beam_search import BeamSearch
    from armtrak_bench.estimators.particle_filter import ParticleFilter
    from armtrak_bench.estimators.particle_filter_joint import JointParticleFilter
    from armtrak_bench.estimators.smoother import Smoother

    coarse = {"grid_spacing_cm": 10.0}
    return [Averaging(**coarse), ParticleFilter(particles=200, **coarse), JointParticleFilter(particles=200, **coarse),
            BeamSearch(beam_width=30, **coarse), Smoother(**coarse), Smoother(lag_steps=3, **coarse)]


@pytest.mark.parametrize("est", _posterior_estimators(), ids=lambda e: f"{e.name}-{getattr(e, 'lag_steps', '')}")
def test_every_declared_posterior_is_normalised_finite_on_the_sphere(est, blind_and_truth):
    from armtrak_bench.arm.sphere_grid import make_elbow_grid

    trace, blind = blind_and_truth
    out = est.estimate(blind, np.random.default_rng(7))
    post = out.posterior
    assert post is not None and post.n_steps == len(out.t)
    assert np.all(np.isfinite(post.elbow)) and np.all(post.weight >= 0)
    assert np.allclose(post.weight.sum(axis=1, dtype=np.float64), 1.0, atol=1e-5)
    used = post.weight > 0
    radius = np.linalg.norm(post.elbow, axis=2)[used]
    assert np.allclose(radius, trace.arm.upper_arm, atol=1e-5)  # on the upper-arm sphere
    if post.kind != "particles":  # grid posteriors: every support point is a grid point
        grid = make_elbow_grid(spacing_cm=est.grid_spacing_cm, upper_arm_m=trace.arm.upper_arm)
        pts = grid.points(trace.arm.upper_arm)
        d = np.linalg.norm(post.elbow[used][:, None, :] - pts[None], axis=2).min(axis=1)
        assert d.max() < 1e-5
    forearm_len = np.linalg.norm(post.wrist() - post.elbow, axis=2)[used]
    assert np.allclose(forearm_len, trace.arm.forearm, atol=1e-4)
    # The posterior changes nothing else: same point estimates without it.
    bare = dataclasses.replace(est, posterior_support=0).estimate(blind, np.random.default_rng(7))
    assert bare.posterior is None
    assert np.array_equal(bare.elbow, out.elbow) and np.array_equal(bare.wrist, out.wrist)
    run = TraceRun(trace=trace, estimates=out, runtime_s=1.0)
    m = compute_metrics(run, METRICS)
    assert np.isfinite(m["elbow_energy_cm"]) and 0 <= m["wrist_cov90"] <= 1
    assert m["elbow_radius50_cm"] <= m["elbow_radius90_cm"]


def test_smoother_temperature_widens_the_posterior_only(blind_and_truth):
    from armtrak_bench.estimators.smoother import Smoother

    trace, blind = blind_and_truth
    base = Smoother(grid_spacing_cm=10.0).estimate(blind, np.random.default_rng(0))
    hot = Smoother(grid_spacing_cm=10.0, posterior_temperature=4.0).estimate(blind, np.random.default_rng(0))
    assert np.array_equal(base.elbow, hot.elbow)
    r = [compute_metrics(TraceRun(trace=trace, estimates=e, runtime_s=1.0), METRICS)["elbow_radius90_cm"]
         for e in (base, hot)]
    assert r[1] > r[0]


def test_estimator_without_posterior_scores_nan_and_keeps_point_metrics(blind_and_truth):
    from armtrak_bench.estimators.viterbi import Viterbi

    trace, blind = blind_and_truth
    out = Viterbi(grid_spacing_cm=10.0, decoder="reference").estimate(blind, np.random.default_rng(0))
    assert out.posterior is None
    run = TraceRun(trace=trace, estimates=out, runtime_s=1.0)
    m = compute_metrics(run, METRICS)
    assert np.isfinite(m["elbow_median_cm"])
    scores = [x for x in METRICS if x.needs_posterior]
    assert len(scores) == 16
    for metric in scores:
        assert metric.name not in m  # left out of the result document ...
        assert math.isnan(metric.compute(run))  # ... and NaN, never 0, if asked for
    agg = pooled_aggregates([run])
    assert "elbow_cov10" not in agg and "wrist_energy_cm" not in agg
    assert agg["elbow_median_cm"] == m["elbow_median_cm"]


def test_summary_table_has_nan_scores_for_estimators_without_posterior():
    from armtrak_bench.commands.cli import SUMMARY_COLUMNS, summary_frame

    doc = {"key": {"estimator": "viterbi", "dataset": "d", "orientation": "oracle", "seed": 0, "prior": "none",
                   "knob_hash": "h", "dataset_version": "v"}, "cell_id": "c",
           "aggregates": [{"session": "all", "n_traces": 1, "metrics": {"elbow_median_cm": 3.0}}]}
    df = summary_frame([(doc, True)])
    assert list(df.columns) == SUMMARY_COLUMNS
    assert df["elbow_median_cm"].iloc[0] == 3.0
    assert math.isnan(df["elbow_energy_cm"].iloc[0]) and math.isnan(df["wrist_cov90"].iloc[0])


def test_fit_temperature_picks_the_train_users_best_and_reports_held_out():
    from types import SimpleNamespace

    rng = np.random.default_rng(6)

    def run(cover_p):
        # u uniform on [0, 1] is calibrated; u scaled up is over-confident.
        u = np.clip(rng.random(2000) * cover_p, 0, 1)
        sc = S.StepScores(*(np.ones(2000) for _ in range(6)), error_cm=np.ones(2000))
        sc = dataclasses.replace(sc, u=u)
        return SimpleNamespace(scores={"elbow": sc, "wrist": sc})

    users = ["a", "b", "c", "d"]
    runs_by_t = {1.0: [run(2.0) for _ in users], 3.0: [run(1.0) for _ in users], 9.0: [run(0.5) for _ in users]}
    res = S.fit_temperature(runs_by_t, users, {"a", "b"})
    assert res["best_temperature"] == 3.0
    assert res["test_users"] == ["c", "d"]
    assert res["table"][3.0]["test"]["elbow_cov90"] == pytest.approx(0.9, abs=0.03)
