"""From skeleton joints (mocap, Kinect, any camera) to the torso frame and the arm in TCS.

Shared by the motion-capture, recorded and UTD-MHAD loaders. The torso frame is binding
(docs/conventions.md sec. 2): origin at the left shoulder, x forward, y left, z up, and the torso is taken as
upright, so TCS differs from the world frame by the facing yaw alone. Real torsos lean; the lean
is reported (``torso_lean_deg``) but, by the contract, not rotated away: ground truth in TCS then
carries the lean, exactly as a watch-only estimator sees it.
"""

from __future__ import annotations

import numpy as np

from .arm_model import RANGE_OF_MOTION_DEG, shoulder_angles_from_direction, wrap_into_range
from .errors import DataError
from .frames import rot_x, rot_y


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
