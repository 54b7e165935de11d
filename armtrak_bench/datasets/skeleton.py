"""From skeleton joints (mocap, Kinect, any camera) to the torso frame and the arm in TCS.

Shared by the motion-capture, recorded and UTD-MHAD loaders. The torso frame is binding
(docs/conventions.md sec. 2): origin at the left shoulder, x forward, y left, z up, and the torso is taken as
upright, so TCS differs from the world frame by the facing yaw alone. Real torsos lean; the lean
is reported (``torso_lean_deg``) but, by the contract, not rotated away: ground truth in TCS then
carries the lean, exactly as a watch-only estimator sees it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, shoulder_angles_from_direction, wrap_into_range
from armtrak_bench.errors import DataError
from armtrak_bench.arm.frames import rot_x, rot_y


def _unit(v: np.ndarray, where: str, field: str) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-9) or not np.all(np.isfinite(n)):
        bad = int(np.flatnonzero((n[..., 0] < 1e-9) | ~np.isfinite(n[..., 0]))[0])
        raise DataError(where, field, f"is a zero-length or non-finite vector at frame {bad}",
                        "check that the skeleton's joints are distinct and finite in every frame")
    return v / n


def world_to_ecs(up_axis: str) -> np.ndarray:
    """A proper rotation taking a file's world frame to a z-up frame (ECS up to a constant yaw).

    ``up_axis`` is 'y' (BVH, Kinect), 'z' or '-y'/'-z' etc. Heading is arbitrary in mocap data, so
    only 'up' matters; the map is a cyclic permutation (det +1), never a reflection.
    """
    maps = {
        "z": np.eye(3),
        "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),  # (x,y,z) -> (z,x,y)
        "x": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
    }
    key = up_axis.lstrip("+-")
    if key not in maps:
        raise DataError("skeleton", "up_axis", f"'{up_axis}' is not an axis", "use 'x', 'y' or 'z' (or with '-')")
    m = maps[key]
    if up_axis.startswith("-"):
        m = np.diag([-1.0, 1.0, -1.0]) @ m  # flip up and one horizontal axis: still det +1
    return m


def torso_frame(left_shoulder: np.ndarray, right_shoulder: np.ndarray, spine_low: np.ndarray,
                spine_high: np.ndarray, where: str = "skeleton") -> dict[str, np.ndarray]:
    """Per-frame torso frame from shoulders and spine, all (F, 3) in a z-up world frame.

    y (left) is the horizontal part of right->left shoulder; z is world up; x = y cross z is
    forward. The shoulder line alone fixes the yaw because it stays horizontal when a person
    bends forward (the spine does not); the spine gives the lean, reported for diagnostics and
    checked by the recording loader (a lean near 90 deg means a wrong up axis).

    Returns origin (F, 3) = left shoulder, r_world_from_tcs (F, 3, 3), yaw (F,) unwrapped,
    lean_deg (F,), and handedness (F,): the cosine between x and the chest normal. That cosine
    is about +1 by construction (both flip with the shoulder line), so it cannot reveal a
    mirrored skeleton; :func:`in_range_of_motion_fraction` can (it uses the arm's poses).
    """
    ls, rs = np.asarray(left_shoulder, float), np.asarray(right_shoulder, float)
    lr = ls - rs
    lr_h = lr.copy()
    lr_h[..., 2] = 0.0
    y = _unit(lr_h, where, "left_shoulder - right_shoulder (horizontal)")
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), y.shape)
    x = np.cross(y, z)
    rot = np.stack([x, y, z], axis=-1)  # columns are the TCS axes in the world
    yaw = np.unwrap(np.arctan2(x[..., 1], x[..., 0]))
    spine = _unit(np.asarray(spine_high, float) - np.asarray(spine_low, float), where, "spine")
    lean = np.degrees(np.arccos(np.clip(spine[..., 2], -1.0, 1.0)))
    chest = np.cross(_unit(lr, where, "shoulders"), spine)
    chest_n = np.linalg.norm(chest, axis=-1)
    cos = np.einsum("...i,...i->...", chest, x) / np.maximum(chest_n, 1e-9)
    return {"origin": ls, "r_world_from_tcs": rot, "yaw": yaw, "lean_deg": lean, "handedness": cos}


def to_tcs(points_world: np.ndarray, origin: np.ndarray, r_world_from_tcs: np.ndarray) -> np.ndarray:
    """Points (F, 3) in the world -> TCS (F, 3)."""
    return np.einsum("fji,fj->fi", r_world_from_tcs, np.asarray(points_world) - origin)


def watch_rotation(elbow: np.ndarray, wrist: np.ndarray, dorsal: np.ndarray, where: str = "skeleton") -> np.ndarray:
    """R_watch (F, 3, 3) from elbow and wrist positions and a dorsal direction, all in one frame.

    Watch x = elbow->wrist; z = the dorsal direction made orthogonal to x (Gram-Schmidt); y = z x x.
    Projecting out the x part removes wrist flexion from a hand-based dorsal direction (flexion
    turns the hand about the watch y axis) while keeping the forearm's twist.
    """
    x = _unit(np.asarray(wrist, float) - np.asarray(elbow, float), where, "elbow->wrist")
    d = np.asarray(dorsal, float)
    z = _unit(d - np.einsum("...i,...i->...", d, x)[..., None] * x, where, "dorsal (orthogonal to the forearm)")
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def median_bone_length(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Median and interquartile range of |b - a| over frames (F, 3): robust to tracking glitches."""
    d = np.linalg.norm(np.asarray(b, float) - np.asarray(a, float), axis=-1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise DataError("skeleton", "bone", "has no finite frames", "check the skeleton stream")
    q1, med, q3 = np.percentile(d, [25, 50, 75])
    return float(med), float(q3 - q1)


def in_range_of_motion_fraction(elbow_tcs: np.ndarray, wrist_tcs: np.ndarray, margin_deg: float = 15.0) -> float:
    """Fraction of frames whose left-arm pose (elbow, wrist (F, 3) in TCS) the range of motion allows.

    The handedness check of a skeleton, needing no watch orientation: the shoulder angles
    theta1, theta2 follow from the elbow direction (both branches), the humeral rotation theta3
    and the elbow flexion theta4 from the forearm direction in the upper arm's frame
    (R_upper = Ry(-t1) Rx(t2) Rz(-t3), forearm = R_upper Ry(-t4) (0, 0, -1), arm_model.py).
    theta3 is left free with the arm nearly straight (flexion under 20 deg), where it is
    undefined. In a mirrored skeleton (a reflected frame, or every left/right name swapped) the
    torso frame's forward is the person's backward, so a pose appears with x negated: an elbow
    bent backward, which the range of motion refuses.
    """
    e = np.asarray(elbow_tcs, float)
    f = np.asarray(wrist_tcs, float) - e
    u = e / np.maximum(np.linalg.norm(e, axis=-1, keepdims=True), 1e-12)
    f = f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-12)
    t1s, t2s = shoulder_angles_from_direction(u)
    lo, hi = RANGE_OF_MOTION_DEG[:, 0] - margin_deg, RANGE_OF_MOTION_DEG[:, 1] + margin_deg
    ok = np.zeros(u.shape[0], dtype=bool)
    for b in range(2):
        t1, t2 = t1s[:, b], t2s[:, b]
        f_up = np.einsum("nji,nj->ni", rot_y(-t1) @ rot_x(t2), f)  # forearm in the frame of Rz(-t3)
        t4 = np.degrees(np.arccos(np.clip(-f_up[:, 2], -1.0, 1.0)))
        t3 = np.degrees(np.arctan2(-f_up[:, 1], f_up[:, 0]))
        inside = [wrap_into_range(np.degrees(t), lo[k], hi[k]) <= hi[k] for k, t in ((0, t1), (1, t2))]
        ok |= inside[0] & inside[1] & (t4 <= hi[3]) & ((t4 < 20.0) | (wrap_into_range(t3, lo[2], hi[2]) <= hi[2]))
    return float(np.mean(ok)) if ok.size else 1.0

def axis_name(v: np.ndarray) -> str:
    """The signed file axis ('x', '-y', ...) closest to the direction v (3,)."""
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


# ---------------------------------------------------------------------------------------------
# A Kinect-like ground truth for the simulator (sim_real): noisy joints, their own clock
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SkeletonTruthSpec:
    """How a simulated trace's ground truth is measured: by a camera skeleton (Kinect-like) with
    its own clock, instead of exactly (every default 0: exact truth at the IMU rate, as today).

    The truth is derived from the noisy joints exactly as the UTD-MHAD loader derives it: the
    torso frame from the two shoulders (yaw only), elbow and wrist in it from the left shoulder,
    and the watch orientation turned (by the smallest rotation) so that its x axis follows the
    noisy forearm (UTD-MHAD's truth orientation is anchored to the skeleton forearm).
    """

    joint_noise_m: float = 0.0
    """White per-frame noise of every joint, m rms per axis (UTD-MHAD's Kinect v1: 7 mm)."""
    joint_slow_error_m: float = 0.0
    """Slowly varying error of every joint (joints sliding inside the body), m rms per axis."""
    slow_error_hz: float = 1.0
    """Bandwidth of the slow error, Hz (its low-pass corner)."""
    rate_hz: float = 0.0
    """Frame rate of the truth, Hz (0: the IMU's rate, no resampling; UTD-MHAD's Kinect: 19)."""
    clock_offset_sd_s: float = 0.0
    """Constant per-trace offset of the truth's clock against the IMU's, s (normal, this std):
    truth frame k reports the pose of time t_k - offset."""
    clock_jitter_s: float = 0.0
    """Per-frame timing jitter of the truth, s rms (a frame's pose is that of a slightly different
    instant than its timestamp says)."""
    shoulder_width_m: float = 0.36
    """Distance between the two shoulders (the torso frame's yaw comes from their line), m."""

    def __post_init__(self):
        from armtrak_bench.errors import ConfigError

        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError("truth skeleton spec", f.name, f"{v!r} is not a finite number >= 0",
                                  f"set dataset.truth_skeleton.{f.name} >= 0 (0 switches it off)")
        for name, hi in (("joint_noise_m", 0.2), ("joint_slow_error_m", 0.2), ("clock_offset_sd_s", 1.0),
                         ("clock_jitter_s", 0.1), ("rate_hz", 1000.0), ("shoulder_width_m", 1.0)):
            if getattr(self, name) > hi:
                raise ConfigError("truth skeleton spec", name, f"{getattr(self, name)!r} is out of range",
                                  f"set dataset.truth_skeleton.{name} in [0, {hi}]")
        if not 0.05 <= self.slow_error_hz <= 20.0:
            raise ConfigError("truth skeleton spec", "slow_error_hz", f"{self.slow_error_hz!r} is out of range",
                              "set dataset.truth_skeleton.slow_error_hz in [0.05, 20] Hz")
        if 0 < self.rate_hz < 2.0:
            raise ConfigError("truth skeleton spec", "rate_hz", f"{self.rate_hz!r} Hz is too slow to score against",
                              "set dataset.truth_skeleton.rate_hz >= 2 Hz, or 0 for the IMU's rate")

    @property
    def active(self) -> bool:
        """False when the truth is exact and on the IMU's clock (today's simulator)."""
        return any(getattr(self, n) > 0 for n in ("joint_noise_m", "joint_slow_error_m", "rate_hz",
                                                   "clock_offset_sd_s", "clock_jitter_s"))


def _lowpass_noise(n: int, rate_hz: float, rms: float, corner_hz: float, rng: np.random.Generator,
                   dims: int) -> np.ndarray:
    """(n, dims) Gaussian noise low-passed at corner_hz (4th-order Butterworth magnitude, FFT), scaled
    to rms per column. No draw when rms is 0."""
    if rms <= 0:
        return np.zeros((n, dims))
    m = 2 * n
    f = np.fft.rfftfreq(m, 1.0 / rate_hz)
    spec = np.fft.rfft(rng.normal(size=(m, dims)), axis=0) / np.sqrt(1.0 + (f / corner_hz) ** 8)[:, None]
    x = np.fft.irfft(spec, m, axis=0)[:n]
    x = x - x.mean(axis=0)
    sd = x.std(axis=0)
    return x * np.where(sd > 0, rms / np.where(sd > 0, sd, 1.0), 0.0)


def _align_x(r: np.ndarray, x_new: np.ndarray) -> np.ndarray:
    """Rotations r (F, 3, 3) turned by the smallest rotation that takes their x axis onto x_new (F, 3)."""
    from scipy.spatial.transform import Rotation

    x_old = r[:, :, 0]
    x_new = x_new / np.linalg.norm(x_new, axis=1, keepdims=True)
    axis = np.cross(x_old, x_new)
    s = np.linalg.norm(axis, axis=1)
    c = np.einsum("ni,ni->n", x_old, x_new)
    angle = np.arctan2(s, c)
    rv = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-12)[:, None] * angle[:, None], 0.0)
    return Rotation.from_rotvec(rv).as_matrix() @ r


