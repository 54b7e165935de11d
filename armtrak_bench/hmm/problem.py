"""The pair-state HMM of the paper's section 4.1 (docs/conventions.md sec. 5; binding), and its reference decoder.

States. Elbow positions are points of a grid on the sphere. The state at step k is the pair
(x[k-1], x[k]) of grid indices; a pair is allowed when both points are in their step's point
cloud and no farther apart than ``v_max * dt``.

Score of a path x[0..T-1] (log space, constants dropped; every path has the same number of
terms, so they do not change the argmax):

    sum_{k=1}^{T-2} -|| (p[x[k+1]] - 2 p[x[k]] + p[x[k-1]]) / dt^2 - accel[k] ||^2 / (2 sigma^2)
  + prior_weight * sum_{k=0}^{T-1} log_prior[x[k]]
  + sum_{k=0}^{T-1} step_log_weight[k, x[k]]

where accel[k] is the observed elbow acceleration at step k (eq. 13, triangular-filtered) and
step_log_weight the optional per-step log weight of each point (a soft point cloud's membership,
point_cloud.soft_cloud; 0 on the hard cloud). Both point terms enter as one per-step vector
(``HmmProblem.step_log_priors``), added to a state's score after the maximum (or log-sum) over its
predecessors, so a decoder's pruning over predecessors never sees them.

Lattice death. If no allowed transition reaches step k+1 (the clouds moved farther than
v_max * dt allows, e.g. after an orientation glitch), the decoder starts a new segment at step
k+1: every allowed pair of step k+1 gets the prior terms only, and the backtrace links the new
segment to the best final state of the old one. Steps whose cloud is empty use the whole grid.
Both are counted in the decoder's info, never silently turned into -inf.

Tie-break (shared by every exact decoder, so that paths compare equal): among equal scores the
predecessor with the lowest grid index wins; at the final step the lowest (x[T-2], x[T-1]) pair
in lexicographic order wins. Grid indices inside a step are always kept in increasing order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armtrak_bench.errors import ConfigError, MemoryBudgetError

DEFAULT_MEMORY_BUDGET_BYTES = 8 * 1024**3


@dataclass(frozen=True)
class HmmProblem:
    """Everything a decoder needs; built once per trace by the estimator."""

    points: np.ndarray
    """(N, 3) elbow grid points in TCS, m."""
    allowed: np.ndarray
    """(T, N) bool: point n is in the (possibly widened) point cloud at step k."""
    accel: np.ndarray
    """(T, 3) observed elbow acceleration at each step, m/s^2 (rows 0 and T-1 are unused)."""
    dt: float
    """Seconds between HMM steps."""
    v_max: float
    """Largest elbow speed, m/s: pairs farther apart than v_max * dt are not states."""
    sigma_accel: float
    """Standard deviation of the acceleration residual, m/s^2."""
    log_prior: np.ndarray | None = None
    """(N,) log prior over grid points (PPM), or None for a flat prior."""
    prior_weight: float = 1.0
    """Multiplies log_prior."""
    step_log_weight: np.ndarray | None = None
    """(T, N) log weight of point n at step k, added to the score unscaled (the soft cloud's
    membership; finite wherever ``allowed``, 0 on steps made the whole grid), or None (0)."""
    empty_steps: tuple[int, ...] = field(default=())
    """Steps whose cloud was empty and replaced by the whole grid (filled by ``make_problem``)."""

    @property
    def n_steps(self) -> int:
        return self.allowed.shape[0]

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def radius(self) -> float:
        return self.v_max * self.dt

    def step_indices(self, k: int) -> np.ndarray:
        """Sorted grid indices allowed at step k."""
        return np.flatnonzero(self.allowed[k])

    def point_log_prior(self) -> np.ndarray:
        """(N,) the time-invariant point term, prior_weight * log_prior. A problem with per-step
        weights has no such vector: use ``step_log_priors`` (refused here, so that no decoder
        silently drops the weights)."""
        if self.step_log_weight is not None:
            raise ValueError("this problem has per-step log weights: use step_log_priors()")
        if self.log_prior is None:
            return np.zeros(self.n_points)
        return self.prior_weight * np.asarray(self.log_prior, dtype=float)

    def step_log_priors(self) -> np.ndarray:
        """(T, N) the point term of each step: prior_weight * log_prior + step_log_weight (a
        read-only broadcast of the (N,) prior when there are no per-step weights)."""
        if self.log_prior is None:
            base = np.zeros(self.n_points)
        else:
            base = self.prior_weight * np.asarray(self.log_prior, dtype=float)
        if self.step_log_weight is None:
            return np.broadcast_to(base, (self.n_steps, self.n_points))
        return base[None, :] + self.step_log_weight


def make_problem(points, allowed, accel, dt, v_max, sigma_accel, log_prior=None,
                 prior_weight=1.0, step_log_weight=None) -> HmmProblem:
    """Validate inputs and build an HmmProblem; empty clouds become the whole grid (with per-step
    weight 0 there: a step with no cloud says nothing about where the elbow is)."""
    points = np.ascontiguousarray(points, dtype=float)
    allowed = np.array(allowed, dtype=bool, copy=True)
    accel = np.ascontiguousarray(accel, dtype=float)
    for knob, value in (("dt", dt), ("v_max", v_max), ("sigma_accel", sigma_accel)):
        if not (np.isfinite(value) and value > 0):
            raise ConfigError("hmm", knob, f"{value!r} must be a positive number",
                              f"set {knob} > 0")
    if allowed.ndim != 2 or allowed.shape[1] != points.shape[0]:
        raise ValueError(f"allowed has shape {allowed.shape}, expected (T, {points.shape[0]})")
    if accel.shape != (allowed.shape[0], 3):
        raise ValueError(f"accel has shape {accel.shape}, expected ({allowed.shape[0]}, 3)")
    if allowed.shape[0] < 3:
        raise ConfigError("hmm", "n_steps", f"a trace of {allowed.shape[0]} HMM steps is too short",
                          "use a longer trace or a smaller dt (the HMM needs at least 3 steps)")
    empty = np.flatnonzero(~allowed.any(axis=1))
    allowed[empty] = True
    if step_log_weight is not None:
        step_log_weight = np.array(step_log_weight, dtype=float, copy=True)
        if step_log_weight.shape != allowed.shape:
            raise ValueError(f"step_log_weight has shape {step_log_weight.shape}, expected "
                             f"{allowed.shape}")
        step_log_weight[empty] = 0.0
        if np.isnan(step_log_weight).any() or np.isposinf(step_log_weight).any():
            raise ValueError("step_log_weight has NaN or +inf")
        if not np.all(np.isfinite(step_log_weight[allowed])):
            raise ValueError("step_log_weight is -inf at allowed points (leave them out of allowed)")
    if not np.all(np.isfinite(accel[1:-1])):
        raise ValueError("accel has NaN or inf at interior steps")
    return HmmProblem(points=points, allowed=allowed, accel=accel, dt=float(dt), v_max=float(v_max),
                      sigma_accel=float(sigma_accel), log_prior=log_prior,
                      prior_weight=float(prior_weight), step_log_weight=step_log_weight,
                      empty_steps=tuple(int(k) for k in empty))


@dataclass(frozen=True)
class Decoded:
    """A decoder's answer."""

    path: np.ndarray
    """(T,) grid index per step."""
    score: float
    """Log score of the path (see module docstring), the maximum for exact decoders."""
    resets: tuple[int, ...] = ()
    """Steps at which a new segment started because the lattice died."""


