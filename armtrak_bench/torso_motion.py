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

and ground truth in TCS (origin at the left shoulder, the upright yaw-only frame of DESIGN.md 2)
carries the lean, exactly as the motion-capture loader's truth does: elbow_tcs = R_lean elbow_arm.

Every default is 0 (off): ``TorsoSpec()`` leaves the simulator's traces as they were.

Measurements: ``python -m armtrak_bench.torso_motion`` reads the motion-capture clips
($ARMTRAK_DATA/mocap) and the UTD-MHAD trials ($ARMTRAK_DATA/utd_mhad) and prints every number
conf/dataset/sim_real.yaml uses, with how it is obtained.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .frames import rot_x, rot_y, rot_z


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


# ---------------------------------------------------------------------------------------------
# Measurements of the real data
# ---------------------------------------------------------------------------------------------

def _band_peak(x: np.ndarray, fs: float, lo: float, hi: float) -> tuple[float, float]:
    """Peak frequency of x's Welch spectrum in [lo, hi] Hz and the rms of x in that peak's band
    (peak +- 0.3 Hz)."""
    from scipy.signal import welch

    nper = int(min(len(x), 8 * fs))
    f, p = welch(x - x.mean(), fs=fs, nperseg=nper)
    sel = (f >= lo) & (f <= hi)
    if not np.any(sel):
        return float("nan"), float("nan")
    fp = float(f[sel][np.argmax(p[sel])])
    band = (f >= fp - 0.3) & (f <= fp + 0.3)
    df = f[1] - f[0]
    return fp, float(np.sqrt(np.sum(p[band]) * df))


def mocap_torso_joints(ds, file: str) -> dict[str, np.ndarray]:
    """The torso joints of one clip as the mocap loader sees them (same trimming, low-pass and
    resampling to the IMU rate, z-up world): t, left_shoulder, right_shoulder, spine_low,
    spine_high."""
    from scipy.interpolate import CubicSpline
    from scipy.signal import butter, sosfiltfilt

    from .datasets.bvh import read_bvh, world_poses
    from .datasets.mocap import S_MIRROR, UNITS_M
    from .skeleton import world_to_ecs

    path = ds.folder / file
    bvh = read_bvh(path)
    info = ds._info(file, bvh.frame_time)
    fps = info.fps
    rig = ds._rig(bvh.names, info, str(path))
    needed = [*rig.left, *rig.right, rig.spine_low, rig.spine_high]
    poses = world_poses(bvh, UNITS_M[info.units], ds.position_mode, joints=needed)
    to_z_up = world_to_ecs(ds.up_axis)
    pos = poses.positions @ to_z_up.T
    text = f"{file} {info.description}".lower()
    right = ds.arm == "right" or (ds.arm == "auto" and re.search(r"right[ _-]hand", text) is not None)
    if right:
        pos = pos @ S_MIRROR
        names = (rig.right[0], rig.left[0], rig.right[2])
    else:
        names = (rig.left[0], rig.right[0], rig.left[2])
    idx = [bvh.index(n) for n in (names[0], names[1], rig.spine_low, rig.spine_high, names[2])]
    joints = pos[:, idx]
    speed = np.linalg.norm(np.diff(joints[:, 4], axis=0), axis=-1) * fps
    lead = np.flatnonzero(speed[: int(ds.lead_in_max_s * fps)] > ds.lead_in_speed_mps)
    trim = int(lead[-1]) + 2 if lead.size else 0
    joints = joints[trim:, :4]
    if ds.lowpass_hz > 0:
        sos = butter(4, ds.lowpass_hz, fs=fps, output="sos")
        joints = sosfiltfilt(sos, joints, axis=0, padlen=min(27, joints.shape[0] - 1))
    t_src = np.arange(joints.shape[0]) / fps
    rate = ds.imu.imu_rate_hz
    t = np.arange(int(np.floor(t_src[-1] * rate + 1e-9)) + 1) / rate
    q = CubicSpline(t_src, joints, axis=0)(t)
    return {"t": t, "left_shoulder": q[:, 0], "right_shoulder": q[:, 1], "spine_low": q[:, 2],
            "spine_high": q[:, 3]}


