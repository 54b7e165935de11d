"""Compiled exact pair-state Viterbi (numba), returning the same ``Decoded`` as ``hmm.viterbi_reference``.

Same objective, same tie-break, same lattice-death semantics as ``hmm.py`` (read its docstring);
the path is identical to the reference's, and so is the score, bit for bit.

How it is fast and still exact
------------------------------
For a middle point b and a successor c the reference maximises over predecessors a

    delta[a, b] + T(a, b, c),   T = -|(c - 2b + a)/dt^2 - acc|^2 / (2 sigma^2).

Writing q_c = c - 2b - acc dt^2 and K = 1 / (2 sigma^2 dt^4), T = -K (|q_c|^2 + 2 q_c.a + |a|^2),
so up to a constant in a the candidate score is the affine form  w_a + v_a . q_c  with
w_a = delta[a, b] - max_a delta - K|a|^2 and v_a = -2K a: three multiply-adds per transition,
vectorised over a block of successors in float32.

float32 rounding may reorder near-ties, so it only *proposes*: for every (b, c) the kernel keeps
the best and the second-best float32 score. ``E`` bounds the error of a float32 score against the
reference's float64 arithmetic (standard error analysis of the four-term sum with rounded inputs,
times a safety factor of at least 2; see ``_error_bound``). If the runner-up is more than 2E below
the best, the best is the reference's argmax for certain, and its score is recomputed with the
reference's float64 expression in the reference's operation order (``_trans_exact``), so the
stored lattice is bit-identical to the reference's. Otherwise (a near-tie) every candidate within
2E of the best is rescored in exact float64 and the lowest index wins among equals, as in the
reference. The fraction of (b, c) that needed the exact rescan is reported as
``info['rescan_fraction']``.

Exact pruning: each cloud is cut into the leaves of a k-d tree (at most LEAF = 64 points each,
``spatial_leaves``), so the allowed successors of a middle point that lie in one leaf have their
q in a small box. A predecessor t that one champion t* beats by more than 4E everywhere in the
box (min over the box of f_t* - f_t = (f_t*(centre) - f_t(centre)) - |v_t* - v_t|.halfwidths > 4E,
with f = w + v.q) can be neither the argmax nor within 2E of it, so dropping it changes nothing.
Comparing against one nearby champion is far tighter than comparing t's upper bound with the best
lower bound (|v* - v_t| instead of |v*| + |v_t|). The test runs twice: over a block of two
sub-blocks, then over each sub-block among the block's survivors. A sub-block is one leaf's
allowed successors, or those of consecutive leaves that the ball around the middle point cut
down so far that they fit into 64 together. Only about a seventh of the transitions at 2 cm
(less than half at 4 cm) are then evaluated (``info['evaluated_fraction']``).

Layout and memory
-----------------
The scores of step k are a dense matrix ``delta[cur, prev]`` over the sorted clouds of steps k
and k-1, -inf where the pair is not allowed (|a - b| > v_max dt) or not reachable. With
v_max dt = 0.4 m and clouds about that wide, most pairs of consecutive clouds are allowed (79%
on the benchmark trace at 2 and 4 cm, ``info['pair_fill']``), so the dense matrices (10 bytes
per entry with the backpointers) take less memory than lists of the allowed pairs with their
index arrays did (26 bytes per pair), and need no index arithmetic: the rows a middle point
reads are contiguous, and its new scores are written into a tile of rows that is transposed
into the next matrix every 16 middle points.
Backpointers ``bp[prev, cur]`` store the predecessor's position in its cloud, as uint16 when
clouds have fewer than 65536 points (2 bytes per pair), else int32. When the backpointers of
the whole trace would exceed ``memory_budget_bytes`` the decoder checkpoints: it keeps the
float64 scores of every S-th step only and recomputes the backpointers segment by segment
while backtracking (about twice the work, memory O(T/S + S) steps).

Phases, scratch and threads
---------------------------
``_step_kernel`` is its phases (its docstring lists them); its scratch is ``step_scratch``,
allocated once per decode by ``DenseLattice`` for the problem's largest cloud. Its tiles of
TILE middle points run on ``threads`` numba threads (``decode_threads``; 1 by default): every
tile writes disjoint parts of the outputs with its thread's scratch and the tiles' best pairs
and statistics are reduced in tile order, so path, score and statistics do not depend on the
thread count (tested for 1 and 2). One thread runs the serial twin ``_step_kernel_serial``, so
a run that asks for no more threads never compiles the parallel kernel (docs/hmm_performance.md,
Cold start). ``prune=False`` switches the dominance tests off: the benchmark's unpruned
baseline, same arithmetic and same answer.
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from armtrak_bench.hmm.problem import Decoded, HmmProblem

if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    # numba's thread pool is GNU OpenMP here (threading layer "omp"), whose workers spin for
    # milliseconds after every parallel region unless told otherwise: one parallel region per
    # step, so on a machine whose other core is busy the spinning worker takes the core the
    # decoder's own threads need (3 minutes at 4 cm on 2 threads: 4x the CPU time, 4x slower
    # than one thread, fifth round of docs/hmm_performance.md). Passive workers sleep between
    # steps instead. Read once, when numba first starts its pool; set either variable to choose.
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"

EPS32 = float(np.finfo(np.float32).eps)
EPS64 = float(np.finfo(np.float64).eps)
EPS32_ = EPS32  # globals are compile-time constants in numba
EPS64_ = EPS64
SUB = 64
"""Successors per sub-block at most: the float32 kernel runs over exactly this many (eight AVX2
vectors of float32)."""
SUBS_PER_BLOCK = 2
"""Sub-blocks per block (the first dominance test, and the error bound E)."""
LEAF = SUB
"""Points per leaf of the clouds' k-d partition (``spatial_leaves``), at most SUB, and the most
successors per sub-block: a sub-block is a leaf's allowed successors, or those of consecutive
leaves that a middle point's ball cuts down to fit together. Read when a Lattice is made, as is
L2_MIN (tests use small leaves to reach several blocks on small problems)."""
L2_MIN = 128
"""The sub-block test runs only when more than this many predecessors survive the block's."""
TILE = 16
"""Middle points per tile of the step's output transposition."""
BYTES_PER_STATE = 2
"""Backpointer bytes per pair state (uint16); beyond the memory budget the decoder checkpoints."""
PARALLEL_MIN_WORK = 1_000_000
"""A step runs on several threads only when n_prev * n_mid * n_next (its clouds' sizes, an upper
bound of its transitions) is at least this; smaller steps run the serial twin of the kernel
(``_step_kernel_serial``): waking the thread pool and the tiles' imbalance cost more than the
second thread saves there (measured in docs/hmm_performance.md, fifth round). The answer is the
same either way. Read when a DenseLattice is made (tests set 0 to force the threads)."""


# --------------------------------------------------------------------------------------------
# Layers: the allowed pairs (x[k-1], x[k]) of one step
# --------------------------------------------------------------------------------------------

@njit(cache=True)
def _d2(p, i, q, j):
    # Same operation order as the reference's ((p - q)**2).sum(-1) over three components.
    # Rows are indexed in place: a row view would cost a reference-count update per call.
    dx = p[i, 0] - q[j, 0]
    dy = p[i, 1] - q[j, 1]
    dz = p[i, 2] - q[j, 2]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def _build_layer(pa, pb, r2, order):
    """Allowed pairs between the clouds pa (previous step) and pb (this step).

    ``order`` is a permutation of pb's points in which successor lists are stored.
    Returns off (nb+1,) CSR offsets of states grouped by the current point, prv (S,) the
    predecessor position of each state, and, grouped by the previous point, soff (na+1,),
    suc (S,) successor positions and spos (S,) the state index of each (prev, cur) pair.
    """
    na, nb = pa.shape[0], pb.shape[0]
    # pb in successor order and as structure of arrays, so that the distance test over a row
    # is one contiguous, vectorisable loop (same operation order as _d2, hence the same pairs).
    bx = np.empty(nb)
    by = np.empty(nb)
    bz = np.empty(nb)
    for jj in range(nb):
        bx[jj] = pb[order[jj], 0]
        by[jj] = pb[order[jj], 1]
        bz[jj] = pb[order[jj], 2]
    ok = np.empty((na, nb), dtype=np.uint8)  # column jj is the point pb[order[jj]]
    ccnt = np.zeros(nb, dtype=np.int64)
    scnt = np.zeros(na, dtype=np.int64)
    for i in range(na):
        ax, ay, az = pa[i, 0], pa[i, 1], pa[i, 2]
        row = ok[i]
        for jj in range(nb):
            dx = ax - bx[jj]
            dy = ay - by[jj]
            dz = az - bz[jj]
            row[jj] = 1 if dx * dx + dy * dy + dz * dz <= r2 else 0
        c = 0
        for jj in range(nb):
            c += row[jj]
            ccnt[jj] += row[jj]
        scnt[i] = c
    cnt = np.zeros(nb, dtype=np.int64)
    for jj in range(nb):
        cnt[order[jj]] = ccnt[jj]
    off = np.zeros(nb + 1, dtype=np.int64)
    for j in range(nb):
        off[j + 1] = off[j] + cnt[j]
    soff = np.zeros(na + 1, dtype=np.int64)
    for i in range(na):
        soff[i + 1] = soff[i] + scnt[i]
    n_states = off[nb]
    prv = np.empty(n_states, dtype=np.int32)
    suc = np.empty(n_states, dtype=np.int32)
    spos = np.empty(n_states, dtype=np.int64)
    cur = off[:-1].copy()
    e = 0
    for i in range(na):  # i increasing: each row j of the by-current CSR comes out sorted
        row = ok[i]
        for jj in range(nb):
            if row[jj]:
                j = order[jj]  # successors of i in spatial order (compact blocks for pruning)
                prv[cur[j]] = i
                suc[e] = j
                spos[e] = cur[j]
                cur[j] += 1
                e += 1
    return off, prv, soff, suc, spos


