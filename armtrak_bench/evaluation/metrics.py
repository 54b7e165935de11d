"""Metrics: per-step elbow and wrist errors, their aggregates, and the cost of an estimate.

A metric is defined once, as a :class:`Metric`: a name, a unit, a direction
(``higher_is_better``), ``compute(run) -> float`` on one :class:`TraceRun` (one estimator on one
trace), ``pool(group) -> float`` on a :class:`RunGroup` (the traces of one session: errors pooled
over every step, runtime summed, rtf total over total, latency the median over traces, memory
the maximum, scores pooled over steps), and whether it is a column of summary.csv and of the
printed table. ``METRICS`` lists them in table order; the per-trace records, the session
aggregates (``pooled_aggregates``) and the summary columns all derive from it. Errors are in cm,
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
from typing import Any, Callable, Sequence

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


class RunGroup:
    """The runs of a group of traces (one session of one cell, or all of its traces), with what
    the pooling rules read computed once: every scored step of every trace, the totals, and the
    probabilistic scores pooled over the steps of the runs that have a posterior."""

    def __init__(self, runs: Sequence[TraceRun]):
        self.runs = list(runs)
        self._errors: StepErrors | None = None
        self._scores: dict[str, float] | None = None

    @property
    def errors(self) -> StepErrors:
        """Every scored step of every trace; ``t`` is the time since each trace's start."""
        if self._errors is None:
            self._errors = StepErrors(
                t=np.concatenate([r.errors.t - r.trace.t0 for r in self.runs]),
                elbow_cm=np.concatenate([r.errors.elbow_cm for r in self.runs]),
                wrist_cm=np.concatenate([r.errors.wrist_cm for r in self.runs]))
        return self._errors

    @property
    def runtime_s(self) -> float:
        return float(sum(r.runtime_s for r in self.runs))

    @property
    def duration_s(self) -> float:
        return float(sum(r.trace.duration for r in self.runs))

    @property
    def has_posterior(self) -> bool:
        return any(r.estimates.posterior is not None for r in self.runs)

    @property
    def score_summary(self) -> dict[str, float]:
        """The scores pooled over every scored step of the runs with a posterior, with the
        coverage at every level of scoring.COVERAGE_LEVELS (the calibration curve)."""
        if self._scores is None:
            from armtrak_bench.evaluation.scoring import COVERAGE_LEVELS, concat, summarise

            scored = [r.scores for r in self.runs if r.estimates.posterior is not None]
            self._scores = summarise(concat(scored), COVERAGE_LEVELS) if scored else {}
        return self._scores


@dataclass(frozen=True)
class Metric:
    """One number per trace run, and the rule that pools it over a group of traces.

    The one definition of a metric: ``compute`` gives the per-trace value of the result
    documents, ``pool`` the per-session aggregate (and session 'all'), ``summary`` and
    ``in_table`` make it a column of summary.csv and of the table printed after a run, in the
    order of METRICS. Adding a metric is adding one Metric to METRICS (docs/contributing/metric.md).
    """

    name: str
    unit: str
    higher_is_better: bool
    compute: Callable[[TraceRun], float]
    """The value on one trace run."""
    pool: Callable[[RunGroup], float]
    """The value over a group of traces, from the group's runs (e.g. ``pooled_steps``: the
    statistic over every step of every trace, as the paper reports errors, never a mean of
    per-trace values)."""
    doc: str = ""
    needs_posterior: bool = False
    """Only for estimates with a posterior: compute_metrics leaves it out otherwise (absent from
    the result document, NaN in summary.csv and the tables; a NaN would not survive the JSON
    round trip, which stores it as null); pooled_aggregates leaves it out of a group in which
    no run has a posterior."""
    summary: bool = True
    """A column of summary.csv (metric columns in METRICS order)."""
    in_table: bool = False
    """A column of the markdown table printed after a run (in METRICS order)."""

    def __post_init__(self):
        where = f"metric '{self.name}'"
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise ConfigError("metric", "name", f"{self.name!r} is not an identifier",
                              "name a metric like wrist_p95_cm (letters, digits, underscores)")
        for knob in ("compute", "pool"):
            if not callable(getattr(self, knob)):
                raise ConfigError(where, knob, f"is {getattr(self, knob)!r}, not a function",
                                  f"give {knob} a function of the "
                                  + ("TraceRun" if knob == "compute" else "RunGroup (e.g. pooled_steps(...))"))
        if self.in_table and not self.summary:
            raise ConfigError(where, "in_table", "is true but summary is false",
                              "a table column is also a summary.csv column: set summary=True")


# Per-trace rules ------------------------------------------------------------------------------

def _quantile(joint: str, q: float) -> Callable[[TraceRun], float]:
    return lambda run: float(np.quantile(getattr(run.errors, f"{joint}_cm"), q))


