"""Plausibility checks that compare the files of a recording with each other (docs/bad_input.md).

Each check is run on a good folder (no false alarm) and on a folder broken the way a careless
conversion breaks it; the loader must refuse (or warn) and the validator must list the problem.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from test_recorded import _edit_meta, _rewrite_csv
from test_validate import _trace as _still_trace

from armtrak_bench.datasets.recorded import (RecordedDataset, RecordingWarning, inspect_recording,
                                             load_recording, write_recording)
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import DataError
from armtrak_bench.arm.frames import G, rot_x, rot_z
from armtrak_bench.commands.validate import main
from armtrak_bench.datasets.validate import validate_folder


@pytest.fixture(scope="module")
def sim_trace():
    ds = SimulatedDataset(name="plaus_test", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    return ds.load(ds.trace_ids()[0])


def _problems(folder, severity=None):
    return [p for p in inspect_recording(folder).problems if severity is None or p.severity == severity]


def _fields(folder, severity="error"):
    return [p.field for p in _problems(folder, severity)]


def _validator_lists(folder, needle, capsys):
    """The validator prints the problem (text 'needle') for this folder."""
    main([str(folder)])
    out = capsys.readouterr().out
    assert needle in out, out
    return out


def _edit_skeleton(folder, fn):
    """Rewrite skeleton.csv as fn(header, rows) -> (header, rows); rows are floats (F, C)."""
    path = folder / "skeleton.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    header, rows = fn(header, rows)
    path.write_text("\n".join([",".join(header)] + [",".join(repr(float(x)) for x in r) for r in rows]) + "\n")


def _cols(header, joint):
    return [header.index(f"{joint}_{a}") for a in "xyz"]


def _drop_watch_quat(header, rows):
    keep = [k for k, h in enumerate(header) if not h.startswith("watch_q")]
    return [header[k] for k in keep], rows[:, keep]


# --- good folders: no false alarm --------------------------------------------------------------------

def test_good_folders_raise_no_plausibility_problem(tmp_path, sim_trace):
    for name, trace in (("sim", sim_trace), ("still", _still_trace())):
        folder = write_recording(tmp_path / name, trace)
        assert [str(p) for p in _problems(folder)] == []
        with warnings.catch_warnings():
            warnings.simplefilter("error", RecordingWarning)
            load_recording(folder)


@pytest.mark.shared_data
def test_real_recordings_raise_no_plausibility_problem(shared_data, tmp_path):
    """UTD-MHAD trials as the project converts them (both arms, Kinect, right wrist) and a
    motion-capture clip written as a recording: only the missing-magnetometer warning."""
    from armtrak_bench.datasets.mocap import MocapDataset
    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

    utd = UtdMhadDataset(root=str(shared_data / "utd_mhad"))
    # cross arms (both arms alike), bowling (swing behind the body, 45 deg lean peaks), tennis
    # serve (fast), knock on door (one arm)
    for tid in ("a06_s2_t1", "a12_s2_t1", "a17_s1_t4", "a19_s2_t4"):
        # (the validator's clock-sync report, field 'sync', is another check: test_sync.py)
        problems = [p for p in validate_folder(utd.recording_folder(tid)) if p.field != "sync"]
        assert [p.field for p in problems] == ["mag.csv"], [str(p) for p in problems]
    mocap = MocapDataset(root=str(shared_data / "mocap"))
    folder = write_recording(tmp_path / "mocap", mocap.load("cmu_cc_06_08"))  # dribbling, hand behind
    assert [str(p) for p in validate_folder(folder) if p.field != "sync"] == []


# --- 1. skeleton unit and bone lengths -------------------------------------------------------------

def _scale_joints(factor, joints=None, about=None):
    def fn(header, rows):
        rows = rows.copy()
        names = joints or sorted({h[:-2] for h in header if h.endswith("_x")})
        for j in names:
            c = _cols(header, j)
            base = rows[:, _cols(header, about)] if about else 0.0
            rows[:, c] = base + (rows[:, c] - base) * factor
        return header, rows
    return fn


@pytest.mark.parametrize("factor, unit", [(1000.0, "mm"), (100.0, "cm")])
def test_skeleton_unit_declared_wrongly_is_named(tmp_path, sim_trace, capsys, factor, unit):
    folder = write_recording(tmp_path / unit, sim_trace)
    _edit_skeleton(folder, _scale_joints(factor))
    errors = [p for p in _problems(folder, "error") if p.field == "skeleton.unit"]
    assert len(errors) == 1 and f'"unit": "{unit}"' in errors[0].fix, [str(p) for p in _problems(folder)]
    assert "meta.json" in errors[0].where
    with pytest.raises(DataError, match="skeleton.unit"):
        load_recording(folder)
    _validator_lists(folder, "field 'skeleton.unit'", capsys)
    # without arm lengths in meta.json the skeleton's are used: still caught, not 300 m arms
    _edit_meta(folder, arm=None)
    assert "skeleton.unit" in _fields(folder)


def test_bones_far_from_the_declared_arm(tmp_path, sim_trace, capsys):
    folder = write_recording(tmp_path / "warn", sim_trace)
    _edit_meta(folder, arm={"upper_arm_m": sim_trace.arm.upper_arm / 1.5, "forearm_m": sim_trace.arm.forearm})
    warned = [p for p in _problems(folder, "warning") if p.field == "arm.upper_arm_m"]
    assert len(warned) == 1 and "1.50" in warned[0].problem and warned[0].fix
    with pytest.warns(RecordingWarning, match="arm.upper_arm_m"):
        load_recording(folder)
    folder = write_recording(tmp_path / "error", sim_trace)
    _edit_skeleton(folder, _scale_joints(2.5, ["left_elbow", "left_wrist"], about="left_shoulder"))
    assert "arm.upper_arm_m" in _fields(folder)
    with pytest.raises(DataError, match="factor 2.50"):
        load_recording(folder)
    _validator_lists(folder, "field 'arm.upper_arm_m'", capsys)


# --- 2. torso lean vs the declared up axis ---------------------------------------------------------

def test_wrong_up_axis_is_an_error_naming_the_right_one(tmp_path, sim_trace, capsys):
    folder = write_recording(tmp_path / "up", sim_trace)
    meta = json.loads((folder / "meta.json").read_text())
    meta["skeleton"]["up_axis"] = "y"  # the file is z-up
    (folder / "meta.json").write_text(json.dumps(meta))
    errors = [p for p in _problems(folder, "error") if p.field == "skeleton.up_axis"]
    assert len(errors) == 1 and '"up_axis": "z"' in errors[0].fix and "90 deg" in errors[0].problem, \
        [str(p) for p in _problems(folder)]
    with pytest.raises(DataError, match="up_axis"):
        load_recording(folder)
    _validator_lists(folder, "field 'skeleton.up_axis'", capsys)


def test_tilted_camera_is_a_warning(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "tilt", sim_trace)
    r = rot_x(np.radians(25.0))

    def tilt(header, rows):
        rows = rows.copy()
        for j in sorted({h[:-2] for h in header if h.endswith("_x")}):
            rows[:, _cols(header, j)] = rows[:, _cols(header, j)] @ r.T
        return _drop_watch_quat(header, rows)

    _edit_skeleton(folder, tilt)
    assert _fields(folder) == []
    warned = [p for p in _problems(folder, "warning") if p.field == "skeleton.up_axis"]
    assert len(warned) == 1 and "25 deg" in warned[0].problem
    with pytest.warns(RecordingWarning, match="leans a median 25 deg"):
        load_recording(folder)


# --- 3. streams that do not overlap in time --------------------------------------------------------

def test_streams_that_do_not_overlap_are_refused(tmp_path, sim_trace, capsys):
    folder = write_recording(tmp_path / "late_gyro", sim_trace)
    _edit_meta(folder, time_offsets_s={"gyro": 100.0})
    errors = [p for p in _problems(folder, "error") if p.field == "time_offsets_s"]
    assert len(errors) == 1, [str(p) for p in _problems(folder)]
    assert "accel.csv spans 0.00 s to 5.00 s and gyro.csv 100.00 s to 105.00 s" in errors[0].problem
    assert "do not overlap" in errors[0].problem
    assert "time_offsets_s" in errors[0].fix and "time_unit" in errors[0].fix
    with pytest.raises(DataError, match="gyro.csv"):  # before: loaded with 0 gyro samples after the crop
        load_recording(folder)
    _validator_lists(folder, "do not overlap", capsys)
    # a partial overlap shorter than min_duration_s is refused; one that leaves more is fine
    _edit_meta(folder, time_offsets_s={"skeleton": 4.0})
    errors = [p for p in _problems(folder, "error") if p.field == "time_offsets_s"]
    assert len(errors) == 1 and "skeleton.csv" in errors[0].problem and "overlap by only 1.00 s" in errors[0].problem
    _edit_meta(folder, time_offsets_s={"gyro": 1.0})
    assert "time_offsets_s" not in _fields(folder)


# --- 4. samples beyond or at the sensor's range ----------------------------------------------------

def _set_accel_rows(folder, rows, value):
    def fn(lines):
        for k in rows:
            t = lines[k].split(",")[0]
            lines[k] = f"{t},{value!r},0.0,9.81"
        return lines
    _rewrite_csv(folder / "accel.csv", fn)


@pytest.mark.parametrize("value", [1e30, 1e300, 20 * G])
def test_sample_beyond_the_range_names_the_line(tmp_path, sim_trace, capsys, value):
    folder = write_recording(tmp_path / "beyond", sim_trace)
    _set_accel_rows(folder, [41], value)  # line 42 of the file
    errors = [p for p in _problems(folder, "error") if "beyond the sensor's range" in p.problem]
    assert len(errors) == 1 and errors[0].where.endswith("accel.csv:42") and errors[0].field == "x"
    assert "+-16 g (assumed" in errors[0].problem and '"ranges"' in errors[0].fix
    with pytest.raises(DataError, match="accel.csv:42"):
        load_recording(folder)
    _validator_lists(folder, "accel.csv:42", capsys)
    if value == 20 * G:  # a +-32 g sensor, declared: fine
        _edit_meta(folder, ranges={"accel": 32, "gyro": 2000})
        assert _fields(folder) == []


def test_clipped_samples_are_counted_and_warned_about(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "clip", sim_trace)
    _edit_meta(folder, ranges={"accel": 4})
    _set_accel_rows(folder, range(100, 110), 4 * G)  # held at the limit: saturated
    assert _fields(folder) == []
    warned = [p for p in _problems(folder, "warning") if p.field == "ranges.accel"]
    assert len(warned) == 1 and warned[0].problem.startswith("10 samples") and "declared" in warned[0].problem
    with pytest.warns(RecordingWarning, match="clipped"):
        load_recording(folder)


def test_bad_ranges_declaration(tmp_path, sim_trace):
    folder = write_recording(tmp_path / "ranges", sim_trace)
    _edit_meta(folder, ranges={"accel": -1, "baro": 3})
    assert {"ranges.accel", "ranges.baro"} <= set(_fields(folder))


# --- 5. subfolders without meta.json ---------------------------------------------------------------

def test_subfolders_without_meta_are_named(tmp_path, sim_trace, capsys):
    write_recording(tmp_path / "root" / "rec1", _still_trace())
    (tmp_path / "root" / "notes").mkdir()
    (tmp_path / "root" / ".hidden").mkdir()
    ds = RecordedDataset(path=str(tmp_path / "root"))
    with pytest.warns(RecordingWarning, match=r"1 subfolder\(s\) without meta.json are skipped: notes"):
        assert ds.trace_ids() == ["rec1"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordingWarning)
        ds.load("rec1")  # named once, not at every listing
    assert main([str(tmp_path / "root")]) == 0
    out = capsys.readouterr().out
    assert "skipped:" in out and "notes: field 'meta.json'" in out and ".hidden" not in out
    # The other warning is the sync report: a still arm shares no motion with its skeleton.
    assert "1 recording(s): 0 errors, 2 warnings" in out and "field 'sync'" in out


# --- 6. careless conversions: swapped shoulders, wrong wrist, mirrored skeleton ----------------------

def test_swapped_shoulder_roles(tmp_path, sim_trace, capsys):
    folder = write_recording(tmp_path / "swap", sim_trace)
    meta = json.loads((folder / "meta.json").read_text())
    j = meta["skeleton"]["joints"]
    j["left_shoulder"], j["right_shoulder"] = j["right_shoulder"], j["left_shoulder"]
    (folder / "meta.json").write_text(json.dumps(meta))
    errors = [p for p in _problems(folder, "error") if p.field == "skeleton.joints"]
    assert len(errors) == 1 and "swap" in errors[0].fix
    assert _fields(folder) == ["skeleton.joints"]  # not also reported as bones or mirroring
    with pytest.raises(DataError, match="shoulder roles are swapped"):
        load_recording(folder)
    _validator_lists(folder, "field 'skeleton.joints'", capsys)


def _two_armed(folder, trace, moving):
    """Add the other arm to skeleton.csv: the simulated (moving) arm on side `moving`, and a still,
    hanging arm on the other side; the IMU is the moving arm's."""
    tr = trace.truth
    r_yaw = rot_z(tr.yaw)
    still_e = np.tile([0.0, 0.0, -trace.arm.upper_arm], (tr.t.size, 1))
    still_w = still_e + [0.0, 0.0, -trace.arm.forearm]
    mirror = np.array([1.0, -1.0, 1.0])
    right_sh = np.array([0.0, -0.36, 0.0])  # write_recording's right shoulder in TCS
    if moving == "left":
        arms = {"left": (tr.elbow, tr.wrist), "right": (still_e + right_sh, still_w + right_sh)}
    else:  # the motion mirrored onto the right arm (same forearm speeds), the left arm still
        arms = {"left": (still_e, still_w), "right": (tr.elbow * mirror + right_sh, tr.wrist * mirror + right_sh)}

    def fn(header, rows):
        header, rows = list(header), rows.copy()
        for side, (e, w) in arms.items():
            for role, p in ((f"{side}_elbow", e), (f"{side}_wrist", w)):
                world = np.einsum("mij,mj->mi", r_yaw, p)
                if f"{role}_x" not in header:
                    header += [f"{role}_{a}" for a in "xyz"]
                    rows = np.hstack([rows, world])
                else:
                    rows[:, _cols(header, role)] = world
        return _drop_watch_quat(header, rows)

    _edit_skeleton(folder, fn)
    meta = json.loads((folder / "meta.json").read_text())
    meta["skeleton"]["joints"].update(right_elbow="right_elbow", right_wrist="right_wrist")
    (folder / "meta.json").write_text(json.dumps(meta))


