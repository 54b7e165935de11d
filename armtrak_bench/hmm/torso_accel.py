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

Its negative log density is s^T Q s / 2 per axis with Q tridiagonal (``precision_banded``).
The same machinery takes an AR(2) prior (``TorsoPrior.phi2``; Q pentadiagonal), which can be a
resonance at a gait's step frequency, on some axes only (``TorsoPrior.axes``: the vertical
bounce), with its parameters fixed or fitted per trace to a first pass's residual
(``fit_torso_prior``).

Viterbi (joint MAP over (path, s)) alternates two exact maximisations, so the joint objective
never decreases: for fixed s the best path is an exact decode of the problem whose observation is
a_obs - s (any exact decoder, unchanged); for fixed path the best s solves the banded system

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
    """The stationary AR(2) prior of the shoulder acceleration at the HMM rate (AR(1) when
    ``phi2`` is 0), the same on each of ``axes``; the other TCS axes carry no torso term."""

    sigma: float
    """Stationary per-axis standard deviation of s, m/s^2 (> 0)."""
    phi: float
    """Coefficient of s[k-1] in s[k] (with phi2 = 0: the correlation between consecutive steps)."""
    phi2: float = 0.0
    """Coefficient of s[k-2] in s[k]; 0 is the AR(1). A pair with phi2 < 0 and phi^2 + 4 phi2 < 0
    is a resonance: a gait's bounce at the frequency arccos(phi / (2 sqrt(-phi2))) / (2 pi dt)."""
    axes: tuple[int, ...] = (0, 1, 2)
    """TCS axes (0 x, 1 y, 2 z up) that carry a torso term."""

    def lag1_corr(self) -> float:
        """The stationary correlation between consecutive steps, phi / (1 - phi2)."""
        return self.phi / (1.0 - self.phi2)


def is_stationary(phi: float, phi2: float) -> bool:
    """Whether s[k] = phi s[k-1] + phi2 s[k-2] + noise has a stationary solution (the AR(2)
    triangle: |phi2| < 1, phi + phi2 < 1, phi2 - phi < 1)."""
    return abs(phi2) < 1.0 and phi + phi2 < 1.0 and phi2 - phi < 1.0


def precision_banded(n: int, prior: TorsoPrior) -> np.ndarray:
    """(3, n) upper banded form (scipy ``solveh_banded``: row 2 the diagonal, row 1 the first
    superdiagonal from column 1, row 0 the second from column 2) of the prior's precision Q.

    Q = L^T W^-1 L from the chain rule of the stationary process: row 0 of L is s[0] (variance
    sigma^2), row 1 is s[1] - rho1 s[0] (variance sigma^2 (1 - rho1^2), rho1 the lag-1
    correlation), row k >= 2 the innovation s[k] - phi s[k-1] - phi2 s[k-2] (variance
    sigma^2 (1 - phi rho1 - phi2 rho2), rho2 = phi rho1 + phi2): exact, banded, O(n).
    With phi2 = 0 it is the AR(1)'s tridiagonal (1, 1 + phi^2, ..., 1 + phi^2, 1) / (sigma^2 (1 - phi^2)).
    """
    rho1 = prior.lag1_corr()
    rho2 = prior.phi * rho1 + prior.phi2
    var = prior.sigma**2
    w = np.full(n, var * (1.0 - prior.phi * rho1 - prior.phi2 * rho2))
    l1 = np.full(n, -prior.phi)    # L[k, k-1]
    l2 = np.full(n, -prior.phi2)   # L[k, k-2]
    w[0], l1[0], l2[:2] = var, 0.0, 0.0
    if n > 1:
        w[1], l1[1] = var * (1.0 - rho1**2), -rho1
    ab = np.zeros((3, n))
    inv_w = 1.0 / w
    ab[2] = inv_w
    ab[2, :-1] += l1[1:] ** 2 * inv_w[1:]
    ab[2, :-2] += l2[2:] ** 2 * inv_w[2:]
    ab[1, 1:] = l1[1:] * inv_w[1:]
    ab[1, 1:-1] += l2[2:] * l1[2:] * inv_w[2:]
    ab[0, 2:] = l2[2:] * inv_w[2:]
    return ab


