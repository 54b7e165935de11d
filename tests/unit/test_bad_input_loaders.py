"""Careless input to the loaders (issue 15, loader side): never a traceback, never a stale result.

Each case either loads (and then loads the same data as the clean file) or raises DataError naming
the file (file:line where there is a line), the field and a fix. The catalogue is
docs/bad_input.md ("Recording folders", "Traces, estimators, other loaders", "Fuzzing").
"""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import replace

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armtrak_bench.datasets import content_hash
from armtrak_bench.datasets.bvh import read_bvh, world_poses, write_bvh
from armtrak_bench.datasets.mocap import MocapDataset, read_manifest
from armtrak_bench.datasets.recorded import RecordedDataset, inspect_recording, load_recording, write_recording
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.datasets.utd_mhad import UtdMhadDataset, convert
from armtrak_bench.errors import DataError
from armtrak_bench.types import GroundTruth, SensorStream

AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
_FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def expect(err: DataError, where: str, field: str) -> None:
    """A DataError naming ``where`` (a file name, or file:line), the field, and some fix."""
    assert type(err) is DataError, repr(err)
    msg = str(err)
    assert where in err.where and where in msg, msg
    assert err.field == field and f"field '{field}'" in msg, msg
    assert err.fix and f"Fix: {err.fix}" in msg, msg


def data_error(fn, *args, **kwargs) -> DataError:
    with pytest.raises(DataError) as info:
        fn(*args, **kwargs)
    return info.value


# --- a short recording with every stream file ----------------------------------------------------

@pytest.fixture(scope="module")
def base_recording(tmp_path_factory):
    """2.5 s at 50 Hz with accel, gyro, mag, skeleton, and the two fused Android streams (every
    4th sample of the simulator's 200 Hz: small files, so that hundreds of cases load in seconds)."""
    ds = SimulatedDataset(name="bad_input_loaders", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    trace = ds.load(ds.trace_ids()[0])

    def cut(s):
        keep = np.flatnonzero(s.t <= 2.5)[::4]
        return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)

    tr = trace.truth
    keep = np.flatnonzero(tr.t <= 2.5)[::4]
    accel = cut(trace.accel)
    rng = np.random.default_rng(3)
    q = rng.normal(size=(accel.t.size, 4))
    fused = {"linear_accel": SensorStream("linear_accel", accel.t, accel.data - [0.0, 0.0, 9.8], "m/s^2"),
             "rotation_vector": SensorStream("rotation_vector", accel.t,
                                             q / np.linalg.norm(q, axis=1, keepdims=True), "quat_xyzw")}
    short = replace(trace, accel=accel, gyro=cut(trace.gyro), mag=cut(trace.mag), fused=fused,
                    truth=GroundTruth(tr.t[keep], tr.elbow[keep], tr.wrist[keep], tr.quat_watch[keep],
                                      tr.yaw[keep]))
    return write_recording(tmp_path_factory.mktemp("base") / "rec", short)


@pytest.fixture
def rec(tmp_path, base_recording):
    """A fresh copy of the base recording, to break."""
    return shutil.copytree(base_recording, tmp_path / "rec")


@pytest.fixture(scope="module")
def clean_trace(base_recording):
    return load_recording(base_recording)


def _set_meta(folder, key, value):
    """Set a (dotted) key of meta.json to ``value``; parents are created as objects."""
    meta = json.loads((folder / "meta.json").read_text())
    *parents, last = key.split(".")
    node = meta
    for p in parents:
        node = node.setdefault(p, {})
    node[last] = value
    (folder / "meta.json").write_text(json.dumps(meta))


# --- 1. content-addressed dataset versions -------------------------------------------------------

def _edit_byte_in_place(path, offset=-3):
    """Change one byte, keep the size, and put the atime and mtime back as they were."""
    st = path.stat()
    data = bytearray(path.read_bytes())
    data[offset] = ord("7") if data[offset] != ord("7") else ord("3")
    path.write_bytes(bytes(data))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = path.stat()
    assert (after.st_size, after.st_mtime_ns) == (st.st_size, st.st_mtime_ns)


def _mocap_root(folder):
    folder.mkdir(parents=True)
    skeleton = [("hips", -1, (0.0, 90.0, 0.0), ("Xposition", "Yposition", "Zposition")),
                ("arm", 0, (15.0, 5.0, 0.0), ("Zrotation", "Xrotation", "Yrotation")), ("arm_end", 1, (25.0, 0, 0), ())]
    write_bvh(folder / "clip.bvh", skeleton, np.full((5, 6), 1.5), 0.01)
    (folder / "manifest.csv").write_text("file,fps,units\nclip.bvh,100,cm\n")
    return folder, folder / "clip.bvh"


def _utd_root(folder):
    (folder / "Inertial").mkdir(parents=True)
    (folder / "Skeleton").mkdir()
    rng = np.random.default_rng(0)
    scipy.io.savemat(folder / "Inertial" / "a1_s1_t1_inertial.mat", {"d_iner": rng.normal(size=(120, 6))})
    scipy.io.savemat(folder / "Skeleton" / "a1_s1_t1_skeleton.mat", {"d_skel": rng.normal(size=(20, 3, 40))})
    return folder, folder / "Inertial" / "a1_s1_t1_inertial.mat"


def _recorded_root(folder, base):
    shutil.copytree(base, folder / "rec")
    return folder, folder / "rec" / "gyro.csv"


def _dataset(kind, root):
    return {"recorded": lambda: RecordedDataset(path=str(root)), "mocap": lambda: MocapDataset(root=str(root)),
            "utd_mhad": lambda: UtdMhadDataset(root=str(root))}[kind]()


def _make_root(kind, folder, base):
    return {"recorded": lambda: _recorded_root(folder, base), "mocap": lambda: _mocap_root(folder),
            "utd_mhad": lambda: _utd_root(folder)}[kind]()


@pytest.fixture
def no_racy_window(monkeypatch):
    """Cache digests of files written a moment ago (the tests write them just before hashing)."""
    monkeypatch.setattr(content_hash, "RACY_WINDOW_S", 0.0)


KINDS = ("recorded", "mocap", "utd_mhad")


@pytest.mark.parametrize("kind", KINDS)
def test_version_changes_when_a_byte_is_edited_in_place(tmp_path, base_recording, no_racy_window, kind):
    """Same size, mtime restored: the version (and the result keys) still change. The digest was
    cached before the edit, so this also checks that the cache does not lie (ctime differs)."""
    root, victim = _make_root(kind, tmp_path / "data", base_recording)
    before = _dataset(kind, root).version
    cache = json.loads((content_hash.cache_dir() / content_hash.CACHE_NAME).read_text())
    assert os.path.abspath(victim) in cache["entries"]  # it was cached
    _edit_byte_in_place(victim)
    assert _dataset(kind, root).version != before


