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
  turned into TCS, is the TCS's rate (``tcs_angular_velocity``). The TCS is upright (yaw only,
  docs/conventions.md sec. 2), so only its vertical component is kept: the others are the
  estimate's error. A view whose TCS does not turn (the complementary filter's, whose facing fix
  is held) gives w near 0 and a small correction.
- p: the wrist track is what the estimator estimates. The correction is therefore a plug-in
  (``frame_corrected_trace``): a first pass without it, the frame terms of its wrist track
  subtracted from the view's acceleration, the estimator again on the corrected view, as many
  passes as asked. Each pass is an exact decode of an ordinary problem: no decoder changes.
  The plug-in keeps the Euler and centripetal terms, which need the track's position only, and
  leaves out the Coriolis term 2 w x p' of the estimated track: with it the residual is smaller
  but the decode worse, most of all the p90 (docs/torso_model.md measures both; why is not
  measured).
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
    watch coordinates, then only its vertical component (the TCS is upright: w = psi' z).

    w_rel is the forward difference log(Q_k^T Q_{k+1}) / dt of the view's orientation Q (the
    last sample repeats the one before), the convention of the project's gyro synthesis
    (``simulation.imu.ideal_angular_rate``), so that a view and a gyro of the same motion cancel
    sample by sample."""
    r = Rotation.from_quat(torso.quat_watch)
    step = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(torso.t)[:, None]
    rel = np.vstack([step, step[-1:]])
    # the gyro at the view's times (orientation.sources.resample_stream does the same, but hmm/
    # sits below orientation/ in the layers: pyproject.toml [tool.importlinter])
    g = np.stack([np.interp(torso.t, gyro.t, gyro.data[:, i]) for i in range(3)], axis=1)
    omega = r.apply(g - rel)
    omega[:, :2] = 0.0
    return omega


def frame_terms_of_track(omega: np.ndarray, omega_dot: np.ndarray, t: np.ndarray,
                         track_t: np.ndarray, wrist: np.ndarray, where: str,
                         coriolis: bool = False) -> np.ndarray:
    """(N, 3) the frame terms at times t (where omega, omega_dot are given) of a wrist track
    (track_t, wrist) in TCS, through a cubic spline of the track (t clipped to its span);
    ``coriolis`` adds 2 w x p' (the plug-in leaves it out: module docstring)."""
    keep = np.isfinite(wrist).all(axis=1)
    tt, ww = np.asarray(track_t, float)[keep], np.asarray(wrist, float)[keep]
    if len(tt) < 4:
        raise DataError(where, "frame_rotation_passes", f"the wrist track has {len(tt)} finite "
                        "estimates, too few for the correction's spline (4 or more)",
                        "use a longer trace or set estimator.frame_rotation_passes=0")
    spline = CubicSpline(tt, ww, axis=0)
    tc = np.clip(t, tt[0], tt[-1])
    p_dot = spline(tc, 1) if coriolis else np.zeros((len(tc), 3))
    return frame_acceleration(omega, omega_dot, spline(tc), p_dot)


def frame_corrected_trace(estimate, trace: Trace, passes: int, where: str,
                          coriolis: bool = False) -> tuple[Trace, dict]:
    """The trace whose torso view's acceleration has the frame terms of the wrist track removed,
    after ``passes`` rounds of ``estimate(trace) -> Estimates`` (the estimator without the
    correction), each correcting the RAW view with the previous round's track; and diagnostics
    (the rms of the last correction, m/s^2). ``where`` names the estimator in errors;
    ``coriolis`` as in ``frame_terms_of_track`` (the knob leaves it False)."""
    if trace.torso is None:
        raise DataError(f"trace '{trace.trace_id}'", "torso", "has no torso view",
                        "run estimators through the runner, which attaches one")
    view = trace.torso
    omega = tcs_angular_velocity(view, trace.gyro)
    omega_dot = np.gradient(omega, view.t, axis=0)
    current = trace
    correction = np.zeros_like(view.accel)
    for _ in range(passes):
        est: Estimates = estimate(current)
        correction = frame_terms_of_track(omega, omega_dot, view.t, est.t, est.wrist,
                                          f"{where} on trace '{trace.trace_id}'", coriolis)
        current = trace.with_torso(dataclasses.replace(view, accel=view.accel - correction))
    return current, {"frame_rotation_passes": int(passes),
                     "frame_correction_rms": float(np.sqrt(np.mean(correction**2)))}
