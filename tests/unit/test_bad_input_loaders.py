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
    """2.5 s at 200 Hz with accel, gyro, mag, skeleton, and the two fused Android streams."""
    ds = SimulatedDataset(name="bad_input_loaders", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    trace = ds.load(ds.trace_ids()[0])

    def cut(s):
        keep = s.t <= 2.5
        return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)

    tr = trace.truth
    keep = tr.t <= 2.5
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
    assert os.path.realpath(victim) in cache["entries"]  # it was cached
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
    real = content_hash._hash_file
    monkeypatch.setattr(content_hash, "_hash_file", lambda p: calls.append(p) or real(p))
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
    real = content_hash._hash_file
    monkeypatch.setattr(content_hash, "_hash_file", lambda p: calls.append(p) or real(p))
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
