"""Double integration: exact on noiseless data from the true start, divergent with sensor noise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import GRAVITY
from armtrak_bench.types import SensorStream
from armtrak_bench.estimators.double_integration import DoubleIntegration, integrate_gyro, integrate_position
from test_observation import analytic_trace, with_oracle


def test_gyro_integration_reproduces_the_true_orientation():
    trace = analytic_trace(duration_s=6.0, seed=11)
    q = trace.truth.quat_watch
    rot = integrate_gyro(trace.gyro.t, np.array(trace.gyro.data), Rotation.from_quat(q[0]))
    err = (rot.inv() * Rotation.from_quat(q)).magnitude()
    assert np.degrees(err).max() < 1e-6


def test_gyro_integration_of_a_constant_rate_is_a_closed_form_rotation():
    t = np.linspace(0, 3, 301)
    w = np.array([0.3, -0.2, 0.5])
    rot = integrate_gyro(t, np.tile(w, (len(t), 1)), Rotation.identity())
    expect = Rotation.from_rotvec(t[:, None] * w)
    assert (rot.inv() * expect).magnitude().max() < 1e-12


def test_position_integration_of_a_quadratic_is_exact():
    t = np.linspace(0, 2, 51)
    a = np.tile([1.0, -2.0, 0.5], (len(t), 1))
    p = integrate_position(t, a, np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(p, [0.1, 0.2, 0.3] + 0.5 * a * t[:, None] ** 2, atol=1e-12)


def test_noiseless_wrist_integrates_back_from_the_true_start():
    # The kernels without the estimator's guessed start: true start position and velocity.
    trace = analytic_trace(duration_s=4.0, seed=12)
    t = trace.accel.t
    rot = integrate_gyro(t, np.array(trace.gyro.data), Rotation.from_quat(trace.truth.quat_watch[0]))
    lin = rot.apply(np.array(trace.accel.data)) + GRAVITY
    v0 = (trace.truth.wrist[1] - trace.truth.wrist[0]) * 200.0 - 0.5 * lin[0] / 200.0
    p = integrate_position(t, lin, trace.truth.wrist[0]) + v0 * t[:, None]
    assert np.abs(p - trace.truth.wrist).max() < 2e-3  # trapezoid at 200 Hz over 4 s


def _noisy(trace, rng, accel_offset=0.2, gyro_offset_dps=0.1):
    """Watch-class sensor errors: constant offsets plus white noise."""
    f = np.array(trace.accel.data) + accel_offset * rng.standard_normal(3) \
        + 0.0025 * rng.standard_normal(trace.accel.data.shape)
    w = np.array(trace.gyro.data) + np.radians(gyro_offset_dps) * rng.standard_normal(3) \
        + np.radians(0.08) * rng.standard_normal(trace.gyro.data.shape)
    return replace(trace, accel=SensorStream("accel", trace.accel.t, f, "m/s^2"),
                   gyro=SensorStream("gyro", trace.gyro.t, w, "rad/s"))


def test_the_estimator_diverges_with_realistic_noise(rng):
    trace = analytic_trace(duration_s=60.0, rate_hz=100.0, seed=13)
    noisy = with_oracle(_noisy(trace, rng))
    est = DoubleIntegration().estimate(noisy, rng)
    k = np.searchsorted(trace.truth.t, est.t - 1e-9)
    err = np.linalg.norm(est.wrist - trace.truth.wrist[k], axis=1)
    assert np.median(err) > 1.0, np.median(err)
    assert err[-1] > 10 * err[len(err) // 10]  # the error grows (quadratically), not a bias
    np.testing.assert_allclose(est.emitted_at, est.t)  # causal: no latency
    np.testing.assert_allclose(np.linalg.norm(est.wrist - est.elbow, axis=1), trace.arm.forearm)


def test_the_estimator_on_noiseless_data_only_carries_its_start_error(rng):
    # The arm starts moving at t=0, so the start "at rest" adds v0 * t; over 3 s this stays
    # well below the divergence of the noisy case, and the forearm orientation is exact.
    trace = analytic_trace(duration_s=3.0, seed=14, amp_scale=0.3)
    est = DoubleIntegration().estimate(with_oracle(trace), rng)
    k = np.searchsorted(trace.truth.t, est.t - 1e-9)
    start_err = np.linalg.norm(est.wrist[0] - trace.truth.wrist[0])
    v0 = np.linalg.norm(trace.truth.wrist[1] - trace.truth.wrist[0]) * 200.0
    err = np.linalg.norm(est.wrist - trace.truth.wrist[k], axis=1)
    assert np.all(err <= start_err + v0 * (est.t - est.t[0]) + 0.01)
    np.testing.assert_allclose(est.wrist - est.elbow, trace.truth.wrist[k] - trace.truth.elbow[k],
                               atol=1e-6)


@pytest.mark.parametrize("knob,value", [("output_dt_s", 0.0), ("output_dt_s", float("nan")),
                                        ("start_spacing_cm", 100.0)])
def test_bad_knobs_are_refused(knob, value):
    with pytest.raises(ConfigError, match=knob):
        DoubleIntegration(**{knob: value})