def precision_dense(n: int, prior: TorsoPrior) -> np.ndarray:
    """The dense (n, n) Q of ``precision_banded`` (tests, small n)."""
    ab = precision_banded(n, prior)
    q = np.diag(ab[2])
    for d in (1, 2):
        if n > d:
            q += np.diag(ab[2 - d, d:], d) + np.diag(ab[2 - d, d:], -d)
    return q


def torso_log_prior(s_interior: np.ndarray, prior: TorsoPrior) -> float:
    """-sum over the prior's axes of s^T Q s / 2 (constants dropped) for s at the interior steps
    (n, 3); the other axes' s is zero by construction and not scored."""
    s = np.asarray(s_interior, dtype=float)[:, list(prior.axes)]
    ab = precision_banded(s.shape[0], prior)
    qs = ab[2][:, None] * s
    for d in (1, 2):  # the d-th super- and subdiagonal
        qs[:-d] += ab[2 - d, d:, None] * s[d:]
        qs[d:] += ab[2 - d, d:, None] * s[:-d]
    return float(-0.5 * np.sum(s * qs))


def solve_torso(residual: np.ndarray, sigma_accel: float, prior: TorsoPrior) -> np.ndarray:
    """The s maximising -|r - s|^2 / (2 sigma_accel^2) - s^T Q s / 2 per axis of the prior, r
    (n, 3): the solution of (I / sigma_accel^2 + Q) s = r / sigma_accel^2 (banded, SPD); zero on
    the other axes."""
    r = np.asarray(residual, dtype=float)
    out = np.zeros_like(r)
    if r.shape[0] == 0:
        return out
    ab = precision_banded(r.shape[0], prior)
    ab[2] += 1.0 / sigma_accel**2
    axes = list(prior.axes)
    out[:, axes] = solveh_banded(ab, r[:, axes] / sigma_accel**2)
    return out


PriorFit = Callable[[np.ndarray], TorsoPrior | None]
"""A prior fitted to the first pass's (n, 3) residual a_obs - D2 p (``fit_torso_prior`` with its axes)."""


def fit_torso_prior(residual: np.ndarray, axes: tuple[int, ...]) -> TorsoPrior | None:
    """The AR(2) prior fitted to a residual (n, 3) by Yule-Walker, pooled over ``axes``: the
    zero-mean autocovariances g0, g1, g2 (biased, so the fit is stationary), phi and phi2 from
    the 2x2 Toeplitz system, sigma = sqrt(g0). None when there is nothing to fit (fewer than 3
    steps, or a residual that is zero). The mean is not removed: the model's s is zero-mean, so
    a constant offset in the residual is fitted as slow (near-unit-root) torso acceleration.

    ``torso_prior_fit='residual'``: the residual of the first pass's arm track (posterior mean or
    path) is the shoulder's acceleration plus what that pass got wrong, so this is a per-trace,
    watch-only empirical-Bayes estimate of the prior (docs/torso_model.md, "A resonant gait prior").
    """
    x = np.asarray(residual, dtype=float)[:, list(axes)]
    n = x.shape[0]
    if n < 3:
        return None
    g = np.array([np.sum(x[: n - lag] * x[lag:]) for lag in range(3)]) / (n * x.shape[1])
    if not g[0] > 1e-12:
        return None
    r1, r2 = g[1] / g[0], g[2] / g[0]
    phi = r1 * (1.0 - r2) / (1.0 - r1**2)
    phi2 = (r2 - r1**2) / (1.0 - r1**2)
    return TorsoPrior(sigma=float(np.sqrt(g[0])), phi=float(phi), phi2=float(phi2), axes=tuple(axes))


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
    prior: TorsoPrior | None = None
    """The prior the s-updates used: the fitted one when a ``fit_prior`` was given, None when
    that fit found nothing to fit or was never made (no E-step: iterations 0), and s stayed at
    its start."""


