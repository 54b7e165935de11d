"""Recorded watch data in the project's recording format (docs/recording_format.md).

One folder per trace::

    meta.json            format, wrist, arm lengths, units, time offsets, skeleton description
    accel.csv gyro.csv   t,x,y,z           raw streams (or linear_accel.csv + rotation_vector.csv)
    mag.csv              t,x,y,z           optional
    linear_accel.csv     t,x,y,z           optional, Android TYPE_LINEAR_ACCELERATION (device frame)
    rotation_vector.csv  t,x,y,z,w         optional, Android TYPE_ROTATION_VECTOR (device -> earth)
    skeleton.csv         t,<joint>_x,...   optional ground truth: joints in a camera or world frame

``inspect_recording`` reads a folder and collects EVERY problem (file, field, fix) instead of
stopping at the first; the validator prints them and ``load_recording`` raises the first error.
``write_recording`` writes a Trace in this format, so that simulate -> write -> load round-trips.
"""

from __future__ import annotations

import dataclasses

import csv
import json
import math
import warnings
from functools import cached_property
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.arm.model import PLAUSIBLE_FOREARM_M, PLAUSIBLE_UPPER_ARM_M, ArmLengths
from armtrak_bench.hashing import text_digest
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import (G, matrix_to_quat, mirror_angular_rate, mirror_rotation_y, mirror_specific_force,
                      quat_to_matrix, rot_z)
from armtrak_bench.datasets.skeleton import axis_name, in_range_of_motion_fraction, median_bone_length, to_tcs, torso_frame, world_to_ecs
from armtrak_bench.types import GroundTruth, SensorStream, Trace
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.files import NUMBER as _NUMBER, NUMBERS as _NUMBERS, exists_somehow, file_problem, folder_problem

FORMAT = "armtrak-recording"
FORMAT_VERSION = 1

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
UNITS = {
    "accel": {"m/s^2": 1.0, "g": G},
    "linear_accel": {"m/s^2": 1.0, "g": G},
    "gyro": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "mag": {"uT": 1.0, "nT": 1e-3, "mT": 1e3, "G": 100.0},
    "rotation_vector": {"quat_xyzw": 1.0},
}
"""Declarable units per stream, with the factor to the project's unit (m/s^2, rad/s, uT)."""
SI_UNIT = {"accel": "m/s^2", "linear_accel": "m/s^2", "gyro": "rad/s", "mag": "uT", "rotation_vector": "quat_xyzw"}
COLUMNS = {"accel": "xyz", "linear_accel": "xyz", "gyro": "xyz", "mag": "xyz", "rotation_vector": "xyzw"}
STREAMS = tuple(COLUMNS)
SKELETON_ROLES = ("left_shoulder", "right_shoulder", "spine_low", "spine_high",
                  "left_elbow", "left_wrist", "right_elbow", "right_wrist")
