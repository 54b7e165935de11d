"""The torso frame's rotation in eq. 13's observation (issue 14 item 1; docs/torso_model.md,
"The torso frame's rotation").

The HMM compares the observed elbow acceleration in the torso frame (TCS) with the second
difference of the elbow's TCS path. When the torso turns, the TCS rotates against the inertial
frame with angular velocity w(t), and a point p(t) given in TCS coordinates (origin the shoulder)
has the inertial acceleration, in TCS coordinates,

    R^T a_inertial = p'' + 2 w x p' + w' x p + w x (w x p) + R^T a_shoulder,

(w in TCS coordinates, R = R_world_from_tcs). The watch measures the left side at the wrist, so
eq. 13's observation carries the frame terms ``frame_acceleration(w, w', p, p')`` of the WRIST
track besides the arm's own p''. On the motion-capture clips they are about half of the
horizontal residual (docs/torso_model.md measures them).

Two pieces of it are known to an estimator:

- w: the gyro gives the watch's inertial angular velocity in the watch frame, the torso view
  gives R_watch in TCS, whose own rate is the watch's rate relative to the TCS; the difference,
  turned into TCS, is the TCS's rate (``tcs_angular_velocity``). A view whose TCS does not turn
  (the complementary filter's, whose facing is fixed) gives w close to 0, and the correction
  vanishes by itself.
- p, p': the wrist track is what the estimator estimates. The correction is therefore a plug-in
  (``frame_corrected_trace``): a first pass without it, the frame terms of its wrist track
  subtracted from the view's acceleration, the estimator again on the corrected view, as many
  passes as asked. Each pass is an exact decode of an ordinary problem: no decoder changes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import DataError
from armtrak_bench.types import Estimates, SensorStream, Trace, TorsoView


def frame_acceleration(omega: np.ndarray, omega_dot: np.ndarray, p: np.ndarray,
                       p_dot: np.ndarray) -> np.ndarray:
    """(N, 3) the rotating frame's terms 2 w x p' + w' x p + w x (w x p) (Coriolis, Euler,
    centripetal), every argument (N, 3) in the rotating frame's coordinates."""
    return (2.0 * np.cross(omega, p_dot) + np.cross(omega_dot, p)
            + np.cross(omega, np.cross(omega, p)))


def tcs_angular_velocity(torso: TorsoView, gyro: SensorStream) -> np.ndarray:
    """(N, 3) the TCS's angular velocity against the inertial frame, TCS coordinates, rad/s, at
    the view's times: R_watch (gyro - w_rel), with w_rel the watch's rate relative to the TCS in
    watch coordinates (central differences of the view's orientation; one-sided at the ends)."""
    t = torso.t
    r = Rotation.from_quat(torso.quat_watch)
    g = np.stack([np.interp(t, gyro.t, gyro.data[:, i]) for i in range(3)], axis=1)
    rel = np.empty_like(g)
    step = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(t)[:, None]
    rel[1:-1] = 0.5 * (step[:-1] + step[1:])
    rel[0], rel[-1] = step[0], step[-1]
    return r.apply(g - rel)


def frame_terms_of_track(torso: TorsoView, gyro: SensorStream, track_t: np.ndarray,
                         wrist: np.ndarray) -> np.ndarray:
    """(N, 3) the frame terms at the view's times for a wrist track (track_t, wrist) in TCS: a
    cubic spline through the track gives p and p' (held at its ends outside it)."""
    keep = np.isfinite(wrist).all(axis=1)
    tt, ww = np.asarray(track_t, float)[keep], np.asarray(wrist, float)[keep]
    if len(tt) < 4:
        raise DataError(f"torso view '{torso.source}'", "wrist", f"has {len(tt)} finite estimates, "
                        "too few for the frame correction's spline (4 or more)",
                        "use a longer trace or set estimator.frame_rotation_passes=0")
    spline = CubicSpline(tt, ww, axis=0)
    t = np.clip(torso.t, tt[0], tt[-1])
    omega = tcs_angular_velocity(torso, gyro)
    omega_dot = np.gradient(omega, torso.t, axis=0)
    return frame_acceleration(omega, omega_dot, spline(t), spline(t, 1))


def frame_corrected_trace(estimate, trace: Trace, passes: int) -> tuple[Trace, dict]:
    """The trace whose torso view's acceleration has the frame terms of the wrist track removed,
    after ``passes`` rounds of ``estimate(trace) -> Estimates`` (the estimator without the
    correction), each on the previous round's corrected view; and diagnostics (the rms of the
    last correction, m/s^2)."""
    if trace.torso is None:
        raise DataError(f"trace '{trace.trace_id}'", "torso", "has no torso view",
                        "run estimators through the runner, which attaches one")
    view = trace.torso
    current = trace
    correction = np.zeros_like(view.accel)
    for _ in range(passes):
        est: Estimates = estimate(current)
        correction = frame_terms_of_track(view, trace.gyro, est.t, est.wrist)
        current = trace.with_torso(dataclasses.replace(view, accel=view.accel - correction))
    return current, {"frame_rotation_passes": int(passes),
                     "frame_correction_rms": float(np.sqrt(np.mean(correction**2)))}
