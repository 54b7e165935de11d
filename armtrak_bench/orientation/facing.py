"""Facing-direction module (FDM, the paper's Fig. 6): earth-frame watch orientation -> torso yaw.

The torso's facing yaw psi (R_ecs_from_tcs = Rz(psi), docs/conventions.md sec. 2) is not observable from one
watch in general. The paper's trick: in the relaxed hang (theta = 0, 0, 0, 0, 90; docs/conventions.md sec. 3) the
watch x axis points down and watch -y points forward, i.e. along the torso's x axis. So whenever
the watch is seen hanging still, the horizontal heading of -y is the torso yaw.

Detection (all causal): a sample is "hanging" when watch x is within ``hang_tol_deg`` of down and
the gyroscope norm is under ``swing_tol_rad_s``; a fix is made at every sample that ends a run of
at least ``window_s`` seconds of hanging samples, from the circular mean of the -y heading over
that window. Between fixes the last yaw is held, so a user who turns is re-detected at the next
hang (knob ``redetect``). Before the first fix there is no yaw: the track is back-filled with the first fix (an
offline convenience) and ``ok`` is False there, so that "time without a fix" is reported honestly.

The yaw is read in whatever earth frame the orientation filter works in. Filters without a
magnetometer have an arbitrary (and drifting) heading, but the torso-frame orientation
Rz(-psi) R_ecs does not depend on that offset, which is why the FDM also makes magnetometer-free
pipelines usable.

Recordings that start moving (mocap clips, UTD-MHAD trials) and have no magnetometer never show
a still hang. ``mode='motion'`` then reads the torso yaw from where the forearm points: arms work
in front of the body, so the heading of the forearm's horizontal direction (watch x), averaged
over the trace with its horizontal length as the weight (a vertical forearm has no heading), is
taken as the torso's forward direction (minus ``motion_offset_deg``). With ``motion_feasibility``
that heading is then kept inside the yaws under which the most orientations are feasible for the
arm model (a non-empty exact point cloud, point_cloud.exact_cloud): a forearm pointing backwards
with the palm up is impossible, so gross errors are cut off, but the feasible yaws span 200+
degrees, so feasibility alone does not fix the yaw. One yaw for the whole trace (offline: the
average sees the future; ``ok`` is True everywhere). ``mode='hang_then_motion'`` uses the hang
detector where it makes a fix and the motion estimate only for traces without any hang.

Limitation (shared with the paper): a hang with the palm facing forward (theta5 = 0) also has
watch x down, and its -y points to the user's left; the detector cannot tell the two apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles (rad) into (-pi, pi]."""
    return -np.mod(-np.asarray(a, dtype=float) + np.pi, 2 * np.pi) + np.pi


def hang_heading(r_ecs: np.ndarray) -> np.ndarray:
    """Heading (rad, ECS yaw) of watch -y, i.e. the torso yaw if the arm is in the relaxed hang.

    Torso x in ECS is (cos psi, sin psi, 0), so psi = atan2 of the horizontal part of -y.
    """
    r = np.asarray(r_ecs, dtype=float)
    return np.arctan2(-r[..., 1, 1], -r[..., 0, 1])


@dataclass(frozen=True)
class FacingTrack:
    """The FDM's output at every sample."""

    yaw: np.ndarray
    """(N,) estimated torso yaw, rad, in the orientation filter's earth frame."""
    ok: np.ndarray
    """(N,) bool: a fix had been made at or before this sample (causal)."""
    fixes: np.ndarray
    """(M,) sample indices at which a hang fix was made (empty for a motion estimate)."""
    mode: str = "hang"
    """Which estimate produced the yaw: 'hang' (the hang detector) or 'motion' (forearm heading)."""


FDM_MODES = ("hang", "motion", "hang_then_motion")
"""'hang': the relaxed-hang detector only (before the first fix the yaw is back-filled, with no
fix at all it is 0); 'motion': the forearm-heading estimate only; 'hang_then_motion': the hang
detector, and the motion estimate for a trace where it never makes a fix."""


