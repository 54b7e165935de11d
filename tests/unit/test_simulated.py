"""The simulated dataset: ids, determinism, laziness, frames end to end, turning, cache."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from armtrak_bench import paths
from armtrak_bench.arm.model import forward_kinematics
from armtrak_bench.datasets import cache as cache_mod
from armtrak_bench.datasets import simulated
from armtrak_bench.datasets.cache import cache_path, load_trace, save_trace
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G, quat_to_matrix, rot_z
from armtrak_bench.simulation.imu import ImuSpec, second_difference
from armtrak_bench.orientation.sources import linear_accel_tcs
from armtrak_bench.types import SensorStream

NOISELESS = ImuSpec().noiseless()


def _small(**kw) -> SimulatedDataset:
    base = dict(name="sim_test", n_users=2, free_form_s=12.0, below_shoulder_s=12.0,
                gestures=("eating",), gesture_repetitions=2, cache=False)
    return SimulatedDataset(**{**base, **kw})


def _assert_same(a, b):
    assert a.trace_id == b.trace_id and a.arm == b.arm and dict(a.meta) == dict(b.meta)
    for name in ("accel", "gyro", "mag"):
        np.testing.assert_array_equal(getattr(a, name).t, getattr(b, name).t)
        np.testing.assert_array_equal(getattr(a, name).data, getattr(b, name).data)
    for f in ("t", "elbow", "wrist", "quat_watch", "yaw"):
        np.testing.assert_array_equal(getattr(a.truth, f), getattr(b.truth, f))


# --- ids and presets ---------------------------------------------------------------------

def test_trace_ids_and_preset_sizes_without_generating(monkeypatch):
    monkeypatch.setattr(SimulatedDataset, "generate", lambda self, tid: pytest.fail("generated"))
    quick = SimulatedDataset()
    assert quick.trace_ids()[:3] == ["u01-free_form-r00", "u01-below_shoulder-r00", "u01-gestures-eating-r00"]
    assert len(quick) == 10
    paper = SimulatedDataset(**{k: v for k, v in OmegaConf.to_container(
        OmegaConf.load(paths.CONF_DIR / "dataset" / "sim_paper.yaml")).items() if k != "_target_"})
    assert len(paper) == 8 * (2 + 9 * 10)
    assert "u08-gestures-digits-r09" in paper.trace_ids() and "u03-gestures-eating-r04" in paper.trace_ids()
    assert paper.total_duration_estimate_s() > 8 * 360


@pytest.mark.parametrize("preset", ["sim_quick", "sim_paper", "sim_turning", "sim_clean"])
def test_presets_instantiate_through_the_registry(preset):
    from armtrak_bench import registry

    ds = registry.instantiate(OmegaConf.load(paths.CONF_DIR / "dataset" / f"{preset}.yaml"), preset, "dataset")
    assert isinstance(ds, SimulatedDataset) and ds.name == preset
    assert isinstance(ds.imu, ImuSpec) and isinstance(ds.gestures, tuple)
    if preset == "sim_quick":  # the yaml and the class defaults are the same dataset
        assert ds.version == SimulatedDataset().version
    if preset == "sim_clean":  # sim_quick's motions with a perfect IMU
        assert ds.imu == ImuSpec().noiseless()
        clean, quick = dataclasses.replace(ds, cache=False), SimulatedDataset(cache=False)
        np.testing.assert_array_equal(clean.load("u02-gestures-eating-r00").truth.wrist,
                                      quick.load("u02-gestures-eating-r00").truth.wrist)


def test_unknown_trace_id_is_a_clear_error():
    with pytest.raises(DataError, match="u01-free_form-r00"):
        _small().load("u09-free_form-r00")


@pytest.mark.parametrize("kw, knob", [({"gestures": ("juggling",)}, "gestures"), ({"n_users": 0}, "n_users"),
                                      ({"imu": {"accel_noise": 1.0}}, "imu.accel_noise"),
                                      ({"upper_arm_m": (0.3, 0.2)}, "upper_arm_m"),
                                      ({"turn_rate_per_min": -1.0}, "turn_rate_per_min"),
                                      ({"sessions": ("free_form", "sleeping")}, "sessions")])
def test_bad_knobs_name_the_knob(kw, knob):
    with pytest.raises(ConfigError, match=knob.replace(".", r"\.")):
        _small(**kw)


# --- users, determinism, laziness --------------------------------------------------------

def test_users_have_plausible_deterministic_arms():
    ds = SimulatedDataset(n_users=8)
    arms = [ds.user_arm(u) for u in range(1, 9)]
    assert all(0.26 <= a.upper_arm <= 0.34 and 0.22 <= a.forearm <= 0.29 for a in arms)
    assert len({a.upper_arm for a in arms}) == 8
    assert arms == [SimulatedDataset(n_users=8).user_arm(u) for u in range(1, 9)]
    assert arms != [SimulatedDataset(n_users=8, seed=1).user_arm(u) for u in range(1, 9)]


def test_same_seed_identical_traces_other_seed_different():
    a, b, c = _small(), _small(), _small(seed=1)
    for tid in ("u01-free_form-r00", "u02-gestures-eating-r01"):
        _assert_same(a.load(tid), b.load(tid))
        assert not np.array_equal(a.load(tid).accel.data[:100], c.load(tid).accel.data[:100])
    assert a.version == b.version != c.version


def test_loading_one_trace_generates_only_that_one(monkeypatch):
    ds = _small()
    made = []
    real = simulated.motion.free_form
    monkeypatch.setattr(simulated.motion, "free_form", lambda *a, **k: made.append(1) or real(*a, **k))
    ds.load("u02-below_shoulder-r00")
    assert made == [1]


def test_sensor_noise_does_not_change_the_motion():
    noisy, clean = _small(), _small(imu=NOISELESS)
    tid = "u01-free_form-r00"
    a, b = noisy.load(tid), clean.load(tid)
    np.testing.assert_array_equal(a.truth.wrist, b.truth.wrist)
    np.testing.assert_array_equal(a.truth.yaw, b.truth.yaw)
    assert 0.01 < np.std(a.accel.data - b.accel.data) < 0.5  # offsets + white noise, m/s^2


def test_meta_and_rates():
    ds = _small()
    tr = ds.load("u02-gestures-eating-r01")
    assert {k: tr.meta[k] for k in ("user", "session", "gesture", "repetition", "dataset", "seed")} == {
        "user": "u02", "session": "gestures", "gesture": "eating", "repetition": 1, "dataset": "sim_test", "seed": 0}
    assert tr.meta["dataset_version"] == ds.version
    assert tr.accel.rate_hz == pytest.approx(200.0) and tr.mag.rate_hz == pytest.approx(100.0)
    assert tr.truth.t.shape == tr.accel.t.shape and tr.arm == ds.user_arm(2)
    ff = ds.load("u01-free_form-r00")
    assert ff.meta["gesture"] is None and ff.duration == pytest.approx(12.0)


# --- frames end to end -------------------------------------------------------------------

def test_noiseless_trace_is_consistent_with_its_ground_truth():
    ds = _small(imu=NOISELESS)
    tr = ds.load("u01-free_form-r00")
    truth = tr.truth
    post_wrist = truth.wrist
    r_tcs = quat_to_matrix(truth.quat_watch)
    # ground truth is the forward kinematics: wrist = elbow + R_watch (l_f, 0, 0)
    np.testing.assert_allclose(post_wrist, truth.elbow + r_tcs[:, :, 0] * tr.arm.forearm, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(truth.elbow, axis=1), tr.arm.upper_arm, atol=1e-12)
    # R f + g in TCS is the wrist's acceleration in TCS (constant facing, no turning)
    lin = linear_accel_tcs(truth.quat_watch, tr.accel.data)
    np.testing.assert_allclose(lin, second_difference(truth.t, truth.wrist), atol=1e-9)
    # gyro integration from the true start orientation in ECS follows Rz(psi) R_watch
    r_ecs = rot_z(truth.yaw) @ r_tcs
    r = Rotation.from_matrix(r_ecs[0])
    dt = np.diff(tr.gyro.t)
    worst = 0.0
    for k in range(0, len(dt)):
        r = r * Rotation.from_rotvec(tr.gyro.data[k] * dt[k])
        if k % 50 == 0:
            worst = max(worst, (r.inv() * Rotation.from_matrix(r_ecs[k + 1])).magnitude())
    assert np.degrees(worst) < 1e-6
    # the magnetometer reads the earth field rotated into the watch frame
    field = np.einsum("nij,nj->ni", r_ecs[::2], tr.mag.data)
    np.testing.assert_allclose(field, np.tile(ds.imu.earth_field_ecs(), (len(field), 1)), atol=1e-9)


def test_trace_starts_at_rest_in_a_relaxed_hang():
    tr = _small(imu=NOISELESS).load("u01-below_shoulder-r00")
    f0 = tr.accel.data[5]
    assert f0[0] < -0.95 * G  # watch x points down: +g along up means about -9.8 on x
    assert np.linalg.norm(tr.gyro.data[5]) < 1e-6


def test_turning_knob_rotates_the_torso_and_the_gyro_sees_it():
    ds = _small(imu=NOISELESS, free_form_s=60.0, turn_rate_per_min=6.0, yaw_drift_deg_per_min=10.0,
                turn_step_deg=60.0)
    tr = ds.load("u01-free_form-r00")
    yaw = tr.truth.yaw
    steps = np.degrees(np.abs(np.diff(yaw)))
    assert np.degrees(np.ptp(yaw)) > 30.0  # turns happened
    assert steps.max() * 200 < 200.0  # but at human yaw rates (< 200 deg/s)
    # the first relaxed hang has no turn, only the slow drift (10 deg/min)
    first = np.degrees(abs(yaw[int(1.5 * 200)] - yaw[0]))
    assert first == pytest.approx(10.0 / 60.0 * 1.5, rel=1e-6)
    # gyro integration in ECS reproduces Rz(psi) R_watch, so the turning is in the sensor data
    r_ecs = rot_z(yaw) @ quat_to_matrix(tr.truth.quat_watch)
    r = Rotation.from_matrix(r_ecs[0])
    for k, dt in enumerate(np.diff(tr.gyro.t)):
        r = r * Rotation.from_rotvec(tr.gyro.data[k] * dt)
    assert np.degrees((r.inv() * Rotation.from_matrix(r_ecs[-1])).magnitude()) < 1e-6
    # and the default (no turning) keeps the facing constant
    still = _small(imu=NOISELESS).load("u01-free_form-r00").truth.yaw
    assert np.ptp(still) == 0.0


def test_fixed_facing_knob():
    tr = _small(facing_yaw_deg=90.0).load("u01-free_form-r00")
    np.testing.assert_allclose(tr.truth.yaw, np.pi / 2)


# --- cache -------------------------------------------------------------------------------

def test_cache_round_trip_serves_identical_trace(monkeypatch):
    ds = _small(cache=True, name="sim_cache_rt")
    tid = "u01-gestures-eating-r00"
    first = ds.load(tid)
    path = cache_path(ds.name, ds.version, tid)
    assert path.is_file() and path.is_relative_to(paths.cache_dir())
    monkeypatch.setattr(SimulatedDataset, "generate", lambda self, t: pytest.fail("regenerated"))
    _assert_same(ds.load(tid), first)


def test_corrupt_cache_file_is_regenerated():
    ds = _small(cache=True, name="sim_cache_bad")
    tid = "u01-free_form-r00"
    good = ds.load(tid)
    path = cache_path(ds.name, ds.version, tid)
    path.write_bytes(path.read_bytes()[:1000])  # truncated, as by a killed writer without os.replace
    with pytest.warns(RuntimeWarning, match="regenerating"):
        again = ds.load(tid)
    _assert_same(again, good)
    load_trace(path)  # and the file was repaired


def test_version_bump_changes_the_key_and_never_serves_stale_data(monkeypatch):
    ds = _small(cache=True, name="sim_cache_ver")
    tid = "u01-free_form-r00"
    ds.load(tid)
    old_path = cache_path(ds.name, ds.version, tid)
    monkeypatch.setattr(simulated, "SIM_VERSION", "999")
    bumped = _small(cache=True, name="sim_cache_ver")
    assert bumped.version != ds.version
    calls = []
    real = SimulatedDataset.generate
    monkeypatch.setattr(SimulatedDataset, "generate", lambda self, t: calls.append(t) or real(self, t))
    bumped.load(tid)
    assert calls == [tid] and cache_path(bumped.name, bumped.version, tid) != old_path
    # a knob change moves the key too
    assert _small(cache=True, name="sim_cache_ver", imu={"accel_noise_ug": 300.0}).version != bumped.version


def test_file_under_the_wrong_key_is_not_served(tmp_path):
    ds = _small()
    tr = ds.load("u01-free_form-r00")
    p = tmp_path / "x.npz"
    save_trace(p, tr, key="a")
    with pytest.raises(DataError, match="key"):
        load_trace(p, key="b")


def test_save_load_generic_trace_without_mag_or_truth_with_fused(tmp_path):
    tr = _small().load("u01-gestures-eating-r00")
    fused = SensorStream("linear_accel", tr.accel.t, tr.accel.data * 0.5, "m/s^2")
    bare = dataclasses.replace(tr, mag=None, truth=None, fused={"linear_accel": fused}, meta={"x": [1, 2]})
    p = tmp_path / "sub" / "bare.npz"
    save_trace(p, bare)
    back = load_trace(p)
    assert back.mag is None and back.truth is None and dict(back.meta) == {"x": [1, 2]}
    np.testing.assert_array_equal(back.fused["linear_accel"].data, fused.data)
    np.testing.assert_array_equal(back.gyro.data, tr.gyro.data)
    # no pickle anywhere: every array loads with allow_pickle=False
    with np.load(p, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)
    assert not list(Path(p.parent).glob("*.tmp"))  # no temporary left behind


@pytest.mark.parametrize("part", ["", ".", "..", "../x", "a/b"])
def test_cache_path_stays_inside_the_cache(part):
    for args in ((part, "v1", "t1"), ("sim", part, "t1"), ("sim", "v1", part)):
        rel = cache_path(*args).resolve().relative_to(paths.cache_dir().resolve())
        assert len(rel.parts) == 3


def test_knob_hash_is_stable_and_order_free():
    assert cache_mod.knob_hash({"a": 1, "b": (1, 2)}) == cache_mod.knob_hash({"b": [1, 2], "a": 1})
    assert cache_mod.knob_hash({"a": 1}) != cache_mod.knob_hash({"a": 2})


def test_version_carries_a_fingerprint_of_the_generator_code(tmp_path, monkeypatch):
    # A generator edit without a SIM_VERSION bump must still change the version (and so the
    # cache key): the version embeds a hash of the generator's source files.
    from pathlib import Path

    fp = simulated._generator_fingerprint()
    assert fp == simulated.GENERATOR_FINGERPRINT and fp in SimulatedDataset().version
    motion_py = Path(simulated.__file__).resolve().parents[1] / "simulation" / "motion.py"
    original = Path.read_bytes

    def edited(path):
        data = original(path)
        return data + b"\n# edited\n" if Path(path).resolve() == motion_py else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    assert simulated._generator_fingerprint() != fp
