"""Averaging, the paper's real-time estimator (section 4.2, eq. 22-23).

At each output step k the elbow is the weighted mean of the elbow points of the step's point
cloud C_k,

    elbow_k = sum_{n in C_k} w_n p_n / sum_{n in C_k} w_n          (eq. 22)
    wrist_k = elbow_k + R_watch,k (l_f, 0, 0)                        (eq. 23, the static shift)

with uniform weights (the cloud's centroid) unless a posture prior is set, whose density gives
the weights w_n = exp(log_prior_n) (issue 4). The mean of points on a sphere lies inside it;
eq. 22 keeps it there, and so do we by default: the mean is the estimate that minimises the
expected squared error under a posterior spread over the cloud, and projecting it onto the sphere
(knob ``project_to_sphere``) trades that for a consistent upper-arm length.

Online, zero latency: the estimate of step k uses only the orientation at step k. A step whose
cloud is empty (an orientation outside the range of motion, e.g. from orientation error) repeats
the previous estimate's elbow (the centroid of the whole grid at the first step); such steps are
counted in ``info['empty_steps']``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.hmm_pipeline import CloudKnobs
from armtrak_bench.observation import step_times
from armtrak_bench.types import Trace


def weighted_centroids(points: np.ndarray, masks: np.ndarray, weights: np.ndarray | None = None
                       ) -> np.ndarray:
    """(T, 3) weighted means of points (N, 3) over each mask (T, N); NaN rows for empty masks
    (or masks whose weights are all zero)."""
    w = masks.astype(float) if weights is None else masks * np.asarray(weights, dtype=float)[None, :]
    total = w.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (w @ points) / total


class _AveragingState(OnlineState):
    def __init__(self, elbow_raw: np.ndarray, fallback: np.ndarray, forearm: np.ndarray,
                 radius: float, project: bool):
        self.elbow_raw, self.forearm = elbow_raw, forearm
        self.radius, self.project = radius, project
        self.last = fallback
        self.info = {"empty_steps": 0}

    def step(self, k):
        e = self.elbow_raw[k]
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

    project_to_sphere: bool = False
    """Scale each mean onto the upper-arm sphere (False: the plain mean of eq. 22)."""

    def __post_init__(self):
        CloudKnobs.__post_init__(self)
        self._require("project_to_sphere", isinstance(self.project_to_sphere, bool), "true or false")

    def output_times(self, trace: Trace) -> np.ndarray:
        # The same step times as observation.step_observations.
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> _AveragingState:
        grid = self.grid_for(trace)
        obs = self.observations(trace)
        masks = self.clouds(grid, obs)  # step k's mask depends on the orientation at t_k only
        lp = self.log_prior(grid)
        weights = None if lp is None else np.exp(lp - np.max(lp[np.isfinite(lp)], initial=0.0))
        points = grid.points(trace.arm.upper_arm)
        elbow = weighted_centroids(points, masks, weights)
        fallback = weighted_centroids(points, np.ones((1, grid.n), bool), weights)[0]
        return _AveragingState(elbow, fallback, obs.forearm, trace.arm.upper_arm,
                               self.project_to_sphere)
