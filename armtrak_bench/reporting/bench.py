"""Performance benchmark of the HMM family (issue 3), and the accuracy/latency figures.

    python -m armtrak_bench.commands.bench                 # the full benchmark (long: tens of minutes)
    python -m armtrak_bench.commands.bench --quick         # CI-sized: 20 s trace, 4 and 6 cm grids
    python -m armtrak_bench.commands.bench --sections viterbi,ratio   # only some sections
    python -m armtrak_bench.commands.bench figures         # accuracy vs lag and vs beam width (PNG)

Traces come from the simulator (free-form motion, one virtual user, oracle orientation: the
benchmark measures the decoders, not the orientation filter). Every speed figure is measured in
this run on this machine, as CPU time of the (single-threaded) process, because the
machine is shared and wall time includes waiting for a core (wall time is shown too where it is
measured); the fast/reference ratio times both decoders on the same problem in
the same process and checks that the paths are identical. The viterbi section also times, on
the same problems in the same run, the unpruned baseline (``prune=False``, one run, CPU time)
and the decoder on 2 threads (wall time, since CPU time counts both threads). Peak memory is measured in a fresh
process per decode (sections scaling and long): the rise of the peak resident set size over
everything allocated before the decode, which also counts what numba allocates outside Python's
allocator. The cold section (``cold_start``) times the default suite's first results in child
processes with an empty numba cache and with the cache they wrote, beside the 20 s target of
issue 18 (docs/hmm_performance.md, Cold start).

Writes results/bench/<section>.csv and results/bench/bench.json; prints markdown tables.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np


VS_UNPRUNED_TARGET = {2.0: 3.0, 4.0: 2.0}
"""Issue 18: the exact decoder at least this many times faster than the unpruned baseline, by
grid spacing (cm)."""
UNPRUNED_REPEAT_S = 10.0
"""The unpruned baseline is repeated (minimum of ``Config.repeats``, as the decoder) when one of
its runs takes less than this: a single run carries the machine's noise into the ratio (the
4 cm ratio read 2.01x and 1.28x in two runs of one day)."""
SMOOTHER_OVER_VITERBI_TARGET = {2.0: 3.0}
"""Issue 18: the offline smoother within this many times the full Viterbi's CPU time on the same
trace, by grid spacing (cm)."""
BEAM_OVER_VITERBI_TARGET = 1.0
"""Issue 18: beam search at its default width no slower than the exact Viterbi."""
SECTIONS = ("viterbi", "ratio", "fixed_lag", "beam", "smoother", "scaling", "long", "cold")
DEFAULT_SECTIONS = tuple(s for s in SECTIONS if s != "long")
"""What ``python -m armtrak_bench.commands.bench`` runs without --sections."""
QUICK_SECTIONS = tuple(s for s in DEFAULT_SECTIONS if s != "cold")
"""... and with --quick: the cold start compiles every kernel from nothing (more than a minute)."""
COLD_TARGET_S = 20.0
"""Issue 18 item 5: seconds of compilation the whole default suite may cost on a fresh checkout."""
VITERBI_CPU_TARGET_S = {2.0: 6.0, 4.0: 0.25}
"""Issue 18 item 1: CPU seconds of the exact Viterbi on the 3-minute trace, one core, by spacing."""
TWO_THREADS_TARGET = 1.7
"""Issue 18 item 2: wall-time speed-up of a decode on 2 threads over 1."""
FIXED_LAG_P99_TARGET_MS = {4.0: 1.0, 2.0: 20.0}
"""Issue 18 item 3: the fixed-lag Viterbi's 99th percentile per step (L = 10), ms, by spacing."""


# --------------------------------------------------------------------------------------------
# Traces and problems
# --------------------------------------------------------------------------------------------

def free_form_view(duration_s: float, seed: int = 0):
    """(trace with truth, the view an estimator gets) for a simulated free-form trace."""
    from armtrak_bench.datasets.simulated import SimulatedDataset
    from armtrak_bench.orientation.sources import OracleOrientation

    ds = SimulatedDataset(name="bench", n_users=1, sessions=("free_form",),
                          free_form_s=float(duration_s), seed=seed)
    trace = ds.load(ds.trace_ids()[0])
    view = OracleOrientation().torso_view(trace, np.random.default_rng(seed))
    return trace, trace.without_truth().with_torso(view)


def build(view, spacing_cm: float, **knobs):
    from armtrak_bench.hmm.pipeline import HmmKnobs

    hk = HmmKnobs(grid_spacing_cm=float(spacing_cm), memory_budget_gb=64.0, **knobs)
    return hk.build_problem(view, 2)  # (problem, obs, grid)


def wrist_error_cm(trace, obs, elbow: np.ndarray) -> tuple[float, float]:
    """Median elbow and wrist errors, cm, of elbow estimates at the steps of obs (wrist = elbow +
    forearm), scored as the runner scores (metrics.step_errors: truth interpolated at the steps)."""
    from armtrak_bench.evaluation.metrics import step_errors
    from armtrak_bench.types import Estimates

    est = Estimates(t=obs.t, elbow=elbow, wrist=elbow + obs.forearm, emitted_at=obs.t)
    err = step_errors(est, trace.truth, trace.accel.t)
    return float(np.median(err.elbow_cm)), float(np.median(err.wrist_cm))


