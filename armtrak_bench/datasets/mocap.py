"""Motion-capture-driven traces (``dataset=mocap``): real human arm motion, synthesised watch IMU.

Pipeline per clip (docs/real_data.md says why each step is so):

1. Read the BVH (:mod:`.bvh`), scale to metres with the file's units (manifest, or the ``units``
   knob for files the manifest does not list), and turn the file's y-up world into a z-up frame
   (a proper rotation; the heading of a mocap world is arbitrary, so this is ECS up to a yaw).
2. Right-arm clips are mirrored (every position ``S p``, every rotation ``S R S``, S = diag(1, -1, 1)),
   after which the right arm is a left arm of a mirrored body (docs/conventions.md sec. 2: the loader mirrors).
3. Resample the joints to the IMU rate: cubic splines through the joint positions and the hand's
   dorsal direction. A spline's second derivative is piecewise linear between frames, so the
   synthesised acceleration holds no content above the source's Nyquist frequency (15 Hz at
   30 fps) and is a linear interpolation of the frame-rate acceleration in between; clips below
   ``min_fps`` are flagged ``meta['low_fps']``. ``lowpass_hz`` optionally filters the joints
   first (zero-phase), which removes marker jitter that double differentiation would amplify.
4. Torso frame per sample from the shoulders and the spine (:func:`armtrak_bench.datasets.skeleton.torso_frame`).
5. Watch orientation: x along elbow->wrist; z is the hand joint's dorsal direction, made orthogonal
   to x. Skeletons keep the forearm's twist in the hand joint; its dorsal axis in the hand's local
   frame is a per-rig constant (``RIGS``), calibrated on every hanging-arm frame of the shared
   clips under the relaxed-hang assumption (arm down, palm toward the thigh: dorsal points
   outward), and overridable with the ``dorsal_axis`` knob.
6. IMU synthesised with :func:`armtrak_bench.simulation.imu.synthesize_imu` from the wrist's WORLD position and
   the watch's WORLD orientation: torso motion (walking, turning, leaning) moves the shoulder and
   stays in the accelerometer and gyroscope, as a real watch would feel it.
7. Ground truth: elbow and wrist in TCS (origin left shoulder, yaw-only torso frame), R_watch in
   TCS and the facing yaw, on the IMU time base.
"""

from __future__ import annotations

import csv
import re
import zlib
from functools import cached_property
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, sosfiltfilt

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.hashing import text_digest
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import matrix_to_quat
from armtrak_bench.simulation.imu import ImuSpec, synthesize_imu
from armtrak_bench.paths import shared_data_dir
from armtrak_bench.datasets.skeleton import to_tcs, torso_frame, watch_rotation, world_to_ecs
from armtrak_bench.types import GroundTruth, Trace
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.bvh import POSITION_MODES, read_bvh, world_poses
from armtrak_bench.datasets.content_hash import content_digest
from armtrak_bench.datasets.files import exists_somehow, file_problem, folder_problem

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
"""Metres per file unit. 'cmu': CMU 3dsMax-style BVH (ASF units, 1 unit = 1/0.45 inch)."""