WALKING_SPEED_MPS = 0.3
"""A clip walks when its hip's median horizontal speed exceeds this (standing clips: < 0.1)."""


def measure_mocap_clip(j: dict[str, np.ndarray]) -> dict[str, float]:
    """Torso numbers of one clip (joints from ``mocap_torso_joints``)."""
    from .imu import second_difference
    from .skeleton import torso_frame

    t = j["t"]
    fs = (len(t) - 1) / (t[-1] - t[0])
    tf = torso_frame(j["left_shoulder"], j["right_shoulder"], j["spine_low"], j["spine_high"])
    yaw = tf["yaw"]
    rz = tf["r_world_from_tcs"]  # heading frame (yaw only)
    hip = j["spine_low"]
    v = np.gradient(hip, t, axis=0)
    speed_h = float(np.median(np.linalg.norm(v[:, :2], axis=1)))
    a_hip_h = np.einsum("nji,nj->ni", rz, second_difference(t, hip))
    a_sh_h = np.einsum("nji,nj->ni", rz, second_difference(t, j["left_shoulder"]))
    f_b, rms_b = _band_peak(a_hip_h[:, 2], fs, 1.0, 3.5)
    f_s, rms_s = _band_peak(a_hip_h[:, 1], fs, 0.4, 1.8)
    spine = j["spine_high"] - j["spine_low"]
    spine_h = np.einsum("nji,nj->ni", rz, spine)
    pitch = np.degrees(np.arctan2(spine_h[:, 0], spine_h[:, 2]))
    roll = np.degrees(np.arctan2(-spine_h[:, 1], spine_h[:, 2]))
    yaw_rate = np.degrees(np.gradient(yaw, t))
    # Hip wander: horizontal hip position in the heading frame, less its mean (standing clips).
    hip_h = np.einsum("nji,nj->ni", rz, hip - hip.mean(axis=0))
    hip_h = hip_h - hip_h.mean(axis=0)
    return {
        "duration_s": float(t[-1] - t[0]), "hip_speed_mps": speed_h,
        "bounce_hz": f_b, "bounce_accel_rms": rms_b,
        "bounce_m": float(np.sqrt(2.0) * rms_b / (2 * np.pi * f_b) ** 2),
        "sway_hz": f_s, "sway_accel_rms": rms_s,
        "sway_m": float(np.sqrt(2.0) * rms_s / (2 * np.pi * f_s) ** 2),
        "lean_rms_deg": float(np.sqrt(0.5 * (np.var(pitch) + np.var(roll)))),
        "lean_accel_rms_dps2": float(np.sqrt(0.5 * (np.mean(second_difference(t, pitch[:, None]) ** 2)
                                                    + np.mean(second_difference(t, roll[:, None]) ** 2)))),
        "yaw_rate_rms_dps": float(np.sqrt(np.mean((yaw_rate - yaw_rate.mean()) ** 2))),
        "yaw_accel_rms_dps2": float(np.sqrt(np.mean(np.degrees(second_difference(t, yaw[:, None])) ** 2))),
        "wander_rms_m": float(np.sqrt(0.5 * np.mean(np.sum(hip_h[:, :2] ** 2, axis=1)))),
        "wander_accel_rms": float(np.sqrt(0.5 * np.mean(np.sum(a_hip_h[:, :2] ** 2, axis=1)))),
        "shoulder_accel_rms": [float(x) for x in np.sqrt(np.mean(a_sh_h ** 2, axis=0))],
    }