_CHILD = r"""
import json, resource, sys, threading, time
import psutil
from armtrak_bench.reporting.bench import build, free_form_view, warm_up
from armtrak_bench.hmm.compiled import backpointer_bytes, viterbi_fast_info
d, s, budget, seed = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
warm_up()
# Compile (or load) the kernels for this problem's exact argument types, outside the timing.
viterbi_fast_info(build(free_form_view(5.0, seed)[1], s)[0], memory_budget_bytes=budget)
trace, view = free_form_view(d, seed)
problem, obs, grid = build(view, s)
del trace, view
proc = psutil.Process()
base = proc.memory_info().rss
top = [base]
stop = threading.Event()
def watch():
    while not stop.wait(0.005):
        top[0] = max(top[0], proc.memory_info().rss)
th = threading.Thread(target=watch, daemon=True)
th.start()
c0 = time.process_time()
dec, info = viterbi_fast_info(problem, memory_budget_bytes=budget)
cpu = time.process_time() - c0
stop.set()
th.join()
top[0] = max(top[0], proc.memory_info().rss)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
same = None
if info["checkpoint_every"] is not None and backpointer_bytes(problem) <= 2**30:
    # A forced checkpointing run: the plain decode fits, so check that it is the same answer.
    plain = viterbi_fast_info(problem, memory_budget_bytes=2**30)[0]
    same = bool((plain.path == dec.path).all() and plain.score == dec.score)
print(json.dumps(dict(cpu_s=cpu, transitions=info["transitions"],
                      checkpoint_every=info["checkpoint_every"],
                      full_backpointers_mb=backpointer_bytes(problem) / 1e6,
                      rss_before_decode_mb=base / 1e6, process_peak_rss_mb=peak / 1e6,
                      decode_rss_rise_mb=(top[0] - base) / 1e6, decode_peak_rss_mb=top[0] / 1e6,
                      same_as_plain_decode=same)))
"""


def decode_in_subprocess(duration_s: float, spacing_cm: float, budget_bytes: int, seed: int) -> dict:
    """Full Viterbi in a fresh process, so that its peak resident set is measured alone.

    decode_rss_rise_mb is the largest rise of the resident set during the decode over its value
    just before (sampled every 5 ms; it includes numba's allocations, which Python's tracemalloc
    does not see) and decode_peak_rss_mb the largest resident set during the decode;
    process_peak_rss_mb is the kernel's ru_maxrss, which Linux carries over from the parent
    across fork and exec, so it is at least the parent's peak. same_as_plain_decode: for a
    checkpointing decode whose plain decode fits in 1 GiB, whether the plain decode (run after
    the timing) gives the same path and score; None otherwise.
    """
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _CHILD, str(duration_s), str(spacing_cm),
                          str(budget_bytes), str(seed)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def warm_up():
    """Compile (or load from numba's cache) every kernel outside the timed regions."""
    from armtrak_bench.hmm import compiled
    from armtrak_bench.hmm.family import beam_search, decode_online, smooth, synthetic_problem
    from armtrak_bench.hmm.compiled import viterbi_fast

    p = synthetic_problem(np.random.default_rng(0), n_points=30, n_steps=6)
    viterbi_fast(p), viterbi_fast(p, checkpoint_every=2), beam_search(p, 5)
    # The parallel step kernel: one thread runs its serial twin, and so do steps below
    # PARALLEL_MIN_WORK, which this tiny problem's all are; DenseLattice reads the threshold
    # when it is built.
    min_work, compiled.PARALLEL_MIN_WORK = compiled.PARALLEL_MIN_WORK, 0
    try:
        viterbi_fast(p, threads=2)
    finally:
        compiled.PARALLEL_MIN_WORK = min_work
    decode_online(p, 2), smooth(p)


# --------------------------------------------------------------------------------------------
# Cold start: what a fresh checkout pays before the default suite's first results
# --------------------------------------------------------------------------------------------

def default_suite() -> list[str]:
    """The conf/estimator names that conf/suite/default.yaml lists, in its order."""
    from armtrak_bench import registry

    return registry.suite_members("default")


def cold_start_trace():
    """The cold section's trace: sim_quick's first, blind, oracle orientation (generator 0)."""
    from armtrak_bench.evaluation.runner import estimator_input
    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.registry import build as build_component

    ds = build_component("dataset", "sim_quick")
    return estimator_input(ds.load(ds.trace_ids()[0]), OracleOrientation())