def _mean(joint: str) -> Callable[[TraceRun], float]:
    return lambda run: float(np.mean(getattr(run.errors, f"{joint}_cm")))


def _slope(joint: str) -> Callable[[TraceRun], float]:
    return lambda run: slope_per_minute(run.errors.t, getattr(run.errors, f"{joint}_cm"))


def _score(name: str) -> Callable[[TraceRun], float]:
    return lambda run: float(run.score_summary[name])


def latency_s(estimates: Estimates) -> float:
    """Algorithmic latency: median of emitted_at - t, seconds (trace time, not wall time)."""
    return float(np.median(estimates.emitted_at - estimates.t)) if len(estimates.t) else float("nan")


def _rtf(run: TraceRun) -> float:
    return run.runtime_s / run.trace.duration if run.trace.duration > 0 else float("nan")


# Pooling rules: functions of a RunGroup ---------------------------------------------------------

def pooled_steps(statistic: Callable[[StepErrors], float]) -> Callable[[RunGroup], float]:
    """The statistic over every scored step of every trace of the group (t: since each trace's
    start), e.g. ``pooled_steps(lambda e: np.quantile(e.wrist_cm, 0.95))``."""
    return lambda group: float(statistic(group.errors))


def summed(per_trace: Callable[[TraceRun], float]) -> Callable[[RunGroup], float]:
    """The sum over the group's traces (e.g. runtime)."""
    return lambda group: float(sum(per_trace(r) for r in group.runs))


def ratio_of_sums(num: Callable[[TraceRun], float], den: Callable[[TraceRun], float]) -> Callable[[RunGroup], float]:
    """sum(num) / sum(den) over the group's traces (NaN when the denominator is not > 0), e.g.
    the real-time factor: total runtime / total duration."""
    def pool(group: RunGroup) -> float:
        n = float(sum(num(r) for r in group.runs))
        d = float(sum(den(r) for r in group.runs))
        return n / d if d > 0 else float("nan")
    return pool


def median_over_traces(per_trace: Callable[[TraceRun], float]) -> Callable[[RunGroup], float]:
    """The median of the per-trace values."""
    return lambda group: float(np.median([per_trace(r) for r in group.runs]))


def max_over_traces(per_trace: Callable[[TraceRun], float]) -> Callable[[RunGroup], float]:
    """The largest per-trace value (e.g. peak memory)."""
    return lambda group: float(np.max([per_trace(r) for r in group.runs]))


def pooled_score(name: str) -> Callable[[RunGroup], float]:
    """A probabilistic score pooled over every scored step of the runs with a posterior."""
    return lambda group: float(group.score_summary[name])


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
_SCORE = {suffix: (unit, hib, doc) for suffix, unit, hib, doc in SCORE_METRICS}


def _error_stat(joint: str, stat: str, **flags) -> Metric:
    """An error statistic of one joint, pooled over every step. The median is np.quantile(., 0.5)
    per trace and np.median pooled, which can differ in the last bit: each keeps the function
    its stored values were computed with."""
    per_trace, pooled = {
        "median": (_quantile(joint, 0.5), lambda e: np.median(getattr(e, f"{joint}_cm"))),
        "mean": (_mean(joint), lambda e: np.mean(getattr(e, f"{joint}_cm"))),
        "p90": (_quantile(joint, 0.9), lambda e: np.quantile(getattr(e, f"{joint}_cm"), 0.9)),
    }[stat]
    return Metric(f"{joint}_{stat}_cm", "cm", False, per_trace, pooled_steps(pooled),
                  f"{stat} of the per-step {joint} error", **flags)


def _slope_metric(joint: str) -> Metric:
    return Metric(f"{joint}_slope_cm_per_min", "cm/min", False, _slope(joint),
                  pooled_steps(lambda e: slope_per_minute(e.t, getattr(e, f"{joint}_cm"))),
                  f"least-squares slope of the {joint} error over time (pooled: against the time "
                  "since each trace's start)")


def _score_metric(joint: str, suffix: str, summary: bool = True) -> Metric:
    unit, hib, doc = _SCORE[suffix]
    name = f"{joint}_{suffix}"
    return Metric(name, unit, hib, _score(name), pooled_score(name), f"{joint}: {doc}",
                  needs_posterior=True, summary=summary)


def _runtime(run: TraceRun) -> float:
    return float(run.runtime_s)


def _duration(run: TraceRun) -> float:
    return float(run.trace.duration)


def _latency(run: TraceRun) -> float:
    return latency_s(run.estimates)


def _peak_mem(run: TraceRun) -> float:
    return float(run.peak_mem_mb)


def _rss_delta(run: TraceRun) -> float:
    return float(run.rss_delta_mb)


