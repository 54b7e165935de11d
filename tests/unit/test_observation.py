"""HMM-rate observations (eq. 13) against analytic trajectories.

Also home of ``analytic_trace``: a small noiseless trace built straight from the arm model
(smooth joint-angle sinusoids -> forward kinematics -> exact IMU by fine finite differences),
used by the estimator tests so that they do not depend on the simulator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, ArmLengths, forward_kinematics
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import GRAVITY, matrix_to_quat
from armtrak_bench.hmm.observation import step_observations, step_times, triangular_filter
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.types import GroundTruth, SensorStream, Trace

ARM = ArmLengths(upper_arm=0.30, forearm=0.25)


def angle_trajectory(seed: int, amp_scale: float = 1.0):
    """theta(t) (degrees) -> (..., 5): sums of two sinusoids per angle, kept inside the range of
    motion with a 5-degree margin; peak elbow speeds of about 1 m/s at amp_scale 1."""
    g = np.random.default_rng(seed)
    lo, hi = RANGE_OF_MOTION_DEG[:, 0] + 5, RANGE_OF_MOTION_DEG[:, 1] - 5
    center = lo + (hi - lo) * g.uniform(0.35, 0.65, 5)
    room = np.minimum(center - lo, hi - center)
    amps = room[:, None] * g.uniform(0.15, 0.45, (5, 2)) * amp_scale
    freqs = g.uniform(0.2, 0.6, (5, 2))
    phases = g.uniform(0, 2 * np.pi, (5, 2))

    def theta(t):
        t = np.asarray(t, dtype=float)[..., None, None]
        return center + np.sum(amps * np.sin(2 * np.pi * freqs * t + phases), axis=-1)

    return theta


def analytic_trace(duration_s: float = 6.0, rate_hz: float = 200.0, seed: int = 0,
                   amp_scale: float = 1.0, trace_id: str = "analytic") -> Trace:
    """A noiseless trace (torso fixed, yaw 0, ECS = TCS) with exact truth, sensors from FK."""
    theta = angle_trajectory(seed, amp_scale)
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    pose = forward_kinematics(theta(t), ARM)
    h = 1e-3  # 5-point second difference: truncation ~h^4, rounding ~1e-16/h^2
    w = [forward_kinematics(theta(t + j * h), ARM).wrist for j in (-2, -1, 1, 2)]
    accel = (-w[0] + 16 * w[1] - 30 * pose.wrist + 16 * w[2] - w[3]) / (12 * h**2)
    # Gyro convention of armtrak_bench.simulation.imu: sample k is the constant body rate over
    # [t_k, t_{k+1}], so that R_{k+1} = R_k exp(w_k dt) exactly; the last sample repeats.
    rots = Rotation.from_matrix(pose.r_watch)
    gyro = (rots[:-1].inv() * rots[1:]).as_rotvec() * rate_hz
    gyro = np.vstack([gyro, gyro[-1:]])
    rot = Rotation.from_matrix(pose.r_watch)
    force = rot.inv().apply(accel - GRAVITY)
    truth = GroundTruth(t=t, elbow=pose.elbow, wrist=pose.wrist,
                        quat_watch=matrix_to_quat(pose.r_watch), yaw=np.zeros(len(t)))
    return Trace(trace_id=trace_id, arm=ARM,
                 accel=SensorStream("accel", t, force, "m/s^2"),
                 gyro=SensorStream("gyro", t, gyro, "rad/s"), truth=truth,
                 meta={"session": "free_form", "seed": seed})


def with_oracle(trace: Trace, noise_deg: float = 0.0, seed: int = 1) -> Trace:
    """What the runner hands an estimator: truth stripped, the oracle's torso view attached."""
    view = OracleOrientation(noise_deg=noise_deg).torso_view(trace, np.random.default_rng(seed))
    return trace.without_truth().with_torso(view)


def test_step_times_stay_inside_the_trace():
    np.testing.assert_allclose(step_times(1.0, 2.0, 0.2), [1.0, 1.2, 1.4, 1.6, 1.8, 2.0])
    np.testing.assert_allclose(step_times(0.0, 0.99, 0.2), [0.0, 0.2, 0.4, 0.6, 0.8])


