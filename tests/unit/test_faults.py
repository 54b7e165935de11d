"""Fault injection (issue 7 item 2): each transform does what it says, only in its window, the
same for the same seed, and composes; the fault configs load and refuse unknown targets.

The traces are built here from the binding arm model (forward kinematics, specific force
R^T (a - g), gyro from rotation increments, magnetometer R^T m), independent of the simulator.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from armtrak_bench.datasets import faults as F
from armtrak_bench.arm.model import ArmLengths, forward_kinematics, sample_in_range
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.transformed import TransformedDataset, from_config
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import GRAVITY, G
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.types import GroundTruth, SensorStream, Trace

ARM = ArmLengths(upper_arm=0.30, forearm=0.25)
MAG_ECS = np.array([0.0, 20.0, -40.0])  # uT: north and down


def make_trace(duration=8.0, rate=100.0, mag_rate=50.0, with_mag=True, trace_id="t1", phase=0.0):
    """A smooth in-range arm motion and the ideal IMU readings it produces (yaw 0: TCS = ECS)."""
    t = np.arange(0.0, duration, 1.0 / rate)
    centre = np.array([40.0, 20.0, 30.0, 60.0, 90.0])
    amp = np.array([30.0, 15.0, 20.0, 40.0, 50.0])
    freq = np.array([0.3, 0.5, 0.4, 0.7, 0.6])
    theta = centre + amp * np.sin(2 * np.pi * freq * t[:, None] + phase)
    post = forward_kinematics(theta, ARM)
    rot = Rotation.from_matrix(post.r_watch)
    acc = np.gradient(np.gradient(post.wrist, t, axis=0), t, axis=0)
    f = rot.inv().apply(acc - GRAVITY)
    w = (rot[:-1].inv() * rot[1:]).as_rotvec() * rate
    gyro = np.vstack([w, w[-1:]])
    tm = np.arange(0.0, duration, 1.0 / mag_rate)
    rot_m = Rotation.from_matrix(forward_kinematics(
        centre + amp * np.sin(2 * np.pi * freq * tm[:, None] + phase), ARM).r_watch)
    mag = SensorStream("mag", tm, rot_m.inv().apply(MAG_ECS), "uT") if with_mag else None
    truth = GroundTruth(t=t, elbow=post.elbow, wrist=post.wrist, quat_watch=rot.as_quat(), yaw=0.0)
    return Trace(trace_id=trace_id, arm=ARM, accel=SensorStream("accel", t, f, "m/s^2"),
                 gyro=SensorStream("gyro", t, gyro, "rad/s"), mag=mag, truth=truth,
                 meta={"user": 1, "session": "free_form", "seed": 0})


@pytest.fixture(scope="module")
def trace():
    return make_trace()


def inside(t, start, dur):
    return (t >= start) & (t < start + dur)


def oracle_view(trace):
    return OracleOrientation().torso_view(trace, np.random.default_rng(0))


# ---------------------------------------------------------------- sensor faults


def test_drop_samples_removes_only_inside_the_window(trace):
    fault = F.DropSamples(start_s=2.0, duration_s=3.0, probability=0.4)
    out = fault.apply(trace, np.random.default_rng(1))
    for name in F.STREAMS:
        old, new = getattr(trace, name), getattr(out, name)
        win = inside(old.t, 2.0, 3.0)
        kept = np.isin(old.t, new.t)
        assert kept[~win].all(), f"{name}: a sample outside the window was dropped"
        n_in, n_lost = int(win.sum()), int((~kept[win]).sum())
        # Binomial(n_in, 0.4): 5 standard deviations either side.
        sd = math.sqrt(n_in * 0.4 * 0.6)
        assert abs(n_lost - 0.4 * n_in) < 5 * sd, (name, n_lost, n_in)
        # Survivors keep their own values.
        np.testing.assert_array_equal(new.data, old.data[kept])
        entry = F.fault_log(out)[-1]
        assert entry["effect"]["dropped"][name] == n_lost


def test_drop_burst_leaves_a_gap_of_the_window(trace):
    out = F.DropBurst(start_s=3.0, duration_s=1.5).apply(trace, np.random.default_rng(0))
    for name in F.STREAMS:
        old, new = getattr(trace, name), getattr(out, name)
        assert not inside(new.t, 3.0, 1.5).any()
        np.testing.assert_array_equal(new.t, old.t[~inside(old.t, 3.0, 1.5)])
        gap = np.diff(new.t).max()
        assert 1.5 <= gap < 1.5 + 2.0 / old.rate_hz


def test_drop_only_selected_streams(trace):
    out = F.DropBurst(start_s=1.0, duration_s=1.0, streams=("mag",)).apply(trace, np.random.default_rng(0))
    assert out.accel is trace.accel and out.gyro is trace.gyro
    assert len(out.mag.t) < len(trace.mag.t)


def test_drop_refuses_to_empty_a_stream(trace):
    with pytest.raises(DataError, match="leaves 0 samples"):
        F.DropBurst(start_s=0.0).apply(trace, np.random.default_rng(0))


def test_clock_jitter_moves_timestamps_only_inside_and_keeps_order(trace):
    fault = F.ClockJitter(start_s=2.0, duration_s=4.0, sigma_ms=0.5)
    out = fault.apply(trace, np.random.default_rng(3))
    for name in F.STREAMS:
        old, new = getattr(trace, name), getattr(out, name)
        win = inside(old.t, 2.0, 4.0)
        np.testing.assert_array_equal(new.data, old.data)
        np.testing.assert_array_equal(new.t[~win], old.t[~win])
        shift = (new.t - old.t)[win]
        # 0.5 ms against clipping at 0.49 * 10 ms (or 20 ms): the clip is ~10 sigma away, so
        # the shift is the Gaussian itself; its sample std is within 15% for >= 100 samples.
        assert abs(shift.std() / 0.5e-3 - 1) < 0.15, shift.std()
        assert abs(shift.mean()) < 5 * 0.5e-3 / math.sqrt(win.sum())
        assert np.all(np.diff(new.t) > 0)


@settings(max_examples=40, deadline=None)
@given(gaps=st.lists(st.floats(1e-4, 0.05), min_size=2, max_size=60),
       sigma_ms=st.floats(0.01, 500.0), seed=st.integers(0, 2**32 - 1))
def test_clock_jitter_never_reorders(gaps, sigma_ms, seed):
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    s = SensorStream("accel", t, np.zeros((len(t), 3)), "m/s^2")
    tr = Trace("j", ARM, accel=s, gyro=SensorStream("gyro", t, np.zeros((len(t), 3)), "rad/s"))
    out = F.ClockJitter(sigma_ms=sigma_ms).apply(tr, np.random.default_rng(seed))
    assert np.all(np.diff(out.accel.t) > 0)  # SensorStream would also refuse otherwise
    near = np.minimum(np.r_[gaps[:1], gaps], np.r_[gaps, gaps[-1:]])
    assert np.all(np.abs(out.accel.t - t) <= 0.49 * near + 1e-15)


def test_saturation_clips_each_axis_inside_only(trace):
    # Limits at 80% of the largest reading inside the window, so that some values clip.
    win = inside(trace.accel.t, 2.0, 3.0)
    a_lim = 0.8 * np.abs(trace.accel.data[win]).max()
    g_lim = 0.8 * np.abs(trace.gyro.data[win]).max()
    fault = F.Saturation(start_s=2.0, duration_s=3.0, accel_limit_g=a_lim / G,
                         gyro_limit_dps=math.degrees(g_lim))
    out = fault.apply(trace, np.random.default_rng(0))
    for name, limit in (("accel", a_lim), ("gyro", g_lim)):
        old, new = getattr(trace, name).data, getattr(out, name).data
        win = inside(trace.accel.t, 2.0, 3.0)
        np.testing.assert_array_equal(new[~win], old[~win])
        np.testing.assert_array_equal(new[win], np.clip(old[win], -limit, limit))
        n_clipped = int((new != old).sum())
        assert n_clipped > 0, f"{name}: the test motion never reaches the limit"
        assert F.fault_log(out)[-1]["effect"]["clipped_values"][name] == n_clipped
    assert out.mag is trace.mag


def test_saturation_defaults_are_the_phone_class_ranges():
    s = F.Saturation()
    assert (s.accel_limit_g, s.gyro_limit_dps) == (16.0, 2000.0)


def test_magnetic_disturbance_is_the_stated_field_model(trace):
    fault = F.MagneticDisturbance(start_s=2.0, duration_s=3.0, ramp_s=0.5)
    out = fault.apply(trace, np.random.default_rng(0))
    t, m, m2 = trace.mag.t, trace.mag.data, out.mag.data
    outside = ~inside(t, 2.0, 3.0)
    np.testing.assert_array_equal(m2[outside], m[outside])
    plateau = (t >= 2.5) & (t < 4.5)
    d = np.asarray(fault.distortion).reshape(3, 3)
    np.testing.assert_allclose(m2[plateau], m[plateau] @ (np.eye(3) + d).T + fault.offset_ut, atol=1e-12)
    # During the ramps the offset is a fraction in (0, 1) of the full one, growing then shrinking.
    rising = (t > 2.0) & (t < 2.5)
    frac = (m2[rising] - m[rising])[:, 0] / ((m[rising] @ d.T)[:, 0] + fault.offset_ut[0])
    assert np.all((frac > 0) & (frac < 1)) and np.all(np.diff(frac) > 0)
    # The disturbance is big enough to matter: the field moves by > 20 uT at every sample
    # (|D m + b| >= |b| - ||D|| |m| = 56 - 0.37 * 45 uT).
    assert np.linalg.norm(m2[plateau] - m[plateau], axis=1).min() > 20


def test_magnetic_disturbance_without_magnetometer_is_logged_noop():
    tr = make_trace(with_mag=False)
    out = F.MagneticDisturbance(start_s=1.0, duration_s=1.0).apply(tr, np.random.default_rng(0))
    assert out.mag is None and out.accel is tr.accel
    assert F.fault_log(out)[0]["effect"] == {"mag": "absent"}


def test_gyro_bias_ramp(trace):
    fault = F.OrientationDrift(start_s=2.0, duration_s=3.0, torso_rate_deg_per_s=0.0,
                               gyro_bias_ramp_dps_per_s=2.0, gyro_axis=(1.0, 1.0, 0.0))
    out = fault.apply(trace, np.random.default_rng(0))
    t = trace.gyro.t
    diff = out.gyro.data - trace.gyro.data
    expect = np.where(inside(t, 2.0, 3.0), np.radians(2.0) * (t - 2.0), 0.0)
    np.testing.assert_allclose(diff, expect[:, None] * np.array([1, 1, 0]) / math.sqrt(2), atol=1e-12)
    # The view hook leaves the view alone when the torso rate is 0.
    view = oracle_view(out)
    assert F.apply_torso_faults(out, view) is view


# ---------------------------------------------------------------- orientation (view) faults


def _angles_deg(q1, q2):
    return np.degrees((Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude())


def _same_specific_force(view_a, view_b):
    """Both views imply the same accelerometer reading R^T (a - g)."""
    fa = Rotation.from_quat(view_a.quat_watch).inv().apply(view_a.accel - GRAVITY)
    fb = Rotation.from_quat(view_b.quat_watch).inv().apply(view_b.accel - GRAVITY)
    np.testing.assert_allclose(fa, fb, atol=1e-9)


def test_torso_drift_ramps_inside_and_resets_after(trace):
    out = F.OrientationDrift(start_s=2.0, duration_s=3.0, torso_rate_deg_per_s=4.0).apply(
        trace, np.random.default_rng(0))
    assert out.gyro is trace.gyro  # gyro ramp 0: raw streams untouched
    clean = oracle_view(out)
    view = F.apply_torso_faults(out, clean)
    win = inside(clean.t, 2.0, 3.0)
    err = _angles_deg(clean.quat_watch, view.quat_watch)
    np.testing.assert_allclose(err[win], 4.0 * (clean.t[win] - 2.0), atol=1e-6)
    assert np.all(err[~win] == 0)
    # A heading error: the forearm's elevation (z of watch x) is unchanged.
    zx = lambda v: Rotation.from_quat(v.quat_watch).apply([1.0, 0, 0])[:, 2]
    np.testing.assert_allclose(zx(view), zx(clean), atol=1e-12)
    _same_specific_force(view, clean)
    assert view.source.endswith("+drift")


def test_cloud_miss_rotates_the_view_and_the_cloud_misses_the_elbow(trace):
    from armtrak_bench.arm.point_cloud import exact_cloud

    from armtrak_bench.arm.sphere_grid import fibonacci_sphere

    out = F.CloudMiss(start_s=2.0, duration_s=3.0).apply(trace, np.random.default_rng(0))
    clean = oracle_view(out)
    view = F.apply_torso_faults(out, clean)
    win = inside(clean.t, 2.0, 3.0)
    err = _angles_deg(clean.quat_watch, view.quat_watch)
    np.testing.assert_allclose(err[win], 120.0, atol=1e-6)
    assert np.all(err[~win] == 0)
    _same_specific_force(view, clean)
    # Is the true elbow direction in the cloud of the reported orientation? (every 10th sample)
    k = np.arange(0, len(clean.t), 10)
    u = trace.truth.elbow[k] / ARM.upper_arm
    r_seen = Rotation.from_quat(view.quat_watch[k]).as_matrix()
    hit = np.array([exact_cloud(u[i:i + 1], r_seen[i])[0] for i in range(len(k))])
    assert hit[~win[k]].all(), "the true elbow must be in the cloud of the true orientation"
    assert hit[win[k]].mean() <= 0.1, f"the cloud still holds the elbow at {hit[win[k]].mean():.0%}"
    # ... and misses it by a wide angle: the median distance from the true elbow direction to
    # the nearest cloud direction (an empty cloud counts as a miss by 180 deg) exceeds 30 deg.
    dirs = fibonacci_sphere(6000)
    masks = exact_cloud(dirs, r_seen[win[k]])
    miss = [np.degrees(np.arccos(np.clip(dirs[m] @ ui, -1, 1))).min() if m.any() else 180.0
            for m, ui in zip(masks, u[win[k]])]
    assert np.median(miss) > 30.0, np.median(miss)


def _reachable_quats(n, seed=0):
    th = sample_in_range(np.random.default_rng(seed), n)
    return Rotation.from_matrix(forward_kinematics(th, ARM).r_watch).as_quat()


def test_unreachable_orientation_is_far_from_every_sampled_posture():
    # Independent of point_cloud.py: none of 200k in-range postures (uniform in the range of
    # motion) comes within 10 degrees. (Sampling overestimates the true distance, which the
    # widened-cloud test below bounds from the other side.)
    q = _reachable_quats(200_000)
    target = Rotation.from_rotvec(np.radians(F.UNREACHABLE_ROTVEC_DEG)).as_quat()
    nearest = np.degrees(2 * np.arccos(min(1.0, np.abs(q @ target).max())))
    assert nearest > 10.0, nearest


def test_empty_cloud_reports_the_unreachable_orientation_and_its_cloud_is_empty(trace):
    from armtrak_bench.arm.point_cloud import exact_cloud
    from armtrak_bench.arm.sphere_grid import fibonacci_sphere

    out = F.EmptyCloud(start_s=2.0, duration_s=1.0).apply(trace, np.random.default_rng(0))
    clean = oracle_view(out)
    view = F.apply_torso_faults(out, clean)
    win = inside(clean.t, 2.0, 1.0)
    target = Rotation.from_rotvec(np.radians(F.UNREACHABLE_ROTVEC_DEG))
    np.testing.assert_allclose(_angles_deg(view.quat_watch[win], np.tile(target.as_quat(), (win.sum(), 1))),
                               0.0, atol=1e-6)
    np.testing.assert_array_equal(view.quat_watch[~win], clean.quat_watch[~win])
    _same_specific_force(view, clean)
    dirs = fibonacci_sphere(20_000)  # ~1.6 degree spacing, the whole sphere
    assert not exact_cloud(dirs, target.as_matrix()).any()
    assert not exact_cloud(dirs, target.as_matrix(), tolerance_deg=10.0).any()
    # ... while every clean orientation has a non-empty cloud.
    r_clean = Rotation.from_quat(clean.quat_watch[::50]).as_matrix()
    assert exact_cloud(dirs, r_clean).any(axis=-1).all()


def test_view_hooks_compose_in_log_order(trace):
    chain = [F.CloudMiss(start_s=1.0, duration_s=4.0, angle_deg=30.0),
             F.OrientationDrift(start_s=3.0, duration_s=2.0, torso_rate_deg_per_s=10.0)]
    out = F.apply_chain(trace, chain, np.random.default_rng(0))
    clean = oracle_view(out)
    view = F.apply_torso_faults(out, clean)
    # Both about z, so the errors add: 30 deg + 10 deg/s * (t - 3) where both apply.
    t = clean.t
    expect = np.where(inside(t, 1.0, 4.0), 30.0, 0.0) + np.where(inside(t, 3.0, 2.0), 10.0 * (t - 3.0), 0.0)
    np.testing.assert_allclose(_angles_deg(clean.quat_watch, view.quat_watch), expect, atol=1e-6)


# ---------------------------------------------------------------- log, determinism, composition


def test_log_records_what_and_when(trace):
    out = F.DropSamples(start_s=1.5, duration_s=2.0, probability=0.3).apply(trace, np.random.default_rng(0))
    (entry,) = F.fault_log(out)
    assert entry["fault"] == "drop_samples"
    assert entry["start_t"] == 1.5 and entry["end_t"] == 3.5
    assert entry["params"]["probability"] == 0.3
    assert isinstance(out.meta[F.META_KEY], str)  # meta stays JSON-able scalars
    assert json.loads(out.meta[F.META_KEY]) == [entry]
    assert F.fault_windows(out) == [(1.5, 3.5)]
    assert out.meta["user"] == 1  # other meta kept
    inf = F.Saturation(start_s=1.0).apply(trace, np.random.default_rng(0))
    assert F.fault_windows(inf) == [(1.0, float(trace.accel.t[-1]))]


def test_window_after_the_trace_end_is_refused(trace):
    with pytest.raises(DataError, match="window starts at 100 s"):
        F.Saturation(start_s=100.0).apply(trace, np.random.default_rng(0))


def _arrays(tr):
    out = []
    for name in F.STREAMS:
        s = getattr(tr, name)
        out += [s.t, s.data] if s is not None else []
    return out


ALL_RANDOM = [F.DropSamples(start_s=1.0, duration_s=3.0, probability=0.3),
              F.ClockJitter(start_s=2.0, duration_s=3.0, sigma_ms=1.0)]


def test_same_seed_same_trace_other_seed_other_trace(trace):
    a = F.apply_chain(trace, ALL_RANDOM, np.random.default_rng(7))
    b = F.apply_chain(trace, ALL_RANDOM, np.random.default_rng(7))
    c = F.apply_chain(trace, ALL_RANDOM, np.random.default_rng(8))
    for x, y in zip(_arrays(a), _arrays(b)):
        np.testing.assert_array_equal(x, y)
    assert dict(a.meta) == dict(b.meta)
    assert any(x.shape != z.shape or not np.array_equal(x, z) for x, z in zip(_arrays(a), _arrays(c)))


def test_apply_is_pure(trace):
    before = [x.copy() for x in _arrays(trace)]
    F.apply_chain(trace, ALL_RANDOM + [F.Saturation(accel_limit_g=1.0)], np.random.default_rng(0))
    for x, y in zip(before, _arrays(trace)):
        np.testing.assert_array_equal(x, y)
    assert F.META_KEY not in trace.meta


def test_chain_equals_sequential_application_with_spawned_rngs(trace):
    chain = [F.DropBurst(start_s=1.0, duration_s=0.5), F.Saturation(start_s=5.0, duration_s=1.0,
                                                                    accel_limit_g=0.5),
             F.ClockJitter(start_s=3.0, duration_s=1.0)]
    got = F.apply_chain(trace, chain, np.random.default_rng(5))
    rngs = np.random.default_rng(5).spawn(3)
    manual = trace
    for fault, r in zip(chain, rngs):
        manual = fault.apply(manual, r)
    for x, y in zip(_arrays(got), _arrays(manual)):
        np.testing.assert_array_equal(x, y)
    assert [e["fault"] for e in F.fault_log(got)] == ["drop_burst", "saturation", "clock_jitter"]
    # Disjoint windows: each region shows only its own fault.
    acc, old = got.accel, trace.accel
    assert not inside(acc.t, 1.0, 0.5).any()
    sat = inside(old.t, 5.0, 1.0)
    np.testing.assert_array_equal(acc.data[inside(acc.t, 5.0, 1.0)],
                                  np.clip(old.data[sat], -0.5 * G, 0.5 * G))
    quiet = ~inside(old.t, 1.0, 0.5) & ~inside(old.t, 3.0, 1.0)
    np.testing.assert_array_equal(np.isin(old.t[quiet], acc.t), True)


# ---------------------------------------------------------------- knobs and configs


@pytest.mark.parametrize("make, knob", [
    (lambda: F.DropSamples(probability=0.0), "probability"),
    (lambda: F.DropSamples(probability=1.5), "probability"),
    (lambda: F.DropSamples(start_s=-1.0), "start_s"),
    (lambda: F.DropSamples(duration_s=0.0), "duration_s"),
    (lambda: F.DropSamples(duration_s=float("nan")), "duration_s"),
    (lambda: F.DropSamples(streams=("baro",)), "streams"),
    (lambda: F.ClockJitter(sigma_ms=-1.0), "sigma_ms"),
    (lambda: F.Saturation(accel_limit_g=0.0), "accel_limit_g"),
    (lambda: F.MagneticDisturbance(offset_ut=(1.0, 2.0)), "offset_ut"),
    (lambda: F.MagneticDisturbance(ramp_s=-0.1), "ramp_s"),
    (lambda: F.OrientationDrift(torso_axis=(0.0, 0.0, 0.0)), "torso_axis"),
    (lambda: F.CloudMiss(angle_deg=0.0), "angle_deg"),
    (lambda: F.EmptyCloud(rotvec_deg=(1.0, float("inf"), 0.0)), "rotvec_deg"),
])
def test_bad_knobs_are_config_errors_naming_the_knob(make, knob):
    with pytest.raises(ConfigError) as err:
        make()
    assert err.value.field == knob and err.value.fix


EXPECTED_CHAINS = {"none", "dropout", "jitter", "saturation", "magnetic", "drift", "cloud_miss",
                   "empty_cloud", "all"}


def test_every_named_chain_loads():
    assert EXPECTED_CHAINS <= set(F.chain_names())
    for name in F.chain_names():
        cfg = F.load_chain_config(name)
        assert cfg["name"] == name
        chain = F.chain_from_config(cfg["transforms"])
        assert (len(chain) == 0) == (name == "none")
        assert all(isinstance(f, F.Fault) for f in chain)
    # 'all' holds every fault class.
    assert {type(f) for f in F.chain_from_config(F.load_chain_config("all")["transforms"])} == set(F.FAULTS.values())


def test_chains_load_through_hydra_compose():
    from hydra import compose, initialize_config_dir

    from armtrak_bench.paths import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR / "faults"), version_base="1.3"):
        cfg = compose(config_name="dropout")
    assert [type(f) for f in F.chain_from_config(cfg.transforms)] == [F.DropSamples, F.DropBurst]


@pytest.mark.parametrize("spec, field", [
    ({"_target_": "os.system", "command": "true"}, "_target_"),
    ({"_target_": "armtrak_bench.datasets.faults.rotate_view"}, "_target_"),
    ({}, "_target_"),
    ({"_target_": "armtrak_bench.datasets.faults.Saturation", "acel_limit_g": 2.0}, "acel_limit_g"),
])
def test_fault_configs_instantiate_only_documented_targets(spec, field):
    with pytest.raises(ConfigError) as err:
        F.make_fault(spec)
    assert err.value.field == field


def test_unknown_chain_name():
    with pytest.raises(ConfigError, match="not a fault chain"):
        F.load_chain_config("../config")


# ---------------------------------------------------------------- the dataset wrapper


class TinyDataset(Dataset):
    name = "tiny"

    def __init__(self, version="v1"):
        self._version = version

    @property
    def version(self):
        return self._version

    def trace_ids(self):
        return ["a", "b"]

    def load(self, trace_id):
        return make_trace(duration=6.0, trace_id=trace_id, phase=0.0 if trace_id == "a" else 1.0)


def test_transformed_dataset_version_and_determinism():
    base = TinyDataset()
    chain = [F.DropSamples(start_s=1.0, duration_s=2.0, probability=0.5)]
    ds = TransformedDataset(base, chain, seed=3, label="dropout")
    assert ds.name == "tiny" and ds.trace_ids() == ["a", "b"]
    assert ds.version.startswith("v1+dropout-") and ds.version != base.version
    # Same chain and seed: same version; another knob, seed or base version: another version.
    assert TransformedDataset(base, list(chain), seed=3, label="dropout").version == ds.version
    others = [TransformedDataset(base, [F.DropSamples(start_s=1.0, duration_s=2.0, probability=0.6)],
                                 seed=3, label="dropout"),
              TransformedDataset(base, chain, seed=4, label="dropout"),
              TransformedDataset(TinyDataset("v2"), chain, seed=3, label="dropout")]
    assert len({ds.version, *(o.version for o in others)}) == 4
    assert TransformedDataset(base, [], seed=3).version == "v1"
    # Per-trace randomness does not depend on load order.
    b_first = ds.load("b")
    ds.load("a")
    for x, y in zip(_arrays(b_first), _arrays(ds.load("b"))):
        np.testing.assert_array_equal(x, y)
    assert ds.load("a").meta["dataset_version"] == ds.version
    # Each trace has its own stream of randomness.
    assert ds.rng_for("a").random() != ds.rng_for("b").random()


def test_from_config_wraps_only_real_chains():
    base = TinyDataset()
    assert from_config(base, F.load_chain_config("none")) is base
    ds = from_config(base, F.load_chain_config("cloud_miss"))
    assert isinstance(ds, TransformedDataset) and "+cloud_miss-" in ds.version


def test_transformed_dataset_refuses_bad_arguments():
    with pytest.raises(ConfigError, match="seed"):
        TransformedDataset(TinyDataset(), [], seed=-1)
    with pytest.raises(ConfigError, match="transforms"):
        TransformedDataset(TinyDataset(), [object()])
    with pytest.raises(ConfigError, match="name"):
        TransformedDataset(TinyDataset(), [], label="../x")


@settings(max_examples=25, deadline=None)
@given(start=st.floats(0.0, 6.0), dur=st.floats(0.05, 4.0), p=st.floats(0.01, 1.0),
       sigma=st.floats(0.01, 20.0), seed=st.integers(0, 2**32 - 1))
def test_random_sensor_chains_give_valid_traces_changed_only_inside(start, dur, p, sigma, seed):
    tr = make_trace(duration=7.0)
    chain = [F.DropSamples(start_s=start, duration_s=dur, probability=p),
             F.ClockJitter(start_s=start, duration_s=dur, sigma_ms=sigma)]
    try:
        out = F.apply_chain(tr, chain, np.random.default_rng(seed))
    except DataError as exc:
        # The one allowed refusal: a stream emptied by the drop (it names the field and the fix).
        # A drop that removed the trace's tail no longer makes the jitter an error: its window is
        # checked against the trace as recorded (hypothesis once found start 3 s, duration 4 s,
        # p = 1 on this 7-s trace; test_a_drop_of_the_tail_leaves_a_later_fault_nothing_to_do).
        assert "leaves" in str(exc)
        return
    for name in F.STREAMS:
        old, new = getattr(tr, name), getattr(out, name)
        assert np.all(np.diff(new.t) > 0)
        keep_old = ~inside(old.t, start, dur)
        keep_new = ~inside(new.t, start, dur)
        # Jitter may move a sample of the window across its edge, by less than half the interval
        # to its neighbour (which the drop may have widened): compare the samples farther away.
        m = 0.49 * np.diff(new.t).max() + 1.0 / old.rate_hz
        far_old = keep_old & ~inside(old.t, start - m, dur + 2 * m)
        far_new = keep_new & ~inside(new.t, start - m, dur + 2 * m)
        np.testing.assert_array_equal(new.t[far_new], old.t[far_old])
        np.testing.assert_array_equal(new.data[far_new], old.data[far_old])


def test_a_drop_of_the_tail_leaves_a_later_fault_nothing_to_do():
    """The chain that hypothesis found: a burst from 3 s to the end of a 7-s trace, then jitter
    in the same window. The jitter's window lies within the recorded trace, so it is no error; it
    finds no samples and logs that. A window past the recorded end is still refused."""
    tr = make_trace(duration=7.0)
    chain = [F.DropBurst(start_s=3.0, duration_s=4.0), F.ClockJitter(start_s=3.0, duration_s=4.0)]
    out = F.apply_chain(tr, chain, np.random.default_rng(0))
    assert out.accel.t[-1] < tr.t0 + 3.0
    np.testing.assert_array_equal(out.accel.t, tr.accel.t[tr.accel.t < tr.t0 + 3.0])
    jitter = F.fault_log(out)[1]
    assert jitter["fault"] == "clock_jitter" and jitter["effect"]["jittered"]["accel"]["samples"] == 0
    start = tr.t0 + 3.0
    assert F.fault_windows(out)[1] == (start, start)  # empty, not inverted
    # The same jitter once more, on the already shortened trace: still checked against the
    # recorded 6.99 s (the last sample of the 7-s trace at 100 Hz).
    again = F.ClockJitter(start_s=5.0, duration_s=1.0).apply(out, np.random.default_rng(1))
    assert F.fault_log(again)[2]["effect"]["jittered"]["gyro"]["samples"] == 0
    with pytest.raises(DataError, match=r"'clock_jitter'.start_s.*lasts only 6.99 s"):
        F.ClockJitter(start_s=7.5, duration_s=1.0).apply(out, np.random.default_rng(1))


def test_a_drop_at_the_start_does_not_shift_later_windows(trace):
    chain = [F.DropBurst(start_s=0.0, duration_s=1.0), F.Saturation(start_s=2.0, duration_s=1.0,
                                                                     accel_limit_g=0.5)]
    out = F.apply_chain(trace, chain, np.random.default_rng(0))
    assert out.t0 >= 1.0  # the trace now starts later ...
    assert F.fault_windows(out) == [(0.0, 1.0), (2.0, 3.0)]  # ... the windows do not move
    sat = inside(out.accel.t, 2.0, 1.0)
    assert np.abs(out.accel.data[sat]).max() <= 0.5 * G
    assert np.abs(out.accel.data[~sat & (out.accel.t < 2.0)]).max() > 0.5 * G


def test_fault_table_command_writes_a_table(tmp_path):
    from armtrak_bench.commands import fault_table

    out = tmp_path / "faults.md"
    rc = fault_table.main(["--users", "1", "--duration-s", "12", "--grid-cm", "12", "--estimators",
                           "averaging", "--faults", "cloud_miss,dropout", "--orientation", "oracle",
                           "--out", str(out), "--quiet"])
    assert rc == 0
    text = out.read_text()
    assert "| estimator | dropout | cloud_miss |" in text  # canonical column order
    row = next(line for line in text.splitlines() if line.startswith("| averaging | ") and "/" in line)
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    during_miss = float(cells[1].split("/")[0])
    clean_during = float(cells[1].split("(")[1].split("/")[0])
    assert during_miss > clean_during  # the fault shows in the table
    assert fault_table.main(["--faults", "nonsense", "--out", str(out), "--quiet"]) == 2
