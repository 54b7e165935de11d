"""Parallel warm-up: a run with an empty numba cache compiles its kernel families side by side.

On a fresh checkout every compiled estimator pays its compilation at its first call (the runner's
untimed warm-up, runner.warm_up), one after another in one process: about 28 CPU s for the
default suite, one core busy, the other idle (docs/hmm_performance.md, Cold start). The kernel
families of a suite are independent (the Viterbi step kernel chain that viterbi, fixed-lag and
beam search share; beam search's selection; the smoother's; the particle filter's; the
posterior score's), so before the first cell ``prewarm_cells`` makes the same warm-up calls in
child processes, one group of families per child, while this process makes those of the largest
group (a family's warm function, if it has one, first); numba writes what each child
compiled into its cache (the same one: the children inherit the environment and this checkout),
and the cells' own warm-ups then load it. Nothing here changes a result: a warm-up call is the
runner's own (same estimator, same trace, same seed), and whatever a child did not leave in the
cache this process compiles as before.

When: only if at least two families are cold (one of their kernels is missing from numba's
cache: ``kernel_cached``, a read of the kernel's index file, milliseconds), the cache can be
written, and another core is free (``free_processes``: from the usable cores and the 1-minute
load average). A warm cache therefore spawns nothing. A failure (a child
that crashes or times out, an estimator that cannot be pickled, a kernel still missing after its
child) is logged as a warning and left to the in-process compilation. The children are fresh
interpreters (``sys.executable -c``, running ``_child``; no fork of a process whose numba threads
may be running, no re-import of the parent's main script) with ``WARMUP_CHILD_ENV`` set; numba's
thread settings are inherited, not changed.

Families and their sentinel kernels are the table ``FAMILIES`` (by estimator class): an
estimator not listed is warmed in-process as before. The weights (compile CPU seconds measured
with the default knobs, 2026-12-17) only balance the groups.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Family:
    """A group of estimators that share compiled kernels (warmed in the same process, in order)."""

    name: str
    """What the logs call it."""
    sentinels: tuple[str, ...]
    """Kernels (``module:function``, numba dispatchers with cache=True) that the family's
    estimators compile with their default knobs: the family is cold if any is not in the cache."""
    weight_s: float
    """Its compile CPU seconds on a fresh cache (measured; only balances the groups)."""
    warm: str | None = None
    """A function (``module:function``, no arguments) that compiles the family's kernels
    directly, with the argument types its estimators pass. For a family of kernels that an
    estimator of another family calls (beam selection) or that the runner calls (the posterior
    scores), it is the family's only job, so that another process can compile them meanwhile;
    for an estimator's own family (the Viterbi chain) it runs before the estimators' calls."""


_CHAIN = "armtrak_bench.hmm.compiled:_step_kernel_serial"
# The step kernel first, without the k-d leaves, which the smoother's process compiles
# meanwhile (compiled.warm_step_kernel): the chain is the longest family.
VITERBI = Family("viterbi chain", (_CHAIN,), 13.5, warm="armtrak_bench.hmm.compiled:warm_step_kernel")
BEAM_SELECT = Family("beam selection", ("armtrak_bench.hmm.family:_beam_select",), 2.2,
                     warm="armtrak_bench.evaluation.warmup:warm_beam_select")
SMOOTHER = Family("smoother", ("armtrak_bench.hmm.compiled:_build_layer",), 10.0)
PARTICLE_FILTER = Family("particle filter",
                         ("armtrak_bench.estimators.particle_filter:propagate_weigh_numba",), 1.1)
SCORING = Family("posterior scoring", ("armtrak_bench.evaluation.scoring:_energy_terms",), 0.5,
                 warm="armtrak_bench.evaluation.warmup:warm_energy_score")
"""The runner's one compiled metric (the energy score of a posterior): warmed whenever an
estimator of the warm-up has a posterior (``posterior_support`` > 0; ``warmed_families``)."""

FAMILIES: dict[str, tuple[Family, ...]] = {
    "armtrak_bench.estimators.viterbi.Viterbi": (VITERBI,),
    "armtrak_bench.estimators.fixed_lag_viterbi.FixedLagViterbi": (VITERBI,),
    "armtrak_bench.estimators.beam_search.BeamSearch": (VITERBI, BEAM_SELECT),
    "armtrak_bench.estimators.smoother.Smoother": (SMOOTHER,),
    "armtrak_bench.estimators.particle_filter.ParticleFilter": (PARTICLE_FILTER,),
}
"""Estimator class (module.qualname) -> its kernel families; its warm-up call belongs to the
first. The sentinels are what the default knobs compile: a knob that needs another kernel
(e.g. Viterbi threads > 1, the parallel step kernel) compiles it in its cell's warm-up. Beam search's lattice is the Viterbi step kernel's (alone it compiles the whole chain);
its selection kernel (``prune_to_beam``, about 2 CPU s since it no longer uses numba's
np.partition, 7 s before) compiles on its own."""


def all_families() -> set[Family]:
    """Every family the warm-up knows: those of ``FAMILIES`` (read now: tests add fakes) and
    the posterior score's."""
    return {f for fams in FAMILIES.values() for f in fams} | {SCORING}