def test_triangular_filter_of_polynomials_is_exact_second_difference():
    # For a(t) = x''(t) with x a cubic, a is linear, so its piecewise-linear interpolant is exact
    # and the filter must equal the second difference of x at spacing h exactly, even on an
    # irregular time base.
    g = np.random.default_rng(3)
    t = np.sort(np.concatenate([[0.0, 5.0], g.uniform(0, 5, 400)]))
    c = g.normal(size=(4, 2))

    def x(q):
        return c[0] + c[1] * q[:, None] + c[2] * q[:, None] ** 2 + c[3] * q[:, None] ** 3

    a = 2 * c[2] + 6 * c[3] * t[:, None]
    centers = np.linspace(0.5, 4.5, 9)
    h = 0.37
    expect = (x(centers + h) - 2 * x(centers) + x(centers - h)) / h**2
    np.testing.assert_allclose(triangular_filter(t, a, centers, h), expect, rtol=1e-10, atol=1e-10)


def test_triangular_filter_matches_the_kernel_integral_on_a_sine():
    # Independent truth: the kernel's Fourier transform. For a = sin(wt), filtering multiplies
    # by sinc^2(w h / 2) (the triangle is a box convolved with itself).
    t = np.linspace(0, 10, 20001)
    w = 2 * np.pi * 1.3
    h = 0.2
    centers = np.linspace(1, 9, 17)
    got = triangular_filter(t, np.sin(w * t)[:, None], centers, h)[:, 0]
    gain = (np.sin(w * h / 2) / (w * h / 2)) ** 2
    np.testing.assert_allclose(got, gain * np.sin(w * centers), atol=2e-6)
    assert np.all(np.isnan(triangular_filter(t, np.sin(w * t)[:, None], np.array([0.1, 9.9]), h)))


@pytest.mark.parametrize("dt", [0.2, 0.1])
def test_observation_equals_second_difference_of_true_elbow(dt):
    trace = analytic_trace(duration_s=8.0, rate_hz=200.0, seed=4)
    obs = step_observations(with_oracle(trace).torso, trace.arm, dt)
    truth = trace.truth
    k = np.searchsorted(truth.t, obs.t - 1e-9)
    np.testing.assert_allclose(truth.t[k], obs.t, atol=1e-9)  # steps land on samples here
    elbow = truth.elbow[k]
    d2 = (elbow[2:] - 2 * elbow[1:-1] + elbow[:-2]) / dt**2
    scale = np.abs(d2).max()
    assert scale > 1.0  # the motion is not trivial
    err = np.abs(obs.elbow_accel[1:-1] - d2).max()
    # Only source of error: linear interpolation of the sampled acceleration (h = 5 ms).
    assert err < 1e-3 * scale, err
    np.testing.assert_allclose(obs.forearm, truth.wrist[k] - truth.elbow[k], atol=1e-9)
    assert np.isnan(obs.elbow_accel[[0, -1]]).all()


def test_observation_error_shrinks_with_the_imu_period_squared():
    errs = []
    for rate in (100.0, 200.0):
        trace = analytic_trace(duration_s=6.0, rate_hz=rate, seed=5)
        obs = step_observations(with_oracle(trace).torso, trace.arm, 0.2)
        k = np.searchsorted(trace.truth.t, obs.t - 1e-9)
        e = trace.truth.elbow[k]
        d2 = (e[2:] - 2 * e[1:-1] + e[:-2]) / 0.04
        errs.append(np.abs(obs.elbow_accel[1:-1] - d2).max())
    assert 3.0 < errs[0] / errs[1] < 5.0, errs  # O(h^2): halving h divides the error by ~4


def test_orientation_is_slerped_between_samples():
    trace = analytic_trace(duration_s=3.0, rate_hz=200.0, seed=6)
    view = with_oracle(trace).torso
    obs = step_observations(view, trace.arm, 0.2)
    # Shift the time base by half a sample: steps now fall between samples.
    from dataclasses import replace

    shifted = replace(view, t=view.t + 0.0025)
    obs2 = step_observations(shifted, trace.arm, 0.2)
    np.testing.assert_allclose(obs2.t, obs.t + 0.0025)
    np.testing.assert_allclose(obs2.r_watch, obs.r_watch, atol=1e-12)


def test_bad_inputs_are_refused():
    trace = analytic_trace(duration_s=1.0, seed=7)
    view = with_oracle(trace).torso
    with pytest.raises(ConfigError, match="dt"):
        step_observations(view, trace.arm, 0.0)
    with pytest.raises(DataError, match="shorter than two HMM steps"):
        step_observations(view, trace.arm, 0.6)
