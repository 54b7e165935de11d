"""Online and approximate members of the pair-state HMM family, on top of ``hmm_fast``.

- ``OnlineViterbi``: fixed-lag Viterbi (at step k it emits step k - lag from a traceback of the
  best current pair), optionally beam-pruned (only the best ``beam_width`` pair states survive
  each step). ``lag >= n_steps`` and no beam is exactly full Viterbi (same compiled step, same
  tie-break, same restart semantics as ``hmm.viterbi_reference``); lag = 0 is the paper's
  Fig. 13 "instantaneous" traceback.
- ``beam_search``: offline beam decoding (traceback at the end).
- ``OnlineSmoother`` / ``smooth``: forward-backward posterior marginals of the elbow point at each
  step, in log space, over the Gibbs distribution exp(score(path)) of the Viterbi objective;
  fixed-lag (emit step k - lag using the observations up to step k) or offline.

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

import numpy as np
from numba import njit

from .hmm import Decoded, HmmProblem, make_problem
from .hmm_fast import Lattice, _trans_exact, _walk_back


# --------------------------------------------------------------------------------------------
# Beam pruning and fixed-lag Viterbi
# --------------------------------------------------------------------------------------------

def prune_to_beam(delta: np.ndarray, prv: np.ndarray, cur: np.ndarray, width: int) -> np.ndarray:
    """Keep the ``width`` best states (ties: lowest (prev, cur) pair first), the rest -> -inf."""
    if width >= delta.shape[0]:
        return delta
    # Select among the reachable states only (after a narrow beam most are -inf, and
    # introselect over many equal values is slow).
    finite = delta[delta > -np.inf]
    n = finite.shape[0]
    if width >= n:
        return delta  # no more reachable states than the beam holds: nothing to prune
    thr = np.partition(finite, n - width)[n - width]  # the width-th largest score
    keep = delta > thr
    tied = np.flatnonzero(delta == thr)
    room = width - int(keep.sum())
    if room > 0:
        order = np.lexsort((cur[tied], prv[tied]))
        keep[tied[order[:room]]] = True
    return np.where(keep, delta, -np.inf)


class OnlineViterbi:
    """Fixed-lag (optionally beam-pruned) pair-state Viterbi, one step per call.

    ``step(k)`` must be called for k = 0, 1, ..., n_steps - 1 in order; it returns a list of
    (step, grid index) emitted now. ``flush()`` emits the rest (the traceback of the final best
    pair). Memory: the backpointers of the last ``lag`` steps only.
    """

    def __init__(self, problem: HmmProblem, lag: int, beam_width: int | None = None):
        if lag < 0:
            raise ValueError(f"lag must be >= 0, got {lag}")
        if beam_width is not None and beam_width < 1:
            raise ValueError(f"beam_width must be >= 1 or None, got {beam_width}")
        self.problem = problem
        self.lag = int(lag)
        self.beam_width = beam_width
        self.lat = Lattice(problem)
        self.k = -1
        self.lay = None
        self.delta = None
        self.bps: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.link: dict[int, tuple[int, int]] = {}
        self.resets: list[int] = []
        self.emitted = 0  # steps 0 .. emitted-1 are out

    def _prune(self) -> None:
        if self.beam_width is not None:
            self.delta = prune_to_beam(self.delta, self.lay.prv, self.lay.cur_of_states(),
                                       self.beam_width)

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
            self.lay, self.delta = self.lat.start()
        else:
            nxt, self.delta, bp, lk = self.lat.advance(self.lay, self.delta)
            if lk is not None:
                self.link[k] = lk
                self.resets.append(k)
            self.bps[k] = (nxt.off, bp)
            self.lay = nxt
        self._prune()
        target = k - self.lag
        if target < self.emitted:
            return []
        i, j, _ = self.lat.best_final(self.lay, self.delta)
        if self.lag == 0:
            out = [(k, int(self.lat.idx[k][j]))]
        else:
            stop = max(target, 1)
            path = _walk_back(self.lat, self.bps, self.link, k, i, j, stop)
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
        i, j, self.final_score = self.lat.best_final(self.lay, self.delta)
        stop = max(self.emitted, 1)
        path = _walk_back(self.lat, self.bps, self.link, t_steps - 1, i, j, stop)
        return self._emit([(s, int(path[s])) for s in range(self.emitted, t_steps)])


def decode_online(problem: HmmProblem, lag: int, beam_width: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Run an OnlineViterbi over the whole problem: (path (T,), emitted_at_step (T,))."""
    dec = OnlineViterbi(problem, lag, beam_width)
    path = np.full(problem.n_steps, -1, dtype=np.int64)
    when = np.full(problem.n_steps, -1, dtype=np.int64)
    for k in range(problem.n_steps):
        for s, g in dec.step(k):
            path[s], when[s] = g, k
    for s, g in dec.flush():
        path[s], when[s] = g, problem.n_steps - 1
    return path, when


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
def _lse_forward(pa, pb, pc, off, prv, alpha, soff, suc, spos, n_next, lp_c, acc, dt2, denom, out):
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
def _lse_backward(pa, pb, pc, off, prv, soff, suc, spos, lp_c, beta_next, acc, dt2, denom, out):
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