def cold_start_child(estimators: list[str], prewarm_processes: int = 0) -> list[dict]:
    """In this process, in order: each estimator's first result, as the runner's warm-up call
    makes it (``estimate`` on the first ``runner.WARMUP_S`` seconds of sim_quick's first trace,
    oracle orientation), then the first posterior score (the one compiled metric). Its rows:
    CPU and wall seconds (building the estimator from its conf/estimator yaml, so its modules'
    import, and the call), the numba compilations the call triggered (every function numba
    compiled, library code included; 0 when everything came from the cache) and the project's
    kernels compiled, ``module.function:signatures`` (sorted). The trace is prepared first and
    not timed. Run by ``cold_start`` in a child process whose NUMBA_CACHE_DIR decides cold or
    warm. The first row is the parallel warm-up the runner makes before its cells
    (``warmup.prewarm`` of the same calls with ``prewarm_processes`` processes; not run with 0):
    its CPU seconds include the children's, its compilations too, and its kernels column says
    which families each process compiled."""
    from numba.core import event

    from armtrak_bench.evaluation.runner import WARMUP_S, trace_head
    from armtrak_bench.evaluation.scoring import energy_score
    from armtrak_bench.registry import build as build_component

    head = trace_head(cold_start_trace(), WARMUP_S)
    calls = [(name, lambda name=name: build_component("estimator", name).estimate(
        head, np.random.default_rng(0))) for name in estimators]
    k, s = 4, 16  # a tiny posterior: K steps of S weighted points
    rng = np.random.default_rng(0)
    calls.append(("posterior scoring", lambda: energy_score(
        rng.normal(size=(k, s, 3)), np.full((k, s), 1.0 / s), rng.normal(size=(k, 3)))))
    rows = []
    with event.install_recorder("numba:compile") as rec:
        def compiled():  # the dispatchers numba started compiling since the buffer was emptied
            return [ev.data["dispatcher"] for _, ev in rec.buffer if ev.is_start]

        c0, t0 = time.process_time(), time.perf_counter()
        pre = dict(spawned=0, groups=[], child_cpu_s=0.0, child_cpus=[], child_compilations=0,
                   reason="not run")
        if prewarm_processes:
            from armtrak_bench.evaluation.warmup import WarmupJob, prewarm

            # (warm_up cuts the same head)
            pre = prewarm([WarmupJob(n, build_component("estimator", n), cold_start_trace, 0)
                           for n in estimators], processes=prewarm_processes)
        groups = " | ".join(", ".join(g) for g in pre["groups"]) or pre.get("reason", "")
        own = time.process_time() - c0
        rows.append(dict(estimator="parallel warm-up", cpu_s=own + pre["child_cpu_s"],
                         wall_s=time.perf_counter() - t0,
                         path_cpu_s=max([own] + pre["child_cpus"]),
                         compilations=len(compiled()) + pre["child_compilations"],
                         kernels=f"{pre['spawned']} children: {groups}"))
        for name, call in calls:
            del rec.buffer[:]
            c0, t0 = time.process_time(), time.perf_counter()
            call()
            cpu, wall = time.process_time() - c0, time.perf_counter() - t0
            done = compiled()
            ours = {}
            for d in done:
                f = d.py_func
                if f.__module__.startswith("armtrak_bench."):
                    key = f"{f.__module__.rsplit('.', 1)[-1]}.{f.__qualname__}"
                    ours[key] = ours.get(key, 0) + 1
            rows.append(dict(estimator=name, cpu_s=cpu, wall_s=wall, path_cpu_s=cpu,
                             compilations=len(done),
                             kernels=" ".join(f"{k}:{n}" for k, n in sorted(ours.items()))))
    return rows


_COLD_CHILD = r"""
import json, sys, time
c0, t0 = time.process_time(), time.perf_counter()
import numba
from armtrak_bench.reporting.bench import cold_start_child
rows = [dict(estimator="imports", cpu_s=time.process_time() - c0, wall_s=time.perf_counter() - t0,
             compilations=0, kernels="")]
rows[0]["path_cpu_s"] = rows[0]["cpu_s"]
rows += cold_start_child(sys.argv[1].split(","), int(sys.argv[2]))
print(json.dumps(rows))
"""


