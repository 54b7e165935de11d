"""Online and approximate members of the pair-state HMM family, on top of ``hmm_fast``.

- ``OnlineViterbi``: fixed-lag Viterbi (at step k it emits step k - lag from a traceback of the
  best current pair), optionally beam-pruned (only the best ``beam_width`` pair states survive
  each step). ``lag >= n_steps`` and no beam is exactly full Viterbi (same compiled step, same
  tie-break, same restart semantics as ``hmm.viterbi_reference``); lag = 0 is the paper's
  Fig. 13 "instantaneous" traceback.
- ``beam_search``: offline beam decoding (traceback at the end).
- ``OnlineSmoother`` / ``smooth``: forward-backward posterior marginals of the elbow point at each
  step, in log space, over the Gibbs distribution exp(score(path)) of the Viterbi objective;
  fixed-lag (emit step k - lag using the observations up to step k) or offline. Each message
  step is one dense matrix product, a BLAS dgemm on one thread (``_lse_forward`` /
  ``_lse_backward``, see the comment above them; affine-row kernels when the exponent range is
  too wide); the plain
  kernels (``reference=True``) are kept as the tests' oracle and agree to rounding. Optionally
  with a heavy-tailed residual, a two-Gaussian scale mixture (``mixture_components``): one
  kernel call per component, combined by a log-sum-exp, exact for the mixture.

Causality: both online classes read the problem's data of step k (its cloud and the
acceleration of step k - 1, which enters the transition into step k) only when ``step(k)`` is
called; tests change every later observation and check that nothing already emitted changes.

Lattice death (no allowed transition into step k): as in ``hmm.py`` a new segment starts at step
k. The smoother treats segments as independent (the future after a death says nothing about the
past, since no allowed path crosses it); step k-1 takes the new segment's marginal, as Viterbi
keeps x[k-1] from the new segment.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from armtrak_bench.hmm.problem import Decoded, HmmProblem, make_problem
from armtrak_bench.hmm.compiled import DenseLattice, Lattice, _trans_exact, _walk_back


# --------------------------------------------------------------------------------------------
# Beam pruning and fixed-lag Viterbi
# --------------------------------------------------------------------------------------------

def prune_to_beam(delta: np.ndarray, width: int) -> np.ndarray:
    """Keep the ``width`` best states of ``delta[cur, prev]`` (ties: lowest (prev, cur) pair
    first), the rest -> -inf: a new matrix, or ``delta`` itself when it has at most ``width``
    reachable states."""
    if width >= delta.size:
        return delta
    out = _beam_select(delta, width)
    return delta if out is None else out


@njit(cache=True)
def _kth_largest(flat, width):
    """(the ``width``-th largest reachable score of ``flat``, counted with multiplicity; the number
    of reachable scores): one pass keeping the ``width`` best in a min-heap. Its root is the
    threshold; once the heap is full a score below the root costs one comparison, so the pass is
    about linear for a beam much narrower than the lattice. Replaces numba's ``np.partition``,
    whose compilation alone took 5.8 of the default suite's cold-start seconds (issue 18 item 5)."""
    heap = np.empty(width)
    h = 0
    n = 0
    for i in range(flat.shape[0]):
        x = flat[i]
        if not x > -np.inf:
            continue
        n += 1
        if h < width:  # sift up
            j = h
            heap[j] = x
            h += 1
            while j > 0:
                parent = (j - 1) >> 1
                if heap[parent] <= heap[j]:
                    break
                heap[parent], heap[j] = heap[j], heap[parent]
                j = parent
        elif x > heap[0]:  # replace the root, sift down
            heap[0] = x
            j = 0
            while True:
                c = 2 * j + 1
                if c >= width:
                    break
                if c + 1 < width and heap[c + 1] < heap[c]:
                    c += 1
                if heap[j] <= heap[c]:
                    break
                heap[j], heap[c] = heap[c], heap[j]
                j = c
    return heap[0], n


