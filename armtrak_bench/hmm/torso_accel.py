"""A torso-aware observation model for the HMM family (issue 14 item 1; docs/torso_model.md).

The watch's accelerometer feels the shoulder's acceleration as well as the arm's. In the torso
frame (TCS) the observation of eq. (13) at HMM step k is modelled as

    a_obs[k] = D2 p[x](k) + s[k] + noise[k],      noise ~ N(0, sigma_accel^2 I),

with D2 p[x](k) = (p[x[k+1]] - 2 p[x[k]] + p[x[k-1]]) / dt^2 the grid path's elbow acceleration
and s[k] the shoulder's acceleration, a latent stationary AR(1) process per axis over the interior
steps k = 1..T-2:

    s[1] ~ N(0, sigma_s^2),   s[k+1] = phi s[k] + sqrt(1 - phi^2) sigma_s eps[k],
    (sigma_s its per-axis spread, phi in (-1, 1) the correlation between consecutive steps: phi > 0
    a low-frequency process of time scale -dt / ln(phi), phi < 0 one that alternates near the
    HMM's Nyquist rate, as a 1.5-2.5 Hz gait does at 5 Hz; docs/torso_model.md measures it).

Its negative log density is s^T Q s / 2 per axis with Q tridiagonal (``ar1_precision_banded``).

Viterbi (joint MAP over (path, s)) alternates two exact maximisations, so the joint objective
never decreases: for fixed s the best path is an exact decode of the problem whose observation is
a_obs - s (any exact decoder, unchanged); for fixed path the best s solves the tridiagonal system

    (I / sigma_accel^2 + Q) s = (a_obs - D2 p[x]) / sigma_accel^2          (per axis).

Profiling s out gives the path's score under the marginal model with the structured residual
covariance sigma_accel^2 I + Q^-1 (up to a constant that does not depend on the path), so the
alternation is a coordinate ascent on that model's MAP path.

The smoother (posterior mean) runs EM on s: the E-step is the forward-backward pass with a_obs - s,
the M-step the same linear system with D2 p replaced by its posterior expectation, which is the
second difference of the posterior mean points (linearity). Each EM step does not decrease
log p(s | a_obs); the reported posterior is the HMM's posterior given the final s.

``torso_mode='highpass'`` is the cheap band separation: s is estimated from the observation alone
(the system above with the arm's acceleration taken as zero, i.e. the AR(1) Wiener low-pass of
a_obs) and the path is decoded once from the remainder.

``viterbi_student_t`` is an ablation, not wired into an estimator: the reference pair-state
Viterbi with a 3-D Student-t residual instead of the Gaussian (heavy tails change the MAP path).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg import solveh_banded

from armtrak_bench.hmm.problem import Decoded, HmmProblem, path_score, viterbi_reference

TORSO_MODES = ("joint", "em", "highpass")


@dataclass(frozen=True)
class TorsoPrior:
    """The AR(1) prior of the shoulder acceleration at the HMM rate."""

    sigma: float
    """Stationary per-axis standard deviation of s, m/s^2 (> 0)."""
    phi: float
    """Correlation of s between consecutive HMM steps, in (-1, 1)."""


def ar1_precision_banded(n: int, sigma: float, phi: float) -> np.ndarray:
    """(2, n) upper banded form (scipy ``solveh_banded``) of the AR(1) precision Q.

    Row 1 is the diagonal (1, 1 + phi^2, ..., 1 + phi^2, 1) / c, row 0 the superdiagonal -phi / c
    (row 0, column 0 unused), c = sigma^2 (1 - phi^2); n = 1 gives Q = 1 / sigma^2.
    """
    c = sigma**2 * (1.0 - phi**2)
    ab = np.zeros((2, n))
    if n == 1:
        ab[1, 0] = 1.0 / sigma**2
        return ab
    ab[1, :] = (1.0 + phi**2) / c
    ab[1, 0] = ab[1, -1] = 1.0 / c
    ab[0, 1:] = -phi / c
    return ab


def ar1_precision_dense(n: int, sigma: float, phi: float) -> np.ndarray:
    """The dense (n, n) Q of ``ar1_precision_banded`` (tests, small n)."""
    ab = ar1_precision_banded(n, sigma, phi)
    q = np.diag(ab[1])
    q += np.diag(ab[0, 1:], 1) + np.diag(ab[0, 1:], -1)
    return q


def torso_log_prior(s_interior: np.ndarray, prior: TorsoPrior) -> float:
    """-sum over axes of s^T Q s / 2 (constants dropped) for s at the interior steps (n, 3)."""
    s = np.asarray(s_interior, dtype=float)
    ab = ar1_precision_banded(s.shape[0], prior.sigma, prior.phi)
    qs = ab[1][:, None] * s
    qs[:-1] += ab[0, 1:, None] * s[1:]
    qs[1:] += ab[0, 1:, None] * s[:-1]
    return float(-0.5 * np.sum(s * qs))


def solve_torso(residual: np.ndarray, sigma_accel: float, prior: TorsoPrior) -> np.ndarray:
    """The s maximising -|r - s|^2 / (2 sigma_accel^2) - s^T Q s / 2 per axis, r (n, 3): the
    solution of (I / sigma_accel^2 + Q) s = r / sigma_accel^2 (tridiagonal, SPD)."""
    r = np.asarray(residual, dtype=float)
    ab = ar1_precision_banded(r.shape[0], prior.sigma, prior.phi)
    ab[1] += 1.0 / sigma_accel**2
    return solveh_banded(ab, r / sigma_accel**2)


def path_accel(points: np.ndarray, path: np.ndarray, dt: float) -> np.ndarray:
    """(T - 2, 3) second difference of the elbow points along a path (or of any (T, 3) track
    when ``path`` is None): the arm's acceleration at the interior steps."""
    p = points if path is None else points[np.asarray(path)]
    return (p[2:] - 2.0 * p[1:-1] + p[:-2]) / dt**2