@pytest.mark.parametrize("kind", KINDS)
def test_same_names_and_sizes_in_another_folder_is_another_version(tmp_path, base_recording, kind):
    """Another folder whose files have the same names and sizes but other bytes: another version.
    A byte-identical copy keeps the version (content-addressed: its results are still valid)."""
    root, victim = _make_root(kind, tmp_path / "a", base_recording)
    copy = shutil.copytree(root, tmp_path / "b")
    assert _dataset(kind, copy).version == _dataset(kind, root).version
    _edit_byte_in_place(copy / victim.relative_to(root))
    assert _dataset(kind, copy).version != _dataset(kind, root).version


def test_utd_mhad_conversion_is_redone_after_an_edit_in_place(tmp_path, no_racy_window):
    """The converted recording in the trace cache is keyed by the bytes too, not size and mtime."""
    root, victim = _utd_root(tmp_path / "utd")
    ds = UtdMhadDataset(root=str(root))
    first = ds.recording_folder("a01_s1_t1")
    _edit_byte_in_place(victim)
    second = UtdMhadDataset(root=str(root)).recording_folder("a01_s1_t1")
    assert second != first and (second / "meta.json").is_file()


def test_digest_cache_hashes_unchanged_files_once(tmp_path, monkeypatch, no_racy_window):
    calls = []
    real = content_hash.file_digest
    monkeypatch.setattr(content_hash, "file_digest", lambda p: calls.append(p) or real(p))
    files = []
    for k in range(3):
        files.append(tmp_path / f"f{k}.csv")
        files[-1].write_text(f"t,x\n{k},1\n")
    first = content_hash.content_digest(tmp_path, files)
    assert len(calls) == 3
    assert content_hash.content_digest(tmp_path, files) == first and len(calls) == 3  # served by the cache
    files[1].write_text("t,x\n1,2\n")  # same size, new bytes
    assert content_hash.content_digest(tmp_path, files) != first and len(calls) == 4


def test_files_modified_within_the_racy_window_are_not_cached(tmp_path, monkeypatch):
    """A file hashed in the same timestamp tick as its last write is hashed again next time."""
    monkeypatch.setattr(content_hash, "RACY_WINDOW_S", 3600.0)
    calls = []
    real = content_hash.file_digest
    monkeypatch.setattr(content_hash, "file_digest", lambda p: calls.append(p) or real(p))
    (tmp_path / "f.csv").write_text("t,x\n0,1\n")
    content_hash.content_digest(tmp_path, [tmp_path / "f.csv"])
    content_hash.content_digest(tmp_path, [tmp_path / "f.csv"])
    assert len(calls) == 2


@pytest.mark.parametrize("garbage", [b"", b"{not json", b"[1, 2]", b'{"format": 1, "entries": {"x": [1]}}',
                                     b"[" * 100000])
def test_a_damaged_digest_cache_is_ignored_and_rewritten(tmp_path, no_racy_window, garbage):
    path = content_hash.cache_dir() / content_hash.CACHE_NAME
    path.write_bytes(garbage)
    (tmp_path / "f.csv").write_text("t,x\n0,1\n")
    digest = content_hash.content_digest(tmp_path, [tmp_path / "f.csv"])
    path.unlink()
    assert content_hash.content_digest(tmp_path, [tmp_path / "f.csv"]) == digest
    assert json.loads(path.read_text())["format"] == content_hash.CACHE_FORMAT


def test_a_missing_file_enters_the_digest(tmp_path):
    (tmp_path / "a.csv").write_text("t\n0\n")
    with_b = content_hash.content_digest(tmp_path, [tmp_path / "a.csv", tmp_path / "b.csv"])
    assert with_b != content_hash.content_digest(tmp_path, [tmp_path / "a.csv"])
    (tmp_path / "b.csv").write_text("")
    assert content_hash.content_digest(tmp_path, [tmp_path / "a.csv", tmp_path / "b.csv"]) != with_b


# --- 2. meta.json: every key x every JSON type ----------------------------------------------------

JSON_TYPES = {"null": None, "bool": True, "int": 0, "float": 0.25, "string": "x", "list": [1, 2],
              "object": {"a": 1}}

# Every key meta.json may carry (docs/recording_format.md and the parser), and the JSON types with
# which the recording still loads (the sample value of that type above is then valid). Any other
# type must be a DataError naming meta.json, the key (or its parent) and a fix.
META_FIELDS = {
    "format": set(),
    "format_version": set(),
    "trace_id": {"string"},
    "wrist": set(),
    "time_unit": set(),
    "units": set(),
    "units.accel": set(), "units.gyro": set(), "units.mag": set(),
    "units.linear_accel": set(), "units.rotation_vector": {"null"},  # rotation_vector defaults to quat_xyzw
    "align": set(),
    "time_offsets_s": set(),
    "time_offsets_s.accel": {"int", "float"}, "time_offsets_s.gyro": {"int", "float"},
    "time_offsets_s.mag": {"int", "float"}, "time_offsets_s.skeleton": {"int", "float"},
    "time_offsets_s.linear_accel": {"int", "float"}, "time_offsets_s.rotation_vector": {"int", "float"},
    "sensor_to_watch": {"null"},
    "user": {"null", "string"}, "session": {"null", "string"}, "gesture": {"null", "string"},
    "repetition": {"null", "int"},
    "meta": {"object"},
    "meta.watch": set(JSON_TYPES),  # free-form extras: any finite JSON value
}
# Checked together with the data they describe (recorded._inspect_arm/_inspect_skeleton): these
# must load or raise a DataError naming the key, whichever the checks decide.
META_FIELDS_WITH_DATA = ("arm", "arm.upper_arm_m", "arm.forearm_m", "skeleton", "skeleton.frame",
                         "skeleton.up_axis", "skeleton.unit", "skeleton.joints", "skeleton.joints.left_elbow",
                         "skeleton.device")


def _names_key(err: DataError, key: str) -> bool:
    """The error's field is the key, one of its parents, or a key inside it."""
    return err.field == key or key.startswith(err.field + ".") or err.field.startswith(key + ".")


def _load_with(rec, key, value):
    _set_meta(rec, key, value)
    try:
        return load_recording(rec), None
    except DataError as exc:
        return None, exc