WATCH_QUAT = ("watch_qx", "watch_qy", "watch_qz", "watch_qw")
S_MIRROR = np.diag([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a recording."""

    where: str
    field: str
    problem: str
    fix: str
    severity: str = "error"
    """'error' (the folder cannot be loaded) or 'warning' (loaded, but check it)."""
    loud: bool = False
    """A warning the loader also emits as a RecordingWarning (the plausibility checks' warnings:
    the trace loads, but its numbers may be wrong, so a run should say so, not only the validator)."""

    def __str__(self) -> str:
        return f"{self.severity.upper()}: {self.where}: field '{self.field}': {self.problem}. Fix: {self.fix}"

    def as_error(self) -> DataError:
        return DataError(self.where, self.field, self.problem, self.fix)


@dataclass(frozen=True)
class Checks:
    """Thresholds of the recording checks (knobs of RecordedDataset and the validator)."""

    max_gap_s: float = 0.1
    """A gap between consecutive samples longer than this (and than 5 nominal periods) is an error."""
    max_jitter: float = 0.25
    """Warn when the std of the sample interval exceeds this fraction of its median."""
    min_duration_s: float = 2.0
    """Recordings shorter than this (after alignment) are refused: too short for the HMM steps."""


class _Collector:
    def __init__(self):
        self.problems: list[Problem] = []

    def add(self, where, fld, problem, fix, severity="error", loud=False):
        self.problems.append(Problem(str(where), fld, problem, fix, severity, loud))

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]


_OTHER_SEPARATORS = (";", "\t", "|")


def _read_csv(path: Path, want: list[str], out: _Collector, time_scale: float,
              checks: Checks) -> tuple[np.ndarray, np.ndarray] | None:
    """(t seconds, values) from a CSV with header t,<want...>; problems go to ``out``.

    Accepted as a spreadsheet writes them: a UTF-8 byte-order mark, CRLF line ends, blank lines,
    quoted numbers, extra columns. Every problem names the file's own line number.
    """
    bad = file_problem(path, "write the file, or remove the stream from meta.json")
    if bad is not None:
        out.add(path, "file", *bad)
        return None
    try:
        # utf-8-sig: spreadsheets write a byte-order mark, which would otherwise glue onto 't'.
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader if "".join(r).strip()]  # ",,," is blank too
    except PermissionError:
        out.add(path, "file", "cannot be opened (permission denied)", "make it readable (chmod u+r)")
        return None
    except UnicodeDecodeError as exc:
        out.add(path, "file", f"is not UTF-8 text ({exc.reason} at byte {exc.start})",
                "save it as a UTF-8 CSV file (spreadsheets: 'CSV UTF-8')")
        return None
    except (OSError, csv.Error) as exc:
        out.add(path, "file", f"cannot be read as CSV text ({exc})", "write a UTF-8 CSV file")
        return None
    if not rows:
        out.add(path, "file", "is empty", "write a header line and one line per sample")
        return None
    head_line, head = rows[0]
    header = [h.strip() for h in head]
    columns = ["t"] + want
    if len(header) == 1 and any(sep in header[0] for sep in _OTHER_SEPARATORS):
        out.add(f"{path}:{head_line}", "header", f"is one field '{header[0][:60]}': the columns are not "
                "separated by commas", "separate the columns with commas and write decimals with a point "
                "(spreadsheets: save as 'CSV UTF-8 (comma delimited)')")
        return None
    twice = next((c for c in columns if header.count(c) > 1), None)
    if twice is not None:
        out.add(f"{path}:{head_line}", twice, f"column appears {header.count(twice)} times in the header",
                "keep one column of each name")
        return None
    missing = [c for c in columns if c not in header]
    if missing:
        out.add(path, missing[0], f"column missing (header: {','.join(header)})",
                f"name the columns {','.join(columns)}")
        return None
    idx = [header.index(c) for c in columns]
    body = rows[1:]
    if len(body) < 2:
        out.add(path, "file", f"has {len(body)} samples", "record at least a few seconds of samples")
        return None
    lines = np.array([line for line, _ in body])
    n_head = len(header)
    for line, row in (b for b in body if len(b[1]) != n_head):
        if len(row) < n_head:
            out.add(f"{path}:{line}", "row", f"has {len(row)} fields, the header {n_head}",
                    "the file is truncated or a line is broken: re-export it")
            return None
        if any(c.strip() for c in row[n_head:]):  # trailing empty fields (a comma at the end) are fine
            out.add(f"{path}:{line}", "row", f"has {len(row)} fields, the header {n_head}",
                    "write one value per column: a decimal comma (0,5) splits a value in two; write "
                    "decimals with a point (0.5)")
            return None
    # Fast path: one regex over all wanted cells at once; the slow loop below only finds the culprit.
    cells = [row[i] for _, row in body for i in idx]
    text = "\x00".join(cells)
    if _NUMBERS.fullmatch(text) and text.count("\x00") == len(cells) - 1:
        values = np.array(list(map(float, cells))).reshape(len(body), len(columns))
    else:  # other blanks around a number (float() takes them), or the culprit to report
        values = np.empty((len(body), len(columns)))
        for k, (line, row) in enumerate(body):
            stripped = [row[i].strip() for i in idx]
            bad_j = next((j for j, c in enumerate(stripped) if not _NUMBER.fullmatch(c)), None)
            if bad_j is not None:
                text = stripped[bad_j]
                problem = "is empty" if not text else f"{text[:40]!r} is not a number"
                fix = ("write decimals with a point (0.5), not a comma" if "," in text else
                       "write decimal numbers (use 'nan' only for truly missing samples, then interpolate)")
                out.add(f"{path}:{line}", columns[bad_j], problem, fix)
                return None
            values[k] = [float(c) for c in stripped]
    bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad_rows.size:
        col = columns[int(np.flatnonzero(~np.isfinite(values[bad_rows[0]]))[0])]
        out.add(f"{path}:{lines[bad_rows[0]]}", col, f"NaN or inf in {bad_rows.size} rows",
                "drop or interpolate those samples before saving")
        return None
    t = values[:, 0] * time_scale
    d = np.diff(t)
    if np.any(d < 0):
        k = int(np.flatnonzero(d < 0)[0])
        out.add(f"{path}:{lines[k + 1]}", "t", f"timestamps go backwards ({t[k + 1]:.6f} s after {t[k]:.6f} s)",
                "sort the samples by time (a clock reset needs a new recording)")
        return None
    if np.any(d == 0):
        k = int(np.flatnonzero(d == 0)[0])
        out.add(f"{path}:{lines[k + 1]}", "t", f"duplicated timestamp {t[k]:.6f} s ({int(np.sum(d == 0))} duplicates)",
                "drop the repeated samples (keep the first of each timestamp)")
        return None
    med = float(np.median(d))
    gap_limit = max(checks.max_gap_s, 5 * med)
    if np.any(d > gap_limit):
        k = int(np.argmax(d))
        out.add(f"{path}:{lines[k + 1]}", "t", f"gap of {d[k]:.3f} s after t = {t[k]:.3f} s (limit {gap_limit:.3f} s)",
                "split the recording at the gap, or raise the max_gap_s check")
    if np.std(d) > checks.max_jitter * med:
        out.add(path, "t", f"irregular sampling: interval std {np.std(d) * 1e3:.2f} ms vs median "
                f"{med * 1e3:.2f} ms", "check the logger's clock; estimators resample to a fixed rate",
                severity="warning")
    return t, values[:, 1:]


def _is_matrix(value) -> bool:
    return (isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) and len(r) == 3 for r in value)
            and all(_is_number(v) and math.isfinite(v) for r in value for v in r))


def _present_streams(folder: Path, out: _Collector) -> list[str]:
    """The streams whose CSV files are regular files. A directory, a link loop or a FIFO under a
    stream's (or skeleton.csv's) name is a problem saying what it is, not a silently absent file."""
    present = []
    for name in (*STREAMS, "skeleton"):
        path = folder / f"{name}.csv"
        bad = file_problem(path, "write the file, or remove it")
        if bad is None:
            present.append(name)
        elif exists_somehow(path):
            out.add(path, "file", *bad)
    return [n for n in present if n != "skeleton"]


def _to_watch(s: SensorStream, m: np.ndarray) -> SensorStream:
    """A stream from the sensor's axes to the watch frame: v_watch = M v_sensor (R_watch = R_sensor M^T)."""
    if s.name == "rotation_vector":
        data = matrix_to_quat(quat_to_matrix(s.data) @ m.T)
    else:
        data = s.data @ m.T  # vectors and pseudovectors alike: M is a proper rotation
    return SensorStream(s.name, s.t, data, s.unit)


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


PLAUSIBLE_RATE_HZ = (2.0, 20000.0)
"""Sample rates a watch sensor stream can have. Timestamps in ms declared as s read as a 1000
times slower stream (200 Hz -> 0.2 Hz), which no other check catches: every interval is equal,
so there is no gap, and the recording only looks 1000 times longer."""


def _rate_check(t: np.ndarray, time_unit: str, where: Path, out: _Collector) -> None:
    """Catch a time unit declared wrongly, by the median sample rate."""
    rate = 1.0 / float(np.median(np.diff(t)))
    lo, hi = PLAUSIBLE_RATE_HZ
    if not lo <= rate <= hi:
        out.add(where, "time_unit", f"with time_unit '{time_unit}' the median sample rate is {rate:.3g} Hz, "
                f"not a watch sensor's ({lo:g} Hz - {hi:g} Hz)",
                f"declare the timestamps' real unit in meta.json: \"time_unit\": one of {', '.join(TIME_UNITS)}")


def _magnitude_check(name: str, unit: str, data_si: np.ndarray, where: Path, out: _Collector) -> None:
    """Catch a unit declared wrongly, by magnitude (a watch on a human arm)."""
    with np.errstate(over="ignore"):  # a corrupt 1e300 sample: _range_check names its line
        norm = np.linalg.norm(data_si, axis=1)
    if name == "accel":
        med = float(np.median(norm))
        if med < 0.3 * G:
            out.add(where, "unit", f"declared '{unit}' but the median |accel| is {med:.3f} m/s^2, far below "
                    "1 g (9.81 m/s^2): the data look like g", "declare the unit 'g' in meta.json")
        elif med > 3.0 * G:
            out.add(where, "unit", f"declared '{unit}' but the median |accel| is {med:.1f} m/s^2, far above "
                    "1 g: the data look like m/s^2 declared as g", "declare the unit 'm/s^2' in meta.json")
    elif name == "gyro":
        p99 = float(np.percentile(norm, 99))
        if p99 > 50.0:  # 50 rad/s = 2900 deg/s, beyond any watch gyroscope's range
            out.add(where, "unit", f"declared '{unit}' but the 99th percentile |gyro| is {p99:.0f} rad/s "
                    f"({np.degrees(p99):.0f} deg/s): the data look like deg/s", "declare the unit 'deg/s' in meta.json")
    elif name == "mag":
        med = float(np.median(norm))
        if not 5.0 <= med <= 500.0:
            out.add(where, "unit", f"declared '{unit}' but the median |mag| is {med:.3g} uT (earth: 25-65 uT)",
                    "declare the magnetometer's real unit (uT, nT, mT or G)")
    elif name == "rotation_vector":
        bad = np.abs(norm - 1.0) > 0.05
        if np.any(bad):
            out.add(where, "unit", f"{int(bad.sum())} quaternions are not unit length (max |q| "
                    f"{norm.max():.3f})", "write unit quaternions x,y,z,w (Android: add w = sqrt(1 - |xyz|^2))")


@dataclass
class Recording:
    """A recording folder as read: streams in SI units on the recording's clock, and metadata."""

    folder: Path
    meta: dict
    streams: dict[str, SensorStream] = field(default_factory=dict)
    skeleton_t: np.ndarray | None = None
    skeleton: dict[str, np.ndarray] = field(default_factory=dict)
    problems: list[Problem] = field(default_factory=list)


MAX_META_BYTES = 16 * 2**20
"""A meta.json larger than this is refused unread (a real one holds a few hundred bytes)."""
MAX_META_DEPTH = 32
"""Deepest nesting of lists and objects accepted in meta.json (the format needs 3 levels)."""
MAX_OFFSET_S = 1e10
"""Largest |time offset| accepted, s: clocks on the Unix epoch differ by up to ~2e9 s; beyond 1e10 s
float64 times lose microseconds, and far beyond they collapse into duplicates."""
OFFSET_KEYS = (*STREAMS, "skeleton")


def _show(value: Any, limit: int = 60) -> str:
    """A short repr for messages (a meta.json value can be a list of a million items)."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = repr(type(value))
    return text if len(text) <= limit else text[:limit] + "..."


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    return "a list" if isinstance(value, list) else "an object"


def _is_number(value: Any) -> bool:
    """A JSON number (true and false are not numbers, though Python's bool is an int)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value, without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (list, dict)):
            deepest = max(deepest, d)
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return deepest


def _non_finite(value: Any, name: str) -> str | None:
    """The dotted name of the first NaN or infinite number inside ``value``, else None."""
    stack = [(value, name)]
    while stack:
        v, n = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            return n
        if isinstance(v, dict):
            stack.extend((c, f"{n}.{k}") for k, c in v.items())
        elif isinstance(v, list):
            stack.extend((c, f"{n}[{i}]") for i, c in enumerate(v))
    return None


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    keys = [k for k, _ in pairs]
    twice = next((k for k in keys if keys.count(k) > 1), None)
    if twice is not None:
        raise _DuplicateKey(twice)
    return dict(pairs)


class _DuplicateKey(ValueError):
    pass


def _read_meta(meta_path: Path, out: _Collector) -> dict | None:
    """meta.json parsed as a JSON object; None (with the problem in ``out``) if it cannot be."""
    bad = file_problem(meta_path, "write meta.json (docs/recording_format.md)")
    if bad is not None:
        out.add(meta_path, "file", *bad)
        return None
    try:
        size = meta_path.stat().st_size
        if size > MAX_META_BYTES:
            out.add(meta_path, "file", f"holds {size} bytes", "meta.json holds a few keys (docs/recording_format.md); "
                    "put data in the CSV streams")
            return None
        text = meta_path.read_bytes().decode("utf-8-sig")  # -sig: editors on Windows write a BOM
        meta = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except PermissionError:
        out.add(meta_path, "file", "cannot be opened (permission denied)", "make it readable (chmod u+r)")
        return None
    except UnicodeDecodeError as exc:
        out.add(meta_path, "file", f"is not UTF-8 text ({exc.reason} at byte {exc.start})", "save it as UTF-8")
        return None
    except _DuplicateKey as exc:
        out.add(meta_path, str(exc), "key appears twice in one object (the last would silently win)",
                "keep one entry per key")
        return None
    except json.JSONDecodeError as exc:
        out.add(meta_path, "file", f"is not valid JSON ({exc})", "fix the JSON syntax")
        return None
    except RecursionError:
        out.add(meta_path, "file", "nests lists or objects too deeply to parse",
                f"meta.json needs at most 3 levels (docs/recording_format.md); at most {MAX_META_DEPTH} are read")
        return None
    except OSError as exc:
        out.add(meta_path, "file", f"cannot be read ({exc})", "check the file")
        return None
    if not isinstance(meta, dict):
        out.add(meta_path, "file", f"is {_json_type(meta)}, not a JSON object",
                "write {\"format\": \"armtrak-recording\", ...}")
        return None
    if _depth(meta) > MAX_META_DEPTH:
        key = max(meta, key=lambda k: _depth(meta[k]))
        out.add(meta_path, key, f"nests {_depth(meta[key])} levels deep", "meta.json needs at most 3 levels "
                f"(docs/recording_format.md); at most {MAX_META_DEPTH} are read")
        return None
    return meta


def _inspect_meta(meta: dict, meta_path: Path, out: _Collector) -> tuple[str, dict]:
    """Type and value checks of meta.json's own keys (docs/recording_format.md); returns the time
    unit and the units object to read the streams with (defaults where they are unusable).

    Every wrong JSON type (null, boolean, number, string, list, object where another is due) is a
    problem naming the key, never an exception further down; numbers must be finite (Python's
    json reads NaN and Infinity, which are not JSON). ``skeleton`` and ``arm`` are checked with the
    data they describe (_inspect_skeleton, _inspect_arm).
    """
    def wrong(key, value, want, fix):
        out.add(meta_path, key, f"is {_show(value)} ({_json_type(value)}), not {want}", fix)

    if meta.get("format") != FORMAT:
        out.add(meta_path, "format", f"is {_show(meta.get('format'))}", f"set \"format\": \"{FORMAT}\"")
    version = meta.get("format_version", FORMAT_VERSION)
    if not _is_number(version) or version != FORMAT_VERSION:
        out.add(meta_path, "format_version", f"is {_show(version)}, this reader knows {FORMAT_VERSION}",
                f"set \"format_version\": {FORMAT_VERSION} (or convert the recording, or upgrade armtrak-bench)")
    if "trace_id" in meta:
        tid = meta["trace_id"]
        if not isinstance(tid, str) or not tid.strip() or len(tid) > 200 or not tid.isprintable():
            wrong("trace_id", tid, "a non-empty string of printable characters (at most 200)",
                  "write e.g. \"trace_id\": \"alice-free-01\", or drop the key (the folder name is used)")
    if meta.get("wrist") not in ("left", "right"):
        out.add(meta_path, "wrist", f"is {_show(meta.get('wrist'))}", "set \"wrist\": \"left\" or \"right\"")
    time_unit = meta.get("time_unit", "s")
    if not isinstance(time_unit, str) or time_unit not in TIME_UNITS:
        out.add(meta_path, "time_unit", f"{_show(time_unit)} is unknown", f"use one of {', '.join(TIME_UNITS)}")
        time_unit = "s"
    units = meta.get("units", {})
    if not isinstance(units, dict):
        wrong("units", units, "an object", "write \"units\": {\"accel\": \"m/s^2\", ...}")
        units = {}
    for key in units:
        if key not in UNITS:
            out.add(meta_path, f"units.{key}", "is not a stream of the format (ignored)",
                    f"name the streams {', '.join(STREAMS)}", severity="warning")
    offsets = meta.get("time_offsets_s", {})
    if not isinstance(offsets, dict):
        wrong("time_offsets_s", offsets, "an object of numbers", "write e.g. {\"skeleton\": -0.12}")
    else:
        for key, value in offsets.items():
            where = f"time_offsets_s.{key}"
            if key not in OFFSET_KEYS:
                out.add(meta_path, where, "is not a stream of the format",
                        f"name one of {', '.join(OFFSET_KEYS)} (a misspelt offset would be ignored)")
            elif not _is_number(value):
                wrong(where, value, "a number of seconds", "write e.g. {\"skeleton\": -0.12}")
            elif not math.isfinite(value) or abs(value) > MAX_OFFSET_S:
                out.add(meta_path, where, f"is {value!r}, not a finite offset of at most {MAX_OFFSET_S:g} s",
                        "write the offset in seconds (0 if the clocks agree)")
    mount = meta.get("sensor_to_watch")
    if mount is not None:
        m = np.asarray(mount, dtype=float) if _is_matrix(mount) else None
        if m is None or not np.allclose(m @ m.T, np.eye(3), atol=1e-3) or np.linalg.det(m) < 0:
            out.add(meta_path, "sensor_to_watch", f"{_show(mount)} is not a 3x3 rotation matrix",
                    "give rows of a proper rotation (det +1) taking sensor axes to watch axes, or drop the key")
    align = meta.get("align", "offsets")
    if align not in ("offsets", "stretch"):
        out.add(meta_path, "align", f"{_show(align)} is unknown", "use 'offsets' or 'stretch'")
    rv_kind = meta.get("rotation_vector_kind", "rotation_vector")
    if rv_kind not in ("rotation_vector", "game_rotation_vector"):
        out.add(meta_path, "rotation_vector_kind", f"{_show(rv_kind)} is not a rotation-vector kind",
                "declare \"rotation_vector\" (Android TYPE_ROTATION_VECTOR, magnetometer heading) or "
                "\"game_rotation_vector\" (TYPE_GAME_ROTATION_VECTOR, no magnetometer), or drop the key")
    for key in ("user", "session", "gesture"):
        if meta.get(key) is not None and not isinstance(meta[key], str):
            wrong(key, meta[key], "a string (or null)", f"write e.g. \"{key}\": \"alice\"" if key == "user"
                  else f"write \"{key}\" as a string, or drop it")
    rep = meta.get("repetition")
    if rep is not None and not (isinstance(rep, int) and not isinstance(rep, bool) and rep >= 0):
        wrong("repetition", rep, "an integer >= 0 (or null)", "write e.g. \"repetition\": 0")
    extras = meta.get("meta", {})
    if not isinstance(extras, dict):
        wrong("meta", extras, "an object", "write \"meta\": {\"watch\": \"...\"}, or drop the key")
    else:
        bad = _non_finite(extras, "meta")
        if bad is not None:
            out.add(meta_path, bad, "holds NaN or inf, which result files (strict JSON) cannot store",
                    "write a finite number, or null")
    return time_unit, units


def inspect_recording(folder: str | Path, checks: Checks = Checks()) -> Recording:
    """Read a recording folder, collecting every problem instead of raising."""
    folder = Path(folder)
    out = _Collector()
    rec = Recording(folder=folder, meta={})
    bad = folder_problem(folder, "give the path of a recording folder (it holds meta.json)")
    if bad is not None:
        out.add(folder, "folder", *bad)
        rec.problems = out.problems
        return rec
    meta_path = folder / "meta.json"
    meta = _read_meta(meta_path, out)
    if meta is None:
        rec.problems = out.problems
        return rec
    rec.meta = meta
    time_unit, units = _inspect_meta(meta, meta_path, out)

    present = _present_streams(folder, out)
    raw = "accel" in present and "gyro" in present
    fused = "linear_accel" in present and "rotation_vector" in present
    if not raw and not fused:
        have = ", ".join(present) or "none"
        out.add(folder, "streams", f"needs accel.csv + gyro.csv or linear_accel.csv + rotation_vector.csv "
                f"(found: {have})", "add the missing stream file(s)")
    for name in present:
        path = folder / f"{name}.csv"
        unit = units.get(name)
        if unit is None and name == "rotation_vector":
            unit = "quat_xyzw"
        if not isinstance(unit, str) or unit not in UNITS[name]:
            out.add(meta_path, f"units.{name}", f"is {unit!r}" if unit is not None else "is not declared",
                    f"declare one of {', '.join(UNITS[name])}")
            continue
        got = _read_csv(path, list(COLUMNS[name]), out, TIME_UNITS[time_unit], checks)
        if got is None:
            continue
        t, data = got
        data = data * UNITS[name][unit]
        n_before = len(out.errors)
        _rate_check(t, time_unit, path, out)
        _magnitude_check(name, unit, data, path, out)
        if len(out.errors) > n_before:
            continue
        rec.streams[name] = SensorStream(name, t, data, SI_UNIT[name])
    if "mag" not in present:
        out.add(folder, "mag.csv", "no magnetometer stream", "fine for gyro/accel-only estimators; those "
                "that need a magnetometer will refuse this trace", severity="warning")

    _inspect_skeleton(rec, meta, meta_path, out, time_unit, checks)
    _inspect_arm(rec, meta, meta_path, out)
    _plausibility(rec, meta, meta_path, out, checks)
    span = [s.t[-1] - s.t[0] for s in rec.streams.values()]
    if span and min(span) < checks.min_duration_s:
        out.add(folder, "duration", f"the shortest stream spans {min(span):.2f} s", "record at least "
                f"{checks.min_duration_s:.1f} s (the HMM runs at a few Hz and needs several steps)")
    rec.problems = out.problems
    return rec


def _inspect_skeleton(rec: Recording, meta: dict, meta_path: Path, out: _Collector, time_unit: str,
                      checks: Checks) -> None:
    sk_path = rec.folder / "skeleton.csv"
    if not sk_path.is_file():
        return
    desc = meta.get("skeleton")
    if not isinstance(desc, dict):
        out.add(meta_path, "skeleton", "skeleton.csv exists but meta.json does not describe it",
                "add \"skeleton\": {\"frame\": \"camera\", \"up_axis\": \"y\", \"unit\": \"m\", \"joints\": {...}}")
        return
    if desc.get("frame") not in ("camera", "world"):
        out.add(meta_path, "skeleton.frame", f"is {desc.get('frame')!r}", "set 'camera' or 'world'")
    up = desc.get("up_axis", "z")
    if not isinstance(up, str) or up.lstrip("+-") not in ("x", "y", "z"):
        out.add(meta_path, "skeleton.up_axis", f"is {up!r}", "set 'x', 'y' or 'z' (optionally with '-')")
        return
    unit = desc.get("unit", "m")
    scale = {"m": 1.0, "cm": 0.01, "mm": 0.001}.get(unit) if isinstance(unit, str) else None
    if scale is None:
        out.add(meta_path, "skeleton.unit", f"is {unit!r}", "use m, cm or mm")
        return
    joints = desc.get("joints", {role: role for role in SKELETON_ROLES})
    if not isinstance(joints, dict) or not all(isinstance(v, str) for v in joints.values()):
        out.add(meta_path, "skeleton.joints", "is not an object of joint names",
                "write {\"left_shoulder\": \"ShoulderLeft\", ...} (docs/recording_format.md)")
        return
    wrist = meta.get("wrist", "left")
    side = "left" if wrist != "right" else "right"
    needed = ["left_shoulder", "right_shoulder", "spine_low", "spine_high", f"{side}_elbow", f"{side}_wrist"]
    missing = [r for r in needed if r not in joints]
    if missing:
        out.add(meta_path, "skeleton.joints", f"does not map the role(s) {', '.join(missing)}",
                "map every role to a joint name of skeleton.csv (docs/recording_format.md)")
        return
    cols = [f"{joints[r]}_{a}" for r in needed for a in "xyz"]
    has_quat = False
    try:
        with sk_path.open(newline="", encoding="utf-8") as fh:
            header = [h.strip() for h in next(csv.reader(fh), [])]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        out.add(sk_path, "file", f"cannot be read as CSV text ({exc})", "write a UTF-8 CSV file")
        return
    if all(q in header for q in WATCH_QUAT):
        cols += list(WATCH_QUAT)
        has_quat = True
    # The other arm, when mapped and in the file, is read for the plausibility checks only (is
    # the watch on the declared wrist?); it is optional, so its absence is no problem.
    other = "right" if side == "left" else "left"
    extra = [f"{other}_elbow", f"{other}_wrist"]
    if not all(r in joints and f"{joints[r]}_{a}" in header for r in extra for a in "xyz"):
        extra = []
    cols += [f"{joints[r]}_{a}" for r in extra for a in "xyz"]
    got = _read_csv(sk_path, cols, out, TIME_UNITS[time_unit], checks)
    if got is None:
        return
    t, data = got
    rec.skeleton_t = t
    to_z = world_to_ecs(str(up))
    for k, role in enumerate(needed):
        rec.skeleton[role] = (data[:, 3 * k:3 * k + 3] * scale) @ to_z.T
    k0 = 3 * len(needed) + (4 if has_quat else 0)
    for k, role in enumerate(extra):
        rec.skeleton[role] = (data[:, k0 + 3 * k:k0 + 3 * k + 3] * scale) @ to_z.T
    if has_quat:
        q = data[:, 3 * len(needed):3 * len(needed) + 4]
        if np.any(np.abs(np.linalg.norm(q, axis=1) - 1) > 0.05):
            out.add(sk_path, "watch_q*", "watch quaternions are not unit length", "write unit quaternions x,y,z,w")
            return
        r = to_z @ quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))
        rec.skeleton["watch_rotation"] = r
    for a, b in (("left_shoulder", "right_shoulder"), ("spine_low", "spine_high"),
                 (f"{side}_elbow", f"{side}_wrist")):
        d = np.linalg.norm(rec.skeleton[a] - rec.skeleton[b], axis=1)
        if np.any(d < 1e-6):
            out.add(sk_path, f"{joints[a]}/{joints[b]}", f"the joints coincide in {int(np.sum(d < 1e-6))} frames",
                    "check the joint mapping in meta.json and drop untracked frames")
            rec.skeleton = {}
            return


