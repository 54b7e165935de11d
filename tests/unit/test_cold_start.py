"""Cold start (issue 18 item 5; docs/hmm_performance.md, Cold start): what was changed so that a
run compiles less keeps every result, and the benchmark's cold section reports what it claims.

- the serial twin of the Viterbi step kernel (threads = 1) gives the parallel kernel's outputs
  step by step, and a one-thread decode never calls the parallel kernel;
- the k-d split's hand-written merge sort is numpy's stable argsort;
- the smoother runs its affine-row kernels only on steps the matrix product cannot take;
- the cold section's children: the cold one compiles, the warm one loads everything;
- the parallel warm-up (evaluation/warmup.py): its children leave the parent nothing to
  compile, a warm cache spawns nothing, a failing child falls back to compiling in-process, an
  unwritable cache or a busy machine spawns nothing, and its families name kernels that their
  estimators really compile.
"""

from __future__ import annotations

import numpy as np
import pytest

from armtrak_bench.hmm import compiled as hmm_fast
from armtrak_bench.hmm import family
from armtrak_bench.hmm.family import smooth, synthetic_problem
from armtrak_bench.hmm.problem import viterbi_reference
from armtrak_bench.reporting import bench


def test_serial_and_parallel_step_kernels_write_the_same_outputs():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(6):
        p = synthetic_problem(rng, n_points=int(rng.integers(60, 140)), n_steps=6,
                              cap=float(rng.uniform(0.4, 0.8)), jump_prob=0.1)
        one, two = hmm_fast.DenseLattice(p, threads=1), hmm_fast.DenseLattice(p, threads=2)
        if not np.any(one.fresh(1) > -np.inf):
            continue
        d1, d2 = one.start(), two.start()
        for k in range(1, p.n_steps - 1):
            d1, bp1, link1 = one.advance(k, d1)
            d2, bp2, link2 = two.advance(k, d2)
            assert np.array_equal(d1, d2) and link1 == link2
            if link1 is None:  # backpointers are written where the new scores are finite
                fin = (d1 > -np.inf).T
                assert np.array_equal(bp1[fin], bp2[fin])
                assert one.best_final(d1) == two.best_final(d2)
            checked += 1
        assert np.array_equal(one.stats, two.stats)
    assert checked >= 20
    assert two.threads == min(2, hmm_fast.numba.config.NUMBA_NUM_THREADS)


def test_a_one_thread_decode_never_calls_the_parallel_kernel(monkeypatch):
    def parallel_kernel(*args):
        raise AssertionError("the parallel step kernel was called")

    monkeypatch.setattr(hmm_fast, "_step_kernel", parallel_kernel)
    p = synthetic_problem(np.random.default_rng(4), n_points=80, n_steps=8)
    ref, dec = viterbi_reference(p), hmm_fast.viterbi_fast(p, threads=1)
    assert np.array_equal(ref.path, dec.path) and ref.score == dec.score
    if hmm_fast.decode_threads(2) > 1:  # (steps below PARALLEL_MIN_WORK run serially too)
        monkeypatch.setattr(hmm_fast, "PARALLEL_MIN_WORK", 0)
        with pytest.raises(AssertionError, match="parallel step kernel"):
            hmm_fast.viterbi_fast(p, threads=2)


def test_kernels_get_writable_accelerations_whatever_the_problem_holds(monkeypatch):
    # The pipeline's observations are read-only, synthetic problems are not; numba types the
    # flag, so passing both would compile the step kernel (and the smoother's) twice.
    import dataclasses

    p = synthetic_problem(np.random.default_rng(5), n_points=40, n_steps=6)
    acc = p.accel.copy()
    acc.flags.writeable = False
    ro = dataclasses.replace(p, accel=acc)
    assert hmm_fast.DenseLattice(ro).accel.flags.writeable
    seen = []
    for name, acc_arg in (("_lse_forward", 11), ("_lse_backward", 10)):
        real = getattr(family, name)

        def spy(*args, real=real, acc_arg=acc_arg):
            seen.append(args[acc_arg].flags.writeable)
            return real(*args)

        monkeypatch.setattr(family, name, spy)
    sm = family.OnlineSmoother(ro, lag=ro.n_steps)
    sm._fwd, sm._bwd = family._lse_forward, family._lse_backward  # the spies
    for k in range(ro.n_steps):
        sm.step(k)
    sm.flush()
    assert seen and all(seen)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 64, 65, 200, 1031])
