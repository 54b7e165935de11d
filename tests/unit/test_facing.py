"""Facing-direction module on constructed postures."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from armtrak_bench.arm.model import ArmLengths, RELAXED_HANG_DEG, forward_kinematics
from armtrak_bench.errors import ConfigError
from armtrak_bench.orientation.facing import FacingDetector, facing_metrics, hang_heading, wrap_angle
from armtrak_bench.arm.frames import rot_x, rot_z

ARM = ArmLengths(0.28, 0.25)
FS = 100.0


def posture_rotations(theta_deg: np.ndarray) -> np.ndarray:
    return forward_kinematics(np.asarray(theta_deg, float), ARM).r_watch


def segments(*parts):
    """Concatenate (seconds, r_tcs (3, 3) or (n, 3, 3), yaw_rad, gyro_norm) segments into ECS."""
    rs, yaws, gyro = [], [], []
    for seconds, r_tcs, yaw, wnorm in parts:
        n = int(round(seconds * FS))
        r = np.broadcast_to(r_tcs, (n, 3, 3)) if np.ndim(r_tcs) == 2 else r_tcs[:n]
        rs.append(rot_z(yaw) @ r)
        yaws.append(np.full(n, yaw))
        gyro.append(np.tile([wnorm, 0.0, 0.0], (n, 1)))
    r = np.concatenate(rs)
    return np.arange(len(r)) / FS, r, np.concatenate(yaws), np.concatenate(gyro)


HANG = posture_rotations(RELAXED_HANG_DEG)
RAISED = posture_rotations([90.0, 10.0, 0.0, 30.0, 90.0])  # arm forward: no hang


@given(st.floats(-np.pi, np.pi))
@settings(max_examples=30, deadline=None)
def test_hang_heading_is_the_torso_yaw(yaw):
    assert abs(wrap_angle(hang_heading(rot_z(yaw) @ HANG) - yaw)) < 1e-9


def test_relaxed_hang_has_watch_x_down_and_minus_y_forward():
    assert np.allclose(HANG[:, 0], [0, 0, -1], atol=1e-12)
    assert np.allclose(-HANG[:, 1], [1, 0, 0], atol=1e-12)


def test_detects_hang_and_redetects_after_a_turn():
    yaw1, yaw2 = np.radians(20.0), np.radians(-110.0)
    t, r, yaw, gyro = segments((2.0, RAISED, yaw1, 2.0), (1.5, HANG, yaw1, 0.1),
                               (3.0, RAISED, yaw2, 2.0), (1.5, HANG, yaw2, 0.1))
    det = FacingDetector(window_s=0.75, redetect=True)
    tr = det.track(t, r, gyro)
    first_only = FacingDetector(window_s=0.75, redetect=False).track(t, r, gyro)
    assert np.allclose(first_only.yaw, yaw1) and first_only.fixes[-1] < int(4.0 * FS)
    # No fix during the first 2 s of motion and the first 0.75 s of the hang.
    first_fix = tr.fixes[0]
    assert np.isclose(t[first_fix], 2.0 + 0.75 - 1 / FS, atol=1.5 / FS)
    assert not tr.ok[:first_fix].any() and tr.ok[first_fix:].all()
    # Before the second hang the old yaw is held; after it the new one is read.
    assert np.isclose(tr.yaw[int(4.0 * FS)], yaw1)
    assert np.isclose(tr.yaw[-1], yaw2)
    m = facing_metrics(tr, yaw, t)
    assert m["facing_episodes"] == 2
    assert np.isclose(m["facing_no_fix_s"], 2.75, atol=0.02)
    # Errors: zero at the hangs; 130 deg during the turn's held-over stretch (3 s + 0.75 s).
    err = np.degrees(np.abs(wrap_angle(tr.yaw - yaw)))
    assert np.isclose(err.max(), 130.0)
    assert np.isclose((err[tr.ok] > 1).sum() / FS, 3.75, atol=0.02)


def test_swinging_or_tilted_arm_is_not_a_hang():
    tilted = rot_x(np.radians(30.0)) @ HANG  # arm 30 deg out to the side
    t, r, _, gyro = segments((2.0, HANG, 0.0, 1.5), (2.0, tilted, 0.0, 0.0))
    tr = FacingDetector(hang_tol_deg=15.0, swing_tol_rad_s=0.5, mode="hang").track(t, r, gyro)
    # A still, hanging watch that accelerates (e.g. the user walks briskly) is no hang either.
    t2, r2, _, g2 = segments((2.0, HANG, 0.0, 0.0))
    f2 = np.tile([9.80665 + 1.0, 0.0, 0.0], (len(t2), 1))
    assert FacingDetector().track(t2, r2, g2, f2).fixes.size == 0
    assert FacingDetector().track(t2, r2, g2, f2 * 9.80665 / f2[0, 0]).fixes.size > 0
    assert tr.fixes.size == 0 and not tr.ok.any()
    assert np.isnan(facing_metrics(tr, np.zeros_like(t), t)["facing_err_deg_median"])


def test_small_pendulum_swing_still_fixes_with_the_mean_heading():
    """A hang swinging +-8 deg forward-back and twisting +-6 deg about the vertical: single
    samples are up to 6 deg off, the window's circular mean is not."""
    from armtrak_bench.arm.frames import rot_y

    n = int(3 * FS)
    phase = 2 * np.pi * 1.0 * np.arange(n) / FS  # a 0.75 s window spans 3/4 of a period...
    swing = np.radians(8.0) * np.sin(phase)
    twist = np.radians(6.0) * np.sin(4 * phase)  # ...and exactly 3 twist periods
    r_tcs = rot_z(twist) @ rot_y(swing) @ HANG
    assert np.degrees(np.abs(hang_heading(r_tcs))).max() > 5.9
    yaw = np.radians(45.0)
    t, r, yaws, gyro = segments((3.0, r_tcs, yaw, 0.3))
    tr = FacingDetector().track(t, r, gyro)
    assert tr.ok[-1]
    assert facing_metrics(tr, yaws, t)["facing_err_deg_median"] < 0.5


def test_bad_knobs_are_refused():
    with pytest.raises(ConfigError, match="hang_tol_deg"):
        FacingDetector(hang_tol_deg=95)
    with pytest.raises(ConfigError, match="window_s"):
        FacingDetector(window_s=0)


def test_a_later_gap_does_not_change_earlier_fixes():
    """Causality: dropping samples after the first hang leaves the track before the gap as it was."""
    t, r, yaw, gyro = segments((1.5, HANG, 0.4, 0.1), (4.0, RAISED, 0.4, 2.0), (1.5, HANG, -0.3, 0.1))
    det = FacingDetector(redetect=True)
    full = det.track(t, r, gyro)
    keep = (t < 3.0) | (t > 4.5)
    gap = det.track(t[keep], r[keep], gyro[keep])
    before = t[keep] < 3.0
    assert np.array_equal(gap.yaw[before], full.yaw[t < 3.0])
    assert np.array_equal(gap.ok[before], full.ok[t < 3.0])
