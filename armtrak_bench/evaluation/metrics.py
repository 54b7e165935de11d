"""Metrics: per-step elbow and wrist errors, their aggregates, and the cost of an estimate.

A metric is a small object with a name, a unit, a direction (``higher_is_better``) and
``compute(run) -> float`` on one :class:`TraceRun` (one estimator on one trace). Errors are in cm,
against ground truth linearly interpolated at the estimator's output times (truth is usually
sampled much faster than an estimator emits, so linear interpolation adds far less than a
millimetre). Plots and tables live in reporting, not here.

Peak memory is measured, by default, as the peak resident set size sampled every 5 ms during
the call minus the RSS at its start (``memory='rss'``): cheap enough that the timed call is not
slowed, and it sees every allocator (numpy, numba, C libraries). ``memory='tracemalloc'`` gives
the exact Python-heap peak in a second, untimed call. See :func:`measure` for the trade-offs and
the measured overhead that ruled out timing under tracemalloc. ``rss_delta_mb`` is the rise of
the process's maximum RSS during the call (0 when an earlier call already reached higher).

Probabilistic scores (issue 17, ``scoring.py``, docs/scoring.md): for an estimator whose
Estimates carry a posterior, the energy score, log score, 50%/90% coverage, credible radii,
spread and calibration ratio of the elbow and wrist, per trace and pooled; left out of the
result documents of estimators without one (NaN in summary.csv and the tables).
"""

from __future__ import annotations

import resource
import sys
import threading
import time
import tracemalloc
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.types import Estimates, GroundTruth, Trace

CM_PER_M = 100.0


@dataclass(frozen=True)
class StepErrors:
    """Per-step Euclidean errors of one estimate, cm, at the estimator's output times."""

    t: np.ndarray
    elbow_cm: np.ndarray
    wrist_cm: np.ndarray