def warm_beam_select() -> None:
    """Compile beam search's selection as its lattice calls it (a float64 C matrix, an int)."""
    import numpy as np

    from armtrak_bench.hmm.family import prune_to_beam

    prune_to_beam(np.array([[0.0, -1.0], [-np.inf, -2.0]]), 2)


def warm_energy_score() -> None:
    """Compile the energy score's kernel (its wrapper passes float64 C arrays whatever it gets)."""
    import numpy as np

    from armtrak_bench.evaluation.scoring import energy_score

    energy_score(np.zeros((1, 2, 3)), np.full((1, 2), 0.5), np.zeros((1, 3)))


WARMUP_CHILD_ENV = "ARMTRAK_WARMUP_CHILD"
"""Set to 1 in the environment of a warm-up child."""
_CHILD_MAIN = ("import sys; from armtrak_bench.evaluation.warmup import _child; "
               "_child(*sys.argv[1:])")
CHILD_TIMEOUT_S = 600.0
"""A child still compiling after this long is stopped (its families then compile in-process)."""


@dataclass(frozen=True)
class WarmupJob:
    """One warm-up call: ``runner.warm_up(estimator, make_trace(), seed)`` (or a family's
    ``warm`` function when ``estimator`` is None)."""

    name: str
    """The estimator's registered name (logs)."""
    estimator: Any
    make_trace: Callable[[], Any] | None
    """Builds the blind trace the cell's warm-up gets, in the process that warms (a picklable
    function: a child rebuilds the trace as the cell does, so its arrays have the same layout
    and flags, which numba's types include; a pickled array would not keep them)."""
    seed: int
    warm: str | None = None
    """``Family.warm`` of a kernel family's job."""


def first_blind_trace(cell):
    """The blind trace of a cell's first trace, as compute_cell's warm-up gets it (through the
    runner's shared view cache, which the cells then reuse)."""
    from armtrak_bench.evaluation.runner import SHARED_VIEWS, blind_trace

    return blind_trace(cell, cell.dataset.load(cell.dataset.trace_ids()[0]), SHARED_VIEWS)


def families_of(estimator) -> tuple[Family, ...]:
    """The estimator's own kernel families (``FAMILIES``; its first call compiles them)."""
    t = type(estimator)
    return FAMILIES.get(f"{t.__module__}.{t.__qualname__}", ())


def warmed_families(estimator) -> tuple[Family, ...]:
    """What a cell of this estimator compiles: its own families, and the posterior score's
    kernel when it returns a posterior (the runner scores it)."""
    own = families_of(estimator)
    return (*own, SCORING) if getattr(estimator, "posterior_support", 0) else own


