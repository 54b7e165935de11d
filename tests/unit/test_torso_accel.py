"""The torso-aware observation model (armtrak_bench.hmm.torso_accel; docs/torso_model.md): the s-step
against least squares and a generic optimiser, the AR(1) and AR(2) precisions against their
closed-form covariances, the per-trace Yule-Walker fit against a long sample, monotone ascent, the off switch, brute force over every path on tiny problems,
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


# A resonant AR(2) (phi^2 + 4 phi2 < 0: poles at 0.375 cycles per step, a 1.9 Hz gait at
# 5 Hz) on the vertical axis only: the second prior family every ascent test also runs.
AR2_Z = ta.TorsoPrior(sigma=1.5, phi=-1.1, phi2=-0.6, axes=(2,))


def _ar_cov(n, prior):
    """Stationary AR(2) covariance from the Yule-Walker recursion rho_k = phi rho_k-1 + phi2 rho_k-2
    (rho_0 = 1, rho_1 = phi / (1 - phi2)): independent of the chain-rule precision."""
    rho = [1.0, prior.phi / (1.0 - prior.phi2)]
    for _ in range(2, n):
        rho.append(prior.phi * rho[-1] + prior.phi2 * rho[-2])
    return prior.sigma**2 * np.array(rho)[np.abs(np.subtract.outer(np.arange(n), np.arange(n)))]


def _tiny(seed, n_points=10, n_steps=5, prior=True):
    """A small problem without lattice restarts (every path is scored the same way)."""
    return tiny_problem(seed, n_points, n_steps, prior=prior)


# -- the prior and the s-step ----------------------------------------------------------------

@pytest.mark.parametrize("n,phi", [(1, 0.6), (2, 0.6), (7, 0.6), (7, -0.5), (5, 0.0)])
def test_ar1_precision_inverts_the_ar1_covariance(n, phi):
    # Closed form of a stationary AR(1): Cov[s_i, s_j] = sigma^2 phi^|i-j|.
    sigma = 1.3
    cov = sigma**2 * phi ** np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    q = ta.precision_dense(n, ta.TorsoPrior(sigma=sigma, phi=phi))
    np.testing.assert_allclose(q @ cov, np.eye(n), atol=1e-12)
    if n > 1:  # and it is the AR(1)'s tridiagonal closed form
        c = sigma**2 * (1 - phi**2)
        want = np.diag(np.r_[1.0, np.full(n - 2, 1 + phi**2), 1.0]) / c
        want += (np.diag(np.full(n - 1, -phi), 1) + np.diag(np.full(n - 1, -phi), -1)) / c
        np.testing.assert_allclose(q, want, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 9])
@pytest.mark.parametrize("phi,phi2", [(-1.1, -0.6), (0.5, 0.3), (1.2, -0.5), (-0.2, -0.9), (0.0, 0.5)])
def test_ar2_precision_inverts_the_ar2_covariance(n, phi, phi2):
    prior = ta.TorsoPrior(sigma=0.9, phi=phi, phi2=phi2)
    assert ta.is_stationary(phi, phi2)
    q = ta.precision_dense(n, prior)
    np.testing.assert_allclose(q @ _ar_cov(n, prior), np.eye(n), atol=1e-10)
    # the banded form is scipy's upper layout of the same matrix: it solves as the dense one
    from scipy.linalg import solveh_banded

    b = np.arange(1.0, n + 1)
    np.testing.assert_allclose(solveh_banded(ta.precision_banded(n, prior), b), np.linalg.solve(q, b),
                               rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("phi,phi2,ok", [(0.5, 0.3, True), (0.7, 0.4, False), (-0.7, 0.4, False),
                                         (1.5, -0.9, True), (0.0, -1.0, False), (-1.9, -0.95, True)])
def test_the_stationarity_triangle(phi, phi2, ok):
    assert ta.is_stationary(phi, phi2) is ok
    if ok:  # a stationary pair's covariance is positive definite at any length
        assert np.all(np.linalg.eigvalsh(_ar_cov(12, ta.TorsoPrior(1.0, phi, phi2))) > 0)


def test_yule_walker_fit_recovers_a_long_ar2_sample():
    from scipy.signal import lfilter

    rng = np.random.default_rng(3)
    n = 40000
    phi, phi2 = -1.1, -0.6
    a = [1.0, -phi, -phi2]
    e = rng.normal(size=(n + 500, 2))
    x = lfilter([1.0], a, e, axis=0)[500:]  # unit innovations, burn-in dropped
    # the stationary sd of unit innovations: the impulse response's energy (the MA(inf) form)
    sd = np.sqrt(np.sum(lfilter([1.0], a, np.r_[1.0, np.zeros(2000)]) ** 2))
    r = np.zeros((n, 3))
    r[:, 1:] = x  # y and z: the fit pools its axes; x stays zero and is not one of them
    fit = ta.fit_torso_prior(r, axes=(1, 2))
    assert fit.axes == (1, 2)
    # sampling error of the coefficients ~ 1 / sqrt(2 n) ~ 0.004
    assert fit.phi == pytest.approx(phi, abs=0.02) and fit.phi2 == pytest.approx(phi2, abs=0.02)
    assert fit.sigma == pytest.approx(sd, rel=0.03)  # sd = 1.72
    assert ta.is_stationary(fit.phi, fit.phi2)
    assert ta.fit_torso_prior(np.zeros((10, 3)), (2,)) is None
    assert ta.fit_torso_prior(r[:2], (2,)) is None


def test_a_prior_on_some_axes_leaves_the_others_at_zero():
    rng = np.random.default_rng(1)
    n, sig = 11, 0.7
    r = rng.normal(size=(n, 3)) * 2
    s = ta.solve_torso(r, sig, AR2_Z)
    assert np.all(s[:, :2] == 0)
    full = ta.solve_torso(r, sig, dataclasses.replace(AR2_Z, axes=(0, 1, 2)))
    np.testing.assert_allclose(s[:, 2], full[:, 2], atol=1e-12)  # axes are separate problems
    q = ta.precision_dense(n, AR2_Z)
    assert ta.torso_log_prior(full, AR2_Z) == pytest.approx(-0.5 * full[:, 2] @ q @ full[:, 2], rel=1e-12)


def test_torso_log_prior_is_the_quadratic_form():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(9, 3))
    prior = _prior(0.8, 0.7)
    for pr in (prior, dataclasses.replace(AR2_Z, axes=(0, 1, 2))):
        q = ta.precision_dense(9, pr)
        assert ta.torso_log_prior(s, pr) == pytest.approx(-0.5 * np.einsum("ia,ij,ja->", s, q, s), rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_s_step_is_the_least_squares_solution(seed):
    rng = np.random.default_rng(seed)
    n, sig = 12, 0.7
    prior = ta.TorsoPrior(sigma=rng.uniform(0.3, 3), phi=rng.uniform(-0.9, 0.95),
                          phi2=0.0 if seed < 2 else rng.uniform(-0.8, -0.3))
    r = rng.normal(size=(n, 3)) * 2
    s = ta.solve_torso(r, sig, prior)
    # Independent: stack |(r - s) / sig|^2 + |L^T s|^2 with Q = L L^T and solve with lstsq.
    chol = np.linalg.cholesky(ta.precision_dense(n, prior))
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
    # structured residual covariance, up to a path-independent constant (docs/torso_model.md);
    # on an axis without a torso term the covariance is sigma^2 I.
    p = _tiny(seed)
    prior = _prior(1.2, 0.8) if seed != 2 else AR2_Z
    for path in list(allowed_paths(p))[:20]:
        r = p.accel[1:-1] - ta.path_accel(p.points, path, p.dt)
        n = r.shape[0]
        inv_covs = [np.linalg.inv(p.sigma_accel**2 * np.eye(n)
                                  + (np.linalg.inv(ta.precision_dense(n, prior)) if ax in prior.axes else 0))
                    for ax in range(3)]
        marginal = -0.5 * sum(r[:, ax] @ inv_covs[ax] @ r[:, ax] for ax in range(3)) \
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
    prior = [_prior(1.5, 0.5), ta.TorsoPrior(sigma=1.5, phi=-0.6), AR2_Z, dataclasses.replace(AR2_Z, axes=(0, 1, 2))][seed % 4]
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
    prior = [_prior(2.0, 0.6), ta.TorsoPrior(sigma=2.0, phi=-0.5), AR2_Z, dataclasses.replace(AR2_Z, sigma=2.5)][seed % 4]
    fit = ta.em_smoother(p, _brute_posterior, prior, iterations=10)
    h = np.array(fit.objective)
    assert np.all(np.diff(h) >= -1e-9 * np.abs(h).max()), h
    # The objective is log p(s | a) up to a constant: check its last value by brute force.
    _, log_z = _brute_posterior(fit.problem)
    assert h[-1] == pytest.approx(log_z + ta.torso_log_prior(fit.s, prior), rel=1e-9)


def test_a_fitted_prior_is_the_fit_of_the_first_passes_residual():
    p = _tiny(2, n_points=10, n_steps=8)
    fitter = lambda r: ta.fit_torso_prior(r, (2,))  # noqa: E731
    # the smoother's EM: fitted to the first E-step's residual, then EM with that prior fixed
    em = ta.em_smoother(p, _brute_posterior, AR2_Z, iterations=6, fit_prior=fitter)
    means, _ = _brute_posterior(p)
    want = fitter(p.accel[1:-1] - ta.path_accel(means, None, p.dt))
    assert em.prior == want and want.axes == (2,)
    fixed = ta.em_smoother(p, _brute_posterior, want, iterations=6)
    np.testing.assert_allclose(em.s, fixed.s, atol=1e-12)
    # the Viterbi's ascent: fitted to the first decode's residual
    first = viterbi_reference(p).path
    vit = ta.alternate_viterbi(p, viterbi_reference, AR2_Z, iterations=6, fit_prior=fitter)
    assert vit.prior == fitter(p.accel[1:-1] - ta.path_accel(p.points, first, p.dt))
    # nothing to fit: s stays zero and the decode is today's
    none = ta.alternate_viterbi(p, viterbi_reference, AR2_Z, iterations=6, fit_prior=lambda r: None)
    assert none.prior is None and np.all(none.s == 0)
    np.testing.assert_array_equal(none.decoded.path, first)
    assert ta.em_smoother(p, _brute_posterior, AR2_Z, 6, fit_prior=lambda r: None).prior is None
    # no E-step, no fit: s = 0 and no prior is reported (not the placeholder)
    zero = ta.em_smoother(p, _brute_posterior, AR2_Z, 0, fit_prior=fitter)
    assert zero.prior is None and np.all(zero.s == 0) and zero.iterations == 0
    # the Viterbi's EM then ascent: the EM's fitted prior carries over to the ascent
    both = ta.em_then_viterbi(p, viterbi_reference, AR2_Z, iterations=6, fit_prior=fitter)
    em_project = ta.em_smoother(p, ta.smoother_posterior_means, AR2_Z, 6, fit_prior=fitter)  # its E-step
    assert both.prior == em_project.prior
    assert (both.prior.sigma, both.prior.phi, both.prior.phi2) == pytest.approx((want.sigma, want.phi, want.phi2), rel=1e-8)
    want_path = ta.alternate_viterbi(p, viterbi_reference, em_project.prior, 6, s0=em_project.s).decoded.path
    np.testing.assert_array_equal(both.decoded.path, want_path)
    nothing = ta.em_then_viterbi(p, viterbi_reference, AR2_Z, iterations=6, fit_prior=lambda r: None)
    assert nothing.prior is None
    np.testing.assert_array_equal(nothing.decoded.path, first)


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


def test_the_later_knobs_leave_the_knob_hash_at_their_off_values():
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    later = ("frame_rotation_passes", "torso_step_corr2", "torso_axes", "torso_prior_fit")
    for cls in (Viterbi, Smoother):
        assert not set(later) & set(cls().knobs())
        new = dict(torso_step_corr2=-0.2, torso_axes="z", torso_prior_fit="residual")
        on = cls(torso_accel_sigma=1.0, **new).knobs()
        assert on["torso_step_corr2"] == -0.2 and on["torso_axes"] == "z" and on["torso_prior_fit"] == "residual"
        # with the torso model off they do nothing, and the hash is the model-off one
        assert cls(**new).knobs() == cls().knobs()
        assert cls(frame_rotation_passes=1, **new).knobs() == cls(frame_rotation_passes=1).knobs()


@pytest.mark.parametrize("cls_name", ["viterbi", "smoother"])
@pytest.mark.parametrize("mode", ["joint", "em"])
def test_estimators_fit_the_prior_per_trace(views, cls_name, mode):
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    _, view = views
    cls = Viterbi if cls_name == "viterbi" else Smoother
    est = cls(torso_accel_sigma=1.0, torso_axes="z", torso_prior_fit="residual", torso_mode=mode)
    out = est.estimate(view, np.random.default_rng(0))
    assert np.all(np.isfinite(out.elbow)) and out.info["torso_accel_rms"] > 0
    sigma, phi, phi2 = out.info["torso_prior_fitted"]
    assert sigma > 0 and ta.is_stationary(phi, phi2)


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
                {"torso_iterations": 1.5}, {"torso_mode": "magic"}, {"torso_step_corr2": 1.0},
                {"torso_step_corr": 1.2}, {"torso_step_corr": -1.2, "torso_step_corr2": 0.0},
                {"torso_axes": "y"}, {"torso_axes": ["z"]}, {"torso_prior_fit": "magic"},
                {"torso_prior_fit": ["residual"]}, {"torso_step_corr2": -1.0}):
        with pytest.raises(ConfigError):
            Viterbi(**bad)
    with pytest.raises(ConfigError, match="not a stationary AR"):
        Smoother(torso_step_corr=0.7, torso_step_corr2=0.4)
    with pytest.raises(ConfigError, match="highpass"):
        Smoother(torso_accel_sigma=1.0, torso_prior_fit="residual", torso_mode="highpass")
    Viterbi(torso_step_corr=-1.1, torso_step_corr2=-0.6)  # a resonance: |phi| > 1 is allowed there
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