def truth_at(truth: GroundTruth, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist truth (K, 3), m, linearly interpolated at times t (K,).

    Times outside the truth's span are refused rather than clamped: an estimate of a moment
    that has no truth cannot be scored honestly.
    """
    t = np.asarray(t, dtype=float)
    # Half a truth sample of slack, for estimators that round their step times.
    slack = _slack(truth.t)
    if t.size and (t.min() < truth.t[0] - slack or t.max() > truth.t[-1] + slack):
        raise DataError("estimates", "t",
                        f"spans [{t.min():.3f}, {t.max():.3f}] s, outside the ground truth's "
                        f"[{truth.t[0]:.3f}, {truth.t[-1]:.3f}] s",
                        "emit estimates only for times inside the trace")
    elbow = np.column_stack([np.interp(t, truth.t, truth.elbow[:, i]) for i in range(3)])
    wrist = np.column_stack([np.interp(t, truth.t, truth.wrist[:, i]) for i in range(3)])
    return elbow, wrist


def _slack(t: np.ndarray) -> float:
    return 0.5 * float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def scored_mask(truth: GroundTruth, t: np.ndarray) -> np.ndarray:
    """Which output times have ground truth (within half a truth sample of its span)."""
    slack = _slack(truth.t)
    t = np.asarray(t, dtype=float)
    return (t >= truth.t[0] - slack) & (t <= truth.t[-1] + slack)


def step_errors(estimates: Estimates, truth: GroundTruth,
                trace_t: np.ndarray | None = None) -> StepErrors:
    """Elbow and wrist error per output step, cm.

    Without ``trace_t`` every output time must have truth (truth_at refuses the others). With the
    trace's own timestamps (``trace_t``, the accelerometer's), an estimator may run on a recording
    longer than its truth (e.g. a watch that starts before the camera, ``crop_to_truth=false``):
    output times inside the trace but outside the truth are left out of the errors, and times
    outside the trace itself are still refused.
    """
    t = np.asarray(estimates.t, dtype=float)
    keep = slice(None)
    if trace_t is not None:
        slack = max(_slack(np.asarray(trace_t, float)), _slack(truth.t))
        if t.size and (t.min() < trace_t[0] - slack or t.max() > trace_t[-1] + slack):
            raise DataError("estimates", "t", f"spans [{t.min():.3f}, {t.max():.3f}] s, outside the "
                            f"trace's [{trace_t[0]:.3f}, {trace_t[-1]:.3f}] s",
                            "emit estimates only for times inside the trace")
        keep = scored_mask(truth, t)
        if t.size and not keep.any():
            raise DataError("estimates", "t", f"none of the {t.size} output times falls inside the "
                            f"ground truth's [{truth.t[0]:.3f}, {truth.t[-1]:.3f}] s",
                            "check the recording's time offsets or sync (the truth and the IMU "
                            "do not overlap where the estimator ran)")
    elbow, wrist = truth_at(truth, t[keep])
    return StepErrors(
        t=t[keep],
        elbow_cm=CM_PER_M * np.linalg.norm(estimates.elbow[keep] - elbow, axis=1),
        wrist_cm=CM_PER_M * np.linalg.norm(estimates.wrist[keep] - wrist, axis=1),
    )


def slope_per_minute(t_s: np.ndarray, values: np.ndarray) -> float:
    """Least-squares slope of values against time, in value units per minute (NaN if < 2 steps)."""
    t_min = np.asarray(t_s, dtype=float) / 60.0
    values = np.asarray(values, dtype=float)
    if t_min.size < 2 or np.ptp(t_min) == 0:
        return float("nan")
    tc = t_min - t_min.mean()
    return float(np.dot(tc, values - values.mean()) / np.dot(tc, tc))


@dataclass(frozen=True)
class TraceRun:
    """Everything a metric may look at: one estimator's output on one trace, and its cost."""

    trace: Trace
    """The trace WITH ground truth (metrics run after the estimator, never inside it)."""
    estimates: Estimates
    runtime_s: float
    """Wall-clock seconds of the estimate() call."""
    peak_mem_mb: float = float("nan")
    """Peak memory of the call, MB (see measure())."""
    rss_delta_mb: float = float("nan")
    """Rise of the process's max RSS during the call, MB."""
    _errors: list = field(default_factory=list, repr=False, compare=False)
    _scores: list = field(default_factory=list, repr=False, compare=False)

    @property
    def errors(self) -> StepErrors:
        """Per-step errors where the trace has truth, computed once (see step_errors)."""
        if not self._errors:
            if self.trace.truth is None:
                raise DataError(f"trace '{self.trace.trace_id}'", "truth", "is missing",
                                "score only traces with ground truth")
            self._errors.append(step_errors(self.estimates, self.trace.truth, self.trace.accel.t))
        return self._errors[0]

    @property
    def scores(self):
        """Per-step probabilistic scores {'elbow', 'wrist'} (scoring.StepScores) at the steps the
        errors use, computed once; NaN arrays when the estimates carry no posterior."""
        if not self._scores:
            from armtrak_bench.evaluation.scoring import score_posterior, summarise

            truth, est = self.trace.truth, self.estimates
            if truth is None:
                raise DataError(f"trace '{self.trace.trace_id}'", "truth", "is missing",
                                "score only traces with ground truth")
            keep = scored_mask(truth, est.t)
            elbow, wrist = truth_at(truth, est.t[keep])
            sc = score_posterior(est.posterior, est.elbow[keep], est.wrist[keep], elbow, wrist, keep)
            self._scores.extend([sc, summarise(sc)])
        return self._scores[0]

    @property
    def score_summary(self) -> dict[str, float]:
        """The trace's scores pooled over its steps (scoring.summarise)."""
        self.scores
        return self._scores[1]


@dataclass(frozen=True)
class Metric:
    """One number per trace run."""

    name: str
    unit: str
    higher_is_better: bool
    compute: Callable[[TraceRun], float]
    doc: str = ""
    needs_posterior: bool = False
    """Only for estimates with a posterior: compute_metrics leaves it out otherwise (absent from
    the result document, NaN in summary.csv and the tables; a NaN would not survive the JSON
    round trip, which stores it as null)."""


def _quantile(joint: str, q: float) -> Callable[[TraceRun], float]:
    return lambda run: float(np.quantile(getattr(run.errors, f"{joint}_cm"), q))


def _mean(joint: str) -> Callable[[TraceRun], float]:
    return lambda run: float(np.mean(getattr(run.errors, f"{joint}_cm")))


def _slope(joint: str) -> Callable[[TraceRun], float]:
    return lambda run: slope_per_minute(run.errors.t, getattr(run.errors, f"{joint}_cm"))