def path_score(problem: HmmProblem, path: np.ndarray) -> float:
    """Score of a given path under the module's objective (-inf if it breaks a constraint,
    counting segment restarts at ``resets`` as allowed breaks is up to the caller)."""
    p = problem.points[path]
    lps = problem.step_log_priors()
    if not np.all(problem.allowed[np.arange(problem.n_steps), path]):
        return -np.inf
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if np.any(step > problem.radius):
        return -np.inf
    second = (p[2:] - 2 * p[1:-1] + p[:-2]) / problem.dt**2 - problem.accel[1:-1]
    return float(-np.sum(second**2) / (2 * problem.sigma_accel**2)
                 + lps[np.arange(problem.n_steps), path].sum())


def pair_states_per_step(problem: HmmProblem) -> np.ndarray:
    """(T,) number of allowed pair states at each step (step 0 has none)."""
    r2 = problem.radius**2
    counts = np.zeros(problem.n_steps, dtype=np.int64)
    for k in range(1, problem.n_steps):
        a = problem.points[problem.step_indices(k - 1)]
        b = problem.points[problem.step_indices(k)]
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        counts[k] = int((d2 <= r2).sum())
    return counts


def check_memory(problem: HmmProblem, bytes_per_state: int,
                 budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES, what: str = "viterbi") -> int:
    """Refuse, before allocating, a decode whose backpointers would exceed the budget.

    Uses an upper bound (every pair of allowed points is a state) so that it costs O(T N).
    Returns the estimate in bytes.
    """
    n = problem.allowed.sum(axis=1).astype(np.int64)
    estimate = int(np.sum(n[:-1] * n[1:]) * bytes_per_state)
    if estimate > budget_bytes:
        raise MemoryBudgetError(
            f"estimator '{what}'", "grid_spacing_cm",
            f"the lattice needs about {format_bytes(estimate)} of backpointers, over the budget of "
            f"{format_bytes(budget_bytes)}", "use a coarser grid, a shorter trace, a fixed-lag or "
            "beam decoder, or raise memory_budget_gb",
        )
    return estimate


def format_bytes(n: float) -> str:
    """'3.4 GB' or '12 MB': a budget of a few MB must not read '0.0 GB' in an error message."""
    return f"{n / 1e9:.1f} GB" if n >= 1e8 else f"{n / 1e6:.3g} MB"


