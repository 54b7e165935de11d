"""Frames and elementary rotations (docs/conventions.md sec. 2; binding).

- TCS (torso): origin at the left shoulder, x forward, y left, z up.
- ECS (earth): East-North-Up. R_ecs_from_tcs = Rz(psi), psi the torso's facing yaw.
- Watch: x along the forearm (elbow to wrist), z out of the watch face, y = z cross x.
- Quaternions are scalar-last (x, y, z, w), as scipy stores them.

Accelerometers measure specific force f = R_w^T (a - g); gyroscopes the angular velocity in the
watch frame; magnetometers R_w^T m_ecs.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

G = 9.80665
"""Standard gravity, m/s^2."""

GRAVITY = np.array([0.0, 0.0, -G])
"""Gravity vector in TCS and ECS (both have z up)."""

# Columns are the watch x, y, z axes expressed in the forearm frame (docs/conventions.md sec. 3).
# C is symmetric and its own inverse.
WATCH_FROM_FOREARM = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])


def rot_x(angle_rad: np.ndarray | float) -> np.ndarray:
    """Right-handed rotation about x; broadcasts over a leading shape of angles -> (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(a.shape + (3, 3))


def rot_y(angle_rad: np.ndarray | float) -> np.ndarray:
    """Right-handed rotation about y -> (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(a.shape + (3, 3))


def rot_z(angle_rad: np.ndarray | float) -> np.ndarray:
    """Right-handed rotation about z -> (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(a.shape + (3, 3))


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """(..., 4) scalar-last quaternions -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat_xyzw, dtype=float)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) scalar-last quaternions."""
    m = np.asarray(matrix, dtype=float)
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(m.shape[:-2] + (4,))


def tcs_to_ecs(yaw_rad: np.ndarray | float) -> np.ndarray:
    """R_ecs_from_tcs = Rz(psi) for the torso's facing yaw psi."""
    return rot_z(yaw_rad)


def mirror_y(vectors: np.ndarray) -> np.ndarray:
    """Reflect vectors (..., 3) through the x-z plane: how right-arm data become a left arm."""
    out = np.array(vectors, dtype=float, copy=True)
    out[..., 1] *= -1.0
    return out


def mirror_rotation_y(matrix: np.ndarray) -> np.ndarray:
    """Mirror rotations (..., 3, 3) through the x-z plane: S R S with S = diag(1, -1, 1).

    A rotation that maps frame A to frame B maps the mirrored frames the same way after
    conjugation by the reflection; the result is again a proper rotation.
    """
    s = np.array([1.0, -1.0, 1.0])
    return np.asarray(matrix) * s[:, None] * s[None, :]


def angle_between_rotations_deg(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) between rotation matrices (..., 3, 3)."""
    rel = np.einsum("...ji,...jk->...ik", r1, r2)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def mirror_specific_force(f_watch: np.ndarray) -> np.ndarray:
    """Accelerometer (or magnetometer) samples of a right-wrist watch, as the mirrored left wrist reads them.

    With R' = S R S (see mirror_rotation_y) and S g = g: f' = R'^T (S a - g) = S f.
    """
    return mirror_y(f_watch)


def mirror_angular_rate(w_watch: np.ndarray) -> np.ndarray:
    """Gyroscope samples of a right-wrist watch as the mirrored left wrist reads them.

    Angular velocity is a pseudovector: [w']x = S [w]x S = [det(S) S w]x, so w' = -S w.
    """
    out = np.array(w_watch, dtype=float, copy=True)
    out[..., 0] *= -1.0
    out[..., 2] *= -1.0
    return out