_TABLE = dict(in_table=True)
METRICS: tuple[Metric, ...] = (
    _error_stat("elbow", "median", **_TABLE),
    _error_stat("wrist", "median", **_TABLE),
    _error_stat("elbow", "p90", **_TABLE),
    _error_stat("wrist", "p90", **_TABLE),
    Metric("runtime_s", "s", False, _runtime, summed(_runtime), "wall-clock time of estimate()", **_TABLE),
    Metric("rtf", "1", False, _rtf, ratio_of_sums(_runtime, _duration),
           "real-time factor: runtime / trace duration (pooled: total runtime / total duration)", **_TABLE),
    Metric("latency_s", "s", False, _latency, median_over_traces(_latency),
           "median of emitted_at - t (pooled: median over traces)", **_TABLE),
    Metric("peak_mem_mb", "MB", False, _peak_mem, max_over_traces(_peak_mem),
           "peak memory of estimate() (method: the run's memory mode; pooled: the maximum)", **_TABLE),
    Metric("rss_delta_mb", "MB", False, _rss_delta, max_over_traces(_rss_delta),
           "rise of the process max RSS during estimate() (pooled: the maximum)", summary=False),
    _error_stat("elbow", "mean"),
    _error_stat("wrist", "mean"),
    _slope_metric("elbow"),
    _slope_metric("wrist"),
    _score_metric("elbow", "energy_cm"),
    _score_metric("wrist", "energy_cm"),
    _score_metric("elbow", "logscore"),
    _score_metric("wrist", "logscore"),
    _score_metric("elbow", "cov50"),
    _score_metric("elbow", "cov90"),
    _score_metric("wrist", "cov50"),
    _score_metric("wrist", "cov90"),
    _score_metric("elbow", "radius50_cm", summary=False),
    _score_metric("wrist", "radius50_cm", summary=False),
    _score_metric("elbow", "radius90_cm"),
    _score_metric("wrist", "radius90_cm"),
    _score_metric("elbow", "spread_cm", summary=False),
    _score_metric("wrist", "spread_cm", summary=False),
    _score_metric("elbow", "calib_ratio"),
    _score_metric("wrist", "calib_ratio"),
)
"""The default metric set, in table order: every run computes each per trace and pools it per
session; ``summary`` / ``in_table`` pick the columns of summary.csv and the printed table."""

METRIC_BY_NAME = {m.name: m for m in METRICS}


def summary_metrics(metrics: Sequence[Metric] = METRICS) -> list[str]:
    """The metric columns of summary.csv, in order."""
    return [m.name for m in metrics if m.summary]


def table_metrics(metrics: Sequence[Metric] = METRICS) -> list[str]:
    """The metric columns of the table printed after a run, in order."""
    return [m.name for m in metrics if m.in_table]


def check_metric_names(names: Sequence[str], where: str) -> tuple[str, ...]:
    """``names`` unchanged if each is a metric of METRICS; else a ConfigError naming ``where``
    (a table's explicit selection of metrics fails loudly when a metric is renamed)."""
    unknown = [n for n in names if n not in METRIC_BY_NAME]
    if unknown:
        raise ConfigError(where, "metrics", f"names {', '.join(map(repr, unknown))}, not a metric of "
                          "metrics.METRICS", f"choose from: {', '.join(METRIC_BY_NAME)}")
    return tuple(names)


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


def pooled_aggregates(runs: Sequence[TraceRun], metrics: Sequence[Metric] = METRICS) -> dict[str, float]:
    """Aggregates over a group of traces (one session of one cell): each metric's ``pool`` rule,
    then the group's facts (group_facts). Metrics that need a posterior are left out when no
    run of the group has one."""
    if not runs:
        return {}
    group = RunGroup(runs)
    out = {m.name: m.pool(group) for m in metrics if group.has_posterior or not m.needs_posterior}
    out.update({k: v for k, v in group_facts(group).items() if k not in out})
    return out


def group_facts(group: RunGroup) -> dict[str, float]:
    """What describes a group rather than scores it: its total duration (s), its scored steps,
    and, when a run of it has a posterior, the pooled coverage at every level of
    scoring.COVERAGE_LEVELS (the calibration figure's curve; its 50% and 90% points are also the
    metrics ``*_cov50`` and ``*_cov90``)."""
    from armtrak_bench.evaluation.scoring import COVERAGE_LEVELS, JOINTS

    out = {"duration_s": group.duration_s, "n_steps": float(len(group.errors.t))}
    if group.has_posterior:
        curve = [f"{j}_cov{round(100 * a):02d}" for j in JOINTS for a in COVERAGE_LEVELS]
        out.update({k: group.score_summary[k] for k in curve})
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
