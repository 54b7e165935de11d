"""The estimator contract (docs/conventions.md sec. 6.2).

An estimator is a frozen dataclass whose fields are its knobs (typed, defaulted, documented by a
docstring under each field). It is built once from config and never mutated; all randomness
comes from the rng passed in. The one call is ``estimate(trace, rng) -> Estimates``.

The trace an estimator receives has no ground truth (the runner strips it) and carries a
``TorsoView`` (watch orientation and linear acceleration in TCS) from the configured orientation
source. Online estimators implement ``start / step / flush``; the base class loops them, so that
the batch and online paths are the same code.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Iterable

import numpy as np

from armtrak_bench.errors import ConfigError
from armtrak_bench.types import Estimates, Trace


@dataclass(frozen=True)
class Estimator(abc.ABC):
    """Base of every estimator. Subclasses are frozen dataclasses; fields are knobs."""

    name: ClassVar[str] = "estimator"
    online: ClassVar[bool] = False
    """True if estimates are emitted while the trace streams in (latency < trace length)."""
    test_settings: ClassVar[dict[str, Any]] = {}
    """Knob values that make the estimator cheap enough for the conformance test (a coarse grid),
    set on each class by its author: framework code never names an estimator's knobs."""
    resolution_knobs: ClassVar[tuple[str, ...]] = ()
    """The knobs (in cm) that set the estimator's spatial resolution, e.g. its elbow grid spacing:
    tools that compare estimators at one common resolution (the fault table's ``--grid-cm``) set
    these, so that they need not know each estimator's knob names."""

    @abc.abstractmethod
    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        """Estimate the elbow and wrist track of one trace."""

    def knobs(self) -> dict[str, Any]:
        """The knob values, for result files and parameter hashes."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    # Helpers for subclasses' __post_init__ validation: errors list what is valid.
    def _require(self, knob: str, ok: bool, valid: str) -> None:
        if not ok:
            raise ConfigError(
                f"estimator '{self.name}'", knob, f"value {getattr(self, knob)!r} is out of range",
                f"set estimator.{knob} to {valid}",
            )


class OnlineState(abc.ABC):
    """The running state of an online estimator on one trace (created by ``start``)."""

    @abc.abstractmethod
    def step(self, k: int) -> Iterable[tuple[int, np.ndarray, np.ndarray]]:
        """Consume output step k; return the (step index, elbow, wrist) estimates emitted now."""

    @abc.abstractmethod
    def flush(self) -> Iterable[tuple[int, np.ndarray, np.ndarray]]:
        """The trace ended: emit every estimate still held back."""


@dataclass(frozen=True)
class OnlineEstimator(Estimator):
    """An estimator that emits while the trace streams in, at output times ``output_times``."""

    online: ClassVar[bool] = True

    @abc.abstractmethod
    def output_times(self, trace: Trace) -> np.ndarray:
        """(K,) the times of the output steps."""

    @abc.abstractmethod
    def start(self, trace: Trace, rng: np.random.Generator) -> OnlineState:
        """Begin a trace. The state may precompute per-step observations, but step k may use
        only the data up to output time k (the causality tests check this)."""

    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        times = self.output_times(trace)
        k_total = len(times)
        elbow = np.full((k_total, 3), np.nan)
        wrist = np.full((k_total, 3), np.nan)
        emitted = np.full(k_total, np.nan)
        state = self.start(trace, rng)

        def take(items, now):
            for j, e, w in items:
                if not np.isnan(emitted[j]):
                    raise RuntimeError(f"{self.name}: step {j} emitted twice")
                elbow[j], wrist[j], emitted[j] = e, w, now

        for k in range(k_total):
            take(state.step(k), times[k])
        take(state.flush(), times[-1] if k_total else 0.0)
        missing = np.flatnonzero(np.isnan(emitted))
        if missing.size:
            raise RuntimeError(f"{self.name}: steps {missing[:5].tolist()} were never emitted")
        # A state may offer a posterior (types.Posterior, docs/scoring.md) once the trace is done.
        posterior = state.posterior() if hasattr(state, "posterior") else None
        return Estimates(t=times, elbow=elbow, wrist=wrist, emitted_at=emitted,
                         info=getattr(state, "info", {}), posterior=posterior)