SCORE_METRICS = (
    ("energy_cm", "cm", False, "mean energy score (multivariate CRPS) of the posterior"),
    ("logscore", "nats", False, "mean negative log density of the truth under the posterior's "
                                "Gaussian kernel density (cm^-3, bandwidth = grid spacing)"),
    ("cov50", "1", False, "coverage of the 50% credible ball around the estimate (calibrated: 0.5)"),
    ("cov90", "1", False, "coverage of the 90% credible ball around the estimate (calibrated: 0.9)"),
    ("radius50_cm", "cm", False, "mean radius of the 50% credible ball (sharpness)"),
    ("radius90_cm", "cm", False, "mean radius of the 90% credible ball (sharpness)"),
    ("spread_cm", "cm", False, "mean posterior-predicted distance of the truth from the estimate"),
    ("calib_ratio", "1", False, "mean error / mean spread (1: calibrated, > 1: over-confident)"),
)
"""Probabilistic scores (scoring.py): (suffix, unit, higher_is_better, doc), per joint; NaN for
estimators without a posterior. Coverage is best at its nominal level, not high or low."""


def _score(name: str) -> Callable[[TraceRun], float]:
    return lambda run: float(run.score_summary[name])


def latency_s(estimates: Estimates) -> float:
    """Algorithmic latency: median of emitted_at - t, seconds (trace time, not wall time)."""
    return float(np.median(estimates.emitted_at - estimates.t)) if len(estimates.t) else float("nan")


def _rtf(run: TraceRun) -> float:
    return run.runtime_s / run.trace.duration if run.trace.duration > 0 else float("nan")


METRICS: tuple[Metric, ...] = tuple(
    [Metric(f"{j}_{stat}_cm", "cm", False, fn(j), f"{stat} of the per-step {j} error")
     for j in ("elbow", "wrist")
     for stat, fn in (("median", lambda j: _quantile(j, 0.5)), ("mean", _mean),
                      ("p90", lambda j: _quantile(j, 0.9)))]
    + [Metric(f"{j}_slope_cm_per_min", "cm/min", False, _slope(j),
              f"least-squares slope of the {j} error over time") for j in ("elbow", "wrist")]
    + [
        Metric("runtime_s", "s", False, lambda run: float(run.runtime_s), "wall-clock time of estimate()"),
        Metric("rtf", "1", False, _rtf, "real-time factor: runtime / trace duration"),
        Metric("latency_s", "s", False, lambda run: latency_s(run.estimates),
               "median of emitted_at - t"),
        Metric("peak_mem_mb", "MB", False, lambda run: float(run.peak_mem_mb),
               "peak memory of estimate() (method: the run's memory mode)"),
        Metric("rss_delta_mb", "MB", False, lambda run: float(run.rss_delta_mb),
               "rise of the process max RSS during estimate()"),
    ]
    + [Metric(f"{j}_{name}", unit, hib, _score(f"{j}_{name}"), f"{j}: {doc}", needs_posterior=True)
       for j in ("elbow", "wrist") for name, unit, hib, doc in SCORE_METRICS]
)
"""The default metric set, in table order."""

METRIC_BY_NAME = {m.name: m for m in METRICS}


def compute_metrics(run: TraceRun, metrics: tuple[Metric, ...] = METRICS) -> dict[str, float]:
    has_posterior = run.estimates.posterior is not None
    return {m.name: m.compute(run) for m in metrics if has_posterior or not m.needs_posterior}


def _max_rss_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0  # bytes vs KiB


MEMORY_MODES = ("rss", "tracemalloc", "none")


class _RssSampler:
    """Samples the process's resident set size every ``interval_s`` in a thread; keeps the peak.

    psutil.memory_info costs tens of microseconds, so a 5 ms interval costs well under 1%.
    """

    def __init__(self, interval_s: float = 0.005):
        import psutil

        self._proc = psutil.Process()
        self.interval_s = interval_s
        self.base = self.peak = self._proc.memory_info().rss
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(self.interval_s):
            self.peak = max(self.peak, self._proc.memory_info().rss)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._proc.memory_info().rss)


def _traced_peak_mb(fn: Callable[[], Any]) -> float:
    started_here = not tracemalloc.is_tracing()
    if started_here:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        fn()
        return (tracemalloc.get_traced_memory()[1] - base) / 1e6
    finally:
        if started_here:
            tracemalloc.stop()


