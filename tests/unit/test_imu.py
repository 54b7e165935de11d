"""IMU synthesis against closed forms, invariants, and the noise model's own statistics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, RotationSpline

from armtrak_bench.arm.model import RELAXED_HANG_DEG, ArmLengths, forward_kinematics
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import G, rot_x, rot_z
from armtrak_bench.simulation.imu import (MG, ImuSpec, ideal_angular_rate, ideal_magnetic, ideal_specific_force,
                               second_difference, sensor_errors, synthesize_imu)

FS = 200.0
NOISELESS = ImuSpec().noiseless()


def _grid(seconds: float, fs: float = FS) -> np.ndarray:
    return np.arange(int(seconds * fs) + 1) / fs


def _random_smooth_rotations(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fast, smooth, arbitrary rotations: a RotationSpline through random keyframes every 0.5 s."""
    keys = np.arange(0.0, t[-1] + 0.5, 0.5)
    return RotationSpline(keys, Rotation.random(len(keys), random_state=rng))(t).as_matrix()


# --- gyroscope ---------------------------------------------------------------------------

def test_integrating_noiseless_gyro_reproduces_orientation(rng):
    t = _grid(8.0)
    rot = _random_smooth_rotations(t, rng)
    w = ideal_angular_rate(t, rot)
    r = Rotation.from_matrix(rot[0])
    worst = 0.0
    for k in range(len(t) - 1):  # R_{k+1} = R_k exp([w_k]x dt)
        r = r * Rotation.from_rotvec(w[k] * (t[k + 1] - t[k]))
        worst = max(worst, (r.inv() * Rotation.from_matrix(rot[k + 1])).magnitude())
    assert np.degrees(worst) < 1e-6
    assert np.degrees(np.abs(w).max()) > 90.0  # the test motion really spins


def test_gyro_reads_body_frame_rate_closed_form(rng):
    t = _grid(3.0)
    omega = 2.0  # rad/s
    r0 = Rotation.random(random_state=rng).as_matrix()
    # spin about the watch's own z axis: body rate (0, 0, omega)
    body = ideal_angular_rate(t, r0 @ rot_z(omega * t))
    np.testing.assert_allclose(body, np.tile([0.0, 0.0, omega], (len(t), 1)), atol=1e-9)
    # spin about the world x axis: body rate R0^T (omega, 0, 0)
    world = ideal_angular_rate(t, rot_x(omega * t) @ r0)
    np.testing.assert_allclose(world, np.tile(r0.T @ [omega, 0.0, 0.0], (len(t), 1)), atol=1e-9)


# --- accelerometer -----------------------------------------------------------------------