def with_torso(problem: HmmProblem, s_interior: np.ndarray) -> HmmProblem:
    """The problem whose observation is a_obs - s (rows 0 and T-1 untouched)."""
    accel = np.array(problem.accel, dtype=float, copy=True)
    accel[1:-1] -= s_interior
    return dataclasses.replace(problem, accel=accel)


def joint_objective(problem: HmmProblem, path: np.ndarray, s_interior: np.ndarray,
                    prior: TorsoPrior) -> float:
    """J(path, s) = path score of the problem with observation a_obs - s, plus log p(s)."""
    return path_score(with_torso(problem, s_interior), path) + torso_log_prior(s_interior, prior)


def profiled_objective(problem: HmmProblem, path: np.ndarray, prior: TorsoPrior) -> float:
    """max_s J(path, s): the path's score with its best torso acceleration."""
    s = best_torso_for_path(problem, path, prior)
    return joint_objective(problem, path, s, prior)


def best_torso_for_path(problem: HmmProblem, path: np.ndarray, prior: TorsoPrior) -> np.ndarray:
    """The s-step: argmax_s J(path, s) (n, 3)."""
    resid = problem.accel[1:-1] - path_accel(problem.points, path, problem.dt)
    return solve_torso(resid, problem.sigma_accel, prior)


def highpass_torso(problem: HmmProblem, prior: TorsoPrior) -> np.ndarray:
    """Band separation: s estimated from the observation alone (arm acceleration taken as 0)."""
    return solve_torso(problem.accel[1:-1], problem.sigma_accel, prior)


@dataclass(frozen=True)
class TorsoFit:
    """What an alternation returns."""

    s: np.ndarray
    """(T - 2, 3) torso acceleration at the interior steps, m/s^2."""
    problem: HmmProblem
    """The problem with observation a_obs - s (decode or smooth it for the final answer)."""
    objective: tuple[float, ...] = field(default=())
    """Objective after every half-step (joint MAP) or every EM step (smoother; NaN when the
    log partition function is not available)."""
    decoded: Decoded | None = None
    """Viterbi only: the final decode of ``problem``."""
    iterations: int = 0
    """s-updates done."""


def alternate_viterbi(problem: HmmProblem, decode: Callable[[HmmProblem], Decoded],
                      prior: TorsoPrior, iterations: int, s0: np.ndarray | None = None) -> TorsoFit:
    """Joint MAP over (path, s) by block-coordinate ascent, starting from s = s0 (default 0).

    path <- decode(a_obs - s0); then up to ``iterations`` times: s <- argmax_s J(path, s), path <-
    decode(a_obs - s). Stops when a decode returns the previous path (then s is also unchanged:
    a fixed point). ``objective`` lists J after each half-step; it never decreases for an exact
    decoder (up to rounding; NaN where the lattice restarted, see ``_decoder_score``).
    """
    n = problem.n_steps - 2
    s = np.zeros((n, 3)) if s0 is None else np.asarray(s0, dtype=float)
    current = problem if s0 is None else with_torso(problem, s)
    decoded = decode(current)
    history = [float(decoded.score) + torso_log_prior(s, prior)]
    done = 0
    for _ in range(iterations):
        s = best_torso_for_path(problem, decoded.path, prior)
        current = with_torso(problem, s)
        history.append(_decoder_score(current, decoded) + torso_log_prior(s, prior))
        new = decode(current)
        done += 1
        history.append(float(new.score) + torso_log_prior(s, prior))
        same = np.array_equal(new.path, decoded.path)
        decoded = new
        if same:
            break
    return TorsoFit(s=s, problem=current, objective=tuple(history), decoded=decoded, iterations=done)


