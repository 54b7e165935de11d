"""The fault table: each estimator under each named fault chain, error during and after the fault.

    python -m armtrak_bench.commands.fault_table                      # writes results/tables/faults.md
    python -m armtrak_bench.commands.fault_table --users 2 --grid-cm 10 --out faults-small.md

For every orientation source asked for (default: the oracle, and the complementary filter, which
reads the gyro and the magnetometer, so that sensor faults reach the estimators), every estimator
config (conf/estimator/*.yaml, with a coarser grid for speed) and every fault chain
(conf/faults/*.yaml), it runs a small simulated set and pools the per-step elbow errors of all
traces:

- during: steps inside the fault window (from the first window start to the last window end);
- after: steps in the ``after_s`` seconds after the fault ends;
- recovery: the smallest delay R (in steps of the HMM rate) such that, for R and every longer
  delay that still fits in the traces, the pooled median error over [end + R, end + R + after_s)
  is within ``tol_cm`` of the clean run's over the same span. '>X' means it never got there
  within the traces.

Every run is the runner's own (``runner.run_trace``): per-trace generators from
``runner.trace_rngs``, the orientation source's view, then the faults' torso-view hooks
(``faults.apply_torso_faults``), then the estimator on the truth-free trace, scored against the
truth interpolated at its output times (``run.errors``).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from armtrak_bench.datasets import faults as F
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.transformed import from_config
from armtrak_bench.estimator import Estimator
from armtrak_bench.evaluation.runner import run_trace
from armtrak_bench.orientation.sources import OrientationSource
from armtrak_bench.paths import RESULTS_DIR
from armtrak_bench.types import Trace

DEFAULT_OUT = RESULTS_DIR / "tables" / "faults.md"
DEFAULT_SOURCES = ("oracle", "complementary")
CHAIN_ORDER = ("dropout", "jitter", "saturation", "magnetic", "drift", "cloud_miss", "empty_cloud", "all")
"""Column order of the table (chains not listed follow, alphabetically)."""
DEFAULT_SUITE = "fault_table"
"""conf/suite/NAME.yaml: the estimators of the table when none are named."""


@dataclass
class Run:
    """One estimator on one trace: per-step times and elbow errors, and the fault span."""

    t: np.ndarray
    elbow_cm: np.ndarray
    start: float
    end: float
    finite: bool
    info: Mapping[str, Any] = field(default_factory=dict)


def run_one(estimator: Estimator, trace: Trace, orientation: OrientationSource, seed: int = 0,
            span: tuple[float, float] | None = None) -> Run:
    """Run and score one trace as the benchmark does (runner.run_trace: the faulty trace's log
    carries the torso-view hooks); ``span`` (start, end) defaults to the trace's fault windows."""
    run = run_trace(estimator, trace, orientation, seed)
    est = run.estimates
    finite = bool(np.all(np.isfinite(est.elbow)) and np.all(np.isfinite(est.wrist)))
    if span is None:
        windows = F.fault_windows(trace)
        span = (min(w[0] for w in windows), max(w[1] for w in windows)) if windows else (math.nan,) * 2
    return Run(t=np.asarray(run.errors.t), elbow_cm=np.asarray(run.errors.elbow_cm), start=span[0],
               end=span[1], finite=finite, info=dict(est.info))


def pooled_median(runs: Iterable[Run], lo: Sequence[float], hi: Sequence[float]) -> float:
    """Median elbow error over the steps of each run with lo[i] <= t < hi[i] (NaN if none)."""
    vals = [r.elbow_cm[(r.t >= a) & (r.t < b)] for r, a, b in zip(runs, lo, hi)]
    vals = np.concatenate(vals) if vals else np.empty(0)
    return float(np.median(vals)) if vals.size else math.nan


