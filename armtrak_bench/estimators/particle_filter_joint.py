"""Particle filter over the five joint angles and their rates: the high-dimensional formulation
the ArmTrak paper reports as failing to converge. This estimator exists to measure that.

State per particle: theta (5 angles, rad) and theta_dot (rad/s). One step k-1 -> k:

1. rates random-walk, theta_dot += N(0, rate_noise^2 dt) per angle; theta += theta_dot dt;
   angles leaving the range of motion are reflected back (and their rate reversed);
2. weight by the orientation likelihood, the geodesic angle between the particle's R_watch
   (forward kinematics) and the observed one, N(angle; 0, sigma_orient^2), and by the acceleration
   likelihood of the particle's elbow second difference against the observed elbow acceleration
   (eq. 13), N(.; a_obs[k-1], sigma_accel^2), as in the sphere filter;
3. estimate = weighted mean of the particles' elbow and wrist (forward kinematics);
4. resample (filterpy's schemes through particle_filter.resample, all draws from the rng) when
   the ESS falls below the threshold.

Posterior (docs/scoring.md): the weighted particles' elbows and their own wrists (forward
kinematics, not elbow + the observed forearm), thinned as in the sphere filter.

Initialisation (knob ``init``): 'uniform' draws the angles uniformly inside the range of motion
(the naive formulation); 'cloud' draws elbow directions from step 0's point cloud and inverts
them with the observed orientation (point_cloud.inverse_postures), so that every particle starts
consistent with the first orientation. The orientation likelihood is this filter's own soft cloud
(in posture space); with ``cloud_softness_deg`` > 0 'cloud' draws from the soft cloud's support
instead, and a direction without an in-range inverse posture takes its inverse postures moved to
the nearest end of each violated range (``clamp_into_range``), which the orientation likelihood then weighs.
Diagnostics in ``info``: resamples, the mean and minimum
ESS, and the median orientation error of the weighted-best particle (does the filter lock on?).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, forward_kinematics, in_range_of_motion
from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.arm.frames import angle_between_rotations_deg
from armtrak_bench.hmm.pipeline import CloudKnobs
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.types import PosteriorBuilder, Trace

from armtrak_bench.estimators.particle_filter import PfKnobs, effective_sample_size, normalise_log_weights, resample

INIT_MODES = ("cloud", "uniform")
_LO = np.radians(RANGE_OF_MOTION_DEG[:, 0])
_HI = np.radians(RANGE_OF_MOTION_DEG[:, 1])


def reflect_into_range(theta: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflect angles (P, 5) at the range-of-motion bounds, reversing the rate of reflected ones."""
    span = _HI - _LO
    x = np.mod(theta - _LO, 2 * span)  # a triangle wave of period 2 span
    flipped = x > span
    theta = _LO + np.where(flipped, 2 * span - x, x)
    return theta, np.where(flipped, -rate, rate)


def clamp_into_range(theta_deg: np.ndarray) -> np.ndarray:
    """Angles (..., 5), degrees, each moved to the nearer end (on the circle) of its range when
    outside it."""
    lo, hi = RANGE_OF_MOTION_DEG[:, 0], RANGE_OF_MOTION_DEG[:, 1]
    x = lo + np.mod(theta_deg - lo, 360.0)
    return np.where(x > hi, np.where(x - hi <= lo + 360.0 - x, hi, lo), x)


