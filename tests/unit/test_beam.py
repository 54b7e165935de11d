"""Beam search: a beam as wide as the lattice is full Viterbi; the beam keeps exactly K states
with the documented tie-break; its path is feasible and scored as claimed."""

from __future__ import annotations

import numpy as np
import pytest

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.problem import pair_states_per_step, path_score, viterbi_reference
from armtrak_bench.hmm.family import (beam_search, decode_online, prune_to_beam,
                                      prune_to_beam_reference, synthetic_problem)
from armtrak_bench.estimators.beam_search import BeamSearch


def _problems(seed, n=10, **kw):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = synthetic_problem(rng, n_points=int(rng.integers(20, 60)), n_steps=int(rng.integers(4, 12)), **kw)
        try:
            out.append((p, viterbi_reference(p)))
        except ValueError:
            continue
    return out


def test_a_beam_as_wide_as_the_lattice_is_full_viterbi():
    for p, ref in _problems(0, jump_prob=0.2, v_max=1.0, cap=0.25, empty_prob=0.1):
        k = int(pair_states_per_step(p).max())
        for width in (k, k + 1, 10 * k):
            dec = beam_search(p, width)
            np.testing.assert_array_equal(dec.path, ref.path)
            assert dec.score == ref.score and dec.resets == ref.resets
        path, _ = decode_online(p, lag=3, beam_width=k)
        np.testing.assert_array_equal(path, decode_online(p, lag=3)[0])


def test_narrow_beams_return_feasible_paths_scored_as_claimed():
    for p, ref in _problems(1, cap=0.6):
        if ref.resets:
            continue
        for width in (1, 3, 20):
            dec = beam_search(p, width)
            assert path_score(p, dec.path) == pytest.approx(dec.score, abs=1e-9)
            assert dec.score <= ref.score + 1e-9


def test_prune_keeps_the_best_k_with_the_lowest_pairs_on_ties():
    delta = np.array([[1.0, 5.0, 3.0, -np.inf],   # delta[cur, prev]
                      [5.0, 3.0, -np.inf, -np.inf],
                      [3.0, -np.inf, -np.inf, -np.inf]])
    out = prune_to_beam(delta, 4)
    # 5, 5 kept; of the three 3.0 states the lowest (prev, cur) pairs: (0, 2) and (1, 1).
    np.testing.assert_array_equal(np.isfinite(out), [[False, True, False, False],
                                                     [True, True, False, False],
                                                     [True, False, False, False]])
    assert prune_to_beam(delta, 12) is delta
    np.testing.assert_array_equal(prune_to_beam(delta, 6), delta)  # only 6 finite


def test_compiled_beam_selection_is_the_numpy_one():
    rng = np.random.default_rng(3)
    for _ in range(300):
        shape = tuple(rng.integers(1, 30, size=2))
        # Few distinct values (many ties at the threshold) and many unreachable states.
        delta = rng.integers(-3, 4, size=shape).astype(float)
        delta[rng.random(shape) < rng.uniform(0, 0.9)] = -np.inf
        for width in (1, 2, 5, int(rng.integers(1, delta.size + 2))):
            want = prune_to_beam_reference(delta, width)
            got = prune_to_beam(delta, width)
            np.testing.assert_array_equal(got, want)
            assert np.isfinite(got).sum() == min(width, np.isfinite(delta).sum())


def test_compiled_beam_selection_on_continuous_sorted_and_wide_inputs():
    """The heap selection's hard cases against the numpy oracle: distinct scores, scores already
    in increasing or decreasing order (every score enters the heap, or none after the first
    width), beams as wide as the reachable states less one, and duplicated blocks of scores."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        shape = tuple(rng.integers(1, 60, size=2))
        size = shape[0] * shape[1]
        for delta in (rng.normal(size=shape), np.arange(size, dtype=float).reshape(shape),
                      -np.arange(size, dtype=float).reshape(shape),
                      np.repeat(rng.normal(size=(size + 2) // 3), 3)[:size].reshape(shape)):
            delta = delta.copy()
            delta[rng.random(shape) < 0.3] = -np.inf
            n = int(np.isfinite(delta).sum())
            for width in {1, 2, 7, max(1, n - 1), n, n + 1}:
                np.testing.assert_array_equal(prune_to_beam(delta, width), prune_to_beam_reference(delta, width))


def test_online_beam_with_the_whole_trace_as_lag_is_offline_beam():
    for p, _ in _problems(2, cap=0.5):
        for width in (2, 15):
            path, when = decode_online(p, lag=p.n_steps, beam_width=width)
            np.testing.assert_array_equal(path, beam_search(p, width).path)


def test_knobs_are_validated():
    with pytest.raises(ConfigError, match="beam_width"):
        BeamSearch(beam_width=0)
    with pytest.raises(ConfigError, match="lag_steps"):
        BeamSearch(lag_steps=-2)
    assert BeamSearch().lag() >= 10**6  # offline by default
    assert BeamSearch(lag_steps=4).lag() == 4 and BeamSearch(lag_steps=4).beam() == 200


def test_beam_masses_are_the_logsumexp_of_the_beam_by_point():
    from armtrak_bench.estimators.beam_search import beam_masses

    rng = np.random.default_rng(5)
    for _ in range(50):
        delta = rng.normal(scale=30.0, size=tuple(rng.integers(1, 25, size=2)))
        delta[rng.random(delta.shape) < 0.7] = -np.inf
        delta.flat[rng.integers(delta.size)] = 1.0  # at least one state
        cur, prev = beam_masses(delta)
        with np.errstate(divide="ignore"):
            for got, axis in ((cur, 1), (prev, 0)):
                lse = np.logaddexp.reduce(delta, axis=axis)
                want = np.exp(lse - lse.max())
                np.testing.assert_allclose(got, want / want.sum(), rtol=1e-12, atol=1e-300)