@njit(cache=True)
def _beam_select(delta, width):
    """``prune_to_beam`` compiled (None: nothing to drop): a pass finding the threshold, a pass
    writing the states above it and counting those at it, and, only when more states tie at the
    threshold than the beam has room for, a pass over the tied ones in (prev, cur) order. Second
    round (issue 18): the numpy version made seven passes and a boolean copy per step, 30% of a
    4 cm beam search at K = 200."""
    n_cur, n_prev = delta.shape
    flat = delta.ravel()
    thr, n = _kth_largest(flat, width)
    if width >= n:
        return None
    out = np.full((n_cur, n_prev), -np.inf)
    kept = 0
    n_tied = 0
    for i in range(flat.shape[0]):
        if flat[i] > thr:
            out[i // n_prev, i % n_prev] = flat[i]
            kept += 1
        elif flat[i] == thr:
            n_tied += 1
    room = width - kept  # 1 <= room <= n_tied: thr is the width-th largest
    if n_tied == room:
        for i in range(flat.shape[0]):
            if flat[i] == thr:
                out[i // n_prev, i % n_prev] = thr
        return out
    # Of the states tied at the threshold, the lowest (prev, cur) pairs fill the beam.
    for prev in range(n_prev):
        for cur in range(n_cur):
            if delta[cur, prev] == thr:
                out[cur, prev] = thr
                room -= 1
                if room == 0:
                    return out
    return out


def prune_to_beam_reference(delta: np.ndarray, width: int) -> np.ndarray:
    """``prune_to_beam`` in numpy (the tests' oracle)."""
    if width >= delta.size:
        return delta
    n_prev = delta.shape[1]
    delta = delta.ravel()
    # Select among the reachable states only (after a narrow beam most are -inf, and
    # introselect over many equal values is slow).
    finite = delta[delta > -np.inf]
    n = finite.shape[0]
    if width >= n:
        return delta.reshape(-1, n_prev)  # no more reachable states than the beam holds
    thr = np.partition(finite, n - width)[n - width]  # the width-th largest score
    keep = delta > thr
    tied = np.flatnonzero(delta == thr)
    room = width - int(keep.sum())
    if room > 0:
        order = np.lexsort((tied // n_prev, tied % n_prev))
        keep[tied[order[:room]]] = True
    return np.where(keep, delta, -np.inf).reshape(-1, n_prev)


class OnlineViterbi:
    """Fixed-lag (optionally beam-pruned) pair-state Viterbi, one step per call.

    ``step(k)`` must be called for k = 0, 1, ..., n_steps - 1 in order; it returns a list of
    (step, grid index) emitted now. ``flush()`` emits the rest (the traceback of the final best
    pair). Memory: the backpointers of the last ``lag`` steps only.
    """

    def __init__(self, problem: HmmProblem, lag: int, beam_width: int | None = None,
                 threads: int = 1):
        if lag < 0:
            raise ValueError(f"lag must be >= 0, got {lag}")
        if beam_width is not None and beam_width < 1:
            raise ValueError(f"beam_width must be >= 1 or None, got {beam_width}")
        self.problem = problem
        self.lag = int(lag)
        self.beam_width = beam_width
        # threads: of the step kernel (compiled.decode_threads); the path does not depend on it
        self.lat = DenseLattice(problem, threads=threads)
        self.k = -1
        self.delta = None
        self.bps: dict[int, np.ndarray] = {}
        self.link: dict[int, tuple[int, int]] = {}
        self.resets: list[int] = []
        self.emitted = 0  # steps 0 .. emitted-1 are out

    def _prune(self) -> None:
        if self.beam_width is not None:
            self.delta = prune_to_beam(self.delta, self.beam_width)

    def step(self, k: int) -> list[tuple[int, int]]:
        if k != self.k + 1 or k >= self.problem.n_steps:
            raise ValueError(f"step {k} called after step {self.k}")
        self.k = k
        if k == 0:
            if self.lag > 0:
                return []
            # Only step 0's cloud is known: its best prior point (lowest index among ties).
            lp = self.lat.lps[0]
            return self._emit([(0, int(self.lat.idx[0][int(np.argmax(lp))]))])
        if k == 1:
            self.delta = self.lat.start()
        else:
            self.delta, self.bps[k], lk = self.lat.advance(k - 1, self.delta)
            if lk is not None:
                self.link[k] = lk
                self.resets.append(k)
        self._prune()
        target = k - self.lag
        if target < self.emitted:
            return []
        i, j, _ = self.lat.best_final(self.delta)
        if self.lag == 0:
            out = [(k, int(self.lat.idx[k][j]))]
        else:
            stop = max(target, 1)
            path, _ = _walk_back(self.lat, self.bps, self.link, k, i, j, stop)
            out = [(s, int(path[s])) for s in range(self.emitted, target + 1)]
        for m in [m for m in self.bps if m <= target + 1]:
            del self.bps[m]  # never needed again: later tracebacks stop above target
        return self._emit(out)

    def _emit(self, out):
        if out:
            self.emitted = out[-1][0] + 1
        return out

    def flush(self) -> list[tuple[int, int]]:
        t_steps = self.problem.n_steps
        if self.k != t_steps - 1:
            raise ValueError(f"flush after step {self.k}, expected {t_steps - 1}")
        if self.emitted >= t_steps:
            return []
        i, j, self.final_score = self.lat.best_final(self.delta)
        stop = max(self.emitted, 1)
        path, _ = _walk_back(self.lat, self.bps, self.link, t_steps - 1, i, j, stop)
        return self._emit([(s, int(path[s])) for s in range(self.emitted, t_steps)])


def decode_online(problem: HmmProblem, lag: int, beam_width: int | None = None,
                  threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Run an OnlineViterbi over the whole problem: (path (T,), emitted_at_step (T,))."""
    values, when = _drive_online(OnlineViterbi(problem, lag, beam_width, threads), problem.n_steps)
    return np.array(values, dtype=np.int64), when


def _drive_online(decoder, n_steps: int) -> tuple[list, np.ndarray]:
    """Feed steps 0..n_steps-1 to an online decoder (``step``/``flush`` yielding (step, value)),
    then flush: (value per step, the step at which each was emitted)."""
    values: list = [None] * n_steps
    when = np.full(n_steps, -1, dtype=np.int64)
    for k in range(n_steps):
        for s, v in decoder.step(k):
            values[s], when[s] = v, k
    for s, v in decoder.flush():
        values[s], when[s] = v, n_steps - 1
    return values, when


def beam_search(problem: HmmProblem, width: int) -> Decoded:
    """Offline beam decoding: keep the best ``width`` pair states per step, trace back at the end.

    With width >= the number of pair states of every step it is exactly full Viterbi.
    """
    dec = OnlineViterbi(problem, lag=problem.n_steps, beam_width=width)
    for k in range(problem.n_steps):
        dec.step(k)
    out = dec.flush()
    path = np.array([g for _, g in out], dtype=np.int64)
    return Decoded(path=path, score=float(dec.final_score), resets=tuple(dec.resets))


# --------------------------------------------------------------------------------------------
# Forward-backward smoothing
# --------------------------------------------------------------------------------------------

@njit(cache=True)
def _lse_forward_reference(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c, acc, dt2, denom, out):
    """out[(b, c)] = logsumexp_a (alpha[(a, b)] + T(a, b, c)) + lp[c]; returns any finite."""
    for s in range(n_next):
        out[s] = -np.inf
    alive = False
    for j in range(pb.shape[0]):
        m = -np.inf
        for s in range(off[j], off[j + 1]):
            if alpha[s] > m:
                m = alpha[s]
        if m == -np.inf:
            continue
        for e in range(soff[j], soff[j + 1]):
            cl = suc[e]
            tot = 0.0
            for s in range(off[j], off[j + 1]):
                if alpha[s] > -np.inf:
                    tot += math.exp(alpha[s] - m + _trans_exact(pa, prv[s], pb, j, pc, cl, acc, dt2, denom))
            if tot > 0.0:
                val = m + math.log(tot)
            else:  # every term underflowed: shift by the exact maximum instead
                mm = -np.inf
                for s in range(off[j], off[j + 1]):
                    v = alpha[s] + _trans_exact(pa, prv[s], pb, j, pc, cl, acc, dt2, denom)
                    if v > mm:
                        mm = v
                tot = 0.0
                for s in range(off[j], off[j + 1]):
                    v = alpha[s] + _trans_exact(pa, prv[s], pb, j, pc, cl, acc, dt2, denom)
                    tot += math.exp(v - mm)
                val = mm + math.log(tot)
            out[spos[e]] = val + lp_c[suc[e]]
            alive = True
    return alive


@njit(cache=True)
def _lse_backward_reference(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc, dt2, denom, out):
    """out[(a, b)] = logsumexp_c (T(a, b, c) + lp[c] + beta_next[(b, c)])."""
    for s in range(off[-1]):
        out[s] = -np.inf
    for j in range(pb.shape[0]):
        m = -np.inf
        for e in range(soff[j], soff[j + 1]):
            v = lp_c[suc[e]] + beta_next[spos[e]]
            if v > m:
                m = v
        if m == -np.inf:
            continue
        for s in range(off[j], off[j + 1]):
            ia = prv[s]
            tot = 0.0
            mm = -np.inf
            for e in range(soff[j], soff[j + 1]):
                v = lp_c[suc[e]] + beta_next[spos[e]]
                if v > -np.inf:
                    tot += math.exp(v - m + _trans_exact(pa, ia, pb, j, pc, suc[e], acc, dt2, denom))
            if tot > 0.0:
                out[s] = m + math.log(tot)
            else:
                for e in range(soff[j], soff[j + 1]):
                    v = lp_c[suc[e]] + beta_next[spos[e]] + _trans_exact(pa, ia, pb, j, pc, suc[e], acc, dt2, denom)
                    if v > mm:
                        mm = v
                tot = 0.0
                for e in range(soff[j], soff[j + 1]):
                    v = lp_c[suc[e]] + beta_next[spos[e]] + _trans_exact(pa, ia, pb, j, pc, suc[e], acc, dt2, denom)
                    tot += math.exp(v - mm)
                out[s] = mm + math.log(tot) if tot > 0.0 else -np.inf
    return True


# The affine-row kernels (the fallback of the matrix-product kernels below). For a middle point
# b, with q_c = c - 2b - acc dt^2 and K = 1 / (dt^4 denom),
# T(a, b, c) = -K (|a|^2 + 2 a.q_c + |q_c|^2) (hmm_fast's affine decomposition), so
#   forward:  alpha[(a, b)] + T = [alpha - K|a|^2] + (-2K a).q_c  - K|q_c|^2   (affine in q_c)
#   backward: T + lp[c] + beta[(b, c)] = [lp + beta - K|q_c|^2] + (-2K q_c).a  - K|a|^2  (affine in a)
# so each logsumexp is over affine scores s_t(r) = w_t + v_t.r: three fused multiply-adds per
# transition and a branch-free float64 exp that the compiler vectorises (no libm call).
#
# The shift. logsumexp_t s_t = U + log sum_t exp(s_t - U) holds for any U; it is safe in floating
# point when U >= max_t s_t (no overflow) and U <= max_t s_t + SHIFT_GAP (the largest term,
# >= exp(-SHIFT_GAP), is still a normal number, so every term that matters keeps full relative
# precision). For a block of rows r in a box (successors are stored in spatial order), interval
# arithmetic gives, for every r of the box, max_t s_t(r) in [L, U] with
# U = max_t (w_t + v_t.c + |v_t|.h) and L = max_t (w_t + v_t.c - |v_t|.h) (c, h: the box's
# centre and half-widths); if U - L <= SHIFT_GAP the whole block shares the shift U and needs no
# max pass. Otherwise (wide boxes, very peaked posteriors) each row takes its exact max.
# Terms below exp(EXP_CUT - U) are dropped, i.e. below exp(SHIFT_GAP + EXP_CUT) = exp(-108) of the
# row's largest term: a relative change of the sum below n * 1e-47, far below one rounding.
# Everything is float64: the results differ from the reference kernels by rounding only
# (tests/unit/test_smoother.py checks these kernels against brute force on peaked problems).

LOG2E = 1.4426950408889634
LN2_HI = 6.93147180369123816490e-01
"""ln 2 with 32 trailing zero bits (fdlibm): k * LN2_HI is exact for |k| < 2**20."""
LN2_LO = 1.90821492927058770002e-10
EXP_CUT = -708.0
"""_exp_nonpos returns 0 below this (exp(-708) is near the smallest normal float64)."""
SHIFT_GAP = 600.0
"""Largest allowed distance between a block's shared shift and a row's true max (see above)."""
ROW_BLOCK = 64
"""Rows (successors forward, predecessors backward) that share one shift."""


@intrinsic
def _f64_from_bits(typingctx, x):
    """Reinterpret an int64 as a float64 (an LLVM bitcast, which vectorises; ldexp does not)."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


@njit(cache=True, fastmath={"contract"})
def _exp_nonpos(x):
    """exp(x) to a few ulp for EXP_CUT <= x <= 700, 0 below EXP_CUT (also for -inf), branch-free.

    Cody-Waite reduction x = k ln2 + r, |r| <= ln2 / 2, then the degree-13 Taylor polynomial of
    exp(r) (truncation below 5e-18 relative) times 2**k built from its bits.
    """
    xc = max(x, EXP_CUT)
    kf = np.floor(xc * LOG2E + 0.5)
    r = (xc - kf * LN2_HI) - kf * LN2_LO
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    y = p * _f64_from_bits((np.int64(kf) + 1023) << 52)
    return y if x >= EXP_CUT else 0.0


@intrinsic
def _bits_from_f64(typingctx, x):
    """Reinterpret a float64 as an int64 (an LLVM bitcast, which vectorises; frexp does not)."""
    if not isinstance(x, types.Float):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


SQRT2 = 1.4142135623730951


@njit(cache=True, fastmath={"contract"}, error_model="numpy")  # no ZeroDivisionError branch
def _log_pos(x):
    """log(x) to a few ulp for a positive normal float64 x, branch-free (so that a loop over it
    vectorises; libm's log does not). Undefined for 0, subnormals, inf and nan.

    x = 2**e m with m in (sqrt(1/2), sqrt(2)] (m - 1 is then exact), log m = 2 atanh(s) with
    s = (m - 1) / (m + 1), |s| <= 0.1716, by its series in s^2 to s^21 (truncation below 1e-18
    relative), and e ln 2 in two parts as in ``_exp_nonpos``.
    """
    bits = _bits_from_f64(x)
    m = _f64_from_bits((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # in [1, 2)
    # The biased exponent as a float64 by the bits of 2**52 + e (AVX2 has no vector int64 ->
    # float64 conversion, so float(e) would keep the loop scalar).
    ef = _f64_from_bits((bits >> 52) | 0x4330000000000000) - 4503599627370496.0
    big = m > SQRT2
    m = m * (0.5 if big else 1.0)
    kf = ef - (1023.0 - (1.0 if big else 0.0))
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    p = 1.0 / 21.0
    p = p * z + 1.0 / 19.0
    p = p * z + 1.0 / 17.0
    p = p * z + 1.0 / 15.0
    p = p * z + 1.0 / 13.0
    p = p * z + 1.0 / 11.0
    p = p * z + 1.0 / 9.0
    p = p * z + 1.0 / 7.0
    p = p * z + 1.0 / 5.0
    p = p * z + 1.0 / 3.0
    return kf * LN2_HI + ((2.0 * s + 2.0 * s * (z * p)) + kf * LN2_LO)


@njit(cache=True, fastmath={"reassoc"})
def _row_sum(buf, n):
    # Reassociation (vectorised partial sums) changes the rounding of a sum of positive terms only.
    tot = 0.0
    for t in range(n):
        tot += buf[t]
    return tot


@njit(cache=True, fastmath={"contract"})
def _exp_row(n, w, vx, vy, vz, rx, ry, rz, buf):
    """buf[t] = exp(w[t] + v[t].r) for t < n; returns their sum."""
    for t in range(n):
        buf[t] = _exp_nonpos(w[t] + vx[t] * rx + vy[t] * ry + vz[t] * rz)
    return _row_sum(buf, n)


@njit(cache=True)
def _lse_block(nt, w, vx, vy, vz, nr, rx, ry, rz, ws, buf, out):
    """out[u] = log sum_{t < nt} exp(w[t] + v[t].r[u]) for u < nr (nt >= 1, every w finite)."""
    lx, ly, lz = np.inf, np.inf, np.inf
    hx, hy, hz = -np.inf, -np.inf, -np.inf
    for u in range(nr):
        lx, hx = min(lx, rx[u]), max(hx, rx[u])
        ly, hy = min(ly, ry[u]), max(hy, ry[u])
        lz, hz = min(lz, rz[u]), max(hz, rz[u])
    cx, cy, cz = 0.5 * (lx + hx), 0.5 * (ly + hy), 0.5 * (lz + hz)
    dx, dy, dz = 0.5 * (hx - lx), 0.5 * (hy - ly), 0.5 * (hz - lz)
    up = -np.inf
    lo = -np.inf
    for t in range(nt):
        cen = w[t] + vx[t] * cx + vy[t] * cy + vz[t] * cz
        sl = abs(vx[t]) * dx + abs(vy[t]) * dy + abs(vz[t]) * dz
        up = max(up, cen + sl)
        lo = max(lo, cen - sl)
    # The margin covers the rounding of cen and sl (relative 1e-12 of their size is generous).
    if up - lo <= SHIFT_GAP - 1e-12 * (abs(up) + abs(lo)) - 1.0:
        for t in range(nt):
            ws[t] = w[t] - up
        for u in range(nr):
            out[u] = up + math.log(_exp_row(nt, ws, vx, vy, vz, rx[u], ry[u], rz[u], buf))
    else:
        for u in range(nr):
            mx = -np.inf
            for t in range(nt):
                mx = max(mx, w[t] + vx[t] * rx[u] + vy[t] * ry[u] + vz[t] * rz[u])
            for t in range(nt):
                ws[t] = w[t] - mx
            out[u] = mx + math.log(_exp_row(nt, ws, vx, vy, vz, rx[u], ry[u], rz[u], buf))


@njit(cache=True)
def _row_scratch(offsets):
    """Scratch of the affine-row kernels: six arrays as long as the longest CSR row of
    ``offsets`` (the terms being summed), four of ROW_BLOCK (the rows being evaluated)."""
    n = 1
    for j in range(offsets.shape[0] - 1):
        n = max(n, offsets[j + 1] - offsets[j])
    return (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
            np.empty(ROW_BLOCK), np.empty(ROW_BLOCK), np.empty(ROW_BLOCK), np.empty(ROW_BLOCK))


@njit(cache=True)
def _lse_forward_rows(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c, acc, dt2, denom, out):
    """Same as ``_lse_forward_reference``, by affine rows (see above)."""
    kk = 1.0 / (dt2 * dt2 * denom)
    w, vx, vy, vz, ws, buf, rx, ry, rz, res = _row_scratch(off)
    ax, ay, az = acc[0] * dt2, acc[1] * dt2, acc[2] * dt2
    for s in range(n_next):
        out[s] = -np.inf
    alive = False
    for j in range(pb.shape[0]):
        m = -np.inf
        for s in range(off[j], off[j + 1]):
            m = max(m, alpha[s])
        if m == -np.inf or soff[j + 1] == soff[j]:
            continue
        na = 0
        for s in range(off[j], off[j + 1]):
            if alpha[s] > -np.inf:  # unreachable predecessors add nothing
                i = prv[s]
                px, py, pz = pa[i, 0], pa[i, 1], pa[i, 2]
                w[na] = (alpha[s] - m) - kk * (px * px + py * py + pz * pz)
                vx[na] = -2.0 * kk * px
                vy[na] = -2.0 * kk * py
                vz[na] = -2.0 * kk * pz
                na += 1
        bx, by, bz = 2.0 * pb[j, 0], 2.0 * pb[j, 1], 2.0 * pb[j, 2]
        for e0 in range(soff[j], soff[j + 1], ROW_BLOCK):
            nr = min(ROW_BLOCK, soff[j + 1] - e0)
            for u in range(nr):
                cl = suc[e0 + u]
                rx[u] = (pc[cl, 0] - bx) - ax
                ry[u] = (pc[cl, 1] - by) - ay
                rz[u] = (pc[cl, 2] - bz) - az
            _lse_block(np.int64(na), w, vx, vy, vz, nr, rx, ry, rz, ws, buf, res)  # one signature
            for u in range(nr):
                q2 = rx[u] * rx[u] + ry[u] * ry[u] + rz[u] * rz[u]
                out[spos[e0 + u]] = (m + res[u] - kk * q2) + lp_c[suc[e0 + u]]
        alive = True
    return alive


@njit(cache=True)
def _lse_backward_rows(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc, dt2, denom, out):
    """Same as ``_lse_backward_reference``, by affine rows (see above)."""
    kk = 1.0 / (dt2 * dt2 * denom)
    w, vx, vy, vz, ws, buf, rx, ry, rz, res = _row_scratch(soff)
    ax, ay, az = acc[0] * dt2, acc[1] * dt2, acc[2] * dt2
    for s in range(off[-1]):
        out[s] = -np.inf
    for j in range(pb.shape[0]):
        m = -np.inf
        for e in range(soff[j], soff[j + 1]):
            m = max(m, lp_c[suc[e]] + beta_next[spos[e]])
        if m == -np.inf:
            continue
        bx, by, bz = 2.0 * pb[j, 0], 2.0 * pb[j, 1], 2.0 * pb[j, 2]
        nc = 0
        for e in range(soff[j], soff[j + 1]):
            cl = suc[e]
            v = lp_c[cl] + beta_next[spos[e]]
            if v > -np.inf:  # successors with no future add nothing
                qx = (pc[cl, 0] - bx) - ax
                qy = (pc[cl, 1] - by) - ay
                qz = (pc[cl, 2] - bz) - az
                w[nc] = (v - m) - kk * (qx * qx + qy * qy + qz * qz)
                vx[nc] = -2.0 * kk * qx
                vy[nc] = -2.0 * kk * qy
                vz[nc] = -2.0 * kk * qz
                nc += 1
        for s0 in range(off[j], off[j + 1], ROW_BLOCK):
            nr = min(ROW_BLOCK, off[j + 1] - s0)
            for u in range(nr):
                i = prv[s0 + u]
                rx[u], ry[u], rz[u] = pa[i, 0], pa[i, 1], pa[i, 2]
            _lse_block(np.int64(nc), w, vx, vy, vz, nr, rx, ry, rz, ws, buf, res)  # one signature
            for u in range(nr):
                a2 = rx[u] * rx[u] + ry[u] * ry[u] + rz[u] * rz[u]
                out[s0 + u] = m + res[u] - kk * a2
    return True


# The matrix-product kernels (the default, whenever their exponent range allows; see
# ``_gemm_range``). Measured on sim_quick (4 cm grid): about 20x the reference kernels offline,
# 35x at lag 5, marginals equal to 2e-14.
# Centre both outer clouds (a0, c0: the centroids of the clouds of steps k-1 and k+1 around the
# middle step). With p_b = 2b + acc dt^2,
#   T(a, b, c) = -K|a - p_b + c|^2
#              = -2K (a - a0).(c - c0)                                  [G(a, c): b-free]
#                + (-K|a|^2 + 2K a.p_b - 2K a.c0)                       [a, b only]
#                + (-K|c - p_b|^2 - 2K a0.c + 2K a0.c0)                 [b, c only]
# so  sum_a exp(alpha[(a, b)] + T) = exp([b, c]) * sum_a U[b, a] G[a, c]  with
# U[b, a] = exp(alpha[(a, b)] + [a, b] - S_b), S_b the row max: a matrix product of
# nonnegative terms (no cancellation), one exp per pair state and per (a, c) instead of one per
# transition. The backward message is the same product the other way round, Y[b, c] G^T.
# Range: with B = 2K max|a - a0| max|c - c0| every G lies in [exp(-B), exp(B)]; the largest U of a
# row is 1, so every sum lies in [exp(-B), n exp(B)], and a U that underflows (below exp(-708))
# contributes less than exp(2B - 708) of the row's largest term. With B <= GEMM_MAX_EXPONENT = 300
# that is below exp(-108): the results differ from the reference by rounding only. Larger B
# (a peaked posterior, small sigma_accel, over wide clouds) falls back to the affine-row kernels.
# U is stored dense, (n_b, n_a), zero where (a, b) is not allowed or not reachable (79% of the
# pairs of consecutive clouds are allowed on the benchmark traces, so the dense product does
# about 1.3x the multiply-adds of the sparse one), and the product is one BLAS dgemm on one
# thread (``_one_blas_thread``: no pool fighting the Viterbi's threads or parallel workers,
# and CPU time comparable with the single-threaded Viterbi). Second round (issue 18): the
# sparse product (each row of U times the rows of G it selects, a compiled axpy loop) streamed
# all of G from memory for every middle point (a 2 cm step's G is 8 MB: about 1e9
# multiply-adds per second); the cache-blocked dgemm does 10-20 times that on this machine.
# Every term is still nonnegative, so the summation order changes only the rounding.

GEMM_MAX_EXPONENT = 300.0
"""Largest exponent range B of the GEMM kernels' G matrix (see above)."""


@njit(cache=True)
def _gemm_range(pa, pc, kk):
    """(a0, c0, B): the centroids of pa and pc and the exponent range of G."""
    a0 = np.zeros(3)
    c0 = np.zeros(3)
    for i in range(pa.shape[0]):
        for d in range(3):
            a0[d] += pa[i, d] / pa.shape[0]
    for i in range(pc.shape[0]):
        for d in range(3):
            c0[d] += pc[i, d] / pc.shape[0]
    ra = 0.0
    rc = 0.0
    for i in range(pa.shape[0]):
        ra = max(ra, math.sqrt((pa[i, 0] - a0[0])**2 + (pa[i, 1] - a0[1])**2 + (pa[i, 2] - a0[2])**2))
    for i in range(pc.shape[0]):
        rc = max(rc, math.sqrt((pc[i, 0] - c0[0])**2 + (pc[i, 1] - c0[1])**2 + (pc[i, 2] - c0[2])**2))
    return a0, c0, 2.0 * kk * ra * rc


@njit(cache=True, fastmath={"contract"})
def _gemm_g(pa, pc, a0, c0, kk):
    """G[a, c] = exp(-2K (a - a0).(c - c0)), C-contiguous (n_a, n_c); arguments within +-B."""
    na, nc = pa.shape[0], pc.shape[0]
    cx, cy, cz = np.empty(nc), np.empty(nc), np.empty(nc)
    for l in range(nc):
        cx[l], cy[l], cz[l] = pc[l, 0] - c0[0], pc[l, 1] - c0[1], pc[l, 2] - c0[2]
    g = np.empty((na, nc))
    for i in range(na):
        ax = -2.0 * kk * (pa[i, 0] - a0[0])
        ay = -2.0 * kk * (pa[i, 1] - a0[1])
        az = -2.0 * kk * (pa[i, 2] - a0[2])
        for l in range(nc):
            g[i, l] = _exp_nonpos(ax * cx[l] + ay * cy[l] + az * cz[l])
    return g


_BLAS_CONTROLLER = None


@contextmanager
def _one_blas_thread():
    """Within: numpy's BLAS runs on one thread (threadpoolctl's controller is made once: it
    finds the BLAS libraries loaded so far, numpy's among them)."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _BLAS_CONTROLLER = ThreadpoolController()
    with _BLAS_CONTROLLER.limit(limits=1, user_api="blas"):
        yield


@njit(cache=True)
def _soa(p):
    """The columns of an (n, 3) point array as three contiguous arrays."""
    n = p.shape[0]
    x, y, z = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        x[i], y[i], z[i] = p[i, 0], p[i, 1], p[i, 2]
    return x, y, z


@njit(cache=True, fastmath={"contract"})
def _ab_row(ax, ay, az, px, py, pz, c0, kk, row):
    """row[a] = K(-|a|^2 + 2 a.p_b - 2 a.c0) for every a (the [a, b] part of T)."""
    for i in range(ax.shape[0]):
        row[i] = kk * ((2.0 * (ax[i] * px + ay[i] * py + az[i] * pz)
                        - (ax[i] * ax[i] + ay[i] * ay[i] + az[i] * az[i]))
                       - 2.0 * (ax[i] * c0[0] + ay[i] * c0[1] + az[i] * c0[2]))


@njit(cache=True, fastmath={"contract"})
def _bc_row(cx, cy, cz, px, py, pz, a0, a0c0, kk, row):
    """row[c] = -K(|c - p_b|^2 + 2 a0.c - 2 a0.c0) for every c (the [b, c] part of T)."""
    for l in range(cx.shape[0]):
        qx, qy, qz = cx[l] - px, cy[l] - py, cz[l] - pz
        row[l] = -kk * ((qx * qx + qy * qy + qz * qz)
                        + 2.0 * ((a0[0] * cx[l] + a0[1] * cy[l] + a0[2] * cz[l]) - a0c0))


@njit(cache=True)
def _exp_shifted_row(row, m):
    """row <- exp(row - m) (-inf entries -> 0), or 0 everywhere when m is -inf."""
    if m == -np.inf:
        row[:] = 0.0
    else:
        for i in range(row.shape[0]):
            row[i] = _exp_nonpos(row[i] - m)


@njit(cache=True)
def _log_row(row):
    for i in range(row.shape[0]):
        row[i] = _log_pos(row[i])


@njit(cache=True)
def _forward_weights(pa, pb, off, prv, alpha, acc, dt2, kk, c0):
    """(U, S): U[b, a] = exp(alpha[(a, b)] + K(-|a|^2 + 2 a.p_b - 2 a.c0) - S_b) dense (n_b, n_a),
    0 where (a, b) is not a reachable pair; S_b the row's max (-inf: nothing reachable)."""
    na, nb = pa.shape[0], pb.shape[0]
    ax, ay, az = _soa(pa)
    ab = np.empty(na)
    u = np.full((nb, na), -np.inf)
    srow = np.full(nb, -np.inf)
    for j in range(nb):
        _ab_row(ax, ay, az, 2.0 * pb[j, 0] + acc[0] * dt2, 2.0 * pb[j, 1] + acc[1] * dt2,
                2.0 * pb[j, 2] + acc[2] * dt2, c0, kk, ab)
        m = -np.inf
        for s in range(off[j], off[j + 1]):
            i = prv[s]
            v = alpha[s] + ab[i]
            u[j, i] = v
            m = max(m, v)
        srow[j] = m
        _exp_shifted_row(u[j], m)
    return u, srow


@njit(cache=True)
def _forward_finish(pb, pc, soff, suc, spos, n_next, lp_c, acc, dt2, kk, a0, c0, srow, mm, out):
    """out[(b, c)] = S_b + log M[b, c] - K(|c - p_b|^2 + 2 a0.c - 2 a0.c0) + lp[c]; returns
    whether any is finite. Overwrites M's live rows with their logs."""
    cx, cy, cz = _soa(pc)
    a0c0 = a0[0] * c0[0] + a0[1] * c0[1] + a0[2] * c0[2]
    bc = np.empty(pc.shape[0])
    for s in range(n_next):
        out[s] = -np.inf
    alive = False
    for j in range(pb.shape[0]):
        if srow[j] == -np.inf or soff[j + 1] == soff[j]:
            continue
        _bc_row(cx, cy, cz, 2.0 * pb[j, 0] + acc[0] * dt2, 2.0 * pb[j, 1] + acc[1] * dt2,
                2.0 * pb[j, 2] + acc[2] * dt2, a0, a0c0, kk, bc)
        row = mm[j]
        _log_row(row)  # every entry is >= exp(-B) > 0 (see above)
        for e in range(soff[j], soff[j + 1]):
            l = suc[e]
            out[spos[e]] = ((srow[j] + row[l]) + bc[l]) + lp_c[l]
        alive = True
    return alive


@njit(cache=True)
def _backward_weights(pb, pc, soff, suc, spos, lp_c, beta_next, acc, dt2, kk, a0, c0):
    """(Y, R): Y[b, c] = exp(lp[c] + beta_next[(b, c)] - K(|c - p_b|^2 + 2 a0.c - 2 a0.c0) - R_b)
    dense (n_b, n_c), 0 where (b, c) is not allowed or has no future; R_b the row's max."""
    nb, nc = pb.shape[0], pc.shape[0]
    cx, cy, cz = _soa(pc)
    a0c0 = a0[0] * c0[0] + a0[1] * c0[1] + a0[2] * c0[2]
    bc = np.empty(nc)
    y = np.full((nb, nc), -np.inf)
    rrow = np.full(nb, -np.inf)
    for j in range(nb):
        _bc_row(cx, cy, cz, 2.0 * pb[j, 0] + acc[0] * dt2, 2.0 * pb[j, 1] + acc[1] * dt2,
                2.0 * pb[j, 2] + acc[2] * dt2, a0, a0c0, kk, bc)
        m = -np.inf
        for e in range(soff[j], soff[j + 1]):
            l = suc[e]
            v = (lp_c[l] + beta_next[spos[e]]) + bc[l]
            y[j, l] = v
            m = max(m, v)
        rrow[j] = m
        _exp_shifted_row(y[j], m)
    return y, rrow


@njit(cache=True)
def _backward_finish(pa, pb, off, prv, acc, dt2, kk, c0, rrow, nn, out):
    """out[(a, b)] = R_b + log N[b, a] + K(-|a|^2 + 2 a.p_b - 2 a.c0). Overwrites N's live
    rows with their logs."""
    ax, ay, az = _soa(pa)
    ab = np.empty(pa.shape[0])
    for s in range(off[-1]):
        out[s] = -np.inf
    for j in range(pb.shape[0]):
        if rrow[j] == -np.inf:
            continue
        _ab_row(ax, ay, az, 2.0 * pb[j, 0] + acc[0] * dt2, 2.0 * pb[j, 1] + acc[1] * dt2,
                2.0 * pb[j, 2] + acc[2] * dt2, c0, kk, ab)
        row = nn[j]
        _log_row(row)
        for s in range(off[j], off[j + 1]):
            i = prv[s]
            out[s] = (rrow[j] + row[i]) + ab[i]
    return True


def _lse_forward(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c, acc, dt2, denom, out):
    """Same as ``_lse_forward_reference``: by one matrix product (see above), or by rows
    (``_lse_forward_rows``) where the exponent range is too wide. This is Python, so the row
    kernels compile only when a step needs them (compiled into an njit caller, they were a
    third of the smoother's cold start)."""
    kk = 1.0 / (dt2 * dt2 * denom)
    a0, c0, big = _gemm_range(pa, pc, kk)
    if big > GEMM_MAX_EXPONENT:
        return _lse_forward_rows(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c,
                                 acc, dt2, denom, out)
    u, srow = _forward_weights(pa, pb, off, prv, alpha, acc, dt2, kk, c0)
    g = _gemm_g(pa, pc, a0, c0, kk)
    with _one_blas_thread():
        mm = u @ g
    return _forward_finish(pb, pc, soff, suc, spos, n_next, lp_c, acc, dt2, kk, a0, c0, srow,
                           mm, out)


def _lse_backward(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc, dt2, denom, out):
    """Same as ``_lse_backward_reference``: by one matrix product (see above), or by rows
    (``_lse_backward_rows``) where the exponent range is too wide (as ``_lse_forward``)."""
    kk = 1.0 / (dt2 * dt2 * denom)
    a0, c0, big = _gemm_range(pa, pc, kk)
    if big > GEMM_MAX_EXPONENT:
        return _lse_backward_rows(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next,
                                  acc, dt2, denom, out)
    y, rrow = _backward_weights(pb, pc, soff, suc, spos, lp_c, beta_next, acc, dt2, kk, a0, c0)
    g = _gemm_g(pa, pc, a0, c0, kk)
    with _one_blas_thread():
        nn = y @ g.T
    return _backward_finish(pa, pb, off, prv, acc, dt2, kk, c0, rrow, nn, out)


# The Gaussian scale mixture of the acceleration residual (the smoother's accel_outlier_weight
# and accel_outlier_scale; derivation in docs/tuning.md, "A heavy-tailed acceleration residual").
# p(r) = sum_m pi_m N(r; 0, s_m^2 I), r in R^3, with the common factor (2 pi s_0^2)^(-3/2) of
# every transition dropped (each path of a segment has the same number of transitions, so it
# cancels in the posterior), leaves the transition log-weight
#   T_mix(a, b, c) = log sum_m exp(lw_m - |r|^2 / (2 s_m^2)),   lw_m = log pi_m - 3 log(s_m / s_0),
# where the -3 log(s_m / s_0) is what is left of the components' own normalising constants (for
# one Gaussian it cancels, which is why the Gaussian kernels drop it). The messages are linear in
# the transition weight exp(T_mix) = sum_m exp(lw_m) exp(T_m), so
#   alpha'[(b, c)] = log sum_m exp(lw_m + logsumexp_a (alpha[(a, b)] + T_m(a, b, c))) + lp[c]
# (the same for the backward message): one call of the Gaussian kernel per component, with its
# own denominator 2 s_m^2, combined by a log-sum-exp. Exact for the mixture, not an approximation.

def mixture_components(sigma_accel: float, outlier_weight: float, outlier_scale: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(denoms, log_weights) of the two-component mixture (1 - w) N(0, s^2 I) + w N(0, (k s)^2 I):
    denoms 2 s_m^2, log weights log pi_m - 3 log(s_m / s) (see above). Needs 0 < w < 1."""
    if not 0.0 < outlier_weight < 1.0:
        raise ValueError(f"outlier_weight must be in (0, 1), got {outlier_weight}")
    if not outlier_scale > 0.0:
        raise ValueError(f"outlier_scale must be > 0, got {outlier_scale}")
    denoms = np.array([2.0 * sigma_accel**2, 2.0 * (outlier_scale * sigma_accel)**2])
    log_weights = np.array([math.log1p(-outlier_weight),
                            math.log(outlier_weight) - 3.0 * math.log(outlier_scale)])
    return denoms, log_weights


@njit(cache=True)
def _logsumexp(v):
    """log sum_i exp(v[i]), shifted by the exact maximum; -inf when every v[i] is -inf."""
    mx = -np.inf
    for i in range(v.shape[0]):
        mx = max(mx, v[i])
    if mx == -np.inf:
        return mx
    tot = 0.0
    for i in range(v.shape[0]):
        tot += math.exp(v[i] - mx)
    return mx + math.log(tot)


@njit(cache=True)
def _trans_mixture(pa, i, pb, j, pc, l, acc, dt2, denoms, log_weights):
    """T_mix(pa[i], pb[j], pc[l]) written directly: log sum_m exp(lw_m + T_m), T_m the Gaussian
    transition log-weight with denominator denoms[m] (``_trans_exact``), each computed once."""
    v = np.empty(denoms.shape[0])
    for m in range(denoms.shape[0]):
        v[m] = log_weights[m] + _trans_exact(pa, i, pb, j, pc, l, acc, dt2, denoms[m])
    return _logsumexp(v)


@njit(cache=True)
def _lse_forward_mixture_reference(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c,
                                   acc, dt2, denoms, log_weights, out):
    """out[(b, c)] = logsumexp_a (alpha[(a, b)] + T_mix(a, b, c)) + lp[c], one exact transition
    per term (computed once, then summed shifted by the terms' exact maximum); returns any finite."""
    for s in range(n_next):
        out[s] = -np.inf
    alive = False
    for j in range(pb.shape[0]):
        terms = np.empty(off[j + 1] - off[j])
        for e in range(soff[j], soff[j + 1]):
            cl = suc[e]
            for s in range(off[j], off[j + 1]):
                terms[s - off[j]] = (alpha[s] + _trans_mixture(pa, prv[s], pb, j, pc, cl, acc, dt2,
                                                               denoms, log_weights)
                                     if alpha[s] > -np.inf else -np.inf)
            total = _logsumexp(terms)
            if total == -np.inf:
                continue
            out[spos[e]] = total + lp_c[cl]
            alive = True
    return alive


@njit(cache=True)
def _lse_backward_mixture_reference(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc,
                                    dt2, denoms, log_weights, out):
    """out[(a, b)] = logsumexp_c (T_mix(a, b, c) + lp[c] + beta_next[(b, c)]), as the forward."""
    for s in range(off[-1]):
        out[s] = -np.inf
    for j in range(pb.shape[0]):
        terms = np.empty(soff[j + 1] - soff[j])
        for s in range(off[j], off[j + 1]):
            ia = prv[s]
            for e in range(soff[j], soff[j + 1]):
                v = lp_c[suc[e]] + beta_next[spos[e]]
                terms[e - soff[j]] = (v + _trans_mixture(pa, ia, pb, j, pc, suc[e], acc, dt2, denoms,
                                                         log_weights)
                                      if v > -np.inf else -np.inf)
            out[s] = _logsumexp(terms)
    return True


def _lse_forward_mixture(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c, acc, dt2,
                         denoms, log_weights, out):
    """Same as ``_lse_forward_mixture_reference``: one ``_lse_forward`` per component (each its
    own matrix product, or rows where its exponent range is too wide), combined by a log-sum-exp
    (the messages are linear in the transition weight; see above)."""
    return _combine_components(_lse_forward, (pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next,
                                              lp_c, acc, dt2), denoms, log_weights, out)


def _lse_backward_mixture(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc, dt2,
                          denoms, log_weights, out):
    """Same as ``_lse_backward_mixture_reference``: one ``_lse_backward`` per component,
    combined by a log-sum-exp (as ``_lse_forward_mixture``)."""
    _combine_components(_lse_backward, (pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc,
                                        dt2), denoms, log_weights, out)
    return True


def _combine_components(kernel, args, denoms, log_weights, out):
    """out = log sum_m exp(log_weights[m] + kernel(*args, denoms[m])): one Gaussian kernel call per
    component, written into ``out`` for the first and combined by log-sum-exp; returns the or of
    the calls' results (reachability is the same for every component)."""
    part = np.empty(out.shape[0])
    alive = False
    for m in range(denoms.shape[0]):
        dest = out if m == 0 else part
        alive = kernel(*args, float(denoms[m]), dest) or alive
        if m == 0:
            out += log_weights[0]
        else:
            np.logaddexp(out, part + log_weights[m], out=out)
    return alive


@njit(cache=True)
def _marginal(key, g, n):
    """The normalised distribution over n points of sum_{s: key[s] = i} exp(g[s])."""
    m = -np.inf
    for s in range(g.shape[0]):
        m = max(m, g[s])
    e = np.empty(g.shape[0])
    for s in range(g.shape[0]):  # contiguous and branch-free: vectorised
        e[s] = _exp_nonpos(g[s] - m)
    w = np.zeros(n)
    for s in range(g.shape[0]):
        w[key[s]] += e[s]
    return w / w.sum()


def _normalised(logw: np.ndarray) -> np.ndarray:
    m = np.max(logw)
    w = np.exp(logw - m)
    return w / w.sum()


class OnlineSmoother:
    """Fixed-lag forward-backward smoother: at step k, the posterior of the elbow at step k - lag
    given the observations up to step k. ``lag >= n_steps`` is the offline smoother.

    ``step`` / ``flush`` return lists of (step, marginal) with marginal an (n_k,) probability
    vector over the sorted cloud of that step (``self.lat.idx[step]``).

    ``reference=True`` uses the straightforward kernels (one libm exp and one exact transition
    per term), kept as the tests' oracle for the fast affine-row kernels; the two agree to
    rounding.

    ``outlier_weight`` w > 0: the acceleration residual is the Gaussian scale mixture
    (1 - w) N(0, sigma^2 I) + w N(0, (outlier_scale sigma)^2 I) (``mixture_components``; one
    kernel call per component). w = 0 is the Gaussian: the same kernels and calls as without the
    mixture (bit for bit), ``outlier_scale`` unused.
    """

    def __init__(self, problem: HmmProblem, lag: int, reference: bool = False,
                 outlier_weight: float = 0.0, outlier_scale: float = 4.0):
        if lag < 0:
            raise ValueError(f"lag must be >= 0, got {lag}")
        self.problem = problem
        self.lag = int(lag)
        self.reference = bool(reference)
        self.lat = Lattice(problem)
        if outlier_weight == 0.0:
            self._fwd = _lse_forward_reference if reference else _lse_forward
            self._bwd = _lse_backward_reference if reference else _lse_backward
            self._trans = (self.lat.denom,)  # the kernels' transition arguments
        else:
            self._fwd = _lse_forward_mixture_reference if reference else _lse_forward_mixture
            self._bwd = _lse_backward_mixture_reference if reference else _lse_backward_mixture
            self._trans = mixture_components(problem.sigma_accel, outlier_weight, outlier_scale)
        self.k = -1
        self.layers: dict = {}
        self.alpha: dict[int, np.ndarray] = {}
        self.starts: set[int] = {1}  # layers that start a segment
        self.emitted = 0

    def _forward(self, k: int) -> None:
        lat = self.lat
        if k == 1:
            lay, a = lat.start()
        else:
            prev = self.layers[k - 1]
            lay = lat.layer(k)
            a = np.empty(lay.n_states)
            alive = self._fwd(lat.pts[k - 2], lat.pts[k - 1], lat.pts[k], prev.off, prev.prv,
                                 self.alpha[k - 1], lay.soff, lay.suc, lay.spos, lay.n_states,
                                 lat.lps[k], lat.accel[k - 1],
                                 lat.dt2, *self._trans, a)
            if not (alive and np.any(a > -np.inf)):
                if lay.n_states == 0:
                    raise ValueError(f"no allowed pair at steps {k - 1}-{k}")
                a = lat.fresh(lay)
                self.starts.add(k)
        self.layers[k], self.alpha[k] = lay, a

    def _betas(self, lo: int, top: int) -> dict[int, np.ndarray]:
        """Log backward messages of layers max(lo, 1)..top given the data up to step ``top``
        (log beta = 0 at layer top and at the last layer of every segment)."""
        lat = self.lat
        beta = {top: np.zeros(self.layers[top].n_states)}
        for m in range(top - 1, max(lo, 1) - 1, -1):
            lay, nxt = self.layers[m], self.layers[m + 1]
            if m + 1 in self.starts:
                beta[m] = np.zeros(lay.n_states)  # a new segment starts after m: independent
                continue
            b = np.empty(lay.n_states)
            self._bwd(lat.pts[m - 1], lat.pts[m], lat.pts[m + 1], lay.off, lay.prv,
                          nxt.soff, nxt.suc, nxt.spos, lat.lps[m + 1], beta[m + 1],
                          lat.accel[m], lat.dt2, *self._trans, b)
            beta[m] = b
        return beta

    def _marginals(self, lo: int, hi: int, top: int) -> dict[int, np.ndarray]:
        """Marginals of steps lo..hi-1 given the data up to step ``top`` (the backward sweep
        starts at layer top with log beta = 0)."""
        lat = self.lat
        beta = self._betas(lo, top)
        out = {}
        for s in range(lo, hi):
            # Step s is the current point of layer s, except step 0 and a step just before a
            # segment start, which take the previous point of the next layer.
            use_prev = s == 0 or (s + 1 in self.starts and s + 1 <= top)
            m = s + 1 if use_prev else s
            lay = self.layers[m]
            g = self.alpha[m] + beta[m]
            key = lay.prv if use_prev else lay.cur_of_states()
            out[s] = _marginal(key, g, len(lat.idx[s]))
        return out

    def step(self, k: int) -> list[tuple[int, np.ndarray]]:
        if k != self.k + 1 or k >= self.problem.n_steps:
            raise ValueError(f"step {k} called after step {self.k}")
        self.k = k
        if k == 0:
            if self.lag > 0:
                return []
            self.emitted = 1
            return [(0, _normalised(self.lat.lps[0]))]
        self._forward(k)
        target = k - self.lag
        if target < self.emitted:
            return []
        marg = self._marginals(self.emitted, target + 1, k)
        self.emitted = target + 1
        for m in [m for m in self.layers if m < target - 1]:
            del self.layers[m], self.alpha[m]
        return sorted(marg.items())

    def flush(self) -> list[tuple[int, np.ndarray]]:
        t_steps = self.problem.n_steps
        if self.k != t_steps - 1:
            raise ValueError(f"flush after step {self.k}, expected {t_steps - 1}")
        if self.emitted >= t_steps:
            return []
        marg = self._marginals(self.emitted, t_steps, t_steps - 1)
        self.emitted = t_steps
        return sorted(marg.items())


def smooth(problem: HmmProblem, reference: bool = False, outlier_weight: float = 0.0,
           outlier_scale: float = 4.0) -> list[np.ndarray]:
    """Offline posterior marginals of the elbow point at every step (over ``step_indices(k)``);
    ``outlier_weight`` / ``outlier_scale``: the mixture residual of ``OnlineSmoother``."""
    sm = OnlineSmoother(problem, lag=problem.n_steps, reference=reference,
                        outlier_weight=outlier_weight, outlier_scale=outlier_scale)
    for k in range(problem.n_steps):
        sm.step(k)
    return [m for _, m in sm.flush()]


def outlier_responsibilities(problem: HmmProblem, outlier_weight: float,
                             outlier_scale: float) -> np.ndarray:
    """(T,) for each interior step k, the posterior probability that the mixture's wide
    component generated the acceleration residual r_k (of accel[k], the transition into step
    k + 1); nan at steps 0 and T-1 and where a segment starts at k + 1 (no transition).

    E_q[w' N_1(r_k) / p(r_k)] = Z_k1 / Z, with Z_k1 the partition function with transition k's
    weight replaced by its wide component's alone: log Z_k1 = logsumexp(lw_1 + F_1 + beta) over
    the states of layer k + 1, F_1 the forward kernel with the wide denominator (docs/tuning.md,
    "A heavy-tailed acceleration residual")."""
    n = problem.n_steps
    sm = OnlineSmoother(problem, lag=n, outlier_weight=outlier_weight, outlier_scale=outlier_scale)
    for k in range(n):
        sm.step(k)  # offline: every layer and forward message is kept until flush
    lat = sm.lat
    beta = sm._betas(1, n - 1)
    denoms, log_weights = sm._trans
    out = np.full(n, np.nan)
    for k in range(2, n):  # layer k: the pairs (x[k-1], x[k]), entered by transition k - 1
        if k in sm.starts:
            continue
        prev, lay = sm.layers[k - 1], sm.layers[k]
        wide = np.empty(lay.n_states)
        _lse_forward(lat.pts[k - 2], lat.pts[k - 1], lat.pts[k], prev.off, prev.prv,
                     sm.alpha[k - 1], lay.soff, lay.suc, lay.spos, lay.n_states, lat.lps[k],
                     lat.accel[k - 1], lat.dt2, float(denoms[1]), wide)
        log_z = np.logaddexp.reduce(sm.alpha[k] + beta[k])
        out[k - 1] = math.exp(np.logaddexp.reduce(wide + log_weights[1] + beta[k]) - log_z)
    return out


def smooth_online(problem: HmmProblem, lag: int, reference: bool = False,
                  outlier_weight: float = 0.0, outlier_scale: float = 4.0
                  ) -> tuple[list[np.ndarray], np.ndarray]:
    """Fixed-lag marginals of every step and the step at which each was emitted."""
    return _drive_online(OnlineSmoother(problem, lag, reference=reference,
                                        outlier_weight=outlier_weight,
                                        outlier_scale=outlier_scale), problem.n_steps)


# --------------------------------------------------------------------------------------------
# Synthetic problems (tests and kernel benchmarks)
# --------------------------------------------------------------------------------------------

def truncated(problem: HmmProblem, k: int) -> HmmProblem:
    """The problem of steps 0..k only: what a causal decoder may know at step k."""
    p = problem
    return make_problem(p.points, p.allowed[:k + 1], p.accel[:k + 1], p.dt, p.v_max,
                        p.sigma_accel, log_prior=p.log_prior, prior_weight=p.prior_weight,
                        step_log_weight=None if p.step_log_weight is None
                        else p.step_log_weight[:k + 1])


def fibonacci_sphere(n: int, radius: float = 0.3) -> np.ndarray:
    """n nearly uniform points on a sphere (golden-angle spiral)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return radius * np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


def synthetic_problem(rng: np.random.Generator, n_points: int = 60, n_steps: int = 12,
                      cap: float = 0.5, dt: float = 0.2, v_max: float = 2.0, sigma: float = 1.0,
                      empty_prob: float = 0.0, jump_prob: float = 0.0, prior: bool = True,
                      accel_scale: float = 3.0, radius: float = 0.3) -> HmmProblem:
    """Random points on a sphere, clouds as wandering spherical caps (each covering up to ``cap``
    of the sphere), Gaussian accelerations; ``jump_prob`` flips the cap to the far side (lattice
    deaths), ``empty_prob`` empties a cloud (the whole grid is used)."""
    pts = fibonacci_sphere(n_points, radius)
    u = pts / radius
    c = rng.normal(size=3)
    c /= np.linalg.norm(c)
    allowed = np.zeros((n_steps, n_points), bool)
    for k in range(n_steps):
        if rng.random() < jump_prob:
            c = -c
        c = c + 0.2 * rng.normal(size=3)
        c /= np.linalg.norm(c)
        allowed[k] = u @ c > 1 - 2 * cap * rng.uniform(0.5, 1.0)
        if rng.random() < empty_prob:
            allowed[k] = False
    accel = accel_scale * rng.normal(size=(n_steps, 3))
    lp = np.log(rng.dirichlet(np.ones(n_points))) if prior else None
    return make_problem(pts, allowed, accel, dt, v_max, sigma, log_prior=lp, prior_weight=0.5)