def _inspect_arm(rec: Recording, meta: dict, meta_path: Path, out: _Collector) -> None:
    arm = meta.get("arm")
    if arm is None:
        if not rec.skeleton:
            out.add(meta_path, "arm", "no arm lengths and no skeleton to measure them",
                    "add \"arm\": {\"upper_arm_m\": 0.30, \"forearm_m\": 0.26} (measured on the user)")
        return
    if not isinstance(arm, dict):
        out.add(meta_path, "arm", "is not an object", "write {\"upper_arm_m\": ..., \"forearm_m\": ...}")
        return
    for key, (lo, hi) in (("upper_arm_m", PLAUSIBLE_UPPER_ARM_M), ("forearm_m", PLAUSIBLE_FOREARM_M)):
        value = arm.get(key)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            out.add(meta_path, f"arm.{key}", f"is {value!r}", "give the length in metres")
        elif not lo <= value <= hi:
            out.add(meta_path, f"arm.{key}", f"{value!r} m is not a plausible adult length ({lo}-{hi} m)",
                    "give metres (not cm or mm)")


# ---------------------------------------------------------------------------------------------
# Plausibility: checks that compare the files with each other (docs/bad_input.md)
# ---------------------------------------------------------------------------------------------


class RecordingWarning(UserWarning):
    """A recording that loads but looks wrong; the text is '<where>: field ...: <problem>. Fix: ...'."""


