"""Tiny pair-state HMM problems and their brute-force path enumeration, shared by the tests that
check decoders against exhaustive search (test_hmm_bruteforce, test_soft_cloud, test_torso_accel)."""

from __future__ import annotations

import itertools
from typing import Callable, Iterator

import numpy as np

from armtrak_bench.hmm.family import synthetic_problem
from armtrak_bench.hmm.problem import HmmProblem, path_score, viterbi_reference


def tiny_problem(seed: int, n_points: int = 10, n_steps: int = 5,
                 transform: Callable[[HmmProblem, np.random.Generator], HmmProblem] | None = None,
                 accel_scale: float = 2.0, **kwargs) -> HmmProblem:
    """A small synthetic problem without lattice restarts (every path is scored the same way),
    drawn from default_rng(seed); ``transform(problem, rng)`` (e.g. adding step weights) is applied
    before the check, ``kwargs`` go to ``hmm.family.synthetic_problem``."""
    rng = np.random.default_rng(seed)
    while True:
        p = synthetic_problem(rng, n_points=n_points, n_steps=n_steps, cap=0.7, accel_scale=accel_scale,
                              **kwargs)
        if transform is not None:
            p = transform(p, rng)
        try:
            if not viterbi_reference(p).resets:
                return p
        except ValueError:
            pass


def scored_paths(p: HmmProblem) -> Iterator[tuple[np.ndarray, float]]:
    """Every path that meets the constraints, with its ``path_score`` (brute force)."""
    idx = [p.step_indices(k) for k in range(p.n_steps)]
    for path in itertools.product(*idx):
        path = np.array(path)
        s = path_score(p, path)
        if np.isfinite(s):
            yield path, s


def allowed_paths(p: HmmProblem) -> Iterator[np.ndarray]:
    """Every path that meets the constraints."""
    return (path for path, _ in scored_paths(p))


def parallel_kernel_calls(monkeypatch) -> list:
    """Every step of a decode on the thread pool (PARALLEL_MIN_WORK 0, read when a lattice is
    built), and a list that grows by one at each call of the parallel step kernel."""
    from armtrak_bench.hmm import compiled

    monkeypatch.setattr(compiled, "PARALLEL_MIN_WORK", 0)
    calls, parallel = [], compiled._step_kernel
    monkeypatch.setattr(compiled, "_step_kernel", lambda *a: calls.append(1) or parallel(*a))
    return calls