def cold_start(estimators: list[str] | None = None, processes: int = 2) -> list[dict]:
    """Compile time of the default suite on a fresh checkout, serially and with the runner's
    parallel warm-up, and the same run from the cache.

    Three child processes. The first two share NUMBA_CACHE_DIR, an empty temporary folder: the
    first compiles every kernel in this one process (cold, serial: nothing in the cache, as on a
    fresh checkout before the parallel warm-up; numba's own ``__pycache__`` folders are not
    read while NUMBA_CACHE_DIR is set) and writes the cache, the second loads it (warm: the
    same-run reference, since the machine's load moves both alike; it also runs the parallel
    warm-up's check, which finds nothing cold and spawns nothing). The third gets another empty
    folder and first makes the parallel warm-up with ``processes`` processes (itself and
    ``processes`` - 1 children; ``warmup.prewarm``), as the runner does on a fresh checkout.
    Each runs ``cold_start_child`` (the estimators' first results in the suite's order; an
    estimator later in the order finds what an earlier one compiled); the first row is the
    child's imports (numpy, numba and this module; not the interpreter's own start), the second
    the parallel warm-up (zero in the serial child). Rows: per estimator cold and warm CPU and
    wall seconds, their difference (what compiling costs over loading), compilations and
    kernels, and the same with the parallel warm-up (``parallel_*``; its CPU seconds include
    the children's; ``parallel_kernels``: what was still compiled in the process itself;
    ``parallel_path_cpu_s``: the CPU seconds of the slowest process, i.e. the wall time when
    every process has a core of its own, which a machine shared with other sessions does not
    give); then the whole suite with the target beside it (serial compilation is
    single-threaded, so its CPU time is its wall time on an idle machine; the parallel
    warm-up's wall time is what it brings down).
    """
    import os
    import subprocess
    import sys
    import tempfile

    names = list(estimators) if estimators is not None else default_suite()

    def child(cache: str, n: int) -> list[dict]:
        out = subprocess.run([sys.executable, "-c", _COLD_CHILD, ",".join(names), str(n)],
                             env=dict(os.environ, NUMBA_CACHE_DIR=cache), capture_output=True,
                             text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    with tempfile.TemporaryDirectory(prefix="armtrak-numba-cache-") as cache, \
            tempfile.TemporaryDirectory(prefix="armtrak-numba-cache-") as cache2:
        cold, warm, par = child(cache, 0), child(cache, processes), child(cache2, processes)
    rows = []
    for c, w, p in zip(cold, warm, par):
        rows.append(dict(estimator=c["estimator"], cold_cpu_s=c["cpu_s"], cold_wall_s=c["wall_s"],
                         warm_cpu_s=w["cpu_s"], warm_wall_s=w["wall_s"],
                         compile_cpu_s=c["cpu_s"] - w["cpu_s"],
                         compilations=c["compilations"], warm_compilations=w["compilations"],
                         kernels=c["kernels"], parallel_cpu_s=p["cpu_s"],
                         parallel_wall_s=p["wall_s"], parallel_path_cpu_s=p["path_cpu_s"],
                         parallel_compilations=p["compilations"],
                         parallel_kernels=p["kernels"], target_s=None))
    keys = ("cold_cpu_s", "cold_wall_s", "warm_cpu_s", "warm_wall_s", "compile_cpu_s",
            "compilations", "warm_compilations")
    pkeys = ("parallel_cpu_s", "parallel_wall_s", "parallel_path_cpu_s", "parallel_compilations")
    total = {key: sum(r[key] for r in rows) for key in keys + pkeys}
    rows.append(dict(estimator="default suite", **{k: total[k] for k in keys}, kernels="",
                     **{k: total[k] for k in pkeys}, parallel_kernels=f"{processes} processes",
                     target_s=COLD_TARGET_S))
    return rows


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------

@dataclass
class Config:
    duration_s: float = 180.0
    spacings: tuple = (2.0, 3.0, 4.0, 6.0)
    ratio_duration_s: float = 30.0
    ratio_spacing: float = 4.0
    lag_spacings: tuple = (4.0, 2.0)
    lag_steps: int = 10
    lag_duration_s: float = 60.0
    beam_spacing: float = 4.0
    beam_widths: tuple = (10, 30, 100, 300, 1000, 3000)
    smoother_spacings: tuple = (4.0, 2.0)
    smoother_duration_s: float = 60.0
    scaling_spacing: float = 4.0
    scaling_durations: tuple = (30.0, 60.0, 180.0, 600.0)
    long_runs: tuple = ((1800.0, 4.0, 512 * 2**20), (180.0, 2.0, 64 * 2**20),
                        (1800.0, 2.0, 2**30))
    """(duration s, spacing cm, backpointer budget bytes) of the memory runs: 30 min at 4 cm, 3 min
    at 2 cm forced to checkpoint by a small budget, 30 min at 2 cm with the default 1 GiB budget
    (the longest; its measured cost is in docs/hmm_performance.md, with the command)."""
    seed: int = 0
    repeats: int = 5
    """Timed runs per decode in the viterbi and fixed_lag sections: the machine is shared, so
    noise only ever adds time; the minimum over repeats estimates the code's own cost (the
    median is reported beside it). Five, because with three the median of the 4 cm decode was
    still 7% above its minimum on the shared machine."""


QUICK = Config(repeats=1, duration_s=20.0, spacings=(4.0, 6.0), ratio_duration_s=8.0, ratio_spacing=6.0,
               lag_spacings=(6.0,), lag_duration_s=20.0, beam_spacing=6.0,
               beam_widths=(10, 100, 1000), smoother_spacings=(8.0,), smoother_duration_s=10.0,
               scaling_spacing=6.0, scaling_durations=(10.0, 20.0),
               long_runs=((60.0, 6.0, 512 * 2**20), (20.0, 6.0, 2**16)))


def sec_viterbi(cfg: Config, traces) -> list[dict]:
    from armtrak_bench.hmm.compiled import viterbi_fast_info

    trace, view = traces(cfg.duration_s)
    rows = []
    for s in cfg.spacings:
        problem, obs, grid = build(view, s)
        cpus, walls = [], []
        for _ in range(max(1, cfg.repeats)):
            t0, c0 = time.perf_counter(), time.process_time()
            dec, info = viterbi_fast_info(problem, memory_budget_bytes=2 * 1024**3)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        wall, cpu = min(walls), min(cpus)
        # Same run, same problem: the unpruned baseline (every allowed transition evaluated,
        # same float32/float64 arithmetic; the minimum of as many runs as the decoder's where
        # one takes under UNPRUNED_REPEAT_S, else one run: at 2 cm it is slow) and the decoder
        # on 2 threads (wall time: CPU time counts both threads).
        cpus_unpruned = []
        for _ in range(max(1, cfg.repeats)):
            c0 = time.process_time()
            base = viterbi_fast_info(problem, memory_budget_bytes=2 * 1024**3, prune=False)[0]
            cpus_unpruned.append(time.process_time() - c0)
            if cpus_unpruned[0] >= UNPRUNED_REPEAT_S:
                break
        cpu_unpruned = min(cpus_unpruned)
        walls2 = []
        for _ in range(max(1, cfg.repeats)):
            t0 = time.perf_counter()
            dec2 = viterbi_fast_info(problem, memory_budget_bytes=2 * 1024**3, threads=2)[0]
            walls2.append(time.perf_counter() - t0)
        same = all(np.array_equal(d.path, dec.path) and d.score == dec.score for d in (base, dec2))
        e, w = wrist_error_cm(trace, obs, problem.points[dec.path])
        rows.append(dict(spacing_cm=s, n_points=problem.n_points,
                         mean_cloud=float(problem.allowed.sum(1).mean()), steps=problem.n_steps,
                         wall_s=wall, cpu_s=cpu, cpu_s_median=float(np.median(cpus)),
                         repeats=len(cpus), rtf_cpu=cpu / float(obs.t[-1] - obs.t[0]),
                         transitions=info["transitions"],
                         throughput_cpu_per_s=info["transitions"] / cpu,
                         evaluated_fraction=info["evaluated_fraction"],
                         rescan_fraction=info["rescan_fraction"],
                         median_elbow_cm=e, median_wrist_cm=w, resets=len(dec.resets),
                         unpruned_cpu_s=cpu_unpruned, unpruned_repeats=len(cpus_unpruned),
                         unpruned_over_pruned=cpu_unpruned / cpu,
                         unpruned_target=VS_UNPRUNED_TARGET.get(s), wall_s_2_threads=min(walls2),
                         speedup_2_threads=wall / min(walls2),
                         same_path_and_score_unpruned_2_threads=same))
        print(f"  viterbi {s} cm: {cpu:.2f} s cpu, {wall:.2f} s wall", flush=True)
    return rows


def sec_ratio(cfg: Config, traces) -> list[dict]:
    from armtrak_bench.hmm.problem import viterbi_reference
    from armtrak_bench.hmm.compiled import viterbi_fast_info

    trace, view = traces(cfg.ratio_duration_s)
    problem, obs, grid = build(view, cfg.ratio_spacing)
    c0 = time.process_time()
    ref = viterbi_reference(problem)
    t_ref = time.process_time() - c0
    c0 = time.process_time()
    fast, info = viterbi_fast_info(problem)
    t_fast = time.process_time() - c0
    return [dict(spacing_cm=cfg.ratio_spacing, duration_s=cfg.ratio_duration_s,
                 transitions=info["transitions"], reference_cpu_s=t_ref, fast_cpu_s=t_fast,
                 speedup=t_ref / t_fast, same_path=bool(np.array_equal(ref.path, fast.path)),
                 same_score=bool(ref.score == fast.score))]


def timed_online_decode(problem, lag: int, threads: int = 1, clock=time.thread_time):
    """One fixed-lag decode step by step: (seconds of each ``step`` call by ``clock``, path)."""
    from armtrak_bench.hmm.family import OnlineViterbi

    dec = OnlineViterbi(problem, lag, threads=threads)
    times, path = [], np.full(problem.n_steps, -1)
    for k in range(problem.n_steps):
        c0 = clock()
        out = dec.step(k)
        times.append(clock() - c0)
        for j, g in out:
            path[j] = g
    for j, g in dec.flush():
        path[j] = g
    return times, path


def fastest_online_steps(problem, lag: int, repeats: int, threads: int = 1, clock=time.thread_time):
    """``repeats`` timed online decodes: (the runs' per-step seconds, per step the fastest of
    them: noise only adds time, the paths of the runs)."""
    runs, paths = [], []
    for _ in range(max(1, repeats)):
        times, path = timed_online_decode(problem, lag, threads, clock)
        runs.append(times)
        paths.append(path)
    return runs, np.min(np.array(runs), axis=0), paths


def sec_fixed_lag(cfg: Config, traces) -> list[dict]:
    trace, view = traces(cfg.lag_duration_s)
    rows = []
    for s in cfg.lag_spacings:
        problem, obs, grid = build(view, s)
        runs, times, paths = fastest_online_steps(problem, cfg.lag_steps, cfg.repeats)
        path = paths[-1]
        first_p99 = float(np.percentile(np.array(runs[0][2:]) * 1e3, 99))
        e, w = wrist_error_cm(trace, obs, problem.points[path])
        times = np.array(times[2:]) * 1e3
        # The same decode on 2 threads, per step in wall time (the latency an online user sees;
        # CPU time would count both threads), the fastest of the repeats again; same path.
        _, walls, paths2 = fastest_online_steps(problem, cfg.lag_steps, cfg.repeats, 2,
                                                time.perf_counter)
        same = all(bool(np.array_equal(p, path)) for p in paths2)
        walls = walls[2:] * 1e3
        rows.append(dict(spacing_cm=s, lag_steps=cfg.lag_steps, steps=problem.n_steps,
                         step_ms_median=float(np.median(times)),
                         step_ms_p99=float(np.percentile(times, 99)),
                         step_ms_max=float(times.max()), step_ms_p99_first_run=first_p99,
                         repeats=len(runs), median_wrist_cm=w,
                         wall_ms_p99_2_threads=float(np.percentile(walls, 99)),
                         wall_ms_median_2_threads=float(np.median(walls)),
                         same_path_2_threads=same))
    return rows


def sec_beam(cfg: Config, traces) -> list[dict]:
    from armtrak_bench.hmm.family import beam_search
    from armtrak_bench.hmm.compiled import viterbi_fast

    from armtrak_bench.estimators.beam_search import BeamSearch

    trace, view = traces(cfg.duration_s)
    problem, obs, grid = build(view, cfg.beam_spacing)
    default = int(BeamSearch.beam_width)
    # The default width and full Viterbi interleaved, the minimum of cfg.repeats CPU times each
    # (their ratio is the target); the other widths one run each.
    t_full, t_default = [], []
    for _ in range(max(1, cfg.repeats)):
        c0 = time.process_time()
        full = viterbi_fast(problem)
        t_full.append(time.process_time() - c0)
        c0 = time.process_time()
        beam_search(problem, default)
        t_default.append(time.process_time() - c0)
    t_full = min(t_full)
    rows = [dict(beam_width="full", cpu_s=t_full, rtf_cpu=t_full / cfg.duration_s,
                 median_wrist_cm=wrist_error_cm(trace, obs, problem.points[full.path])[1],
                 score_gap=0.0, same_path=True, over_viterbi=1.0, target_over_viterbi=None)]
    for k in sorted(set(cfg.beam_widths) | {default}):
        c0 = time.process_time()
        dec = beam_search(problem, k)
        cpu = min(t_default) if k == default else time.process_time() - c0
        rows.append(dict(beam_width=k, cpu_s=cpu, rtf_cpu=cpu / cfg.duration_s,
                         median_wrist_cm=wrist_error_cm(trace, obs, problem.points[dec.path])[1],
                         score_gap=float(full.score - dec.score),
                         same_path=bool(np.array_equal(dec.path, full.path)),
                         over_viterbi=cpu / t_full,
                         target_over_viterbi=BEAM_OVER_VITERBI_TARGET if k == default else None))
    return rows


def sec_smoother(cfg: Config, traces) -> list[dict]:
    from armtrak_bench.hmm.family import smooth
    from armtrak_bench.hmm.compiled import viterbi_fast

    trace, view = traces(cfg.smoother_duration_s)
    rows = []
    for s in cfg.smoother_spacings:
        problem, obs, grid = build(view, s)
        # Interleaved on the same problem, the minimum of cfg.repeats CPU times each.
        t_vit, t_sm = [], []
        for _ in range(max(1, cfg.repeats)):
            c0 = time.process_time()
            vit = viterbi_fast(problem)
            t_vit.append(time.process_time() - c0)
            c0 = time.process_time()
            marg = smooth(problem)
            t_sm.append(time.process_time() - c0)
        t_vit, t_sm = min(t_vit), min(t_sm)
        pts = [problem.points[problem.step_indices(k)] for k in range(problem.n_steps)]
        mean = np.array([m @ p for m, p in zip(marg, pts)])
        r = np.linalg.norm(problem.points[0])
        proj = mean * (r / np.linalg.norm(mean, axis=1, keepdims=True))
        mmap = np.array([p[int(np.argmax(m))] for m, p in zip(marg, pts)])
        for name, elbow, wall in (("viterbi", problem.points[vit.path], t_vit),
                                  ("smoother_mean", mean, t_sm),
                                  ("smoother_mean_projected", proj, t_sm),
                                  ("smoother_marginal_map", mmap, t_sm)):
            e, w = wrist_error_cm(trace, obs, elbow)
            rows.append(dict(spacing_cm=s, estimate=name, cpu_s=wall, median_elbow_cm=e,
                             median_wrist_cm=w, over_viterbi=wall / t_vit,
                             target_over_viterbi=None if name == "viterbi"
                             else SMOOTHER_OVER_VITERBI_TARGET.get(s)))
    return rows


def sec_scaling(cfg: Config, traces) -> list[dict]:
    rows = []
    for d in cfg.scaling_durations:
        r = decode_in_subprocess(d, cfg.scaling_spacing, 1024**3, cfg.seed)
        rows.append(dict(spacing_cm=cfg.scaling_spacing, duration_s=d, cpu_s=r["cpu_s"],
                         cpu_per_minute_s=r["cpu_s"] / (d / 60), rtf_cpu=r["cpu_s"] / d,
                         transitions=r["transitions"],
                         throughput_cpu_per_s=r["transitions"] / r["cpu_s"],
                         decode_rss_rise_mb=r["decode_rss_rise_mb"],
                         process_peak_rss_mb=r["process_peak_rss_mb"]))
        print(f"  scaling {d} s: {r['cpu_s']:.2f} s", flush=True)
    return rows


def sec_cold(cfg: Config, traces) -> list[dict]:
    """``cold_start()``: the default suite's first results with an empty numba cache, and with
    the cache that run wrote (the same-run reference)."""
    rows = cold_start()
    t = rows[-1]
    print(f"  cold start: {t['cold_cpu_s']:.1f} s cpu, {t['cold_wall_s']:.1f} s wall serially; "
          f"{t['parallel_cpu_s']:.1f} s cpu, {t['parallel_wall_s']:.1f} s wall with the parallel "
          f"warm-up, {t['parallel_path_cpu_s']:.1f} s cpu in its slowest process "
          f"(warm {t['warm_cpu_s']:.1f} s cpu)", flush=True)
    return rows


def sec_long(cfg: Config, traces) -> list[dict]:
    rows = []
    for d, s, budget in cfg.long_runs:
        r = decode_in_subprocess(d, s, int(budget), cfg.seed)
        rows.append(dict(spacing_cm=s, duration_s=d, budget_mb=budget / 2**20, **r,
                         rtf_cpu=r["cpu_s"] / d))
        print(f"  long {s} cm {d} s: {r['cpu_s']:.1f} s", flush=True)
    return rows


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------

def markdown(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)"
    cols = list(rows[0])

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def run(cfg: Config, sections, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    cache: dict = {}

    def traces(d):
        if d not in cache:
            cache[d] = free_form_view(d, cfg.seed)
        return cache[d]

    warm_up()
    funcs = dict(viterbi=sec_viterbi, ratio=sec_ratio, fixed_lag=sec_fixed_lag, beam=sec_beam,
                 smoother=sec_smoother, scaling=sec_scaling, long=sec_long, cold=sec_cold)
    # A partial run (--sections) updates its sections and keeps the others' last results.
    path = out_dir / "bench.json"
    report = json.loads(path.read_text()) if path.exists() else {"sections": {}}
    report["config"] = cfg.__dict__
    import pandas as pd

    for name in sections:
        print(f"## {name}", flush=True)
        rows = funcs[name](cfg, traces)
        report["sections"][name] = rows
        pd.DataFrame(rows).to_csv(out_dir / f"{name}.csv", index=False)
        print(markdown(rows), flush=True)
        print(flush=True)
        path.write_text(json.dumps(report, indent=1, default=str))
    return report


def targets(report: dict) -> list[dict]:
    """Issue 18's targets beside what the report (bench.json) measured: one row per target and
    grid, ``measured`` None where its section has not run. "met" compares the measured figure
    with the target as the issue states it (a time at most, a ratio at least)."""
    sec = report.get("sections", {})

    def by(name, **match):
        """The first row of section ``name`` whose columns equal ``match`` (None: none)."""
        return next((r for r in sec.get(name, []) if all(r.get(k) == v for k, v in match.items())),
                    None)

    rows = []

    def add(target, spacing, measured, goal, at_most, unit):
        met = None if measured is None else (measured <= goal if at_most else measured >= goal)
        rows.append(dict(target=target, spacing_cm=spacing, measured=measured, target_value=goal,
                         at_most=at_most, unit=unit, met=met))

    for s, goal in VITERBI_CPU_TARGET_S.items():
        r = by("viterbi", spacing_cm=s)
        add("exact Viterbi, 3 min trace, one core (CPU s, min of repeats)", s,
            r and r["cpu_s"], goal, True, "s")
    for s, goal in VS_UNPRUNED_TARGET.items():
        r = by("viterbi", spacing_cm=s)
        add("exact Viterbi over the unpruned kernel, same run (x)", s,
            r and r["unpruned_over_pruned"], goal, False, "x")
    for s in VITERBI_CPU_TARGET_S:
        r = by("viterbi", spacing_cm=s)
        add("Viterbi on 2 threads over 1 (wall, x)", s, r and r["speedup_2_threads"],
            TWO_THREADS_TARGET, False, "x")
    for s, goal in FIXED_LAG_P99_TARGET_MS.items():
        r = by("fixed_lag", spacing_cm=s)
        add("fixed-lag p99 per step, one thread (CPU ms)", s, r and r["step_ms_p99"], goal, True, "ms")
        add("fixed-lag p99 per step, 2 threads (wall ms)", s,
            r and r.get("wall_ms_p99_2_threads"), goal, True, "ms")
    for s, goal in SMOOTHER_OVER_VITERBI_TARGET.items():
        r = by("smoother", spacing_cm=s, estimate="smoother_mean")
        add("smoother over the full Viterbi, 60 s trace (x)", s, r and r["over_viterbi"], goal, True, "x")
    r = by("beam", target_over_viterbi=BEAM_OVER_VITERBI_TARGET)  # the default width's row
    add(f"beam search at its default width over exact Viterbi ({r['beam_width'] if r else '-'}, x)",
        report.get("config", {}).get("beam_spacing"), r and r["over_viterbi"],
        BEAM_OVER_VITERBI_TARGET, True, "x")
    r = by("cold", estimator="default suite")
    add("cold start of the default suite, parallel warm-up (wall s)", None,
        r and r["parallel_wall_s"], COLD_TARGET_S, True, "s")
    add("cold start of the default suite, serial (wall s)", None, r and r["cold_wall_s"],
        COLD_TARGET_S, True, "s")
    return rows


def targets_markdown(rows: list[dict]) -> str:
    out = ["| target (issue 18) | grid cm | measured | target | met |", "|---|---|---|---|---|"]
    for r in rows:
        m = "not run" if r["measured"] is None else f"{r['measured']:.3g} {r['unit']}"
        met = "-" if r["met"] is None else ("**met**" if r["met"] else "no")
        op = "<=" if r["at_most"] else ">="
        out.append(f"| {r['target']} | {r['spacing_cm'] if r['spacing_cm'] is not None else '-'} "
                   f"| {m} | {op} {r['target_value']:g} {r['unit']} | {met} |")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# Figures: accuracy versus lag and versus beam width
# --------------------------------------------------------------------------------------------

def figures(out_dir: Path, spacing_cm: float = 4.0, duration_s: float = 60.0, n_traces: int = 3,
            lags=tuple(range(0, 51, 2)), widths=(3, 10, 30, 100, 300, 1000, 3000)) -> dict:
    """Median wrist error versus the fixed lag (0..50 steps) and versus the beam width, with
    averaging (zero latency) and full Viterbi (offline) as horizontal references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from armtrak_bench.hmm.family import beam_search, decode_online
    from armtrak_bench.hmm.compiled import viterbi_fast

    warm_up()
    errs = {"lag": {L: [] for L in lags}, "beam": {k: [] for k in widths}, "viterbi": [],
            "averaging": []}
    for seed in range(n_traces):
        trace, view = free_form_view(duration_s, seed)
        problem, obs, grid = build(view, spacing_cm)
        pts = problem.points
        errs["viterbi"].append(wrist_error_cm(trace, obs, pts[viterbi_fast(problem).path])[1])
        centroid = np.array([pts[problem.allowed[k]].mean(axis=0) for k in range(problem.n_steps)])
        errs["averaging"].append(wrist_error_cm(trace, obs, centroid)[1])
        for L in lags:
            errs["lag"][L].append(wrist_error_cm(trace, obs, pts[decode_online(problem, L)[0]])[1])
        for k in widths:
            errs["beam"][k].append(wrist_error_cm(trace, obs, pts[beam_search(problem, k).path])[1])
        print(f"  figures: trace {seed + 1}/{n_traces} done", flush=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {"spacing_cm": spacing_cm, "duration_s": duration_s, "n_traces": n_traces,
               "viterbi": float(np.mean(errs["viterbi"])),
               "averaging": float(np.mean(errs["averaging"])),
               "lag": {int(L): float(np.mean(v)) for L, v in errs["lag"].items()},
               "beam": {int(k): float(np.mean(v)) for k, v in errs["beam"].items()}}

    def refs(ax):
        ax.axhline(summary["viterbi"], color="k", ls="--", label="full Viterbi (offline)")
        ax.axhline(summary["averaging"], color="tab:red", ls=":", label="averaging (no latency)")
        ax.set_ylabel("median wrist error, cm (mean over traces)")
        ax.grid(alpha=0.3)
        ax.legend()

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(list(summary["lag"]), list(summary["lag"].values()), "o-", ms=3,
            label="fixed-lag Viterbi")
    ax.set_xlabel(f"lag L, steps of 0.2 s (latency = 0.2 L s)")
    ax.set_title(f"Accuracy vs latency ({spacing_cm:g} cm grid, {n_traces} x {duration_s:g} s free-form)")
    refs(ax)
    fig.tight_layout()
    fig.savefig(out_dir / "accuracy_vs_lag.png", dpi=120)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogx(list(summary["beam"]), list(summary["beam"].values()), "o-", label="beam search")
    ax.set_xlabel("beam width K (pair states kept per step)")
    ax.set_title(f"Accuracy vs beam width ({spacing_cm:g} cm grid)")
    refs(ax)
    fig.tight_layout()
    fig.savefig(out_dir / "accuracy_vs_beam.png", dpi=120)
    plt.close("all")
    (out_dir / "accuracy_vs_lag_beam.json").write_text(json.dumps(summary, indent=1))
    return summary