@dataclass(frozen=True)
class Plausibility:
    """Thresholds of the plausibility checks, chosen on real data (docs/bad_input.md, 'Plausibility
    checks'): no error on 335 UTD-MHAD Kinect trials and 27 motion-capture clips, and only the
    lean warning, on 4 clips whose actor really stoops."""

    bone_warn_ratio: float = 1.33
    """Warn when a skeleton bone and the declared arm length differ by more than this factor.
    Kinect v1 joint centres sit inside the limb: its upper arms measure 0.23-0.29 m where a tape
    typically gives 0.30-0.36 m, so a correct recording can be 25 % off; beyond that, check it."""
    bone_error_ratio: float = 2.0
    """Refuse a factor beyond this (no skeleton is that far from the limb; a wrong joint, unit or
    user is). Factors within 2x of 10, 100 or 1000 name the skeleton unit that fits."""
    lean_warn_deg: float = 15.0
    """Warn when the median torso lean (spine vs world up) exceeds this: a tilted camera or a
    stooping user (UTD-MHAD medians 2.0-11.3 deg; motion-capture clips up to 32 deg, bending)."""
    lean_error_deg: float = 45.0
    """Refuse a median lean beyond this: the declared skeleton.up_axis is not up."""
    mirror_margin: float = 0.30
    """A mirrored skeleton: the arm's poses with forward and backward exchanged fit the range of
    motion (15 deg margin) in this larger a fraction of the frames than the poses as given (real
    data: at most +0.01 on 335 UTD-MHAD trials, -0.26 on the motion-capture clips; their mirror
    images: at least +0.3 on 92 % and 96 % of them)."""
    wrist_corr_margin: float = 0.40
    """Watch on the other wrist: the gyro's cross-forearm rate correlates with the other arm's
    forearm rate by this much more than with the declared arm's (UTD-MHAD: at most 0.25)."""
    wrist_corr_min: float = 0.60
    """... and with the other arm at least this well."""
    wrist_min_rate_std: float = 0.2
    """... and the other forearm's rate varies by at least this much (std, rad/s): an arm that
    hardly moves tells nothing about where the watch was."""
    clip_fraction: float = 0.995
    """Samples at this fraction of the sensor range or more count as clipped (saturated)."""
    clip_min_samples: int = 3
    """Warn about clipping from this many such samples: a saturated sensor holds its limit over
    a flat top, while one sample near the limit is a peak that fitted (a motion-capture clip's
    synthesised gyro peaks once at 1994 deg/s)."""
    range_margin: float = 0.05
    """Samples beyond the range by more than this fraction are refused (calibration can push a
    saturated reading slightly beyond the nominal range; 1e30 is a corrupt sample)."""


PLAUSIBILITY = Plausibility()

DEFAULT_RANGES = {"accel": 16.0, "gyro": 2000.0, "mag": 4900.0}
"""Full-scale ranges assumed when meta.json has no 'ranges': watch IMUs are +-16 g and
+-2000 deg/s, magnetometers +-4900 uT (AK09916/AK09918 class)."""
RANGE_UNITS = {"accel": ("g", G), "gyro": ("deg/s", math.pi / 180.0), "mag": ("uT", 1.0)}
"""Unit of each 'ranges' entry and its factor to SI; linear_accel shares the accelerometer's."""
_RANGE_OF = {"accel": "accel", "linear_accel": "accel", "gyro": "gyro", "mag": "mag"}


def _plausibility(rec: Recording, meta: dict, meta_path: Path, out: _Collector, checks: Checks,
                  lim: Plausibility = PLAUSIBILITY) -> None:
    """Checks between files: sensor ranges, time overlap, skeleton vs arm, up axis, shoulders,
    mirroring, the worn wrist. Each needs the pieces it compares and is skipped without them."""
    _range_check(rec, meta, meta_path, out, lim)
    _overlap_check(rec, out, checks)
    if not rec.skeleton or not isinstance(meta.get("skeleton"), dict):
        return
    side = "right" if meta.get("wrist") == "right" else "left"
    sk_path = rec.folder / "skeleton.csv"
    swapped = _shoulder_check(rec, side, meta_path, out)
    if not swapped:
        _bone_check(rec, meta, side, meta_path, out, lim)
    upright = _lean_check(rec, meta, sk_path, meta_path, out, lim)
    if upright and not swapped:
        _mirror_check(rec, side, meta_path, out, lim)
    _wrist_check(rec, meta, side, meta_path, out, lim)


def _range_check(rec: Recording, meta: dict, meta_path: Path, out: _Collector, lim: Plausibility) -> None:
    """Every sample within the sensor's full-scale range (medians catch units, not single samples).

    Beyond the range (by more than the margin) is an error naming the first line: a corrupt sample
    (1e30) would otherwise pass, and 1e300 overflows later. At the range is clipping: counted and
    warned about, since a saturated accelerometer under-reads fast gestures.
    """
    ranges = dict(DEFAULT_RANGES)
    given = meta.get("ranges")
    declared: set[str] = set()
    if given is not None:
        if not isinstance(given, dict):
            out.add(meta_path, "ranges", "is not an object",
                    "write e.g. \"ranges\": {\"accel\": 16, \"gyro\": 2000, \"mag\": 4900} (g, deg/s, uT)")
            return
        for key, value in given.items():
            if key not in DEFAULT_RANGES:
                out.add(meta_path, f"ranges.{key}", "is not a sensor with a range",
                        f"use {', '.join(DEFAULT_RANGES)}")
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                out.add(meta_path, f"ranges.{key}", f"is {value!r}",
                        f"give the full-scale range as a positive number in {RANGE_UNITS[key][0]}")
            else:
                ranges[key] = float(value)
                declared.add(key)
    for name in list(rec.streams):
        if name not in _RANGE_OF:
            continue
        s = rec.streams[name]
        key = _RANGE_OF[name]
        unit, factor = RANGE_UNITS[key]
        limit = ranges[key] * factor
        how = "declared in meta.json 'ranges'" if key in declared else "assumed; meta.json has no 'ranges'"
        path = rec.folder / f"{name}.csv"
        a = np.abs(s.data)
        beyond = np.flatnonzero((a > limit * (1.0 + lim.range_margin)).any(axis=1))
        if beyond.size:
            i = int(beyond[0])
            col = "xyz"[int(np.argmax(a[i]))]
            out.add(f"{path}:{i + 2}", col, f"{s.data[i, 'xyz'.index(col)] / factor:.4g} {unit} is beyond the "
                    f"sensor's range of +-{ranges[key]:g} {unit} ({how}; {beyond.size} sample(s) beyond it)",
                    f"drop or repair the corrupt samples, or declare the sensor's real range: \"ranges\": "
                    f"{{\"{key}\": <full scale in {unit}>}}")
            del rec.streams[name]
            continue
        clipped = int(np.sum((a >= limit * lim.clip_fraction).any(axis=1)))
        if clipped >= lim.clip_min_samples:
            out.add(path, "ranges." + key, f"{clipped} samples ({100.0 * clipped / len(a):.2g} %) sit at the "
                    f"sensor's range of +-{ranges[key]:g} {unit} ({how}): the sensor clipped",
                    "record with a larger range if the sensor has one (declare it in \"ranges\"), or expect "
                    "larger errors around those samples, whose peaks are cut", severity="warning", loud=True)


