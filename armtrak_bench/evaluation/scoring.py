"""Probabilistic scores of an estimator's posterior (issue 17; docs/scoring.md).

An estimator that returns a :class:`~armtrak_bench.types.Posterior` (weighted support points x_i,
weights w_i per output step) is scored per step against the true elbow and wrist y, and around
its own point estimate c (the elbow or wrist it reports):

- energy score (multivariate CRPS), cm, lower is better:
  ES = sum_i w_i |x_i - y| - 1/2 sum_ij w_i w_j |x_i - x_j|;
- log score, nats, lower is better: -log of the Gaussian kernel density
  p(y) = sum_i w_i N(y; x_i, h^2 I_3), positions in cm, h = the posterior's ``bandwidth_m``
  (the estimator's grid spacing: the support is a grid, or particles on the grid's scale);
- coverage of the alpha credible region, the ball around c holding mass alpha of the support:
  radius r_alpha = min {r : sum_i w_i [|x_i - c| <= r] >= alpha}; the step is covered when
  |y - c| <= r_alpha, i.e. when u = sum_i w_i [|x_i - c| < |y - c|] < alpha, so u per step gives
  the coverage at every level at once (a calibrated posterior has coverage = alpha);
- sharpness: r_50 and r_90, cm;
- spread: the posterior's predicted distance of the truth from c, sum_i w_i |x_i - c|, cm, and
  the calibration ratio (mean error) / (mean spread): 1 calibrated, > 1 over-confident.

Estimators without a posterior get NaN for every score (never 0). ``python -m
armtrak_bench.commands.scoring`` runs estimators on a dataset and draws the calibration and spread-vs-error
figures; ``--fit-temperature`` fits the smoother's posterior_temperature on training users and
checks it on held-out users.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from armtrak_bench.types import Posterior

CM_PER_M = 100.0
COVERAGE_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
"""Nominal levels of the pooled coverage curve (the calibration figure)."""
JOINTS = ("elbow", "wrist")


@njit(cache=True)
def _energy_terms(x, w, y):
    """(E|X - y|, E|X - X'|) per step for support x (K, S, 3), weights w (K, S), truth y (K, 3).
    Zero-weight (padding) points are skipped; the pair sum uses symmetry (i < j, doubled)."""
    k_steps, s = w.shape
    e1 = np.zeros(k_steps)
    e2 = np.zeros(k_steps)
    for k in range(k_steps):
        a = 0.0
        b = 0.0
        for i in range(s):
            wi = w[k, i]
            if wi == 0.0:
                continue
            dx = x[k, i, 0] - y[k, 0]
            dy = x[k, i, 1] - y[k, 1]
            dz = x[k, i, 2] - y[k, 2]
            a += wi * math.sqrt(dx * dx + dy * dy + dz * dz)
            for j in range(i + 1, s):
                wj = w[k, j]
                if wj == 0.0:
                    continue
                dx = x[k, i, 0] - x[k, j, 0]
                dy = x[k, i, 1] - x[k, j, 1]
                dz = x[k, i, 2] - x[k, j, 2]
                b += 2.0 * wi * wj * math.sqrt(dx * dx + dy * dy + dz * dz)
        e1[k] = a
        e2[k] = b
    return e1, e2


def energy_score(points: np.ndarray, weights: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(K,) energy score of weighted support (K, S, d<=3) against truth (K, 3), in the points' unit."""
    x = np.ascontiguousarray(points, dtype=np.float64)
    w = np.ascontiguousarray(weights, dtype=np.float64)
    e1, e2 = _energy_terms(x, w, np.ascontiguousarray(truth, dtype=np.float64))
    return e1 - 0.5 * e2


def log_score(points: np.ndarray, weights: np.ndarray, truth: np.ndarray, bandwidth: float) -> np.ndarray:
    """(K,) -log sum_i w_i N(y; x_i, h^2 I_3): negative log density of the Gaussian KDE at the
    truth, in nats per cubic unit of the points (cm^3 when the points are in cm)."""
    d2 = np.sum((np.asarray(points, float) - np.asarray(truth, float)[:, None, :]) ** 2, axis=2)
    with np.errstate(divide="ignore"):
        lw = np.log(np.asarray(weights, float))
    z = lw - d2 / (2.0 * bandwidth**2)
    m = np.max(z, axis=1, keepdims=True)
    lse = m[:, 0] + np.log(np.sum(np.exp(z - m), axis=1))
    return -(lse - 1.5 * np.log(2.0 * np.pi * bandwidth**2))


def mass_inside(dist: np.ndarray, weights: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(K,) support mass strictly closer to the centre than radius (K,): u of the module doc."""
    return np.sum(np.where(dist < radius[:, None], weights, 0.0), axis=1)


def credible_radius(dist: np.ndarray, weights: np.ndarray, level: float) -> np.ndarray:
    """(K,) smallest r with support mass within distance r of the centre >= level."""
    order = np.argsort(dist, axis=1, kind="stable")
    d = np.take_along_axis(dist, order, axis=1)
    cw = np.cumsum(np.take_along_axis(weights, order, axis=1), axis=1)
    # float32 weights sum to 1 only to ~1e-7: a level of 1 must not fall off the end.
    j = np.minimum(np.sum(cw < level - 1e-6, axis=1), d.shape[1] - 1)
    return d[np.arange(d.shape[0]), j]


@dataclass(frozen=True)
class StepScores:
    """Per-step scores of one joint (cm, nats); see the module doc."""

    energy_cm: np.ndarray
    log_score: np.ndarray
    u: np.ndarray
    """Support mass strictly closer to the estimate than the truth: covered at alpha iff u < alpha."""
    radius50_cm: np.ndarray
    radius90_cm: np.ndarray
    spread_cm: np.ndarray
    error_cm: np.ndarray

    @staticmethod
    def empty(n: int) -> "StepScores":
        nan = np.full(n, np.nan)
        return StepScores(nan, nan, nan, nan, nan, nan, nan)


def score_joint(points_m: np.ndarray, weights: np.ndarray, center_m: np.ndarray, truth_m: np.ndarray,
                bandwidth_m: float) -> StepScores:
    """Scores of one joint's support (K, S, 3) m around estimates center (K, 3) against truth (K, 3)."""
    x = np.asarray(points_m, dtype=np.float64) * CM_PER_M
    w = np.asarray(weights, dtype=np.float64)
    c = np.asarray(center_m, dtype=np.float64) * CM_PER_M
    y = np.asarray(truth_m, dtype=np.float64) * CM_PER_M
    dist = np.linalg.norm(x - c[:, None, :], axis=2)
    err = np.linalg.norm(y - c, axis=1)
    return StepScores(
        energy_cm=energy_score(x, w, y),
        log_score=log_score(x, w, y, bandwidth_m * CM_PER_M),
        u=mass_inside(dist, w, err),
        radius50_cm=credible_radius(dist, w, 0.5),
        radius90_cm=credible_radius(dist, w, 0.9),
        spread_cm=np.sum(w * dist, axis=1),
        error_cm=err,
    )


def score_posterior(posterior: Posterior | None, elbow_est: np.ndarray, wrist_est: np.ndarray,
                    elbow_true: np.ndarray, wrist_true: np.ndarray, keep=slice(None)
                    ) -> dict[str, StepScores]:
    """{'elbow': StepScores, 'wrist': StepScores} of the steps ``keep`` (NaN without a posterior)."""
    n = len(np.asarray(elbow_true))
    if posterior is None:
        return {j: StepScores.empty(n) for j in JOINTS}
    w = posterior.weight[keep]
    return {
        "elbow": score_joint(posterior.elbow[keep], w, elbow_est, elbow_true, posterior.bandwidth_m),
        "wrist": score_joint(posterior.wrist()[keep], w, wrist_est, wrist_true, posterior.bandwidth_m),
    }


def summarise(scores: dict[str, StepScores], levels=(0.5, 0.9)) -> dict[str, float]:
    """Scores pooled over the steps given: means, coverage at ``levels``, calibration ratio."""
    out: dict[str, float] = {}
    for j in JOINTS:
        s = scores[j]
        if s.u.size == 0 or np.all(np.isnan(s.u)):
            nan = float("nan")
            vals = dict(energy_cm=nan, logscore=nan, radius50_cm=nan, radius90_cm=nan, spread_cm=nan,
                        calib_ratio=nan, **{f"cov{round(100 * a):02d}": nan for a in levels})
        else:
            spread = float(np.mean(s.spread_cm))
            vals = dict(energy_cm=float(np.mean(s.energy_cm)), logscore=float(np.mean(s.log_score)),
                        radius50_cm=float(np.mean(s.radius50_cm)), radius90_cm=float(np.mean(s.radius90_cm)),
                        spread_cm=spread,
                        calib_ratio=float(np.mean(s.error_cm) / spread) if spread > 0 else float("inf"),
                        **{f"cov{round(100 * a):02d}": float(np.mean(s.u < a)) for a in levels})
        out.update({f"{j}_{k}": v for k, v in vals.items()})
    return out


def concat(parts: list[dict[str, StepScores]]) -> dict[str, StepScores]:
    """The step scores of several traces, pooled."""
    return {j: StepScores(*[np.concatenate([getattr(p[j], f) for p in parts]) if parts else np.zeros(0)
                            for f in StepScores.__dataclass_fields__]) for j in JOINTS}


# ---------------------------------------------------------------------------------------------
# The temperature fit of the smoother's posterior on training users.

def fit_temperature(runs_by_t: dict, users: list, train: set, level_weight=(0.5, 0.9)) -> dict:
    """Pick the temperature whose pooled coverage on the training users is closest to nominal
    (sum of |coverage - alpha| at 50% and 90%); report it on the held-out users."""
    def cov(rs, keep_users):
        sel = [r for r, u in zip(rs, users) if u in keep_users]
        return summarise(concat([r.scores for r in sel]), level_weight)

    test = set(users) - train
    table = {}
    for temp, rs in runs_by_t.items():
        table[temp] = {"train": cov(rs, train), "test": cov(rs, test)}

    def loss(s):
        return sum(abs(s[f"elbow_cov{round(100 * a):02d}"] - a) for a in level_weight)

    best = min(table, key=lambda t: loss(table[t]["train"]))
    return {"best_temperature": best, "train_users": sorted(map(str, train)),
            "test_users": sorted(map(str, test)), "table": table}