@pytest.mark.parametrize("json_type", sorted(JSON_TYPES))
@pytest.mark.parametrize("key", sorted(META_FIELDS))
def test_meta_json_wrong_types(rec, clean_trace, key, json_type):
    value = JSON_TYPES[json_type]
    trace, err = _load_with(rec, key, value)
    if json_type in META_FIELDS[key]:
        assert err is None, f"{key}={value!r} should load: {err}"
        if key.startswith("time_offsets_s."):  # a real offset: the streams shift, truth crops them
            assert trace.accel.t.size > 100 and np.all(np.isfinite(trace.truth.elbow))
        else:
            assert np.array_equal(trace.accel.data, clean_trace.accel.data)
        if key in ("user", "session", "gesture", "repetition") and value is not None:
            assert trace.meta[key] == value
        if key == "trace_id":
            assert trace.trace_id == value
    else:
        assert err is not None, f"{key}={value!r} loaded"
        assert err.where.endswith("meta.json"), err
        assert _names_key(err, key), err
        assert err.fix and "Fix:" in str(err)


@pytest.mark.parametrize("json_type", sorted(JSON_TYPES))
@pytest.mark.parametrize("key", META_FIELDS_WITH_DATA)
def test_meta_json_wrong_types_of_keys_checked_with_the_data(rec, key, json_type):
    trace, err = _load_with(rec, key, JSON_TYPES[json_type])
    if err is None:
        assert np.all(np.isfinite(trace.accel.data)) and np.all(np.isfinite(trace.truth.elbow))
    else:
        assert "meta.json" in err.where or "skeleton.csv" in err.where, err
        assert _names_key(err, key) or err.field.endswith("_x"), err  # a joint renamed: its column is missing
        assert err.fix


NUMERIC_META_FIELDS = ("format_version", "repetition", "time_offsets_s.gyro", "time_offsets_s.skeleton",
                       "arm.upper_arm_m", "arm.forearm_m", "sensor_to_watch", "meta.gain")


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
@pytest.mark.parametrize("key", NUMERIC_META_FIELDS)
def test_meta_json_nan_and_infinity_name_meta_json_and_the_key(rec, key, literal):
    """Python's json reads NaN and Infinity (not JSON): every numeric key refuses them, naming
    meta.json and the key (a NaN time offset used to be blamed on "gyro.csv: field 't'")."""
    value = [[literal, 0, 0], [0, 1, 0], [0, 0, 1]] if key == "sensor_to_watch" else literal
    _set_meta(rec, key, "@@")
    text = (rec / "meta.json").read_text().replace('"@@"', json.dumps(value).replace(f'"{literal}"', literal))
    (rec / "meta.json").write_text(text)
    err = data_error(load_recording, rec)
    assert err.where.endswith("meta.json") and _names_key(err, key), err
    assert err.fix


def test_nan_time_offset_is_blamed_on_meta_json(rec):
    text = (rec / "meta.json").read_text().replace('"time_offsets_s": {}', '"time_offsets_s": {"gyro": NaN}')
    (rec / "meta.json").write_text(text)
    expect(data_error(load_recording, rec), "meta.json", "time_offsets_s.gyro")


@pytest.mark.parametrize("depth", [40, 100000])
def test_deeply_nested_meta_json_is_a_data_error(rec, depth):
    """100000 nested lists overflow the JSON parser's recursion; 40 parse but are refused."""
    text = (rec / "meta.json").read_text()
    (rec / "meta.json").write_text(text[:-1] + ', "notes": ' + "[" * depth + "]" * depth + "}")
    err = data_error(load_recording, rec)
    expect(err, "meta.json", "file" if depth > 1000 else "notes")
    assert "deep" in err.problem


def test_meta_json_that_is_not_an_object_or_has_a_key_twice(rec):
    (rec / "meta.json").write_text("[" * 5000 + "]" * 5000)
    expect(data_error(load_recording, rec), "meta.json", "file")
    (rec / "meta.json").write_text('{"wrist": "left", "wrist": "right"}')
    expect(data_error(load_recording, rec), "meta.json", "wrist")
    (rec / "meta.json").write_text('"just a string"')
    assert "a string, not a JSON object" in data_error(load_recording, rec).problem


def test_misspelt_time_offset_key_is_an_error(rec):
    _set_meta(rec, "time_offsets_s", {"skelton": -0.1})
    expect(data_error(load_recording, rec), "meta.json", "time_offsets_s.skelton")


def test_meta_json_with_a_bom_loads(rec, clean_trace):
    (rec / "meta.json").write_bytes(b"\xef\xbb\xbf" + (rec / "meta.json").read_bytes())
    assert np.array_equal(load_recording(rec).accel.data, clean_trace.accel.data)


# --- 3, 5, 7. stream files: every file x every malformation --------------------------------------

STREAM_FILES = ("accel", "gyro", "mag", "linear_accel", "rotation_vector", "skeleton")


def _text_edit(fn):
    def apply(path):
        path.write_bytes(fn(path.read_text()).encode("utf-8"))
    return apply


def _line_edit(k, fn):
    """Apply ``fn`` to line ``k`` (1-based) of the file."""
    def edit(text):
        lines = text.split("\n")
        lines[k - 1] = fn(lines[k - 1])
        return "\n".join(lines)
    return _text_edit(edit)


def _blank_second_field(line):
    cells = line.split(",")
    cells[1] = ""
    return ",".join(cells)


def _replace_with(kind):
    def apply(path):
        path.unlink()
        if kind == "dir":
            path.mkdir()
        elif kind == "loop":
            os.symlink(path.name, path)  # a link to itself
        elif kind == "broken_link":
            os.symlink("gone.csv", path)
        elif kind == "fifo":
            os.mkfifo(path)
    return apply


# (malformation, how to apply it, None if the file still loads as the clean one, else
# (line named or None, field: 'header' for the header's first column, 'second' for its second,
# or a literal), a word of the problem)
MALFORMATIONS = {
    "bom": (_text_edit(lambda t: "\ufeff" + t), None),
    "crlf_line_ends": (_text_edit(lambda t: t.replace("\n", "\r\n")), None),
    "trailing_blank_lines": (_text_edit(lambda t: t + "\n\n  \n,,,\n"), None),
    "blank_lines_inside": (_line_edit(4, lambda line: "\n\n" + line), None),
    "extra_column": (_text_edit(lambda t: "\n".join(line + (",temp_c" if k == 0 else ",21.5") if line else line
                                                    for k, line in enumerate(t.split("\n")))), None),
    "trailing_comma": (_text_edit(lambda t: "\n".join(line + "," if line else line for line in t.split("\n"))),
                       None),
    "quoted_numbers": (_text_edit(lambda t: "\n".join(",".join(f'"{c}"' for c in line.split(",")) if line else line
                                                      for line in t.split("\n"))), None),
    "comma_decimal_separator": (_line_edit(6, lambda line: line.replace(".", ",")), (6, "row", "fields")),
    "semicolons_and_decimal_commas": (_text_edit(lambda t: t.replace(",", ";").replace(".", ",")),
                                      (1, "header", "not separated by commas")),
    "empty_field": (_line_edit(6, _blank_second_field), (6, "second", "is empty")),
    "text_in_a_field": (_line_edit(7, lambda line: line.replace(",", ",abc,", 1).replace(",abc,", ",abc", 1)
                                   .split(",", 2)[0] + ",abc," + line.split(",", 2)[2]), (7, "second", "not a number")),
    "underscore_in_a_number": (_line_edit(6, lambda line: line.split(",", 1)[0] + ",1_000," + line.split(",", 2)[2]),
                               (6, "second", "not a number")),
    "not_utf8": (lambda p: p.write_bytes(p.read_bytes().replace(b"t,", b"t\xe9,", 1)), (None, "file", "UTF-8")),
    "nul_byte": (lambda p: p.write_bytes(p.read_bytes()[:200] + b"\x00" + p.read_bytes()[200:]), (None, None, "")),
    "directory_of_that_name": (_replace_with("dir"), (None, "file", "is a directory")),
    "symlink_loop": (_replace_with("loop"), (None, "file", "symbolic link loop")),
    "broken_symlink": (_replace_with("broken_link"), (None, "file", "does not exist")),
    "fifo_of_that_name": (_replace_with("fifo"), (None, "file", "not a regular file")),
    "unreadable_file": (lambda p: p.chmod(0), (None, "file", "permission denied")),
}