def _aligned(rec: Recording) -> tuple[dict[str, SensorStream], np.ndarray | None] | None:
    """_align's streams and skeleton times, or None where they are undefined (no reference stream,
    offsets not numbers, a sync that cannot be estimated: the loader reports those)."""
    if "accel" not in rec.streams and "linear_accel" not in rec.streams:
        return None
    offsets = rec.meta.get("time_offsets_s", {})
    if not isinstance(offsets, dict) or not all(isinstance(v, (int, float)) for v in offsets.values()):
        return None
    if rec.meta.get("sync") == "auto" or isinstance(rec.meta.get("sync"), dict) and "auto" in rec.meta["sync"]:
        # The estimate costs seconds and is made by the loader; the checks use the declared
        # alignment, which is what a sync search starts from.
        rec = dataclasses.replace(rec, meta={k: v for k, v in rec.meta.items() if k != "sync"})
    try:
        streams, sk_t, _ = _align(rec)
    except DataError:
        return None
    return streams, sk_t


def _overlap_check(rec: Recording, out: _Collector, checks: Checks) -> None:
    """Every stream and the skeleton overlap the reference (accel) by at least min_duration_s.

    Streams that do not share a time span load with nothing left after the crop to the truth;
    orientation filters then fail far from the cause. Each stream is compared with the
    reference; two streams that both overlap it are compared with each other as well.
    """
    aligned = _aligned(rec)
    if aligned is None:
        return
    streams, sk_t = aligned
    ref = "accel" if "accel" in streams else "linear_accel"
    spans = {f"{n}.csv": (float(s.t[0]), float(s.t[-1])) for n, s in streams.items()}
    if sk_t is not None and rec.skeleton:
        spans["skeleton.csv"] = (float(sk_t[0]), float(sk_t[-1]))
    ref_file = f"{ref}.csv"

    def overlap(a, b):
        return min(spans[a][1], spans[b][1]) - max(spans[a][0], spans[b][0])

    def short(a, b):  # a stream shorter than min_duration_s is the duration check's: ask its span
        need = min(checks.min_duration_s, spans[a][1] - spans[a][0], spans[b][1] - spans[b][0])
        return overlap(a, b) < need - 1e-6

    def report(a, b):
        (a0, a1), (b0, b1) = spans[a], spans[b]
        ov = overlap(a, b)
        how = "they do not overlap" if ov <= 0 else f"they overlap by only {ov:.2f} s"
        out.add(rec.folder, "time_offsets_s", f"{a} spans {a0:.2f} s to {a1:.2f} s and {b} {b0:.2f} s to {b1:.2f} s "
                f"(after the offsets, from the first {ref_file} sample): {how}, less than min_duration_s = "
                f"{checks.min_duration_s:g} s", "align the clocks with meta.json \"time_offsets_s\" (seconds added "
                "per stream), check \"time_unit\", or use \"align\": \"stretch\" for streams that start and stop "
                "together")

    good = [ref_file]
    for name in spans:
        if name == ref_file:
            continue
        if short(ref_file, name):
            report(ref_file, name)
            continue
        for other in good[1:]:
            if short(other, name):
                report(other, name)
        good.append(name)


def _shoulder_check(rec: Recording, side: str, meta_path: Path, out: _Collector) -> bool:
    """The watch-side elbow must sit nearer its own shoulder than the other one (swapped roles)."""
    other = "right" if side == "left" else "left"
    elbow = rec.skeleton[f"{side}_elbow"]
    d_own = float(np.median(np.linalg.norm(elbow - rec.skeleton[f"{side}_shoulder"], axis=1)))
    d_other = float(np.median(np.linalg.norm(elbow - rec.skeleton[f"{other}_shoulder"], axis=1)))
    if d_own <= d_other:
        return False
    out.add(meta_path, "skeleton.joints", f"the {side} elbow sits a median {d_own:.3f} m from the joint "
            f"mapped as {side}_shoulder but {d_other:.3f} m from {other}_shoulder, so "
            "the shoulder roles are swapped", "swap the joint names of left_shoulder and right_shoulder in "
            "\"skeleton\": {\"joints\": ...}")
    return True


def _bone_check(rec: Recording, meta: dict, side: str, meta_path: Path, out: _Collector,
                lim: Plausibility) -> None:
    """Skeleton bone lengths against the declared arm lengths (or plausible adult ones)."""
    sk = rec.skeleton
    desc = meta["skeleton"]
    unit = desc.get("unit", "m")
    scale = {"m": 1.0, "cm": 0.01, "mm": 0.001}[unit]
    bones = {"upper_arm_m": median_bone_length(sk[f"{side}_shoulder"], sk[f"{side}_elbow"])[0],
             "forearm_m": median_bone_length(sk[f"{side}_elbow"], sk[f"{side}_wrist"])[0]}
    if not all(math.isfinite(b) and b > 0 for b in bones.values()):
        return  # coinciding or non-finite joints: no ratio to take (the truth cannot be built either)
    arm = meta.get("arm")
    limits = {"upper_arm_m": PLAUSIBLE_UPPER_ARM_M, "forearm_m": PLAUSIBLE_FOREARM_M}
    if isinstance(arm, dict) and all(isinstance(arm.get(k), (int, float)) and math.isfinite(arm[k])
                                     and limits[k][0] <= arm[k] <= limits[k][1] for k in bones):
        ref = {k: float(arm[k]) for k in bones}
        against = "declared in meta.json 'arm'"
    elif arm is None:
        # No arm lengths: the skeleton's become the trace's; they must be an adult's.
        if all(limits[k][0] <= bones[k] <= limits[k][1] for k in bones):
            return
        ref = {k: 0.5 * (limits[k][0] + limits[k][1]) for k in bones}
        against = "a typical adult's (meta.json has no 'arm')"
    else:
        return  # an invalid 'arm' is reported by _inspect_arm
    ratio = {k: bones[k] / ref[k] for k in bones}
    text = ", ".join(f"{k[:-2].replace('_', ' ')} {bones[k]:.3g} m vs {ref[k]:.3g} m" for k in bones)
    power = {k: round(math.log10(r)) for k, r in ratio.items()}
    near = all(abs(math.log10(r) - power[k]) < math.log10(2.0) for k, r in ratio.items())
    p = power["upper_arm_m"]
    if near and p != 0 and power["forearm_m"] == p:
        real = {1.0: "m", 0.01: "cm", 0.001: "mm"}.get(round(scale * 10.0 ** -p, 12))
        fix = (f"declare the skeleton's real unit: \"skeleton\": {{\"unit\": \"{real}\"}}" if real else
               "convert the skeleton to m, cm or mm and declare that unit")
        out.add(meta_path, "skeleton.unit", f"with unit '{unit}' the skeleton's median bones are 10^{p} times "
                f"the arm lengths {against} ({text})", fix)
        return
    if arm is None:
        out.add(meta_path, "skeleton.unit", f"the skeleton's median bones are no adult's ({text})",
                "check the skeleton's unit and its joint mapping, or give \"arm\" in meta.json")
        return
    worst = max(bones, key=lambda k: max(ratio[k], 1.0 / ratio[k]))
    factor = max(ratio[worst], 1.0 / ratio[worst])
    if factor <= lim.bone_warn_ratio:
        return
    field_ = f"arm.{worst}"
    problem = (f"the skeleton's median bones differ from the arm lengths {against} by a factor "
               f"{factor:.2f} ({text})")
    fix = ("check the arm lengths (metres, measured on this user), the skeleton's unit and its joint mapping "
           "(a Kinect's bones read up to 25 % short)")
    if factor > lim.bone_error_ratio:
        out.add(meta_path, field_, problem, fix)
    else:
        out.add(meta_path, field_, problem, fix, severity="warning", loud=True)


def _lean_check(rec: Recording, meta: dict, sk_path: Path, meta_path: Path, out: _Collector,
                lim: Plausibility) -> bool:
    """The torso must be upright in the declared up axis; False if it is not (an error)."""
    sk = rec.skeleton
    try:
        tf = torso_frame(sk["left_shoulder"], sk["right_shoulder"], sk["spine_low"], sk["spine_high"], str(sk_path))
    except DataError as exc:
        out.add(exc.where, exc.field, exc.problem + " (is skeleton.up_axis right? the shoulder line must not be "
                "vertical)", exc.fix)
        return False
    lean = float(np.median(tf["lean_deg"]))
    up = str(meta["skeleton"].get("up_axis", "z"))
    if lean > lim.lean_error_deg:
        spine = np.median(sk["spine_high"] - sk["spine_low"], axis=0)
        real = axis_name(world_to_ecs(up).T @ spine)
        out.add(meta_path, "skeleton.up_axis", f"with up_axis '{up}' the torso leans a median {lean:.0f} deg from "
                f"vertical; the spine points along the file's '{real}' axis",
                f"declare \"skeleton\": {{\"up_axis\": \"{real}\"}}" if real != up else
                "rotate the skeleton into a frame with a vertical axis, then declare it")
        return False
    if lean > lim.lean_warn_deg:
        out.add(meta_path, "skeleton.up_axis", f"the torso leans a median {lean:.0f} deg from the declared up "
                f"axis '{up}' (a tilted camera, or a stooping user); the torso frame takes the body as "
                "upright, so ground truth carries the tilt", "level the camera, or rotate the skeleton into "
                "a level world frame (\"frame\": \"world\") before saving", severity="warning", loud=True)
    return True