def alternate_viterbi(problem: HmmProblem, decode: Callable[[HmmProblem], Decoded],
                      prior: TorsoPrior, iterations: int, s0: np.ndarray | None = None,
                      fit_prior: PriorFit | None = None) -> TorsoFit:
    """Joint MAP over (path, s) by block-coordinate ascent, starting from s = s0 (default 0).

    path <- decode(a_obs - s0); then up to ``iterations`` times: s <- argmax_s J(path, s), path <-
    decode(a_obs - s). Stops when a decode returns the previous path (then s is also unchanged:
    a fixed point). ``objective`` lists J after each half-step; it never decreases for an exact
    decoder (up to rounding; NaN where the lattice restarted, see ``_decoder_score``).
    ``fit_prior``: the prior is replaced, before the first s-update, by the one fitted to the
    first decode's residual (J is then the fitted prior's; its first entry is at s = s0).
    """
    n = problem.n_steps - 2
    s = np.zeros((n, 3)) if s0 is None else np.asarray(s0, dtype=float)
    current = problem if s0 is None else with_torso(problem, s)
    decoded = decode(current)
    if fit_prior is not None:
        prior = fit_prior(problem.accel[1:-1] - path_accel(problem.points, decoded.path, problem.dt))
        if prior is None:
            return TorsoFit(s=s, problem=current, objective=(float(decoded.score),), decoded=decoded)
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
    return TorsoFit(s=s, problem=current, objective=tuple(history), decoded=decoded, iterations=done,
                    prior=prior)


def em_then_viterbi(problem: HmmProblem, decode: Callable[[HmmProblem], Decoded], prior: TorsoPrior,
                    iterations: int, fit_prior: PriorFit | None = None) -> TorsoFit:
    """torso_mode='em' for the Viterbi: s from EM with the path marginalised (``em_smoother``,
    the MAP of p(s | a_obs)), then the joint ascent from that s. The hard alternation from s = 0
    stays at today's path in practice: the s fitted to a path's residual makes that path optimal
    again (docs/torso_model.md); the soft E-step does not lock onto one path."""
    em = em_smoother(problem, smoother_posterior_means, prior, iterations, fit_prior=fit_prior)
    if em.prior is None:  # a fit found nothing: today's decode
        decoded = decode(problem)
        return TorsoFit(s=em.s, problem=problem, objective=(float(decoded.score),), decoded=decoded)
    fit = alternate_viterbi(problem, decode, em.prior, iterations, s0=em.s)
    return dataclasses.replace(fit, iterations=em.iterations + fit.iterations)


def _decoder_score(problem: HmmProblem, decoded: Decoded) -> float:
    """The decoded path's score on ``problem``; NaN when the lattice restarted (the decoder's
    score then skips the transitions across each restart and is not the path's score)."""
    return path_score(problem, decoded.path) if not decoded.resets else float("nan")


def em_smoother(problem: HmmProblem, posterior_means: Callable[[HmmProblem], tuple[np.ndarray, float]],
                prior: TorsoPrior, iterations: int, tol: float = 1e-6,
                fit_prior: PriorFit | None = None) -> TorsoFit:
    """EM for the MAP of s with the path marginalised (the smoother's s-step).

    ``posterior_means(problem) -> ((T, 3) posterior mean elbow per step, log Z or NaN)`` is the
    E-step (a forward-backward pass). M-step: s <- solve with D2 of the posterior means (the
    posterior expectation of the arm's acceleration). ``objective`` lists log Z(s) + log p(s)
    before each M-step and after the last; it never decreases (EM). Stops when s moves by less
    than ``tol`` m/s^2 (max norm). ``fit_prior``: before the first M-step the prior is replaced
    by the one fitted to the first E-step's residual (then fixed; an empirical-Bayes choice of
    the prior, so the objective is that prior's); a fit that finds nothing, or none made
    (iterations 0), leaves s = 0 and returns ``prior`` None.
    """
    n = problem.n_steps - 2
    s = np.zeros((n, 3))
    current = problem
    history = []
    done = 0
    for _ in range(iterations):
        means, log_z = posterior_means(current)
        resid = problem.accel[1:-1] - path_accel(means, None, problem.dt)
        if fit_prior is not None and done == 0:
            prior = fit_prior(resid)
            if prior is None:
                return TorsoFit(s=s, problem=problem, objective=(float(log_z),))
        history.append(float(log_z) + torso_log_prior(s, prior))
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
    fitted = fit_prior is None or done > 0  # with iterations 0 no fit was made: no prior to report
    return TorsoFit(s=s, problem=current, objective=tuple(history), iterations=done,
                    prior=prior if fitted else None)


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