def test_the_k_d_split_sorts_as_numpys_stable_argsort(n):
    rng = np.random.default_rng(n)
    # Coordinates on a coarse lattice: many equal keys, so stability decides the order.
    p = rng.integers(0, 6, size=(max(n, 1), 3)).astype(float)[:n] * np.array([1.0, 0.7, 0.4])
    order = rng.permutation(n).astype(np.int64)
    s, e = (0, n) if n < 3 else (1, n - 1)
    seg = order[s:e]
    q = p[seg]
    ext = q.max(axis=0) - q.min(axis=0) if len(q) else np.zeros(3)
    axis = int(np.argmax(ext))  # the first widest axis, as _sort_segment picks it
    expect = order.copy()
    expect[s:e] = seg[np.argsort(q[:, axis], kind="stable")]
    got = order.copy()
    hmm_fast._sort_segment(p.reshape(-1, 3), got, s, e)
    assert np.array_equal(got, expect)


def _counting(monkeypatch, name, calls):
    real = getattr(family, name)

    def counted(*args):
        calls.append(name)
        return real(*args)

    monkeypatch.setattr(family, name, counted)


def test_the_row_kernels_run_only_where_the_matrix_product_cannot(monkeypatch):
    calls: list[str] = []
    _counting(monkeypatch, "_lse_forward_rows", calls)
    _counting(monkeypatch, "_lse_backward_rows", calls)
    rng = np.random.default_rng(17)
    wide = synthetic_problem(rng, n_points=50, n_steps=8, cap=0.4, accel_scale=6.0)
    ref = smooth(wide, reference=True)
    for a, b in zip(smooth(wide), ref):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    assert calls == []  # sigma 1: every step fits the matrix product
    peaked = synthetic_problem(np.random.default_rng(400), n_points=10, n_steps=5, cap=0.7,
                               accel_scale=4.0, sigma=0.15)
    lat = family.Lattice(peaked)
    assert family._gemm_range(lat.pts[0], lat.pts[2], 1.0 / (lat.dt2**2 * lat.denom))[2] > family.GEMM_MAX_EXPONENT
    marg = smooth(peaked)
    assert {"_lse_forward_rows", "_lse_backward_rows"} <= set(calls)
    for a, b in zip(marg, smooth(peaked, reference=True)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_the_cold_child_compiles_and_the_warm_child_loads_everything():
    rows = bench.cold_start(["averaging", "particle_filter"])
    assert [r["estimator"] for r in rows] == ["imports", "parallel warm-up", "averaging",
                                              "particle_filter", "posterior scoring",
                                              "default suite"]
    by = {r["estimator"]: r for r in rows}
    # two cold families (the particle filter's, and the posterior score's, which both
    # estimators' posteriors need): the filter's here, the score's in one child, so that the
    # calls afterwards compile nothing in this process
    pre = by["parallel warm-up"]
    assert pre["compilations"] == 0 and pre["kernels"] == "0 children: not run"
    assert pre["parallel_kernels"] == "1 children: particle filter | posterior scoring"
    assert by["particle_filter"]["parallel_kernels"] == ""
    assert by["posterior scoring"]["parallel_kernels"] == ""
    assert by["averaging"]["compilations"] == 0  # no numba in the cloud centroid
    assert by["particle_filter"]["compilations"] > 0
    assert by["particle_filter"]["kernels"] == "particle_filter.propagate_weigh_numba:1"
    assert by["posterior scoring"]["kernels"] == "scoring._energy_terms:1"
    assert all(r["warm_compilations"] == 0 for r in rows)  # the second child read the cache
    total = by["default suite"]
    assert total["target_s"] == bench.COLD_TARGET_S
    assert total["compilations"] == sum(r["compilations"] for r in rows[:-1])
    assert total["cold_cpu_s"] == pytest.approx(sum(r["cold_cpu_s"] for r in rows[:-1]))
    assert total["parallel_wall_s"] == pytest.approx(sum(r["parallel_wall_s"] for r in rows[:-1]))
    # a child ran: the slowest process has less than all of the CPU seconds
    assert total["parallel_path_cpu_s"] < total["parallel_cpu_s"]


def test_the_default_suite_is_the_one_the_command_runs():
    from hydra import compose, initialize_config_dir

    from armtrak_bench.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(config_name="config")
    assert bench.default_suite() == list(cfg.suite.estimators)
    assert "cold" in bench.DEFAULT_SECTIONS and "cold" not in bench.QUICK_SECTIONS


# --------------------------------------------------------------------------------------------
# The parallel warm-up (armtrak_bench/evaluation/warmup.py)
# --------------------------------------------------------------------------------------------

# A parent process with its own empty numba cache (NUMBA_CACHE_DIR is read when numba is
# imported, so a test cannot switch this process's cache): two fake kernel families
# (tests/unit/warmup_fakes.py), the parallel warm-up, then the warm-up calls the cells would make,
# counting what they still compile.
_DRIVER = r"""
import json, logging, sys
from numba.core import event
from armtrak_bench.evaluation import warmup
from armtrak_bench.evaluation.runner import warm_up
from armtrak_bench.reporting.bench import cold_start_trace
from tests.unit import warmup_fakes as fk

logging.basicConfig(level=logging.INFO, stream=sys.stderr)
a = warmup.Family("fake a", ("tests.unit.warmup_fakes:kernel_a",), 2.0)
b = warmup.Family("fake b", ("tests.unit.warmup_fakes:kernel_b",), 1.0)
warmup.FAMILIES.update({"tests.unit.warmup_fakes.FakeA": (a,), "tests.unit.warmup_fakes.FakeB": (b,)})
jobs = [warmup.WarmupJob("a", fk.FakeA(), cold_start_trace, 0),
        warmup.WarmupJob("b", fk.FakeB(crash_in_child=sys.argv[1] == "crash",
                                                     raise_in_child=sys.argv[1] == "raise"), cold_start_trace, 0)]
before = {s: warmup.kernel_cached(s) for f in (a, b) for s in f.sentinels}
report = warmup.prewarm(jobs, processes=2)
after = {s: warmup.kernel_cached(s) for f in (a, b) for s in f.sentinels}
compiled = []

class Count(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__name__)

    def on_end(self, ev):
        pass

with event.install_listener("numba:compile", Count()):
    for job in jobs:
        warm_up(job.estimator, job.make_trace(), job.seed)
print(json.dumps(dict(report=report, before=before, after=after, compiled=compiled)))
"""


def _drive(cache, mode="ok"):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(hmm_fast.__file__).resolve().parents[2])
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=root)
    out = subprocess.run([sys.executable, "-c", _DRIVER, mode], env=env, capture_output=True,
                         text=True, check=True, cwd=root)
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_the_parallel_warm_up_leaves_the_parent_nothing_to_compile_and_a_warm_cache_spawns_nothing(tmp_path):
    got, log = _drive(tmp_path)
    rep = got["report"]
    assert not any(got["before"].values())  # an empty cache: both families cold
    assert rep["spawned"] == 1 and rep["groups"] == [["fake a"], ["fake b"]]  # heavier one here
    assert rep["failed"] == [] and rep["child_compilations"] > 0 and rep["child_cpu_s"] > 0
    assert len(rep["child_cpus"]) == 1 and rep["own_cpu_s"] > 0
    assert all(got["after"].values())
    assert got["compiled"] == []  # the cells' warm-ups load everything
    assert "2 cold kernel families in 2 processes" in log
    again, _ = _drive(tmp_path)  # the same cache, now warm
    assert again["report"]["spawned"] == 0 and again["report"]["groups"] == []
    assert again["report"]["reason"] == "0 cold kernel families"
    assert again["compiled"] == []