@dataclass(frozen=True)
class FacingDetector:
    """Relaxed-hang detector reading the torso yaw from watch -y."""

    hang_tol_deg: float = 15.0
    """Largest angle between watch x and straight down for a sample to count as hanging, deg."""
    swing_tol_rad_s: float = 0.6
    """Largest gyroscope norm for a hanging sample, rad/s (small pendulum swings pass; the
    simulator's start-of-trace hang settles with swings of up to 0.5 rad/s)."""
    accel_tol: float = 0.5
    """Largest | |f| - g | for a hanging sample, m/s^2 (a resting arm does not accelerate; used
    when the specific force is given to ``track``)."""
    window_s: float = 0.5
    """Hanging must last this long (seconds) before a fix; the fix averages over this window."""
    redetect: bool = False
    """True: every later hang updates the yaw (follows a user who turns, but any false detection
    misleads it: on sim_quick, resting moments of gestures with the arm down but the palm not
    toward the thigh gave a median facing error of 5.6 deg against 4.7 deg without); False:
    keep the first hang's yaw for the whole trace."""
    mode: str = "hang_then_motion"
    """One of FDM_MODES: 'hang' (detector only), 'motion' (forearm heading only) or
    'hang_then_motion' (the detector; the forearm heading for traces without a hang). Chosen by
    measurement, docs/sensor_pipeline.md: it leaves every trace with a hang as 'hang' had it."""
    motion_offset_deg: float = 0.0
    """Heading of the forearm's mean horizontal direction in the torso frame, deg (positive to
    the left): the motion estimate is that heading minus this. 0: straight ahead. Measured, the
    forearm points 4-28 deg to the right (toward the body's midline) on average, depending on
    the activity (docs/sensor_pipeline.md); the default does not tune to one data set."""
    motion_feasibility: bool = True
    """Keep the motion estimate inside the yaws under which the largest share of the trace's
    orientations has a non-empty exact point cloud (the nearest such yaw if it is outside)."""
    motion_rate_hz: float = 5.0
    """Orientations per second tested for feasibility (a subsample: clouds cost time)."""
    motion_yaw_step_deg: float = 10.0
    """Spacing of the yaw grid over the full circle tested for feasibility, deg."""
    motion_grid_deg: float = 10.0
    """Spacing of the elbow-direction grid of the feasibility clouds, deg."""

    def __post_init__(self):
        where = "facing detector"
        if not (np.isfinite(self.hang_tol_deg) and 0 < self.hang_tol_deg < 90):
            raise ConfigError(where, "hang_tol_deg", f"{self.hang_tol_deg!r} is out of range",
                              "set orientation.fdm.hang_tol_deg in (0, 90) degrees")
        if not (np.isfinite(self.swing_tol_rad_s) and self.swing_tol_rad_s > 0):
            raise ConfigError(where, "swing_tol_rad_s", f"{self.swing_tol_rad_s!r} is not positive",
                              "set orientation.fdm.swing_tol_rad_s > 0 rad/s")
        if not isinstance(self.redetect, bool):
            raise ConfigError(where, "redetect", f"{self.redetect!r} is not a boolean",
                              "set orientation.fdm.redetect=true or false")
        if not (np.isfinite(self.accel_tol) and self.accel_tol > 0):
            raise ConfigError(where, "accel_tol", f"{self.accel_tol!r} is not positive",
                              "set orientation.fdm.accel_tol > 0 m/s^2")
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise ConfigError(where, "window_s", f"{self.window_s!r} is not positive",
                              "set orientation.fdm.window_s > 0 seconds")
        if self.mode not in FDM_MODES:
            raise ConfigError(where, "mode", f"{self.mode!r} is not one of {FDM_MODES}",
                              "set orientation.fdm.mode=hang, motion or hang_then_motion")
        if not (isinstance(self.motion_offset_deg, (int, float))
                and np.isfinite(self.motion_offset_deg) and abs(self.motion_offset_deg) <= 180):
            raise ConfigError(where, "motion_offset_deg", f"{self.motion_offset_deg!r} is out of range",
                              "set orientation.fdm.motion_offset_deg in [-180, 180] degrees")
        if not isinstance(self.motion_feasibility, bool):
            raise ConfigError(where, "motion_feasibility", f"{self.motion_feasibility!r} is not a boolean",
                              "set orientation.fdm.motion_feasibility=true or false")
        if not (np.isfinite(self.motion_rate_hz) and self.motion_rate_hz > 0):
            raise ConfigError(where, "motion_rate_hz", f"{self.motion_rate_hz!r} is not positive",
                              "set orientation.fdm.motion_rate_hz > 0 Hz")
        if not (np.isfinite(self.motion_yaw_step_deg) and 0 < self.motion_yaw_step_deg <= 90):
            raise ConfigError(where, "motion_yaw_step_deg", f"{self.motion_yaw_step_deg!r} is out of range",
                              "set orientation.fdm.motion_yaw_step_deg in (0, 90] degrees")
        from armtrak_bench.arm.sphere_grid import MAX_SPACING_DEG, MIN_SPACING_DEG

        if not (np.isfinite(self.motion_grid_deg) and MIN_SPACING_DEG <= self.motion_grid_deg <= MAX_SPACING_DEG):
            raise ConfigError(where, "motion_grid_deg", f"{self.motion_grid_deg!r} is out of range",
                              f"set orientation.fdm.motion_grid_deg in [{MIN_SPACING_DEG}, {MAX_SPACING_DEG}] degrees")

    def hanging(self, r_ecs: np.ndarray, gyro: np.ndarray,
                specific_force: np.ndarray | None = None) -> np.ndarray:
        """(N,) bool: watch x within hang_tol_deg of down, the gyro norm below swing_tol, and
        (if given) the specific-force magnitude within accel_tol of 1 g."""
        down_cos = -np.asarray(r_ecs)[:, 2, 0]  # watch x . (0, 0, -1)
        still = np.linalg.norm(gyro, axis=1) < self.swing_tol_rad_s
        if specific_force is not None:
            still &= np.abs(np.linalg.norm(specific_force, axis=1) - G) < self.accel_tol
        return (down_cos > np.cos(np.radians(self.hang_tol_deg))) & still

    def track(self, t: np.ndarray, r_ecs: np.ndarray, gyro: np.ndarray,
              specific_force: np.ndarray | None = None) -> FacingTrack:
        """Torso yaw at every sample from earth-frame watch rotations (N, 3, 3), gyro (N, 3) and
        optionally the accelerometer (N, 3), by ``mode``."""
        t = np.asarray(t, dtype=float)
        n = t.shape[0]
        if r_ecs.shape != (n, 3, 3) or gyro.shape != (n, 3):
            raise DataError("facing detector", "r_ecs/gyro",
                            f"shapes {r_ecs.shape} and {gyro.shape} do not match {n} timestamps",
                            "give one rotation and one gyro sample per timestamp")
        if self.mode == "motion":
            return self.motion_track(t, r_ecs)
        hang = self.hang_track(t, r_ecs, gyro, specific_force)
        if self.mode == "hang_then_motion" and hang.fixes.size == 0 and n > 0:
            return self.motion_track(t, r_ecs)
        return hang

    def motion_track(self, t: np.ndarray, r_ecs: np.ndarray) -> FacingTrack:
        """The motion estimate held over the whole trace (``ok`` True everywhere)."""
        n = np.asarray(t).shape[0]
        yaw = self.motion_yaw(t, r_ecs) if n else 0.0
        return FacingTrack(yaw=np.full(n, yaw), ok=np.ones(n, dtype=bool),
                           fixes=np.zeros(0, dtype=int), mode="motion")

    def motion_yaw(self, t: np.ndarray, r_ecs: np.ndarray) -> float:
        """Torso yaw (rad, the filter's earth frame) from the forearm's heading over the trace."""
        r = np.asarray(r_ecs, dtype=float)
        # Vector sum of the forearm's horizontal parts: each sample weighs by its horizontal
        # length, so near-vertical forearms (heading undefined, noisy) count little.
        fx, fy = r[:, 0, 0].sum(), r[:, 1, 0].sum()
        if np.hypot(fx, fy) < 1e-9 * max(1, len(r)):
            return 0.0  # the forearm never leaves the vertical: no heading to read
        psi = float(wrap_angle(np.arctan2(fy, fx) - np.radians(self.motion_offset_deg)))
        if not self.motion_feasibility:
            return psi
        return self._feasible_yaw(np.asarray(t, dtype=float), r, psi)

    def _feasible_yaw(self, t: np.ndarray, r: np.ndarray, psi: float) -> float:
        """psi if it is among the yaws with the largest feasible share, else the nearest of them."""
        from armtrak_bench.arm.frames import rot_z
        from armtrak_bench.arm.point_cloud import exact_cloud
        from armtrak_bench.arm.sphere_grid import make_elbow_grid

        fs = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        sub = r[:: max(1, int(round(fs / self.motion_rate_hz)))]
        grid = make_elbow_grid(spacing_deg=self.motion_grid_deg)
        yaws = np.concatenate([[psi], np.radians(np.arange(-180.0, 180.0, self.motion_yaw_step_deg))])
        share = np.array([exact_cloud(grid, rot_z(-y) @ sub).any(axis=1).mean() for y in yaws])
        best = share >= share.max()
        if best[0]:
            return psi
        cand = yaws[best]
        return float(cand[np.argmin(np.abs(wrap_angle(cand - psi)))])

    def hang_track(self, t: np.ndarray, r_ecs: np.ndarray, gyro: np.ndarray,
                   specific_force: np.ndarray | None = None) -> FacingTrack:
        """The relaxed-hang detector (mode 'hang'): fixes at hangs, held between them."""
        t = np.asarray(t, dtype=float)
        n = t.shape[0]
        # The median interval, not the mean over the trace: a later gap in the samples must not
        # change the window (and so the fixes) before it (causality).
        fs = 1.0 / float(np.median(np.diff(t))) if n > 1 else 1.0
        w = max(1, int(round(self.window_s * fs)))
        hang = self.hanging(r_ecs, gyro, specific_force)
        # Length of the run of hanging samples ending at each sample.
        idx = np.arange(n)
        last_break = np.maximum.accumulate(np.where(hang, -1, idx))
        run = idx - last_break
        fixes = np.flatnonzero(run >= w)
        if not self.redetect and fixes.size:
            # Only the first episode: its consecutive fix samples.
            breaks = np.flatnonzero(np.diff(fixes) != 1)
            fixes = fixes[: breaks[0] + 1] if breaks.size else fixes
        yaw = np.zeros(n)
        ok = np.zeros(n, dtype=bool)
        if fixes.size == 0:
            return FacingTrack(yaw=yaw, ok=ok, fixes=fixes)
        # Circular mean of the -y heading over the w samples ending at each fix.
        h = hang_heading(r_ecs)
        cs = np.concatenate([[0.0], np.cumsum(np.cos(h))])
        sn = np.concatenate([[0.0], np.cumsum(np.sin(h))])
        fix_yaw = np.arctan2(sn[fixes + 1] - sn[fixes + 1 - w], cs[fixes + 1] - cs[fixes + 1 - w])
        # Hold the latest fix; back-fill before the first one (ok stays False there).
        holder = np.full(n, -1)
        holder[fixes] = np.arange(fixes.size)
        holder = np.maximum.accumulate(holder)
        ok = holder >= 0
        yaw = fix_yaw[np.where(ok, holder, 0)]
        return FacingTrack(yaw=yaw, ok=ok, fixes=fixes)


