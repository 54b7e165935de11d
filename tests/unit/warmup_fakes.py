"""Two tiny compiled "estimators" for the parallel warm-up's tests (tests/unit/test_cold_start.py):
each compiles its own kernel (a kernel family of its own), cheaply, into whatever numba cache
the test sets. Importable by the warm-up's child processes (``tests.unit.warmup_fakes``)."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
from numba import njit

from armtrak_bench.evaluation.warmup import WARMUP_CHILD_ENV


@njit(cache=True)
def kernel_a(x):
    return np.sum(x * x)


@njit(cache=True)
def kernel_b(x):
    return np.max(x) - np.min(x)


@dataclass(frozen=True)
class FakeA:
    def estimate(self, trace, rng):
        return kernel_a(np.arange(5.0))


@dataclass(frozen=True)
class FakeB:
    crash_in_child: bool = False
    """Exit the process (status 3) when called in a warm-up child: a child that dies."""
    raise_in_child: bool = False
    """Raise when called in a warm-up child: a child whose job fails but which exits 0."""

    def estimate(self, trace, rng):
        in_child = os.environ.get(WARMUP_CHILD_ENV) == "1"
        if self.crash_in_child and in_child:
            sys.stderr.write("fake child crash\n")
            sys.stderr.flush()
            os._exit(3)
        if self.raise_in_child and in_child:
            raise RuntimeError("fake job failure")
        return kernel_b(np.arange(5.0))
