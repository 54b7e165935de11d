"""Fixed-lag Viterbi: its emissions equal full Viterbi of the trace truncated at the emitting
step (an independent oracle), L >= T is full Viterbi, and it is causal."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.problem import make_problem, viterbi_reference
from armtrak_bench.hmm.family import OnlineViterbi, decode_online, synthetic_problem, truncated
from armtrak_bench.estimators.fixed_lag_viterbi import FixedLagViterbi
from armtrak_bench.estimators.beam_search import BeamSearch


def _problems(seed, n=12, **kw):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = synthetic_problem(rng, n_points=int(rng.integers(20, 60)), n_steps=int(rng.integers(4, 13)),
                              **kw)
        try:
            viterbi_reference(p)
        except ValueError:
            continue
        out.append(p)
    return out


@pytest.mark.parametrize("lag", [0, 1, 3])
def test_each_emission_is_the_full_viterbi_of_the_data_so_far(lag):
    for p in _problems(lag, jump_prob=0.15, v_max=1.5, cap=0.3):
        path, when = decode_online(p, lag)
        for s in range(p.n_steps):
            k = when[s]
            assert k == min(s + lag, p.n_steps - 1)  # emitted at step s + L, the tail at the end
            if k >= 2:
                assert path[s] == viterbi_reference(truncated(p, k)).path[s]


def test_lag_of_the_whole_trace_is_full_viterbi():
    for p in _problems(10, jump_prob=0.2, v_max=1.0, cap=0.2, empty_prob=0.1):
        ref = viterbi_reference(p)
        for lag in (p.n_steps - 1, p.n_steps, 10 * p.n_steps):
            path, _ = decode_online(p, lag)
            np.testing.assert_array_equal(path, ref.path)


def test_later_observations_never_change_what_was_emitted():
    rng = np.random.default_rng(5)
    for p in _problems(20, jump_prob=0.1, v_max=1.5, cap=0.3):
        for lag in (0, 2, 4):
            path, when = decode_online(p, lag)
            k = int(rng.integers(1, p.n_steps - 1))
            allowed = p.allowed.copy()
            allowed[k + 1:] = rng.random(allowed[k + 1:].shape) < 0.5
            accel = p.accel.copy()
            accel[k:] = 10 * rng.normal(size=accel[k:].shape)  # accel[k] first enters step k + 1
            q = make_problem(p.points, allowed, accel, p.dt, p.v_max, p.sigma_accel,
                             log_prior=p.log_prior, prior_weight=p.prior_weight)
            try:
                path2, when2 = decode_online(q, lag)
            except ValueError:  # the changed future has no allowed pair at all
                dec = OnlineViterbi(q, lag)
                path2 = np.full(p.n_steps, -1)
                when2 = np.full(p.n_steps, p.n_steps)
                for kk in range(k + 1):
                    for s, g in dec.step(kk):
                        path2[s], when2[s] = g, kk
            early = when <= k
            np.testing.assert_array_equal(when2[early], when[early])
            np.testing.assert_array_equal(path2[early], path[early])


def test_steps_must_come_in_order():
    p = _problems(30, n=1)[0]
    dec = OnlineViterbi(p, 2)
    dec.step(0)
    with pytest.raises(ValueError):
        dec.step(2)
    with pytest.raises(ValueError):
        dec.flush()


# -- the estimator ----------------------------------------------------------------------------

def test_knobs_are_validated():
    with pytest.raises(ConfigError, match="lag_steps"):
        FixedLagViterbi(lag_steps=-1)
    with pytest.raises(ConfigError, match="lag_s"):
        FixedLagViterbi(lag_s=-0.5)
    assert FixedLagViterbi(lag_s=1.0, dt_s=0.2).lag() == 5
    for bad in (-1, 1.5, True, None):
        with pytest.raises(ConfigError, match="threads"):
            FixedLagViterbi(threads=bad)
        with pytest.raises(ConfigError, match="threads"):
            BeamSearch(threads=bad)


@pytest.fixture(scope="module")
def view():
    from test_observation import analytic_trace, with_oracle

    trace = analytic_trace(duration_s=4.0, seed=2, amp_scale=1.6)
    return trace, with_oracle(trace)


def test_estimator_latency_and_equality_with_viterbi(view):
    from armtrak_bench.estimators.viterbi import Viterbi

    trace, v = view
    rng = np.random.default_rng(0)
    full = Viterbi(grid_spacing_cm=6.0).estimate(v, rng)
    est = FixedLagViterbi(grid_spacing_cm=6.0, lag_steps=3).estimate(v, rng)
    lag_t = est.emitted_at - est.t
    np.testing.assert_allclose(lag_t[:-3], 3 * 0.2, atol=1e-9)
    assert np.all(lag_t[-3:] <= 3 * 0.2 + 1e-9)
    long = FixedLagViterbi(grid_spacing_cm=6.0, lag_steps=1000).estimate(v, rng)
    np.testing.assert_array_equal(long.elbow, full.elbow)
    np.testing.assert_allclose(long.wrist, full.wrist)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs numba's pool of 2 threads")
def test_the_online_estimators_emit_the_same_on_every_thread_count(view, monkeypatch):
    # Every step on the thread pool (PARALLEL_MIN_WORK 0, read when the lattice is built); the
    # knob must reach the lattice: the parallel kernel runs on 2 threads, never on 1.
    from tiny_hmm import parallel_kernel_calls

    calls = parallel_kernel_calls(monkeypatch)
    trace, v = view
    for cls, kw in ((FixedLagViterbi, dict(lag_steps=3)), (BeamSearch, dict(beam_width=30))):
        del calls[:]
        one = cls(grid_spacing_cm=6.0, threads=1, **kw).estimate(v, np.random.default_rng(0))
        assert not calls
        two = cls(grid_spacing_cm=6.0, threads=2, **kw).estimate(v, np.random.default_rng(0))
        assert calls, cls.__name__
        np.testing.assert_array_equal(one.elbow, two.elbow)
        np.testing.assert_array_equal(one.emitted_at, two.emitted_at)