def measure_mocap(ds=None) -> dict:
    """Per-clip torso numbers of every motion-capture clip and the preset's values (medians)."""
    from .datasets.mocap import MocapDataset

    ds = ds or MocapDataset()
    clips = {}
    for file in ds._file_list():
        clips[Path(file).stem] = measure_mocap_clip(mocap_torso_joints(ds, file))
    walk = [c for c in clips.values() if c["hip_speed_mps"] > WALKING_SPEED_MPS]
    stand = [c for c in clips.values() if c["hip_speed_mps"] <= WALKING_SPEED_MPS]

    def med(rows, key):
        return float(np.median([r[key] for r in rows])) if rows else float("nan")

    total = sum(c["duration_s"] for c in clips.values())
    preset = {
        "walking_fraction": sum(c["duration_s"] for c in walk) / total,
        "step_hz": med(walk, "bounce_hz"),
        "bounce_m": med(walk, "bounce_m"),
        "sway_m": med(walk, "sway_m"),
        "wander_rms_m": med(stand, "wander_rms_m"),
        "wander_accel_rms": med(stand, "wander_accel_rms"),
        "lean_rms_deg": med(list(clips.values()), "lean_rms_deg"),
        "lean_accel_rms_dps2": med(list(clips.values()), "lean_accel_rms_dps2"),
        "yaw_rate_rms_dps": med(list(clips.values()), "yaw_rate_rms_dps"),
        "yaw_accel_rms_dps2": med(list(clips.values()), "yaw_accel_rms_dps2"),
    }
    return {"clips": clips, "n_walking": len(walk), "n_standing": len(stand), "preset": preset,
            "shoulder_accel_rms_median": [float(np.median([c["shoulder_accel_rms"][k] for c in clips.values()]))
                                          for k in range(3)]}


def measure_utd_mhad(ds=None) -> dict:
    """Kinect skeleton noise, clock and mounting numbers of the UTD-MHAD trials.

    - joint noise: per trial, the standard deviation of the right upper-arm and forearm lengths
      over frames, after removing their slow part (a 0.5 s running median: bones are rigid, so
      what varies frame to frame is the joints' jitter along the bone); with independent per-axis
      noise sigma on both joints, std(length) = sqrt(2) sigma.
    - slow joint error: the slow part's rms (Kinect's joints slide inside the body).
    - clock offset: the sync estimate's own standard error ``offset_sd_s`` (sync.py) per trial:
      what is left of the IMU/skeleton offset after synchronisation.
    - skeleton rate: ``skeleton_effective_hz``; the Kinect v1 delivers frames on a 30 Hz clock and
      drops the rest, so a stretched frame time is off by up to half a 30 Hz period: uniform,
      std (1/30)/sqrt(12).
    - mounting: in the first 0.3 s (arm still), |angle of the sensor x axis from vertical (from
      the accelerometer) - angle of the skeleton forearm from vertical|.
    """
    from scipy.ndimage import median_filter

    from .datasets.utd_mhad import UtdMhadDataset

    ds = ds or UtdMhadDataset()
    sig_fast, sig_slow, offsets_sd, rates, mount, hang = [], [], [], [], [], []
    for tid in ds.trace_ids():
        folder = ds.recording_folder(tid)
        meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
        rates.append(float(meta["meta"]["skeleton_effective_hz"]))
        for p in folder.glob("sync-*.json"):
            s = json.loads(p.read_text(encoding="utf-8"))
            if "offset_sd_s" in s:
                offsets_sd.append(float(s["offset_sd_s"]))
        sk = np.genfromtxt(folder / "skeleton.csv", delimiter=",", names=True)
        joint = {n: np.column_stack([sk[f"{n}_{a}"] for a in "xyz"])
                 for n in ("right_shoulder", "right_elbow", "right_wrist")}
        for a, b in (("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")):
            length = np.linalg.norm(joint[b] - joint[a], axis=1)
            k = max(3, int(round(0.5 * rates[-1])) | 1)
            slow = median_filter(length, size=k, mode="nearest")
            sig_fast.append(float(np.std(length - slow) / np.sqrt(2.0)))
            sig_slow.append(float(np.std(slow) / np.sqrt(2.0)))
        acc = np.genfromtxt(folder / "accel.csv", delimiter=",", names=True)
        t_acc = acc["t"]
        still = t_acc <= 0.3
        f = np.column_stack([acc["x"], acc["y"], acc["z"]])[still].mean(axis=0)
        sens_angle = np.degrees(np.arccos(np.clip(f[0] / np.linalg.norm(f), -1, 1)))
        n_sk = max(1, int(round(0.3 * rates[-1])))
        fore = (joint["right_wrist"] - joint["right_elbow"])[:n_sk].mean(axis=0)
        # camera frame is y up; at rest the accelerometer reads +g along whichever axis points up
        # (f_x = g cos(angle of x from up)), and the sensor's x runs along the forearm
        fore_angle = np.degrees(np.arccos(np.clip(fore[1] / np.linalg.norm(fore), -1, 1)))
        mount.append(abs(sens_angle - fore_angle))
        hang.append(180.0 - fore_angle)  # the forearm's angle from straight down
    out = {
        "n_trials": len(rates),
        "joint_noise_m": float(np.median(sig_fast)),
        "joint_slow_error_m": float(np.median(sig_slow)),
        "clock_offset_sd_s": float(np.median(offsets_sd)) if offsets_sd else float("nan"),
        "n_sync_estimates": len(offsets_sd),
        "skeleton_rate_hz": float(np.median(rates)),
        "clock_jitter_s": float((1.0 / 30.0) / np.sqrt(12.0)),
        "mounting_abs_tilt_diff_deg_median": float(np.median(mount)),
        "mounting_abs_tilt_diff_deg_p90": float(np.percentile(mount, 90)),
    }
    # The skeleton's own forearm-direction error over those frames (the slow joint error of both
    # joints, across a forearm of the trial's length): degrees per component.
    sk_deg = float(np.degrees(np.sqrt(2.0) * out["joint_slow_error_m"] / 0.23))
    out["skeleton_forearm_error_deg"] = sk_deg
    out["mounting_error_deg"] = mounting_sigma_from_tilt(np.asarray(hang), float(np.median(mount)), sk_deg)
    return out


