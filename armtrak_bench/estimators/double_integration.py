"""Double integration, the paper's section 2.3 baseline: what happens without the arm model.

Orientation by integrating the gyroscope from the torso view's first orientation, the
accelerometer rotated into TCS with gravity removed, and the acceleration integrated twice at
the IMU rate, starting at rest. The wrist position is the result; the elbow is the wrist minus
the forearm vector of the integrated orientation (eq. 7). Nothing pulls the estimate back: an
accelerometer offset b grows as b t^2 / 2 (0.2 m/s^2 is 360 m after a minute) and a gyro offset
tilts gravity into the horizontal acceleration, so the error diverges. That is the point of the
baseline (the paper: over 100 m within a minute).

Start posture: the wrist at the centroid of the elbow cloud of the first orientation plus the
forearm vector; the estimator never sees the true position.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.errors import DataError
from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.arm.frames import GRAVITY
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.arm.sphere_grid import make_elbow_grid
from armtrak_bench.types import Estimates, Trace


def integrate_gyro(t: np.ndarray, gyro: np.ndarray, r0: Rotation) -> Rotation:
    """Body-frame rates (N, 3) at times t (N,) -> orientations R(t) with R(t[0]) = r0.

    R[i+1] = R[i] exp(h_i w[i]): sample i is the body rate over [t_i, t_{i+1}], the convention of
    ``armtrak_bench.simulation.imu`` (which makes this exact on simulated data; for a gyro that reports
    instantaneous rates it lags by half a sample). The product of increments is an inclusive
    prefix scan (Hillis-Steele, log2 N vectorised compositions) instead of a Python loop.
    """
    h = np.diff(t)[:, None]
    inc = Rotation.from_rotvec(gyro[:-1] * h).as_quat()
    prefix = inc.copy()
    shift = 1
    while shift < len(prefix):
        # prefix[i] <- prefix[i - shift] * prefix[i]: earlier increments on the left.
        prefix[shift:] = (Rotation.from_quat(prefix[:-shift]) * Rotation.from_quat(prefix[shift:])).as_quat()
        shift *= 2
    rest = r0 * Rotation.from_quat(prefix) if len(prefix) else None
    quats = [r0.as_quat()[None, :]] + ([rest.as_quat()] if rest is not None else [])
    return Rotation.from_quat(np.concatenate(quats))


def integrate_position(t: np.ndarray, accel: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """Trapezoidal double integration of accelerations (N, 3) from position p0, at rest."""
    h = np.diff(t)[:, None]
    v = np.zeros_like(accel)
    v[1:] = np.cumsum(0.5 * (accel[:-1] + accel[1:]) * h, axis=0)
    p = np.empty_like(accel)
    p[0] = p0
    p[1:] = p0 + np.cumsum(0.5 * (v[:-1] + v[1:]) * h, axis=0)
    return p


def start_elbow(r0: np.ndarray, upper_arm_m: float, spacing_cm: float) -> np.ndarray:
    """Centroid of the exact elbow cloud of orientation r0 (3, 3), on the upper-arm sphere;
    the hanging arm if the cloud is empty (an orientation outside the range of motion)."""
    from armtrak_bench.arm.point_cloud import exact_cloud

    grid = make_elbow_grid(spacing_cm=spacing_cm, upper_arm_m=upper_arm_m)
    mask = np.asarray(exact_cloud(grid, r0[None], 0.0))[0]
    if not mask.any():
        return np.array([0.0, 0.0, -upper_arm_m])
    c = grid.directions[mask].mean(axis=0)
    norm = np.linalg.norm(c)
    u = c / norm if norm > 1e-9 else grid.directions[mask][0]
    return upper_arm_m * u


class _Replay(OnlineState):
    """Integration is causal (the estimate at t uses samples up to t), so the whole track is
    computed at start and replayed one output step at a time."""

    def __init__(self, elbow: np.ndarray, wrist: np.ndarray, info: dict):
        self.elbow, self.wrist, self.info = elbow, wrist, info

    def step(self, k):
        return [(k, self.elbow[k], self.wrist[k])]

    def flush(self):
        return []


@dataclass(frozen=True)
class DoubleIntegration(OnlineEstimator):
    """Gyro-integrated orientation, gravity removed, acceleration integrated twice (diverges)."""

    name: ClassVar[str] = "double_integration"
    test_settings: ClassVar[dict] = {"start_spacing_cm": 8.0}  # cheap: conformance test
    resolution_knobs: ClassVar[tuple[str, ...]] = ("start_spacing_cm",)

    output_dt_s: float = 0.2
    """Seconds between output estimates (integration itself runs at the IMU rate); 0.2 matches
    the cloud estimators so that tables compare errors at the same times."""
    start_spacing_cm: float = 4.0
    """Grid spacing of the cloud whose centroid gives the start posture, cm."""

    def __post_init__(self):
        self._require("output_dt_s", isinstance(self.output_dt_s, (int, float))
                      and np.isfinite(self.output_dt_s) and 0.001 <= self.output_dt_s <= 10,
                      "a number of seconds in [0.001, 10]")
        self._require("start_spacing_cm", isinstance(self.start_spacing_cm, (int, float))
                      and np.isfinite(self.start_spacing_cm) and 0.5 <= self.start_spacing_cm <= 30,
                      "a spacing in cm in [0.5, 30]")

    def output_times(self, trace: Trace) -> np.ndarray:
        t = trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.output_dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> _Replay:
        if trace.torso is None:
            raise DataError(f"trace '{trace.trace_id}'", "torso", "has no torso view",
                            "attach the orientation source's view (the runner does)")
        t = np.array(trace.accel.t)
        if len(t) < 2:
            raise DataError(f"trace '{trace.trace_id}'", "accel", "has fewer than 2 samples",
                            "use a longer trace")
        # Gyro on the accelerometer's time base (linear interpolation; the streams share a rate).
        g = trace.gyro
        gyro = np.stack([np.interp(t, g.t, g.data[:, j]) for j in range(3)], axis=1)
        r0 = Slerp(trace.torso.t, Rotation.from_quat(np.array(trace.torso.quat_watch)))(
            np.clip(t[0], trace.torso.t[0], trace.torso.t[-1]))
        rot = integrate_gyro(t, gyro, r0)
        lin = rot.apply(np.array(trace.accel.data)) + GRAVITY
        r0m = r0.as_matrix()
        wrist0 = start_elbow(r0m, trace.arm.upper_arm, self.start_spacing_cm) + trace.arm.forearm * r0m[:, 0]
        wrist = integrate_position(t, lin, wrist0)
        times = self.output_times(trace)
        w_out = np.stack([np.interp(times, t, wrist[:, j]) for j in range(3)], axis=1)
        r_out = Slerp(t, rot)(times).as_matrix()
        elbow = w_out - trace.arm.forearm * r_out[:, :, 0]
        return _Replay(elbow, w_out, {})