def _mirror_check(rec: Recording, side: str, meta_path: Path, out: _Collector, lim: Plausibility) -> None:
    """The arm's poses must fit the range of motion better as given than mirrored front to back.

    Mirroring (a reflected camera frame, every left/right name swapped) is invisible to the torso
    frame, which follows the shoulder names; it shows in the arm: the elbow then bends backward.
    """
    sk = rec.skeleton
    if side == "right":  # as a left arm, the way _truth builds it
        m = {k: sk[k] @ S_MIRROR for k in ("left_shoulder", "right_shoulder", "spine_low", "spine_high",
                                             "right_elbow", "right_wrist")}
        ls, rs, el, wr = m["right_shoulder"], m["left_shoulder"], m["right_elbow"], m["right_wrist"]
        lo, hi = m["spine_low"], m["spine_high"]
    else:
        ls, rs, el, wr = sk["left_shoulder"], sk["right_shoulder"], sk["left_elbow"], sk["left_wrist"]
        lo, hi = sk["spine_low"], sk["spine_high"]
    try:
        tf = torso_frame(ls, rs, lo, hi)
    except DataError:
        return  # reported by _lean_check
    elbow = to_tcs(el, tf["origin"], tf["r_world_from_tcs"])
    wrist = to_tcs(wr, tf["origin"], tf["r_world_from_tcs"])
    flip = np.array([-1.0, 1.0, 1.0])
    as_given = in_range_of_motion_fraction(elbow, wrist)
    mirrored = in_range_of_motion_fraction(elbow * flip, wrist * flip)
    if mirrored - as_given >= lim.mirror_margin:
        out.add(meta_path, "skeleton.frame", f"the {side} arm's poses fit the range of motion in "
                f"{100 * as_given:.0f} % of the frames, their front-back mirror image in {100 * mirrored:.0f} %: "
                "the skeleton is mirrored (a reflected camera frame, or every left/right joint name swapped)",
                "convert the coordinates with a rotation (never negate a single axis), or swap every "
                "left_*/right_* name in skeleton.joints")


def _wrist_check(rec: Recording, meta: dict, side: str, meta_path: Path, out: _Collector,
                 lim: Plausibility) -> None:
    """The watch's gyroscope must follow the declared arm's forearm, not the other arm's.

    For a rigid forearm along watch x, the gyro's components across the forearm have the
    magnitude of the forearm direction's rate of change, |du/dt| = |w_y, w_z|, which the
    skeleton gives for both arms without any watch orientation; both are smoothed over 0.2 s
    (Kinect jitter) and correlated.
    """
    other = "right" if side == "left" else "left"
    sk = rec.skeleton
    aligned = _aligned(rec)
    if "gyro" not in rec.streams or f"{other}_elbow" not in sk or aligned is None or aligned[1] is None:
        return
    streams, sk_t = aligned
    g = streams["gyro"]
    mount = meta.get("sensor_to_watch")
    if mount is not None and not _is_matrix(mount):
        return  # reported by inspect_recording
    w = g.data @ np.asarray(mount, float).T if mount is not None else g.data
    inside = (g.t >= sk_t[0]) & (g.t <= sk_t[-1])
    if inside.sum() < 20:
        return
    t = g.t[inside]
    k = max(1, int(round(0.2 * len(g.t) / max(g.t[-1] - g.t[0], 1e-9))))

    def smooth(x):
        kk = min(k, len(x))
        return np.convolve(x, np.ones(kk) / kk, mode="same")

    measured = smooth(np.linalg.norm(w[:, 1:], axis=1))[inside]
    corr, spread = {}, {}
    for arm in (side, other):
        u = sk[f"{arm}_wrist"] - sk[f"{arm}_elbow"]
        u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        ui = np.stack([np.interp(t, sk_t, u[:, i]) for i in range(3)], axis=1)
        ui /= np.maximum(np.linalg.norm(ui, axis=1, keepdims=True), 1e-9)
        rate = smooth(np.linalg.norm(np.gradient(ui, t, axis=0), axis=1))
        spread[arm] = float(np.std(rate))
        ok = spread[arm] > 1e-6 and np.std(measured) > 1e-6
        corr[arm] = float(np.corrcoef(measured, rate)[0, 1]) if ok else 0.0
    if (spread[other] > lim.wrist_min_rate_std and corr[other] >= lim.wrist_corr_min
            and corr[other] - corr[side] >= lim.wrist_corr_margin):
        out.add(meta_path, "wrist", f"is '{side}', but the gyroscope follows the {other} forearm (correlation "
                f"{corr[other]:.2f}) rather than the {side} one ({corr[side]:.2f})",
                f"set \"wrist\": \"{other}\" if the watch was on that arm, or check the elbow/wrist names in "
                "skeleton.joints")


# ---------------------------------------------------------------------------------------------
# Building a Trace
# ---------------------------------------------------------------------------------------------


def _align(rec: Recording) -> tuple[dict[str, SensorStream], np.ndarray | None, dict[str, Any]]:
    """Apply the time offsets or the start/end stretch; times from the IMU reference start.

    meta.json "sync" (armtrak_bench/datasets/sync.py) maps the skeleton's clock instead: "auto" estimates
    the mapping from the motion, {"offset_s": .., "rate": ..} gives it; the third value is what
    goes into trace.meta about it."""
    meta = rec.meta
    offsets = meta.get("time_offsets_s", {})
    ref_name = "accel" if "accel" in rec.streams else "linear_accel"
    ref = rec.streams[ref_name]
    t_ref0, t_ref1 = float(ref.t[0]) + offsets.get(ref_name, 0.0), float(ref.t[-1]) + offsets.get(ref_name, 0.0)

    def shift(name: str, t: np.ndarray) -> np.ndarray:
        if meta.get("align", "offsets") == "stretch":
            # Clocks that run at different speeds over the same span: map [first, last] onto the
            # reference's [first, last] linearly (UTD-MHAD: Kinect and IMU start and stop together).
            return t_ref0 + (t - t[0]) * (t_ref1 - t_ref0) / (t[-1] - t[0])
        return t + offsets.get(name, 0.0)

    streams = {n: SensorStream(s.name, shift(n, s.t) - t_ref0, s.data, s.unit) for n, s in rec.streams.items()}
    sk_t = None if rec.skeleton_t is None else shift("skeleton", rec.skeleton_t) - t_ref0
    sync_info: dict[str, Any] = {}
    if meta.get("sync") is not None and rec.skeleton_t is not None:
        from armtrak_bench.datasets.sync import resolve_for_recording, trace_meta

        mapping = resolve_for_recording(rec, streams)
        sk_t = mapping.to_watch(rec.skeleton_t - rec.skeleton_t[0])
        sync_info = trace_meta(mapping)
    return streams, sk_t, sync_info


def _mirror_stream(s: SensorStream) -> SensorStream:
    if s.name == "gyro":
        data = mirror_angular_rate(s.data)
    elif s.name == "rotation_vector":
        data = matrix_to_quat(mirror_rotation_y(quat_to_matrix(s.data)))
    else:
        data = mirror_specific_force(s.data)
    return SensorStream(s.name, s.t, data, s.unit)


def _from_fused(lin: SensorStream, rv: SensorStream) -> tuple[SensorStream, SensorStream]:
    """Raw-like accel and gyro from Android fused streams, for estimators that read raw ones.

    Android's linear acceleration is in the device frame with gravity removed, and its rotation
    vector maps device to earth (z up), so the specific force is f = lin + R^T (0, 0, g); the body
    rate follows from consecutive rotations as in imu.py (w_k = log(R_k^T R_{k+1}) / dt).
    """
    r = Slerp(rv.t, Rotation.from_quat(rv.data))(np.clip(lin.t, rv.t[0], rv.t[-1]))
    up = r.inv().apply(np.array([0.0, 0.0, G]))
    accel = SensorStream("accel", lin.t, lin.data + up, "m/s^2")
    rel = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(lin.t)[:, None]
    gyro = SensorStream("gyro", lin.t, np.vstack([rel, rel[-1:]]), "rad/s")
    return accel, gyro


TRUTH_ORIENTATIONS = ("skeleton", "gyro_anchored", "fused")
"""How the truth orientation is built when the skeleton has no watch quaternion (docs/recording_format.md):
skeleton = TRIAD of the skeleton forearm and the low-passed accelerometer (jittery: it turns as
fast as the skeleton jitters); gyro_anchored = the integrated gyroscope anchored to the skeleton
forearm and the accelerometer's gravity over a sliding window (orientation.anchored_rotations);
fused = the recording's rotation vector, turned once onto the skeleton forearm and gravity."""
DEFAULT_TRUTH_ORIENTATION = "gyro_anchored"
"""Chosen by measurement on UTD-MHAD (docs/sensor_pipeline.md, "Ground-truth orientation")."""
TRUTH_WINDOW_S = 1.0
"""Std of the anchoring window of gyro_anchored, s: gyro drift inside it stays small, and it
averages about 40 Kinect frames of forearm jitter."""


def check_truth_orientation(value: Any, where: str) -> str:
    if value not in TRUTH_ORIENTATIONS:
        raise ConfigError(where, "truth_orientation", f"{value!r} is not one of {TRUTH_ORIENTATIONS}",
                          "set dataset.truth_orientation=gyro_anchored, skeleton or fused")
    return value


def _anchored_truth(mode: str, sk: dict, side: str, sk_t: np.ndarray, t: np.ndarray, yaw: np.ndarray,
                    f_watch: np.ndarray, gyro: SensorStream | None, rv: SensorStream | None,
                    where: str) -> np.ndarray:
    """R_watch in TCS from the gyro (or the fused rotation vector) anchored to the skeleton."""
    from armtrak_bench.orientation.sources import anchored_rotations, estimate_stream_delay, integrate_gyro

    fore = sk[f"{side}_wrist"] - sk[f"{side}_elbow"]
    x_world = np.stack([np.interp(t, sk_t, fore[:, k]) for k in range(3)], axis=1)
    x_world /= np.linalg.norm(x_world, axis=1, keepdims=True)
    if mode == "gyro_anchored":
        if gyro is None:
            raise DataError(where, "truth_orientation", "gyro_anchored needs a gyroscope stream",
                            "set dataset.truth_orientation=skeleton")
        w = np.stack([np.interp(t, gyro.t, gyro.data[:, k]) for k in range(3)], axis=1)
        base, window = integrate_gyro(t, w, rule="trapezoid"), TRUTH_WINDOW_S
    else:
        if rv is None:
            raise DataError(where, "truth_orientation", "fused needs a rotation_vector stream",
                            "set dataset.truth_orientation=gyro_anchored or skeleton")
        rot = Rotation.from_quat(rv.data)
        # The OS's fusion lags the raw sensors: read it later by its delay against the gyro.
        d = 0.0 if gyro is None else estimate_stream_delay(rv.t, rot, gyro.t, gyro.data, 0.2)
        base = Slerp(rv.t, rot)(np.clip(t + d, rv.t[0], rv.t[-1])).as_matrix()
        window = np.inf  # one rotation from the fused earth frame to the skeleton's world
    r_world = anchored_rotations(t, base, x_world, f_watch, window)
    return matrix_to_quat(rot_z(-yaw) @ r_world)