def _same_trace(a, b):
    for name in ("accel", "gyro", "mag"):
        np.testing.assert_array_equal(getattr(a, name).data, getattr(b, name).data)
        np.testing.assert_array_equal(getattr(a, name).t, getattr(b, name).t)
    for name in a.fused:
        np.testing.assert_array_equal(a.fused[name].data, b.fused[name].data)
    np.testing.assert_array_equal(a.truth.elbow, b.truth.elbow)
    np.testing.assert_array_equal(a.truth.quat_watch, b.truth.quat_watch)


@pytest.mark.parametrize("case", sorted(MALFORMATIONS))
@pytest.mark.parametrize("stream", STREAM_FILES)
def test_stream_file_malformations(rec, clean_trace, stream, case):
    if case == "unreadable_file" and AS_ROOT:
        pytest.skip("the tests run as root, who reads a chmod 000 file anyway")
    path = rec / f"{stream}.csv"
    header = path.read_text().split("\n", 1)[0].split(",")
    apply, expected = MALFORMATIONS[case]
    apply(path)
    if expected is None:
        _same_trace(load_recording(rec), clean_trace)
        return
    line, field, word = expected
    err = data_error(load_recording, rec)
    named = re.search(rf"/{stream}\.csv(?::(\d+))?$", err.where)
    assert named, err
    if line is not None:
        assert named.group(1) == str(line), err
    if field is not None:
        assert err.field == {"header": "header", "second": header[1]}.get(field, field), err
    assert word.lower() in err.problem.lower(), err
    assert err.fix and f"Fix: {err.fix}" in str(err)


def test_bom_csv_used_to_say_column_t_missing(rec, clean_trace):
    """The report: a spreadsheet's UTF-8 BOM made 'column t missing' while the header read t,x,y,z."""
    for stream in ("accel", "gyro"):
        path = rec / f"{stream}.csv"
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    _same_trace(load_recording(rec), clean_trace)


def test_line_numbers_count_blank_lines(rec):
    """Blank lines are skipped but still counted: the message names the file's own line."""
    path = rec / "gyro.csv"
    lines = path.read_text().split("\n")
    lines[7] = "0.035,zzz,0,0"
    lines[2:2] = ["", "", ""]  # three blank lines before it: it is now line 11
    path.write_text("\n".join(lines))
    expect(data_error(load_recording, rec), "gyro.csv:11", "x")


def test_a_column_named_twice_is_an_error(rec):
    path = rec / "accel.csv"
    path.write_text(path.read_text().replace("t,x,y,z", "t,x,x,z", 1))
    expect(data_error(load_recording, rec), "accel.csv:1", "x")


@pytest.mark.parametrize("what", ["meta_json_dir", "meta_json_loop", "folder_is_a_file", "folder_loop",
                                  "dataset_path_loop", "dataset_path_is_a_file"])
def test_not_a_file_or_not_a_folder_says_what_it_is(tmp_path, rec, what):
    if what == "meta_json_dir":
        (rec / "meta.json").unlink()
        (rec / "meta.json").mkdir()
        expect(data_error(load_recording, rec), "meta.json", "file")
        assert "is a directory" in data_error(RecordedDataset(path=str(rec)).load, "rec").problem
    elif what == "meta_json_loop":
        (rec / "meta.json").unlink()
        os.symlink("meta.json", rec / "meta.json")
        assert "symbolic link loop" in data_error(load_recording, rec).problem
    elif what in ("folder_is_a_file", "dataset_path_is_a_file"):
        f = tmp_path / "notes.txt"
        f.write_text("x")
        err = data_error(load_recording, f) if what == "folder_is_a_file" else \
            data_error(RecordedDataset(path=str(f)).trace_ids)
        assert "is a file, not a folder" in err.problem and err.fix
    else:
        loop = tmp_path / "loop"
        os.symlink("loop", loop)
        err = data_error(load_recording, loop) if what == "folder_loop" else \
            data_error(RecordedDataset(path=str(loop)).trace_ids)
        assert "symbolic link loop" in err.problem and err.fix


def test_a_subfolder_with_a_broken_meta_json_is_reported_not_skipped(tmp_path, base_recording):
    shutil.copytree(base_recording, tmp_path / "root" / "good")
    (tmp_path / "root" / "bad" / "meta.json").mkdir(parents=True)
    (tmp_path / "root" / ".hidden").mkdir()
    ds = RecordedDataset(path=str(tmp_path / "root"))
    assert ds.trace_ids() == ["bad", "good"]
    expect(data_error(ds.load, "bad"), "meta.json", "file")


# --- 6. BVH: every header field x every bad value -------------------------------------------------