def _dispatcher(sentinel: str):
    """The kernel (or warm function) ``module:function`` of a family of ``FAMILIES``; any other
    name is refused before anything is imported (the child reads its names from a payload)."""
    known = {n for f in all_families() for n in (*f.sentinels, f.warm) if n}
    if sentinel not in known:
        raise ValueError(f"{sentinel!r} is not a kernel or warm function of warmup.FAMILIES")
    module, name = sentinel.split(":")
    return getattr(importlib.import_module(module), name)


def kernel_cached(sentinel: str) -> bool | None:
    """Whether numba's cache holds a compiled version of this kernel for this source, numba
    version and CPU (its index file, read as numba reads it); None if that cannot be told."""
    try:
        d = _dispatcher(sentinel)
        index = d._cache._cache_file._load_index()
        magic = d.targetctx.codegen().magic_tuple()
        return any(key[1] == magic for key in index)
    except Exception as exc:  # numba internals moved: say so, and do nothing
        log.debug("parallel warm-up: cannot read numba's cache index of %s (%s)", sentinel, exc)
        return None


def cache_writable(sentinel: str) -> bool:
    """Whether numba can write this kernel's cache folder (its own test: a temporary file)."""
    try:
        _dispatcher(sentinel)._cache._impl.locator.ensure_cache_path()
        return True
    except Exception:
        return False


def free_processes() -> int:
    """Processes that can compile side by side now: this one, plus one per other usable core
    that was idle over the last minute (the 1-minute load average, rounded: a core counts as
    free when it was busy less than half the time). Conservative on purpose: a core that
    another session keeps busy gives a child nothing (the kernel shares the CPU between
    sessions, so this session's processes would share one core), and the child's own start
    and the kernels both processes compile make the parallel warm-up slower than the serial
    one there (docs/hmm_performance.md, Cold start, second round). Jobs that a parallel
    launcher (hydra's joblib) starts together may each still see idle cores, since the load
    average lags: each then spawns, and the machine compiles with more processes than cores."""
    from armtrak_bench.hmm.compiled import usable_cores

    usable = usable_cores()
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = 0.0
    return max(1, min(usable, 1 + math.floor(usable - 1 - load + 0.5)))


def cold_families(jobs: Sequence[WarmupJob]) -> list[tuple[Family, list[WarmupJob]]]:
    """The known families with a kernel missing from the cache, with their jobs (suite order)."""
    groups: dict[str, tuple[Family, list[WarmupJob]]] = {}

    def family_jobs(fam: Family) -> list[WarmupJob]:
        if fam.name not in groups:
            groups[fam.name] = (fam, [WarmupJob(fam.name, None, None, 0, fam.warm)] if fam.warm else [])
        return groups[fam.name][1]

    for job in jobs:
        own = families_of(job.estimator)
        if own:
            family_jobs(own[0]).append(job)
        for fam in warmed_families(job.estimator):  # family_jobs adds each group once
            family_jobs(fam)
    cold = []
    for fam, fjobs in groups.values():
        cached = [kernel_cached(s) for s in fam.sentinels]
        if None in cached:
            return []  # cannot tell: the in-process warm-up, as before
        if not all(cached):
            cold.append((fam, fjobs))
    return cold


CHILD_START_S = 1.0
"""What a child pays before its first compilation (interpreter, imports, its first trace; CPU
seconds, measured 2026-12-17): it starts with that load when the groups are balanced."""


def _assign(families: list[tuple[Family, list[WarmupJob]]], processes: int) -> list[list]:
    """Families into ``processes`` groups, heaviest first into the lightest group (group 0 is
    this process's; a child's starts at ``CHILD_START_S``)."""
    groups: list[list] = [[] for _ in range(processes)]
    load = [0.0] + [CHILD_START_S] * (processes - 1)
    for fam, fjobs in sorted(families, key=lambda f: -f[0].weight_s):
        g = min(range(processes), key=lambda i: load[i])
        groups[g].append((fam, fjobs))
        load[g] += fam.weight_s
    # Families with a warm function first in their process: it compiles kernels that an
    # estimator elsewhere calls, or (the Viterbi chain) it is the family's longest part.
    return [sorted(g, key=lambda f: f[0].warm is None) for g in groups]


