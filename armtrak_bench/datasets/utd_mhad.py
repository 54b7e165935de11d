"""UTD-MHAD (Chen, Jafari, Kehtarnavaz, ICIP 2015): a real right-wrist IMU with a Kinect v1 skeleton.

Each (action, subject, trial) becomes a trace by way of the project's recording format: the two
.mat files (read with scipy.io.loadmat, which never unpickles) are converted into a recording
folder under the trace cache (accel in g, gyro in deg/s, the 20 Kinect joints in the camera
frame, y up, metres), and that folder is loaded by :mod:`.recorded` with all its checks. So the
converted recordings can also be inspected with ``python -m armtrak_bench.commands.validate``.

What the loader does with the data (docs/real_data.md has the measurements):

- Time base: the inertial sensor at its nominal 50 Hz. The skeleton stream spans the same
  interval but holds fewer frames than 30 fps would give (median 1.56x fewer: about 19 fps
  effective). The converted recording declares the start/end stretch ("align": "stretch"); by
  default (knob ``sync='auto'``) the loader replaces it with the mapping armtrak_bench.datasets.sync
  estimates from the motion, searched around the stretch (docs/sync_and_calibration.md).
- Torso frame from the Kinect shoulders (yaw) and hip centre -> shoulder centre (lean).
- The watch is on the RIGHT wrist: the recording loader mirrors the IMU and the skeleton into a
  left arm (docs/conventions.md sec. 2).
- Arm lengths: the median over frames of the right shoulder->elbow and elbow->wrist distances.
- Ground-truth watch orientation: Kinect v1 has no forearm twist, so R_watch is built from the
  skeleton's forearm direction and the sensors (knob ``truth_orientation``): by default the
  integrated gyroscope anchored to the skeleton forearm and the accelerometer's gravity
  (gyro_anchored), or the TRIAD of forearm and low-passed gravity of earlier versions (skeleton;
  recorded._triad_truth), which turns as fast as the skeleton jitters. It is partly
  sensor-derived: meta['truth_orientation'] says so, and the oracle orientation source on this
  dataset is not an independent oracle. Elbow and wrist truth (what the metrics score) come from
  the skeleton alone.
- Sensor mounting: the sensor's y and z axes point opposite to the watch convention of the
  right wrist (x toward the hand, z out of the back of the wrist). Measured: with the axes as
  they are, the skeleton's elbow lies inside the point cloud of the truth orientation in 3-32 %
  of frames (4 trials of subject 1); rotated by 180 deg about x, in 68-97 % (motion-capture
  clips: 86-100 %). The converter therefore declares ``sensor_to_watch = diag(1, -1, -1)``
  (knob ``flip_sensor_yz``).
- No magnetometer: estimators that need one refuse these traces.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from functools import cached_property
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from armtrak_bench.hashing import text_digest
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.paths import cache_dir, shared_data_dir
from armtrak_bench.types import Trace
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.content_hash import content_digest
from armtrak_bench.datasets.files import exists_somehow, file_problem, folder_problem
from armtrak_bench.datasets.recorded import (DEFAULT_TRUTH_ORIENTATION, FORMAT, FORMAT_VERSION, Checks, check_truth_orientation,
                       inspect_recording, trace_from_recording)

ACTIONS: dict[int, str] = {
    1: "right_arm_swipe_to_the_left",
    2: "right_arm_swipe_to_the_right",
    3: "right_hand_wave",
    4: "two_hand_front_clap",
    5: "right_arm_throw",
    6: "cross_arms_in_the_chest",
    7: "basketball_shoot",
    8: "right_hand_draw_x",
    9: "right_hand_draw_circle_clockwise",
    10: "right_hand_draw_circle_counter_clockwise",
    11: "draw_triangle",
    12: "bowling_right_hand",
    13: "front_boxing",
    14: "baseball_swing_from_right",
    15: "tennis_right_hand_forehand_swing",
    16: "arm_curl_two_arms",
    17: "tennis_serve",
    18: "two_hand_push",
    19: "right_hand_knock_on_door",
    20: "right_hand_catch_an_object",
    21: "right_hand_pick_up_and_throw",
}
"""The 21 arm actions of UTD-MHAD (22-27 are whole-body actions and are not loaded)."""

KINECT_JOINTS = ("head", "shoulder_center", "spine", "hip_center", "left_shoulder", "left_elbow",
                 "left_wrist", "left_hand", "right_shoulder", "right_elbow", "right_wrist", "right_hand",
                 "left_hip", "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee",
                 "right_ankle", "right_foot")
"""Kinect v1 joint order of the Skeleton/*.mat files (Skeleton_joint_order.txt)."""

ROLES = {"left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder", "spine_low": "hip_center",
         "spine_high": "shoulder_center", "left_elbow": "left_elbow", "left_wrist": "left_wrist",
         "right_elbow": "right_elbow", "right_wrist": "right_wrist"}

NOMINAL_SKELETON_HZ = 30.0
_ID = re.compile(r"a(\d{2})_s(\d+)_t(\d+)")


def _loadmat(path: Path, key: str, ndim: int) -> np.ndarray:
    import scipy.io

    bad = file_problem(path, "check dataset.root (or ARMTRAK_DATA) and that the file was not removed")
    if bad is not None:
        raise DataError(str(path), "file", *bad)
    try:
        mat = scipy.io.loadmat(str(path))
    except NotImplementedError as exc:  # MATLAB v7.3 files are HDF5, which loadmat does not read
        raise DataError(str(path), "file", f"cannot be read as a MATLAB file ({exc})",
                        "restore the original UTD-MHAD file, or save it with MATLAB's save -v7") from None
    except Exception as exc:  # scipy raises ValueError/TypeError/OSError/MatReadError on bad files
        raise DataError(str(path), "file", f"cannot be read as a MATLAB file ({type(exc).__name__}: {exc})",
                        "restore the original UTD-MHAD file") from None
    if key not in mat:
        names = ", ".join(k for k in mat if not k.startswith("__")) or "none"
        raise DataError(str(path), key, f"variable missing (has: {names})", "restore the original UTD-MHAD file")
    arr = np.asarray(mat[key])
    # Complex numbers are numbers to numpy, but casting them to float drops the imaginary part.
    if arr.ndim != ndim or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise DataError(str(path), key, f"has shape {arr.shape} and type {arr.dtype}, expected {ndim} dimensions "
                        "of real numbers", "restore the original file")
    if not np.all(np.isfinite(arr)):
        raise DataError(str(path), key, "holds NaN or inf", "restore the original file")
    return arr.astype(float)


SENSOR_TO_WATCH = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
"""UTD-MHAD's sensor axes -> the right wrist's watch axes (a 180 deg turn about x; see the module doc)."""


def convert(inertial: Path, skeleton: Path, folder: Path, action: int, subject: int, trial: int,
            imu_rate_hz: float = 50.0, flip_sensor_yz: bool = True) -> Path:
    """Write one UTD-MHAD trial as a recording folder (docs/recording_format.md)."""
    d = _loadmat(inertial, "d_iner", 2)
    if d.shape[1] != 6 or d.shape[0] < 2:
        raise DataError(str(inertial), "d_iner", f"has shape {d.shape}, expected (N, 6)",
                        "restore the original file (accel x,y,z in g then gyro x,y,z in deg/s)")
    k = _loadmat(skeleton, "d_skel", 3)
    if k.shape[:2] != (20, 3) or k.shape[2] < 2:
        raise DataError(str(skeleton), "d_skel", f"has shape {k.shape}, expected (20, 3, F)",
                        "restore the original file (20 Kinect joints x 3 coordinates x frames)")
    tmp = folder.with_name(f".{folder.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    t_imu = np.arange(d.shape[0]) / imu_rate_hz
    for name, cols in (("accel", d[:, :3]), ("gyro", d[:, 3:])):
        _write(tmp / f"{name}.csv", ["t", "x", "y", "z"], np.column_stack([t_imu, cols]))
    frames = np.transpose(k, (2, 0, 1)).reshape(k.shape[2], 60)
    header = ["t"] + [f"{j}_{a}" for j in KINECT_JOINTS for a in "xyz"]
    _write(tmp / "skeleton.csv", header, np.column_stack([np.arange(k.shape[2]) / NOMINAL_SKELETON_HZ, frames]))
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "trace_id": f"a{action:02d}_s{subject}_t{trial}",
        "wrist": "right", "time_unit": "s", "units": {"accel": "g", "gyro": "deg/s"}, "align": "stretch",
        "time_offsets_s": {},
        **({"sensor_to_watch": SENSOR_TO_WATCH} if flip_sensor_yz else {}),
        "skeleton": {"frame": "camera", "up_axis": "y", "unit": "m", "joints": ROLES, "device": "Kinect v1"},
        "user": f"s{subject}", "session": "gestures", "gesture": ACTIONS[action], "repetition": trial,
        "meta": {"action": action, "source": "UTD-MHAD", "inertial_file": inertial.name,
                 "skeleton_file": skeleton.name, "imu_samples": int(d.shape[0]),
                 "skeleton_frames": int(k.shape[2]),
                 "skeleton_effective_hz": float((k.shape[2] - 1) / t_imu[-1])},
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2), encoding="utf-8")
    try:
        os.replace(tmp, folder)  # atomic: a reader sees the whole folder or none
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)  # another worker converted it first
    return folder


def _cached_sync(rec) -> dict:
    """The estimated skeleton -> IMU mapping of a converted trial (searched around the stretch:
    sync.STRETCH_OPTIONS), kept beside the conversion: estimating costs about a second a trial,
    and every cell of a suite loads every trial again. A trial the estimator refuses (no shared
    motion) gets {"refused": why}: it keeps the stretch."""
    from armtrak_bench.datasets.sync import SYNC_VERSION, STRETCH_OPTIONS, estimate_for_recording
    from armtrak_bench.datasets.recorded import _align

    key = text_digest(f"{SYNC_VERSION}{STRETCH_OPTIONS!r}", 10)
    path = rec.folder / f"sync-{key}.json"
    if path.is_file():
        return json.loads(path.read_text(encoding="utf-8"))
    streams, _, _ = _align(rec)
    try:
        value = estimate_for_recording(rec, streams, STRETCH_OPTIONS).as_meta()
    except DataError as exc:
        value = {"refused": exc.problem}
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(value), encoding="utf-8")
    os.replace(tmp, path)  # atomic: parallel workers write the same content
    return value


def _write(path: Path, header: list[str], rows: np.ndarray) -> None:
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _as_ints(value, name: str) -> tuple[int, ...]:
    if isinstance(value, int):
        return (value,)
    try:
        return tuple(int(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError("dataset 'utd_mhad'", name, f"{value!r} is not a list of integers",
                          f"set dataset.{name}=[1,2,...]") from None


@dataclass(frozen=True)
class UtdMhadDataset(Dataset):
    """UTD-MHAD arm actions 1-21: one trace per (action, subject, trial), right wrist mirrored."""

    name: ClassVar[str] = "utd_mhad"
    test_settings: ClassVar[dict] = {"subjects": [1], "actions": [1]}  # cheap: conformance test
    LOADER_VERSION: ClassVar[str] = "1"

    root: str = ""
    """Folder holding Inertial/ and Skeleton/ ('' = <shared data>/utd_mhad)."""
    actions: tuple[int, ...] = tuple(range(1, 22))
    """Actions to load (1-21; see ACTIONS)."""
    subjects: tuple[int, ...] = ()
    """Subjects to load (() = every subject with files)."""
    trials: tuple[int, ...] = ()
    """Trials to load (() = every trial with files)."""
    imu_rate_hz: float = 50.0
    """The inertial sensor's rate, the traces' time base (the skeleton is mapped onto it)."""
    min_duration_s: float = 2.0
    """Shortest trial accepted (the shortest UTD-MHAD arm trial lasts 2.14 s)."""
    flip_sensor_yz: bool = True
    """Turn the sensor axes by 180 deg about x into the watch convention (measured; module doc)."""
    truth_orientation: str = DEFAULT_TRUTH_ORIENTATION
    """Truth watch orientation: gyro_anchored (the gyro anchored to the skeleton forearm and
    gravity) or skeleton (the jittery TRIAD of earlier versions); see recorded.TRUTH_ORIENTATIONS."""
    calibrate: bool = False
    """Estimate the accelerometer's scale and bias and the gyro's bias from each trial's still and
    slow windows and correct them (armtrak_bench.datasets.calibration; docs/sync_and_calibration.md)."""
    sync: str = "auto"
    """Skeleton -> IMU clock: 'auto' (estimated from the motion by armtrak_bench.datasets.sync, searched
    around the stretch) or 'stretch' (first..last frame onto the IMU span).
    docs/sync_and_calibration.md compares the two: the estimate lowers the HMM family's errors,
    the centroid's are unchanged."""

    def __post_init__(self):
        where = "dataset 'utd_mhad'"
        check_truth_orientation(self.truth_orientation, where)
        object.__setattr__(self, "actions", _as_ints(self.actions, "actions"))
        object.__setattr__(self, "subjects", _as_ints(self.subjects, "subjects"))
        object.__setattr__(self, "trials", _as_ints(self.trials, "trials"))
        bad = [a for a in self.actions if a not in ACTIONS]
        if bad or not self.actions:
            raise ConfigError(where, "actions", f"{bad or list(self.actions)} are not arm actions",
                              "choose actions among 1-21")
        if not (isinstance(self.imu_rate_hz, (int, float)) and 1.0 <= self.imu_rate_hz <= 1000.0):
            raise ConfigError(where, "imu_rate_hz", f"{self.imu_rate_hz!r} is out of range", "set 50 (UTD-MHAD's rate)")
        if not (isinstance(self.min_duration_s, (int, float)) and self.min_duration_s > 0):
            raise ConfigError(where, "min_duration_s", f"{self.min_duration_s!r} is not positive", "set a duration > 0 s")
        if self.sync not in ("stretch", "auto"):
            raise ConfigError(where, "sync", f"{self.sync!r} is unknown", "set dataset.sync=stretch or auto")

    @property
    def folder(self) -> Path:
        return Path(self.root).expanduser() if self.root else shared_data_dir() / "utd_mhad"

    @cached_property
    def version(self) -> str:
        """Loader, rate, mounting and recording-format versions, plus a hash of the bytes of the
        selected trials' files (datasets/content_hash.py) and the selection knobs."""
        flip = "-flipyz" if self.flip_sensor_yz else ""
        files, folder = [], self.folder
        if (folder / "Inertial").is_dir() and (folder / "Skeleton").is_dir():
            for a, s, t in self._index().values():
                files += self._sources(a, s, t, folder)
        stamp = json.dumps([content_digest(folder, files), self.actions, self.subjects, self.trials,
                            self.min_duration_s])
        digest = text_digest(stamp, 10)
        from armtrak_bench.datasets.sync import SYNC_VERSION

        # the stretch keeps the version of the loader before sync existed (its traces are the same);
        # the estimate's carries the estimator's version (its results change when it does)
        extra = "" if self.truth_orientation == "skeleton" else f"-truth_{self.truth_orientation}"
        extra += "" if self.sync == "stretch" else f"-sync{self.sync}{SYNC_VERSION}"
        extra += "-cal" if self.calibrate else ""
        return f"utd_mhad-v{self.LOADER_VERSION}-imu{self.imu_rate_hz:g}{flip}{extra}-rec{FORMAT_VERSION}-{digest}"

    def _sources(self, a: int, s: int, t: int, folder: Path | None = None) -> tuple[Path, Path]:
        """The inertial and skeleton .mat files of one trial (``folder``: self.folder, resolved once)."""
        folder = self.folder if folder is None else folder
        return (folder / "Inertial" / f"a{a}_s{s}_t{t}_inertial.mat",
                folder / "Skeleton" / f"a{a}_s{s}_t{t}_skeleton.mat")

    def _index(self) -> dict[str, tuple[int, int, int]]:
        inertial = self.folder / "Inertial"
        fix = "set dataset.root, or ARMTRAK_DATA to the folder holding utd_mhad/"
        for path, field in ((self.folder, "root"), (inertial, "Inertial"), (self.folder / "Skeleton", "Skeleton")):
            bad = folder_problem(path, fix)
            if bad is not None and exists_somehow(path):  # a file or a link loop: say what it is
                raise DataError(str(path), field, *bad)
        if not inertial.is_dir() or not (self.folder / "Skeleton").is_dir():
            raise DataError(str(self.folder), "root", "has no Inertial/ and Skeleton/ folders", fix)
        found = {}
        for p in inertial.glob("a*_s*_t*_inertial.mat"):
            m = re.fullmatch(r"a(\d+)_s(\d+)_t(\d+)_inertial\.mat", p.name)
            if not m:
                continue
            a, s, t = map(int, m.groups())
            if a in self.actions and (not self.subjects or s in self.subjects) and (not self.trials or t in self.trials):
                found[f"a{a:02d}_s{s}_t{t}"] = (a, s, t)
        return dict(sorted(found.items(), key=lambda kv: kv[1]))

    def trace_ids(self) -> list[str]:
        return list(self._index())

    def recording_folder(self, trace_id: str) -> Path:
        """The converted recording of one trial (converted on first use)."""
        index = self._index()
        if trace_id not in index:
            raise DataError(f"dataset 'utd_mhad' ({self.folder})", "trace_id", f"'{trace_id}' is not a trial here",
                            "use an id like a03_s1_t2 (action 1-21, subject, trial) from trace_ids()")
        a, s, t = index[trace_id]
        inertial, skeleton = self._sources(a, s, t)
        # The conversion is keyed by the bytes of both source files (datasets/content_hash.py), so
        # that an edited file, even of the same size and mtime, never reuses a stale conversion.
        key = content_digest(self.folder, [inertial, skeleton], length=12)
        conv = f"conv-v{self.LOADER_VERSION}-imu{self.imu_rate_hz:g}{'-flipyz' if self.flip_sensor_yz else ''}"
        folder = cache_dir() / "utd_mhad" / conv / f"{trace_id}-{key}"
        if not (folder / "meta.json").is_file():
            folder.parent.mkdir(parents=True, exist_ok=True)
            convert(inertial, skeleton, folder, a, s, t, self.imu_rate_hz, self.flip_sensor_yz)
        return folder

    def load(self, trace_id: str) -> Trace:
        rec = inspect_recording(self.recording_folder(trace_id), Checks(min_duration_s=self.min_duration_s))
        refused = None
        if self.sync == "auto" and not any(p.severity == "error" for p in rec.problems):
            found = _cached_sync(rec)  # (a trial with errors is refused below, by trace_from_recording)
            refused = found.get("refused")
            if refused is None:
                rec.meta["sync"] = found
        if self.calibrate:
            rec.meta["calibrate"] = True
        trace = trace_from_recording(rec, trace_id=trace_id, truth_orientation=self.truth_orientation)
        meta = dict(trace.meta)
        meta.update({"dataset": self.name, "dataset_version": self.version})
        if refused is not None:
            meta["sync_refused"] = refused  # this trial kept the stretch
        from dataclasses import replace

        return replace(trace, meta=meta)