class _JointPfState(OnlineState):
    def __init__(self, est: "JointParticleFilter", trace: Trace, rng: np.random.Generator):
        self.est, self.rng, self.arm = est, rng, trace.arm
        self.obs = est.observations(trace)
        self.grid = est.grid_for(trace) if est.init == "cloud" else None
        self.info = {"resamples": 0, "min_ess": float(est.particles)}
        self.ess, self.best_err = [], []
        self.post = (PosteriorBuilder(len(self.obs.forearm), est.posterior_support, "systematic",
                                      wrist=True) if est.posterior_support else None)
        self.bandwidth_m = est.grid_spacing_cm / 100.0

    def _fk(self, theta):
        post = forward_kinematics(np.degrees(theta), self.arm)
        return post.elbow, post.wrist, post.r_watch

    def _init(self):
        est, rng, n = self.est, self.rng, self.est.particles
        theta = None
        if est.init == "cloud":
            from armtrak_bench.arm.point_cloud import inverse_postures

            mask = est.soft_clouds(self.grid, self.obs)[0][0]
            if mask.any():
                cand = inverse_postures(self.grid.directions[mask], self.obs.r_watch[0])  # (M, 4, 5)
                if est.cloud_softness_deg > 0:  # support directions with no in-range preimage
                    none = ~in_range_of_motion(cand).any(axis=1)
                    cand[none] = clamp_into_range(cand[none])
                cand = cand.reshape(-1, 5)
                cand = cand[in_range_of_motion(cand)]
                if len(cand):
                    theta = np.radians(cand[rng.integers(0, len(cand), n)])
                    theta = theta + rng.normal(0, np.radians(2.0), theta.shape)
        if theta is None:  # 'uniform', or an empty first cloud
            theta = _LO + (_HI - _LO) * rng.random((n, 5))
        self.theta, _ = reflect_into_range(theta, np.zeros_like(theta))
        self.rate = np.zeros((n, 5))
        self.e_cur, self.w_cur, r = self._fk(self.theta)
        self.e_prev = self.e_cur.copy()
        self.logw = self._orient_loglik(r, 0)

    def _orient_loglik(self, r, k):
        ang = np.radians(angle_between_rotations_deg(r, self.obs.r_watch[k][None]))
        return -ang**2 / (2 * np.radians(self.est.sigma_orient_deg) ** 2)

    def step(self, k: int):
        est = self.est
        if k == 0:
            self._init()
        else:
            dt = self.obs.dt
            self.rate = self.rate + self.rng.normal(0, est.rate_noise * np.sqrt(dt), self.rate.shape)
            self.theta, self.rate = reflect_into_range(self.theta + self.rate * dt, self.rate)
            e_new, w_new, r = self._fk(self.theta)
            self.logw = self.logw + self._orient_loglik(r, k)
            a = self.obs.elbow_accel[k - 1]
            if np.all(np.isfinite(a)):
                resid = (e_new - 2 * self.e_cur + self.e_prev) / dt**2 - a
                self.logw -= np.einsum("ij,ij->i", resid, resid) / (2 * est.sigma_accel**2)
            self.e_prev, self.e_cur, self.w_cur = self.e_cur, e_new, w_new
        w = normalise_log_weights(self.logw)
        elbow, wrist = w @ self.e_cur, w @ self.w_cur
        if self.post is not None:
            self.post.set(k, self.e_cur, w, self.w_cur)
        best = int(np.argmax(w))
        r_best = forward_kinematics(np.degrees(self.theta[best]), self.arm).r_watch
        self.best_err.append(float(angle_between_rotations_deg(r_best, self.obs.r_watch[k])))
        ess = effective_sample_size(w)
        self.ess.append(ess)
        self.info["min_ess"] = min(self.info["min_ess"], ess)
        if ess < est.ess_threshold * est.particles:
            idx = resample(est.resampling, w, self.rng)
            self.theta, self.rate = self.theta[idx], self.rate[idx]
            self.e_prev, self.e_cur, self.w_cur = self.e_prev[idx], self.e_cur[idx], self.w_cur[idx]
            self.logw = np.zeros(est.particles)
            self.info["resamples"] += 1
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return [(k, elbow, wrist)]

    def flush(self):
        self.info["mean_ess"] = float(np.mean(self.ess)) if self.ess else float("nan")
        self.info["best_orient_err_deg_median"] = float(np.median(self.best_err)) if self.best_err else float("nan")
        return []

    def posterior(self):
        return None if self.post is None else self.post.build("particles", self.bandwidth_m)


@dataclass(frozen=True)
class JointParticleFilter(PfKnobs, CloudKnobs, OnlineEstimator):
    """Particle filter over (theta1..theta5, rates); zero latency."""

    name: ClassVar[str] = "particle_filter_joint"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test

    rate_noise: float = 3.0
    """Random-walk intensity of the joint rates, rad/s per sqrt(s)."""
    sigma_orient_deg: float = 5.0
    """Std of the orientation likelihood, degrees (raise it with the orientation source's error)."""
    init: str = "cloud"
    """'cloud' (particles consistent with the first orientation) or 'uniform' (range of motion)."""

    def __post_init__(self):
        CloudKnobs.__post_init__(self)
        self._check_pf()
        self._require("rate_noise", np.isfinite(self.rate_noise) and self.rate_noise >= 0, ">= 0")
        self._require("sigma_orient_deg", np.isfinite(self.sigma_orient_deg) and self.sigma_orient_deg > 0,
                      "> 0 degrees")
        self._require("init", self.init in INIT_MODES, f"one of {', '.join(INIT_MODES)}")

    def output_times(self, trace: Trace) -> np.ndarray:
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> _JointPfState:
        return _JointPfState(self, trace, rng)
