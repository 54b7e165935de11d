"""Averaging, the paper's real-time estimator (section 4.2, eq. 22-23).

At each output step k the elbow is the weighted mean of the elbow points of the step's point
cloud C_k,

    elbow_k = sum_{n in C_k} w_n p_n / sum_{n in C_k} w_n          (eq. 22)
    wrist_k = elbow_k + R_watch,k (l_f, 0, 0)                        (eq. 23, the static shift)

with uniform weights (the cloud's centroid) unless a posture prior is set, whose density gives
the weights w_n = exp(log_prior_n) (issue 4), and with a soft cloud (``cloud_softness_deg`` > 0,
docs/point_clouds.md) C_k is the soft cloud's support and the weights are also multiplied by its
membership, w_kn = exp(log_prior_n + log_membership_kn). The mean of points on a sphere lies inside it;
eq. 22 keeps it there, and so do we by default: the mean is the estimate that minimises the
expected squared error under a posterior spread over the cloud, and projecting it onto the sphere
(knob ``project_to_sphere``) trades that for a consistent upper-arm length.

Online, zero latency: the estimate of step k uses only the orientation at step k. A step whose
cloud is empty (an orientation outside the range of motion, e.g. from orientation error) repeats
the previous estimate's elbow (the centroid of the whole grid at the first step); such steps are
counted in ``info['empty_steps']``.

Posterior (docs/scoring.md, kind 'cloud'): the step's cloud points with the eq. 22 weights (thinned
systematically to ``posterior_support`` points; an empty step repeats the previous step's support, the
whole weighted grid at the first step), the distribution whose mean eq. 22 is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.hmm.pipeline import CloudKnobs
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.types import PosteriorBuilder, Trace, check_support_knob


def weighted_centroids(points: np.ndarray, masks: np.ndarray, weights: np.ndarray | None = None
                       ) -> np.ndarray:
    """(T, 3) weighted means of points (N, 3) over each mask (T, N), weights (N,) or per step
    (T, N); NaN rows for empty masks (or masks whose weights are all zero)."""
    w = masks.astype(float) if weights is None else masks * np.asarray(weights, dtype=float)
    total = w.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (w @ points) / total


class _AveragingState(OnlineState):
    def __init__(self, elbow_raw: np.ndarray, fallback: np.ndarray, forearm: np.ndarray,
                 radius: float, project: bool, support=None):
        self.elbow_raw, self.forearm = elbow_raw, forearm
        self.radius, self.project = radius, project
        self.last = fallback
        self.info = {"empty_steps": 0}
        # support: (points, masks, weights or None, cap, bandwidth_m, prior weights or None), or
        # None for no posterior; weights are (N,) or, with a soft cloud, per step (T, N).
        self.support = support
        self.post = PosteriorBuilder(len(forearm), support[3], "systematic") if support else None

    def _posterior_row(self, k: int, empty: bool) -> None:
        points, masks, weights, _, _, prior = self.support
        if empty and k > 0:
            self.post.copy_row(k, k - 1)
            return
        sel = masks[k] if not empty else np.ones(points.shape[0], bool)
        # An empty step falls back to the whole grid under the prior alone (as eq. 22 does).
        row = prior if weights is None or empty else (weights[k] if weights.ndim == 2 else weights)
        w = np.ones(int(sel.sum())) if row is None else row[sel]
        if not (w.sum() > 0):  # eq. 22 fell back too (zero prior mass): the whole grid
            sel = np.ones(points.shape[0], bool)
            w = np.ones(points.shape[0]) if prior is None else prior
        self.post.set(k, points[sel], w)

    def posterior(self):
        if self.post is None:
            return None
        return self.post.build("cloud", self.support[4], forearm=self.forearm)

    def step(self, k):
        e = self.elbow_raw[k]
        if self.post is not None:
            self._posterior_row(k, bool(np.isnan(e).any()))
        if np.isnan(e).any():
            self.info["empty_steps"] += 1
            e = self.last
        elif self.project:
            n = np.linalg.norm(e)
            e = e * (self.radius / n) if n > 1e-12 else e
        self.last = e
        return [(k, e, e + self.forearm[k])]

    def flush(self):
        return []


@dataclass(frozen=True)
class Averaging(CloudKnobs, OnlineEstimator):
    """Weighted mean of each step's point cloud; wrist by the static forearm shift (eq. 22-23)."""

    name: ClassVar[str] = "averaging"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test

    project_to_sphere: bool = False
    """Scale each mean onto the upper-arm sphere (False: the plain mean of eq. 22)."""
    posterior_support: int = 256
    """Cloud points kept per step in the posterior (systematic thinning: a cloud of equal weights
    keeps evenly spaced points, not its first ones); 0: none."""

    def __post_init__(self):
        CloudKnobs.__post_init__(self)
        self._require("project_to_sphere", isinstance(self.project_to_sphere, bool), "true or false")
        check_support_knob(self)

    def output_times(self, trace: Trace) -> np.ndarray:
        # The same step times as observation.step_observations.
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> _AveragingState:
        grid = self.grid_for(trace)
        obs = self.observations(trace)
        # step k's mask (and soft membership) depends on the orientation at t_k only
        masks, soft = self.soft_clouds(grid, obs)
        lp = self.log_prior(grid)
        weights = None if lp is None else np.exp(lp - np.max(lp[np.isfinite(lp)], initial=0.0))
        points = grid.points(trace.arm.upper_arm)
        fallback = weighted_centroids(points, np.ones((1, grid.n), bool), weights)[0]
        prior_weights = weights
        if soft is not None:  # membership in (0, 1] on the support, 0 off it
            member = np.exp(soft)
            weights = member if weights is None else member * weights[None, :]
        elbow = weighted_centroids(points, masks, weights)
        support = ((points, masks, weights, self.posterior_support, self.grid_spacing_cm / 100.0,
                    prior_weights) if self.posterior_support else None)
        return _AveragingState(elbow, fallback, obs.forearm, trace.arm.upper_arm,
                               self.project_to_sphere, support)
