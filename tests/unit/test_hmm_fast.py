"""hmm_fast.viterbi_fast returns exactly the reference decoder's answer (path, score bit for bit,
restarts), including near-ties, exact ties, lattice deaths, empty clouds and checkpointing."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from armtrak_bench.hmm import compiled as hmm_fast
from armtrak_bench.hmm.problem import _transition_scores, make_problem, viterbi_reference
from armtrak_bench.hmm.compiled import (BYTES_PER_STATE, backpointer_bytes, viterbi_fast,
                                    viterbi_fast_info, _trans_exact)
from armtrak_bench.hmm.family import fibonacci_sphere, synthetic_problem


def _same(ref, fast):
    assert np.array_equal(ref.path, fast.path), (ref.path, fast.path)
    assert ref.score == fast.score  # bit for bit: same float64 operations in the same order
    assert ref.resets == fast.resets


def test_exact_transition_matches_the_reference_bit_for_bit():
    # The fast decoder's rescoring must reproduce hmm._transition_scores exactly (numpy's einsum
    # summation order included), or ties could break differently.
    rng = np.random.default_rng(0)
    for _ in range(5):
        pa, pc = 0.3 * rng.normal(size=(40, 3)), 0.3 * rng.normal(size=(30, 3))
        pb, acc = 0.3 * rng.normal(size=3), 5 * rng.normal(size=3)
        dt, sig = rng.uniform(0.05, 0.3), rng.uniform(0.2, 3)
        ref = _transition_scores(pa, pb, pc, acc, dt, sig)
        mine = np.array([[_trans_exact(pa, i, pb[None], 0, pc, j, acc, dt**2, 2.0 * sig**2)
                          for j in range(len(pc))] for i in range(len(pa))])
        assert np.array_equal(ref, mine)


@pytest.mark.parametrize("seed", range(8))
def test_fast_equals_reference_on_random_problems(seed):
    rng = np.random.default_rng(seed)
    checked = 0
    for _ in range(20):
        p = synthetic_problem(rng, n_points=int(rng.integers(15, 90)),
                              n_steps=int(rng.integers(3, 14)), cap=float(rng.uniform(0.2, 0.7)),
                              empty_prob=0.1, jump_prob=0.15, prior=bool(rng.random() < 0.7),
                              v_max=float(rng.choice([1.0, 2.0])),
                              sigma=float(rng.uniform(0.3, 3.0)))
        try:
            ref = viterbi_reference(p)
        except ValueError as exc:  # no pair at the first steps: the fast decoder refuses alike
            with pytest.raises(ValueError):
                viterbi_fast(p)
            assert "no allowed pair" in str(exc)
            continue
        _same(ref, viterbi_fast(p))
        checked += 1
    assert checked >= 10


def test_lattice_deaths_and_empty_clouds_are_handled_like_the_reference():
    rng = np.random.default_rng(42)
    n_resets = n_empty = 0
    for _ in range(40):
        # Small caps and v_max * dt = 0.2 m: a flip to the far side cannot be reached.
        p = synthetic_problem(rng, n_points=50, n_steps=10, cap=0.15, v_max=1.0, empty_prob=0.15,
                              jump_prob=0.3)
        try:
            ref = viterbi_reference(p)
        except ValueError:
            continue
        _same(ref, viterbi_fast(p))
        n_resets += len(ref.resets)
        n_empty += len(p.empty_steps)
    assert n_resets >= 5 and n_empty >= 5  # the cases were really exercised


def test_exact_ties_take_the_reference_tie_break():
    # Duplicated grid points make exactly equal scores; a flat prior and zero acceleration add
    # symmetric ties. The float32 pass cannot order them, so the exact rescan must decide.
    rng = np.random.default_rng(7)
    base = fibonacci_sphere(20)
    pts = np.repeat(base, 2, axis=0)
    for trial in range(6):
        allowed = rng.random((8, len(pts))) < 0.7
        accel = np.zeros((8, 3)) if trial % 2 == 0 else rng.normal(size=(8, 3))
        p = make_problem(pts, allowed, accel, 0.2, 2.0, 1.0)
        ref = viterbi_reference(p)
        fast, info = viterbi_fast_info(p)
        _same(ref, fast)
        assert info["rescan_fraction"] > 0


@pytest.mark.parametrize("every", [2, 3, 5])
def test_checkpointing_gives_the_same_answer(every):
    rng = np.random.default_rng(100 + every)
    for _ in range(5):
        p = synthetic_problem(rng, n_points=60, n_steps=17, cap=0.4, jump_prob=0.1)
        try:
            ref = viterbi_reference(p)
        except ValueError:
            continue
        _same(ref, viterbi_fast(p, checkpoint_every=every))


def test_checkpointing_with_a_lattice_death_right_after_a_checkpoint():
    # A segment replayed from checkpoint s0 whose walk back crosses a lattice death at s0 + 1
    # must continue from the old segment's final pair, not from the path's x[s0] (the new
    # segment's). Every reset r gets a checkpoint at r - 1.
    rng = np.random.default_rng(41)
    cases = 0
    while cases < 6:
        p = synthetic_problem(rng, n_points=50, n_steps=20, cap=0.4, jump_prob=0.15)
        try:
            ref = viterbi_reference(p)
        except ValueError:
            continue
        for r in ref.resets:
            if 3 <= r <= p.n_steps - 2:
                _same(ref, viterbi_fast(p, checkpoint_every=r - 1))
                cases += 1


def test_memory_budget_switches_to_checkpointing():
    p = synthetic_problem(np.random.default_rng(3), n_points=80, n_steps=30, cap=0.5)
    assert BYTES_PER_STATE == 2
    assert backpointer_bytes(p) > 1000
    fast, info = viterbi_fast_info(p, memory_budget_bytes=1000)
    assert info["checkpoint_every"] is not None
    _same(viterbi_reference(p), fast)
    assert viterbi_fast_info(p)[1]["checkpoint_every"] is None


def test_pruning_and_rescan_statistics_are_consistent():
    p = synthetic_problem(np.random.default_rng(5), n_points=400, n_steps=6, cap=0.3)
    fast, info = viterbi_fast_info(p)
    _same(viterbi_reference(p), fast)
    assert info["transitions"] > 0
    assert 0 < info["evaluated_fraction"] <= 1
    assert 0 <= info["rescan_fraction"] < 0.05  # near-ties are rare on random data


@pytest.mark.parametrize("leaf,l2_min", [(1, 0), (3, 0), (8, 0), (64, 0), (64, 10)])
def test_small_leaves_and_the_sub_block_test_stay_exact(monkeypatch, leaf, l2_min):
    # The default tuning (leaves of 64 points, sub-block test above 128 survivors) only reaches
    # several blocks per middle point and the second test on large clouds; these settings
    # exercise both paths on problems the reference decodes quickly.
    monkeypatch.setattr(hmm_fast, "LEAF", leaf)
    monkeypatch.setattr(hmm_fast, "L2_MIN", l2_min)
    rng = np.random.default_rng(leaf + l2_min)
    tested = 0
    for n_points, cap in [(60, 0.6), (90, 0.7), (300, 0.5)] * 3:
        p = synthetic_problem(rng, n_points=n_points, n_steps=int(rng.integers(4, 9)), cap=cap,
                              jump_prob=0.1, prior=bool(rng.random() < 0.5))
        fast, info = viterbi_fast_info(p)
        _same(viterbi_reference(p), fast)
        tested += info["sub_block_tests"]
    assert tested > 0  # the second test really ran


def test_a_leaf_size_beyond_the_float32_loop_is_refused(monkeypatch):
    monkeypatch.setattr(hmm_fast, "LEAF", hmm_fast.SUB + 1)
    p = synthetic_problem(np.random.default_rng(0), n_points=30, n_steps=4, cap=0.6)
    with pytest.raises(ValueError, match="LEAF"):
        viterbi_fast_info(p)


def _check_leaves(p, leaf, order, leaf_off):
    n = len(p)
    assert np.array_equal(np.sort(order), np.arange(n))
    assert leaf_off[0] == 0 and leaf_off[-1] == n
    sizes = np.diff(leaf_off)
    assert np.all(sizes >= 1 if n else sizes == 0) and np.all(sizes <= leaf)
    if n > leaf:  # each leaf is a strictly smaller box than the whole cloud
        widest = (p.max(axis=0) - p.min(axis=0)).max()
        for s, e in zip(leaf_off[:-1], leaf_off[1:]):
            q = p[order[s:e]]
            assert (q.max(axis=0) - q.min(axis=0)).max() < widest


@pytest.mark.parametrize("leaf", [1, 2, 5, 64])
def test_compiled_spatial_leaves_are_the_reference_partition(leaf):
    rng = np.random.default_rng(11 + leaf)
    for n in [0, 1, 2, 7, 50, 64, 65, 128, 129, 300, 1200]:
        p = fibonacci_sphere(max(n, 1))[:n] + rng.normal(scale=0.01, size=(n, 3))
        p = p[rng.permutation(n)]
        if n > 10:
            p[:4] = p[4]  # equal coordinates: the stable sort decides
        fast = hmm_fast.spatial_leaves(p, leaf)
        ref = hmm_fast.spatial_leaves_reference(p, leaf)
        assert np.array_equal(fast[0], ref[0]) and np.array_equal(fast[1], ref[1])
        _check_leaves(p, leaf, *fast)


def test_full_leaves_of_a_large_cloud():
    # 1052 points, leaves of 64: the pairs of full leaves come first, the rest is halved.
    p = np.random.default_rng(2).normal(size=(1052, 3))
    order, leaf_off = hmm_fast.spatial_leaves(p, 64)
    sizes = np.diff(leaf_off)
    assert sizes.sum() == 1052 and sizes.max() == 64 and (sizes == 64).sum() >= 15


def _reachable_pair_share(p):
    """Brute force of info['pair_fill'] for a problem with a finite prior and no lattice death:
    the pairs (b, c) of steps k, k+1 (k = 1 .. T-2) that are allowed and whose b ends an
    allowed pair of steps k-1, k, over all pairs of those clouds."""
    clouds = [p.points[p.step_indices(k)] for k in range(p.n_steps)]

    def allowed(a, b):
        return ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1) <= p.radius ** 2

    live = allowed(clouds[0], clouds[1]).any(axis=0)
    pairs = dense = 0
    for k in range(1, p.n_steps - 1):
        ok = allowed(clouds[k], clouds[k + 1])
        pairs += int(ok[live].sum())
        dense += ok.size
        live = ok[live].any(axis=0)
    return pairs / dense


def test_pair_fill_is_the_allowed_reachable_share_of_the_dense_matrices():
    rng = np.random.default_rng(8)
    for v_max, n_points in [(10.0, 60), (2.0, 200), (1.0, 300)]:  # 10 m/s: every pair allowed
        p = synthetic_problem(rng, n_points=n_points, n_steps=6, cap=0.6, v_max=v_max, prior=False)
        dec, info = viterbi_fast_info(p)
        assert not dec.resets
        assert info["pair_fill"] == pytest.approx(_reachable_pair_share(p), rel=1e-12)
        if v_max == 10.0:
            assert info["pair_fill"] == 1.0
        else:
            assert 0 < info["pair_fill"] < 1


def test_whole_leaf_allowed_test_agrees_with_the_pointwise_test():
    # _box_test decides a whole leaf only when every point of it would pass (1) or fail (-1)
    # the kernel's pointwise test; radii at a point's exact computed distance are the edge.
    rng = np.random.default_rng(4)

    def d2(b, x):
        dx, dy, dz = b[0] - x[:, 0], b[1] - x[:, 1], b[2] - x[:, 2]
        return dx * dx + dy * dy + dz * dz

    decided = {1: 0, -1: 0, 0: 0}
    for _ in range(3000):
        x = rng.normal(scale=0.05, size=(int(rng.integers(1, 40)), 3)) + rng.normal(size=3) * 0.1
        b = rng.normal(size=3) * 0.1
        box = np.array([x[:, 0].min(), x[:, 0].max(), x[:, 1].min(), x[:, 1].max(),
                        x[:, 2].min(), x[:, 2].max()])
        dist = d2(b, x)
        for r2 in (dist.max(), dist.min(), np.nextafter(dist.min(), 0), rng.uniform(0, 0.1)):
            verdict = hmm_fast._box_test(b[0], b[1], b[2], box, r2)
            decided[verdict] += 1
            if verdict == 1:
                assert np.all(dist <= r2)
            elif verdict == -1:
                assert np.all(dist > r2)
    assert min(decided.values()) > 100  # all three outcomes were exercised


def test_the_kernels_best_pair_is_the_scan_of_the_scores():
    # The step kernel reports the best pair of the scores it writes (the online decoders read
    # it every step); it must be _best_pair's answer, ties included (duplicated points).
    rng = np.random.default_rng(8)
    pts = np.repeat(fibonacci_sphere(20), 2, axis=0)
    tied = 0
    for trial in range(8):
        if trial % 2:
            p = synthetic_problem(rng, n_points=120, n_steps=8, cap=0.5, jump_prob=0.1)
        else:
            p = make_problem(pts, rng.random((8, len(pts))) < 0.7, np.zeros((8, 3)), 0.2, 2.0, 1.0)
        lat = hmm_fast.DenseLattice(p)
        delta = lat.start()
        for k in range(1, p.n_steps - 1):
            delta, _bp, link = lat.advance(k, delta)
            assert lat.best_final(delta) == tuple(
                int(x) if n < 2 else float(x) for n, x in enumerate(hmm_fast._best_pair(delta)))
            if link is None:
                tied += int(np.sum(delta == delta.max()) > 1)
    assert tied > 0  # some steps had several best pairs


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs numba's pool of 2 threads")
@pytest.mark.parametrize("min_work", [0, 300_000])
def test_the_thread_count_changes_neither_path_nor_score_nor_statistics(min_work, monkeypatch):
    # Clouds of 40-120 points: several tiles of TILE middle points per step, so two threads
    # really split a step. Each thread count is compared with the reference, bit for bit.
    # min_work 0: every step on the thread pool; 300000: the small steps of these problems on
    # the serial twin, the larger ones on the pool (both kinds occur, checked below).
    monkeypatch.setattr(hmm_fast, "PARALLEL_MIN_WORK", min_work)
    rng = np.random.default_rng(11)
    kinds = set()
    checked = 0
    for _ in range(12):
        p = synthetic_problem(rng, n_points=int(rng.integers(60, 160)),
                              n_steps=int(rng.integers(4, 10)), cap=float(rng.uniform(0.4, 0.8)),
                              empty_prob=0.05, jump_prob=0.1, prior=bool(rng.random() < 0.5))
        try:
            ref = viterbi_reference(p)
        except ValueError:
            continue
        one, info1 = viterbi_fast_info(p, threads=1)
        two, info2 = viterbi_fast_info(p, threads=2)
        _same(ref, one)
        _same(ref, two)
        assert info1 == info2  # the per-tile statistics are summed alike
        n = p.allowed.sum(axis=1)
        kinds |= {bool(w >= min_work) for w in n[:-2] * n[1:-1] * n[2:]}
        checked += 1
    assert checked >= 8
    assert kinds == ({True} if min_work == 0 else {True, False})
    assert max(p.allowed.sum(axis=1)) > 2 * hmm_fast.TILE


def test_the_unpruned_baseline_is_exact_and_evaluates_every_transition():
    rng = np.random.default_rng(5)
    for _ in range(6):
        p = synthetic_problem(rng, n_points=80, n_steps=6, cap=0.6)
        ref = viterbi_reference(p)
        dec, info = viterbi_fast_info(p, prune=False)
        _same(ref, dec)
        assert info["evaluated_fraction"] == 1.0 and info["sub_block_tests"] == 0


def test_decode_threads_shares_the_cores_among_workers():
    n = numba.config.NUMBA_NUM_THREADS
    assert hmm_fast.decode_threads(1) == 1
    assert hmm_fast.decode_threads(0, workers=10**6) == 1  # never zero threads
    assert 1 <= hmm_fast.decode_threads(0) <= n
    assert hmm_fast.decode_threads(10**6) == n  # at most numba's pool
    with pytest.raises(ValueError):
        hmm_fast.decode_threads(-1)


def test_the_launchers_workers_share_the_usable_cores_for_threads_zero(monkeypatch):
    # threads=0: the usable cores (the CPU affinity) divided by the run's concurrent workers,
    # which the runner sets for the duration of a run and restores afterwards.
    monkeypatch.setattr(hmm_fast, "usable_cores", lambda: 8)
    monkeypatch.setattr(hmm_fast.numba.config, "NUMBA_NUM_THREADS", 8)
    assert hmm_fast.decode_threads(0) == 8
    with hmm_fast.launcher_workers(2):
        assert hmm_fast.decode_threads(0) == 4
        assert hmm_fast.decode_threads(3) == 3  # an explicit count is kept
        with hmm_fast.launcher_workers(3):
            assert hmm_fast.decode_threads(0) == 2
        assert hmm_fast.decode_threads(0) == 4
        assert hmm_fast.decode_threads(0, workers=8) == 1
    assert hmm_fast.decode_threads(0) == 8
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError):
            with hmm_fast.launcher_workers(bad):
                pass


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs numba's pool of 2 threads")
def test_the_online_decoders_give_the_same_path_on_two_threads(monkeypatch):
    # Every step on the thread pool (PARALLEL_MIN_WORK 0); fixed lag, instantaneous and beam.
    from armtrak_bench.hmm.family import decode_online

    from tiny_hmm import parallel_kernel_calls

    calls = parallel_kernel_calls(monkeypatch)
    rng = np.random.default_rng(12)
    checked = 0
    for _ in range(8):
        p = synthetic_problem(rng, n_points=int(rng.integers(60, 140)), n_steps=8, cap=0.7)
        try:
            viterbi_reference(p)
        except ValueError:
            continue
        for lag, width in ((3, None), (0, None), (2, 50)):
            del calls[:]
            one = decode_online(p, lag, width, threads=1)
            assert not calls  # one thread: the serial twin only
            two = decode_online(p, lag, width, threads=2)
            assert calls  # the threads reach the lattice
            assert np.array_equal(one[0], two[0]) and np.array_equal(one[1], two[1])
        checked += 1
    assert checked >= 5
    assert max(p.allowed.sum(axis=1)) > 2 * hmm_fast.TILE  # several tiles per step


def test_a_containers_cpu_quota_counts_in_whole_cores(tmp_path):
    # cgroup v2's cpu.max ("quota period", or "max"), v1's pair of files, rounded up; nothing
    # readable: no limit.
    (tmp_path / "v2").mkdir()
    for text, expect in (("150000 100000", 2), ("400000 100000", 4), ("50000 100000", 1),
                         ("max 100000", None)):
        (tmp_path / "v2" / "cpu.max").write_text(text + "\n")
        assert hmm_fast.cgroup_cpu_limit(str(tmp_path / "v2")) == expect, text
    (tmp_path / "v1" / "cpu").mkdir(parents=True)
    (tmp_path / "v1" / "cpu" / "cpu.cfs_quota_us").write_text("300000\n")
    (tmp_path / "v1" / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert hmm_fast.cgroup_cpu_limit(str(tmp_path / "v1")) == 3
    (tmp_path / "v1" / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")  # v1: no quota
    assert hmm_fast.cgroup_cpu_limit(str(tmp_path / "v1")) is None
    assert hmm_fast.cgroup_cpu_limit(str(tmp_path / "none")) is None
