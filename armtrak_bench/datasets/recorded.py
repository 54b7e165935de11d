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

import csv
import json
import math
from functools import cached_property
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..arm_model import PLAUSIBLE_FOREARM_M, PLAUSIBLE_UPPER_ARM_M, ArmLengths
from ..errors import ConfigError, DataError
from ..frames import (G, matrix_to_quat, mirror_angular_rate, mirror_rotation_y, mirror_specific_force,
                      quat_to_matrix, rot_z)
from ..skeleton import median_bone_length, to_tcs, torso_frame, world_to_ecs
from ..types import GroundTruth, SensorStream, Trace
from .base import Dataset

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

    def add(self, where, fld, problem, fix, severity="error"):
        self.problems.append(Problem(str(where), fld, problem, fix, severity))

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]


def _read_csv(path: Path, want: list[str], out: _Collector, time_scale: float,
              checks: Checks) -> tuple[np.ndarray, np.ndarray] | None:
    """(t seconds, values) from a CSV with header t,<want...>; problems go to ``out``."""
    if not path.is_file():
        out.add(path, "file", "does not exist", "write the file, or remove the stream from meta.json")
        return None
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        out.add(path, "file", f"cannot be read as CSV text ({exc})", "write a UTF-8 CSV file")
        return None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        out.add(path, "file", "is empty", "write a header line and one line per sample")
        return None
    header = [h.strip() for h in rows[0]]
    columns = ["t"] + want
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
    values = np.empty((len(body), len(columns)))
    for k, row in enumerate(body, start=2):
        if len(row) < len(header):
            out.add(f"{path}:{k}", "row", f"has {len(row)} fields, the header {len(header)}",
                    "the file is truncated or a line is broken: re-export it")
            return None
        try:
            values[k - 2] = [float(row[i]) for i in idx]
        except ValueError:
            bad = next(columns[j] for j, i in enumerate(idx) if not _is_float(row[i]))
            out.add(f"{path}:{k}", bad, f"'{row[idx[columns.index(bad)]]}' is not a number",
                    "write decimal numbers (use 'nan' only for truly missing samples, then interpolate)")
            return None
    bad_rows = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad_rows.size:
        col = columns[int(np.flatnonzero(~np.isfinite(values[bad_rows[0]]))[0])]
        out.add(f"{path}:{bad_rows[0] + 2}", col, f"NaN or inf in {bad_rows.size} rows",
                "drop or interpolate those samples before saving")
        return None
    t = values[:, 0] * time_scale
    d = np.diff(t)
    if np.any(d < 0):
        k = int(np.flatnonzero(d < 0)[0])
        out.add(f"{path}:{k + 3}", "t", f"timestamps go backwards ({t[k + 1]:.6f} s after {t[k]:.6f} s)",
                "sort the samples by time (a clock reset needs a new recording)")
        return None
    if np.any(d == 0):
        k = int(np.flatnonzero(d == 0)[0])
        out.add(f"{path}:{k + 3}", "t", f"duplicated timestamp {t[k]:.6f} s ({int(np.sum(d == 0))} duplicates)",
                "drop the repeated samples (keep the first of each timestamp)")
        return None
    med = float(np.median(d))
    gap_limit = max(checks.max_gap_s, 5 * med)
    if np.any(d > gap_limit):
        k = int(np.argmax(d))
        out.add(f"{path}:{k + 3}", "t", f"gap of {d[k]:.3f} s after t = {t[k]:.3f} s (limit {gap_limit:.3f} s)",
                "split the recording at the gap, or raise the max_gap_s check")
    if np.std(d) > checks.max_jitter * med:
        out.add(path, "t", f"irregular sampling: interval std {np.std(d) * 1e3:.2f} ms vs median "
                f"{med * 1e3:.2f} ms", "check the logger's clock; estimators resample to a fixed rate",
                severity="warning")
    return t, values[:, 1:]


def _is_matrix(value) -> bool:
    return (isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) and len(r) == 3 for r in value)
            and all(isinstance(v, (int, float)) and math.isfinite(v) for r in value for v in r))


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


