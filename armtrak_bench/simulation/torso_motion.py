"""Torso motion for the simulator (walking bounce, sway, turning, leaning), and the measurements
of real data that set the ``sim_real`` preset's knobs.

The model (docs/simulator.md, "sim_real"). A trace either walks in place or stands (drawn per
trace with probability ``walking_fraction``). In the torso's heading frame H (x forward, y left,
z up; H = the TCS axes without the lean), the hip moves by

- walking: a vertical bounce  A_b sin(2 pi f t + phi_b)  at the step frequency f, a lateral sway
  A_s sin(pi f t + phi_s)  at half the step frequency (one sway period per stride), both with a
  slow amplitude modulation;
- always: a slow horizontal weight-shift wander (first-order Gauss-Markov, ``wander_rms_m``).

The upper body leans about the hip (pitch and roll, Gauss-Markov, ``lean_rms_deg``) and turns
about the vertical (a Gauss-Markov yaw RATE, ``yaw_rate_rms_dps``; on top of the dataset's own
turns and drift). The left shoulder sits ``shoulder_height_m`` above the hip and
``shoulder_offset_m`` left of the spine, so leaning and turning move it too (a real shoulder moves
on a circle around the spine). The arm hangs from the shoulder in the leaned frame:

    shoulder_world = hip(t) + Rz(psi) R_lean (0, shoulder_offset_m, shoulder_height_m)
    wrist_world    = shoulder_world + Rz(psi) R_lean wrist_arm
    R_watch_world  = Rz(psi) R_lean R_watch_arm

and ground truth in TCS (origin at the left shoulder, the upright yaw-only frame of docs/conventions.md sec. 2)
carries the lean, exactly as the motion-capture loader's truth does: elbow_tcs = R_lean elbow_arm.

Every default is 0 (off): ``TorsoSpec()`` leaves the simulator's traces as they were.

Measurements (armtrak_bench/reporting/torso_measurements.py): ``python -m armtrak_bench.commands.torso_motion`` reads the motion-capture clips
($ARMTRAK_DATA/mocap) and the UTD-MHAD trials ($ARMTRAK_DATA/utd_mhad) and prints every number
conf/dataset/sim_real.yaml uses, with how it is obtained.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import rot_x, rot_y, rot_z


@dataclass(frozen=True)
class TorsoSpec:
    """Torso motion of a simulated user (all amplitudes 0: a still torso, today's simulator)."""

    walking_fraction: float = 0.0
    """Probability that a trace walks (bounce and sway at the step frequency); the others stand."""
    step_hz: float = 1.8
    """Step frequency of walking, Hz: the bounce's frequency (the sway's is half of it)."""
    step_hz_spread: float = 0.1
    """Relative spread of the step frequency between traces (lognormal sigma)."""
    bounce_m: float = 0.0
    """Vertical bounce amplitude of the hip while walking, m (peak)."""
    sway_m: float = 0.0
    """Lateral sway amplitude of the hip while walking, m (peak, at half the step frequency)."""
    wander_rms_m: float = 0.0
    """RMS of the horizontal hip wander (weight shifts, small steps), m, per axis."""
    wander_accel_rms: float = 1.0
    """RMS of the wander's acceleration, m/s^2 per axis (sets its bandwidth, see ``band_limited_noise``)."""
    lean_rms_deg: float = 0.0
    """RMS of the upper body's lean about the hip (pitch and roll each), degrees."""
    lean_accel_rms_dps2: float = 100.0
    """RMS of the lean's angular acceleration, deg/s^2 (sets its bandwidth)."""
    yaw_rate_rms_dps: float = 0.0
    """RMS of the torso's yaw rate (turning), deg/s."""
    yaw_accel_rms_dps2: float = 300.0
    """RMS of the torso's yaw acceleration, deg/s^2 (sets the turning's bandwidth)."""
    shoulder_height_m: float = 0.45
    """Height of the shoulder above the hip (the lean's pivot), m."""
    shoulder_offset_m: float = 0.18
    """Distance of the left shoulder from the spine (the turning axis), m."""

    def __post_init__(self):
        where = "torso spec"
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError(where, f.name, f"{v!r} is not a finite number >= 0",
                                  f"set dataset.torso.{f.name} >= 0 (0 switches that motion off)")
        if self.walking_fraction > 1.0:
            raise ConfigError(where, "walking_fraction", f"{self.walking_fraction!r} is above 1",
                              "set dataset.torso.walking_fraction in [0, 1]")
        for name, lo, hi in (("step_hz", 0.3, 4.0), ("step_hz_spread", 0.0, 0.5),
                             ("bounce_m", 0.0, 0.2), ("sway_m", 0.0, 0.2), ("wander_rms_m", 0.0, 0.5),
                             ("lean_rms_deg", 0.0, 45.0), ("yaw_rate_rms_dps", 0.0, 180.0),
                             ("shoulder_height_m", 0.0, 1.0), ("shoulder_offset_m", 0.0, 0.4)):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ConfigError(where, name, f"{v!r} is out of range", f"set dataset.torso.{name} in [{lo}, {hi}]")

    @property
    def active(self) -> bool:
        """False when no torso motion is switched on (the traces are today's)."""
        walking = self.walking_fraction > 0 and (self.bounce_m > 0 or self.sway_m > 0)
        return bool(walking or self.wander_rms_m > 0 or self.lean_rms_deg > 0 or self.yaw_rate_rms_dps > 0)


BAND_ORDER = 4
"""Order of the Butterworth magnitude |H(f)|^2 = 1 / (1 + (f / fc)^(2 order)) that shapes the noise."""


def _derivative_ratio(fc: float, f: np.ndarray, power: int) -> float:
    """rms of the power-th derivative / rms of the process, for white noise shaped by |H|^2 at fc."""
    s = 1.0 / (1.0 + (f / fc) ** (2 * BAND_ORDER))
    w = (2.0 * np.pi * f) ** (2 * power)
    return float(np.sqrt(np.sum(w * s) / np.sum(s)))


def band_limited_noise(n: int, rate_hz: float, rms: float, deriv_rms: float, power: int,
                       rng: np.random.Generator) -> np.ndarray:
    """(n,) zero-mean Gaussian noise of a given rms whose power-th time derivative has rms deriv_rms.

    White noise shaped in the frequency domain by a Butterworth magnitude (low-pass, order
    BAND_ORDER, zero phase); the corner fc is solved (bisection, the ratio grows monotonically
    with fc) so that rms(d^p x / dt^p) / rms(x) = deriv_rms / rms on the draw's own frequency
    grid, then the draw is scaled to rms exactly. Smooth (no content far above fc), so the
    accelerometer's second difference stays clean. Two measured numbers fix it: the rms of a
    quantity and of its derivative (docs/simulator.md). No draw when rms is 0.
    """
    if rms <= 0:
        return np.zeros(n)
    m = 2 * n  # zero-padding: the periodic FFT noise would otherwise join its ends
    f = np.fft.rfftfreq(m, 1.0 / rate_hz)
    target = deriv_rms / rms
    lo, hi = 1e-3, 0.45 * rate_hz
    if _derivative_ratio(hi, f, power) < target:
        fc = hi
    else:
        for _ in range(60):
            mid = np.sqrt(lo * hi)
            if _derivative_ratio(mid, f, power) < target:
                lo = mid
            else:
                hi = mid
        fc = np.sqrt(lo * hi)
    spec = np.fft.rfft(rng.normal(size=m)) / np.sqrt(1.0 + (f / fc) ** (2 * BAND_ORDER))
    x = np.fft.irfft(spec, m)[:n]
    x = x - x.mean()
    sd = np.std(x)
    return x * (rms / sd) if sd > 0 else x


@dataclass(frozen=True)
class TorsoTrack:
    """Torso motion sampled on a trace's time base."""

    hip_h: np.ndarray
    """(N, 3) hip displacement in the heading frame, m (before the yaw is applied)."""
    r_lean: np.ndarray
    """(N, 3, 3) lean of the upper body in the heading frame."""
    yaw_extra: np.ndarray
    """(N,) extra yaw from turning, rad (added to the dataset's yaw track)."""
    walking: bool


def torso_track(t: np.ndarray, spec: TorsoSpec, rng: np.random.Generator) -> TorsoTrack:
    """Draw one trace's torso motion (draws in a fixed order: walking, gait, wander, lean, yaw)."""
    n = t.shape[0]
    fs = (n - 1) / (t[-1] - t[0])
    walking = bool(rng.random() < spec.walking_fraction)
    hip = np.zeros((n, 3))
    if walking:
        f = spec.step_hz * float(np.exp(rng.normal(0.0, spec.step_hz_spread)))
        phi_b, phi_s = rng.uniform(0.0, 2.0 * np.pi, 2)
        # slow amplitude modulation (people vary their gait): 1 + 0.2 x a smooth unit process
        mod_b = 1.0 + band_limited_noise(n, fs, 0.2, 0.2 * 2 * np.pi * 0.1, 1, rng)
        mod_s = 1.0 + band_limited_noise(n, fs, 0.2, 0.2 * 2 * np.pi * 0.1, 1, rng)
        hip[:, 2] = spec.bounce_m * mod_b * np.sin(2.0 * np.pi * f * t + phi_b)
        hip[:, 1] = spec.sway_m * mod_s * np.sin(np.pi * f * t + phi_s)
    for k in (0, 1):
        hip[:, k] += band_limited_noise(n, fs, spec.wander_rms_m, spec.wander_accel_rms, 2, rng)
    pitch, roll = (np.radians(band_limited_noise(n, fs, spec.lean_rms_deg, spec.lean_accel_rms_dps2, 2, rng))
                   for _ in range(2))
    # pitch forward = rotation about +y by +pitch tips z towards +x
    r_lean = rot_y(pitch) @ rot_x(roll)
    rate = np.radians(band_limited_noise(n, fs, spec.yaw_rate_rms_dps, spec.yaw_accel_rms_dps2, 1, rng))
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    return TorsoTrack(hip_h=hip, r_lean=r_lean, yaw_extra=yaw, walking=walking)


def apply_torso(track: TorsoTrack, psi: np.ndarray, spec: TorsoSpec, elbow_arm: np.ndarray,
                wrist_arm: np.ndarray, r_watch_arm: np.ndarray) -> dict[str, np.ndarray]:
    """World wrist and watch rotation, and the TCS truth, of an arm carried by a moving torso.

    psi (N,) is the total yaw (the dataset's yaw track plus ``track.yaw_extra``). Returns
    wrist_ecs, r_watch_ecs, shoulder_ecs, elbow_tcs, wrist_tcs, r_watch_tcs.
    """
    rz = rot_z(psi)
    offset = np.array([0.0, spec.shoulder_offset_m, spec.shoulder_height_m])
    pivot_to_shoulder = np.einsum("nij,j->ni", track.r_lean, offset)
    # the hip (pivot) sits below and right of the shoulder at rest: the shoulder starts at the origin
    shoulder_h = track.hip_h + pivot_to_shoulder - offset
    # turning about the spine: the hip is on the spine, so turning rotates the offset about it
    shoulder_ecs = np.einsum("nij,nj->ni", rz, shoulder_h + offset) - offset @ rz[0].T
    elbow_tcs = np.einsum("nij,nj->ni", track.r_lean, elbow_arm)
    wrist_tcs = np.einsum("nij,nj->ni", track.r_lean, wrist_arm)
    r_watch_tcs = track.r_lean @ r_watch_arm
    wrist_ecs = shoulder_ecs + np.einsum("nij,nj->ni", rz, wrist_tcs)
    return {"wrist_ecs": wrist_ecs, "r_watch_ecs": rz @ r_watch_tcs, "shoulder_ecs": shoulder_ecs,
            "elbow_tcs": elbow_tcs, "wrist_tcs": wrist_tcs, "r_watch_tcs": r_watch_tcs}
