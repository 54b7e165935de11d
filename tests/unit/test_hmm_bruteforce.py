"""Independent checks of the pair-state decoders on tiny problems: brute force over every path,
and hmmlearn's compiled Viterbi / forward-backward on the explicit dense pair-state HMM."""

from __future__ import annotations


import numpy as np
import pytest

from armtrak_bench.hmm.problem import viterbi_reference
from armtrak_bench.hmm.family import beam_search, decode_online, smooth
from armtrak_bench.hmm.compiled import viterbi_fast
from tiny_hmm import scored_paths, tiny_problem

hmmc = pytest.importorskip("hmmlearn._hmmc")


def dense_pair_hmm(p):
    """The explicit pair-state HMM, made time-homogeneous by putting the step into the state:
    state (k, a, b) for every allowed pair of step k; transmat[(k,a,b), (k+1,b,c)] =
    T_k(a, b, c) + log_prior[c]; frame f admits only the states of step f + 1."""
    pts, lp = p.points, p.point_log_prior()
    states = [(k, a, b) for k in range(1, p.n_steps) for a in p.step_indices(k - 1)
              for b in p.step_indices(k) if np.linalg.norm(pts[a] - pts[b]) <= p.radius]
    pos = {s: i for i, s in enumerate(states)}
    n = len(states)
    log_trans = np.full((n, n), -np.inf)
    for i, (k, a, b) in enumerate(states):
        for c in p.step_indices(k + 1) if k + 1 < p.n_steps else []:
            j = pos.get((k + 1, b, c))
            if j is not None:
                r = (pts[c] - 2 * pts[b] + pts[a]) / p.dt**2 - p.accel[k]
                log_trans[i, j] = -r @ r / (2 * p.sigma_accel**2) + lp[c]
    log_start = np.array([lp[a] + lp[b] if k == 1 else -np.inf for k, a, b in states])
    log_frame = np.array([[0.0 if k == f + 1 else -np.inf for k, _, _ in states]
                          for f in range(p.n_steps - 1)])
    return states, log_start, log_trans, log_frame


@pytest.mark.parametrize("seed", range(6))
def test_decoders_find_the_brute_force_optimum(seed):
    p = tiny_problem(seed)
    best_path, best = max(scored_paths(p), key=lambda ps: ps[1])
    for dec in (viterbi_reference(p), viterbi_fast(p), beam_search(p, 10**6)):
        assert dec.score == pytest.approx(best, abs=1e-9)
        np.testing.assert_array_equal(dec.path, best_path)
    path, _ = decode_online(p, lag=p.n_steps)
    np.testing.assert_array_equal(path, best_path)


@pytest.mark.parametrize("seed", range(4))
def test_decoders_agree_with_hmmlearn_viterbi_on_the_dense_pair_hmm(seed):
    p = tiny_problem(100 + seed, n_points=14, n_steps=6)
    states, log_start, log_trans, log_frame = dense_pair_hmm(p)
    assert log_trans[np.isfinite(log_trans)].min() > -700  # exp() below does not underflow
    # hmmlearn's kernels take probabilities (unnormalised is fine) and take the log themselves.
    with np.errstate(divide="ignore"):
        logprob, seq = hmmc.viterbi(np.exp(log_start), np.exp(log_trans), log_frame)
    path = [states[seq[0]][1]] + [states[s][2] for s in seq]
    ref = viterbi_fast(p)
    np.testing.assert_array_equal(ref.path, path)
    assert ref.score == pytest.approx(logprob, abs=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_smoother_marginals_match_hmmlearn_forward_backward(seed):
    p = tiny_problem(200 + seed, n_points=12, n_steps=6)
    states, log_start, log_trans, log_frame = dense_pair_hmm(p)
    assert log_trans[np.isfinite(log_trans)].min() > -700
    with np.errstate(divide="ignore"):
        logz, fwd = hmmc.forward_log(np.exp(log_start), np.exp(log_trans), log_frame)
        bwd = hmmc.backward_log(np.exp(log_start), np.exp(log_trans), log_frame)
    post = np.exp(fwd + bwd - logz)
    ours = smooth(p)
    for k in range(p.n_steps):
        idx = p.step_indices(k)
        f = max(k - 1, 0)
        expect = np.array([sum(post[f, i] for i, (kk, a, b) in enumerate(states)
                               if kk == f + 1 and (a if k == 0 else b) == g) for g in idx])
        np.testing.assert_allclose(ours[k], expect, atol=1e-9)


def test_smoother_marginals_match_brute_force():
    p = tiny_problem(300, n_points=10, n_steps=5)
    paths = list(scored_paths(p))
    scores = np.array([s for _, s in paths])
    w = np.exp(scores - scores.max())
    w /= w.sum()
    ours = smooth(p)
    for k in range(p.n_steps):
        idx = list(p.step_indices(k))
        expect = np.zeros(len(idx))
        for (path, _), wi in zip(paths, w):
            expect[idx.index(path[k])] += wi
        np.testing.assert_allclose(ours[k], expect, atol=1e-12)