def inspect_recording(folder: str | Path, checks: Checks = Checks()) -> Recording:
    """Read a recording folder, collecting every problem instead of raising."""
    folder = Path(folder)
    out = _Collector()
    rec = Recording(folder=folder, meta={})
    if not folder.is_dir():
        out.add(folder, "folder", "does not exist", "give the path of a recording folder (it holds meta.json)")
        rec.problems = out.problems
        return rec
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        out.add(meta_path, "file", "does not exist", "write meta.json (docs/recording_format.md)")
        rec.problems = out.problems
        return rec
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        out.add(meta_path, "file", f"is not valid JSON ({exc})", "fix the JSON syntax")
        rec.problems = out.problems
        return rec
    if not isinstance(meta, dict):
        out.add(meta_path, "file", "is not a JSON object", "write {\"format\": \"armtrak-recording\", ...}")
        rec.problems = out.problems
        return rec
    rec.meta = meta
    if meta.get("format") != FORMAT:
        out.add(meta_path, "format", f"is {meta.get('format')!r}", f"set \"format\": \"{FORMAT}\"")
    if meta.get("format_version", FORMAT_VERSION) != FORMAT_VERSION:
        out.add(meta_path, "format_version", f"is {meta.get('format_version')!r}, this reader knows {FORMAT_VERSION}",
                "convert the recording or upgrade armtrak-bench")
    if meta.get("wrist") not in ("left", "right"):
        out.add(meta_path, "wrist", f"is {meta.get('wrist')!r}", "set \"wrist\": \"left\" or \"right\"")
    time_unit = meta.get("time_unit", "s")
    if time_unit not in TIME_UNITS:
        out.add(meta_path, "time_unit", f"'{time_unit}' is unknown", f"use one of {', '.join(TIME_UNITS)}")
        time_unit = "s"
    units = meta.get("units", {})
    if not isinstance(units, dict):
        out.add(meta_path, "units", "is not an object", "write \"units\": {\"accel\": \"m/s^2\", ...}")
        units = {}
    offsets = meta.get("time_offsets_s", {})
    if not isinstance(offsets, dict) or not all(isinstance(v, (int, float)) for v in offsets.values()):
        out.add(meta_path, "time_offsets_s", "is not an object of numbers", "write e.g. {\"skeleton\": -0.12}")
    mount = meta.get("sensor_to_watch")
    if mount is not None:
        m = np.asarray(mount, dtype=float) if _is_matrix(mount) else None
        if m is None or m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-3) or np.linalg.det(m) < 0:
            out.add(meta_path, "sensor_to_watch", f"{mount!r} is not a 3x3 rotation matrix",
                    "give rows of a proper rotation (det +1) taking sensor axes to watch axes, or drop the key")
    align = meta.get("align", "offsets")
    if align not in ("offsets", "stretch"):
        out.add(meta_path, "align", f"'{align}' is unknown", "use 'offsets' or 'stretch'")

    present = [s for s in STREAMS if (folder / f"{s}.csv").is_file()]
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
    got = _read_csv(sk_path, cols, out, TIME_UNITS[time_unit], checks)
    if got is None:
        return
    t, data = got
    rec.skeleton_t = t
    to_z = world_to_ecs(str(up))
    for k, role in enumerate(needed):
        rec.skeleton[role] = (data[:, 3 * k:3 * k + 3] * scale) @ to_z.T
    if has_quat:
        q = data[:, 3 * len(needed):]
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
# Building a Trace
# ---------------------------------------------------------------------------------------------


