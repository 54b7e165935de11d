"""Self-calibration (armtrak_bench/datasets/calibration.py): known accelerometer scale and bias and gyro bias
recovered from simulated sensors that hold still in several poses; the loader step."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.datasets import calibration as cal
from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.datasets.recorded import load_recording, write_recording
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G
from armtrak_bench.types import SensorStream, Trace

RATE = 100.0


def _poses(n_poses, seed, spread=True):
    rng = np.random.default_rng(seed)
    if spread:
        return Rotation.random(n_poses, random_state=seed)
    # every pose within a few degrees of one orientation: the sphere fit is not determined
    return Rotation.from_rotvec(rng.normal(0, 0.03, (n_poses, 3)))


def _sensor(scale=(1.0, 1.0, 1.0), bias=(0.0, 0.0, 0.0), gyro_bias=(0.0, 0.0, 0.0), n_poses=10, seed=0,
            spread=True, accel_noise=0.03, gyro_noise=0.004):
    """A sensor that holds each pose for 1.2 s and turns to the next in 1 s, at rest otherwise:
    measured f = diag(scale) f_true + bias + noise, w = w_true + gyro_bias + noise."""
    keys = _poses(n_poses, seed, spread)
    times, t = [], 0.0
    for _ in range(n_poses):
        times += [t, t + 1.2]
        t += 2.2
    key_t = np.array(times)
    key_r = Rotation.from_quat(np.repeat(keys.as_quat(), 2, axis=0))
    tt = np.arange(0.0, key_t[-1], 1 / RATE)
    r = Slerp(key_t, key_r)(tt)
    f_true = r.inv().apply([0.0, 0.0, G])  # no translation: the specific force is gravity's reaction
    rel = (r[:-1].inv() * r[1:]).as_rotvec() * RATE
    w_true = np.vstack([rel, rel[-1:]])
    rng = np.random.default_rng(seed + 1)
    f = f_true * np.array(scale) + np.array(bias) + rng.normal(0, accel_noise, f_true.shape)
    w = w_true + np.array(gyro_bias) + rng.normal(0, gyro_noise, w_true.shape)
    return SensorStream("accel", tt, f, "m/s^2"), SensorStream("gyro", tt, w, "rad/s")


def test_scalar_scale_bias_and_gyro_bias_are_recovered():
    """Scale within 0.3 %, bias within 0.05 m/s^2 per axis, gyro bias within 0.002 rad/s."""
    a, g = _sensor(scale=(1.06,) * 3, bias=(0.3, -0.5, 0.8), gyro_bias=(0.02, -0.03, 0.01))
    c = cal.estimate_calibration(a, g)
    assert c.accel_ok and c.gyro_ok and c.still_windows >= 10 and c.direction_spread > 0.3
    np.testing.assert_allclose(c.accel_scale, 1.06, atol=0.003)
    np.testing.assert_allclose(c.accel_bias, (0.3, -0.5, 0.8), atol=0.05)
    np.testing.assert_allclose(c.gyro_bias, (0.02, -0.03, 0.01), atol=0.002)
    assert c.median_norm_before > G + 0.1 and abs(c.median_norm_after - G) < 0.02
    assert 0 < c.accel_scale_sd < 0.01 and max(c.accel_bias_sd) < 0.1
    # applying it gives |f| = g where the sensor holds still
    fixed = c.apply_accel(a.data)
    win = cal.find_windows(SensorStream("accel", a.t, fixed, "m/s^2"), g)
    assert np.all(np.abs(np.linalg.norm(win.accel_mean[win.still], axis=1) - G) < 0.05)


def test_per_axis_scales_are_recovered():
    """Per-axis scales within 1 %, bias within 0.08 m/s^2."""
    a, g = _sensor(scale=(1.03, 0.97, 1.05), bias=(-0.4, 0.2, 0.1), n_poses=16, seed=4)
    c = cal.estimate_calibration(a, g, cal.CalibrationOptions(model="per_axis"))
    np.testing.assert_allclose(c.accel_scale, (1.03, 0.97, 1.05), atol=0.01)
    np.testing.assert_allclose(c.accel_bias, (-0.4, 0.2, 0.1), atol=0.08)


def test_poses_pointing_one_way_leave_the_bias_to_the_prior():
    """With every pose alike, a bias along gravity and a scale error look the same: the spread
    says so, the bias's posterior std stays near its prior, and |f| = g still holds after."""
    a, g = _sensor(scale=(1.05,) * 3, bias=(0.0, 0.0, 0.0), spread=False)
    c = cal.estimate_calibration(a, g)
    assert c.direction_spread < 0.05
    assert max(c.accel_bias_sd) > 0.5 * cal.CalibrationOptions().bias_prior
    assert abs(c.median_norm_after - G) < 0.05


def test_moving_sensor_has_no_still_windows():
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 1 / RATE)
    f = np.column_stack([G * np.sin(3 * t), G * np.cos(3 * t), rng.normal(0, 2.0, t.size)])
    w = np.column_stack([3 + 0 * t, 0 * t, 0 * t])
    c = cal.estimate_calibration(SensorStream("accel", t, f, "m/s^2"), SensorStream("gyro", t, w, "rad/s"))
    assert not c.accel_ok and not c.gyro_ok and c.slow_windows == 0
    np.testing.assert_array_equal(c.apply_accel(f), f)


def test_knobs_are_validated():
    with pytest.raises(ConfigError, match="model"):
        cal.CalibrationOptions(model="ellipsoid")
    with pytest.raises(ConfigError, match="calibrate.window_s"):
        cal.CalibrationOptions.from_meta({"window_s": -1}, "meta.json")
    with pytest.raises(ConfigError, match="calibrate.nope"):
        cal.CalibrationOptions.from_meta({"nope": 1}, "meta.json")


def test_meta_calibrate_corrects_a_recording_and_records_the_estimates(tmp_path):
    a, g = _sensor(scale=(1.06,) * 3, bias=(0.3, -0.5, 0.8), gyro_bias=(0.02, -0.03, 0.01), seed=2)
    trace = Trace(trace_id="still", arm=ArmLengths(0.3, 0.25), accel=a, gyro=g, meta={"user": "u"})
    folder = write_recording(tmp_path / "still", trace)
    plain = load_recording(folder)
    assert "calib_accel_scale" not in plain.meta
    meta = json.loads((folder / "meta.json").read_text())
    meta["calibrate"] = True
    (folder / "meta.json").write_text(json.dumps(meta))
    fixed = load_recording(folder)
    np.testing.assert_allclose(fixed.meta["calib_accel_scale"], 1.06, atol=0.003)
    np.testing.assert_allclose(fixed.meta["calib_gyro_bias"], (0.02, -0.03, 0.01), atol=0.002)
    assert fixed.meta["calib_accel_ok"] and fixed.meta["calib_still_windows"] >= 10
    np.testing.assert_allclose(np.median(np.linalg.norm(fixed.accel.data, axis=1)), G, atol=0.05)
    meta["calibrate"] = {"model": "cubic"}
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="calibrate.model"):
        load_recording(folder)
