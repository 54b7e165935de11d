"""Run benchmark cells: (estimator, dataset, orientation source, seed) -> one result document.

For each trace of the dataset the runner

1. derives two generators from (seed, a stable hash of the trace id): one for the orientation
   source, one for the estimator, so that results do not depend on trace order and changing the
   orientation noise does not change the estimator's random stream;
2. builds the TorsoView with the orientation source (on the trace WITH truth: only the oracle
   source may read it), then applies the torso-view hooks of any faults the dataset injected
   (``faults.apply_torso_faults``): :func:`estimator_input`;
3. calls ``estimator.estimate(trace.without_truth().with_torso(view), rng)``: ground truth never
   reaches an estimator;
4. scores the estimates against the truth (metrics.py), timing the call and its peak memory.

Steps 1-4 are :func:`run_trace` (estimator, trace, orientation source, seed) -> TraceRun, the one
implementation of "run one trace as the benchmark does": the reports that rerun estimators (the
fault table, the paper's trajectory figure, the scoring, soft-cloud and sync reports) call it too.

Compilation is not runtime. The compiled estimators (numba) pay their compile time on their first
call in a process: tens of seconds on a fresh machine, which would stay in the stored runtime and
real-time factor for good. So before the first timed trace of a cell the runner calls the
estimator once, untimed for the metrics, on the first ``WARMUP_S`` seconds of that trace (the whole
trace if a prefix is refused, e.g. as too short), with a generator of its own so that no result
depends on the warm-up. The warm-up's wall time is kept apart, in the result's
``measurement.warmup_s`` (the summary's ``warmup_s`` column): it holds the compile time of what the
cell's first call compiled, and is about the prefix's runtime when nothing was left to compile.
A code path that only long traces reach (e.g. the checkpointed lattice) may still compile inside
a timed call. With an empty numba cache, ``run_cells`` first makes the cells' warm-up calls for
their kernel families side by side in child processes (evaluation/warmup.py), so that the cells'
own warm-ups load what was compiled.

Aggregates are pooled per session (and over all traces as session 'all'). With a results store
(``store_dir``) a finished cell is loaded instead of recomputed.

Priors (issue 4): with ``prior='leave_one_user_out'`` the estimator of each user's traces gets
``dataclasses.replace(estimator, prior=armtrak_bench.arm.priors.fit_prior(other_users_traces))``.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from collections import OrderedDict, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from armtrak_bench.datasets.base import Dataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.estimator import Estimator
from armtrak_bench.evaluation.metrics import (METRICS, Metric, TraceRun, compute_metrics, error_over_time,
                                              error_quantiles, measure, pooled_aggregates)
from armtrak_bench.orientation.sources import OrientationSource
from armtrak_bench.evaluation.results import (CellKey, check_output_dir, clean_stale_temp_files,
                                              find_finished, keep_aside, make_document, result_path,
                                              write_json_atomic)
from armtrak_bench.hashing import stable_hash, text_int64, to_jsonable
from armtrak_bench.types import Estimates, TorsoView, Trace

log = logging.getLogger(__name__)

PRIOR_MODES = ("none", "leave_one_user_out")
WARMUP_S = 4.0
"""Seconds of the first trace that the untimed warm-up call of a cell runs on."""


def trace_hash(trace_id: str) -> int:
    """A 64-bit integer from the trace id, the same on every machine and Python run."""
    return text_int64(trace_id)


def trace_rngs(seed: int, trace_id: str) -> tuple[np.random.Generator, np.random.Generator]:
    """(estimator rng, orientation rng) of one trace: default_rng([seed, h]) and ([seed, h, 1])."""
    h = trace_hash(trace_id)
    return np.random.default_rng([seed, h]), np.random.default_rng([seed, h, 1])


def hashed_knobs(estimator: Estimator, prior_mode: str = "none") -> dict[str, Any]:
    """The knobs that identify a cell. With a fitted prior mode the ``prior`` knob is left out:
    it is derived from the data, and the cell key records the mode instead."""
    return {k: v for k, v in estimator.knobs().items() if not (k == "prior" and prior_mode != "none")}


def knob_hash(estimator: Estimator, prior_mode: str = "none") -> str:
    """Hash of the estimator's registered name (its class's ``name``), its optional code
    ``version`` and its knobs (see hashed_knobs). Not the module path: moving code never
    invalidates a stored result (tests/unit/test_runner.py checks it)."""
    knobs = hashed_knobs(estimator, prior_mode)
    cls = type(estimator)
    return stable_hash({"estimator": cls.name, "version": getattr(cls, "version", None),
                        "knobs": knobs})


@dataclass(frozen=True)
class Cell:
    """One unit of work and of storage."""

    estimator_name: str
    """Registered name (conf/estimator/NAME.yaml), used in tables and file names."""
    estimator: Estimator
    dataset_name: str
    """Config name of the dataset (e.g. sim_quick)."""
    dataset: Dataset
    orientation: OrientationSource
    seed: int = 0
    prior: str = "none"
    """'none' or 'leave_one_user_out'."""
    config: Mapping[str, Any] = field(default_factory=dict)
    """The resolved config that produced this cell (recorded in the result)."""

    def __post_init__(self):
        if self.prior not in PRIOR_MODES:
            raise ConfigError("runner", "prior", f"{self.prior!r} is not a prior mode",
                              f"set prior to one of {', '.join(PRIOR_MODES)}")
        if self.prior != "none" and "prior" not in {f.name for f in dataclasses.fields(self.estimator)}:
            raise ConfigError(f"estimator '{self.estimator_name}'", "prior",
                              f"prior={self.prior} was asked for, but this estimator has no 'prior' knob",
                              "set prior=none, or choose an estimator that takes a posture prior")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError("runner", "seed", f"{self.seed!r} is not an integer >= 0",
                              "set seed to a non-negative integer")

    @property
    def orientation_name(self) -> str:
        return getattr(self.orientation, "name", type(self.orientation).__name__)

    def key(self) -> CellKey:
        return CellKey(
            estimator=self.estimator_name, knob_hash=knob_hash(self.estimator, self.prior),
            dataset=self.dataset_name, dataset_version=str(self.dataset.version),
            orientation=self.orientation_name,
            orientation_hash=stable_hash(to_jsonable(self.orientation)),
            seed=int(self.seed), prior=self.prior,
        )


def _user(trace: Trace) -> Any:
    if "user" not in trace.meta:
        raise DataError(f"trace '{trace.trace_id}'", "meta.user", "is missing",
                        "leave-one-user-out priors need the user of every trace")
    return trace.meta["user"]


class _PriorCache:
    """Fits one prior per held-out user, on the other users' traces, once per cell."""

    def __init__(self, traces: list[Trace]):
        self.traces = traces
        self.by_user: dict[Any, Any] = {}

    def for_user(self, user) -> Any:
        if user not in self.by_user:
            try:
                from armtrak_bench.arm.priors import fit_prior
            except ImportError as exc:
                raise ConfigError("runner", "prior", f"armtrak_bench.arm.priors is not available ({exc})",
                                  "set prior=none until the posture priors are installed") from None
            train = [t for t in self.traces if _user(t) != user]
            if not train:
                raise DataError("dataset", "meta.user", "has a single user, so leave-one-user-out "
                                "has no training traces", "use a dataset with at least two users")
            self.by_user[user] = fit_prior(train)
        return self.by_user[user]