def test_a_job_that_fails_in_a_child_is_reported_and_compiles_here(tmp_path):
    # The child exits 0, but its job raised: the report names the job, its kernel is missing
    # from the cache, and the cell's warm-up compiles it in this process.
    got, _ = _drive(tmp_path, "raise")
    rep = got["report"]
    assert rep["spawned"] == 1 and rep["failed_jobs"] == ["b"] and rep["failed"] == ["fake b"]
    assert got["compiled"][0] == "kernel_b" and "kernel_a" not in got["compiled"]


def test_a_failing_child_falls_back_to_compiling_in_this_process(tmp_path):
    got, log = _drive(tmp_path, "crash")
    rep = got["report"]
    assert rep["spawned"] == 1 and rep["failed"] == ["fake b"]
    assert "the child for ['fake b'] failed (exit 3)" in log and "fake child crash" in log
    assert got["after"]["tests.unit.warmup_fakes:kernel_a"]  # the parent's own share is done
    # ... and the crashed child's family compiles here (with numba's np.max and np.min)
    assert got["compiled"][0] == "kernel_b" and "kernel_a" not in got["compiled"]


def test_an_unwritable_cache_or_one_cold_family_spawns_nothing(monkeypatch, caplog):
    from armtrak_bench.evaluation import warmup
    from tests.unit import warmup_fakes as fk

    two = [(warmup.Family("x", ("m:f",), 1.0), []), (warmup.Family("y", ("m:g",), 1.0), [])]
    monkeypatch.setattr(warmup, "cold_families", lambda jobs: two)
    monkeypatch.setattr(warmup, "cache_writable", lambda s: False)
    with caplog.at_level("WARNING"):
        rep = warmup.prewarm([warmup.WarmupJob("a", fk.FakeA(), None, 0)], processes=2)
    assert rep["spawned"] == 0 and rep["reason"] == "cache not writable"
    assert "cannot be written" in caplog.text
    monkeypatch.setattr(warmup, "cold_families", lambda jobs: two[:1])
    assert warmup.prewarm([], processes=2)["reason"] == "1 cold kernel families"
    monkeypatch.setattr(warmup, "cold_families", lambda jobs: two)
    monkeypatch.setattr(warmup, "free_processes", lambda: 1)
    assert warmup.prewarm([])["reason"] == "no other free core"