def _warm(jobs: Sequence[WarmupJob]) -> list[str]:
    """Make the jobs' warm-up calls; return the names of those that failed."""
    from armtrak_bench.evaluation.runner import warm_up

    failed = []
    for job in jobs:
        try:
            if job.warm is not None:
                _dispatcher(job.warm)()
            else:
                warm_up(job.estimator, job.make_trace(), job.seed)
        except Exception as exc:  # the cell's own warm-up and timed call raise it in context
            log.warning("parallel warm-up: %s failed (%s: %s); its cell will compile it",
                        job.name, type(exc).__name__, exc)
            failed.append(job.name)
    return failed


def _child_env() -> dict:
    # This checkout first on the path, so that the child compiles (and caches) these sources.
    root = str(Path(__file__).resolve().parents[2])
    path = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONPATH=root + (os.pathsep + path if path else ""),
                **{WARMUP_CHILD_ENV: "1"})


def _tail(log_file) -> str:
    """The last 2,000 characters of a child's output file (read from the start)."""
    log_file.seek(0)
    return log_file.read()[-2000:].strip()


def prewarm(jobs: Sequence[WarmupJob], processes: int | None = None) -> dict:
    """Compile the cold kernel families of ``jobs`` side by side (module doc); return what was
    done: ``spawned`` children, per process the families (``groups``, this process's first),
    ``wall_s``, ``own_cpu_s`` (this process's CPU seconds meanwhile), ``child_cpus`` (each
    child's CPU seconds, imports included, as it reports them) and their sum ``child_cpu_s``,
    ``child_compilations``, ``failed`` (families still missing from the cache afterwards),
    ``failed_jobs`` (the warm-up calls that raised, in a child or here) and ``reason`` when
    nothing was spawned.
    ``processes``: this process and its children (None: ``free_processes()``)."""
    t0, c0 = time.perf_counter(), time.process_time()
    report: dict = dict(spawned=0, groups=[], wall_s=0.0, own_cpu_s=0.0, child_cpu_s=0.0,
                        child_cpus=[], child_compilations=0, failed=[], failed_jobs=[],
                        reason="")
    cold = cold_families(jobs)
    n = free_processes() if processes is None else int(processes)
    n = min(n, len(cold))
    if n < 2:
        report["reason"] = (f"{len(cold)} cold kernel families" if len(cold) < 2
                            else "no other free core")
        return report
    if not all(cache_writable(f.sentinels[0]) for f, _ in cold):
        log.warning("parallel warm-up: numba's cache folder cannot be written (set "
                    "NUMBA_CACHE_DIR to a writable folder); compiling in this process")
        report["reason"] = "cache not writable"
        return report
    groups = _assign(cold, n)
    report["groups"] = [[f.name for f, _ in g] for g in groups]
    children = []
    with tempfile.TemporaryDirectory(prefix="armtrak-warmup-") as tmp:
        for i, group in enumerate(groups[1:], start=1):
            payload, result = Path(tmp) / f"jobs{i}.pkl", Path(tmp) / f"result{i}.json"
            try:
                payload.write_bytes(pickle.dumps([j for _, fj in group for j in fj]))
            except Exception as exc:
                log.warning("parallel warm-up: the jobs of %s cannot be passed to a child (%s); "
                            "compiling them in this process", report["groups"][i], exc)
                continue
            err = open(Path(tmp) / f"stderr{i}.txt", "w+")
            proc = subprocess.Popen([sys.executable, "-c", _CHILD_MAIN, str(payload), str(result)],
                                    env=_child_env(), stdout=subprocess.DEVNULL, stderr=err)
            children.append((i, proc, result, err))
        report["spawned"] = len(children)
        log.info("parallel warm-up: %d cold kernel families in %d processes: %s",
                 len(cold), 1 + len(children), "; ".join(", ".join(g) for g in report["groups"]))
        try:
            report["failed_jobs"] += _warm([j for _, fj in groups[0] for j in fj])  # meanwhile
            report["own_cpu_s"] = time.process_time() - c0
            for i, proc, result, err in children:
                try:
                    rc = proc.wait(timeout=max(1.0, CHILD_TIMEOUT_S - (time.perf_counter() - t0)))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait()
                    log.warning("parallel warm-up: the child for %s was stopped after %.0f s",
                                report["groups"][i], CHILD_TIMEOUT_S)
                if rc == 0 and result.exists():
                    done = json.loads(result.read_text())
                    report["child_cpu_s"] += done["cpu_s"]
                    report["child_cpus"].append(done["cpu_s"])
                    report["child_compilations"] += done["compilations"]
                    report["failed_jobs"] += done["failed_jobs"]
                    if done["failed_jobs"]:  # the child exited 0: its log is read only here
                        log.warning("parallel warm-up: in the child for %s, %s raised; their cells "
                                    "compile them. Its last output:\n%s", report["groups"][i],
                                    ", ".join(done["failed_jobs"]), _tail(err))
                else:
                    tail = _tail(err)
                    log.warning("parallel warm-up: the child for %s failed (exit %s); compiling "
                                "them in this process. Its last output:\n%s", report["groups"][i],
                                rc, tail)
        finally:  # also on an interrupt, here or while waiting: no child outlives the run
            for _, proc, _, err in children:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                err.close()
    report["failed"] = [f.name for g in groups[1:] for f, _ in g
                        if not all(kernel_cached(s) for s in f.sentinels)]
    if report["failed"]:
        log.warning("parallel warm-up: still not in numba's cache: %s (compiled in this process)",
                    ", ".join(report["failed"]))
    report["wall_s"] = time.perf_counter() - t0
    return report