# --------------------------------------------------------------------------------------------
# The transition step
# --------------------------------------------------------------------------------------------

@njit(cache=True)
def _trans_exact(pa, i, pb, j, pc, l, acc, dt2, denom):
    """The reference's T(pa[i], pb[j], pc[l]) with the reference's float64 operation order.

    numpy's einsum over the three components adds them as (x^2 + z^2) + y^2 on this build (its
    SIMD loop); tests/unit/test_hmm_fast.py checks this bit for bit against
    ``hmm._transition_scores``, so a numpy that sums differently fails loudly there.
    """
    inv_dt2 = 1.0 / dt2
    rx = ((pc[l, 0] - 2.0 * pb[j, 0]) + pa[i, 0]) * inv_dt2 - acc[0]
    ry = ((pc[l, 1] - 2.0 * pb[j, 1]) + pa[i, 1]) * inv_dt2 - acc[1]
    rz = ((pc[l, 2] - 2.0 * pb[j, 2]) + pa[i, 2]) * inv_dt2 - acc[2]
    return -((rx * rx + rz * rz) + ry * ry) * (1.0 / denom)


@njit(cache=True)
def _exact_scores(n, cmx, cmy, cmz, ax, ay, az, d, accx, accy, accz, dt2, denom, out):
    """out[u] = d[u] + T(a_u, b, c_u) for u < n: ``_trans_exact``'s float64 operations in its
    order, with c - 2b precomputed (cm, the same first operation). A plain element-wise loop
    without fast-math over contiguous arrays, so LLVM vectorises it, and every value stays
    bit-identical to the reference's (vector and scalar IEEE operations round alike)."""
    inv_dt2 = 1.0 / dt2
    inv_denom = 1.0 / denom
    for u in range(n):
        rx = (cmx[u] + ax[u]) * inv_dt2 - accx
        ry = (cmy[u] + ay[u]) * inv_dt2 - accy
        rz = (cmz[u] + az[u]) * inv_dt2 - accz
        out[u] = d[u] + (-((rx * rx + rz * rz) + ry * ry) * inv_denom)


# Scratch of the step kernel, allocated once per decode (``step_scratch``) for the largest
# clouds of the problem. Per worker thread (first axis): rows of the grouped arrays below.
F32_W, F32_VX, F32_VY, F32_VZ, F32_CEN, F32_W1, F32_VX1, F32_VY1, F32_VZ1 = range(9)
"""Rows of the per-predecessor float32 scratch: the affine terms of the reachable predecessors
(w, v), the pruning's centre values, and the block survivors' copies (w1, v1)."""
I64_IA, I64_IA1 = range(2)
"""Rows of the per-predecessor int64 scratch: positions in pa of the reachable predecessors and
of the block's survivors."""
F64_DA, F64_D1, F64_CEN = range(3)
"""Rows of the per-predecessor float64 scratch: the scores of the reachable predecessors and of
the block's survivors, and the near-tie rescan's affine scores."""
I32_SEL, I32_KEEP = range(2)
"""Rows of the per-predecessor int32 scratch: survivors of the block test (into the reachable
predecessors) and of the sub-block test (into the block's survivors)."""
SQ_X, SQ_Y, SQ_Z, SQ_B1, SQ_B2 = range(5)
"""Rows of the per-sub-block float32 scratch: the sub-block's q padded to SUB, best and
second-best float32 score per successor."""
G_X, G_Y, G_Z, G_D, G_S = range(5)
"""Rows of the per-sub-block float64 scratch: the winners' coordinates and scores gathered, and
their exact new scores."""