def facing_metrics(track: FacingTrack, true_yaw: np.ndarray, t: np.ndarray) -> dict[str, float]:
    """Facing error (deg; median and 90th percentile over fixed samples) and time without a fix (s).

    ``true_yaw`` must be in the same earth frame as the track (true ECS yaw for filters with a
    magnetometer, or for the FDM run on true earth-frame rotations).
    """
    err = np.degrees(np.abs(wrap_angle(track.yaw - np.asarray(true_yaw))))
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0))
    fixed = track.ok
    return {
        "facing_err_deg_median": float(np.median(err[fixed])) if fixed.any() else float("nan"),
        "facing_err_deg_p90": float(np.percentile(err[fixed], 90)) if fixed.any() else float("nan"),
        "facing_no_fix_s": float(dt[~fixed].sum()),
        # Hang episodes: runs of consecutive fix samples.
        "facing_episodes": int(np.sum(np.diff(track.fixes, prepend=-2) != 1)),
    }


# ---------------------------------------------------------------------------------------------
# Measurement: facing error per mode on a dataset (python -m armtrak_bench.commands.facing --help; reporting/facing_report.py).
# ---------------------------------------------------------------------------------------------

def cut_start(trace, seconds: float):
    """The trace without its first ``seconds`` (every stream and the truth): a recording that
    starts in motion, e.g. a simulated one without its start-of-trace hang."""
    from dataclasses import replace

    t_cut = trace.t0 + float(seconds)

    def keep(stream):
        if stream is None:
            return None
        m = stream.t >= t_cut
        return replace(stream, t=stream.t[m], data=stream.data[m])

    truth = trace.truth
    if truth is not None:
        m = truth.t >= t_cut
        truth = replace(truth, t=truth.t[m], elbow=truth.elbow[m], wrist=truth.wrist[m],
                        quat_watch=truth.quat_watch[m], yaw=truth.yaw[m])
    return replace(trace, accel=keep(trace.accel), gyro=keep(trace.gyro), mag=keep(trace.mag),
                   truth=truth, fused={k: keep(v) for k, v in trace.fused.items()})


def filter_frame_yaw(trace, r_ecs_est: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N,) true torso yaw expressed in an orientation filter's earth frame (scoring only: reads
    truth). The filter's frame differs from ENU by a heading offset (arbitrary without a
    magnetometer), read per sample as the yaw of R_est R_true_ecs^T."""
    from scipy.spatial.transform import Rotation, Slerp

    from armtrak_bench.arm.frames import rot_z

    truth = trace.truth
    tq = np.clip(t, truth.t[0], truth.t[-1])
    yaw = np.interp(tq, truth.t, np.unwrap(truth.yaw))
    r_true = rot_z(yaw) @ Slerp(truth.t, Rotation.from_quat(truth.quat_watch))(tq).as_matrix()
    m = r_ecs_est @ np.swapaxes(r_true, 1, 2)
    return yaw + np.arctan2(m[:, 1, 0] - m[:, 0, 1], m[:, 0, 0] + m[:, 1, 1])