def measure(fn: Callable[[], Estimates], memory: str = "rss") -> tuple[Estimates, float, float, float]:
    """Call fn; return (its result, wall seconds, peak memory MB, max-RSS rise MB).

    The timed call never runs under tracemalloc (tracemalloc slows Python-loop-heavy
    estimators several-fold; measured in docs/running.md, *Metrics*). Peak memory by ``memory``:

    - 'rss': the peak resident set size sampled every 5 ms during the timed call, minus the RSS at
      its start. Covers every allocator (numpy, numba, C libraries) at negligible cost; it is a
      lower bound when the call reuses memory that the allocator kept from earlier calls, and
      can miss spikes shorter than 5 ms.
    - 'tracemalloc': the exact peak of Python-heap allocations (numpy buffers included), measured
      in a SECOND, untimed call of fn (so fn must be repeatable: the runner hands it a fresh rng).
      Misses memory allocated inside numba-compiled code. Doubles the cost of a run.
    - 'none': NaN.
    """
    if memory not in MEMORY_MODES:
        raise ConfigError("runner", "memory", f"{memory!r} is not a memory mode",
                          f"set memory to one of: {', '.join(MEMORY_MODES)}")
    rss0 = _max_rss_mb()
    if memory == "rss":
        with _RssSampler() as sampler:
            t0 = time.perf_counter()
            out = fn()
            elapsed = time.perf_counter() - t0
        peak = max(0.0, (sampler.peak - sampler.base) / 1e6)
    else:
        t0 = time.perf_counter()
        out = fn()
        elapsed = time.perf_counter() - t0
        peak = _traced_peak_mb(fn) if memory == "tracemalloc" else float("nan")
    return out, elapsed, peak, max(0.0, _max_rss_mb() - rss0)


def pooled_aggregates(runs: list[TraceRun]) -> dict[str, float]:
    """Aggregates over a group of traces (one session of one cell).

    Errors are pooled over every step of every trace, as the paper reports them; runtime is the
    total, rtf the total runtime over the total duration, latency the median over traces, memory
    the maximum.
    """
    if not runs:
        return {}
    out: dict[str, float] = {}
    t_all = []
    for joint in ("elbow", "wrist"):
        err = np.concatenate([getattr(r.errors, f"{joint}_cm") for r in runs])
        out[f"{joint}_median_cm"] = float(np.median(err))
        out[f"{joint}_mean_cm"] = float(np.mean(err))
        out[f"{joint}_p90_cm"] = float(np.quantile(err, 0.9))
        # Slope of the pooled errors against time since each trace's start.
        t_all = np.concatenate([r.errors.t - r.trace.t0 for r in runs])
        out[f"{joint}_slope_cm_per_min"] = slope_per_minute(t_all, err)
    runtime = float(sum(r.runtime_s for r in runs))
    duration = float(sum(r.trace.duration for r in runs))
    out["runtime_s"] = runtime
    out["rtf"] = runtime / duration if duration > 0 else float("nan")
    out["latency_s"] = float(np.median([latency_s(r.estimates) for r in runs]))
    out["peak_mem_mb"] = float(np.max([r.peak_mem_mb for r in runs]))
    out["rss_delta_mb"] = float(np.max([r.rss_delta_mb for r in runs]))
    out["duration_s"] = duration
    out["n_steps"] = float(len(t_all))
    from armtrak_bench.evaluation.scoring import COVERAGE_LEVELS, concat, summarise

    # Pooled over every scored step of the runs with a posterior, with the coverage curve at
    # COVERAGE_LEVELS (calibration plot); absent when no run has one (see Metric.needs_posterior).
    scored = [r for r in runs if r.estimates.posterior is not None]
    if scored:
        out.update(summarise(concat([r.scores for r in scored]), COVERAGE_LEVELS))
    return out


def error_quantiles(errors_cm: np.ndarray, n: int = 21) -> list[float]:
    """The error at n evenly spaced quantiles 0..1: a compact CDF for reports."""
    return [float(v) for v in np.quantile(errors_cm, np.linspace(0.0, 1.0, n))]


def error_over_time(run: TraceRun, bin_s: float = 5.0) -> dict[str, list[float]]:
    """Mean elbow and wrist error per time bin since the trace start (empty bins are dropped)."""
    e = run.errors
    rel = e.t - run.trace.t0
    idx = np.floor(rel / bin_s).astype(int)
    keep = np.unique(idx)
    return {
        "t_s": [float((k + 0.5) * bin_s) for k in keep],
        "elbow_cm": [float(e.elbow_cm[idx == k].mean()) for k in keep],
        "wrist_cm": [float(e.wrist_cm[idx == k].mean()) for k in keep],
    }