def test_free_processes_counts_the_cores_the_load_leaves(monkeypatch):
    from armtrak_bench.evaluation import warmup

    for cores, load, expect in ((2, 0.0, 2), (2, 0.3, 2), (2, 0.6, 1), (2, 1.0, 1), (2, 5.0, 1),
                                (4, 0.3, 4), (4, 1.2, 3), (4, 3.0, 1), (1, 0.0, 1)):
        monkeypatch.setattr(hmm_fast, "usable_cores", lambda n=cores: n)
        monkeypatch.setattr(warmup.os, "getloadavg", lambda load=load: (load, 0.0, 0.0))
        assert warmup.free_processes() == expect, (cores, load)


def test_the_families_name_real_cached_kernels_and_estimator_classes():
    import importlib

    from armtrak_bench.evaluation import warmup

    for cls, fams in [*warmup.FAMILIES.items(), ("armtrak_bench.evaluation.runner.Cell",
                                                  (warmup.SCORING,))]:
        module, name = cls.rsplit(".", 1)
        assert hasattr(importlib.import_module(module), name), cls
        # a family that is not an estimator's own is warmed by its warm function alone
        assert all(f.warm is not None for f in fams[1:]), cls
        for fam in fams:
            if fam.warm:
                assert callable(warmup._dispatcher(fam.warm)), fam.warm
            for s in fam.sentinels:
                d = warmup._dispatcher(s)
                assert d._cache.__class__.__name__ == "FunctionCache", s  # cache=True
                assert warmup.kernel_cached(s) in (True, False)
    names = {f.name for fams in warmup.FAMILIES.values() for f in fams}
    assert {"viterbi chain", "beam selection", "smoother", "particle filter"} <= names


def test_cold_families_warm_the_chain_first_and_the_posterior_score_where_a_posterior_is(monkeypatch):
    from armtrak_bench.estimators.averaging import Averaging
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi
    from armtrak_bench.evaluation import warmup

    monkeypatch.setattr(warmup, "kernel_cached", lambda s: False)

    def cold(*estimators):
        jobs = [warmup.WarmupJob(type(e).__name__, e, None, 0) for e in estimators]
        return {f.name: [j.warm or j.name for j in fj] for f, fj in warmup.cold_families(jobs)}

    assert cold(Viterbi()) == {"viterbi chain": [warmup.VITERBI.warm, "Viterbi"]}
    assert cold(Viterbi(), Smoother(), Averaging()) == {
        "viterbi chain": [warmup.VITERBI.warm, "Viterbi"], "smoother": ["Smoother"],
        "posterior scoring": [warmup.SCORING.warm]}
    assert "posterior scoring" not in cold(Smoother(posterior_support=0))


