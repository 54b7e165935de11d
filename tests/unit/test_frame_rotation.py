"""The torso frame's rotation (hmm/frame_rotation.py): the rotating-frame identity against numerical
differentiation of a rotated track, the TCS rate recovered from a gyro and a view's orientation,
the correction against the simulator's own IMU synthesis, and the knob's wiring."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm.frame_rotation import (frame_acceleration, frame_corrected_trace,
                                              frame_terms_of_track, tcs_angular_velocity)
from armtrak_bench.types import SensorStream, TorsoView


def _frame(t):
    """R_world_from_tcs(t): a rotation vector that turns about every axis, not only yaw."""
    return Rotation.from_rotvec(np.stack([0.3 * np.sin(0.7 * t), 0.2 * np.cos(1.1 * t) - 0.2,
                                          0.8 * np.sin(0.9 * t) + 0.4 * t], axis=-1))


def _track(t):
    """p(t) in the rotating frame, m."""
    return np.stack([0.3 + 0.1 * np.sin(2.0 * t), 0.2 * np.cos(1.5 * t), -0.25 + 0.05 * t], axis=-1)


def _d(f, t, h=1e-4):
    return (f(t + h) - f(t - h)) / (2 * h)


def _dd(f, t, h=1e-3):
    return (f(t + h) - 2 * f(t) + f(t - h)) / h**2


def _omega(t, h=1e-5):
    """w in the rotating frame's coordinates: vee(R^T R'), by central differences."""
    return (_frame(t - h).inv() * _frame(t + h)).as_rotvec() / (2 * h)


def test_the_frame_terms_are_what_a_rotated_track_accelerates_by():
    t = np.linspace(0.5, 6.0, 23)
    world = lambda s: _frame(s).apply(_track(s))  # noqa: E731  (the frame's origin fixed)
    inertial_in_frame = _frame(t).inv().apply(_dd(world, t))
    omega = _omega(t)
    omega_dot = _d(_omega, t, 1e-3)
    predicted = _dd(_track, t) + frame_acceleration(omega, omega_dot, _track(t), _d(_track, t))
    np.testing.assert_allclose(predicted, inertial_in_frame, atol=2e-4)
    # and the terms are not negligible on this track (the test would pass vacuously otherwise)
    assert np.abs(inertial_in_frame - _dd(_track, t)).max() > 0.3


def test_a_fixed_frame_has_no_frame_terms_and_a_spin_gives_the_centripetal_term():
    p = np.array([[0.3, 0.1, -0.2]])
    zero = np.zeros((1, 3))
    np.testing.assert_array_equal(frame_acceleration(zero, zero, p, np.ones((1, 3))), zero)
    w = np.array([[0.0, 0.0, 2.0]])  # constant yaw rate, point at rest in the frame
    np.testing.assert_allclose(frame_acceleration(w, zero, p, zero), [[-1.2, -0.4, 0.0]])


def _view_and_gyro(rate_hz=200.0, duration=6.0):
    """A TCS turning with yaw(t); the watch turning inside it; the gyro the watch's inertial
    rate in its own frame as the project synthesises it (``ideal_angular_rate``: forward
    differences); and the TCS's yaw rate over each sample interval (the forward difference of
    the yaw, which is what that convention makes the TCS's rate)."""
    from armtrak_bench.simulation.imu import ideal_angular_rate

    t = np.arange(0.0, duration, 1.0 / rate_hz)
    yaw = 0.6 * np.sin(0.8 * t) + 0.3 * t
    tcs = Rotation.from_euler("z", yaw[:, None])
    watch_in_tcs = Rotation.from_rotvec(np.stack(
        [0.5 * np.sin(1.3 * t), 0.4 * np.cos(0.9 * t), 0.7 * np.sin(0.5 * t) + 0.1], axis=-1))
    gyro = ideal_angular_rate(t, (tcs * watch_in_tcs).as_matrix())
    view = TorsoView(t=t, quat_watch=watch_in_tcs.as_quat(), accel=np.zeros((len(t), 3)),
                     source="synthetic")
    yaw_rate = np.append(np.diff(yaw) / np.diff(t), np.nan)
    return view, SensorStream(name="gyro", t=t, data=gyro, unit="rad/s"), yaw_rate


def test_the_tcs_rate_is_recovered_from_the_gyro_and_the_view():
    view, gyro, yaw_rate = _view_and_gyro()
    omega = tcs_angular_velocity(view, gyro)
    # sample by sample: the view's forward rate and the gyro's cancel but for the TCS's turn, up
    # to the second-order (Baker-Campbell-Hausdorff) term of composing two rotations per sample
    # (under 1e-6 rad/s here; central differences, the wrong convention, are 4e-4 off)
    np.testing.assert_allclose(omega[:-1, 2], yaw_rate[:-1], atol=1e-5)
    np.testing.assert_array_equal(omega[:, :2], 0.0)  # the TCS is upright: yaw only
    assert np.ptp(omega[:, 2]) > 0.5


def test_a_view_whose_frame_does_not_turn_gives_no_rate():
    from armtrak_bench.simulation.imu import ideal_angular_rate

    view, _, _ = _view_and_gyro()
    # the gyro of the same watch motion inside a TCS fixed in the world
    still = SensorStream(name="gyro", t=view.t, unit="rad/s", data=ideal_angular_rate(
        view.t, Rotation.from_quat(view.quat_watch).as_matrix()))
    np.testing.assert_allclose(tcs_angular_velocity(view, still), 0.0, atol=1e-9)


