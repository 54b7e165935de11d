"""Forward-backward smoother: fixed-lag marginals equal the offline marginals of the data so
far, a long lag is the offline smoother, it is causal; the estimator's outputs are well formed.
(The marginals themselves are checked against brute force and hmmlearn in test_hmm_bruteforce.)"""

from __future__ import annotations

import numpy as np
import pytest

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm import make_problem
from armtrak_bench.hmm_family import smooth, smooth_online, synthetic_problem
from estimators.smoother import Smoother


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


def truncated(p, k):
    return make_problem(p.points, p.allowed[:k + 1], p.accel[:k + 1], p.dt, p.v_max,
                        p.sigma_accel, log_prior=p.log_prior, prior_weight=p.prior_weight)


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