def mounting_sigma_from_tilt(hang_deg: np.ndarray, median_abs_diff_deg: float, skeleton_deg: float,
                             n_draws: int = 200, seed: int = 0) -> float:
    """Per-axis rms s of a mounting rotation that explains a measured median |tilt difference|.

    A rotation with N(0, s) components about the two axes across the forearm moves the sensor's
    x axis by a 2-D normal vector d; with the forearm at hang angle e0 from straight down (a 2-D
    vector of that length), the tilt seen is |e0 + d| against |e0| (+ the skeleton's own error,
    a 2-D normal of skeleton_deg). For a forearm far from vertical this is |N(0, s)| (median
    0.674 s); for a hanging one |d| (Rayleigh, median 1.177 s): so s is solved (bisection) by
    Monte Carlo over the trials' own hang angles, with a fixed seed.
    """
    rng = np.random.default_rng(seed)
    e0 = np.repeat(np.asarray(hang_deg, float), n_draws)
    u = rng.normal(size=(e0.size, 2))
    v = rng.normal(size=(e0.size, 2))

    def median_for(s: float) -> float:
        d = s * u + skeleton_deg * v
        return float(np.median(np.abs(np.hypot(e0 + d[:, 0], d[:, 1]) - e0)))

    lo, hi = 0.0, 60.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if median_for(mid) < median_abs_diff_deg:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def shoulder_accel_check(spec: TorsoSpec, band_hz: float = 2.5, n_draws: int = 30, seed: int = 0,
                         ds=None) -> dict[str, list[float]]:
    """The left shoulder's acceleration rms (forward, left, up; heading frame, m/s^2), full band and
    below ``band_hz`` (the observation's band at 0.2-s steps), of the torso model (median of
    n_draws 60-s draws) and of the motion-capture clips (median over clips): the model's check."""
    from scipy.signal import butter, sosfiltfilt

    from .datasets.mocap import MocapDataset
    from .imu import second_difference
    from .skeleton import torso_frame

    fs = 200.0
    sos = butter(4, band_hz, fs=fs, output="sos")
    full, low = [], []
    t = np.arange(int(60 * fs)) / fs
    rng = np.random.default_rng(seed)
    zero, eye = np.zeros((len(t), 3)), np.broadcast_to(np.eye(3), (len(t), 3, 3))
    for _ in range(n_draws):
        tr = torso_track(t, spec, rng)
        m = apply_torso(tr, tr.yaw_extra, spec, zero, zero, eye)
        a = np.einsum("nji,nj->ni", rot_z(tr.yaw_extra), second_difference(t, m["shoulder_ecs"]))
        full.append(np.sqrt(np.mean(a ** 2, axis=0)))
        low.append(np.sqrt(np.mean(sosfiltfilt(sos, a, axis=0) ** 2, axis=0)))
    ds = ds or MocapDataset()
    cfull, clow = [], []
    for file in ds._file_list():
        j = mocap_torso_joints(ds, file)
        tf = torso_frame(j["left_shoulder"], j["right_shoulder"], j["spine_low"], j["spine_high"])
        a = np.einsum("nji,nj->ni", tf["r_world_from_tcs"], second_difference(j["t"], j["left_shoulder"]))
        cfull.append(np.sqrt(np.mean(a ** 2, axis=0)))
        clow.append(np.sqrt(np.mean(sosfiltfilt(sos, a, axis=0, padlen=min(27, len(a) - 1)) ** 2, axis=0)))
    med = lambda x: [float(v) for v in np.median(np.asarray(x), axis=0)]  # noqa: E731
    return {"model_full": med(full), "model_low": med(low), "clips_full": med(cfull), "clips_low": med(clow)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.torso_motion",
                                description="Measure the torso, skeleton, clock and mounting numbers of "
                                            "the real data that conf/dataset/sim_real.yaml uses.")
    p.add_argument("--what", choices=["mocap", "utd_mhad", "all"], default="all")
    p.add_argument("--per-clip", action="store_true", help="print every mocap clip's numbers too")
    p.add_argument("--check", metavar="SIM_YAML", help="instead: compare the torso model of this dataset yaml "
                   "(e.g. conf/dataset/sim_real.yaml) with the clips: shoulder acceleration rms, full band and < 2.5 Hz")
    args = p.parse_args(argv)
    if args.check:
        from omegaconf import OmegaConf

        spec = TorsoSpec(**OmegaConf.to_container(OmegaConf.load(args.check)).get("torso", {}))
        r = shoulder_accel_check(spec)
        print("left-shoulder acceleration rms (forward, left, up), m/s^2:")
        for k, v in r.items():
            print(f"  {k:11s} " + ", ".join(f"{x:.2f}" for x in v))
        return 0
    if args.what in ("mocap", "all"):
        m = measure_mocap()
        if args.per_clip:
            print(f"{'clip':40s} {'speed':>6s} {'f_b':>5s} {'bounce':>7s} {'sway':>6s} {'lean':>5s} {'yawrate':>7s} {'wander':>6s}")
            for name, c in m["clips"].items():
                print(f"{name:40s} {c['hip_speed_mps']:6.2f} {c['bounce_hz']:5.2f} {c['bounce_m']:7.4f} "
                      f"{c['sway_m']:6.4f} {c['lean_rms_deg']:5.1f} {c['yaw_rate_rms_dps']:7.1f} {c['wander_rms_m']:6.3f}")
        print(f"mocap: {m['n_walking']} walking clips (hip speed > {WALKING_SPEED_MPS} m/s), "
              f"{m['n_standing']} standing")
        print("mocap: left-shoulder acceleration rms (forward, left, up), median over clips, m/s^2: "
              + ", ".join(f"{v:.3f}" for v in m["shoulder_accel_rms_median"]))
        print("sim_real torso knobs (dataset.torso.*):")
        for k, v in m["preset"].items():
            print(f"  {k}: {v:.4g}")
    if args.what in ("utd_mhad", "all"):
        u = measure_utd_mhad()
        print(f"UTD-MHAD ({u['n_trials']} trials, {u['n_sync_estimates']} sync estimates):")
        for k, v in u.items():
            if k not in ("n_trials", "n_sync_estimates"):
                print(f"  {k}: {v:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