def _normalised(logw: np.ndarray) -> np.ndarray:
    m = np.max(logw)
    w = np.exp(logw - m)
    return w / w.sum()


class OnlineSmoother:
    """Fixed-lag forward-backward smoother: at step k, the posterior of the elbow at step k - lag
    given the observations up to step k. ``lag >= n_steps`` is the offline smoother.

    ``step`` / ``flush`` return lists of (step, marginal) with marginal an (n_k,) probability
    vector over the sorted cloud of that step (``self.lat.idx[step]``).
    """

    def __init__(self, problem: HmmProblem, lag: int):
        if lag < 0:
            raise ValueError(f"lag must be >= 0, got {lag}")
        self.problem = problem
        self.lag = int(lag)
        self.lat = Lattice(problem)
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
            alive = _lse_forward(lat.pts[k - 2], lat.pts[k - 1], lat.pts[k], prev.off, prev.prv,
                                 self.alpha[k - 1], lay.soff, lay.suc, lay.spos, lay.n_states,
                                 lat.lps[k], np.ascontiguousarray(self.problem.accel[k - 1]),
                                 lat.dt2, lat.denom, a)
            if not (alive and np.any(a > -np.inf)):
                if lay.n_states == 0:
                    raise ValueError(f"no allowed pair at steps {k - 1}-{k}")
                a = lat.fresh(lay)
                self.starts.add(k)
        self.layers[k], self.alpha[k] = lay, a

    def _marginals(self, lo: int, hi: int, top: int) -> dict[int, np.ndarray]:
        """Marginals of steps lo..hi-1 given the data up to step ``top`` (the backward sweep
        starts at layer top with log beta = 0)."""
        lat = self.lat
        beta = {top: np.zeros(self.layers[top].n_states)}
        for m in range(top - 1, max(lo, 1) - 1, -1):
            lay, nxt = self.layers[m], self.layers[m + 1]
            if m + 1 in self.starts:
                beta[m] = np.zeros(lay.n_states)  # a new segment starts after m: independent
                continue
            b = np.empty(lay.n_states)
            _lse_backward(lat.pts[m - 1], lat.pts[m], lat.pts[m + 1], lay.off, lay.prv,
                          nxt.soff, nxt.suc, nxt.spos, lat.lps[m + 1], beta[m + 1],
                          np.ascontiguousarray(self.problem.accel[m]), lat.dt2, lat.denom, b)
            beta[m] = b
        out = {}
        for s in range(lo, hi):
            # Step s is the current point of layer s, except step 0 and a step just before a
            # segment start, which take the previous point of the next layer.
            use_prev = s == 0 or (s + 1 in self.starts and s + 1 <= top)
            m = s + 1 if use_prev else s
            lay = self.layers[m]
            g = self.alpha[m] + beta[m]
            n = len(lat.idx[s])
            logm = np.full(n, -np.inf)
            key = lay.prv if use_prev else lay.cur_of_states()
            np.logaddexp.at(logm, key, g)
            out[s] = _normalised(logm)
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


def smooth(problem: HmmProblem) -> list[np.ndarray]:
    """Offline posterior marginals of the elbow point at every step (over ``step_indices(k)``)."""
    sm = OnlineSmoother(problem, lag=problem.n_steps)
    for k in range(problem.n_steps):
        sm.step(k)
    return [m for _, m in sm.flush()]


def smooth_online(problem: HmmProblem, lag: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Fixed-lag marginals of every step and the step at which each was emitted."""
    sm = OnlineSmoother(problem, lag)
    marg: list = [None] * problem.n_steps
    when = np.full(problem.n_steps, -1, dtype=np.int64)
    for k in range(problem.n_steps):
        for s, m in sm.step(k):
            marg[s], when[s] = m, k
    for s, m in sm.flush():
        marg[s], when[s] = m, problem.n_steps - 1
    return marg, when


# --------------------------------------------------------------------------------------------
# Synthetic problems (tests and kernel benchmarks)
# --------------------------------------------------------------------------------------------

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