def _transition_scores(pa: np.ndarray, pb: np.ndarray, pc: np.ndarray, accel: np.ndarray,
                       dt: float, sigma: float) -> np.ndarray:
    """(n_a, n_c) log transition scores for a fixed middle point pb.

    Multiplications by the reciprocals of dt^2 and 2 sigma^2 (a division per transition costs
    more than the rest of its arithmetic in the compiled decoder, which repeats exactly these
    operations so that its scores are bit-identical)."""
    resid = (pc[None, :, :] - 2.0 * pb[None, None, :] + pa[:, None, :]) * (1.0 / dt**2) - accel
    return -np.einsum("acd,acd->ac", resid, resid) * (1.0 / (2.0 * sigma**2))


def viterbi_reference(problem: HmmProblem, transition_scores=_transition_scores) -> Decoded:
    """Plain, readable, exact pair-state Viterbi: the oracle for every fast decoder.

    For each middle point b, numpy broadcasting over its predecessors a and successors c.
    Memory: one (n_{k-1} x n_k) backpointer array per step. ``transition_scores(pa, pb, pc,
    accel_k, dt, sigma) -> (n_a, n_c)`` is the observation's log score (default: the Gaussian
    residual of the module docstring; another residual model, e.g. the Student-t ablation of
    hmm/torso_accel.py, reuses the same lattice walk and tie-break).
    """
    pts, dt, sig = problem.points, problem.dt, problem.sigma_accel
    r2 = problem.radius**2
    lps = problem.step_log_priors()  # (T, N): added after the max over predecessors
    t_steps = problem.n_steps
    idx = [problem.step_indices(k) for k in range(t_steps)]

    def pair_mask(ia, ib):
        d2 = ((pts[ia][:, None, :] - pts[ib][None, :, :]) ** 2).sum(-1)
        return d2 <= r2

    def fresh(k):
        """Scores of a segment starting with the pair (x[k-1], x[k])."""
        s = lps[k - 1, idx[k - 1]][:, None] + lps[k, idx[k]][None, :]
        return np.where(pair_mask(idx[k - 1], idx[k]), s, -np.inf)

    delta = fresh(1)  # delta[i, j]: best score ending with (idx[0][i], idx[1][j])
    backptr: list[np.ndarray | None] = [None, None]  # backptr[k+1][j, l] -> i (index into idx[k-1])
    resets: list[int] = []
    link: dict[int, tuple[int, int]] = {}  # step of a restart -> best final pair of the old segment
    if not np.isfinite(delta).any():
        raise ValueError("no allowed pair at steps 0-1 (clouds farther apart than v_max * dt)")

    for k in range(1, t_steps - 1):
        ia, ib, ic = idx[k - 1], idx[k], idx[k + 1]
        new = np.full((len(ib), len(ic)), -np.inf)
        bp = np.zeros((len(ib), len(ic)), dtype=np.int64)
        for j, b in enumerate(ib):
            col = delta[:, j]
            if not np.isfinite(col).any():
                continue
            cand = col[:, None] + transition_scores(pts[ia], pts[b], pts[ic], problem.accel[k], dt, sig)
            best = np.argmax(cand, axis=0)  # the lowest predecessor index wins ties
            new[j] = cand[best, np.arange(len(ic))] + lps[k + 1, ic]
            bp[j] = best
        new[~pair_mask(ib, ic)] = -np.inf
        if not np.isfinite(new).any():
            # Lattice death: a new segment starts at step k+1 with pair (x[k], x[k+1]); the old
            # segment keeps x[..k-1] from its best final pair. Scores stay cumulative.
            flat = int(np.argmax(delta))
            link[k + 1] = divmod(flat, delta.shape[1])
            resets.append(k + 1)
            new = fresh(k + 1) + delta.flat[flat]
            if not np.isfinite(new).any():
                raise ValueError(f"no allowed pair at steps {k}-{k + 1}")
        backptr.append(bp)
        delta = new

    flat = int(np.argmax(delta))  # lexicographically lowest (x[T-2], x[T-1]) among ties
    i, j = divmod(flat, delta.shape[1])
    return Decoded(path=backtrack(idx, backptr, link, i, j), score=float(delta[i, j]),
                   resets=tuple(resets))


def backtrack(idx: list[np.ndarray], backptr: list, link: dict[int, tuple[int, int]],
              i: int, j: int) -> np.ndarray:
    """Follow backpointers from the final pair (i, j) (indices into idx[T-2], idx[T-1]).

    backptr[m][i, j] is the predecessor (index into idx[m-2]) of the pair at step m; link[m] is
    the old segment's final pair at step m-1 when a new segment started at step m.
    """
    t_steps = len(idx)
    path = np.empty(t_steps, dtype=np.int64)
    m = t_steps - 1
    path[m], path[m - 1] = idx[m][j], idx[m - 1][i]
    while m >= 2:
        if m in link:
            i, j = link[m]  # x[m-1] stays the new segment's; x[m-2] comes from the old one
        else:
            i, j = int(backptr[m][i, j]), i
        path[m - 2] = idx[m - 2][i]
        m -= 1
    return path
