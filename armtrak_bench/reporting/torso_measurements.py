"""Measurements of real data that set the ``sim_real`` preset's torso, truth, clock and mounting
knobs (docs/simulator.md, "sim_real"): torso bounce, sway, wander, lean and turning from the
motion-capture clips; Kinect joint noise, skeleton rate, clock offset and jitter and the watch's
mounting error from UTD-MHAD; and a check of the model's shoulder acceleration against the clips'.

    python -m armtrak_bench.commands.torso_motion            # prints every number the preset uses
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from armtrak_bench.simulation.torso_motion import TorsoSpec, apply_torso, torso_track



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

    from armtrak_bench.datasets.bvh import read_bvh, world_poses
    from armtrak_bench.datasets.mocap import S_MIRROR, UNITS_M
    from armtrak_bench.datasets.skeleton import world_to_ecs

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
    from armtrak_bench.simulation.imu import second_difference
    from armtrak_bench.datasets.skeleton import torso_frame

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
    from armtrak_bench.datasets.mocap import MocapDataset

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

    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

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

    from armtrak_bench.datasets.mocap import MocapDataset
    from armtrak_bench.simulation.imu import second_difference
    from armtrak_bench.datasets.skeleton import torso_frame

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
