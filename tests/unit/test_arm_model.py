"""The five-angle arm model against closed forms and invariants (docs/conventions.md sec. 3)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import (
    RANGE_OF_MOTION_DEG,
    RELAXED_HANG_DEG,
    ArmLengths,
    elbow_direction,
    forward_kinematics,
    in_range_of_motion,
    sample_in_range,
    shoulder_angles_from_direction,
    wrap_into_range,
)
from armtrak_bench.errors import DataError
from armtrak_bench.arm.frames import WATCH_FROM_FOREARM

ARM = ArmLengths(upper_arm=0.31, forearm=0.26)

angles = st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in RANGE_OF_MOTION_DEG])


def _scipy_chain(theta_deg):
    """R_upper and R_forearm composed by scipy (intrinsic 'YXZ' = Ry Rx Rz), independent of frames.py."""
    t1, t2, t3, t4, t5 = theta_deg
    r_up = Rotation.from_euler("YXZ", [-t1, t2, -t3], degrees=True)
    r_fo = r_up * Rotation.from_euler("YZ", [-t4, -t5], degrees=True)
    return r_up.as_matrix(), r_fo.as_matrix()


@settings(max_examples=200, deadline=None, derandomize=True)
@given(angles)
def test_limb_lengths_preserved(theta):
    p = forward_kinematics(np.array(theta), ARM)
    assert np.linalg.norm(p.elbow) == pytest.approx(ARM.upper_arm, abs=1e-12)
    assert np.linalg.norm(p.wrist - p.elbow) == pytest.approx(ARM.forearm, abs=1e-12)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(angles)
def test_elbow_closed_form_eq1(theta):
    t1, t2 = np.radians(theta[0]), np.radians(theta[1])
    expected = ARM.upper_arm * np.array([np.cos(t2) * np.sin(t1), np.sin(t2), -np.cos(t1) * np.cos(t2)])
    p = forward_kinematics(np.array(theta), ARM)
    np.testing.assert_allclose(p.elbow, expected, atol=1e-12)
    np.testing.assert_allclose(elbow_direction(t1, t2) * ARM.upper_arm, expected, atol=1e-12)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(angles)
def test_fk_matches_scipy_chain(theta):
    r_up, r_fo = _scipy_chain(theta)
    p = forward_kinematics(np.array(theta), ARM)
    np.testing.assert_allclose(p.elbow, r_up @ [0, 0, -ARM.upper_arm], atol=1e-12)
    np.testing.assert_allclose(p.wrist, p.elbow + r_fo @ [0, 0, -ARM.forearm], atol=1e-12)
    np.testing.assert_allclose(p.r_watch, r_fo @ WATCH_FROM_FOREARM, atol=1e-12)
    # eq. (7): the watch x axis is the forearm.
    np.testing.assert_allclose(p.wrist, p.elbow + p.r_watch @ [ARM.forearm, 0, 0], atol=1e-12)
    assert np.linalg.det(p.r_watch) == pytest.approx(1.0, abs=1e-12)


def test_watch_frame_is_right_handed():
    c = WATCH_FROM_FOREARM
    np.testing.assert_allclose(c @ c, np.eye(3))
    assert np.linalg.det(c) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(c[:, 2], c[:, 0]), c[:, 1])  # y = z cross x


def test_all_zero_hangs_down_palm_forward():
    p = forward_kinematics(np.zeros(5), ARM)
    np.testing.assert_allclose(p.elbow, [0, 0, -ARM.upper_arm], atol=1e-15)
    np.testing.assert_allclose(p.wrist, [0, 0, -ARM.total], atol=1e-15)
    # Palm forward on the left arm: the watch face (dorsal side) faces backward.
    np.testing.assert_allclose(p.r_watch[:, 2], [-1, 0, 0], atol=1e-15)


def test_relaxed_hang_watch_x_down_and_minus_y_forward():
    p = forward_kinematics(RELAXED_HANG_DEG, ARM)
    np.testing.assert_allclose(p.r_watch[:, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(-p.r_watch[:, 1], [1, 0, 0], atol=1e-15)
    # Palm toward the thigh (medial, -y for a left arm): the watch face looks outward, +y.
    np.testing.assert_allclose(p.r_watch[:, 2], [0, 1, 0], atol=1e-15)


def test_flexion_moves_elbow_forward_and_abduction_sideways():
    fwd = forward_kinematics(np.array([90.0, 0, 0, 0, 0]), ARM)
    np.testing.assert_allclose(fwd.elbow, [ARM.upper_arm, 0, 0], atol=1e-12)
    side = forward_kinematics(np.array([0, 90.0, 0, 0, 0]), ARM)
    np.testing.assert_allclose(side.elbow, [0, ARM.upper_arm, 0], atol=1e-12)  # left arm: +y
    bent = forward_kinematics(np.array([0, 0, 0, 90.0, 0]), ARM)
    np.testing.assert_allclose(bent.wrist - bent.elbow, [ARM.forearm, 0, 0], atol=1e-12)  # forward
    inward = forward_kinematics(np.array([0, 0, 90.0, 90.0, 0]), ARM)
    np.testing.assert_allclose(inward.wrist - inward.elbow, [0, -ARM.forearm, 0], atol=1e-12)  # belly


@settings(max_examples=200, deadline=None, derandomize=True)
@given(angles)
def test_shoulder_branches_reproduce_direction(theta):
    u = forward_kinematics(np.array(theta), ARM).elbow / ARM.upper_arm
    t1, t2 = shoulder_angles_from_direction(u)
    np.testing.assert_allclose(elbow_direction(t1, t2), np.stack([u, u]), atol=1e-9)
    # One of the two branches is the posture's own (t1, t2) modulo 360.
    own = [np.allclose(np.mod(np.degrees([a, b]) - theta[:2] + 180, 360) - 180, 0, atol=1e-6)
           for a, b in zip(t1, t2)]
    if abs(np.cos(np.radians(theta[1]))) > 1e-6:
        assert any(own)


def test_range_of_motion_and_wrapping():
    lo, hi = RANGE_OF_MOTION_DEG[:, 0], RANGE_OF_MOTION_DEG[:, 1]
    assert in_range_of_motion(lo) and in_range_of_motion(hi)
    assert not in_range_of_motion(hi + [0, 0, 0, 0, 1e-6])
    assert in_range_of_motion(hi + 0.5, margin_deg=0.5)
    w = wrap_into_range(np.array([-200.0, 170.0, 530.0]), -30.0, 120.0)
    np.testing.assert_allclose(w, [160.0, 170.0, 170.0])
    assert np.all(in_range_of_motion(sample_in_range(np.random.default_rng(0), 1000)))


@pytest.mark.parametrize("field,value", [("upper_arm", 31.0), ("forearm", 0.0), ("upper_arm", np.nan)])
def test_implausible_lengths_refused(field, value):
    kw = {"upper_arm": 0.3, "forearm": 0.25, field: value}
    with pytest.raises(DataError, match=field):
        ArmLengths(**kw)