def step_scratch(n_threads: int, n_prev: int, n_next: int, n_leaves: int) -> tuple:
    """Every scratch array ``_step_kernel`` needs for clouds of at most n_prev (previous step)
    and n_next points (middle and next step) and at most n_leaves k-d leaves, for n_threads
    workers: the kernel allocates nothing per step. Per worker (first axis, the worker's
    ``numba.get_thread_id()``) and shared by the workers of one step (the last five)."""
    p = n_prev + 8  # room for the compaction's overshoot of a last, partial word of eight
    n_tiles = (n_next + TILE - 1) // TILE
    block = SUBS_PER_BLOCK * SUB
    return (np.empty((n_threads, 9, p), dtype=np.float32),  # F32_* rows
            np.empty((n_threads, 2, p), dtype=np.int64),  # I64_* rows
            np.empty((n_threads, 3, p), dtype=np.float64),  # F64_* rows
            np.empty((n_threads, 2, p), dtype=np.int32),  # I32_* rows
            np.zeros((n_threads, p // 8 + 1), dtype=np.uint64),  # the pruning's verdicts
            np.empty((n_threads, max(n_next, 1)), dtype=np.int64),  # allowed successors of b
            np.empty((n_threads, n_leaves + 2), dtype=np.int64),  # their sub-block offsets
            np.empty((n_threads, TILE, max(n_next, 1))),  # a tile of middle points' new rows
            np.empty((n_threads, 3, block), dtype=np.float32),  # q of a block
            np.empty((n_threads, 3, block)),  # c - 2b of a block
            np.empty((n_threads, 5, SUB)),  # G_* rows
            np.empty((n_threads, 5, SUB), dtype=np.float32),  # SQ_* rows
            np.empty((n_threads, SUB), dtype=np.uint32),  # the float32 winners
            # shared by the workers of a step (written before they start)
            np.empty((3, max(n_next, 1))),  # the next cloud in spatial order, by axis
            np.empty((n_leaves + 1, 6)),  # the leaves' boxes
            np.empty((3, p), dtype=np.float32),  # v_a = -2K a per predecessor
            np.empty(p),  # K |a|^2 per predecessor
            np.empty((n_tiles + 1, 3)),  # best pair per tile of middle points
            np.zeros((n_tiles + 1, 5), dtype=np.int64))  # statistics per tile


@njit(cache=True, parallel=True)
def _step_kernel(pa, pb, pc, order_c, leaf_off, leaf_cap, delta, r2, lp_c, acc, dt2, denom,
                 out, out_bp, top_pair, stats, l2_min, prune, scratch):
    """One Viterbi step on dense score matrices: the pairs (b, c) from the pairs (a, b).

    ``delta[b, a]`` is the score of the pair (pa[a], pb[b]), -inf when the pair is not allowed
    or not reachable. Writes ``out[c, b]``, the score of the pair (pb[b], pc[c]) (-inf when
    not allowed or not reachable: every entry is written), and ``out_bp[b, c]``, its best
    predecessor a (only where ``out`` is finite), and into ``top_pair`` the best pair of ``out``
    as (prev, cur, score), ties to the lexicographically lowest (prev, cur) as in
    ``_best_pair`` (score -inf and positions -1 if no entry is finite). ``stats`` counts
    [transitions, exact rescans, (b, c) pairs, transitions evaluated after pruning, sub-block
    tests run]. ``order_c`` and ``leaf_off`` are pc's ``spatial_leaves``; sub-blocks hold at
    most ``leaf_cap`` <= SUB successors; the sub-block test runs when more than ``l2_min``
    predecessors survive the block's. ``prune`` False evaluates every allowed transition (the
    benchmark's unpruned baseline: same arithmetic, same answer). ``scratch`` is
    ``step_scratch(...)`` for clouds at least this large: nothing is allocated here.

    Phases: the step's shared terms (``_step_setup``); per tile of TILE middle points
    (``_tile``), each middle point (``_middle_point``: its reachable predecessors, allowed
    successors and affine terms, then per block of successors ``_block``: q, the block's
    pruning, and per sub-block the second pruning, the float32 loop, the winners and their exact
    scores); the tiles' best pairs and statistics reduced in tile order (``_reduce_tiles``).
    """
    (f32, i64, f64, i32, kept8, sl, sb, tiles, q, cm, g, sq, arg,
     o, box, cv, ck, tile_best, tile_stats) = scratch
    kk = 1.0 / (dt2 * dt2 * denom)
    nb = pb.shape[0]
    mvx, mvy, mvz, mpa = _step_setup(pa, pc, order_c, leaf_off, kk, o, box, cv, ck)
    n_tiles = (nb + TILE - 1) // TILE
    # Tiles in parallel. Every
    # tile writes only its own columns of out, its own rows of out_bp and its own entries of
    # tile_best and tile_stats, with its thread's scratch, and computes the same numbers
    # whichever thread runs it: the step's result does not depend on the thread count.
    # (viterbi_fast_info sets numba's chunk size to 1 tile: their costs differ.)
    for tl in numba.prange(n_tiles):
        th = numba.get_thread_id()
        _tile(tl * TILE, min(nb, tl * TILE + TILE), pa, pb, pc, order_c, leaf_off, leaf_cap,
              delta, r2, lp_c, acc, dt2, denom, kk, mvx, mvy, mvz, mpa, l2_min, prune,
              out, out_bp, f32[th], i64[th], f64[th], i32[th], kept8[th], sl[th], sb[th],
              tiles[th], q[th], cm[th], g[th], sq[th], arg[th], o, box, cv, ck,
              tile_best[tl], tile_stats[tl])
    _reduce_tiles(n_tiles, tile_best, tile_stats, top_pair, stats)


@njit(cache=True)
def _step_kernel_serial(pa, pb, pc, order_c, leaf_off, leaf_cap, delta, r2, lp_c, acc, dt2,
                        denom, out, out_bp, top_pair, stats, l2_min, prune, scratch):
    """``_step_kernel`` on the calling thread (its tiles in order, worker 0's scratch), without
    numba's parallel launch: the decoder's one-thread path (threads = 1, the default) and its
    choice for small steps (``PARALLEL_MIN_WORK``). Same tiles, same reduction, so the same
    numbers bit for bit (tested against the parallel kernel). Not ``parallel=True``: compiling the
    parallel kernel is about a sixth of the default suite's cold start, and a one-thread decode
    does not need it."""
    (f32, i64, f64, i32, kept8, sl, sb, tiles, q, cm, g, sq, arg,
     o, box, cv, ck, tile_best, tile_stats) = scratch
    kk = 1.0 / (dt2 * dt2 * denom)
    nb = pb.shape[0]
    mvx, mvy, mvz, mpa = _step_setup(pa, pc, order_c, leaf_off, kk, o, box, cv, ck)
    n_tiles = (nb + TILE - 1) // TILE
    for tl in range(n_tiles):
        _tile(tl * TILE, min(nb, tl * TILE + TILE), pa, pb, pc, order_c, leaf_off, leaf_cap,
              delta, r2, lp_c, acc, dt2, denom, kk, mvx, mvy, mvz, mpa, l2_min, prune,
              out, out_bp, f32[0], i64[0], f64[0], i32[0], kept8[0], sl[0], sb[0],
              tiles[0], q[0], cm[0], g[0], sq[0], arg[0], o, box, cv, ck,
              tile_best[tl], tile_stats[tl])
    _reduce_tiles(n_tiles, tile_best, tile_stats, top_pair, stats)


@njit(cache=True)
def _step_setup(pa, pc, order_c, leaf_off, kk, o, box, cv, ck):
    """The step's terms shared by every middle point: the successor cloud in spatial order by
    axis (``o``: the allowed-pair test over it is one contiguous, vectorisable loop, with the
    operations of _d2, hence the same pairs), each leaf's bounding box (``box``: the test of a
    whole leaf at once), and the predecessor-only parts of the affine form (``cv``: v_a = -2K a
    in float32, ``ck``: K|a|^2). Returns the cloud-wide maxima of |v| per axis and of |a|_1 for
    the error bound (upper bounds of the per-b maxima, so E stays valid, slightly looser)."""
    npa, nc = pa.shape[0], pc.shape[0]
    for jj in range(nc):
        c = order_c[jj]
        o[0, jj] = pc[c, 0]
        o[1, jj] = pc[c, 1]
        o[2, jj] = pc[c, 2]
    for leaf in range(leaf_off.shape[0] - 1):
        s0, s1 = leaf_off[leaf], leaf_off[leaf + 1]  # a k-d leaf: s1 > s0
        for a in range(3):
            # np.min and np.max in one pass, the first of equal values as they keep it (a
            # loop, not numba's generic reductions: those compiled 0.8 s of the cold start)
            lo = o[a, s0]
            hi = lo
            for jj in range(s0 + 1, s1):
                x = o[a, jj]
                if x < lo:
                    lo = x
                if x > hi:
                    hi = x
            box[leaf, 2 * a] = lo
            box[leaf, 2 * a + 1] = hi
    mvx = 0.0
    mvy = 0.0
    mvz = 0.0
    mpa = 0.0
    for i in range(npa):
        px, py, pz = pa[i, 0], pa[i, 1], pa[i, 2]
        ck[i] = kk * (px * px + py * py + pz * pz)
        cv[0, i] = np.float32(-2.0 * kk * px)
        cv[1, i] = np.float32(-2.0 * kk * py)
        cv[2, i] = np.float32(-2.0 * kk * pz)
        mvx = max(mvx, abs(2.0 * kk * px))
        mvy = max(mvy, abs(2.0 * kk * py))
        mvz = max(mvz, abs(2.0 * kk * pz))
        mpa = max(mpa, abs(px) + abs(py) + abs(pz))
    return mvx, mvy, mvz, mpa


@njit(cache=True)
def _tile(j0, j1, pa, pb, pc, order_c, leaf_off, leaf_cap, delta, r2, lp_c, acc, dt2, denom,
          kk, mvx, mvy, mvz, mpa, l2_min, prune, out, out_bp, f32, i64, f64, i32, kept8, sl,
          sb, tile, q, cm, g, sq, arg, o, box, cv, ck, best, st):
    """The middle points j0 <= j < j1 (one tile): their rows of new scores go to ``tile``, then
    transposed into out[:, j0:j1] (contiguous runs in every row of out instead of one scattered
    write per row and middle point). Writes the tile's best pair (b, c, score; the first best
    over b, then the lowest c) into ``best`` and its statistics into ``st``.

    The scratch rows are taken apart here, once per tile: a view costs an atomic reference
    count update, too much to pay per block or sub-block."""
    w, vx, vy, vz = f32[F32_W], f32[F32_VX], f32[F32_VY], f32[F32_VZ]
    w1, vx1, vy1, vz1 = f32[F32_W1], f32[F32_VX1], f32[F32_VY1], f32[F32_VZ1]
    cen = f32[F32_CEN]
    ia, ia1 = i64[I64_IA], i64[I64_IA1]
    da, d1, cen64 = f64[F64_DA], f64[F64_D1], f64[F64_CEN]
    sel, keep = i32[I32_SEL], i32[I32_KEEP]
    kept = kept8.view(np.uint8)
    qx, qy, qz = q[0], q[1], q[2]
    cmx, cmy, cmz = cm[0], cm[1], cm[2]
    gx, gy, gz, gd, gs = g[G_X], g[G_Y], g[G_Z], g[G_D], g[G_S]
    sqx, sqy, sqz, b1, b2 = sq[SQ_X], sq[SQ_Y], sq[SQ_Z], sq[SQ_B1], sq[SQ_B2]
    ox, oy, oz = o[0], o[1], o[2]
    cvx, cvy, cvz = cv[0], cv[1], cv[2]
    for k in range(5):
        st[k] = 0
    best_b = -1
    best_c = -1
    best_v = -np.inf
    for j in range(j0, j1):
        orow = tile[j - j0]
        for c in range(pc.shape[0]):
            orow[c] = -np.inf
        # Reachable predecessors of b, then its allowed successors, then the affine terms.
        na, m, dmax = _reachable_predecessors(delta[j], ia, da)
        if na == 0:
            continue
        bx, by, bz = pb[j, 0], pb[j, 1], pb[j, 2]
        ns, nsb = _allowed_successors(bx, by, bz, ox, oy, oz, box, leaf_off, r2, leaf_cap,
                                      sl, sb)
        if ns == 0:
            continue
        mw = _affine_terms(na, ia, da, m, ck, cvx, cvy, cvz, w, vx, vy, vz)
        st[0] += na * ns
        st[2] += ns
        row_v = -np.inf
        row_c = -1
        brow = out_bp[j]
        for s0 in range(0, nsb, SUBS_PER_BLOCK):
            # One block: q, the block's pruning, then per sub-block the second pruning, the
            # float32 loop, the winners and their exact scores, written into the row of b.
            # (Inline, not a function: array arguments of a call, or arrays taken out of a
            # tuple, cost atomic reference count updates, too much per block: +26% at 4 cm.)
            s1 = min(s0 + SUBS_PER_BLOCK, nsb)
            c0, c1 = sb[s0], sb[s1]
            nblk = c1 - c0
            mqx, mqy, mqz, mq1 = _block_q(c0, nblk, sl, ox, oy, oz, 2.0 * bx, 2.0 * by,
                                          2.0 * bz, acc[0] * dt2, acc[1] * dt2, acc[2] * dt2,
                                          qx, qy, qz, cmx, cmy, cmz)
            mvq = mvx * mqx + mvy * mqy + mvz * mqz
            tmax = kk * (mq1 + mpa) * (mq1 + mpa)  # bounds |T| over the block (E's float64 term)
            err = _error_bound(mw, mvq, dmax, tmax)
            # Exact dominance pruning (a sub-block's successors lie in one k-d leaf, or a few
            # neighbouring cut ones, so its q lie in a small box): a predecessor that some other
            # one beats by more than 4E everywhere in the box can be neither the float32 best
            # nor within 2E of it, so dropping it changes neither the argmax nor the near-tie
            # test. Two levels: the whole block, then each of its sub-blocks (a smaller box)
            # over the block's survivors.
            # The test is evaluated in float32 (eight lanes): its own rounding (below
            # 12 EPS32 (|w| + |v||q|) + 1.5 EPS32 margin, see _prune) is covered by adding
            # 40 EPS32 (|w| + |v||q|) to the 4E it must establish.
            margin = 4.0 * err + 40.0 * EPS32_ * (mw + mvq)
            if prune:
                # (int64 casts: a literal 0, or na before its type is settled, would compile
                # more specialisations of _prune; cold start)
                n1 = _prune(np.int64(na), w, vx, vy, vz, np.int64(0), nblk, qx, qy, qz, margin,
                            cen, kept, kept8, sel)
            else:  # the unpruned baseline: every reachable predecessor survives
                n1 = na
                for k in range(na):
                    sel[k] = k
            mw1 = _copy_survivors(n1, sel, w, vx, vy, vz, ia, da, w1, vx1, vy1, vz1, ia1, d1)
            for si in range(s0, s1):
                u0, u1 = sb[si] - c0, sb[si + 1] - c0
                # (a single sub-block's box is the block's)
                if prune and s1 - s0 > 1 and n1 > l2_min:
                    st[4] += 1
                    n2 = _prune(n1, w1, vx1, vy1, vz1, u0, u1, qx, qy, qz, margin, cen, kept,
                                kept8, keep)
                    mw2 = 0.0
                    for k in range(n2):
                        mw2 = max(mw2, abs(np.float64(w1[np.uintp(keep[k])])))
                else:  # too few survivors for a second test to pay, or the block's own box
                    n2 = n1
                    for k in range(n1):
                        keep[k] = k
                    mw2 = mw1
                st[3] += n2 * (u1 - u0)
                # The near-tie test only concerns the kept predecessors (every dropped one is
                # more than 2E below the best), so their own, smaller, error bound suffices
                # there (|w| over the kept ones; |v| over the whole cloud bounds theirs).
                err2 = _error_bound(mw2 * (1.0 + 2.0 * EPS32_) + mw * 4.0 * EPS64_,
                                    mvq * (1.0 + 4.0 * EPS32_), dmax, tmax)
                _pad_sub(u0, nblk, qx, qy, qz, sqx, sqy, sqz)
                _hot_loop(n2, keep, w1, vx1, vy1, vz1, sqx, sqy, sqz, b1, b2, arg)
                nu = u1 - u0
                st[1] += _winners(nu, n2, err2, c0 + u0, j, pa, pb, pc, order_c, sl, acc, dt2,
                                  denom, w1, vx1, vy1, vz1, ia1, d1, cen64, keep, sqx, sqy, sqz,
                                  b1, b2, arg, g)
                # The winners' scores exactly as the reference computes them (_trans_exact's
                # operations in its order, vectorised over the sub-block), then the writes
                # (within the row of b).
                _exact_scores(nu, cmx[u0:], cmy[u0:], cmz[u0:], gx, gy, gz, gd, acc[0], acc[1],
                              acc[2], dt2, denom, gs)
                row_v, row_c = _write_winners(nu, c0 + u0, sl, order_c, gs, lp_c, ia1, arg, orow,
                                              brow, row_v, row_c)
        if row_v > best_v:  # middle points in increasing order: only a strictly better one
            best_v = row_v  # moves the best pair to a later b
            best_b = j
            best_c = row_c
    _flush_tile(tile, j1 - j0, out, j0)
    best[0] = best_b
    best[1] = best_c
    best[2] = best_v


@njit(cache=True)
def _reduce_tiles(n_tiles, tile_best, tile_stats, top_pair, stats):
    """The step's best pair from the tiles' (in tile order, so a later tile wins only with a
    strictly better score: the lowest (prev, cur) among equals), and its statistics."""
    best_b = -1.0
    best_c = -1.0
    best_v = -np.inf
    for tl in range(n_tiles):
        if tile_best[tl, 2] > best_v:
            best_b = tile_best[tl, 0]
            best_c = tile_best[tl, 1]
            best_v = tile_best[tl, 2]
        for k in range(5):
            stats[k] += tile_stats[tl, k]
    top_pair[0] = best_b
    top_pair[1] = best_c
    top_pair[2] = best_v


@njit(cache=True, inline="always")
def _reachable_predecessors(drow, ia, da):
    """Positions (ia) and scores (da) of the reachable predecessors (finite drow), in increasing
    position (the tie-break order); returns their number, max score and max |score|."""
    na = 0
    for i in range(drow.shape[0]):
        d = drow[i]
        ia[na] = i  # branch-free: write every position, advance past the reachable ones
        da[na] = d
        na += 1 if d > -np.inf else 0
    m = -np.inf
    dmax = 0.0
    for t in range(na):
        d = da[t]
        m = d if d > m else m
        dmax = max(dmax, abs(d))
    return na, m, dmax


@njit(cache=True, inline="always")
def _allowed_successors(bx, by, bz, ox, oy, oz, box, leaf_off, r2, leaf_cap, sl, sb):
    """Allowed successors of b (|b - c|^2 <= r^2 as _d2 computes it) into sl, positions in
    spatial order: whole leaves at once where the leaf's box is entirely inside or outside the
    ball. Sub-blocks as they come: runs of consecutive leaves' allowed successors, merged
    greedily while they fit in leaf_cap (a leaf cut by the ball around b leaves a small run);
    sub-block s is sl[sb[s]:sb[s + 1]]. Returns (successors, sub-blocks)."""
    ns = 0
    nsb = 0
    sb[0] = 0
    run = 0
    for leaf in range(leaf_off.shape[0] - 1):
        start = ns
        s0, s1 = leaf_off[leaf], leaf_off[leaf + 1]
        inside = _box_test(bx, by, bz, box[leaf], r2)
        if inside == 1:
            for jj in range(s0, s1):
                sl[ns + jj - s0] = jj
            ns += s1 - s0
        elif inside == 0:
            for jj in range(s0, s1):
                dx = bx - ox[jj]
                dy = by - oy[jj]
                dz = bz - oz[jj]
                sl[ns] = jj
                ns += 1 if dx * dx + dy * dy + dz * dz <= r2 else 0
        if run + ns - start > leaf_cap:  # this leaf's run starts a new sub-block
            nsb += 1
            sb[nsb] = start
            run = 0
        run += ns - start
    if run > 0:
        nsb += 1
        sb[nsb] = ns
    return ns, nsb


@njit(cache=True, inline="always")
def _affine_terms(na, ia, da, m, ck, cvx, cvy, cvz, w, vx, vy, vz):
    """w_a = delta - max delta - K|a|^2 (float32) and v_a of the reachable predecessors;
    returns max |w| (float64, before rounding)."""
    mw = 0.0
    for t in range(na):
        i = np.uintp(ia[t])
        ww = (da[t] - m) - ck[i]
        w[t] = np.float32(ww)
        vx[t] = cvx[i]
        vy[t] = cvy[i]
        vz[t] = cvz[i]
        mw = max(mw, abs(ww))
    return mw


@njit(cache=True, inline="always")
def _block_q(c0, nblk, sl, ox, oy, oz, bx2, by2, bz2, adx, ady, adz, qx, qy, qz, cmx, cmy,
             cmz):
    """q = (c - 2b) - acc dt^2 (float32) and c - 2b (float64, also the first operation of
    _trans_exact) of the block's successors sl[c0:c0 + nblk]; returns max |q| per axis and of
    |q|_1 (for E)."""
    mqx = 0.0
    mqy = 0.0
    mqz = 0.0
    mq1 = 0.0
    for t in range(nblk):
        jj = np.uintp(sl[c0 + t])
        mx = ox[jj] - bx2
        my = oy[jj] - by2
        mz = oz[jj] - bz2
        cmx[t] = mx
        cmy[t] = my
        cmz[t] = mz
        qxx = mx - adx
        qyy = my - ady
        qzz = mz - adz
        qx[t] = np.float32(qxx)
        qy[t] = np.float32(qyy)
        qz[t] = np.float32(qzz)
        ax_, ay_, az_ = abs(qxx), abs(qyy), abs(qzz)
        mqx = max(mqx, ax_)
        mqy = max(mqy, ay_)
        mqz = max(mqz, az_)
        mq1 = max(mq1, ax_ + ay_ + az_)
    return mqx, mqy, mqz, mq1


@njit(cache=True, inline="always")
def _copy_survivors(n1, sel, w, vx, vy, vz, ia, da, w1, vx1, vy1, vz1, ia1, d1):
    """The block's survivors, contiguous, with what the exact rescoring of a winner needs;
    returns their max |w|."""
    mw1 = 0.0
    for k in range(n1):
        t = np.uintp(sel[k])
        w1[k] = w[t]
        vx1[k] = vx[t]
        vy1[k] = vy[t]
        vz1[k] = vz[t]
        ia1[k] = ia[t]
        d1[k] = da[t]
        mw1 = max(mw1, abs(np.float64(w[t])))
    return mw1


@njit(cache=True, inline="always")
def _pad_sub(u0, nblk, qx, qy, qz, sqx, sqy, sqz):
    """The sub-block's q from position u0 of the block, padded to exactly SUB successors with
    finite dummies (results ignored): the float32 loop then has a constant trip count that LLVM
    vectorises without remainder."""
    for u in range(SUB):
        if u0 + u < nblk:
            sqx[u] = qx[u0 + u]
            sqy[u] = qy[u0 + u]
            sqz[u] = qz[u0 + u]
        else:
            sqx[u] = 0.0
            sqy[u] = 0.0
            sqz[u] = 0.0


@njit(cache=True, inline="always")
def _winners(nu, n2, err2, cs, j, pa, pb, pc, order_c, sl, acc, dt2, denom, w1, vx1, vy1, vz1,
             ia1, d1, cen64, keep, sqx, sqy, sqz, b1, b2, arg, g):
    """The winner of each of the sub-block's nu successors (sl[cs + u]) into arg: from the
    float32 arg, or for a near-tie in float32 by an exact rescan of the kept predecessors whose
    affine score (recomputed in float64 from the same rounded inputs, so within err2 of the
    reference too) is within 2 err2 of the best, in increasing order so that the lowest index
    wins exact ties. Then the winners' inputs gathered (gx.., gd: the exact rescoring's loop is
    then contiguous), into the G_* rows of g. Returns the number of rescans."""
    rescans = 0
    for u in range(nu):
        if b2[u] >= b1[u] - 2.0 * err2:
            rescans += 1
            cl = order_c[sl[cs + u]]
            qxu = np.float64(sqx[u])
            qyu = np.float64(sqy[u])
            qzu = np.float64(sqz[u])
            top = -np.inf
            for k in range(n2):
                t1 = keep[k]
                cen64[k] = np.float64(w1[t1]) + np.float64(vx1[t1]) * qxu \
                    + np.float64(vy1[t1]) * qyu + np.float64(vz1[t1]) * qzu
                if cen64[k] > top:
                    top = cen64[k]
            best = -np.inf
            bt = -1
            for k in range(n2):
                if cen64[k] >= top - 2.0 * err2:
                    tt = keep[k]
                    sc64 = d1[tt] + _trans_exact(pa, ia1[tt], pb, j, pc, cl, acc, dt2, denom)
                    if sc64 > best:
                        best = sc64
                        bt = tt
            arg[u] = bt
        p = arg[u]
        i = np.uintp(ia1[p])
        g[G_X, u] = pa[i, 0]
        g[G_Y, u] = pa[i, 1]
        g[G_Z, u] = pa[i, 2]
        g[G_D, u] = d1[p]
    return rescans


@njit(cache=True, inline="always")
def _write_winners(nu, cs, sl, order_c, gs, lp_c, ia1, arg, orow, brow, row_v, row_c):
    """New scores (exact score + prior of c) and backpointers of the sub-block's successors
    sl[cs + u]; returns the row's running best (score, c), the lowest c among equals."""
    for u in range(nu):
        cl = np.uintp(order_c[np.uintp(sl[cs + u])])
        v = gs[u] + lp_c[cl]
        orow[cl] = v
        brow[cl] = ia1[arg[u]]
        ci = np.int64(cl)
        if v > row_v or (v == row_v and row_c >= 0 and ci < row_c):
            row_v = v
            row_c = ci
    return row_v, row_c


@njit(cache=True)
def _box_test(bx, by, bz, box, r2):
    """1 if every point of the box (lo_x, hi_x, lo_y, hi_y, lo_z, hi_z) passes the allowed-pair
    test against b as the kernel computes it (fl((dx^2 + dy^2) + dz^2) <= r^2, dx = fl(bx - x)),
    -1 if none does, 0 if undecided. Exact, not a tolerance: rounding is monotonic, so the
    computed distance of any point in the box lies between the same computation on the box's
    nearest and farthest coordinates."""
    far = 0.0
    near = 0.0
    for a in range(3):
        b = bx if a == 0 else (by if a == 1 else bz)
        dlo = b - box[2 * a]  # >= b - x for every x in the box, in floating point too
        dhi = b - box[2 * a + 1]
        f = max(abs(dlo), abs(dhi))
        n = 0.0 if dhi <= 0.0 <= dlo else min(abs(dlo), abs(dhi))
        far = far + f * f if a > 0 else f * f
        near = near + n * n if a > 0 else n * n
    if far <= r2:
        return 1
    if near > r2:
        return -1
    return 0


@njit(cache=True)
def _flush_tile(tile, rows, out, j0):
    """out[c, j0 + r] = tile[r, c] for r < rows: a tile of middle points' rows, transposed
    (the tile may be wider than out has rows: scratch for the largest cloud)."""
    for c in range(out.shape[0]):
        for r in range(rows):
            out[c, j0 + r] = tile[r, c]


@njit(cache=True)
def _prune(n, w, vx, vy, vz, u0, u1, qx, qy, qz, margin, cen, kept, kept8, sel):
    """Positions t < n (into sel, increasing; returns how many) of the candidates that no single
    champion provably beats by more than 4E everywhere in the box of the float32 q[u0:u1].

    The champion t* is the best f_t(q) = w_t + v_t.q at the centre c of the box (half-widths h;
    it leaves fewer survivors than the best lower bound over the box, and costs less); t is
    dropped when min over the box of f_t*(q) - f_t(q), which is
    (f_t*(c) - f_t(c)) - |v_t* - v_t|.h, exceeds ``margin``. This is never weaker than comparing
    t's upper bound with the best lower bound (|v* - v_t| <= |v*| + |v_t|), and much stronger
    for predecessors near the champion. Any champion is valid; only the gap must be safe. It
    runs in float32, eight lanes: each operation rounds once, the centre values carry at most
    2 EPS32 (|w| + |v||c|) each, and with |c| <= max|q|, |v* - v_t| <= 2 max|v| the computed gap
    is within 12 EPS32 (|w| + |v||q|) + 1.5 EPS32 margin of the exact one, so the caller adds
    40 EPS32 (|w| + |v||q|) to the 4E the exactness argument needs.
    The box is widened to contain every q after its centre is rounded to float32.
    """
    lx = np.float32(np.inf)
    ly = np.float32(np.inf)
    lz = np.float32(np.inf)
    hx = np.float32(-np.inf)
    hy = np.float32(-np.inf)
    hz = np.float32(-np.inf)
    for u in range(u0, u1):
        x, y, z = qx[u], qy[u], qz[u]
        lx = x if x < lx else lx
        ly = y if y < ly else ly
        lz = z if z < lz else lz
        hx = x if x > hx else hx
        hy = y if y > hy else hy
        hz = z if z > hz else hz
    cx = np.float32(0.5 * (np.float64(hx) + np.float64(lx)))
    cy = np.float32(0.5 * (np.float64(hy) + np.float64(ly)))
    cz = np.float32(0.5 * (np.float64(hz) + np.float64(lz)))
    up = 1.0 + 2.0 ** -20  # round the half-widths up: the box must contain every q
    ex = np.float32(up * max(np.float64(hx) - np.float64(cx), np.float64(cx) - np.float64(lx)))
    ey = np.float32(up * max(np.float64(hy) - np.float64(cy), np.float64(cy) - np.float64(ly)))
    ez = np.float32(up * max(np.float64(hz) - np.float64(cz), np.float64(cz) - np.float64(lz)))
    for t in range(n):
        cen[t] = w[t] + vx[t] * cx + vy[t] * cy + vz[t] * cz
    best = _max_finite32(n, cen)
    ts = 0
    while cen[ts] < best:  # the champion: the first best at the centre
        ts += 1
    sx, sy, sz = vx[ts], vy[ts], vz[ts]
    top = np.float32(np.float64(cen[ts]) - margin)
    zero = np.float32(0.0)
    for t in range(n):
        gap = (top - cen[t]) - (abs(sx - vx[t]) * ex + abs(sy - vy[t]) * ey
                                + abs(sz - vz[t]) * ez)
        kept[t] = 1 if gap <= zero else 0
    n8 = (n + 7) // 8
    for t in range(n, 8 * n8):
        kept[t] = 0
    # Compaction: most words of eight verdicts are all drops (the survivors are few and come
    # in runs), and those are skipped whole; in the others, branch-free: write every position,
    # advance past the kept ones (sel has room for the overshoot of a last, partial word).
    nk = 0
    for g in range(n8):
        if kept8[g] == 0:
            continue
        for t in range(8 * g, 8 * g + 8):
            sel[nk] = t
            nk += kept[t]
    return nk


@njit(cache=True, fastmath={"nnan", "nsz"})
def _max_finite32(n, x):
    """max(x[:n]) of NaN-free float32 values (n >= 1); a max is exact in any order, so the
    flags only let LLVM vectorise it."""
    # Eight independent running maxima: a single one is a chain of dependent compares
    # (latency-bound, about 1.3 ns per element).
    m0 = m1 = m2 = m3 = m4 = m5 = m6 = m7 = np.float32(-np.inf)
    t = 0
    while t + 8 <= n:
        m0 = x[t] if x[t] > m0 else m0
        m1 = x[t + 1] if x[t + 1] > m1 else m1
        m2 = x[t + 2] if x[t + 2] > m2 else m2
        m3 = x[t + 3] if x[t + 3] > m3 else m3
        m4 = x[t + 4] if x[t + 4] > m4 else m4
        m5 = x[t + 5] if x[t + 5] > m5 else m5
        m6 = x[t + 6] if x[t + 6] > m6 else m6
        m7 = x[t + 7] if x[t + 7] > m7 else m7
        t += 8
    while t < n:
        m0 = x[t] if x[t] > m0 else m0
        t += 1
    m0 = m1 if m1 > m0 else m0
    m2 = m3 if m3 > m2 else m2
    m4 = m5 if m5 > m4 else m4
    m6 = m7 if m7 > m6 else m6
    m0 = m2 if m2 > m0 else m0
    m4 = m6 if m6 > m4 else m4
    return m4 if m4 > m0 else m0


@njit(cache=True, fastmath={"contract"})
def _hot_loop(na, sel, w, vx, vy, vz, qx, qy, qz, b1, b2, arg):
    """Best and second-best of w[p] + v[p].q[u] over the candidates p = sel[k], k < na, for
    each of the SUB successors u (float32, FMA allowed); arg holds the winning p. b1, b2 and
    arg are reset here.

    Four candidates per pass; the update order among equal scores does not matter for
    exactness (an equal runner-up triggers the exact rescan), only that b1 and b2 are the two
    largest values.
    """
    ninf = np.float32(-np.inf)
    for u in range(SUB):
        b1[u] = ninf
        b2[u] = ninf
        arg[u] = 0
    t = 0
    while t + 4 <= na:
        p0, p1 = np.uintp(sel[t]), np.uintp(sel[t + 1])  # unsigned: no wraparound code
        p2, p3 = np.uintp(sel[t + 2]), np.uintp(sel[t + 3])
        w0, w1, w2, w3 = w[p0], w[p1], w[p2], w[p3]
        x0, x1, x2, x3 = vx[p0], vx[p1], vx[p2], vx[p3]
        y0, y1, y2, y3 = vy[p0], vy[p1], vy[p2], vy[p3]
        z0, z1, z2, z3 = vz[p0], vz[p1], vz[p2], vz[p3]
        t0, t1, t2, t3 = np.uint32(p0), np.uint32(p1), np.uint32(p2), np.uint32(p3)
        for u in range(SUB):
            a = qx[u]
            b = qy[u]
            c = qz[u]
            o = b1[u]
            r = b2[u]
            g = arg[u]
            sc = w0 + x0 * a + y0 * b + z0 * c
            gt = sc > o
            lo = o if gt else sc
            r = lo if lo > r else r
            o = sc if gt else o
            g = t0 if gt else g
            sc = w1 + x1 * a + y1 * b + z1 * c
            gt = sc > o
            lo = o if gt else sc
            r = lo if lo > r else r
            o = sc if gt else o
            g = t1 if gt else g
            sc = w2 + x2 * a + y2 * b + z2 * c
            gt = sc > o
            lo = o if gt else sc
            r = lo if lo > r else r
            o = sc if gt else o
            g = t2 if gt else g
            sc = w3 + x3 * a + y3 * b + z3 * c
            gt = sc > o
            lo = o if gt else sc
            r = lo if lo > r else r
            o = sc if gt else o
            g = t3 if gt else g
            b1[u] = o
            b2[u] = r
            arg[u] = g
        t += 4
    while t < na:
        p = np.uintp(sel[t])
        wa, xa, ya, za, tt = w[p], vx[p], vy[p], vz[p], np.uint32(p)
        for u in range(SUB):
            sc = wa + xa * qx[u] + ya * qy[u] + za * qz[u]
            o = b1[u]
            gt = sc > o
            lo = o if gt else sc
            b2[u] = lo if lo > b2[u] else b2[u]
            b1[u] = sc if gt else o
            arg[u] = tt if gt else arg[u]
        t += 1


@njit(cache=True)
def _error_bound(mw, mvq, dmax, tmax):
    """Bound on |float32 score - reference float64 score| (up to a constant per (b, c)).

    float32: every input (w, v, q) is rounded once (relative EPS32) and the sum w + v.q of four
    terms takes at most four more roundings, so the error is below about 7 EPS32 (|w| + sum|v||q|);
    we use 16. float64: the reference's own rounding of delta + T, below a few EPS64 times the
    magnitudes; we use 64. Both are then doubled by the caller's 2E margin.
    """
    return 16.0 * 1.1920928955078125e-07 * (mw + mvq) + 64.0 * 2.220446049250313e-16 * (dmax + tmax)


@njit(cache=True)
def _fresh(off, prv, lp_a, lp_b, base):
    """Scores of a segment that starts with the pairs of this layer (prior terms only)."""
    out = np.empty(off[-1], dtype=np.float64)
    for j in range(off.shape[0] - 1):
        for s in range(off[j], off[j + 1]):
            out[s] = (lp_a[prv[s]] + lp_b[j]) + base
    return out


@njit(cache=True)
def _fresh_dense(pa, pb, r2, lp_a, lp_b, base):
    """Scores (nb, na) of a segment that starts with the pairs (pa[a], pb[b]): prior terms
    where the pair is allowed, -inf elsewhere (the pairs and the sums of ``_fresh``)."""
    na, nb = pa.shape[0], pb.shape[0]
    out = np.empty((nb, na), dtype=np.float64)
    for j in range(nb):
        for i in range(na):
            out[j, i] = (lp_a[i] + lp_b[j]) + base if _d2(pa, i, pb, j) <= r2 else -np.inf
    return out


@njit(cache=True)
def _best_pair(delta):
    """(prev, cur) positions of the best pair of ``delta[cur, prev]`` (score -inf if none);
    ties go to the lexicographically lowest (prev, cur) pair."""
    best = -np.inf
    bi = -1
    bj = -1
    for j in range(delta.shape[0]):
        for i in range(delta.shape[1]):
            d = delta[j, i]
            if d > best or (d == best and bi >= 0 and (i < bi or (i == bi and j < bj))):
                best = d
                bi = i
                bj = j
    return bi, bj, best


# --------------------------------------------------------------------------------------------
# Python-level lattice walk (one compiled call per step)
# --------------------------------------------------------------------------------------------

class Steps:
    """The per-step clouds, priors and constants of an HmmProblem (positions index the sorted
    cloud of each step, ``idx[k]``)."""

    def __init__(self, problem: HmmProblem, partition=None):
        """``partition``: the k-d leaves of a cloud, ``spatial_leaves`` (None) or its numpy
        oracle ``spatial_leaves_reference`` (the same arrays; ``warm_step_kernel`` uses it so
        as not to compile the compiled one)."""
        self.problem = problem
        self.idx = [problem.step_indices(k) for k in range(problem.n_steps)]
        self.pts = [np.ascontiguousarray(problem.points[i]) for i in self.idx]
        # Per step: the prior plus the soft cloud's weight; the kernels add lps[k + 1] after the
        # max over predecessors, so their pruning (which compares predecessors) is unaffected.
        lps = problem.step_log_priors()
        self.lps = [np.ascontiguousarray(lps[k, i]) for k, i in enumerate(self.idx)]
        self.r2 = problem.radius ** 2
        self.dt2 = problem.dt ** 2
        self.denom = 2.0 * problem.sigma_accel ** 2
        if not 1 <= LEAF <= SUB:
            raise ValueError(f"LEAF must be in [1, {SUB}], got {LEAF}")
        self.leaf = int(LEAF)
        # successors in compact boxes: (order, leaf_off) per step
        partition = spatial_leaves if partition is None else partition
        self.leaves = [partition(p, self.leaf) for p in self.pts]
        # A writable copy: the pipeline's accelerations are read-only arrays, synthetic ones are
        # not, and numba compiles a kernel once per flag (cold start).
        self.accel = np.array(problem.accel, dtype=np.float64, order="C")


@dataclass(frozen=True)
class Layer:
    """The allowed pairs (x[k-1], x[k]) of step k as sparse lists, grouped by the current point
    (``off``: CSR offsets, ``prv``: predecessor positions) and by the previous one (``soff``,
    ``suc``: successor positions, ``spos``: the state index of each)."""

    k: int
    off: np.ndarray
    prv: np.ndarray
    soff: np.ndarray
    suc: np.ndarray
    spos: np.ndarray

    @property
    def n_states(self) -> int:
        return int(self.off[-1])

    def cur_of_states(self) -> np.ndarray:
        # int32 as prv: the smoother's _marginal reads either, and compiles once per dtype
        return np.repeat(np.arange(len(self.off) - 1, dtype=np.int32), np.diff(self.off))


class Lattice(Steps):
    """Sparse pair layers (states only where allowed), for the forward-backward smoother."""

    def layer(self, k: int) -> Layer:
        """Pairs (x[k-1], x[k]), k >= 1."""
        return Layer(k, *_build_layer(self.pts[k - 1], self.pts[k], self.r2, self.leaves[k][0]))

    def fresh(self, lay: Layer, base: float = 0.0) -> np.ndarray:
        return _fresh(lay.off, lay.prv, self.lps[lay.k - 1], self.lps[lay.k], base)

    def start(self) -> tuple[Layer, np.ndarray]:
        lay = self.layer(1)
        if lay.n_states == 0:
            raise ValueError("no allowed pair at steps 0-1 (clouds farther apart than v_max * dt)")
        return lay, self.fresh(lay)


class DenseLattice(Steps):
    """The Viterbi decoders' view: the scores of step k as a dense matrix ``delta[cur, prev]``
    over the clouds of steps k and k-1 (-inf where the pair is not allowed or not reachable).

    See the module docstring (Layout and memory); the backpointers of step k are
    ``bp[prev, cur]``.
    """

    def __init__(self, problem: HmmProblem, prune: bool = True, threads: int = 1,
                 partition=None):
        super().__init__(problem, partition)
        self.threads = decode_threads(threads)  # of the step kernel (1: the calling thread)
        self.bp_dtype = np.uint16 if problem.allowed.sum(axis=1).max() < 65536 else np.int32
        # False: every allowed transition evaluated (the benchmark's unpruned baseline).
        self.prune = bool(prune)
        n_max = max(len(p) for p in self.pts)
        self.scratch = step_scratch(numba.config.NUMBA_NUM_THREADS, n_max, n_max,
                                    max(len(off) - 1 for _, off in self.leaves))
        self.stats = np.zeros(5, dtype=np.int64)
        self.dense_pairs = 0  # entries of the score matrices computed by advance()
        # Read at run time (not a numba global), as LEAF is in Steps, so that tests can
        # exercise the sub-block test on small problems.
        self.l2_min = int(L2_MIN)
        self.parallel_min_work = int(PARALLEL_MIN_WORK)  # idem, for the tests of the threads
        self._best: tuple[np.ndarray, tuple[int, int, float]] | None = None

    def fresh(self, k: int, base: float = 0.0) -> np.ndarray:
        """Scores of a segment starting with the pairs (x[k-1], x[k]): prior terms only."""
        return _fresh_dense(self.pts[k - 1], self.pts[k], self.r2, self.lps[k - 1], self.lps[k],
                            base)

    def start(self) -> np.ndarray:
        delta = self.fresh(1)
        if not np.any(delta > -np.inf):
            raise ValueError("no allowed pair at steps 0-1 (clouds farther apart than v_max * dt)")
        return delta

    def advance(self, k: int, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                         tuple[int, int] | None]:
        """From step k's scores to step k+1's: (scores, backpointers, link).

        link is None, or the old segment's best final pair (positions into the clouds of
        steps k-1 and k) when the lattice died and a new segment starts at step k+1.
        """
        nb, nc = len(self.pts[k]), len(self.pts[k + 1])
        self.dense_pairs += nb * nc
        nxt = np.empty((nc, nb))
        bp = np.empty((nb, nc), dtype=self.bp_dtype)
        order, leaf_off = self.leaves[k + 1]
        best = np.empty(3)
        args = (self.pts[k - 1], self.pts[k], self.pts[k + 1], order, leaf_off, self.leaf, delta,
                self.r2, self.lps[k + 1], self.accel[k], self.dt2, self.denom, nxt, bp, best,
                self.stats, self.l2_min, self.prune, self.scratch)
        if self.threads > 1 and len(self.pts[k - 1]) * nb * nc >= self.parallel_min_work:
            with decode_threads_set(self.threads):
                _step_kernel(*args)
        else:  # one thread, or a step too small for the pool to pay (same numbers)
            _step_kernel_serial(*args)
        link = None
        if best[2] == -np.inf:  # no finite score: the lattice died
            i, j, score = self.best_final(delta)
            link = (i, j)
            nxt = self.fresh(k + 1, score)
            if not np.any(nxt > -np.inf):
                raise ValueError(f"no allowed pair at steps {k}-{k + 1}")
        else:  # the kernel's best pair, for best_final (the online decoders ask every step)
            self._best = (nxt, (int(best[0]), int(best[1]), float(best[2])))
        return nxt, bp, link

    def best_final(self, delta: np.ndarray) -> tuple[int, int, float]:
        """(prev, cur, score) of the best pair of ``delta``, ties to the lowest (prev, cur).

        For the matrix the last ``advance`` returned, the kernel's answer (keyed by identity:
        score matrices are never changed in place; ``prune_to_beam`` makes a new one)."""
        if self._best is not None and self._best[0] is delta:
            return self._best[1]
        i, j, score = _best_pair(delta)
        return int(i), int(j), float(score)


def warm_step_kernel() -> None:
    """Compile the serial step kernel (the Viterbi chain: viterbi, fixed-lag, beam search's
    lattice) with the argument types ``DenseLattice.advance`` passes, on a tiny problem whose
    k-d leaves come from the numpy oracle. The parallel warm-up (evaluation/warmup.py) calls it
    before the chain's estimators: the step kernel is the longest compilation of the default
    suite, and meanwhile another process compiles the k-d leaves (the smoother's lattice uses
    them too), which the estimators then load from the cache instead of compiling them here."""
    g = np.linspace(-0.05, 0.05, 3)
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    t_steps = 4
    problem = HmmProblem(points=points, allowed=np.ones((t_steps, len(points)), dtype=bool),
                         accel=np.zeros((t_steps, 3)), dt=0.2, v_max=2.0, sigma_accel=1.0)
    lat = DenseLattice(problem, partition=spatial_leaves_reference)
    lat.advance(1, lat.start())


def spatial_leaves(p: np.ndarray, leaf: int) -> tuple[np.ndarray, np.ndarray]:
    """A k-d tree partition of the points p into leaves of at most ``leaf`` points: compact
    boxes for the pruning (the kernel's sub-blocks are the leaves' allowed successors).

    Returns (order, leaf_off): ``order`` lists the points leaf after leaf, leaf L is
    order[leaf_off[L]:leaf_off[L + 1]]. A node of n > 2 ``leaf`` points is split along its
    widest axis (stable sort; the first axis among equal extents) so that its first part holds
    a whole number of pairs of full leaves, about half of it; a node of ``leaf`` < n <= 2 ``leaf``
    points is halved the same way. So leaves are mostly full, consecutive leaves mostly
    siblings, and a leaf's box is small: about 19 cm summed over its three half-widths at 2 cm,
    against 27 cm for 64 consecutive points in a cell-by-cell order.
    """
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
    return _kd_leaves(np.ascontiguousarray(p, dtype=np.float64), int(leaf))


@njit(cache=True)
def _first_part(n: int, leaf: int) -> int:
    """Points in the first child of a k-d node of n > ``leaf`` points (see ``spatial_leaves``)."""
    if n > 2 * leaf:
        return max(2 * leaf, (n + 2 * leaf) // (4 * leaf) * (2 * leaf))
    return n // 2


def spatial_leaves_reference(p: np.ndarray, leaf: int) -> tuple[np.ndarray, np.ndarray]:
    """``spatial_leaves`` as a plain recursive numpy function: the compiled version's oracle."""
    leaves: list[np.ndarray] = []

    def node(idx: np.ndarray) -> None:
        if len(idx) <= leaf:
            leaves.append(idx)
            return
        q = p[idx]
        axis = int(np.argmax(q.max(axis=0) - q.min(axis=0)))
        idx = idx[np.argsort(q[:, axis], kind="stable")]
        n1 = _first_part(len(idx), leaf)
        node(idx[:n1])
        node(idx[n1:])

    if len(p) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64)
    node(np.arange(len(p)))
    sizes = [len(x) for x in leaves]
    return (np.concatenate(leaves).astype(np.int64),
            np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64))


@njit(cache=True)
def _sort_segment(p, order, s, e):
    """Sort order[s:e] stably along the widest axis of its points (the first among equals)."""
    ext = np.empty(3)
    for a in range(3):
        lo = np.inf
        hi = -np.inf
        for t in range(s, e):
            x = p[order[t], a]
            lo = min(lo, x)
            hi = max(hi, x)
        ext[a] = hi - lo
    axis = 0
    for a in range(1, 3):
        if ext[a] > ext[axis]:
            axis = a
    # A bottom-up merge sort, stable as np.argsort(kind="mergesort") is, so the same order:
    # numba's argsort with the fancy indexing and the slice assignment around it took about a
    # tenth of the default suite's cold start to compile (docs/hmm_performance.md, Cold start).
    m = e - s
    keys = np.empty(m)
    idx = np.empty(m, dtype=np.int64)
    for t in range(m):
        idx[t] = order[s + t]
        keys[t] = p[idx[t], axis]
    keys2 = np.empty(m)
    idx2 = np.empty(m, dtype=np.int64)
    width = 1
    while width < m:
        for lo in range(0, m, 2 * width):
            mid = min(lo + width, m)
            hi = min(lo + 2 * width, m)
            a, b = lo, mid
            for t in range(lo, hi):
                # the right run's key first only when strictly smaller: equal keys keep their order
                if b < hi and (a >= mid or keys[b] < keys[a]):
                    keys2[t] = keys[b]
                    idx2[t] = idx[b]
                    b += 1
                else:
                    keys2[t] = keys[a]
                    idx2[t] = idx[a]
                    a += 1
        keys, keys2 = keys2, keys
        idx, idx2 = idx2, idx
        width *= 2
    for t in range(m):
        order[s + t] = idx[t]


@njit(cache=True)
def _kd_leaves(p, leaf):
    """``spatial_leaves_reference`` without recursion: a stack of segments of ``order``, the
    first part on top."""
    n = p.shape[0]
    order = np.arange(n)
    leaf_off = np.empty(n + 1, dtype=np.int64)  # at most n leaves
    nl = 0
    stack_s = np.empty(64, dtype=np.int64)  # depth about log2(n / leaf) + 1, far below 64
    stack_e = np.empty(64, dtype=np.int64)
    stack_s[0] = 0
    stack_e[0] = n
    top = 1
    while top > 0:
        top -= 1
        s, e = stack_s[top], stack_e[top]
        m = e - s
        if m <= leaf:
            leaf_off[nl] = s
            nl += 1
            continue
        _sort_segment(p, order, s, e)
        n1 = _first_part(m, leaf)
        stack_s[top], stack_e[top] = s + n1, e
        stack_s[top + 1], stack_e[top + 1] = s, s + n1
        top += 2
    leaf_off[nl] = n
    return order, leaf_off[:nl + 1].copy()


def backpointer_bytes(problem: HmmProblem) -> int:
    """Backpointer memory of a full decode: one dense (n_{k-1}, n_k) matrix per step
    (every pair of cloud points, allowed or not; steps 0 and 1 hold none, so this bounds it)."""
    n = problem.allowed.sum(axis=1).astype(np.int64)
    per = 2 if n.max() < 65536 else 4
    return int(np.sum(n[:-1] * n[1:]) * per)


def decode_memory_bytes(problem: HmmProblem, memory_budget_bytes: int = 1024**3) -> int:
    """Upper bound of what ``viterbi_fast`` keeps at once under ``memory_budget_bytes``.

    Without checkpointing: every backpointer. With it (S = sqrt(T) steps per segment): one
    segment's backpointers plus the float64 scores of T/S checkpoint steps.
    """
    full = backpointer_bytes(problem)
    if full <= memory_budget_bytes:
        return full
    t_steps = problem.n_steps
    every = max(2, int(math.sqrt(t_steps)))
    n = problem.allowed.sum(axis=1).astype(np.int64)
    states = n[:-1] * n[1:]
    segment = full * every / t_steps
    checkpoints = (t_steps / every) * float(states.max()) * 8
    return int(segment + checkpoints)


def viterbi_fast(problem: HmmProblem, memory_budget_bytes: int = 1024**3,
                 checkpoint_every: int | None = None, threads: int = 1,
                 prune: bool = True) -> Decoded:
    """Exact pair-state Viterbi, compiled; same path and score as ``hmm.viterbi_reference``.

    See ``viterbi_fast_info`` for the parameters; this drops the info dict.
    """
    return viterbi_fast_info(problem, memory_budget_bytes, checkpoint_every, threads, prune)[0]


_LAUNCHER_WORKERS: ContextVar[int] = ContextVar("launcher_workers", default=1)
"""Processes of the run's launcher that decode at the same time on this machine (set by the
runner, ``launcher_workers``): ``threads=0`` shares the cores among them."""


@contextmanager
def launcher_workers(workers: int):
    """Within: a decode with ``threads=0`` takes its share of the cores as one of ``workers``
    processes that decode at the same time (the runner sets it from the launcher, e.g. hydra's
    joblib ``n_jobs``), so that workers x threads <= cores."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    token = _LAUNCHER_WORKERS.set(workers)
    try:
        yield
    finally:
        _LAUNCHER_WORKERS.reset(token)


def cgroup_cpu_limit(root: str = "/sys/fs/cgroup") -> int | None:
    """A container's CPU quota in whole cores (cgroup v2 ``cpu.max``, or v1
    ``cpu/cpu.cfs_quota_us`` over ``cpu.cfs_period_us``, rounded up), or None where there is none
    or it cannot be read."""
    from pathlib import Path

    try:
        quota, period = Path(root, "cpu.max").read_text().split()[:2]
    except (OSError, ValueError):
        try:
            quota = Path(root, "cpu", "cpu.cfs_quota_us").read_text().strip()
            period = Path(root, "cpu", "cpu.cfs_period_us").read_text().strip()
        except OSError:
            return None
    try:
        q, p = int(quota), int(period)
    except ValueError:  # "max": no quota
        return None
    return max(1, math.ceil(q / p)) if q > 0 and p > 0 else None


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity (a cluster job's allocation, not the
    whole node; the machine's where the platform has none), and no more than a container's CPU
    quota (``cgroup_cpu_limit``; joblib counts its ``n_jobs=-1`` the same way)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:
        n = os.cpu_count() or 1
    limit = cgroup_cpu_limit()
    return max(1, min(n, limit) if limit else n)


def decode_threads(threads: int = 0, workers: int | None = None) -> int:
    """Threads a decode uses: ``threads`` if positive, else the usable cores shared among
    ``workers`` parallel decoding processes (None: the runner's ``launcher_workers``, 1
    outside a run; so that workers x threads <= cores), at least 1 and at most numba's thread
    pool (NUMBA_NUM_THREADS)."""
    workers = _LAUNCHER_WORKERS.get() if workers is None else workers
    if threads < 0 or workers < 1:
        raise ValueError(f"threads must be >= 0 and workers >= 1, got {threads}, {workers}")
    if threads == 0:
        threads = max(1, usable_cores() // workers)
    return int(min(threads, numba.config.NUMBA_NUM_THREADS))


def viterbi_fast_info(problem: HmmProblem, memory_budget_bytes: int = 1024**3,
                      checkpoint_every: int | None = None, threads: int = 1,
                      prune: bool = True) -> tuple[Decoded, dict]:
    """Exact pair-state Viterbi with decoder statistics (transitions, rescan fraction).

    Parameters
    ----------
    memory_budget_bytes:
        Above this estimated backpointer memory the decoder checkpoints (see module docstring).
    checkpoint_every:
        Force checkpointing with this many steps per segment (tests); None decides by budget.
    threads:
        Threads of the step kernel (``decode_threads``: 0 means the usable cores divided by
        the launcher's concurrent workers; 1, the default, is the single-threaded decoder of
        earlier rounds); the path and score do not depend on it (tested for 1 and 2).
    prune:
        False evaluates every allowed transition (the benchmark's unpruned baseline).
    """
    return _viterbi_fast_info(problem, memory_budget_bytes, checkpoint_every, prune, threads)


@contextmanager
def decode_threads_set(threads: int = 1):
    """Within: the step kernel runs on ``decode_threads(threads)`` threads, one tile of middle
    points at a time per thread (numba's chunk size 1: tiles differ in cost)."""
    previous = numba.get_num_threads()
    numba.set_num_threads(decode_threads(threads))
    try:
        with numba.parallel_chunksize(1):
            yield
    finally:
        numba.set_num_threads(previous)


def _viterbi_fast_info(problem, memory_budget_bytes, checkpoint_every, prune, threads):
    lat = DenseLattice(problem, prune=prune, threads=threads)
    t_steps = problem.n_steps
    if checkpoint_every is None and backpointer_bytes(problem) > memory_budget_bytes:
        checkpoint_every = max(2, int(math.sqrt(t_steps)))
    delta = lat.start()
    link: dict[int, tuple[int, int]] = {}
    resets: list[int] = []

    if checkpoint_every is None:
        bps: dict[int, np.ndarray] = {}
        for k in range(1, t_steps - 1):
            delta, bps[k + 1], lk = lat.advance(k, delta)
            if lk is not None:
                link[k + 1] = lk
                resets.append(k + 1)
        i, j, score = lat.best_final(delta)
        path, _ = _walk_back(lat, bps, link, t_steps - 1, i, j, 1)
    else:
        # Forward: keep the scores of every checkpoint_every-th step only, then recompute the
        # backpointers segment by segment while walking back.
        chk: dict[int, np.ndarray] = {1: delta}
        for k in range(1, t_steps - 1):
            delta, _bp, lk = lat.advance(k, delta)
            if lk is not None:
                link[k + 1] = lk
                resets.append(k + 1)
            if (k + 1) % checkpoint_every == 0 and k + 1 < t_steps - 1:
                chk[k + 1] = delta
        i, j, score = lat.best_final(delta)
        path = np.empty(t_steps, dtype=np.int64)
        m_end = t_steps - 1
        top = t_steps  # path[top:] is final
        for s0 in reversed(sorted(chk)):
            # Recompute the backpointers of steps s0+1..m_end, then walk back to step s0.
            bps = {}
            d = chk[s0]
            for k in range(s0, m_end):
                d, bps[k + 1], _lk = lat.advance(k, d)
            # Continue from the pair the walk reached at step s0, not from the pair read off the
            # path: after a lattice death at step s0 + 1 it is the old segment's final pair,
            # whose x[s0] is not the path's (the new segment's). Likewise the walk's first two
            # entries (x[m_end - 1], x[m_end]) are already final from the later segment.
            seg, (i, j) = _walk_back(lat, bps, link, m_end, i, j, s0)
            path[s0 - 1:top] = seg[s0 - 1:top]
            top = s0 - 1
            m_end = s0
    st = lat.stats
    info = {"transitions": int(st[0]), "rescan_fraction": float(st[1] / max(st[2], 1)),
            "evaluated_fraction": float(st[3] / max(st[0], 1)),
            "sub_block_tests": int(st[4]), "checkpoint_every": checkpoint_every,
            # the share of the dense score matrices' entries that are allowed, reachable pairs
            "pair_fill": float(st[2] / max(lat.dense_pairs, 1))}
    return Decoded(path=path, score=score, resets=tuple(resets)), info


def _walk_back(lat: DenseLattice, bps: dict, link: dict, m: int, i: int, j: int,
               stop: int) -> np.ndarray:
    """Backtrack from the pair (i, j) of step m down to the pair of step ``stop``; ``bps[m]``
    are step m's backpointers, ``bp[prev, cur]``.

    Returns the path, filled at stop-1 .. m (grid indices; other entries are undefined), and
    the pair (positions) reached at step ``stop``, the state to continue from.
    """
    path = np.zeros(lat.problem.n_steps, dtype=np.int64)
    path[m], path[m - 1] = lat.idx[m][j], lat.idx[m - 1][i]
    while m > stop:
        if m in link:
            i, j = link[m]
        else:
            i, j = int(bps[m][i, j]), i
        path[m - 2] = lat.idx[m - 2][i]
        m -= 1
    return path, (i, j)