def _turning_trace():
    from armtrak_bench.datasets.simulated import SimulatedDataset
    from armtrak_bench.orientation.sources import OracleOrientation

    from armtrak_bench.simulation.imu import ImuSpec

    # noiseless IMU (the test compares accelerations), the torso turning 90 degrees every 10 s
    ds = SimulatedDataset(name="frame_test", n_users=1, sessions=("free_form",), free_form_s=40.0,
                          turn_rate_per_min=6.0, turn_step_deg=90.0, turn_duration_s=1.0,
                          yaw_drift_deg_per_min=20.0, seed=3, imu=ImuSpec().noiseless())
    trace = ds.load(ds.trace_ids()[0])
    return trace, OracleOrientation().torso_view(trace, np.random.default_rng(0))


def test_the_correction_of_the_true_wrist_track_leaves_the_arm_acceleration_in_the_simulator():
    """The simulator synthesises the IMU from the world motion (its own code): with the oracle
    view, its TCS acceleration minus the frame terms (the rate from the gyro and the view, all
    three terms) of the TRUE wrist track is the second derivative of that track in TCS (the
    shoulder does not move in sim_quick-like presets)."""
    from scipy.interpolate import CubicSpline

    trace, view = _turning_trace()
    tr = trace.truth
    assert np.ptp(np.unwrap(tr.yaw)) > 0.5  # the torso turns in this trace
    omega = tcs_angular_velocity(view, trace.gyro)
    corr = frame_terms_of_track(omega, np.gradient(omega, view.t, axis=0), view.t, tr.t, tr.wrist,
                                "test", coriolis=True)
    t = np.clip(view.t, tr.t[0], tr.t[-1])
    arm = CubicSpline(tr.t, tr.wrist, axis=0)(t, 2)
    inner = slice(len(t) // 10, -len(t) // 10)
    before = np.sqrt(np.mean((view.accel - arm)[inner] ** 2))
    after = np.sqrt(np.mean((view.accel - corr - arm)[inner] ** 2))
    assert after < 0.3 * before, (before, after)


def test_the_plug_in_runs_the_passes_on_corrected_views():
    from armtrak_bench.estimators.averaging import Averaging

    trace, view = _turning_trace()
    blind = trace.without_truth().with_torso(view)
    seen = []

    def estimate(tr):
        seen.append(tr.torso.accel.copy())
        return Averaging(grid_spacing_cm=8.0).estimate(tr, np.random.default_rng(0))

    corrected, info = frame_corrected_trace(estimate, blind, 2, "test")
    assert len(seen) == 2 and info["frame_rotation_passes"] == 2
    np.testing.assert_array_equal(seen[0], view.accel)  # the first pass sees the raw view
    assert not np.array_equal(seen[1], view.accel)  # the second the corrected one
    # every pass corrects the RAW view, not the previous pass's view once more (averaging
    # ignores the acceleration: both passes see the same track, so a cumulative correction
    # would subtract the terms twice)
    est = estimate(blind.with_torso(dataclasses.replace(view, accel=seen[1])))
    omega = tcs_angular_velocity(view, trace.gyro)
    terms = frame_terms_of_track(omega, np.gradient(omega, view.t, axis=0), view.t, est.t,
                                 est.wrist, "test")
    np.testing.assert_array_equal(corrected.torso.accel, view.accel - terms)
    # the plug-in leaves out the Coriolis term of the estimated track (docs/torso_model.md)
    with_coriolis = frame_terms_of_track(omega, np.gradient(omega, view.t, axis=0), view.t, est.t,
                                         est.wrist, "test", coriolis=True)
    assert np.abs(with_coriolis - terms).max() > 0.05
    np.testing.assert_allclose(info["frame_correction_rms"], np.sqrt(np.mean(terms**2)))
    assert info["frame_correction_rms"] > 0.05


def test_the_knob_is_validated_hidden_at_zero_and_refused_where_not_wired():
    from armtrak_bench.estimators.fixed_lag_viterbi import FixedLagViterbi
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    assert "frame_rotation_passes" not in Viterbi().knobs()
    assert Viterbi(frame_rotation_passes=1).knobs()["frame_rotation_passes"] == 1
    for bad in (-1, 6, 1.5, True):
        with pytest.raises(ConfigError, match="frame_rotation_passes"):
            Viterbi(frame_rotation_passes=bad)
    with pytest.raises(ConfigError, match="frame_rotation_passes"):
        FixedLagViterbi(frame_rotation_passes=1)
    with pytest.raises(ConfigError, match="offline"):
        Smoother(frame_rotation_passes=1, lag_steps=5)


@pytest.mark.parametrize("name", ["viterbi", "smoother"])
def test_the_estimators_decode_the_corrected_view(name):
    """With the knob, the estimate is the plain estimator's on the corrected view (one pass):
    the same numbers as composing the pieces by hand."""
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    cls = {"viterbi": Viterbi, "smoother": Smoother}[name]
    trace, view = _turning_trace()
    blind = trace.without_truth().with_torso(view)
    plain = cls(grid_spacing_cm=8.0)
    first = plain.estimate(blind, np.random.default_rng(0))
    omega = tcs_angular_velocity(view, trace.gyro)
    terms = frame_terms_of_track(omega, np.gradient(omega, view.t, axis=0), view.t, first.t,
                                 first.wrist, "test")
    corrected = blind.with_torso(dataclasses.replace(view, accel=view.accel - terms))
    by_hand = plain.estimate(corrected, np.random.default_rng(0))
    knob = cls(grid_spacing_cm=8.0, frame_rotation_passes=1).estimate(blind, np.random.default_rng(0))
    np.testing.assert_array_equal(knob.elbow, by_hand.elbow)
    assert knob.info["frame_rotation_passes"] == 1
    assert not np.array_equal(knob.elbow, first.elbow)  # the correction changed something