def _truth(rec: Recording, sk_t: np.ndarray, t_imu: np.ndarray, accel: SensorStream | None,
           mirrored: bool, gyro: SensorStream | None = None, rv: SensorStream | None = None,
           truth_orientation: str = DEFAULT_TRUTH_ORIENTATION) -> tuple[GroundTruth, dict[str, Any]]:
    side = "right" if mirrored else "left"
    sk = {k: v.copy() for k, v in rec.skeleton.items()}
    if mirrored:
        for k in list(sk):
            sk[k] = S_MIRROR @ sk[k] @ S_MIRROR if k == "watch_rotation" else sk[k] @ S_MIRROR
        sk["left_shoulder"], sk["right_shoulder"] = sk["right_shoulder"], sk["left_shoulder"]
    where = str(rec.folder / "skeleton.csv")
    tf = torso_frame(sk["left_shoulder"], sk["right_shoulder"], sk["spine_low"], sk["spine_high"], where)
    elbow = to_tcs(sk[f"{side}_elbow"], tf["origin"], tf["r_world_from_tcs"])
    wrist = to_tcs(sk[f"{side}_wrist"], tf["origin"], tf["r_world_from_tcs"])
    inside = (t_imu >= sk_t[0]) & (t_imu <= sk_t[-1])
    t = t_imu[inside]

    def lin(x):
        return np.stack([np.interp(t, sk_t, x[:, k]) for k in range(x.shape[1])], axis=1)

    elbow_i, wrist_i = lin(elbow), lin(wrist)
    yaw_i = np.interp(t, sk_t, tf["yaw"])
    info: dict[str, Any] = {"torso_lean_deg_p95": float(np.percentile(tf["lean_deg"], 95))}
    if "watch_rotation" in sk:
        r_tcs = np.einsum("fji,fjk->fik", tf["r_world_from_tcs"], sk["watch_rotation"])
        quat = Slerp(sk_t, Rotation.from_matrix(r_tcs))(t).as_quat()
        info["truth_orientation"] = "recorded"
    else:
        quat = _triad_truth(elbow_i, wrist_i, accel, t)
        info["truth_orientation"] = "triad_skeleton_forearm_and_accel_gravity"
        if truth_orientation != "skeleton":
            f_watch = np.stack([np.interp(t, accel.t, accel.data[:, k]) for k in range(3)], axis=1)
            quat = _anchored_truth(truth_orientation, sk, side, sk_t, t, np.interp(t, sk_t, tf["yaw"]),
                                   f_watch, gyro, rv, where)
            info["truth_orientation"] = f"{truth_orientation}_to_skeleton_forearm_and_accel_gravity"
    return GroundTruth(t=t, elbow=elbow_i, wrist=wrist_i, quat_watch=quat, yaw=yaw_i), info


def _triad_truth(elbow: np.ndarray, wrist: np.ndarray, accel: SensorStream | None, t: np.ndarray) -> np.ndarray:
    """R_watch in TCS where the skeleton has no forearm twist (Kinect): TRIAD of two directions.

    Known in TCS: the forearm (watch x) from the skeleton, and 'up' from the torso frame. Known in
    the watch frame: x = (1, 0, 0) and 'up' = the low-passed accelerometer (a watch reads +g up).
    The twist about the forearm comes from the accelerometer, so this truth is only as good as the
    gravity estimate (poor during fast motion and undefined with the forearm vertical); the meta
    key 'truth_orientation' says so, and estimators must not be scored on it.
    """
    x_tcs = wrist - elbow
    x_tcs /= np.linalg.norm(x_tcs, axis=1, keepdims=True)
    if accel is None:
        raise DataError("recording", "accel", "no accelerometer to fix the forearm twist",
                        "add watch_qx..qw columns to skeleton.csv, or an accel stream")
    # 0.5 s moving average (gravity dominates); never longer than the stream, or
    # np.convolve(mode='same') returns the kernel's length instead of the data's.
    k = max(1, min(int(round(0.5 * accel.rate_hz)), len(accel.t)))
    kernel = np.ones(k) / k
    f = np.stack([np.convolve(accel.data[:, i], kernel, mode="same") for i in range(3)], axis=1)
    up_w = np.stack([np.interp(t, accel.t, f[:, i]) for i in range(3)], axis=1)
    up_w /= np.linalg.norm(up_w, axis=1, keepdims=True)
    up_t = np.broadcast_to([0.0, 0.0, 1.0], x_tcs.shape)

    def frame(a, b):
        c = np.cross(a, b)
        c /= np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-9)
        return np.stack([a, c, np.cross(a, c)], axis=-1)

    ex = np.broadcast_to([1.0, 0.0, 0.0], x_tcs.shape)
    r = frame(x_tcs, up_t) @ np.swapaxes(frame(ex, up_w), -1, -2)
    return matrix_to_quat(r)


def trace_from_recording(rec: Recording, trace_id: str | None = None, crop_to_truth: bool = True,
                         truth_orientation: str = DEFAULT_TRUTH_ORIENTATION) -> Trace:
    """Build the Trace of an inspected recording (raises the first error if there is one).

    ``truth_orientation`` (TRUTH_ORIENTATIONS) picks the truth orientation's construction when
    the skeleton has no watch quaternion."""
    check_truth_orientation(truth_orientation, f"recording '{rec.folder}'")
    errors = [p for p in rec.problems if p.severity == "error"]
    if errors:
        first = errors[0]
        more = f" ({len(errors) - 1} more; run python -m armtrak_bench.commands.validate on the folder)" if len(errors) > 1 else ""
        raise DataError(first.where, first.field, first.problem + more, first.fix)
    for p in rec.problems:
        if p.loud and p.severity == "warning":
            warnings.warn(str(p), RecordingWarning, stacklevel=2)
    meta = rec.meta
    mirrored = meta["wrist"] == "right"
    streams, sk_t, sync_info = _align(rec)
    if meta.get("calibrate"):
        from armtrak_bench.datasets.calibration import calibrate_streams  # accel scale/bias, gyro bias from still windows

        streams, calib_info = calibrate_streams(streams, meta["calibrate"], str(rec.folder / "meta.json"))
        sync_info = {**sync_info, **calib_info}
    if meta.get("sensor_to_watch") is not None:
        # Mounting first, in the worn wrist's own watch convention; mirroring after.
        m = np.asarray(meta["sensor_to_watch"], dtype=float)
        streams = {n: _to_watch(s, m) for n, s in streams.items()}
    if mirrored:
        streams = {n: _mirror_stream(s) for n, s in streams.items()}
    fused = {n: streams[n] for n in ("linear_accel", "rotation_vector") if n in streams}
    if "accel" in streams and "gyro" in streams:
        accel, gyro = streams["accel"], streams["gyro"]
        derived = False
    else:
        accel, gyro = _from_fused(streams["linear_accel"], streams["rotation_vector"])
        derived = True
    mag = streams.get("mag")
    truth, info = None, {}
    if sk_t is not None and rec.skeleton:
        truth, info = _truth(rec, sk_t, accel.t, accel, mirrored, gyro, fused.get("rotation_vector"),
                             truth_orientation)
        if truth.t.size < 2:
            raise DataError(str(rec.folder), "time_offsets_s", "the skeleton and the IMU do not overlap in time",
                            "fix the time offsets (or use \"align\": \"stretch\")")
        if crop_to_truth:
            lo, hi = truth.t[0], truth.t[-1]
            accel, gyro = _crop(accel, lo, hi), _crop(gyro, lo, hi)
            mag = _crop(mag, lo, hi) if mag is not None else None
    arm_meta = meta.get("arm")
    if arm_meta is not None:
        arm = ArmLengths(float(arm_meta["upper_arm_m"]), float(arm_meta["forearm_m"]))
        arm_source = "meta"
    else:
        side = "right" if mirrored else "left"
        lu, _ = median_bone_length(rec.skeleton[f"{side}_shoulder"], rec.skeleton[f"{side}_elbow"])
        lf, _ = median_bone_length(rec.skeleton[f"{side}_elbow"], rec.skeleton[f"{side}_wrist"])
        arm = ArmLengths(lu, lf)
        arm_source = "skeleton_median"
    user_meta = dict(meta.get("meta", {}))
    user_meta.update({"wrist": meta["wrist"], "mirrored": mirrored, "arm_source": arm_source,
                      "imu_from_fused": derived, "align": meta.get("align", "offsets"), **info})
    if "rotation_vector" in fused:  # which Android fusion it is (orientation.FusedOrientation reads it)
        user_meta["rotation_vector_kind"] = meta.get("rotation_vector_kind", "rotation_vector")
    for key in ("user", "session", "gesture", "repetition"):
        if key in meta:
            user_meta[key] = meta[key]
    user_meta.update(sync_info)
    tid = trace_id or meta.get("trace_id") or rec.folder.name
    return Trace(trace_id=tid, arm=arm, accel=accel, gyro=gyro, mag=mag, truth=truth, meta=user_meta, fused=fused)


