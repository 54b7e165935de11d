"""Forward-backward smoother: fixed-lag marginals equal the offline marginals of the data so
far, a long lag is the offline smoother, it is causal; the estimator's outputs are well formed.
(The marginals themselves are checked against brute force and hmmlearn in test_hmm_bruteforce.)"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.problem import make_problem, path_score, viterbi_reference
from armtrak_bench.hmm.family import (GEMM_MAX_EXPONENT, OnlineSmoother, _exp_nonpos, _gemm_range,
                                      _log_row, _one_blas_thread, smooth, smooth_online,
                                      synthetic_problem, truncated)
from armtrak_bench.hmm.compiled import Lattice
from armtrak_bench.estimators.smoother import Smoother


def _problems(seed, n=6, **kw):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = synthetic_problem(rng, n_points=int(rng.integers(15, 40)), n_steps=int(rng.integers(4, 9)), **kw)
        try:
            smooth(p)
        except ValueError:
            continue
        out.append(p)
    return out


@pytest.mark.parametrize("lag", [0, 2])
def test_fixed_lag_marginals_are_the_offline_marginals_of_the_data_so_far(lag):
    for p in _problems(lag, cap=0.4):
        marg, when = smooth_online(p, lag)
        for s in range(p.n_steps):
            k = when[s]
            assert k == min(s + lag, p.n_steps - 1)
            if k >= 2:
                np.testing.assert_allclose(marg[s], smooth(truncated(p, k))[s], atol=1e-12)


def test_long_lag_is_offline_and_marginals_are_distributions():
    for p in _problems(5, cap=0.25, v_max=1.0, jump_prob=0.25):
        off = smooth(p)
        on, _ = smooth_online(p, lag=p.n_steps)
        for a, b, k in zip(off, on, range(p.n_steps)):
            np.testing.assert_allclose(a, b, atol=1e-12)
            assert a.shape == (p.allowed[k].sum(),)
            assert np.all(a >= 0) and a.sum() == pytest.approx(1.0)


def test_later_observations_never_change_what_was_emitted():
    rng = np.random.default_rng(9)
    for p in _problems(11, cap=0.4):
        marg, when = smooth_online(p, 1)
        k = p.n_steps - 2
        accel = p.accel.copy()
        accel[k:] += 5 * rng.normal(size=accel[k:].shape)
        q = make_problem(p.points, p.allowed, accel, p.dt, p.v_max, p.sigma_accel,
                         log_prior=p.log_prior, prior_weight=p.prior_weight)
        marg2, when2 = smooth_online(q, 1)
        for s in np.flatnonzero(when <= k):
            np.testing.assert_array_equal(marg2[s], marg[s])


def test_knobs_are_validated():
    with pytest.raises(ConfigError, match="output"):
        Smoother(output="median")
    with pytest.raises(ConfigError, match="lag_steps"):
        Smoother(lag_steps=-1)


def test_estimator_outputs(tmp_path):
    from test_observation import analytic_trace, with_oracle

    trace = analytic_trace(duration_s=3.0, seed=2, amp_scale=1.6)
    view = with_oracle(trace)
    rng = np.random.default_rng(0)
    mean = Smoother(grid_spacing_cm=8.0).estimate(view, rng)
    np.testing.assert_allclose(np.linalg.norm(mean.elbow, axis=1), trace.arm.upper_arm)
    raw = Smoother(grid_spacing_cm=8.0, project_to_sphere=False).estimate(view, rng)
    assert np.all(np.linalg.norm(raw.elbow, axis=1) <= trace.arm.upper_arm + 1e-12)
    lagged = Smoother(grid_spacing_cm=8.0, lag_steps=2).estimate(view, rng)
    np.testing.assert_allclose((lagged.emitted_at - lagged.t)[:-2], 0.4, atol=1e-9)


# --- fast kernels against the reference kernels (the oracle) ---------------------------------
# Both compute the same sums in float64 in a different order, so they agree to rounding: the
# log messages to about 1e-13 of their size and the marginals to about 1e-14 (measured on
# sim_quick: at most 3e-14). The tolerances below (1e-10) leave room for longer chains only.

def _messages(p, reference):
    sm = OnlineSmoother(p, lag=p.n_steps, reference=reference)
    for k in range(p.n_steps):
        sm.step(k)
    alpha = dict(sm.alpha)
    sm.flush()
    return alpha, sm.starts


def _gemm_ranges(p):
    lat = Lattice(p)
    kk = 1.0 / (lat.dt2**2 * lat.denom)
    return np.array([_gemm_range(lat.pts[k - 2], lat.pts[k], kk)[2] for k in range(2, p.n_steps)])


@pytest.mark.parametrize("kw", [dict(cap=0.4), dict(cap=0.25, v_max=1.0, jump_prob=0.25),
                                dict(cap=0.5, empty_prob=0.2, prior=False)])
def test_fast_kernels_match_the_reference(kw):
    rng = np.random.default_rng(17)
    for _ in range(3):
        p = synthetic_problem(rng, n_points=int(rng.integers(30, 70)), n_steps=8, accel_scale=6.0, **kw)
        try:
            ref = smooth(p, reference=True)
        except ValueError:  # no allowed pair at all: not a smoothing problem
            continue
        assert np.all(_gemm_ranges(p) <= GEMM_MAX_EXPONENT)  # the matrix-product path
        for a, b in zip(smooth(p), ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
        fa, starts = _messages(p, False)
        ra, starts_ref = _messages(p, True)
        assert starts == starts_ref
        for k in ra:
            fin = ra[k] > -np.inf
            np.testing.assert_array_equal(fa[k] > -np.inf, fin)
            np.testing.assert_allclose(fa[k][fin], ra[k][fin], rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_peaked_posteriors_match_brute_force(seed):
    """Small sigma_accel: the exponent range is too wide for the matrix product, so the affine-row
    kernels run; checked against brute force over every path (exact max shift). Brute force is
    the oracle here, not the reference kernels: at sigma 0.15 on 30-70 points the two kernels' log
    messages differ by up to 3e-11 relative (the reference shifts its sums by max(alpha), which
    can leave them near the underflow threshold with few significant bits; which side is nearer
    the truth there was not settled), while on these tiny problems both match brute force."""
    rng = np.random.default_rng(400 + seed)
    while True:
        p = synthetic_problem(rng, n_points=10, n_steps=5, cap=0.7, accel_scale=4.0, sigma=0.15)
        try:
            if not viterbi_reference(p).resets:
                break
        except ValueError:
            pass
    assert np.all(_gemm_ranges(p) > GEMM_MAX_EXPONENT)
    idx = [list(p.step_indices(k)) for k in range(p.n_steps)]
    paths, scores = [], []
    for path in itertools.product(*idx):
        sc = path_score(p, np.array(path))
        if np.isfinite(sc):
            paths.append(path)
            scores.append(sc)
    w = np.exp(np.array(scores) - max(scores))
    w /= w.sum()
    ours = smooth(p)
    for k in range(p.n_steps):
        expect = np.zeros(len(idx[k]))
        for path, wi in zip(paths, w):
            expect[idx[k].index(path[k])] += wi
        np.testing.assert_allclose(ours[k], expect, rtol=0, atol=1e-12)


def test_fast_kernels_match_the_reference_fixed_lag():
    for p in _problems(23, n=3, cap=0.4):
        a, wa = smooth_online(p, 2)
        b, wb = smooth_online(p, 2, reference=True)
        np.testing.assert_array_equal(wa, wb)
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-10)


def test_branch_free_exp_is_exp_to_a_few_ulp():
    x = np.concatenate([np.linspace(-708.0, 700.0, 200001), -np.logspace(-300, 2, 1000), [0.0]])
    got = np.array([_exp_nonpos(v) for v in x[::97]] + [_exp_nonpos(v) for v in x[-1001:]])
    want = np.exp(np.concatenate([x[::97], x[-1001:]]))
    np.testing.assert_allclose(got, want, rtol=4 * np.finfo(float).eps, atol=0)
    assert _exp_nonpos(-708.5) == 0.0 and _exp_nonpos(-np.inf) == 0.0


def test_branch_free_log_is_log_to_a_few_ulp():
    eps = np.finfo(float).eps
    x = np.concatenate([np.logspace(-307, 307, 200001), np.linspace(0.5, 2.0, 100001),
                        1 + np.logspace(-16, -1, 1000), 1 - np.logspace(-16, -1, 1000),
                        [1.0, 2.0, 0.5, np.sqrt(2.0), np.nextafter(np.sqrt(2.0), 2.0),
                         np.finfo(float).tiny, np.finfo(float).max]])
    got = x.copy()
    _log_row(got)
    want = np.log(x)
    # Relative to |log x|, and absolute 2 eps near x = 1 (where log x -> 0 and libm's own
    # rounding is relative to the result too).
    np.testing.assert_array_less(np.abs(got - want), 2 * eps * np.abs(want) + 1e-300)
    assert got[x == 1.0][0] == 0.0


def test_the_matrix_products_run_on_one_blas_thread():
    from threadpoolctl import threadpool_info

    with _one_blas_thread():
        assert all(lib["num_threads"] == 1 for lib in threadpool_info() if lib["user_api"] == "blas")
