"""The five-angle arm model (docs/conventions.md sec. 3; binding).

All zero is the left arm hanging straight down, palm facing forward. Angles in degrees at the
API; the kernels take radians.

    R_upper   = Ry(-theta1) Rx(theta2) Rz(-theta3)
    R_forearm = R_upper Ry(-theta4) Rz(-theta5)
    elbow     = R_upper @ (0, 0, -l_u)
    wrist     = elbow + R_forearm @ (0, 0, -l_f)
    R_watch   = R_forearm @ C
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armtrak_bench.errors import DataError
from armtrak_bench.arm.frames import WATCH_FROM_FOREARM, rot_x, rot_y, rot_z

ANGLE_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5")

# Range of motion, degrees (paper Table 1): rows theta1..theta5, columns (min, max).
RANGE_OF_MOTION_DEG = np.array(
    [
        [-60.0, 180.0],  # shoulder flexion
        [-40.0, 120.0],  # shoulder abduction
        [-30.0, 120.0],  # humeral internal rotation
        [0.0, 150.0],  # elbow flexion
        [0.0, 180.0],  # forearm pronation
    ]
)

RELAXED_HANG_DEG = np.array([0.0, 0.0, 0.0, 0.0, 90.0])
"""Arm hanging, palm toward the thigh: watch x points down and watch -y forward (the FDM posture)."""

# Plausible adult limb lengths (metres) used to refuse implausible metadata.
PLAUSIBLE_UPPER_ARM_M = (0.15, 0.45)
PLAUSIBLE_FOREARM_M = (0.12, 0.40)


@dataclass(frozen=True)
class ArmLengths:
    """Limb lengths of one user, metres."""

    upper_arm: float
    """Shoulder to elbow, m."""
    forearm: float
    """Elbow to wrist (the watch), m."""

    def __post_init__(self):
        for name, value, (lo, hi) in (
            ("upper_arm", self.upper_arm, PLAUSIBLE_UPPER_ARM_M),
            ("forearm", self.forearm, PLAUSIBLE_FOREARM_M),
        ):
            if not np.isfinite(value) or not lo <= value <= hi:
                raise DataError(
                    "arm lengths",
                    name,
                    f"{value!r} m is not a plausible adult limb length ({lo}-{hi} m)",
                    "give the length in metres (not cm or mm), measured from the skeleton or the user",
                )

    @property
    def total(self) -> float:
        return self.upper_arm + self.forearm


@dataclass(frozen=True)
class Posture:
    """Positions (TCS, metres) and watch orientation for a batch of joint-angle vectors."""

    elbow: np.ndarray  # (..., 3)
    wrist: np.ndarray  # (..., 3)
    r_watch: np.ndarray  # (..., 3, 3), columns are the watch axes in TCS


def upper_arm_rotation(theta_rad: np.ndarray) -> np.ndarray:
    """R_upper for angles (..., >=3) in radians."""
    t = np.asarray(theta_rad, dtype=float)
    return rot_y(-t[..., 0]) @ rot_x(t[..., 1]) @ rot_z(-t[..., 2])


def forearm_rotation(theta_rad: np.ndarray) -> np.ndarray:
    """R_forearm for angles (..., 5) in radians."""
    t = np.asarray(theta_rad, dtype=float)
    return upper_arm_rotation(t) @ rot_y(-t[..., 3]) @ rot_z(-t[..., 4])


def forward_kinematics(theta_deg: np.ndarray, arm: ArmLengths) -> Posture:
    """Elbow, wrist and R_watch (TCS) for joint angles (..., 5) in degrees."""
    t = np.radians(np.asarray(theta_deg, dtype=float))
    r_up = upper_arm_rotation(t)
    r_fo = r_up @ rot_y(-t[..., 3]) @ rot_z(-t[..., 4])
    elbow = -arm.upper_arm * r_up[..., :, 2]
    wrist = elbow - arm.forearm * r_fo[..., :, 2]
    return Posture(elbow=elbow, wrist=wrist, r_watch=r_fo @ WATCH_FROM_FOREARM)


def elbow_direction(theta1_rad: np.ndarray, theta2_rad: np.ndarray) -> np.ndarray:
    """Unit elbow direction, eq. (1): (cos t2 sin t1, sin t2, -cos t1 cos t2)."""
    t1 = np.asarray(theta1_rad, dtype=float)
    t2 = np.asarray(theta2_rad, dtype=float)
    return np.stack([np.cos(t2) * np.sin(t1), np.sin(t2), -np.cos(t1) * np.cos(t2)], axis=-1)


def shoulder_angles_from_direction(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both (theta1, theta2) branches (radians) that put the elbow along unit direction u (..., 3).

    Returns arrays of shape (..., 2): branch 0 has theta2 in [-90, 90] deg, branch 1 has
    theta2 = 180 - branch 0 (the arm raised past horizontal sideways). theta1 is wrapped to
    (-180, 180]. At the poles (u = +-y) theta1 is undefined and 0 is returned.
    """
    u = np.asarray(u, dtype=float)
    s2 = np.clip(u[..., 1], -1.0, 1.0)
    t2a = np.arcsin(s2)
    t2b = np.pi - t2a
    # cos(t2b) = -cos(t2a): theta1 flips by pi on branch 1.
    # "+ 0.0" turns -0.0 into +0.0 so that at the poles atan2 gives 0, as documented.
    t1a = np.arctan2(u[..., 0], -u[..., 2] + 0.0)
    t1b = np.arctan2(-u[..., 0] + 0.0, u[..., 2] + 0.0)
    return np.stack([t1a, t1b], axis=-1), np.stack([t2a, t2b], axis=-1)


def in_range_of_motion(theta_deg: np.ndarray, margin_deg: float = 0.0) -> np.ndarray:
    """True where every angle (..., 5) lies inside the range of motion widened by margin_deg."""
    t = np.asarray(theta_deg, dtype=float)
    lo = RANGE_OF_MOTION_DEG[:, 0] - margin_deg
    hi = RANGE_OF_MOTION_DEG[:, 1] + margin_deg
    return np.all((t >= lo) & (t <= hi), axis=-1)


def wrap_into_range(angle_deg: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Shift angles by multiples of 360 so they land in [lo, lo + 360); callers test <= hi."""
    a = np.asarray(angle_deg, dtype=float)
    return lo + np.mod(a - lo, 360.0)


def sample_in_range(rng: np.random.Generator, n: int) -> np.ndarray:
    """n joint-angle vectors drawn uniformly inside the range of motion, degrees (n, 5)."""
    lo, hi = RANGE_OF_MOTION_DEG[:, 0], RANGE_OF_MOTION_DEG[:, 1]
    return lo + (hi - lo) * rng.random((n, 5))