def _crop(s: SensorStream, lo: float, hi: float) -> SensorStream:
    keep = (s.t >= lo - 1e-9) & (s.t <= hi + 1e-9)
    return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)


def load_recording(folder: str | Path, checks: Checks = Checks(), crop_to_truth: bool = True,
                   truth_orientation: str = DEFAULT_TRUTH_ORIENTATION) -> Trace:
    """One recording folder -> Trace; DataError (file, field, fix) on the first problem."""
    return trace_from_recording(inspect_recording(folder, checks), crop_to_truth=crop_to_truth,
                                truth_orientation=truth_orientation)


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------

# Where write_recording puts the torso joints, in TCS (m): shoulders 36 cm apart, spine below.
_TORSO_TCS = {"left_shoulder": (0.0, 0.0, 0.0), "right_shoulder": (0.0, -0.36, 0.0),
              "spine_low": (-0.02, -0.18, -0.45), "spine_high": (0.0, -0.18, 0.05)}


def _write_csv(path: Path, t: np.ndarray, data: np.ndarray, names: list[str]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["t"] + names)
        for ti, row in zip(t, data):
            w.writerow([repr(float(ti))] + [repr(float(v)) for v in row])


def write_recording(folder: str | Path, trace: Trace) -> Path:
    """Write a (left-wrist) Trace in the recording format; loading it gives the same trace back.

    Streams are written in SI units with full float precision. Ground truth becomes a skeleton in
    a z-up world frame: the torso joints at fixed TCS positions turned by the facing yaw, the
    elbow and wrist, and the watch quaternion in that frame.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    units = {}
    for s in (trace.accel, trace.gyro, trace.mag, *trace.fused.values()):
        if s is None:
            continue
        name = s.name
        cols = list(COLUMNS[name])
        _write_csv(folder / f"{name}.csv", s.t, s.data, cols)
        units[name] = SI_UNIT[name]
    meta: dict[str, Any] = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "trace_id": trace.trace_id,
        "wrist": "left", "time_unit": "s", "units": units, "align": "offsets",
        "time_offsets_s": {}, "arm": {"upper_arm_m": trace.arm.upper_arm, "forearm_m": trace.arm.forearm},
        "meta": {k: v for k, v in trace.meta.items()},
    }
    if "rotation_vector" in trace.fused and "rotation_vector_kind" in trace.meta:
        meta["rotation_vector_kind"] = trace.meta["rotation_vector_kind"]
    if trace.truth is not None:
        tr = trace.truth
        r_yaw = rot_z(tr.yaw)  # (M, 3, 3) world_from_tcs
        cols, blocks = [], []
        for role, p in _TORSO_TCS.items():
            blocks.append(np.einsum("mij,j->mi", r_yaw, np.array(p)))
            cols += [f"{role}_{a}" for a in "xyz"]
        for role, p in (("left_elbow", tr.elbow), ("left_wrist", tr.wrist)):
            blocks.append(np.einsum("mij,mj->mi", r_yaw, p))
            cols += [f"{role}_{a}" for a in "xyz"]
        blocks.append(matrix_to_quat(r_yaw @ quat_to_matrix(tr.quat_watch)))
        cols += list(WATCH_QUAT)
        _write_csv(folder / "skeleton.csv", tr.t, np.hstack(blocks), cols)
        meta["skeleton"] = {"frame": "world", "up_axis": "z", "unit": "m",
                            "joints": {r: r for r in SKELETON_ROLES if r in _TORSO_TCS or r.startswith("left_")}}
    (folder / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True, default=_jsonable), encoding="utf-8")
    return folder


def _jsonable(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


# ---------------------------------------------------------------------------------------------
# The dataset
# ---------------------------------------------------------------------------------------------


def skipped_folders(root: Path) -> list[Path]:
    """Subfolders of a folder of recordings that hold no meta.json (hidden ones aside): they are
    not recordings, so the dataset and the validator skip them, and say so."""
    return [p for p in sorted(root.iterdir()) if p.is_dir() and not p.name.startswith(".")
            and not (p / "meta.json").is_file()]


_WARNED_SKIPPED: set[str] = set()


def _warn_skipped(root: Path) -> None:
    """Name the skipped subfolders once per root and process (the dataset lists folders often)."""
    key = str(root.resolve())
    skipped = skipped_folders(root)
    if skipped and key not in _WARNED_SKIPPED:
        _WARNED_SKIPPED.add(key)
        names = ", ".join(p.name for p in skipped)
        warnings.warn(str(Problem(str(root), "meta.json", f"{len(skipped)} subfolder(s) without meta.json are "
                                  f"skipped: {names}", "add meta.json to the ones that are recordings "
                                  "(docs/recording_format.md)", "warning")), RecordingWarning, stacklevel=3)


@dataclass(frozen=True)
class RecordedDataset(Dataset):
    """Every recording folder under ``path`` (or ``path`` itself if it holds meta.json)."""

    name: ClassVar[str] = "recorded"
    LOADER_VERSION: ClassVar[str] = "1"
    FILES: ClassVar[tuple[str, ...]] = ("meta.json", *(f"{n}.csv" for n in STREAMS), "skeleton.csv")
    """Every file the loader reads in a recording folder (their bytes make the dataset's version)."""

    path: str = ""
    """A recording folder, or a folder of recording folders."""
    max_gap_s: float = 0.1
    """Longest allowed gap between samples, s (see recorded.Checks)."""
    max_jitter: float = 0.25
    """Warn above this interval std / median interval."""
    min_duration_s: float = 2.0
    """Shortest allowed recording, s."""
    crop_to_truth: bool = True
    """Cut the IMU streams to the span of the ground truth (metrics score only where truth exists)."""
    truth_orientation: str = DEFAULT_TRUTH_ORIENTATION
    """Truth orientation where the skeleton has no watch quaternion: gyro_anchored, skeleton
    (the TRIAD of earlier versions) or fused (TRUTH_ORIENTATIONS)."""

    def __post_init__(self):
        where = "dataset 'recorded'"
        check_truth_orientation(self.truth_orientation, where)
        if not self.path:
            raise ConfigError(where, "path", "is empty", "set dataset.path=/path/to/recordings")
        for name in ("max_gap_s", "max_jitter", "min_duration_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(where, name, f"{value!r} is not a positive number", f"set dataset.{name} > 0")

    @property
    def checks(self) -> Checks:
        return Checks(self.max_gap_s, self.max_jitter, self.min_duration_s)

    @property
    def root(self) -> Path:
        return Path(self.path).expanduser()

    def _folders(self) -> dict[str, Path]:
        root = self.root
        bad = folder_problem(root, "set dataset.path to a recording folder")
        if bad is not None:
            problem, fix = bad
            raise DataError(str(root), "path", problem if problem != "does not exist" else "folder does not exist",
                            fix)
        # Anything named meta.json makes a recording folder (a directory or a link loop of that
        # name is then reported by inspect_recording, instead of the folder being skipped).
        # Hidden folders (.git, a converter's .tmp-*) are not recordings.
        if exists_somehow(root / "meta.json"):
            return {root.name: root}
        folders = {p.name: p for p in sorted(root.iterdir())
                   if not p.name.startswith(".") and p.is_dir() and exists_somehow(p / "meta.json")}
        if not folders:
            raise DataError(str(root), "path", "holds no recording (no meta.json in it or its subfolders)",
                            "point dataset.path at recording folders (docs/recording_format.md)")
        _warn_skipped(root)
        return folders

    @cached_property
    def version(self) -> str:
        """Loader and format versions plus a hash of the knobs and of the bytes of every file the
        loader reads (datasets/content_hash.py): results of edited recordings (even with the same
        sizes and mtimes) or of another folder's are never reused; a byte-identical copy keeps them."""
        from armtrak_bench.datasets.content_hash import content_digest

        files = []
        try:
            folders = self._folders()
        except DataError:
            folders = {}  # reported by trace_ids() and load(); the version only needs the files
        for folder in folders.values():
            files += [folder / name for name in self.FILES]
        stamp: list = [content_digest(self.root, files), self.max_gap_s, self.max_jitter, self.min_duration_s,
                       self.crop_to_truth]
        if self.truth_orientation != "skeleton":  # the old construction keeps the old versions
            stamp.append(f"truth-{self.truth_orientation}")
        digest = text_digest(json.dumps(stamp), 12)
        return f"recorded-v{self.LOADER_VERSION}-{FORMAT_VERSION}-{digest}"

    def trace_ids(self) -> list[str]:
        """The recording folders' names. Two folders whose traces would carry one id (meta.json
        'trace_id', else the folder name) are refused: their results would mix under that id."""
        folders = self._folders()
        seen: dict[str, str] = {}
        for name, folder in folders.items():
            tid = name
            try:
                declared = json.loads((folder / "meta.json").read_bytes().decode("utf-8-sig")).get("trace_id")
                if isinstance(declared, str) and declared.strip():
                    tid = declared
            except (OSError, ValueError, RecursionError, AttributeError):
                pass  # a broken meta.json is reported when that recording is loaded
            if tid in seen:
                raise DataError(str(folder / "meta.json"), "trace_id", f"'{tid}' is also the trace id of "
                                f"'{seen[tid]}'", "give every recording its own trace_id (or drop the key: "
                                "the folder name is used)")
            seen[tid] = name
        return list(folders)

    def load(self, trace_id: str) -> Trace:
        folders = self._folders()
        if trace_id not in folders:
            raise DataError(str(self.root), "trace_id", f"'{trace_id}' is not a recording here",
                            f"use one of: {', '.join(folders)}")
        rec = inspect_recording(folders[trace_id], self.checks)
        trace = trace_from_recording(rec, crop_to_truth=self.crop_to_truth,
                                     truth_orientation=self.truth_orientation)
        meta = dict(trace.meta)
        if "dataset" in meta:
            meta["source_dataset"] = meta["dataset"]
        meta["dataset"] = self.name
        meta["dataset_version"] = self.version
        from dataclasses import replace

        return replace(trace, meta=meta)