class ViewCache:
    """TorsoViews shared by the cells of a suite that differ only in the estimator.

    An estimated orientation source can cost seconds per trace (docs/sensor_pipeline.md measures
    each source's runtime, with its command), and its view depends only on (source and knobs, dataset and version, trace,
    seed), so recomputing it for every estimator is waste. Least recently used views are dropped
    beyond ``max_mb``.
    """

    def __init__(self, max_mb: float = 512.0):
        self.max_bytes = max_mb * 1e6
        self._views: "OrderedDict[tuple, TorsoView]" = OrderedDict()
        self._bytes = 0.0
        self.hits = self.misses = 0

    @staticmethod
    def _size(view: TorsoView) -> float:
        extra = view.facing_ok.nbytes if view.facing_ok is not None else 0
        return float(view.t.nbytes + view.quat_watch.nbytes + view.accel.nbytes + extra)

    def get(self, key: tuple, make) -> TorsoView:
        if key in self._views:
            self.hits += 1
            self._views.move_to_end(key)
            return self._views[key]
        self.misses += 1
        view = make()
        self._views[key] = view
        self._bytes += self._size(view)
        while self._bytes > self.max_bytes and len(self._views) > 1:
            _, old = self._views.popitem(last=False)
            self._bytes -= self._size(old)
        return view


SHARED_VIEWS = ViewCache()
"""The process-wide view cache of run_cells."""