def test_specific_force_of_circular_motion_closed_form():
    """Watch x pointing along the radius of a horizontal circle: f = (-w^2 r, 0, g) in the watch frame."""
    t = _grid(4.0)
    omega, radius = 3.0, 0.4
    pos = np.stack([radius * np.cos(omega * t), radius * np.sin(omega * t), np.full_like(t, 1.2)], axis=1)
    f = ideal_specific_force(t, pos + [5.0, -3.0, 0.0], rot_z(omega * t))
    h = 1.0 / FS
    # the three-point second difference of cos(w t) is exactly cos(w t) * 2 (cos(w h) - 1) / h^2
    discrete = radius * 2.0 * (1.0 - np.cos(omega * h)) / h**2
    np.testing.assert_allclose(f[1:-1, 0], -discrete, atol=1e-9)
    np.testing.assert_allclose(f[1:-1, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(f[:, 2], G, atol=1e-9)
    # and that is the continuous acceleration to within its truncation error w^4 r h^2 / 12
    assert abs(discrete - omega**2 * radius) <= omega**4 * radius * h**2 / 12 * 1.01


def test_second_difference_is_exact_for_quadratics_on_uneven_times(rng):
    t = np.cumsum(rng.uniform(0.002, 0.01, 300))
    a0 = np.array([1.5, -2.0, 0.25])
    pos = 0.5 * t[:, None] ** 2 * a0 + t[:, None] * [0.3, 0.1, -0.2] + 4.0
    np.testing.assert_allclose(second_difference(t, pos), np.tile(a0, (len(t), 1)), atol=1e-6)


def test_noiseless_specific_force_is_accel_minus_gravity_in_watch_frame(rng):
    t = _grid(5.0)
    rot = _random_smooth_rotations(t, rng)
    pos = np.stack([np.sin(2.1 * t), 0.3 * np.cos(1.3 * t), 0.2 * t**2], axis=1)
    accel_true = np.stack([-2.1**2 * np.sin(2.1 * t), -0.3 * 1.3**2 * np.cos(1.3 * t), 0.4 + 0 * t], axis=1)
    f = ideal_specific_force(t, pos, rot)
    expected = np.einsum("nji,nj->ni", rot, accel_true - [0.0, 0.0, -G])
    # second-difference truncation: |x''''| h^2 / 12 <= 2.1^4 * (1/200)^2 / 12 ~ 4e-5 m/s^2
    np.testing.assert_allclose(f[1:-1], expected[1:-1], atol=1e-4)


def test_watch_at_rest_reads_plus_g_along_up(rng):
    t = _grid(1.0)
    n = len(t)
    for r in Rotation.random(20, random_state=rng).as_matrix():
        f = ideal_specific_force(t, np.zeros((n, 3)), np.tile(r, (n, 1, 1)))
        np.testing.assert_allclose(f @ r.T, np.tile([0.0, 0.0, G], (n, 1)), atol=1e-12)  # R f = +g up
    hang = forward_kinematics(RELAXED_HANG_DEG, ArmLengths(0.3, 0.25)).r_watch
    f = ideal_specific_force(t, np.zeros((n, 3)), np.tile(hang, (n, 1, 1)))
    np.testing.assert_allclose(f, np.tile([-G, 0.0, 0.0], (n, 1)), atol=1e-12)  # watch x points down
    np.testing.assert_allclose(ideal_angular_rate(t, np.tile(hang, (n, 1, 1))), 0.0, atol=1e-12)


def test_accel_and_gyro_invariant_to_turning_the_whole_scene(rng):
    """Gravity is vertical: rotating everything about z and moving it leaves accel and gyro unchanged."""
    t = _grid(3.0)
    rot = _random_smooth_rotations(t, rng)
    pos = np.stack([np.sin(t), np.cos(2 * t), t], axis=1)
    yaw = rot_z(1.1)
    acc0, gyr0, mag0 = synthesize_imu(t, pos, rot, NOISELESS, rng)
    acc1, gyr1, mag1 = synthesize_imu(t, pos @ yaw.T + [3.0, 2.0, 1.0], yaw @ rot, NOISELESS, rng)
    np.testing.assert_allclose(acc1.data, acc0.data, atol=1e-9)
    np.testing.assert_allclose(gyr1.data, gyr0.data, atol=1e-9)
    assert np.abs(mag1.data - mag0.data).max() > 1.0  # the compass does see the turn


# --- magnetometer ------------------------------------------------------------------------

def test_magnetic_field_points_north_and_down(rng):
    spec = ImuSpec(mag_field_ut=50.0, mag_inclination_deg=60.0)
    m = ideal_magnetic(np.eye(3)[None], spec)[0]
    np.testing.assert_allclose(m, [0.0, 25.0, -50.0 * np.sin(np.radians(60))], atol=1e-12)
    rot = Rotation.random(50, random_state=rng).as_matrix()
    np.testing.assert_allclose(np.einsum("nij,nj->ni", rot, ideal_magnetic(rot, spec)), np.tile(m, (50, 1)),
                               atol=1e-12)


def test_magnetometer_rate_and_non_integer_rate_ratio():
    t = _grid(2.0)
    omega = 1.5
    rot = rot_z(omega * t)
    spec = ImuSpec(mag_rate_hz=60.0).noiseless()
    _, _, mag = synthesize_imu(t, np.zeros((len(t), 3)), rot, spec, np.random.default_rng(0))
    np.testing.assert_allclose(np.diff(mag.t), 1 / 60.0, atol=1e-12)
    # slerp of a constant-rate rotation about a fixed axis is exact
    expected = np.einsum("nji,j->ni", rot_z(omega * mag.t), spec.earth_field_ecs())
    np.testing.assert_allclose(mag.data, expected, atol=1e-9)
    _, _, mag100 = synthesize_imu(t, np.zeros((len(t), 3)), rot, NOISELESS, np.random.default_rng(0))
    assert len(mag100.t) == 201 and mag100.unit == "uT"


# --- resampling --------------------------------------------------------------------------

def test_input_at_another_rate_is_resampled_to_the_imu_rate():
    t_in = np.arange(0, 4.0 + 1e-9, 1 / 120.0)  # e.g. motion capture at 120 Hz
    omega, radius = 2.0, 0.3
    pos = np.stack([radius * np.cos(omega * t_in), radius * np.sin(omega * t_in), 0 * t_in], axis=1)
    accel, gyro, _ = synthesize_imu(t_in, pos, rot_z(omega * t_in), NOISELESS, np.random.default_rng(0))
    np.testing.assert_allclose(np.diff(accel.t), 1 / FS, atol=1e-12)
    assert accel.t[-1] == pytest.approx(4.0)
    inner = slice(40, -40)  # away from the spline end conditions
    # cubic-spline interpolation at 120 Hz keeps the acceleration within (w h)^2 ~ 3e-4 relative
    np.testing.assert_allclose(accel.data[inner, 0], -omega**2 * radius, rtol=2e-3)
    np.testing.assert_allclose(gyro.data[inner, 2], omega, rtol=1e-4)


# --- noise model -------------------------------------------------------------------------

def _rest_streams(spec: ImuSpec, seconds: float, seed: int):
    t = _grid(seconds, spec.imu_rate_hz)
    n = len(t)
    return synthesize_imu(t, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), spec, np.random.default_rng(seed))


def test_white_noise_std_matches_density():
    spec = ImuSpec(accel_offset_mg=0, gyro_offset_dps=0, accel_bias_walk_mg=0, gyro_bias_walk_dps=0)
    accel, gyro, mag = _rest_streams(spec, 300.0, seed=7)
    n = accel.data.shape[0]
    # the sample std of N normal draws has relative standard error 1/sqrt(2N): allow 5 of them
    tol = 5.0 / np.sqrt(2 * n)
    acc_noise = accel.data - [0.0, 0.0, G]
    expected_acc = 180e-6 * G * np.sqrt(FS / 2)  # 180 ug/sqrt(Hz) over the Nyquist band
    np.testing.assert_allclose(acc_noise.std(axis=0), expected_acc, rtol=tol)
    np.testing.assert_allclose(acc_noise.mean(axis=0), 0.0, atol=5 * expected_acc / np.sqrt(n))
    expected_gyr = np.radians(0.008) * np.sqrt(FS / 2)
    np.testing.assert_allclose(gyro.data.std(axis=0), expected_gyr, rtol=tol)
    m_noise = mag.data - spec.earth_field_ecs()
    np.testing.assert_allclose(m_noise.std(axis=0), 0.6, rtol=5.0 / np.sqrt(2 * m_noise.shape[0]))
    assert spec.accel_white_std == pytest.approx(expected_acc)


def test_offsets_have_the_spec_std_in_si_units():
    spec = dataclasses.replace(ImuSpec().noiseless(), accel_offset_mg=30.0, gyro_offset_dps=0.5)
    acc_off, gyr_off = [], []
    for seed in range(1000):
        accel, gyro, _ = _rest_streams(spec, 0.01, seed)
        assert np.ptp(accel.data, axis=0).max() < 1e-12  # constant within a trace
        acc_off.append(accel.data[0] - [0.0, 0.0, G])
        gyr_off.append(gyro.data[0])
    tol = 5.0 / np.sqrt(2 * 3000)  # 1000 traces x 3 axes
    assert np.std(acc_off) == pytest.approx(30.0 * MG, rel=tol)
    assert np.std(gyr_off) == pytest.approx(np.radians(0.5), rel=tol)


def test_bias_random_walk_increments():
    rng = np.random.default_rng(3)
    err = sensor_errors(100_000, FS, 0.0, 0.0, 0.02, rng)
    np.testing.assert_allclose(err[0], 0.0)
    steps = np.diff(err, axis=0)
    np.testing.assert_allclose(steps.std(axis=0), 0.02 / np.sqrt(FS), rtol=5.0 / np.sqrt(2 * len(steps)))
    # increments are independent: lag-1 correlation within 5 standard errors of 0
    corr = [np.corrcoef(steps[:-1, i], steps[1:, i])[0, 1] for i in range(3)]
    assert np.max(np.abs(corr)) < 5.0 / np.sqrt(len(steps))


def test_noiseless_spec_gives_ideal_readings_and_consumes_no_randomness(rng):
    t = _grid(2.0)
    rot = _random_smooth_rotations(t, rng)
    pos = np.stack([np.sin(t), np.cos(t), t], axis=1)
    g = np.random.default_rng(5)
    accel, gyro, _ = synthesize_imu(t, pos, rot, NOISELESS, g)
    np.testing.assert_array_equal(accel.data, ideal_specific_force(t, pos, rot))
    np.testing.assert_array_equal(gyro.data, ideal_angular_rate(t, rot))
    assert g.random() == np.random.default_rng(5).random()


def test_same_seed_same_noise(rng):
    a1 = _rest_streams(ImuSpec(), 2.0, seed=11)
    a2 = _rest_streams(ImuSpec(), 2.0, seed=11)
    a3 = _rest_streams(ImuSpec(), 2.0, seed=12)
    for s1, s2, s3 in zip(a1, a2, a3):
        np.testing.assert_array_equal(s1.data, s2.data)
        assert not np.array_equal(s1.data, s3.data)


@pytest.mark.parametrize("knob, value", [("accel_noise_ug", -1.0), ("mag_rate_hz", 400.0),
                                         ("imu_rate_hz", 0.0), ("mag_inclination_deg", 95.0),
                                         ("gyro_offset_dps", float("nan"))])
def test_spec_rejects_bad_knobs(knob, value):
    with pytest.raises(ConfigError, match=knob):
        ImuSpec(**{knob: value})


def test_noiseless_keeps_rates_and_field():
    spec = ImuSpec(imu_rate_hz=100.0, mag_rate_hz=50.0, mag_field_ut=30.0).noiseless()
    assert (spec.imu_rate_hz, spec.mag_rate_hz, spec.mag_field_ut) == (100.0, 50.0, 30.0)
    assert spec.accel_white_std == 0.0 and spec.gyro_white_std == 0.0 and spec.mag_noise_ut == 0.0
