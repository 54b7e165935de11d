"""Facing-direction module (FDM, the paper's Fig. 6): earth-frame watch orientation -> torso yaw.

The torso's facing yaw psi (R_ecs_from_tcs = Rz(psi), DESIGN.md 2) is not observable from one
watch in general. The paper's trick: in the relaxed hang (theta = 0, 0, 0, 0, 90; DESIGN.md 3) the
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

Limitation (shared with the paper): a hang with the palm facing forward (theta5 = 0) also has
watch x down, and its -y points to the user's left; the detector cannot tell the two apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, DataError
from .frames import G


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
    """(M,) sample indices at which a fix was made."""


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
        optionally the accelerometer (N, 3)."""
        t = np.asarray(t, dtype=float)
        n = t.shape[0]
        if r_ecs.shape != (n, 3, 3) or gyro.shape != (n, 3):
            raise DataError("facing detector", "r_ecs/gyro",
                            f"shapes {r_ecs.shape} and {gyro.shape} do not match {n} timestamps",
                            "give one rotation and one gyro sample per timestamp")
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