def _source_view(orientation: OrientationSource, trace: Trace, seed: int) -> TorsoView:
    _, orient_rng = trace_rngs(int(seed), trace.trace_id)
    log.debug("trace %s: estimator rng default_rng([%d, %d]), orientation rng default_rng([%d, %d, 1])",
              trace.trace_id, seed, trace_hash(trace.trace_id), seed, trace_hash(trace.trace_id))
    return orientation.torso_view(trace, orient_rng)


def estimator_input(trace: Trace, orientation: OrientationSource, seed: int = 0,
                    view: TorsoView | None = None) -> Trace:
    """What an estimator sees of a trace: no truth, and the orientation source's torso view built
    with the trace's orientation generator (``view``, if already built so), with the torso-view
    hooks of any faults the dataset injected applied (a no-op without faults)."""
    if view is None:
        view = _source_view(orientation, trace, seed)
    # Orientation faults (issue 7) act on the view, whatever source built it.
    from armtrak_bench.datasets.faults import apply_torso_faults

    return trace.without_truth().with_torso(apply_torso_faults(trace, view))


def blind_trace(cell: Cell, trace: Trace, views: ViewCache | None = None) -> Trace:
    """estimator_input with the cell's orientation source and seed; the source's view is shared
    through ``views`` when given (keyed by source, dataset version, trace and seed)."""
    view = None
    if views is not None:
        key = cell.key()
        view = views.get((key.orientation, key.orientation_hash, key.dataset, key.dataset_version,
                          trace.trace_id, key.seed),
                         lambda: _source_view(cell.orientation, trace, cell.seed))
    return estimator_input(trace, cell.orientation, cell.seed, view)


def run_trace(estimator: Estimator, trace: Trace, orientation: OrientationSource, seed: int = 0, *,
              memory: str = "none", blind: Trace | None = None, where: str | None = None) -> TraceRun:
    """One trace run as the benchmark runs it: THE way to get an estimator's TraceRun
    (estimates, cost, and through ``run.errors`` / ``run.scores`` its errors and scores against
    the truth), for the runner and every report that reruns an estimator.

    The estimator gets estimator_input(trace, orientation, seed) (``blind``, if already built
    so) and the trace's estimator generator (trace_rngs); the call is timed and its memory
    measured by ``memory`` (metrics.measure; 'none' for reports). Faults are injected before the
    call: a faulty trace (datasets.transformed) carries its log, whose torso-view hooks
    estimator_input applies. ``where`` names the estimator in errors."""
    if trace.truth is None:
        raise DataError(f"trace '{trace.trace_id}'", "truth", "is missing, so it cannot be scored",
                        "run only traces with ground truth")
    if blind is None:
        blind = estimator_input(trace, orientation, seed)
    # A fresh generator per call: memory='tracemalloc' calls the estimator a second time.
    estimates, runtime, peak, rss = measure(
        lambda: estimator.estimate(blind, trace_rngs(int(seed), trace.trace_id)[0]), memory)
    if not isinstance(estimates, Estimates):
        who = where or f"estimator '{getattr(type(estimator), 'name', type(estimator).__name__)}'"
        raise DataError(who, "estimate", f"returned {type(estimates).__name__}, not Estimates",
                        "return armtrak_bench.types.Estimates from estimate()")
    return TraceRun(trace=trace, estimates=estimates, runtime_s=runtime, peak_mem_mb=peak,
                    rss_delta_mb=rss)


def trace_record(run: TraceRun, seed: int, metrics: Sequence[Metric] = METRICS) -> dict:
    """The record of one trace run in a result document (docs/running.md, result schema)."""
    trace, estimates = run.trace, run.estimates
    meta = dict(trace.meta)
    return {
        "trace_id": trace.trace_id,
        "user": meta.get("user"),
        "session": meta.get("session"),
        "gesture": meta.get("gesture"),
        "repetition": meta.get("repetition"),
        "duration_s": trace.duration,
        "n_steps": int(len(estimates.t)),
        "n_scored": int(len(run.errors.t)),
        "rng_seed": [int(seed), trace_hash(trace.trace_id)],
        "metrics": compute_metrics(run, tuple(metrics)),
        "error_quantiles": {"q": [i / 20 for i in range(21)],
                            "elbow_cm": error_quantiles(run.errors.elbow_cm),
                            "wrist_cm": error_quantiles(run.errors.wrist_cm)},
        "error_over_time": error_over_time(run),
        "info": to_jsonable(dict(estimates.info)),
    }