def test_the_families_are_balanced_heaviest_first_and_kernel_jobs_lead_their_process():
    from armtrak_bench.evaluation import warmup

    fams = [(warmup.VITERBI, ["v"]), (warmup.BEAM_SELECT, ["b"]), (warmup.SMOOTHER, ["s"]),
            (warmup.PARTICLE_FILTER, ["p"]), (warmup.SCORING, ["e"])]
    groups = warmup._assign(fams, 2)
    # (weights 13.5, 2.2, 10, 1.1, 0.5 CPU s, a child's start 1 s: the chain and the score
    # here, the rest in the child, its kernel job first)
    assert [[f.name for f, _ in g] for g in groups] == [
        ["viterbi chain", "posterior scoring"], ["beam selection", "smoother", "particle filter"]]
    assert [[f.name for f, _ in g] for g in warmup._assign(fams, 4)] == [
        ["viterbi chain"], ["smoother"], ["beam selection"], ["posterior scoring", "particle filter"]]


_SENTINEL_CHILD = r"""
import json, sys
import numpy as np
from armtrak_bench.evaluation import warmup
from armtrak_bench.evaluation.runner import WARMUP_S, trace_head
from armtrak_bench.registry import build
from armtrak_bench.reporting.bench import cold_start_trace
est = build("estimator", sys.argv[1])
if sys.argv[2] == "kernel":  # the families' own warm functions first
    for f in warmup.families_of(est):
        if f.warm:
            warmup._dispatcher(f.warm)()
est.estimate(trace_head(cold_start_trace(), WARMUP_S), np.random.default_rng(0))
print(json.dumps({s: len(warmup._dispatcher(s).overloads)
                  for f in warmup.families_of(est) for s in f.sentinels}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("name", ["viterbi", "fixed_lag_viterbi", "beam_search", "smoother",
                                  "particle_filter"])
def test_each_estimators_first_call_compiles_or_loads_its_familys_sentinels(name):
    # In a fresh process (this one has compiled everything already): the estimator's warm-up
    # call uses every sentinel of its families, so a warmed family does not look cold forever;
    # and a kernel family's warm function alone compiles the very variant the estimator uses
    # (one specialisation after both, not two).
    import json
    import subprocess
    import sys

    def used(how):
        out = subprocess.run([sys.executable, "-c", _SENTINEL_CHILD, name, how],
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    by_estimator = used("estimator")
    assert by_estimator and all(n == 1 for n in by_estimator.values()), by_estimator
    from armtrak_bench.evaluation import warmup
    from armtrak_bench.registry import build

    if any(f.warm for f in warmup.families_of(build("estimator", name))):
        by_kernel = used("kernel")
        assert by_kernel == by_estimator, by_kernel


def test_run_cells_prewarms_the_cells_it_will_compute_and_nothing_when_told_not_to(monkeypatch, tmp_path):
    from hydra import compose, initialize_config_dir

    from armtrak_bench.commands.cli import build_cells
    from armtrak_bench.evaluation import runner, warmup
    from armtrak_bench.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(config_name="config", overrides=["dataset=sim_quick"])
    cells = build_cells(cfg, {"dataset": "sim_quick", "orientation": "oracle"})
    seen = []

    def spy(cells, processes=None, pending=None):
        seen.append([c.estimator_name for c in cells if pending(c)])
        return {}

    monkeypatch.setattr(warmup, "prewarm_cells", spy)
    monkeypatch.setattr(runner, "run_cell", lambda c, *a, **k: ({}, False))
    monkeypatch.setattr(runner, "find_finished",  # viterbi's cell is stored already
                        lambda store, key, ids: {} if key.estimator == "viterbi" else None)
    runner.run_cells(cells, store_dir=tmp_path)
    assert seen == [[c.estimator_name for c in cells if c.estimator_name != "viterbi"]]
    runner.run_cells(cells, store_dir=tmp_path, rerun=True)
    assert seen[-1] == [c.estimator_name for c in cells]
    runner.run_cells(cells, store_dir=tmp_path, prewarm=False)
    assert len(seen) == 2