def test_watch_declared_on_the_wrong_wrist(tmp_path, sim_trace, capsys):
    good = write_recording(tmp_path / "good", sim_trace)
    _two_armed(good, sim_trace, moving="left")
    assert [str(p) for p in _problems(good)] == []
    load_recording(good)
    bad = write_recording(tmp_path / "bad", sim_trace)
    _two_armed(bad, sim_trace, moving="right")  # meta.json still says "wrist": "left"
    errors = [p for p in _problems(bad, "error") if p.field == "wrist"]
    assert len(errors) == 1 and "follows the right forearm" in errors[0].problem, \
        [str(p) for p in _problems(bad)]
    assert '"wrist": "right"' in errors[0].fix
    with pytest.raises(DataError, match="gyroscope follows the right forearm"):
        load_recording(bad)
    _validator_lists(bad, "field 'wrist'", capsys)


def test_mirrored_skeleton(tmp_path, sim_trace, capsys):
    folder = write_recording(tmp_path / "mirror", sim_trace)

    def reflect(header, rows):  # a careless camera conversion: y negated, names kept
        rows = rows.copy()
        rows[:, [k for k, h in enumerate(header) if h.endswith("_y")]] *= -1.0
        return _drop_watch_quat(header, rows)

    _edit_skeleton(folder, reflect)
    errors = [p for p in _problems(folder, "error") if p.field == "skeleton.frame"]
    assert len(errors) == 1 and "mirrored" in errors[0].problem, [str(p) for p in _problems(folder)]
    with pytest.raises(DataError, match="skeleton is mirrored"):
        load_recording(folder)
    _validator_lists(folder, "field 'skeleton.frame'", capsys)


def test_range_of_motion_fraction_tells_a_left_arm_from_its_mirror_image(rng):
    """Poses drawn inside the range of motion pass (with their joint angles recovered from the
    positions alone); the same poses mirrored front to back mostly do not."""
    from armtrak_bench.arm.model import ArmLengths, forward_kinematics, sample_in_range
    from armtrak_bench.datasets.skeleton import in_range_of_motion_fraction

    pose = forward_kinematics(sample_in_range(rng, 2000), ArmLengths(0.3, 0.25))
    assert in_range_of_motion_fraction(pose.elbow, pose.wrist, margin_deg=1e-6) > 0.999
    flip = np.array([-1.0, 1.0, 1.0])
    assert in_range_of_motion_fraction(pose.elbow * flip, pose.wrist * flip) < 0.6
    # a hanging arm with the forearm pointing backward (elbow bent the wrong way) is refused
    elbow, wrist = np.array([[0.0, 0.0, -0.3]]), np.array([[-0.25, 0.0, -0.3]])
    assert in_range_of_motion_fraction(elbow, wrist) == 0.0
    assert in_range_of_motion_fraction(elbow, wrist * [-1.0, 1.0, 1.0]) == 1.0