def _stream_head(stream, t_end: float):
    if stream is None:
        return None
    keep = stream.t <= t_end
    return dataclasses.replace(stream, t=stream.t[keep], data=stream.data[keep])


def trace_head(trace: Trace, seconds: float) -> Trace:
    """The first ``seconds`` of a trace without truth (its streams and torso view cut alike)."""
    t_end = trace.t0 + seconds
    torso = trace.torso
    if torso is not None:
        keep = torso.t <= t_end
        torso = dataclasses.replace(torso, t=torso.t[keep], quat_watch=torso.quat_watch[keep],
                                    accel=torso.accel[keep],
                                    facing_ok=None if torso.facing_ok is None else torso.facing_ok[keep])
    return dataclasses.replace(trace, truth=None, accel=_stream_head(trace.accel, t_end),
                               gyro=_stream_head(trace.gyro, t_end), mag=_stream_head(trace.mag, t_end),
                               fused={k: _stream_head(v, t_end) for k, v in trace.fused.items()},
                               torso=torso)


def warm_up(estimator: Estimator, blind: Trace, seed: int) -> float:
    """Call the estimator once on the first WARMUP_S seconds of ``blind`` (a blind_trace), so that
    compilation happens here, and return the call's wall seconds (see the module doc). Its
    generator is its own, default_rng([seed, h, 2]), so no result depends on the warm-up."""
    import time

    def rng():
        return np.random.default_rng([int(seed), trace_hash(blind.trace_id), 2])

    t0 = time.perf_counter()
    try:
        estimator.estimate(trace_head(blind, WARMUP_S), rng())
    except (DataError, ConfigError):
        # A prefix can be too short for an estimator: warm up on the whole trace instead. An
        # error of the whole trace is raised by the timed call that follows, not here.
        t0 = time.perf_counter()
        try:
            estimator.estimate(blind, rng())
        except (DataError, ConfigError):
            pass
    return time.perf_counter() - t0


def compute_cell(cell: Cell, progress: bool = True, memory: str = "rss",
                 views: ViewCache | None = None, warmup: bool = True,
                 metrics: Sequence[Metric] = METRICS) -> dict:
    """Run every trace of a cell and return its result document (not stored).

    ``warmup``: call the estimator once untimed before the first timed trace (module doc).
    ``metrics``: what the records and aggregates hold (a stored cell always has METRICS)."""
    from tqdm import tqdm

    ids = cell.dataset.trace_ids()
    if not ids:
        raise DataError(f"dataset '{cell.dataset_name}'", "trace_ids", "is empty",
                        "check the dataset's configuration")
    priors = None
    if cell.prior == "leave_one_user_out":
        all_traces = [cell.dataset.load(i) for i in ids]  # the prior needs the other users' traces
        priors = _PriorCache(all_traces)
        source: Iterable[Trace] = all_traces
    else:
        source = (cell.dataset.load(i) for i in ids)
    records, runs_by_session = [], defaultdict(list)
    warmup_s = None
    bar = tqdm(source, total=len(ids), desc=f"{cell.estimator_name} | {cell.dataset_name} | seed {cell.seed}",
               unit="trace", file=sys.stderr, disable=not progress, leave=False)
    for trace in bar:
        if trace.truth is None:
            raise DataError(f"trace '{trace.trace_id}'", "truth", "is missing, so it cannot be scored",
                            "benchmark only datasets with ground truth")
        est = cell.estimator
        if priors is not None:
            est = dataclasses.replace(est, prior=priors.for_user(_user(trace)))
        blind = blind_trace(cell, trace, views)
        if warmup and warmup_s is None:
            warmup_s = warm_up(est, blind, cell.seed)
        run = run_trace(est, trace, cell.orientation, cell.seed, memory=memory, blind=blind,
                        where=f"estimator '{cell.estimator_name}'")
        records.append(trace_record(run, cell.seed, metrics))
        runs_by_session[str(trace.meta.get("session", "unknown"))].append(run)
    bar.close()
    aggregates = [{"session": s, "n_traces": len(r), "metrics": pooled_aggregates(r, metrics)}
                  for s, r in sorted(runs_by_session.items())]
    every = [r for rs in runs_by_session.values() for r in rs]
    aggregates.append({"session": "all", "n_traces": len(every),
                       "metrics": pooled_aggregates(every, metrics)})
    knobs = hashed_knobs(cell.estimator, cell.prior)
    doc = make_document(cell.key(), cell.config, records, aggregates, knobs=knobs)
    doc["measurement"] = {"memory": memory, "timer": "time.perf_counter, wall clock, one call",
                          "warmup_s": warmup_s, "warmup_trace_s": WARMUP_S if warmup else None}
    return doc


