"""Motion generators: range of motion, human speeds, smoothness, determinism, variation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtrak_bench.simulation import motion
from armtrak_bench.arm.model import ArmLengths, forward_kinematics, in_range_of_motion
from armtrak_bench.errors import ConfigError

ARMS = (ArmLengths(0.26, 0.22), ArmLengths(0.34, 0.29))  # the extremes of the simulated users


@pytest.fixture(scope="module")
def trajectories():
    """Every generator once per extreme arm (module-scoped: the IK gestures take a moment)."""
    out = []
    for i, arm in enumerate(ARMS):
        rng = np.random.default_rng(100 + i)
        user = motion.user_style(rng)
        out.append((arm, motion.free_form(60.0, arm, rng, style=user)))
        out.append((arm, motion.below_shoulder(60.0, arm, rng, style=user)))
        for name in motion.GESTURES:
            out.append((arm, motion.gesture(name, arm, rng, style=motion.repetition_style(user, rng),
                                            repetition=i)))
    return out


def test_joint_angles_stay_in_range(trajectories):
    for arm, traj in trajectories:
        assert traj.theta_deg.shape == (len(traj.t), 5)
        assert in_range_of_motion(traj.theta_deg).all(), traj.label


def test_speeds_are_human(trajectories):
    for arm, traj in trajectories:
        post = forward_kinematics(traj.theta_deg, arm)
        v_e = np.linalg.norm(np.diff(post.elbow, axis=0), axis=1) / np.diff(traj.t)
        v_w = np.linalg.norm(np.diff(post.wrist, axis=0), axis=1) / np.diff(traj.t)
        assert v_e.max() <= motion.MAX_ELBOW_SPEED_MPS, traj.label
        assert v_w.max() <= motion.MAX_WRIST_SPEED_MPS, traj.label
        assert v_w.max() > 0.3, traj.label  # and the arm does move


def test_elbow_stays_below_shoulder_in_below_shoulder_session(trajectories):
    seen = 0
    for arm, traj in trajectories:
        if traj.label == "below_shoulder":
            assert forward_kinematics(traj.theta_deg, arm).elbow[:, 2].max() < 0.0
            seen += 1
    assert seen == len(ARMS)
    # while free-form does raise the elbow
    assert max(forward_kinematics(tr.theta_deg, arm).elbow[:, 2].max()
               for arm, tr in trajectories if tr.label == "free_form") > 0.0


def test_every_trace_starts_in_a_relaxed_hang(trajectories):
    for arm, traj in trajectories:
        r0 = forward_kinematics(traj.theta_deg[0], arm).r_watch
        # watch x (the forearm) within 20 degrees of straight down
        assert r0[:, 0] @ [0.0, 0.0, -1.0] > np.cos(np.radians(20)), traj.label


def test_gestures_are_twice_differentiable():
    """The third difference / dt^3 (a jerk estimate) must not grow with the sampling rate.

    A jump in acceleration (a C1 join) makes it grow like 1/dt; for a C2 trajectory it converges.
    """
    arm = ARMS[0]
    for name in ("boxing", "square", "digits"):
        jerks = []
        for rate in (200.0, 1000.0):
            traj = motion.gesture(name, arm, np.random.default_rng(5), rate_hz=rate, repetition=4)
            w = forward_kinematics(traj.theta_deg, arm).wrist
            jerks.append(np.linalg.norm(np.diff(w, n=3, axis=0), axis=1).max() * rate**3)
        assert jerks[1] < 1.3 * jerks[0], (name, jerks)


def test_free_form_is_twice_differentiable():
    arm = ARMS[1]
    traj = motion.free_form(20.0, arm, np.random.default_rng(8), rate_hz=1000.0)
    coarse = traj.theta_deg[::5]
    j_fine = np.abs(np.diff(traj.theta_deg, n=3, axis=0)).max() * 1000.0**3
    j_coarse = np.abs(np.diff(coarse, n=3, axis=0)).max() * 200.0**3
    assert j_fine < 1.3 * j_coarse


def test_same_seed_same_trajectory_and_seeds_differ():
    arm = ARMS[0]
    for make in (lambda r: motion.free_form(20.0, arm, r), lambda r: motion.gesture("circle", arm, r)):
        a, b, c = make(np.random.default_rng(1)), make(np.random.default_rng(1)), make(np.random.default_rng(2))
        np.testing.assert_array_equal(a.theta_deg, b.theta_deg)
        assert a.theta_deg.shape != c.theta_deg.shape or not np.array_equal(a.theta_deg, c.theta_deg)


def test_repetitions_and_users_vary():
    arm = ARMS[0]
    rng = np.random.default_rng(4)
    users = [motion.user_style(rng) for _ in range(2)]
    reps = [motion.gesture("eating", arm, rng, style=motion.repetition_style(users[0], rng)) for _ in range(2)]
    other = motion.gesture("eating", arm, rng, style=motion.repetition_style(users[1], rng))

    def peak_posture(traj):  # the posture at the mouth: where the elbow is most flexed
        return traj.theta_deg[np.argmax(traj.theta_deg[:, 3])]

    rep_diff = np.abs(peak_posture(reps[0]) - peak_posture(reps[1])).max()
    user_diff = np.abs(peak_posture(reps[0]) - peak_posture(other)).max()
    assert rep_diff > 1.0 and user_diff > 1.0
    assert reps[0].t[-1] != reps[1].t[-1]  # timing varies too
    # but a repetition is still the same gesture: the hand comes up to the mouth each time
    for traj in reps + [other]:
        assert peak_posture(traj)[3] > 110.0


def test_digits_cycle_through_all_ten_and_ik_reaches_the_path():
    arm = ARMS[0]
    rng = np.random.default_rng(9)
    for rep in range(10):
        traj = motion.gesture("digits", arm, rng, repetition=rep)
        assert traj.info["digit"] == rep
        assert traj.info["ik_max_error_m"] < 0.01
        assert in_range_of_motion(traj.theta_deg).all()


def test_circle_is_drawn_as_a_circle():
    arm = ARMS[1]
    traj = motion.gesture("circle", arm, np.random.default_rng(3))
    w = forward_kinematics(traj.theta_deg, arm).wrist
    drawing = w[(traj.t >= traj.info["draw_start_s"]) & (traj.t <= traj.info["draw_end_s"])]
    assert np.ptp(drawing[:, 0]) < 0.02  # in a vertical plane x = const (IK error < 1 cm)
    # algebraic circle fit (Kasa): |p|^2 = 2 c.p + (r^2 - |c|^2), linear in c and the constant
    yz = drawing[:, 1:]
    sol = np.linalg.lstsq(np.c_[2 * yz, np.ones(len(yz))], (yz**2).sum(axis=1), rcond=None)[0]
    radius = np.linalg.norm(yz - sol[:2], axis=1)
    # the preset radius is 0.15 m times the user's amplitude (about +-10 %)
    assert 0.11 < radius.mean() < 0.19 and radius.std() < 0.01
    # and the path closes: the wrist ends the drawing where it began
    assert np.linalg.norm(drawing[-1] - drawing[0]) < 0.01


def test_wrist_jacobian_matches_finite_differences(rng):
    arm = ArmLengths(0.3, 0.25)
    theta = rng.uniform(motion.FULL_BOUNDS_DEG[:, 0], motion.FULL_BOUNDS_DEG[:, 1], (20, 5))
    jac = motion.wrist_jacobian(theta, arm)
    h = 1e-5
    numeric = np.stack([(forward_kinematics(theta + h * e, arm).wrist - forward_kinematics(theta - h * e, arm).wrist)
                        / (2 * h) for e in np.eye(5)], axis=2)
    np.testing.assert_allclose(jac, numeric, atol=1e-9)


def test_unknown_gesture_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="weight_lifting"):
        motion.gesture("juggling", ARMS[0], np.random.default_rng(0))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=5, max_size=5))
def test_bounded_coordinates_never_leave_the_range(x):
    theta = motion.from_free(np.array(x), motion.FULL_BOUNDS_DEG)
    assert in_range_of_motion(theta).all()
    inside = motion.from_free(np.clip(np.array(x), -2, 2), motion.FULL_BOUNDS_DEG)
    np.testing.assert_allclose(motion.from_free(motion.to_free(inside, motion.FULL_BOUNDS_DEG),
                                                motion.FULL_BOUNDS_DEG), inside, atol=1e-9)


def test_min_jerk_has_zero_velocity_and_acceleration_at_the_ends():
    s = np.linspace(0, 1, 20001)
    u = motion.min_jerk(s)
    # the quintic's derivatives in closed form: 30 s^2 (1-s)^2 and 60 s (1-s)(1-2s), both 0 at 0 and 1
    d1 = np.gradient(u, s, edge_order=2)
    d2 = np.gradient(d1, s, edge_order=2)
    np.testing.assert_allclose(d1, 30 * s**2 * (1 - s) ** 2, atol=1e-6)
    np.testing.assert_allclose(d2[2:-2], (60 * s * (1 - s) * (1 - 2 * s))[2:-2], atol=1e-4)
    assert u[0] == 0.0 and u[-1] == 1.0 and abs(d1[0]) < 1e-6 and abs(d1[-1]) < 1e-6
    assert np.all(np.diff(u) >= 0)
    assert motion.min_jerk(np.array([-1.0, 2.0])).tolist() == [0.0, 1.0]  # held outside [0, 1]
