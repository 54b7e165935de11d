"""Cold start (issue 18 item 5; docs/hmm_performance.md, Cold start): what was changed so that a
run compiles less keeps every result, and the benchmark's cold section reports what it claims.

- the serial twin of the Viterbi step kernel (threads = 1) gives the parallel kernel's outputs
  step by step, and a one-thread decode never calls the parallel kernel;
- the k-d split's hand-written merge sort is numpy's stable argsort;
- the smoother runs its affine-row kernels only on steps the matrix product cannot take;
- the cold section's children: the cold one compiles, the warm one loads everything.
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
    assert [r["estimator"] for r in rows] == ["imports", "averaging", "particle_filter",
                                              "posterior scoring", "default suite"]
    by = {r["estimator"]: r for r in rows}
    assert by["averaging"]["compilations"] == 0  # no numba in the cloud centroid
    assert by["particle_filter"]["compilations"] > 0
    assert by["particle_filter"]["kernels"] == "particle_filter.propagate_weigh_numba:1"
    assert by["posterior scoring"]["kernels"] == "scoring._energy_terms:1"
    assert all(r["warm_compilations"] == 0 for r in rows)  # the second child read the cache
    total = by["default suite"]
    assert total["target_s"] == bench.COLD_TARGET_S
    assert total["compilations"] == sum(r["compilations"] for r in rows[:-1])
    assert total["cold_cpu_s"] == pytest.approx(sum(r["cold_cpu_s"] for r in rows[:-1]))


def test_the_default_suite_is_the_one_the_command_runs():
    from hydra import compose, initialize_config_dir

    from armtrak_bench.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(config_name="config")
    assert bench.default_suite() == list(cfg.suite.estimators)
    assert "cold" in bench.DEFAULT_SECTIONS and "cold" not in bench.QUICK_SECTIONS