def stored_result(cell: Cell, store_dir: Path) -> dict | None:
    """The cell's finished result document in the store, or None (results.find_finished)."""
    return find_finished(store_dir, cell.key(), cell.dataset.trace_ids())


def run_cell(cell: Cell, store_dir: Path | None = None, rerun: bool = False, progress: bool = True,
             memory: str = "rss", views: ViewCache | None = None) -> tuple[dict, bool]:
    """The result document of a cell and whether it was computed now (False: loaded from store).

    A stored cell is reused only if it is complete and of exactly this cell, with one record per
    trace of the dataset (results.find_finished); anything else there is kept aside with a
    warning and the cell is recomputed."""
    key = cell.key()
    if store_dir is not None:
        clean_stale_temp_files(store_dir)
        if not rerun:
            found = stored_result(cell, store_dir)
            if found is not None:
                log.info("cell %s already finished: %s", key.cell_id, result_path(store_dir, key).name)
                return found, False
    doc = compute_cell(cell, progress=progress, memory=memory, views=views)
    if store_dir is not None:
        store(doc, result_path(store_dir, key))
    return doc, True


def store(doc: dict, path: Path) -> Path:
    """Write a computed result to the store. The work must not be lost if that fails (a disk
    filled up, the folder was removed or replaced by a file meanwhile, or a folder stands at the
    cell's name under rerun=true): the document is then saved in the temp folder and the
    DataError names both places."""
    try:
        if Path(path).is_dir():  # only under rerun=true: find_finished moves it aside otherwise
            keep_aside(path, DataError(str(path), "file", "is a folder, not a result file", ""))
        return write_json_atomic(path, doc)
    except (OSError, DataError) as exc:
        import tempfile

        rescue = Path(tempfile.gettempdir()) / f"armtrak-unsaved-{Path(path).name}"
        try:
            write_json_atomic(rescue, doc)
            saved = f"the computed result was saved as {rescue}"
        except OSError as exc2:
            saved = f"the computed result could not be saved anywhere ({exc2})"
        why = exc.problem if isinstance(exc, DataError) else (exc.strerror or str(exc))
        raise DataError(str(path), "file", f"cannot be written ({why}); {saved}",
                        "fix the results folder, then copy the saved file into it (it is reused "
                        "by the next run) or run again") from None


def run_cells(cells: list[Cell], store_dir: Path | None = None, rerun: bool = False,
              progress: bool = True, memory: str = "rss",
              views: ViewCache | None = None, prewarm: bool = True,
              workers: int = 1) -> list[tuple[dict, bool]]:
    """Run (or load) each cell in order; each is stored as soon as it finishes.

    ``prewarm``: with an empty numba cache, first compile the cells' kernel families side by
    side in child processes (``warmup.prewarm_cells``; nothing is spawned when the cache is
    warm, fewer than two families are cold or no other core is free).
    ``workers``: processes of the launcher that run cells at the same time on this machine
    (the command passes hydra's joblib ``n_jobs``); a decoder with ``threads=0`` then takes
    the usable cores divided by it (``hmm.compiled.launcher_workers``), so that workers x
    threads <= cores."""
    from armtrak_bench.hmm.compiled import launcher_workers

    if store_dir is not None:
        # Before any work: a store that cannot be written would lose every computed cell.
        check_output_dir(store_dir, "store_dir", "runner")
    keys = [c.key().cell_id for c in cells]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ConfigError("suite", "estimators", f"lists the same cell twice (cell {dup})",
                          "remove the duplicate estimator from the suite")
    # The estimators of a suite (and the jobs of a multirun in this process) share each trace's view.
    views = views if views is not None else SHARED_VIEWS
    with launcher_workers(workers):
        if prewarm and len(cells) > 1:
            from armtrak_bench.evaluation.warmup import prewarm_cells

            def pending(c: Cell) -> bool:
                return store_dir is None or rerun or stored_result(c, store_dir) is None

            prewarm_cells(cells, pending=pending)
        return [run_cell(c, store_dir, rerun, progress, memory, views) for c in cells]