BVH_SKELETON = [
    ("hips", -1, (0.0, 90.0, 0.0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")),
    ("arm", 0, (15.0, 5.0, 0.0), ("Zrotation", "Xrotation", "Yrotation")),
    ("arm_end", 1, (25.0, 0.0, 0.0), ()),
]
# write_bvh writes (1-based lines): 1 HIERARCHY, 2 ROOT hips, 3 {, 4 OFFSET, 5 CHANNELS 6 ...,
# 6 JOINT arm, 7 {, 8 OFFSET 15 5 0, 9 CHANNELS 3 ..., 10 End Site, 11 {, 12 OFFSET 25 0 0, 13 },
# 14 }, 15 }, 16 MOTION, 17 Frames: 3, 18 Frame Time: 0.01, 19-21 the frames.


def _set(k, text):
    def edit(lines):
        lines[k - 1] = text
        return lines
    return edit


def _insert(k, *texts):
    """Insert lines so that the first inserted one becomes line ``k``."""
    def edit(lines):
        lines[k - 1:k - 1] = list(texts)
        return lines
    return edit


def _delete(k):
    def edit(lines):
        del lines[k - 1]
        return lines
    return edit


def _motion_row(k, fn):
    def edit(lines):
        lines[k - 1] = " ".join(fn(lines[k - 1].split()))
        return lines
    return edit


# (case, edit of the lines, None if it parses as the clean file, else (line named or None, field))
BVH_CASES = {
    # HIERARCHY, ROOT, JOINT names
    "hierarchy_misspelt": (_set(1, "HIERARCHIE"), (1, "HIERARCHY")),
    "hierarchy_missing": (_delete(1), (1, "HIERARCHY")),
    "root_keyword_missing": (_set(2, "hips"), (2, "ROOT")),
    "root_name_missing": (_set(2, "ROOT"), (3, "ROOT")),
    "joint_name_missing": (_set(6, "  JOINT"), (7, "JOINT")),
    "joint_name_twice": (_set(6, "  JOINT hips"), (6, "JOINT")),
    "two_roots": (_insert(16, "ROOT other", "{", "OFFSET 0 0 0", "}"), (16, "HIERARCHY")),
    "unknown_keyword_in_a_joint": (_insert(9, "    SCALE 1 1 1"), (9, "HIERARCHY")),
    # OFFSET
    "offset_nan": (_set(8, "OFFSET nan 5 0"), (8, "OFFSET")),
    "offset_inf": (_set(8, "OFFSET 15 inf 0"), (8, "OFFSET")),
    "offset_text": (_set(8, "OFFSET 15 five 0"), (8, "OFFSET")),
    "offset_two_numbers": (_set(8, "OFFSET 15 5"), (9, "OFFSET")),
    "offset_huge": (_set(8, "OFFSET 1e300 5 0"), (8, "OFFSET")),
    "offset_keyword_missing": (_set(8, "15 5 0"), (8, "OFFSET")),
    # CHANNELS count and names
    "channels_count_negative": (_set(9, "CHANNELS -3 Zrotation Xrotation Yrotation"), (9, "CHANNELS")),
    "channels_count_fraction": (_set(9, "CHANNELS 2.5 Zrotation Xrotation Yrotation"), (9, "CHANNELS")),
    "channels_count_text": (_set(9, "CHANNELS three Zrotation Xrotation Yrotation"), (9, "CHANNELS")),
    "channels_count_over_six": (_set(9, "CHANNELS 7 Zrotation Xrotation Yrotation"), (9, "CHANNELS")),
    "channels_count_huge": (_set(9, "CHANNELS 99999999999999999999 Zrotation"), (9, "CHANNELS")),
    "channels_count_above_the_names": (_set(9, "CHANNELS 4 Zrotation Xrotation Yrotation"), (10, "CHANNELS")),
    "channels_count_below_the_names": (_set(9, "CHANNELS 2 Zrotation Xrotation Yrotation"), (9, "HIERARCHY")),
    "channels_count_zero": (_set(9, "CHANNELS 0"), (19, "MOTION")),  # the frames now hold 3 values too many
    "channel_unknown": (_set(9, "CHANNELS 3 Zrotation Wrotation Yrotation"), (9, "CHANNELS")),
    "channel_repeated": (_set(9, "CHANNELS 3 Zrotation Zrotation Yrotation"), (9, "CHANNELS")),
    "channel_lower_case": (_set(9, "channels 3 zrotation xrotation yrotation"), None),
    "no_channels_anywhere": (lambda l: [x for x in l[:18] if "CHANNELS" not in x] + ["", "", ""], (None, "CHANNELS")),
    # End Site
    "end_site_with_channels": (_insert(13, "CHANNELS 1 Xrotation"), (13, "CHANNELS")),
    "end_site_with_a_joint": (_insert(13, "JOINT x", "{", "OFFSET 0 0 0", "}"), (13, "End Site")),
    "end_without_site": (_set(10, "End"), (11, "Site")),
    # braces
    "closing_brace_missing": (_delete(15), (14, "HIERARCHY")),
    "closing_brace_extra": (_insert(16, "}"), (16, "HIERARCHY")),
    # MOTION
    "motion_missing": (_delete(16), (None, "MOTION")),
    "motion_misspelt": (_set(16, "MOTON"), (None, "MOTION")),
    # Frames
    "frames_inf": (_set(17, "Frames: inf"), (17, "Frames")),
    "frames_nan": (_set(17, "Frames: nan"), (17, "Frames")),
    "frames_negative": (_set(17, "Frames: -3"), (17, "Frames")),
    "frames_zero": (_set(17, "Frames: 0"), (17, "Frames")),
    "frames_fraction": (_set(17, "Frames: 2.5"), (17, "Frames")),
    "frames_overflowing": (_set(17, "Frames: 1e999"), (17, "Frames")),
    "frames_huge": (_set(17, "Frames: 1000000000000"), (None, "MOTION")),
    "frames_text": (_set(17, "Frames: three"), (17, "Frames")),
    "frames_line_missing": (_delete(17), (17, "Frames")),
    "frames_below_the_lines": (_set(17, "Frames: 2"), (21, "MOTION")),
    "frames_as_float_integer": (_set(17, "Frames: 3.0"), None),
    # Frame Time
    "frame_time_zero": (_set(18, "Frame Time: 0"), (18, "Frame Time")),
    "frame_time_negative": (_set(18, "Frame Time: -0.01"), (18, "Frame Time")),
    "frame_time_nan": (_set(18, "Frame Time: nan"), (18, "Frame Time")),
    "frame_time_inf": (_set(18, "Frame Time: inf"), (18, "Frame Time")),
    "frame_time_tiny": (_set(18, "Frame Time: 1e-300"), (18, "Frame Time")),
    "frame_time_an_hour": (_set(18, "Frame Time: 3600"), (18, "Frame Time")),
    "frame_time_text": (_set(18, "Frame Time: fast"), (18, "Frame Time")),
    "frame_time_line_missing": (_delete(18), (18, "Frame Time")),
    # frame lines
    "frame_line_short": (_motion_row(20, lambda v: v[:-1]), (20, "MOTION")),
    "frame_line_long": (_motion_row(20, lambda v: v + ["1"]), (20, "MOTION")),
    "frame_value_nan": (_motion_row(20, lambda v: ["nan"] + v[1:]), (20, "MOTION")),
    "frame_value_text": (_motion_row(20, lambda v: ["x"] + v[1:]), (20, "MOTION")),
    "frame_value_huge": (_motion_row(20, lambda v: ["1e300"] + v[1:]), (20, "MOTION")),
    "frame_lines_missing": (_delete(21), (None, "MOTION")),
    "blank_lines_between_frames": (_insert(20, "", "   "), None),
    "tabs_between_values": (_motion_row(20, lambda v: ["\t".join(v)]), None),
}


@pytest.fixture
def bvh_clean(tmp_path):
    path = tmp_path / "clean.bvh"
    write_bvh(path, BVH_SKELETON, np.arange(27.0).reshape(3, 9), 0.01)
    return path


@pytest.mark.parametrize("case", sorted(BVH_CASES))
def test_bvh_header_fields(tmp_path, bvh_clean, case):
    edit, expected = BVH_CASES[case]
    path = tmp_path / "bad.bvh"
    path.write_text("\n".join(edit(bvh_clean.read_text().split("\n")[:-1])) + "\n")
    if expected is None:
        got, clean = read_bvh(path), read_bvh(bvh_clean)
        assert got.names == clean.names and got.frame_time == clean.frame_time
        np.testing.assert_array_equal(got.motion, clean.motion)
        return
    line, field = expected
    err = data_error(read_bvh, path)
    expect(err, "bad.bvh" + (f":{line}" if line else ""), field)
    if line is None:
        assert not re.search(r"bad\.bvh:\d", err.where), err


@pytest.mark.parametrize("encoding", ["bom", "crlf", "trailing_blank_lines"])
def test_bvh_text_variants_parse(tmp_path, bvh_clean, encoding):
    raw = bvh_clean.read_bytes()
    raw = {"bom": b"\xef\xbb\xbf" + raw, "crlf": raw.replace(b"\n", b"\r\n"),
           "trailing_blank_lines": raw + b"\n\n  \n"}[encoding]
    (tmp_path / "v.bvh").write_bytes(raw)
    np.testing.assert_array_equal(read_bvh(tmp_path / "v.bvh").motion, read_bvh(bvh_clean).motion)


@pytest.mark.parametrize("what", ["dir", "loop", "broken_link"])
def test_bvh_path_that_is_not_a_file_says_what_it_is(tmp_path, what):
    path = tmp_path / "clip.bvh"
    _replace_with(what)(path.touch() or path)
    err = data_error(read_bvh, path)
    expect(err, "clip.bvh", "file")
    assert {"dir": "is a directory", "loop": "symbolic link loop", "broken_link": "does not exist"}[what] in err.problem


def _chain_text(depth: int, frames: int = 2) -> str:
    """A chain of ``depth`` joints, each 1 unit along x from its parent, one Zrotation each."""
    out = ["HIERARCHY"]
    for k in range(depth):
        out += [("ROOT" if k == 0 else "JOINT") + f" j{k}", "{", "OFFSET 1 0 0", "CHANNELS 1 Zrotation"]
    out += ["End Site", "{", "OFFSET 1 0 0", "}"] + ["}"] * depth
    out += ["MOTION", f"Frames: {frames}", "Frame Time: 0.01"] + [" ".join(["0"] * depth)] * frames
    return "\n".join(out) + "\n"


def test_bvh_joint_chain_thousands_deep_parses(tmp_path):
    """Deeper than Python's recursion limit (the recursive parser raised RecursionError)."""
    depth = 3000
    (tmp_path / "deep.bvh").write_text(_chain_text(depth))
    bvh = read_bvh(tmp_path / "deep.bvh")
    assert len(bvh.joints) == depth + 1 and bvh.joints[-1].parent == depth - 1
    poses = world_poses(bvh, joints=[f"j{depth - 1}"])
    assert poses.positions[0, depth - 1, 0] == pytest.approx(depth)  # offsets summed along x


def test_bvh_too_large_for_the_pose_arrays_is_refused(tmp_path, monkeypatch):
    from armtrak_bench.datasets import bvh as bvh_module

    (tmp_path / "c.bvh").write_text(_chain_text(50, frames=20))
    monkeypatch.setattr(bvh_module, "MAX_POSE_BYTES", 1e5)
    expect(data_error(world_poses, read_bvh(tmp_path / "c.bvh")), "c.bvh", "HIERARCHY")


_HEADER_VALUE = (st.floats(allow_nan=True, allow_infinity=True).map(repr) | st.integers(-10, 10**15).map(str)
                 | st.sampled_from(["", "1e999", "-0", "0x10", "3.0", "١", "nan", "1_0"])
                 | st.text(max_size=8))


@_FUZZ
@given(frames=_HEADER_VALUE, frame_time=_HEADER_VALUE)
def test_fuzzed_bvh_header_values_parse_or_raise_data_error(tmp_path_factory, frames, frame_time):
    """Any text after 'Frames:' and 'Frame Time:': parses with 3 frames and a plausible frame
    time, or a DataError naming Frames, Frame Time or MOTION; never another exception."""
    path = tmp_path_factory.mktemp("bvh") / "h.bvh"
    write_bvh(path, BVH_SKELETON, np.zeros((3, 9)), 0.01)
    lines = path.read_text().split("\n")
    lines[16], lines[17] = f"Frames: {frames}".replace("\n", " "), f"Frame Time: {frame_time}".replace("\n", " ")
    path.write_text("\n".join(lines))
    try:
        bvh = read_bvh(path)
    except DataError as exc:
        assert exc.field in ("Frames", "Frame Time", "MOTION") and exc.fix, exc
    else:
        assert bvh.n_frames == 3 and 1e-5 <= bvh.frame_time <= 60.0


@st.composite
def _trees(draw):
    """Parent indices of a random joint tree in depth-first order (up to a chain of 1500)."""
    if draw(st.booleans()):
        return list(range(-1, draw(st.integers(1, 1500)) - 1))  # a chain
    parents = [-1]
    for k in range(1, draw(st.integers(1, 40))):
        parents.append(draw(st.integers(0, k - 1)))
    # Depth-first order needs each parent to be an ancestor-or-self of the previous joint.
    order = [0]
    children = {}
    for k, p in enumerate(parents[1:], start=1):
        children.setdefault(p, []).append(k)
    stack = list(reversed(children.get(0, [])))
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend(reversed(children.get(k, [])))
    index = {old: new for new, old in enumerate(order)}
    return [-1] + [index[parents[old]] for old in order[1:]]


@settings(max_examples=30, deadline=None)
@given(parents=_trees())
def test_any_joint_tree_parses_to_its_parents(tmp_path_factory, parents):
    """The non-recursive parser rebuilds any tree, whatever its depth."""
    n = len(parents)
    children: dict[int, list[int]] = {}
    for k, p in enumerate(parents[1:], start=1):
        children.setdefault(p, []).append(k)
    out = ["HIERARCHY"]
    stack = [("open", 0)]
    while stack:  # the writer is iterative too (write_bvh recurses)
        op, k = stack.pop()
        if op == "close":
            out.append("}")
            continue
        out += [("ROOT" if k == 0 else "JOINT") + f" j{k}", "{", "OFFSET 0 1 0", "CHANNELS 1 Xrotation"]
        stack.append(("close", k))
        stack.extend(("open", c) for c in reversed(children.get(k, [])))
    out += ["MOTION", "Frames: 1", "Frame Time: 0.01", " ".join(["0"] * n)]
    path = tmp_path_factory.mktemp("tree") / "t.bvh"
    path.write_text("\n".join(out) + "\n")
    bvh = read_bvh(path)
    assert [j.parent for j in bvh.joints] == parents
    assert [j.name for j in bvh.joints] == [f"j{k}" for k in range(n)]


# --- 8. UTD-MHAD .mat files: wrong variable names, shapes, types, values --------------------------

def _v73_header() -> bytes:
    """The 128-byte header of a MATLAB v7.3 (HDF5) file, which scipy.io.loadmat does not read."""
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    return text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"


_RNG = np.random.default_rng(1)
_INER = _RNG.normal(size=(120, 6))
_SKEL = _RNG.normal(size=(20, 3, 40))

# (case, which file is broken, how: a dict for savemat or bytes, the field named)
UTD_CASES = {
    "inertial_variable_misnamed": ("inertial", {"d_inertial": _INER}, "d_iner"),
    "skeleton_variable_misnamed": ("skeleton", {"skel": _SKEL}, "d_skel"),
    "inertial_no_variables": ("inertial", {}, "d_iner"),
    "inertial_five_columns": ("inertial", {"d_iner": _INER[:, :5]}, "d_iner"),
    "inertial_transposed": ("inertial", {"d_iner": _INER.T}, "d_iner"),
    "inertial_one_dimensional": ("inertial", {"d_iner": _INER[:, 0]}, "d_iner"),
    "inertial_three_dimensional": ("inertial", {"d_iner": _INER[None]}, "d_iner"),
    "inertial_one_sample": ("inertial", {"d_iner": _INER[:1]}, "d_iner"),
    "inertial_empty": ("inertial", {"d_iner": np.zeros((0, 6))}, "d_iner"),
    "skeleton_axes_swapped": ("skeleton", {"d_skel": np.transpose(_SKEL, (1, 0, 2))}, "d_skel"),
    "skeleton_two_dimensional": ("skeleton", {"d_skel": _SKEL[:, :, 0]}, "d_skel"),
    "skeleton_nineteen_joints": ("skeleton", {"d_skel": _SKEL[:19]}, "d_skel"),
    "skeleton_one_frame": ("skeleton", {"d_skel": _SKEL[:, :, :1]}, "d_skel"),
    "inertial_nan": ("inertial", {"d_iner": np.where(np.arange(720).reshape(120, 6) == 77, np.nan, _INER)}, "d_iner"),
    "skeleton_inf": ("skeleton", {"d_skel": np.where(_SKEL > 2.5, np.inf, _SKEL)}, "d_skel"),
    "inertial_complex": ("inertial", {"d_iner": _INER + 1j}, "d_iner"),
    "inertial_text": ("inertial", {"d_iner": "accelerometer"}, "d_iner"),
    "inertial_cell_array": ("inertial", {"d_iner": np.array([_INER, _INER[:3]], dtype=object)}, "d_iner"),
    "inertial_struct": ("inertial", {"d_iner": {"accel": _INER[:, :3], "gyro": _INER[:, 3:]}}, "d_iner"),
    "inertial_zero_bytes": ("inertial", b"", "file"),
    "inertial_truncated": ("inertial", "truncate", "file"),
    "inertial_matlab_v73": ("inertial", _v73_header() + b"\x89HDF\r\n\x1a\n" + b"\x00" * 64, "file"),
    "inertial_is_a_directory": ("inertial", "dir", "file"),
    "skeleton_missing": ("skeleton", "missing", "file"),
}


@pytest.mark.parametrize("case", sorted(UTD_CASES))
def test_utd_mhad_bad_mat_files(tmp_path, case):
    which, content, field = UTD_CASES[case]
    inertial, skeleton = tmp_path / "a1_s1_t1_inertial.mat", tmp_path / "a1_s1_t1_skeleton.mat"
    scipy.io.savemat(inertial, {"d_iner": _INER})
    scipy.io.savemat(skeleton, {"d_skel": _SKEL})
    path = inertial if which == "inertial" else skeleton
    if isinstance(content, dict):
        scipy.io.savemat(path, content)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "truncate":
        path.write_bytes(path.read_bytes()[:300])
    elif content == "dir":
        path.unlink()
        path.mkdir()
    else:
        path.unlink()
    err = data_error(convert, inertial, skeleton, tmp_path / "out", 1, 1, 1)
    expect(err, path.name, field)
    assert not (tmp_path / "out").exists()  # nothing half-converted is left behind
    if content == "dir":
        assert "is a directory" in err.problem


def test_utd_mhad_clean_files_convert(tmp_path):
    """The fixture files of the battery above convert: each case breaks exactly one thing."""
    inertial, skeleton = tmp_path / "a1_s1_t1_inertial.mat", tmp_path / "a1_s1_t1_skeleton.mat"
    scipy.io.savemat(inertial, {"d_iner": _INER})
    scipy.io.savemat(skeleton, {"d_skel": _SKEL})
    folder = convert(inertial, skeleton, tmp_path / "out", 1, 1, 1)
    assert inspect_recording(folder).meta["meta"]["imu_samples"] == 120


# --- mocap manifest --------------------------------------------------------------------------------

MANIFEST_CASES = {
    "fps_nan": ("file,fps,units\nclip.bvh,nan,cm\n", "manifest.csv:2", "fps"),
    "fps_zero": ("file,fps,units\nclip.bvh,0,cm\n", "manifest.csv:2", "fps"),
    "fps_text": ("file,fps,units\nclip.bvh,fast,cm\n", "manifest.csv:2", "fps"),
    "fps_empty": ("file,fps,units\nclip.bvh,,cm\n", "manifest.csv:2", "fps"),
    "units_unknown": ("file,fps,units\nclip.bvh,100,furlong\n", "manifest.csv:2", "units"),
    "arm_length_text": ("file,fps,units,upper_arm_cm\nclip.bvh,100,cm,long\n", "manifest.csv:2", "upper_arm_cm"),
    "arm_length_inf": ("file,fps,units,forearm_cm\nclip.bvh,100,cm,inf\n", "manifest.csv:2", "forearm_cm"),
    "arm_length_negative": ("file,fps,units,forearm_cm\nclip.bvh,100,cm,-25\n", "manifest.csv:2", "forearm_cm"),
    "row_short": ("file,fps,units\nclip.bvh,100\n", "manifest.csv:2", "units"),
    "row_file_empty": ("file,fps,units\n,100,cm\n", "manifest.csv:2", "file"),
    "file_listed_twice": ("file,fps,units\nclip.bvh,100,cm\nclip.bvh,120,cm\n", "manifest.csv:3", "file"),
    "column_missing": ("file,units\nclip.bvh,cm\n", "manifest.csv", "fps"),
    "semicolons": ("file;fps;units\nclip.bvh;100;cm\n", "manifest.csv", "file, fps, units"),
}


@pytest.mark.parametrize("case", sorted(MANIFEST_CASES))
def test_mocap_bad_manifest(tmp_path, case):
    text, where, field = MANIFEST_CASES[case]
    (tmp_path / "manifest.csv").write_text(text)
    expect(data_error(read_manifest, tmp_path / "manifest.csv"), where, field)


def test_mocap_manifest_with_a_bom_crlf_and_spaces_loads(tmp_path):
    (tmp_path / "manifest.csv").write_bytes(b"\xef\xbb\xbffile, fps ,units\r\nclip.bvh, 100 ,cm\r\n")
    info = read_manifest(tmp_path / "manifest.csv")["clip.bvh"]
    assert (info.fps, info.units) == (100.0, "cm")


@pytest.mark.parametrize("what", ["dir", "not_utf8"])
def test_mocap_manifest_that_is_not_a_csv_file(tmp_path, what):
    path = tmp_path / "manifest.csv"
    if what == "dir":
        path.mkdir()
    else:
        path.write_bytes(b"file,fps,units\nclip\xe9.bvh,100,cm\n")
    err = data_error(MocapDataset(root=str(tmp_path)).trace_ids)
    expect(err, "manifest.csv", "file")


def test_mocap_root_and_clip_ids(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    expect(data_error(MocapDataset(root=str(f)).trace_ids), "file", "root")
    root, _ = _mocap_root(tmp_path / "m")
    shutil.copy(root / "clip.bvh", root / "clip 1.bvh")
    shutil.copy(root / "clip.bvh", root / "clip_1.bvh")
    expect(data_error(MocapDataset(root=str(root), units="cm").trace_ids), "m", "files")


def test_mocap_frame_rate_outside_a_captures_is_refused(tmp_path):
    root, _ = _mocap_root(tmp_path / "m")
    (root / "manifest.csv").unlink()
    write_bvh(root / "clip.bvh", BVH_SKELETON, np.zeros((5, 9)), 30.0)  # 30 s per frame: 0.033 Hz
    err = data_error(MocapDataset(root=str(root), units="cm").load, "clip")
    expect(err, "clip.bvh", "fps")


# --- the trace cache -------------------------------------------------------------------------------

@pytest.mark.parametrize("what", ["dir", "loop"])
def test_a_directory_in_place_of_a_cached_trace_is_worked_around(tmp_path, what):
    """The trace is made and returned with a warning (os.replace cannot put a file there)."""
    from armtrak_bench.datasets.cache import cached_trace

    ds = SimulatedDataset(name="cache_dir_case", n_users=1, sessions=("free_form",), free_form_s=5.0, cache=False)
    trace = ds.load(ds.trace_ids()[0])
    path = tmp_path / "t.npz"
    path.mkdir() if what == "dir" else os.symlink("t.npz", path)
    with pytest.warns(RuntimeWarning, match="not a regular file"):
        got = cached_trace(path, "k", lambda: trace)
    assert got is trace


# --- fuzzing meta.json: any JSON value under any key ---------------------------------------------

_JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**20, 10**20)
                     | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                     max_leaves=12)


@settings(_FUZZ, max_examples=20)
@given(key=st.sampled_from(sorted(META_FIELDS) + list(META_FIELDS_WITH_DATA)), value=_JSON)
def test_fuzzed_meta_json_values_load_or_raise_data_error(tmp_path_factory, base_recording, key, value):
    """Any JSON value (NaN and Infinity included) under any key of meta.json: the recording loads
    with finite data, or DataError with a field and a fix; never another exception."""
    folder = shutil.copytree(base_recording, tmp_path_factory.mktemp("meta") / "rec")
    _set_meta(folder, key, value)
    try:
        trace = load_recording(folder)
    except DataError as exc:
        assert exc.field and exc.fix and "Fix:" in str(exc)
    else:
        assert np.all(np.isfinite(trace.accel.data)) and np.all(np.isfinite(trace.truth.elbow))
        json.dumps(dict(trace.meta), allow_nan=False)  # result files are strict JSON


def test_two_recordings_with_one_trace_id_are_refused(tmp_path, base_recording):
    for name in ("a", "b"):
        shutil.copytree(base_recording, tmp_path / "root" / name)
        _set_meta(tmp_path / "root" / name, "trace_id", "same")
    expect(data_error(RecordedDataset(path=str(tmp_path / "root")).trace_ids), "meta.json", "trace_id")
    _set_meta(tmp_path / "root" / "b", "trace_id", "other")
    assert RecordedDataset(path=str(tmp_path / "root")).trace_ids() == ["a", "b"]


def test_non_breaking_spaces_around_numbers_load(rec, clean_trace):
    """float() takes any blank around a number; the strict fast path falls back to it."""
    path = rec / "gyro.csv"
    lines = path.read_text().split("\n")
    lines[5] = ",".join("\u00a0" + c + " " for c in lines[5].split(","))
    path.write_text("\n".join(lines))
    _same_trace(load_recording(rec), clean_trace)


@pytest.mark.parametrize("what", ["Inertial_is_a_file", "Skeleton_loop", "root_is_a_file"])
def test_utd_mhad_folders_that_are_not_folders_say_what_they_are(tmp_path, what):
    root, _ = _utd_root(tmp_path / "utd")
    if what == "Inertial_is_a_file":
        shutil.rmtree(root / "Inertial")
        (root / "Inertial").write_text("")
        expect(data_error(UtdMhadDataset(root=str(root)).trace_ids), "Inertial", "Inertial")
    elif what == "Skeleton_loop":
        shutil.rmtree(root / "Skeleton")
        os.symlink("Skeleton", root / "Skeleton")
        err = data_error(UtdMhadDataset(root=str(root)).trace_ids)
        expect(err, "Skeleton", "Skeleton")
        assert "symbolic link loop" in err.problem
    else:
        f = tmp_path / "f"
        f.write_text("")
        err = data_error(UtdMhadDataset(root=str(f)).trace_ids)
        expect(err, "f", "root")
        assert "is a file, not a folder" in err.problem