def prewarm_cells(cells, processes: int | None = None, pending=None) -> dict:
    """``prewarm`` for runner cells: a warm-up job per cell whose family is cold and
    ``pending(cell)`` (None: every cell; the runner passes "not finished in the store"). Each
    job loads and blinds the cell's first trace where it runs (in this process through the
    runner's shared view cache, which the cells then reuse)."""
    import dataclasses
    import functools

    known = [c for c in cells if warmed_families(c.estimator) and c.dataset.trace_ids()]
    probe = [WarmupJob(c.estimator_name, c.estimator, None, c.seed) for c in known]
    cold = {f.name for f, _ in cold_families(probe)}
    if len(cold) < 2:
        return dict(spawned=0, reason=f"{len(cold)} cold kernel families")
    jobs = [WarmupJob(c.estimator_name, c.estimator,
                      # (the cell's config is not needed to warm, and is the bulk of a pickle)
                      functools.partial(first_blind_trace, dataclasses.replace(c, config={})),
                      c.seed)
            for c in known if {f.name for f in warmed_families(c.estimator)} & cold
            and (pending is None or pending(c))]
    return prewarm(jobs, processes)


def _child(payload: str, result: str) -> None:
    """A child's work: the warm-up calls of its jobs, then its CPU seconds and compilations."""
    from numba.core import event

    logging.basicConfig(level=logging.WARNING)

    jobs = pickle.loads(Path(payload).read_bytes())
    with event.install_recorder("numba:compile") as rec:
        failed = _warm(jobs)
    compilations = sum(ev.is_start for _, ev in rec.buffer)
    Path(result).write_text(json.dumps(dict(cpu_s=time.process_time(), compilations=compilations,
                                            failed_jobs=failed)))