S_MIRROR = np.diag([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Rig:
    """Joint names of one skeleton family, and the hand's dorsal axis in its local frame."""

    left: tuple[str, str, str]
    """Left shoulder (upper-arm joint), elbow (forearm joint) and wrist (hand joint)."""
    right: tuple[str, str, str]
    spine_low: str
    spine_high: str
    dorsal_left: tuple[float, float, float]
    """Back of the left hand in the left hand joint's local frame."""
    dorsal_right: tuple[float, float, float]
    """Back of the (mirrored) right hand in the mirrored right hand joint's local frame."""


# Dorsal axes: mean over all hanging-arm frames of the 27 shared clips (upper arm and forearm
# within 25 deg of vertical) of the TCS left axis seen in the hand's local frame, with the forearm
# direction projected out (docs/real_data.md, "watch orientation"). Frame-to-frame spread of the
# hanging palm direction about these axes: median 2-15 deg, 90th percentile 5-46 deg.
RIGS: dict[str, Rig] = {
    "UpperArm_L": Rig(("UpperArm_L", "LowerArm_L", "Hand_L"), ("UpperArm_R", "LowerArm_R", "Hand_R"),
                      "Spine", "Neck", (-0.54, 0.041, 0.84), (0.464, 0.197, -0.864)),
    "CC_Base_L_Upperarm": Rig(("CC_Base_L_Upperarm", "CC_Base_L_Forearm", "CC_Base_L_Hand"),
                              ("CC_Base_R_Upperarm", "CC_Base_R_Forearm", "CC_Base_R_Hand"),
                              "CC_Base_Spine01", "CC_Base_NeckTwist01",
                              (0.096, -0.966, 0.241), (-0.267, -0.961, 0.075)),
    "lShldr": Rig(("lShldr", "lForeArm", "lHand"), ("rShldr", "rForeArm", "rHand"), "abdomen", "neck",
                  (0.137, -0.032, 0.99), (-0.211, -0.017, 0.977)),
    "LeftShoulder": Rig(("LeftShoulder", "LeftElbow", "LeftWrist"), ("RightShoulder", "RightElbow", "RightWrist"),
                        "lowerback", "Neck", (-0.713, 0.698, 0.069), (-0.616, 0.56, -0.555)),
}


@dataclass(frozen=True)
class ClipInfo:
    """What the manifest (or the knobs) say about one file."""

    file: str
    fps: float
    units: str
    subject: str
    description: str
    upper_arm_cm: float | None
    forearm_cm: float | None
    left_arm_joints: str | None


PLAUSIBLE_FPS = (1.0, 10000.0)
"""Frame rates a motion capture can have, Hz (the manifest's fps, the fps knob or 1 / Frame Time)."""


def read_manifest(path: Path) -> dict[str, ClipInfo]:
    """manifest.csv -> {file: ClipInfo}; DataError naming the row and column on bad values.

    No manifest is an empty one; anything else in its place (a directory, a link loop) is an error.
    """
    if not exists_somehow(path):
        return {}
    bad = file_problem(path, "write manifest.csv, or remove what stands in its place")
    if bad is not None:
        raise DataError(str(path), "file", *bad)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:  # -sig: spreadsheets write a BOM
            reader = csv.DictReader(fh)
            rows = [(reader.line_num, row) for row in reader]
            fieldnames = [f.strip() for f in reader.fieldnames or []]
    except UnicodeDecodeError as exc:
        raise DataError(str(path), "file", f"is not UTF-8 text ({exc.reason} at byte {exc.start})",
                        "save it as a UTF-8 CSV file") from None
    except (OSError, csv.Error) as exc:
        raise DataError(str(path), "file", f"cannot be read as CSV ({exc})", "write a UTF-8 CSV file") from None
    need = {"file", "fps", "units"}
    missing = need - set(fieldnames)
    if missing:
        raise DataError(str(path), ", ".join(sorted(missing)), f"column missing (header: {','.join(fieldnames)})",
                        "the manifest needs at least file, fps and units columns")
    out: dict[str, ClipInfo] = {}
    for k, raw in rows:
        row = {(key or "").strip(): (value if isinstance(value, str) else "").strip() for key, value in raw.items()}
        where = f"{path}:{k}"
        if not row["file"]:
            raise DataError(where, "file", "is empty", "name the clip's .bvh file (or delete the row)")
        if row["file"] in out:
            raise DataError(where, "file", f"'{row['file']}' is listed twice", "keep one row per clip")
        fps = _manifest_number(where, "fps", row["fps"], "write the frame rate in Hz")
        lo, hi = PLAUSIBLE_FPS
        if fps is None or not lo <= fps <= hi:
            raise DataError(where, "fps", f"'{row['fps']}' is not a frame rate ({lo:g}-{hi:g} Hz)",
                            "write the frame rate in Hz (e.g. 120)")
        if row["units"] not in UNITS_M:
            raise DataError(where, "units", f"'{row['units']}' is not a known unit",
                            f"use one of {', '.join(UNITS_M)}")
        arm = {}
        for key in ("upper_arm_cm", "forearm_cm"):
            value = _manifest_number(where, key, row.get(key, ""), "write the length in cm, or leave it empty")
            if value is not None and value <= 0:
                raise DataError(where, key, f"{value!r} is not a positive length", "write the length in cm, or "
                                "leave it empty")
            arm[key] = value
        out[row["file"]] = ClipInfo(row["file"], fps, row["units"], row.get("subject", ""),
                                    row.get("description", ""), arm["upper_arm_cm"], arm["forearm_cm"],
                                    row.get("left_arm_joints") or None)
    return out


def _manifest_number(where: str, key: str, text: str, fix: str) -> float | None:
    """A finite number from a manifest cell; None for an empty cell."""
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise DataError(where, key, f"'{text[:40]}' is not a number", fix) from None
    if not np.isfinite(value):
        raise DataError(where, key, f"'{text}' is not finite", fix)
    return value


def _rng_for(seed: int, trace_id: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(trace_id.encode())])


def _safe_id(stem: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", stem)


@dataclass(frozen=True)
class MocapDataset(Dataset):
    """Traces from BVH clips: real arm and torso motion, IMU synthesised as by the simulator."""

    name: ClassVar[str] = "mocap"
    LOADER_VERSION: ClassVar[str] = "1"

    root: str = ""
    """Folder with the BVH files and manifest.csv ('' = <shared data>/mocap)."""
    files: tuple[str, ...] = ()
    """File names to load, in order (empty = every file of the manifest, then any other .bvh)."""
    units: str = ""
    """Units of files the manifest does not list: m, cm, mm, inch or cmu ('' = refuse such files)."""
    fps: float = 0.0
    """Frame rate of files the manifest does not list (0 = trust the file's Frame Time)."""
    up_axis: str = "y"
    """The BVH world's up axis ('y' for all shared clips)."""
    arm: str = "auto"
    """Which arm wears the watch: 'left', 'right' (mirrored into a left arm) or 'auto' (right when
    the file name or description says 'right hand'/'right-hand')."""
    position_mode: str = "root_adds"
    """How BVH position channels combine with OFFSETs (see datasets/bvh.py)."""
    dorsal_axis: tuple[float, ...] = ()
    """Override: the back of the hand in the hand joint's local frame (3 numbers); () = the rig's."""
    lowpass_hz: float = 10.0
    """Zero-phase 4th-order Butterworth low-pass on the joints before resampling, Hz (0 = off).
    Marker jitter of ~1 mm at 120 fps becomes ~15 m/s^2 after double differentiation; on the
    shared 60/120 fps clips most of the wrist acceleration's power lies above 20 Hz without it."""
    lead_in_speed_mps: float = 8.0
    """Leading frames (within the first ``lead_in_max_s``) whose wrist moves faster than this are
    dropped: the cgspeed CMU releases blend in from a T-pose over their first 4 frames (20-90 m/s)."""
    lead_in_max_s: float = 0.5
    """How far into a clip the lead-in trimming may reach, seconds."""
    min_fps: float = 50.0
    """Source rates below this are flagged meta['low_fps'] (their accelerations lack >fps/2 content)."""
    arm_tolerance_cm: float = 0.5
    """Largest allowed difference between skeleton and manifest arm lengths, cm."""
    imu: ImuSpec = field(default_factory=ImuSpec)
    """The synthesised watch IMU (rates and noise), as in the simulator."""
    seed: int = 0
    """Seed of the IMU noise (each trace draws from (seed, crc32(trace id)))."""

    def __post_init__(self):
        where = "dataset 'mocap'"
        if isinstance(self.imu, dict) or hasattr(self.imu, "items"):
            object.__setattr__(self, "imu", ImuSpec(**dict(self.imu)))
        object.__setattr__(self, "files", tuple(self.files))
        object.__setattr__(self, "dorsal_axis", tuple(float(v) for v in self.dorsal_axis))
        if self.units and self.units not in UNITS_M:
            raise ConfigError(where, "units", f"'{self.units}' is not a known unit", f"use one of {', '.join(UNITS_M)}")
        if self.arm not in ("auto", "left", "right"):
            raise ConfigError(where, "arm", f"'{self.arm}' is not left, right or auto", "set dataset.arm to one of them")
        if self.position_mode not in POSITION_MODES:
            raise ConfigError(where, "position_mode", f"'{self.position_mode}' is unknown",
                              f"use one of {', '.join(POSITION_MODES)}")
        if self.dorsal_axis and (len(self.dorsal_axis) != 3 or np.linalg.norm(self.dorsal_axis) < 1e-6):
            raise ConfigError(where, "dorsal_axis", f"{self.dorsal_axis} is not a nonzero 3-vector",
                              "give three numbers, or [] for the rig's calibrated axis")
        for name in ("fps", "lowpass_hz", "min_fps", "arm_tolerance_cm", "lead_in_speed_mps", "lead_in_max_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ConfigError(where, name, f"{value!r} is not a non-negative number", f"set dataset.{name} >= 0")
        if self.up_axis.lstrip("+-") not in ("x", "y", "z"):
            raise ConfigError(where, "up_axis", f"'{self.up_axis}' is not an axis", "use x, y or z")

    # -- files ------------------------------------------------------------------------------

    @property
    def folder(self) -> Path:
        return Path(self.root).expanduser() if self.root else shared_data_dir() / "mocap"

    def _manifest(self) -> dict[str, ClipInfo]:
        return read_manifest(self.folder / "manifest.csv")

    def _file_list(self) -> list[str]:
        bad = folder_problem(self.folder, "set dataset.root, or ARMTRAK_DATA to the folder holding mocap/")
        if bad is not None:
            problem, fix = bad
            raise DataError(str(self.folder), "root", problem if problem != "does not exist" else
                            "folder does not exist", fix)
        if self.files:
            files = list(self.files)
        else:
            manifest = self._manifest()
            files = list(manifest) + sorted(p.name for p in self.folder.glob("*.bvh") if p.name not in manifest)
        ids: dict[str, str] = {}
        for f in files:
            other = ids.setdefault(_safe_id(Path(f).stem), f)
            if other != f:  # e.g. 'walk 1.bvh' and 'walk_1.bvh': one trace id, two clips
                raise DataError(str(self.folder), "files", f"'{other}' and '{f}' give the same trace id "
                                f"'{_safe_id(Path(f).stem)}'", "rename one of the files")
        return files

    @cached_property
    def version(self) -> str:
        """Loader version plus a hash of the knobs and of the bytes of the manifest and the clips
        (datasets/content_hash.py): an edited clip, even one of the same size, or another folder
        never reuses stale results, while a byte-identical copy of the same data keeps them."""
        knobs = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "root"}
        files = []
        if self.folder.is_dir():
            files = [self.folder / "manifest.csv"] + [self.folder / f for f in self._file_list()]
        stamp = repr((sorted(knobs.items()), content_digest(self.folder, files)))
        return f"mocap-v{self.LOADER_VERSION}-{text_digest(stamp, 12)}"

    def trace_ids(self) -> list[str]:
        return [_safe_id(Path(f).stem) for f in self._file_list()]

    def _info(self, file: str, header_fps: float) -> ClipInfo:
        info = self._manifest().get(file)
        if info is not None:
            return info
        if not self.units:
            raise DataError(str(self.folder / file), "units", "the manifest does not list this file",
                            "add it to manifest.csv, or set dataset.units (m, cm, mm, inch, cmu)")
        fps = self.fps or 1.0 / header_fps
        return ClipInfo(file, fps, self.units, "", Path(file).stem, None, None, None)

    def load(self, trace_id: str) -> Trace:
        files = {_safe_id(Path(f).stem): f for f in self._file_list()}
        if trace_id not in files:
            raise DataError(f"dataset 'mocap' ({self.folder})", "trace_id", f"'{trace_id}' is not a clip here",
                            f"use one of: {', '.join(files)}")
        return self.load_file(files[trace_id])

    # -- the pipeline -----------------------------------------------------------------------

    def load_file(self, file: str) -> Trace:
        path = self.folder / file
        bvh = read_bvh(path)
        info = self._info(file, bvh.frame_time)
        where = str(path)
        fps = info.fps
        lo, hi = PLAUSIBLE_FPS
        if not (np.isfinite(fps) and lo <= fps <= hi):
            source = "the manifest" if file in self._manifest() else ("dataset.fps" if self.fps else "its Frame Time")
            raise DataError(where, "fps", f"{fps!r} Hz (from {source}) is not a capture's frame rate "
                            f"({lo:g}-{hi:g} Hz)", "give the clip's frame rate in Hz (manifest fps column or "
                            "dataset.fps)")
        rig = self._rig(bvh.names, info, where)
        side = self.arm
        if side == "auto":
            text = f"{file} {info.description}".lower()
            side = "right" if re.search(r"right[ _-]hand", text) else "left"
        needed = [*rig.left, *rig.right, rig.spine_low, rig.spine_high]
        poses = world_poses(bvh, UNITS_M[info.units], self.position_mode, joints=needed)
        to_z_up = world_to_ecs(self.up_axis)
        pos = poses.positions @ to_z_up.T
        rot = to_z_up @ poses.rotations @ to_z_up.T
        if side == "right":
            pos = pos @ S_MIRROR
            rot = S_MIRROR @ rot @ S_MIRROR
            arm_names, other_shoulder, dorsal_local = rig.right, rig.left[0], rig.dorsal_right
        else:
            arm_names, other_shoulder, dorsal_local = rig.left, rig.right[0], rig.dorsal_left
        if self.dorsal_axis:
            dorsal_local = self.dorsal_axis
        dorsal_local = np.asarray(dorsal_local) / np.linalg.norm(dorsal_local)
        idx = [bvh.index(n) for n in (*arm_names, other_shoulder, rig.spine_low, rig.spine_high)]
        sh, el, wr, osh, sl, shh = idx
        joints = pos[:, idx]  # (F, 6, 3)
        dorsal = np.einsum("fij,j->fi", rot[:, wr], dorsal_local)
        # Bone lengths from the unfiltered skeleton (a low-pass bends rigid bones slightly).
        lu = float(np.median(np.linalg.norm(joints[:, 1] - joints[:, 0], axis=-1)))
        lf = float(np.median(np.linalg.norm(joints[:, 2] - joints[:, 1], axis=-1)))

        speed = np.linalg.norm(np.diff(joints[:, 2], axis=0), axis=-1) * fps
        lead = np.flatnonzero(speed[: int(self.lead_in_max_s * fps)] > self.lead_in_speed_mps)
        trim = int(lead[-1]) + 2 if lead.size else 0
        joints, dorsal = joints[trim:], dorsal[trim:]
        n_frames = joints.shape[0]
        t_src = np.arange(n_frames) / fps
        if n_frames < 4:
            raise DataError(where, "Frames", f"{n_frames} frames are too few to differentiate twice",
                            "give a clip of at least 4 frames (in practice, several seconds)")
        if self.lowpass_hz > 0:
            if self.lowpass_hz >= fps / 2:
                raise ConfigError("dataset 'mocap'", "lowpass_hz", f"{self.lowpass_hz} Hz is not below the "
                                  f"Nyquist rate of {file} ({fps / 2:.1f} Hz)", "lower dataset.lowpass_hz or set 0")
            sos = butter(4, self.lowpass_hz, fs=fps, output="sos")
            padlen = min(3 * 9, n_frames - 1)
            joints = sosfiltfilt(sos, joints, axis=0, padlen=padlen)
            dorsal = sosfiltfilt(sos, dorsal, axis=0, padlen=padlen)
        rate = self.imu.imu_rate_hz
        n = int(np.floor(t_src[-1] * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        joints_q = CubicSpline(t_src, joints, axis=0)(t)
        dorsal_q = CubicSpline(t_src, dorsal, axis=0)(t)
        l_sh, l_el, l_wr, r_sh, s_lo, s_hi = (joints_q[:, k] for k in range(6))

        torso = torso_frame(l_sh, r_sh, s_lo, s_hi, where)
        r_watch_ecs = watch_rotation(l_el, l_wr, dorsal_q, where)
        r_tcs = torso["r_world_from_tcs"]
        elbow_tcs = to_tcs(l_el, l_sh, r_tcs)
        wrist_tcs = to_tcs(l_wr, l_sh, r_tcs)
        r_watch_tcs = np.einsum("fji,fjk->fik", r_tcs, r_watch_ecs)

        self._check_arm(where, "upper_arm", lu, info.upper_arm_cm, side, info)
        self._check_arm(where, "forearm", lf, info.forearm_cm, side, info)
        arm = ArmLengths(upper_arm=lu, forearm=lf)

        trace_id = _safe_id(Path(file).stem)
        rng = _rng_for(self.seed, trace_id)
        accel, gyro, mag = synthesize_imu(t, l_wr, r_watch_ecs, self.imu, rng)
        truth = GroundTruth(t=t, elbow=elbow_tcs, wrist=wrist_tcs, quat_watch=matrix_to_quat(r_watch_tcs),
                            yaw=torso["yaw"])
        arrays = {"accel": accel.data, "gyro": gyro.data, "elbow": elbow_tcs, "wrist": wrist_tcs}
        bad = next((k for k, v in arrays.items() if not np.all(np.isfinite(v))), None)
        if bad is not None:  # e.g. a joint that jumps by kilometres between frames
            raise DataError(where, "MOTION", f"the synthesised {bad} holds NaN or inf",
                            "check the clip's units and drop frames where joints jump")
        shoulder_path = float(np.sum(np.linalg.norm(np.diff(l_sh, axis=0), axis=-1)))
        meta: dict[str, Any] = {
            "dataset": self.name, "dataset_version": self.version, "seed": self.seed,
            "user": info.subject or "unknown", "session": "free_form", "gesture": info.description,
            "repetition": 0, "source_file": file, "source_fps": fps, "low_fps": bool(fps < self.min_fps),
            "arm": side, "mirrored": side == "right", "units": info.units, "trimmed_frames": trim,
            "lowpass_hz": self.lowpass_hz,
            "torso_lean_deg_p95": float(np.percentile(torso["lean_deg"], 95)),
            "shoulder_path_m": shoulder_path,
            "yaw_range_deg": float(np.degrees(np.ptp(torso["yaw"]))),
        }
        return Trace(trace_id=trace_id, arm=arm, accel=accel, gyro=gyro, mag=mag, truth=truth, meta=meta)

    def _rig(self, names: tuple[str, ...], info: ClipInfo, where: str) -> Rig:
        wanted = info.left_arm_joints.split("/")[0] if info.left_arm_joints else None
        for key, rig in RIGS.items():
            if (wanted is None or key == wanted) and key in names:
                return rig
        raise DataError(where, "joints", "the skeleton has none of the known arm joints "
                        f"({', '.join(RIGS)})", "add the skeleton's joint names to mocap.RIGS "
                        "(shoulder, elbow, wrist per side, two spine joints, the hand's dorsal axis)")

    def _check_arm(self, where: str, name: str, measured_m: float, manifest_cm: float | None, side: str,
                   info: ClipInfo | None = None) -> None:
        # The manifest lists the left arm; a mirrored clip uses the right, which a symmetric rig
        # makes equal (checked on the shared rigs), so it is held to the same numbers. Without
        # manifest lengths the bone is held to a plausible adult length, so that a wrong unit is
        # named (with the unit that would fit) instead of being scored at 100x.
        from armtrak_bench.arm.model import PLAUSIBLE_FOREARM_M, PLAUSIBLE_UPPER_ARM_M

        unit = info.units if info is not None else self.units
        source = ("manifest.csv 'units' column of this clip" if info is not None and not self.units
                  else "dataset.units")
        lo, hi = PLAUSIBLE_UPPER_ARM_M if name == "upper_arm" else PLAUSIBLE_FOREARM_M
        target_m = manifest_cm / 100 if manifest_cm is not None else None
        plausible = (abs(measured_m * 100 - manifest_cm) <= self.arm_tolerance_cm if target_m is not None
                     else lo <= measured_m <= hi)
        if plausible:
            return
        fits = [u for u, m in UNITS_M.items() if u != unit and measured_m > 0
                and (abs(measured_m / UNITS_M[unit] * m - target_m) * 100 <= self.arm_tolerance_cm
                     if target_m is not None else lo <= measured_m / UNITS_M[unit] * m <= hi)]
        hint = f"; with units '{fits[0]}' it would be {measured_m / UNITS_M[unit] * UNITS_M[fits[0]] * 100:.1f} cm" if fits else ""
        expected = (f"the manifest {manifest_cm:.2f} cm" if manifest_cm is not None
                    else f"a plausible adult length is {lo * 100:.0f}-{hi * 100:.0f} cm")
        raise DataError(where, "units" if fits else name,
                        f"the {name.replace('_', ' ')} measures {measured_m * 100:.2f} cm ({side} arm) "
                        f"with units '{unit}', {expected}{hint}",
                        f"correct the {source}" + (f" to '{fits[0]}'" if fits else " or the joints"))
