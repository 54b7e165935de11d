"""Recording format: round trips (simulate -> write -> load), alignment, mirroring, units, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armtrak_bench.datasets.recorded import (RecordedDataset, inspect_recording, load_recording,
                                             write_recording)
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ArmtrakError, ConfigError, DataError
from armtrak_bench.arm.frames import G, mirror_angular_rate, mirror_specific_force, quat_to_matrix


@pytest.fixture(scope="module")
def sim_trace():
    ds = SimulatedDataset(name="rt_test", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    return ds.load(ds.trace_ids()[0])


def _same_rotations(q1, q2, atol=1e-9):
    np.testing.assert_allclose(quat_to_matrix(q1), quat_to_matrix(q2), atol=atol)


def _assert_same_trace(a, b, atol=1e-9, skip_meta=()):
    assert a.trace_id == b.trace_id
    assert a.arm == b.arm
    for s1, s2 in ((a.accel, b.accel), (a.gyro, b.gyro), (a.mag, b.mag)):
        np.testing.assert_allclose(s2.t, s1.t, atol=atol)
        np.testing.assert_allclose(s2.data, s1.data, atol=atol)
        assert s1.unit == s2.unit
    ta, tb = a.truth, b.truth
    np.testing.assert_allclose(tb.t, ta.t, atol=atol)
    np.testing.assert_allclose(tb.elbow, ta.elbow, atol=atol)
    np.testing.assert_allclose(tb.wrist, ta.wrist, atol=atol)
    _same_rotations(tb.quat_watch, ta.quat_watch, atol)
    np.testing.assert_allclose(np.cos(tb.yaw - ta.yaw), 1.0, atol=atol)  # yaw is defined mod 2 pi
    for k, v in a.meta.items():
        if k not in skip_meta:
            assert b.meta[k] == v, k


def test_round_trip_of_a_simulated_trace(tmp_path, sim_trace):
    folder = write_recording(tmp_path / sim_trace.trace_id, sim_trace)
    rec = inspect_recording(folder)
    assert [p for p in rec.problems if p.severity == "error"] == []
    back = load_recording(folder)
    _assert_same_trace(sim_trace, back)
    assert back.meta["truth_orientation"] == "recorded"
    ds = RecordedDataset(path=str(tmp_path))
    assert ds.trace_ids() == [sim_trace.trace_id]
    loaded = ds.load(sim_trace.trace_id)
    _assert_same_trace(sim_trace, loaded, skip_meta=("dataset", "dataset_version"))
    assert loaded.meta["dataset"] == "recorded" and loaded.meta["source_dataset"] == sim_trace.meta["dataset"]
    # another folder, or an edited recording, gets another version (results are keyed by it)
    before = ds.version
    write_recording(tmp_path / "other" / "x", sim_trace)
    assert RecordedDataset(path=str(tmp_path / "other")).version != before
    before = RecordedDataset(path=str(tmp_path)).version
    assert RecordedDataset(path=str(tmp_path)).version == before  # stable while nothing changes
    (folder / "meta.json").write_text((folder / "meta.json").read_text() + " ")
    assert RecordedDataset(path=str(tmp_path)).version != before


def _rewrite_csv(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _scale_columns(path, factor, time_factor=1.0, time_shift=0.0):
    def fn(lines):
        out = [lines[0]]
        for line in lines[1:]:
            v = [float(x) for x in line.split(",")]
            out.append(",".join(repr(float(x)) for x in [v[0] * time_factor + time_shift] + [x * factor for x in v[1:]]))
        return out
    _rewrite_csv(path, fn)


def _edit_meta(folder, **changes):
    meta = json.loads((folder / "meta.json").read_text())
    for key, value in changes.items():
        if value is None:
            meta.pop(key, None)
        else:
            meta[key] = value
    (folder / "meta.json").write_text(json.dumps(meta))


def test_declared_units_are_converted(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "units", sim_trace)
    _scale_columns(folder / "accel.csv", 1 / G)
    _scale_columns(folder / "gyro.csv", 180 / np.pi)
    _scale_columns(folder / "mag.csv", 1000.0)
    _scale_columns(folder / "skeleton.csv", 1.0, time_factor=1000.0)
    for name in ("accel", "gyro", "mag"):
        _scale_columns(folder / f"{name}.csv", 1.0, time_factor=1000.0)
    _edit_meta(folder, units={"accel": "g", "gyro": "deg/s", "mag": "nT"}, time_unit="ms")
    _assert_same_trace(sim_trace, load_recording(folder), atol=1e-7)


def test_time_offsets_and_stretching_align_the_skeleton(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "offset", sim_trace)
    _scale_columns(folder / "skeleton.csv", 1.0, time_shift=0.75)  # skeleton clock 0.75 s late
    _edit_meta(folder, time_offsets_s={"skeleton": -0.75})
    _assert_same_trace(sim_trace, load_recording(folder), atol=1e-7)

    folder = write_recording(tmp_path / "stretch", sim_trace)
    # Skeleton clock runs 3 % fast and starts elsewhere, over the same span as the IMU.
    t0 = sim_trace.accel.t[0]
    _scale_columns(folder / "skeleton.csv", 1.0, time_factor=1.03, time_shift=12.0 - 1.03 * t0)
    _scale_columns(folder / "gyro.csv", 1.0, time_factor=0.98, time_shift=-5.0)
    _scale_columns(folder / "mag.csv", 1.0, time_factor=0.98, time_shift=-5.0)
    _edit_meta(folder, align="stretch")
    back = load_recording(folder)
    assert back.meta["align"] == "stretch"
    np.testing.assert_allclose(back.truth.elbow, sim_trace.truth.elbow, atol=1e-7)
    np.testing.assert_allclose(back.gyro.t, sim_trace.gyro.t, atol=1e-7)


def test_sensor_to_watch_mounting_is_applied(tmp_path, sim_trace):
    """Streams written in a sensor frame turned by a random rotation, with the rotation declared."""
    from scipy.spatial.transform import Rotation

    m = Rotation.from_rotvec([0.3, -1.1, 2.0]).as_matrix()  # watch = m @ sensor
    folder = write_recording(tmp_path / "mount", sim_trace)
    for name in ("accel", "gyro", "mag"):
        path = folder / f"{name}.csv"
        lines = path.read_text().splitlines()
        rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        rows[:, 1:] = rows[:, 1:] @ m  # sensor = m^T watch
        path.write_text("\n".join([lines[0]] + [",".join(repr(float(x)) for x in r) for r in rows]) + "\n")
    _edit_meta(folder, sensor_to_watch=m.tolist())
    _assert_same_trace(sim_trace, load_recording(folder), atol=1e-9)
    _edit_meta(folder, sensor_to_watch=(m * [1, 1, -1]).tolist())  # a reflection is refused
    assert any(p.field == "sensor_to_watch" for p in inspect_recording(folder).problems)


def test_right_wrist_recording_is_mirrored_into_the_left(tmp_path, sim_trace):
    """Write the mirror image of a left-wrist trace as a right-wrist recording: it loads back as the original."""
    folder = write_recording(tmp_path / "right", sim_trace)
    for name, fn in (("accel", mirror_specific_force), ("mag", mirror_specific_force), ("gyro", mirror_angular_rate)):
        path = folder / f"{name}.csv"
        lines = path.read_text().splitlines()
        rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
        rows[:, 1:] = fn(rows[:, 1:])
        path.write_text("\n".join([lines[0]] + [",".join(repr(float(x)) for x in r) for r in rows]) + "\n")
    sk = folder / "skeleton.csv"
    lines = sk.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    for k, name in enumerate(header):
        if name.endswith("_y"):
            rows[:, k] *= -1  # reflect the world through its x-z plane
    q = rows[:, header.index("watch_qx"):header.index("watch_qw") + 1]
    q[:, [0, 2]] *= -1  # quaternion of S R S: (x, y, z, w) -> (-x, y, -z, w)
    rows[:, header.index("watch_qx"):header.index("watch_qw") + 1] = q
    header = [h.replace("left_", "LEFT_").replace("right_", "left_").replace("LEFT_", "right_") for h in header]
    sk.write_text("\n".join([",".join(header)] + [",".join(repr(float(x)) for x in r) for r in rows]) + "\n")
    meta = json.loads((folder / "meta.json").read_text())
    meta["wrist"] = "right"
    meta["skeleton"]["joints"] = {r: r for r in ("left_shoulder", "right_shoulder", "spine_low", "spine_high",
                                                 "right_elbow", "right_wrist")}
    (folder / "meta.json").write_text(json.dumps(meta))
    back = load_recording(folder)
    assert back.meta["mirrored"]
    np.testing.assert_allclose(back.accel.data, sim_trace.accel.data, atol=1e-12)
    np.testing.assert_allclose(back.gyro.data, sim_trace.gyro.data, atol=1e-12)
    np.testing.assert_allclose(back.truth.elbow, sim_trace.truth.elbow, atol=1e-9)
    np.testing.assert_allclose(back.truth.wrist, sim_trace.truth.wrist, atol=1e-9)
    _same_rotations(back.truth.quat_watch, sim_trace.truth.quat_watch)
    # both reflections are through the world x-z plane, so they cancel: the yaw comes back too
    np.testing.assert_allclose(np.cos(back.truth.yaw - sim_trace.truth.yaw), 1.0, atol=1e-9)


def test_fused_only_recording_gives_raw_like_streams(tmp_path, sim_trace):
    """linear_accel + rotation_vector only: the loader derives accel and gyro (f = lin + R^T g_up)."""
    from scipy.spatial.transform import Rotation

    folder = write_recording(tmp_path / "fused", sim_trace)
    # Build the Android streams from the truth: R_ecs = Rz(yaw) R_tcs, lin (device frame) = f - R^T up.
    r = np.einsum("nij,njk->nik", Rotation.from_euler("z", sim_trace.truth.yaw[:, None]).as_matrix(),
                  quat_to_matrix(sim_trace.truth.quat_watch))
    up = np.einsum("nji,j->ni", r, np.array([0.0, 0.0, G]))
    t = sim_trace.truth.t
    assert np.allclose(t, sim_trace.accel.t)
    lin = sim_trace.accel.data - up
    for name, data in (("linear_accel", lin), ("rotation_vector", Rotation.from_matrix(r).as_quat())):
        cols = "xyzw" if name == "rotation_vector" else "xyz"
        (folder / f"{name}.csv").write_text("t," + ",".join(cols) + "\n" + "\n".join(
            ",".join(repr(float(x)) for x in (ti, *row)) for ti, row in zip(t, data)) + "\n")
    (folder / "accel.csv").unlink()
    (folder / "gyro.csv").unlink()
    meta = json.loads((folder / "meta.json").read_text())
    meta["units"] = {"linear_accel": "m/s^2", "mag": "uT"}
    (folder / "meta.json").write_text(json.dumps(meta))
    back = load_recording(folder)
    assert back.meta["imu_from_fused"] and set(back.fused) == {"linear_accel", "rotation_vector"}
    np.testing.assert_allclose(back.accel.data, sim_trace.accel.data, atol=1e-9)
    # gyro: the rotation step between samples (the IMU's convention); compare away from the end
    step = Rotation.from_rotvec(back.gyro.data[:-1] * np.diff(t)[:, None]).as_matrix()
    np.testing.assert_allclose(r[:-1] @ step, r[1:], atol=1e-9)


# --- bad input: every class reported with file, field and fix --------------------------------------

def _broken(tmp_path, sim_trace, name):
    return write_recording(tmp_path / name, sim_trace)


BREAKERS = {
    "missing_meta": (lambda f: (f / "meta.json").unlink(), "meta.json", "file"),
    "bad_json": (lambda f: (f / "meta.json").write_text("{oops"), "meta.json", "file"),
    "missing_gyro": (lambda f: (f / "gyro.csv").unlink(), "", "streams"),
    "empty_accel": (lambda f: (f / "accel.csv").write_text(""), "accel.csv", "file"),
    "misnamed_column": (lambda f: _rewrite_csv(f / "accel.csv", lambda l: ["t,ax,y,z"] + l[1:]), "accel.csv", "x"),
    "truncated_row": (lambda f: _rewrite_csv(f / "gyro.csv", lambda l: l[:-1] + [l[-1].rsplit(",", 1)[0]]),
                      "gyro.csv", "row"),
    "nan": (lambda f: _rewrite_csv(f / "accel.csv", lambda l: l[:5] + ["0.1,nan,0,0"] + l[6:]), "accel.csv", "x"),
    "non_numeric": (lambda f: _rewrite_csv(f / "accel.csv", lambda l: l[:5] + ["0.1,abc,0,0"] + l[6:]),
                    "accel.csv", "x"),
    "backwards_time": (lambda f: _rewrite_csv(f / "gyro.csv", lambda l: l[:10] + [l[12], l[11], l[10]] + l[13:]),
                       "gyro.csv", "t"),
    "duplicate_time": (lambda f: _rewrite_csv(f / "gyro.csv", lambda l: l[:10] + [l[10], l[10]] + l[11:]),
                       "gyro.csv", "t"),
    "gap": (lambda f: _rewrite_csv(f / "accel.csv", lambda l: l[:100] + l[200:]), "accel.csv", "t"),
    "g_declared_as_si": (lambda f: _scale_columns(f / "accel.csv", 1 / G), "accel.csv", "unit"),
    "si_declared_as_g": (lambda f: _edit_meta(f, units={"accel": "g", "gyro": "rad/s", "mag": "uT"}),
                         "accel.csv", "unit"),
    "degps_declared_as_radps": (lambda f: _scale_columns(f / "gyro.csv", 180 / np.pi * 30), "gyro.csv", "unit"),
    "unknown_unit": (lambda f: _edit_meta(f, units={"accel": "furlong/s^2", "gyro": "rad/s", "mag": "uT"}),
                     "meta.json", "units.accel"),
    "bad_wrist": (lambda f: _edit_meta(f, wrist="ankle"), "meta.json", "wrist"),
    "implausible_arm": (lambda f: _edit_meta(f, arm={"upper_arm_m": 30.0, "forearm_m": 0.25}), "meta.json",
                        "arm.upper_arm_m"),
    "missing_joint": (lambda f: _rewrite_csv(f / "skeleton.csv",
                                             lambda l: [l[0].replace("spine_low_x", "hip_x")] + l[1:]),
                      "skeleton.csv", "spine_low_x"),
    "too_short": (lambda f: [_rewrite_csv(f / f"{n}.csv", lambda l: l[:60]) for n in ("accel", "gyro", "mag")],
                  "", "duration"),
}


@pytest.mark.parametrize("case", sorted(BREAKERS))
def test_each_bad_input_is_reported_with_file_field_and_fix(tmp_path, sim_trace, case):
    breaker, file_part, fld = BREAKERS[case]
    folder = _broken(tmp_path, sim_trace, case)
    breaker(folder)
    problems = [p for p in inspect_recording(folder).problems if p.severity == "error"]
    assert any(p.field == fld and file_part in p.where and p.fix for p in problems), \
        [str(p) for p in problems]
    with pytest.raises(DataError) as err:
        load_recording(folder)
    assert "Fix:" in str(err.value)


def test_missing_magnetometer_is_a_warning_not_an_error(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "nomag", sim_trace)
    (folder / "mag.csv").unlink()
    problems = inspect_recording(folder).problems
    assert [p.severity for p in problems if p.field == "mag.csv"] == ["warning"]
    assert load_recording(folder).mag is None


def test_arm_from_skeleton_when_meta_has_none(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "noarm", sim_trace)
    _edit_meta(folder, arm=None)
    back = load_recording(folder)
    assert back.meta["arm_source"] == "skeleton_median"
    assert back.arm.upper_arm == pytest.approx(sim_trace.arm.upper_arm, abs=1e-9)
    assert back.arm.forearm == pytest.approx(sim_trace.arm.forearm, abs=1e-9)


def test_dataset_knobs_and_missing_paths(tmp_path):
    with pytest.raises(ConfigError, match="path"):
        RecordedDataset()
    with pytest.raises(ConfigError, match="max_gap_s"):
        RecordedDataset(path="x", max_gap_s=0)
    with pytest.raises(DataError, match="does not exist"):
        RecordedDataset(path=str(tmp_path / "nope")).trace_ids()
    with pytest.raises(DataError, match="holds no recording"):
        RecordedDataset(path=str(tmp_path)).trace_ids()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=400), st.sampled_from(["accel.csv", "gyro.csv", "meta.json", "skeleton.csv"]))
def test_fuzzed_files_never_crash_the_loader(tmp_path_factory, sim_trace, blob, target):
    """Arbitrary bytes in any file: a DataError (or a clean load), never another exception."""
    folder = tmp_path_factory.mktemp("fuzz")
    write_recording(folder, _short(sim_trace))
    (folder / target).write_bytes(blob)
    try:
        load_recording(folder)
    except ArmtrakError as exc:
        assert "Fix:" in str(exc)


_SHORT = {}


def _short(trace):
    """A 2.5 s slice of the trace, so that fuzzing writes small files."""
    from dataclasses import replace

    from armtrak_bench.types import GroundTruth, SensorStream

    if "t" not in _SHORT:
        def cut(s):
            keep = s.t <= 2.5
            return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)
        tr = trace.truth
        keep = tr.t <= 2.5
        truth = GroundTruth(tr.t[keep], tr.elbow[keep], tr.wrist[keep], tr.quat_watch[keep], tr.yaw[keep])
        _SHORT["t"] = replace(trace, accel=cut(trace.accel), gyro=cut(trace.gyro), mag=cut(trace.mag), truth=truth)
    return _SHORT["t"]


def test_irregular_sampling_is_a_warning_and_missing_arm_without_skeleton_an_error(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "jitter", sim_trace)
    rng = np.random.default_rng(7)

    def jitter(lines):
        rows = [line.split(",") for line in lines[1:]]
        t = np.array([float(r[0]) for r in rows])
        t = t + rng.uniform(-0.4, 0.4, t.size) * np.median(np.diff(t))  # still increasing
        return [lines[0]] + [",".join([repr(float(ti))] + r[1:]) for ti, r in zip(t, rows)]

    _rewrite_csv(folder / "gyro.csv", jitter)
    problems = inspect_recording(folder).problems
    assert [p.severity for p in problems if p.field == "t" and "gyro.csv" in p.where] == ["warning"]
    load_recording(folder)  # a warning does not stop the loader

    folder = write_recording(tmp_path / "noarm_noskel", sim_trace)
    (folder / "skeleton.csv").unlink()
    _edit_meta(folder, arm=None, skeleton=None)
    errors = [p for p in inspect_recording(folder).problems if p.severity == "error"]
    assert [p.field for p in errors] == ["arm"]


def test_twist_truth_of_a_stream_shorter_than_its_smoothing_window():
    # Found by fuzzing: a 0.1-s accelerometer stream is shorter than the 0.5-s gravity filter;
    # np.convolve(mode='same') then returned the kernel's length and np.interp failed.
    from armtrak_bench.datasets.recorded import _triad_truth
    from armtrak_bench.types import SensorStream

    t = np.arange(6) * 0.02
    accel = SensorStream("accel", t, np.tile([0.0, 0.0, 9.81], (6, 1)), "m/s^2")
    elbow = np.tile([0.0, 0.0, -0.3], (5, 1))
    wrist = elbow + [0.25, 0.0, 0.0]
    quat = _triad_truth(elbow, wrist, accel, t[:5])
    assert quat.shape == (5, 4) and np.all(np.isfinite(quat))