def skeleton_truth(t: np.ndarray, joints_world: dict[str, np.ndarray], r_watch_world: np.ndarray,
                   spec: SkeletonTruthSpec, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Ground truth as a camera skeleton measures it, from the exact world motion on the IMU grid t.

    joints_world: left_shoulder, right_shoulder, left_elbow, left_wrist (N, 3) each, z up;
    r_watch_world (N, 3, 3) the arm's watch frame in the world. Returns t (the truth's own
    timestamps), elbow, wrist, r_watch (TCS) and yaw. Draws in the order: clock offset, jitter,
    slow error, white noise.
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, float)
    if spec.rate_hz > 0:
        n = int(np.floor((t[-1] - t[0]) * spec.rate_hz + 1e-9)) + 1
        t_lab = t[0] + np.arange(n) / spec.rate_hz
    else:
        t_lab = t.copy()
    n = t_lab.shape[0]
    offset = rng.normal(0.0, spec.clock_offset_sd_s) if spec.clock_offset_sd_s > 0 else 0.0
    jitter = rng.normal(0.0, spec.clock_jitter_s, n) if spec.clock_jitter_s > 0 else np.zeros(n)
    tau = np.clip(t_lab - offset + jitter, t[0], t[-1])  # the instant whose pose frame k holds
    names = ("left_shoulder", "right_shoulder", "left_elbow", "left_wrist")
    pos = {k: np.column_stack([np.interp(tau, t, joints_world[k][:, i]) for i in range(3)]) for k in names}
    rate = spec.rate_hz if spec.rate_hz > 0 else (len(t) - 1) / (t[-1] - t[0])
    for k in names:
        pos[k] = pos[k] + _lowpass_noise(n, rate, spec.joint_slow_error_m, spec.slow_error_hz, rng, 3)
    for k in names:
        if spec.joint_noise_m > 0:
            pos[k] = pos[k] + rng.normal(0.0, spec.joint_noise_m, (n, 3))
    mid = 0.5 * (pos["left_shoulder"] + pos["right_shoulder"])
    tf = torso_frame(pos["left_shoulder"], pos["right_shoulder"], mid - [0.0, 0.0, 0.45], mid, "simulated skeleton")
    r_tcs = tf["r_world_from_tcs"]
    elbow = to_tcs(pos["left_elbow"], pos["left_shoulder"], r_tcs)
    wrist = to_tcs(pos["left_wrist"], pos["left_shoulder"], r_tcs)
    r_world = Slerp(t, Rotation.from_matrix(r_watch_world))(tau).as_matrix()
    r_watch_tcs = np.einsum("nji,njk->nik", r_tcs, r_world)
    r_watch_tcs = _align_x(r_watch_tcs, wrist - elbow)
    return {"t": t_lab, "elbow": elbow, "wrist": wrist, "r_watch": r_watch_tcs, "yaw": tf["yaw"]}
