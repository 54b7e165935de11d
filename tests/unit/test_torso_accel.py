"""The torso-aware observation model (armtrak_bench.hmm.torso_accel; docs/torso_model.md): the s-step
against least squares and a generic optimiser, the AR(1) precision against its closed-form
covariance, monotone ascent, the off switch, brute force over every path on tiny problems,
recovery of a known torso acceleration, and the Student-t ablation against brute force."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize

from armtrak_bench.hmm import torso_accel as ta
from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.problem import path_score, viterbi_reference
from armtrak_bench.hmm.family import synthetic_problem
from armtrak_bench.hmm.compiled import viterbi_fast
from tiny_hmm import allowed_paths, tiny_problem


def _prior(sigma=1.0, tau=0.5, dt=0.2):
    """The prior with time scale tau at step dt: phi = exp(-dt / tau)."""
    return ta.TorsoPrior(sigma=sigma, phi=float(np.exp(-dt / tau)))


def _tiny(seed, n_points=10, n_steps=5, prior=True):
    """A small problem without lattice restarts (every path is scored the same way)."""
    return tiny_problem(seed, n_points, n_steps, prior=prior)


# -- the prior and the s-step ----------------------------------------------------------------

@pytest.mark.parametrize("n,phi", [(1, 0.6), (2, 0.6), (7, 0.6), (7, -0.5), (5, 0.0)])
def test_ar1_precision_inverts_the_ar1_covariance(n, phi):
    # Closed form of a stationary AR(1): Cov[s_i, s_j] = sigma^2 phi^|i-j|.
    sigma = 1.3
    cov = sigma**2 * phi ** np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    np.testing.assert_allclose(ta.ar1_precision_dense(n, sigma, phi) @ cov, np.eye(n), atol=1e-12)


def test_torso_log_prior_is_the_quadratic_form():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(9, 3))
    prior = _prior(0.8, 0.7)
    q = ta.ar1_precision_dense(9, prior.sigma, prior.phi)
    assert ta.torso_log_prior(s, prior) == pytest.approx(-0.5 * np.einsum("ia,ij,ja->", s, q, s), rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_s_step_is_the_least_squares_solution(seed):
    rng = np.random.default_rng(seed)
    n, sig = 12, 0.7
    prior = ta.TorsoPrior(sigma=rng.uniform(0.3, 3), phi=rng.uniform(-0.9, 0.95))
    r = rng.normal(size=(n, 3)) * 2
    s = ta.solve_torso(r, sig, prior)
    # Independent: stack |(r - s) / sig|^2 + |L^T s|^2 with Q = L L^T and solve with lstsq.
    chol = np.linalg.cholesky(ta.ar1_precision_dense(n, prior.sigma, prior.phi))
    a = np.vstack([np.eye(n) / sig, chol.T])
    b = np.vstack([r / sig, np.zeros((n, 3))])
    np.testing.assert_allclose(s, np.linalg.lstsq(a, b, rcond=None)[0], atol=1e-10)


def test_s_step_maximises_the_joint_objective_for_a_fixed_path():
    p = _tiny(3)
    prior = _prior(1.5, 0.6)
    path = viterbi_reference(p).path
    s = ta.best_torso_for_path(p, path, prior)
    f = lambda x: -ta.joint_objective(p, path, x.reshape(-1, 3), prior)  # noqa: E731
    res = minimize(f, np.zeros(s.size), method="BFGS", options={"gtol": 1e-10})
    np.testing.assert_allclose(s.ravel(), res.x, atol=1e-5)
    assert ta.joint_objective(p, path, s, prior) >= -res.fun - 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_profiled_objective_is_the_marginal_model(seed):
    # max_s J(path, s) = -r^T (sigma^2 I + Q^-1)^-1 r / 2 + prior terms: s integrated out gives the
    # structured residual covariance, up to a path-independent constant (docs/torso_model.md).
    p = _tiny(seed)
    prior = _prior(1.2, 0.8)
    for path in list(allowed_paths(p))[:20]:
        r = p.accel[1:-1] - ta.path_accel(p.points, path, p.dt)
        n = r.shape[0]
        cov = p.sigma_accel**2 * np.eye(n) + np.linalg.inv(ta.ar1_precision_dense(n, prior.sigma, prior.phi))
        marginal = -0.5 * np.einsum("ia,ij,ja->", r, np.linalg.inv(cov), r) \
            + p.point_log_prior()[path].sum()
        assert ta.profiled_objective(p, path, prior) == pytest.approx(marginal, rel=1e-9, abs=1e-9)


# -- the alternation (joint MAP) -------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_joint_objective_never_decreases(seed):
    p = synthetic_problem(np.random.default_rng(seed), n_points=60, n_steps=14, accel_scale=3.0)
    prior = _prior(2.0, 0.6) if seed % 2 else ta.TorsoPrior(sigma=2.0, phi=-0.5)
    fit = ta.alternate_viterbi(p, viterbi_reference, prior, iterations=8)
    h = np.array([x for x in fit.objective if np.isfinite(x)])
    if not viterbi_reference(p).resets:
        assert len(h) == len(fit.objective)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h[:-1]).max()), h
    assert fit.iterations >= 1


@pytest.mark.parametrize("seed", range(4))
def test_fast_decoder_gives_the_reference_alternation(seed):
    p = synthetic_problem(np.random.default_rng(seed), n_points=80, n_steps=20)
    prior = _prior(1.0, 0.5)
    ref = ta.alternate_viterbi(p, viterbi_reference, prior, iterations=5)
    fast = ta.alternate_viterbi(p, viterbi_fast, prior, iterations=5)
    np.testing.assert_array_equal(ref.decoded.path, fast.decoded.path)
    np.testing.assert_allclose(ref.s, fast.s, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_a_vanishing_torso_prior_gives_todays_path(seed):
    p = synthetic_problem(np.random.default_rng(seed), n_points=60, n_steps=14)
    fit = ta.alternate_viterbi(p, viterbi_reference, _prior(sigma=1e-7), iterations=3)
    np.testing.assert_array_equal(fit.decoded.path, viterbi_reference(p).path)
    assert np.abs(fit.s).max() < 1e-10


@pytest.mark.parametrize("seed", range(8))
def test_alternation_against_brute_force_over_every_path(seed):
    p = _tiny(seed, n_points=9, n_steps=5)
    prior = _prior(1.5, 0.5) if seed % 2 else ta.TorsoPrior(sigma=1.5, phi=-0.6)
    fit = ta.alternate_viterbi(p, viterbi_reference, prior, iterations=20)
    ours = ta.joint_objective(p, fit.decoded.path, fit.s, prior)
    paths = list(allowed_paths(p))
    profiled = np.array([ta.profiled_objective(p, q, prior) for q in paths])
    assert profiled.max() >= ours - 1e-9  # nothing beats the global optimum
    # Ours is a block-coordinate maximum: its s is the best for its path, and its path is the
    # best for its s over every path (brute force, not the decoder).
    assert ours == pytest.approx(ta.profiled_objective(p, fit.decoded.path, prior), rel=1e-9, abs=1e-9)
    best_for_s = max(ta.joint_objective(p, q, fit.s, prior) for q in paths)
    assert ours == pytest.approx(best_for_s, rel=1e-9, abs=1e-9)


def test_alternation_finds_the_global_optimum_when_the_torso_is_weak():
    # Provable case: the profiled objective is today's score plus a gain in [0, bound]; if today's
    # best path leads every other by more than the bound, it is the global optimum, the first
    # decode finds it and the ascent can only move to a path that ties it.
    prior = _prior(0.005, 0.5)
    checked = 0
    for seed in range(8):
        p = _tiny(seed, n_points=9, n_steps=5)
        paths = list(allowed_paths(p))
        today = np.sort([path_score(p, q) for q in paths])
        rmax = max(np.sum((p.accel[1:-1] - ta.path_accel(p.points, q, p.dt)) ** 2) for q in paths)
        # Largest s-gain of any path: |r|^2 lambda_max(Q^-1) / (2 sigma^4), lambda_max of the
        # AR(1) covariance <= sigma_s^2 (1 + |phi|) / (1 - |phi|).
        bound = prior.sigma**2 * (1 + abs(prior.phi)) / (1 - abs(prior.phi)) * rmax / (2 * p.sigma_accel**4)
        if len(today) > 1 and today[-1] - today[-2] <= bound:
            continue
        fit = ta.alternate_viterbi(p, viterbi_reference, prior, iterations=20)
        best = max(ta.profiled_objective(p, q, prior) for q in paths)
        assert ta.joint_objective(p, fit.decoded.path, fit.s, prior) == pytest.approx(best, rel=1e-12)
        checked += 1
    assert checked >= 4, f"only {checked} of 8 problems had a lead over the bound"


@pytest.mark.parametrize("seed", range(4))
def test_em_then_viterbi_ascends_from_the_em_torso(seed):
    p = _tiny(seed, n_points=10, n_steps=6)
    prior = _prior(2.0, 0.6)
    fit = ta.em_then_viterbi(p, viterbi_reference, prior, iterations=10)
    h = np.array(fit.objective)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h).max()), h
    # The end is a block-coordinate maximum (brute force over every path).
    paths = list(allowed_paths(p))
    ours = ta.joint_objective(p, fit.decoded.path, fit.s, prior)
    assert ours == pytest.approx(max(ta.joint_objective(p, q, fit.s, prior) for q in paths), rel=1e-9)
    assert max(ta.profiled_objective(p, q, prior) for q in paths) >= ours - 1e-9


def test_a_known_torso_acceleration_is_recovered():
    # Observation = the arm's acceleration along a feasible path + a smooth torso acceleration
    # (an AR(1) sample of the prior) + small noise: the model recovers most of the torso's part.
    rng = np.random.default_rng(5)
    base = synthetic_problem(rng, n_points=600, n_steps=40, cap=0.1, sigma=0.7, prior=False)
    truth = viterbi_reference(base).path
    prior = _prior(sigma=2.0, tau=1.0)
    n = base.n_steps - 2
    s_true = np.zeros((n, 3))
    s_true[0] = prior.sigma * rng.normal(size=3)
    for k in range(1, n):
        s_true[k] = prior.phi * s_true[k - 1] + np.sqrt(1 - prior.phi**2) * prior.sigma * rng.normal(size=3)
    accel = base.accel.copy()
    accel[1:-1] = ta.path_accel(base.points, truth, base.dt) + s_true + 0.1 * rng.normal(size=(n, 3))
    p = dataclasses.replace(base, accel=accel)
    fit = ta.alternate_viterbi(p, viterbi_reference, prior, iterations=20)
    err = np.sqrt(np.mean((fit.s - s_true) ** 2))
    # Most of it: the error is under half the torso's rms (over 75% of its energy explained).
    # Not all: MAP shrinks s, and a wide cloud lets a wrong path absorb part of it.
    assert err < 0.5 * np.sqrt(np.mean(s_true**2)), (err, np.sqrt(np.mean(s_true**2)))
    em = ta.em_smoother(p, ta.smoother_posterior_means, prior, iterations=20)
    assert np.sqrt(np.mean((em.s - s_true) ** 2)) < 0.5 * np.sqrt(np.mean(s_true**2))


# -- the smoother's EM -----------------------------------------------------------------------

def _brute_posterior(p):
    paths = list(allowed_paths(p))
    scores = np.array([path_score(p, q) for q in paths])
    w = np.exp(scores - scores.max())
    log_z = scores.max() + np.log(w.sum())
    w /= w.sum()
    means = np.einsum("m,mtd->td", w, np.array([p.points[q] for q in paths]))
    return means, log_z


@pytest.mark.parametrize("seed", range(3))
def test_e_step_against_brute_force(seed):
    p = _tiny(seed)
    means, log_z = ta.smoother_posterior_means(p)
    want_means, want_z = _brute_posterior(p)
    np.testing.assert_allclose(means, want_means, atol=1e-9)
    assert log_z == pytest.approx(want_z, rel=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_em_never_decreases_the_marginal_posterior_of_s(seed):
    p = _tiny(seed, n_points=10, n_steps=6)
    prior = _prior(2.0, 0.6) if seed % 2 else ta.TorsoPrior(sigma=2.0, phi=-0.5)
    fit = ta.em_smoother(p, _brute_posterior, prior, iterations=10)
    h = np.array(fit.objective)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h).max()), h
    # The objective is log p(s | a) up to a constant: check its last value by brute force.
    _, log_z = _brute_posterior(fit.problem)
    assert h[-1] == pytest.approx(log_z + ta.torso_log_prior(fit.s, prior), rel=1e-9)


def test_em_with_the_project_smoother_matches_brute_force_em():
    p = _tiny(1, n_points=10, n_steps=6)
    prior = _prior(2.0, 0.6)
    a = ta.em_smoother(p, ta.smoother_posterior_means, prior, iterations=5, tol=0)
    b = ta.em_smoother(p, _brute_posterior, prior, iterations=5, tol=0)
    np.testing.assert_allclose(a.s, b.s, atol=1e-8)
    np.testing.assert_allclose(a.objective, b.objective, rtol=1e-9)


# -- the estimators ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def views():
    from test_observation import analytic_trace, with_oracle

    trace = analytic_trace(duration_s=3.0, seed=2, amp_scale=1.6)
    return trace, with_oracle(trace)


def test_off_is_exactly_today(views):
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    _, view = views
    for cls in (Viterbi, Smoother):
        a = cls().estimate(view, np.random.default_rng(0))
        b = cls(torso_accel_sigma=0.0, torso_step_corr=-0.5, torso_iterations=9).estimate(view, np.random.default_rng(0))
        np.testing.assert_array_equal(a.elbow, b.elbow)
        np.testing.assert_array_equal(a.wrist, b.wrist)


@pytest.mark.parametrize("mode", ["joint", "highpass"])
def test_estimators_run_the_model(views, mode):
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    trace, view = views
    for cls in (Viterbi, Smoother):
        est = cls(torso_accel_sigma=1.0, torso_mode=mode).estimate(view, np.random.default_rng(0))
        assert np.all(np.isfinite(est.elbow)) and est.info["torso_accel_rms"] > 0
        if mode == "joint":
            h = np.array(est.info["torso_objective"])
            assert np.all(np.diff(h[np.isfinite(h)]) >= -1e-6 * np.abs(h[np.isfinite(h)]).max())


def test_viterbi_estimator_reference_and_fast_agree_with_the_torso_model(views):
    from armtrak_bench.estimators.viterbi import Viterbi

    _, view = views
    a = Viterbi(decoder="reference", torso_accel_sigma=1.0).estimate(view, np.random.default_rng(0))
    b = Viterbi(decoder="fast", torso_accel_sigma=1.0).estimate(view, np.random.default_rng(0))
    np.testing.assert_array_equal(a.elbow, b.elbow)


def test_knobs_are_validated():
    from armtrak_bench.estimators.fixed_lag_viterbi import FixedLagViterbi
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    for bad in ({"torso_accel_sigma": -1.0}, {"torso_step_corr": 1.0}, {"torso_step_corr": -2.0}, {"torso_iterations": -1},
                {"torso_iterations": 1.5}, {"torso_mode": "magic"}):
        with pytest.raises(ConfigError):
            Viterbi(**bad)
    with pytest.raises(ConfigError, match="offline"):
        Smoother(torso_accel_sigma=1.0, lag_steps=3)
    with pytest.raises(ConfigError, match="only wired"):
        FixedLagViterbi(torso_accel_sigma=1.0)


# -- the Student-t ablation --------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_student_t_decoder_against_brute_force(seed):
    p = _tiny(seed)
    nu = 2.0
    dec = ta.viterbi_student_t(p, nu)
    best = max(ta.student_t_path_score(p, q, nu) for q in allowed_paths(p))
    assert dec.score == pytest.approx(best, rel=1e-9)
    assert ta.student_t_path_score(p, dec.path, nu) == pytest.approx(best, rel=1e-9)


def test_student_t_tends_to_the_gaussian():
    p = synthetic_problem(np.random.default_rng(2), n_points=60, n_steps=14)
    np.testing.assert_array_equal(ta.viterbi_student_t(p, 1e9).path, viterbi_reference(p).path)