def recovery_time(faulty: Sequence[Run], clean: Sequence[Run], after_s: float, tol_cm: float,
                  step_s: float = 0.2) -> tuple[float, float]:
    """(recovery time R, largest delay tested); R = inf if the level never returned.

    R is the smallest delay from which on, at every tested delay, the pooled median error over
    [end + d, end + d + after_s) exceeds the clean run's (same traces, same span) by at most
    ``tol_cm``. Delays are tested in ``step_s`` steps while the span fits in every trace.
    """
    ends = np.array([r.end for r in faulty])
    room = min(float(r.t[-1]) for r in faulty) - float(ends.max()) - after_s
    delays = np.arange(0.0, max(room, 0.0) + 1e-9, step_s)
    ok = []
    for d in delays:
        lo, hi = ends + d, ends + d + after_s
        ok.append(pooled_median(faulty, lo, hi) <= pooled_median(clean, lo, hi) + tol_cm)
    ok = np.array(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return math.inf, float(delays[-1]) if delays.size else 0.0
    bad = np.flatnonzero(~ok)
    return (float(delays[bad[-1] + 1]) if bad.size else 0.0), float(delays[-1])


@dataclass
class Cell:
    """Pooled numbers of one (orientation, estimator, fault)."""

    during: float
    after: float
    clean_during: float
    clean_after: float
    recovery_s: float
    max_delay_s: float
    finite: bool
    runtime_s: float


def evaluate(estimators: Mapping[str, Estimator], chains: Sequence[str], dataset: Dataset,
             orientation: OrientationSource, seed: int = 0, after_s: float = 3.0,
             tol_cm: float = 3.0, progress: bool = False) -> dict[tuple[str, str], Cell]:
    """Pooled during/after errors and recovery times of every estimator under every chain."""
    base = [dataset.load(i) for i in dataset.trace_ids()]
    faulty_sets = {c: [from_config(dataset, F.load_chain_config(c)).load(i) for i in dataset.trace_ids()]
                   for c in chains}
    out = {}
    for name, est in estimators.items():
        clean_runs = [run_one(est, tr, orientation, seed, (math.nan, math.nan)) for tr in base]
        for chain in chains:
            t0 = time.perf_counter()
            traces = faulty_sets[chain]
            spans = []
            for tr in traces:
                w = F.fault_windows(tr)
                spans.append((min(a for a, _ in w), max(b for _, b in w)))
            faulty = [run_one(est, tr, orientation, seed, s) for tr, s in zip(traces, spans)]
            clean = [replace(r, start=s[0], end=s[1]) for r, s in zip(clean_runs, spans)]
            starts, ends = np.array(spans).T
            rec, max_d = recovery_time(faulty, clean, after_s, tol_cm)
            out[(name, chain)] = Cell(
                during=pooled_median(faulty, starts, ends), after=pooled_median(faulty, ends, ends + after_s),
                clean_during=pooled_median(clean, starts, ends), clean_after=pooled_median(clean, ends, ends + after_s),
                recovery_s=rec, max_delay_s=max_d, finite=all(r.finite for r in faulty),
                runtime_s=time.perf_counter() - t0)
            if progress:
                c = out[(name, chain)]
                print(f"  {name:26s} {chain:12s} during {c.during:6.1f} (clean {c.clean_during:5.1f})  "
                      f"after {c.after:6.1f} (clean {c.clean_after:5.1f})  recovery {c.recovery_s:.1f} s"
                      f"  [{c.runtime_s:.1f} s]", file=sys.stderr, flush=True)
    return out


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "NaN"
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.1f}"


def markdown_tables(cells: Mapping[tuple[str, str], Cell], estimators: Sequence[str],
                    chains: Sequence[str], source: str) -> str:
    """Two markdown tables for one orientation source: errors, then recovery times."""

    def table(text) -> list[str]:  # one row per estimator, one column per fault chain
        rows = ["| estimator | " + " | ".join(chains) + " |", "|---" * (len(chains) + 1) + "|"]
        return rows + [f"| {name} | " + " | ".join(text(cells[(name, chain)]) for chain in chains)
                       + " |" for name in estimators]

    def error(c: Cell) -> str:
        flag = "" if c.finite else " **non-finite!**"
        return f"{_fmt(c.during)} / {_fmt(c.after)} ({_fmt(c.clean_during)} / {_fmt(c.clean_after)}){flag}"

    def recovery(c: Cell) -> str:
        return f">{c.max_delay_s:.1f}" if not math.isfinite(c.recovery_s) else f"{c.recovery_s:.1f}"

    lines = [f"#### Orientation source: {source}", "",
             "Median elbow error (cm), pooled over the traces: **during** the fault window / in the "
             "3 s **after** it. The clean run's figures over the same spans are in brackets.", ""]
    lines += table(error)
    lines += ["", "Recovery time (s): delay after the fault's end from which the pooled median "
              "error over the next 3 s stays within 3 cm of the clean run's ('>X': not within the traces).", ""]
    lines += table(recovery)
    return "\n".join(lines) + "\n"


def load_estimators(names: Sequence[str] | None, grid_cm: float,
                    overrides: Mapping[str, Any] | None = None) -> dict[str, Estimator]:
    """Estimators from conf/estimator/NAME.yaml (default: the members of conf/suite/fault_table.yaml),
    built through the registry, every knob of a class's ``resolution_knobs`` set to grid_cm (the
    class says which of its knobs set its spatial resolution: framework code never names them);
    ``overrides`` set other knobs where a config has them (e.g. fewer particles for tests)."""
    from armtrak_bench import registry

    names = list(names) if names else registry.suite_members(DEFAULT_SUITE)
    out = {}
    for name in names:
        if name not in registry.group_names("estimator"):
            raise registry.unknown_name_error("estimator", name)
        cls = registry.resolve_target(registry.load_config("estimator", name).get("_target_"),
                                      f"estimator '{name}'", "estimator")
        resolution = {k: float(grid_cm) for k in getattr(cls, "resolution_knobs", ())}
        out[name] = registry.build("estimator", name, {**resolution, **dict(overrides or {})}, known_only=True)
    return out

def load_orientation(name: str) -> OrientationSource:
    from armtrak_bench import registry

    return registry.build("orientation", name)


def fault_set(users: int, duration_s: float, seed: int) -> Dataset:
    """The small simulated set of the table: free-form traces, one per user, cached."""
    from armtrak_bench.datasets.simulated import SimulatedDataset

    return SimulatedDataset(name="fault_table", n_users=users, sessions=("free_form",),
                            free_form_s=duration_s, seed=seed)
