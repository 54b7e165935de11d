"""The smoother's heavy-tailed acceleration residual, a two-Gaussian scale mixture
(``Smoother.accel_outlier_weight`` / ``accel_outlier_scale``; docs/tuning.md, "A heavy-tailed
acceleration residual").

The oracle is brute force: every path of tiny problems enumerated, each scored with the fully
normalised mixture density of its residuals (scipy's multivariate normal, so the components'
normalising constants are checked, not assumed); then the reference kernels (the mixture's
transition log-weight written per transition) and the fast kernels (one Gaussian kernel call per
component, combined by a log-sum-exp) against it and each other; w = 0 is today's smoother bit
for bit, with no second kernel call."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from armtrak_bench.errors import ConfigError
from armtrak_bench.estimators.smoother import Smoother
from armtrak_bench.evaluation.runner import knob_hash
from armtrak_bench.hmm import family
from armtrak_bench.hmm.compiled import Lattice
from armtrak_bench.hmm.family import (GEMM_MAX_EXPONENT, OnlineSmoother, _gemm_range,
                                      mixture_components, smooth, smooth_online,
                                      synthetic_problem, truncated)

from tiny_hmm import allowed_paths, tiny_problem


def _log_mixture_density(r, sigma, w, k):
    """log [(1 - w) N(r; 0, sigma^2 I) + w N(r; 0, (k sigma)^2 I)], fully normalised."""
    return np.logaddexp(np.log1p(-w) + multivariate_normal(np.zeros(3), sigma**2 * np.eye(3)).logpdf(r),
                        np.log(w) + multivariate_normal(np.zeros(3), (k * sigma)**2 * np.eye(3)).logpdf(r))


def _enumerated(p, w, k):
    """Every allowed path of a tiny problem (tiny_hmm.allowed_paths) as (path, residuals r_k,
    log mixture density of each r_k, unnormalised log posterior), the densities fully normalised."""
    lps = p.step_log_priors()
    out = []
    for path in allowed_paths(p):
        x = p.points[path]
        r = (x[2:] - 2 * x[1:-1] + x[:-2]) / p.dt**2 - p.accel[1:-1]
        lm = _log_mixture_density(r, p.sigma_accel, w, k)
        out.append((path, r, lm, lm.sum() + lps[np.arange(p.n_steps), path].sum()))
    return out


def _brute_force_marginals(p, w, k):
    """Posterior marginals of every step by enumerating every allowed path (no lattice death)."""
    idx = [list(p.step_indices(s)) for s in range(p.n_steps)]
    paths = _enumerated(p, w, k)
    post = np.exp(np.array([sc for *_, sc in paths]) - logsumexp([sc for *_, sc in paths]))
    out = []
    for s in range(p.n_steps):
        m = np.zeros(len(idx[s]))
        for (path, *_), q in zip(paths, post):
            m[idx[s].index(path[s])] += q
        out.append(m)
    return out


def _tiny(seed, sigma=1.0):
    """A problem small enough to enumerate, whose lattice never dies."""
    return tiny_problem(seed, accel_scale=4.0, sigma=sigma)


def _gemm_ranges(p, denom):
    lat = Lattice(p)
    kk = 1.0 / (lat.dt2**2 * denom)
    return np.array([_gemm_range(lat.pts[s - 2], lat.pts[s], kk)[2] for s in range(2, p.n_steps)])


def test_the_components_log_weights_are_the_mixture_density_up_to_one_constant():
    """lw_m - |r|^2 / denom_m, log-summed, is log p_mix(r) + (3/2) log(2 pi sigma^2) for every r."""
    rng = np.random.default_rng(0)
    for sigma, w, k in ((0.7, 0.1, 4.0), (2.0, 0.3, 8.0), (1.0, 0.5, 1.5)):
        denoms, lw = mixture_components(sigma, w, k)
        r = rng.normal(scale=3 * sigma, size=(50, 3))
        ours = logsumexp(lw[None, :] - (r**2).sum(1)[:, None] / denoms[None, :], axis=1)
        want = _log_mixture_density(r, sigma, w, k) + 1.5 * np.log(2 * np.pi * sigma**2)
        np.testing.assert_allclose(ours, want, rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        mixture_components(1.0, 0.0, 4.0)


@pytest.mark.parametrize("seed,w,k", [(0, 0.1, 4.0), (1, 0.3, 8.0), (2, 0.5, 2.0), (3, 0.05, 16.0)])
def test_marginals_are_the_brute_force_posterior_of_the_mixture(seed, w, k):
    p = _tiny(500 + seed)
    expect = _brute_force_marginals(p, w, k)
    gauss = smooth(p)
    moved = 0.0
    for ref in (True, False):
        ours = smooth(p, reference=ref, outlier_weight=w, outlier_scale=k)
        for s in range(p.n_steps):
            np.testing.assert_allclose(ours[s], expect[s], rtol=0, atol=1e-12)
            moved = max(moved, np.abs(ours[s] - gauss[s]).max())
    assert moved > 1e-3  # the mixture is not the Gaussian on these problems


@pytest.mark.parametrize("seed", range(2))
def test_peaked_narrow_component_on_rows_and_wide_on_the_matrix_product(seed):
    """sigma 0.15: the narrow component's exponent range is too wide for the matrix product
    (affine-row kernels), the wide one's (k = 8) is not; brute force is the oracle (as in
    test_smoother.test_peaked_posteriors_match_brute_force)."""
    p = _tiny(700 + seed, sigma=0.15)
    denoms, _ = mixture_components(p.sigma_accel, 0.2, 8.0)
    assert np.all(_gemm_ranges(p, denoms[0]) > GEMM_MAX_EXPONENT)
    assert np.all(_gemm_ranges(p, denoms[1]) <= GEMM_MAX_EXPONENT)
    expect = _brute_force_marginals(p, 0.2, 8.0)
    for s, m in enumerate(smooth(p, outlier_weight=0.2, outlier_scale=8.0)):
        np.testing.assert_allclose(m, expect[s], rtol=0, atol=1e-12)


def _messages(p, reference, w, k):
    sm = OnlineSmoother(p, lag=p.n_steps, reference=reference, outlier_weight=w, outlier_scale=k)
    for s in range(p.n_steps):
        sm.step(s)
    alpha = dict(sm.alpha)
    return alpha, sm.starts, [m for _, m in sm.flush()]


@pytest.mark.parametrize("kw", [dict(cap=0.4), dict(cap=0.25, v_max=1.0, jump_prob=0.25),
                                dict(cap=0.5, empty_prob=0.2, prior=False)])
def test_fast_mixture_kernels_match_the_reference(kw):
    """The tolerances of test_smoother.test_fast_kernels_match_the_reference (lattice deaths and
    empty clouds included)."""
    rng = np.random.default_rng(31)
    done = 0
    for _ in range(30):
        if done == 3:
            break
        p = synthetic_problem(rng, n_points=int(rng.integers(30, 70)), n_steps=8, accel_scale=6.0, **kw)
        try:
            ra, starts_ref, ref = _messages(p, True, 0.25, 6.0)
        except ValueError:  # no allowed pair at all: not a smoothing problem
            continue
        fa, starts, fast = _messages(p, False, 0.25, 6.0)
        assert starts == starts_ref
        for a, b in zip(fast, ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
        for s in ra:
            fin = ra[s] > -np.inf
            np.testing.assert_array_equal(fa[s] > -np.inf, fin)
            np.testing.assert_allclose(fa[s][fin], ra[s][fin], rtol=1e-12, atol=1e-10)
        done += 1
    assert done == 3


def test_fixed_lag_mixture_marginals_are_the_offline_marginals_of_the_data_so_far():
    rng = np.random.default_rng(41)
    for _ in range(3):
        p = synthetic_problem(rng, n_points=int(rng.integers(15, 40)), n_steps=7, cap=0.4)
        try:
            marg, when = smooth_online(p, 2, outlier_weight=0.3, outlier_scale=5.0)
        except ValueError:
            continue
        for s in range(p.n_steps):
            if when[s] >= 2:
                np.testing.assert_allclose(
                    marg[s], smooth(truncated(p, when[s]), outlier_weight=0.3, outlier_scale=5.0)[s],
                    atol=1e-12)


def test_a_mixture_of_two_equal_gaussians_is_the_gaussian():
    """k = 1 (allowed by the kernels, refused as a knob): the same Gaussian twice with weights
    summing to one, i.e. today's model through the mixture's code path (two calls, one
    log-sum-exp): equal to rounding."""
    rng = np.random.default_rng(5)
    p = synthetic_problem(rng, n_points=40, n_steps=8, cap=0.4, accel_scale=6.0)
    for a, b in zip(smooth(p, outlier_weight=0.4, outlier_scale=1.0), smooth(p)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


def test_weight_zero_is_todays_smoother_bit_for_bit_with_one_kernel_call_per_step(monkeypatch):
    rng = np.random.default_rng(7)
    p = synthetic_problem(rng, n_points=40, n_steps=8, cap=0.4, accel_scale=6.0)
    calls = {"fwd": 0, "bwd": 0}
    fwd, bwd = family._lse_forward, family._lse_backward

    def count_fwd(*a):
        calls["fwd"] += 1
        return fwd(*a)

    def count_bwd(*a):
        calls["bwd"] += 1
        return bwd(*a)

    monkeypatch.setattr(family, "_lse_forward", count_fwd)
    monkeypatch.setattr(family, "_lse_backward", count_bwd)
    base = smooth(p)
    n_base = dict(calls)
    assert n_base["fwd"] > 0
    for k in (4.0, 8.0):
        calls.update(fwd=0, bwd=0)
        for a, b in zip(smooth(p, outlier_weight=0.0, outlier_scale=k), base):
            np.testing.assert_array_equal(a, b)
        assert calls == n_base  # no second kernel call at w = 0
    calls.update(fwd=0, bwd=0)
    smooth(p, outlier_weight=0.1)
    assert calls == {"fwd": 2 * n_base["fwd"], "bwd": 2 * n_base["bwd"]}


def test_knobs_are_validated_and_the_defaults_keep_the_stored_cells():
    for bad in (dict(accel_outlier_weight=1.0), dict(accel_outlier_weight=-0.1),
                dict(accel_outlier_weight=True), dict(accel_outlier_weight=float("nan")),
                dict(accel_outlier_scale=1.0), dict(accel_outlier_scale=0.5),
                dict(accel_outlier_scale=float("inf"))):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            Smoother(**bad)
    with pytest.raises(ConfigError, match="accel_outlier_weight"):
        Smoother(accel_outlier_weight=0.1, torso_accel_sigma=1.0)
    default = Smoother()
    assert "accel_outlier_weight" not in default.knobs()
    assert knob_hash(Smoother(accel_outlier_scale=8.0)) == knob_hash(default)
    on = Smoother(accel_outlier_weight=0.1)
    assert on.knobs()["accel_outlier_weight"] == 0.1 and on.knobs()["accel_outlier_scale"] == 4.0
    assert knob_hash(on) != knob_hash(default)
    assert knob_hash(on) != knob_hash(Smoother(accel_outlier_weight=0.1, accel_outlier_scale=8.0))


def test_estimator_with_the_mixture():
    from test_observation import analytic_trace, with_oracle

    trace = analytic_trace(duration_s=3.0, seed=2, amp_scale=1.6)
    view = with_oracle(trace)
    rng = np.random.default_rng(0)
    base = Smoother(grid_spacing_cm=8.0).estimate(view, rng)
    same = Smoother(grid_spacing_cm=8.0, accel_outlier_scale=8.0).estimate(view, rng)
    np.testing.assert_array_equal(same.elbow, base.elbow)
    mix = Smoother(grid_spacing_cm=8.0, accel_outlier_weight=0.3, sigma_accel=0.3).estimate(view, rng)
    assert np.all(np.isfinite(mix.elbow)) and mix.elbow.shape == base.elbow.shape
    np.testing.assert_allclose(np.linalg.norm(mix.elbow, axis=1), trace.arm.upper_arm)
    assert np.abs(mix.elbow - Smoother(grid_spacing_cm=8.0, sigma_accel=0.3).estimate(view, rng).elbow).max() > 1e-6


@pytest.mark.parametrize("seed,w,k", [(0, 0.3, 4.0), (1, 0.1, 8.0)])
def test_outlier_responsibilities_are_the_brute_force_posterior_expectation(seed, w, k):
    """E_q[w N(r_k; 0, (k s)^2) / p_mix(r_k)] at every interior step, by enumerating every path."""
    p = _tiny(900 + seed)
    wide = multivariate_normal(np.zeros(3), (k * p.sigma_accel)**2 * np.eye(3))
    paths = _enumerated(p, w, k)
    q = np.exp(np.array([sc for *_, sc in paths]) - logsumexp([sc for *_, sc in paths]))
    expect = q @ np.array([np.exp(np.log(w) + wide.logpdf(r) - lm) for _, r, lm, _ in paths])
    ours = family.outlier_responsibilities(p, w, k)
    assert np.isnan(ours[0]) and np.isnan(ours[-1])
    np.testing.assert_allclose(ours[1:-1], expect, rtol=0, atol=1e-12)
    assert np.ptp(expect) > 1e-3  # not a constant