def _align(rec: Recording) -> tuple[dict[str, SensorStream], np.ndarray | None, dict[str, Any]]:
    """Apply the time offsets or the start/end stretch; times from the IMU reference start.

    meta.json "sync" (armtrak_bench/sync.py) maps the skeleton's clock instead: "auto" estimates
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
        from ..sync import resolve_for_recording, trace_meta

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


def _truth(rec: Recording, sk_t: np.ndarray, t_imu: np.ndarray, accel: SensorStream | None,
           mirrored: bool) -> tuple[GroundTruth, dict[str, Any]]:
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


def trace_from_recording(rec: Recording, trace_id: str | None = None, crop_to_truth: bool = True) -> Trace:
    """Build the Trace of an inspected recording (raises the first error if there is one)."""
    errors = [p for p in rec.problems if p.severity == "error"]
    if errors:
        first = errors[0]
        more = f" ({len(errors) - 1} more; run python -m armtrak_bench.validate on the folder)" if len(errors) > 1 else ""
        raise DataError(first.where, first.field, first.problem + more, first.fix)
    meta = rec.meta
    mirrored = meta["wrist"] == "right"
    streams, sk_t, sync_info = _align(rec)
    if meta.get("calibrate"):
        from ..calibration import calibrate_streams  # accel scale/bias, gyro bias from still windows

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
        truth, info = _truth(rec, sk_t, accel.t, accel, mirrored)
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
    for key in ("user", "session", "gesture", "repetition"):
        if key in meta:
            user_meta[key] = meta[key]
    user_meta.update(sync_info)
    tid = trace_id or meta.get("trace_id") or rec.folder.name
    return Trace(trace_id=tid, arm=arm, accel=accel, gyro=gyro, mag=mag, truth=truth, meta=user_meta, fused=fused)


def _crop(s: SensorStream, lo: float, hi: float) -> SensorStream:
    keep = (s.t >= lo - 1e-9) & (s.t <= hi + 1e-9)
    return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)


def load_recording(folder: str | Path, checks: Checks = Checks(), crop_to_truth: bool = True) -> Trace:
    """One recording folder -> Trace; DataError (file, field, fix) on the first problem."""
    return trace_from_recording(inspect_recording(folder, checks), crop_to_truth=crop_to_truth)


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


@dataclass(frozen=True)
class RecordedDataset(Dataset):
    """Every recording folder under ``path`` (or ``path`` itself if it holds meta.json)."""

    name: ClassVar[str] = "recorded"
    LOADER_VERSION: ClassVar[str] = "1"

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

    def __post_init__(self):
        where = "dataset 'recorded'"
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
        if not root.is_dir():
            raise DataError(str(root), "path", "folder does not exist", "set dataset.path to a recording folder")
        if (root / "meta.json").is_file():
            return {root.name: root}
        folders = {p.name: p for p in sorted(root.iterdir()) if (p / "meta.json").is_file()}
        if not folders:
            raise DataError(str(root), "path", "holds no recording (no meta.json in it or its subfolders)",
                            "point dataset.path at recording folders (docs/recording_format.md)")
        return folders

    @cached_property
    def version(self) -> str:
        """Loader and format versions plus a hash of the folder, its files (size, mtime) and the
        knobs: results of another folder, or of edited recordings, are never reused."""
        import hashlib

        stamp: list = [str(self.root.resolve()), self.max_gap_s, self.max_jitter, self.min_duration_s,
                       self.crop_to_truth]
        if self.root.is_dir():
            for p in sorted(self.root.rglob("*")):
                if p.is_file():
                    st = p.stat()
                    stamp.append((str(p.relative_to(self.root)), st.st_size, st.st_mtime_ns))
        digest = hashlib.sha256(json.dumps(stamp).encode()).hexdigest()[:12]
        return f"recorded-v{self.LOADER_VERSION}-{FORMAT_VERSION}-{digest}"

    def trace_ids(self) -> list[str]:
        return list(self._folders())

    def load(self, trace_id: str) -> Trace:
        folders = self._folders()
        if trace_id not in folders:
            raise DataError(str(self.root), "trace_id", f"'{trace_id}' is not a recording here",
                            f"use one of: {', '.join(folders)}")
        rec = inspect_recording(folders[trace_id], self.checks)
        trace = trace_from_recording(rec, crop_to_truth=self.crop_to_truth)
        meta = dict(trace.meta)
        if "dataset" in meta:
            meta["source_dataset"] = meta["dataset"]
        meta["dataset"] = self.name
        meta["dataset_version"] = self.version
        from dataclasses import replace

        return replace(trace, meta=meta)