def em_then_viterbi(problem: HmmProblem, decode: Callable[[HmmProblem], Decoded], prior: TorsoPrior,
                    iterations: int) -> TorsoFit:
    """torso_mode='em' for the Viterbi: s from EM with the path marginalised (``em_smoother``,
    the MAP of p(s | a_obs)), then the joint ascent from that s. The hard alternation from s = 0
    stays at today's path in practice: the s fitted to a path's residual makes that path optimal
    again (docs/torso_model.md); the soft E-step does not lock onto one path."""
    em = em_smoother(problem, smoother_posterior_means, prior, iterations)
    fit = alternate_viterbi(problem, decode, prior, iterations, s0=em.s)
    return dataclasses.replace(fit, iterations=em.iterations + fit.iterations)


def _decoder_score(problem: HmmProblem, decoded: Decoded) -> float:
    """The decoded path's score on ``problem``; NaN when the lattice restarted (the decoder's
    score then skips the transitions across each restart and is not the path's score)."""
    return path_score(problem, decoded.path) if not decoded.resets else float("nan")


def em_smoother(problem: HmmProblem, posterior_means: Callable[[HmmProblem], tuple[np.ndarray, float]],
                prior: TorsoPrior, iterations: int, tol: float = 1e-6) -> TorsoFit:
    """EM for the MAP of s with the path marginalised (the smoother's s-step).

    ``posterior_means(problem) -> ((T, 3) posterior mean elbow per step, log Z or NaN)`` is the
    E-step (a forward-backward pass). M-step: s <- solve with D2 of the posterior means (the
    posterior expectation of the arm's acceleration). ``objective`` lists log Z(s) + log p(s)
    before each M-step and after the last; it never decreases (EM). Stops when s moves by less
    than ``tol`` m/s^2 (max norm).
    """
    n = problem.n_steps - 2
    s = np.zeros((n, 3))
    current = problem
    history = []
    done = 0
    for _ in range(iterations):
        means, log_z = posterior_means(current)
        history.append(float(log_z) + torso_log_prior(s, prior))
        resid = problem.accel[1:-1] - path_accel(means, None, problem.dt)
        new = solve_torso(resid, problem.sigma_accel, prior)
        done += 1
        moved = float(np.max(np.abs(new - s))) if n else 0.0
        s = new
        current = with_torso(problem, s)
        if moved < tol:
            break
    if iterations:
        _, log_z = posterior_means(current)
        history.append(float(log_z) + torso_log_prior(s, prior))
    return TorsoFit(s=s, problem=current, objective=tuple(history), iterations=done)


def smoother_posterior_means(problem: HmmProblem) -> tuple[np.ndarray, float]:
    """E-step with the project's smoother: (T, 3) posterior mean elbow (not projected to the
    sphere) and log Z (NaN if the lattice restarted: the segments are then separate models)."""
    from armtrak_bench.hmm.family import OnlineSmoother

    sm = OnlineSmoother(problem, lag=problem.n_steps)
    for k in range(problem.n_steps):
        sm.step(k)
    items = sm.flush()
    means = np.empty((problem.n_steps, 3))
    for s, marg in items:
        means[s] = marg @ problem.points[sm.lat.idx[s]]
    log_z = np.nan
    if sm.starts == {1}:
        a = sm.alpha[problem.n_steps - 1]
        top = np.max(a)
        log_z = float(top + np.log(np.sum(np.exp(a - top))))
    return means, log_z


# --------------------------------------------------------------------------------------------
# Ablation: a Student-t residual in a reference (numpy) decoder
# --------------------------------------------------------------------------------------------

def student_t_transition(resid_sq: np.ndarray, sigma: float, nu: float) -> np.ndarray:
    """Log density (constants dropped) of a 3-D Student-t residual with squared norm resid_sq:
    -(nu + 3) / 2 log(1 + |r|^2 / (nu sigma^2)). Tends to the Gaussian -|r|^2 / (2 sigma^2) as
    nu -> inf."""
    return -0.5 * (nu + 3.0) * np.log1p(resid_sq / (nu * sigma**2))


def student_t_path_score(problem: HmmProblem, path: np.ndarray, nu: float) -> float:
    """The Student-t objective of a path (-inf if it breaks a constraint)."""
    if not np.isfinite(path_score(problem, path)):
        return -np.inf
    r = path_accel(problem.points, path, problem.dt) - problem.accel[1:-1]
    lp = problem.point_log_prior()[np.asarray(path)].sum()
    return float(student_t_transition(np.sum(r**2, axis=1), problem.sigma_accel, nu).sum() + lp)


def viterbi_student_t(problem: HmmProblem, nu: float) -> Decoded:
    """Exact pair-state Viterbi (``hmm.viterbi_reference``'s lattice walk and tie-break) with the
    Student-t residual of ``student_t_transition``. Reference speed; an ablation."""

    def scores(pa, pb, pc, accel, dt, sigma):
        resid = (pc[None, :, :] - 2.0 * pb[None, None, :] + pa[:, None, :]) / dt**2 - accel
        return student_t_transition(np.einsum("acd,acd->ac", resid, resid), sigma, nu)

    return viterbi_reference(problem, transition_scores=scores)
