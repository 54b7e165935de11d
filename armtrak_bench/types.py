"""Data types shared by every dataset, estimator and metric (DESIGN.md section 5).

All are frozen dataclasses; their arrays are stored as read-only views so that nothing downstream
can change a trace in place. Positions are metres in TCS, times seconds from the trace start,
quaternions scalar-last (x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from .arm_model import ArmLengths
from .errors import DataError


def _frozen(name: str, owner: str, value: Any, ndim: int, width: int | None = None) -> np.ndarray:
    """A read-only float view of value, checked for shape and finiteness."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != ndim or (width is not None and arr.shape[-1] != width):
        want = f"(N, {width})" if width is not None else "(N,)"
        raise DataError(owner, name, f"has shape {arr.shape}, expected {want}",
                        "pass one row per sample with the listed number of columns")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.reshape(arr.shape[0], -1)).any(axis=1))[0])
        raise DataError(owner, name, f"has NaN or inf values (first at row {bad})",
                        "drop or interpolate the bad samples before building the trace")
    view = arr.view()
    view.flags.writeable = False
    return view


def _check_times(t: np.ndarray, owner: str, n: int) -> None:
    if t.shape[0] != n:
        raise DataError(owner, "t", f"has {t.shape[0]} timestamps for {n} samples",
                        "give exactly one timestamp per sample")
    if n > 1 and not np.all(np.diff(t) > 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise DataError(owner, "t", f"timestamps are not strictly increasing (at sample {i + 1}: "
                        f"{t[i + 1]!r} after {t[i]!r})", "sort the samples and drop duplicates")


@dataclass(frozen=True)
class SensorStream:
    """One sampled signal: timestamps (N,) and values (N, k) with a declared unit."""

    name: str
    """What the stream is: 'accel', 'gyro', 'mag', 'linear_accel', 'rotation_vector', ..."""
    t: np.ndarray
    """Timestamps, seconds, strictly increasing."""
    data: np.ndarray
    """Samples (N, k) in the watch frame unless the name says otherwise."""
    unit: str
    """'m/s^2', 'rad/s', 'uT' or 'quat_xyzw'."""

    def __post_init__(self):
        owner = f"stream '{self.name}'"
        data = np.asarray(self.data, dtype=float)
        object.__setattr__(self, "data", _frozen("data", owner, data, 2))
        object.__setattr__(self, "t", _frozen("t", owner, self.t, 1))
        _check_times(self.t, owner, self.data.shape[0])

    @property
    def rate_hz(self) -> float:
        """Mean sampling rate."""
        return (len(self.t) - 1) / (self.t[-1] - self.t[0]) if len(self.t) > 1 else float("nan")


@dataclass(frozen=True)
class GroundTruth:
    """What the estimators must recover, in TCS, on its own time base."""

    t: np.ndarray
    elbow: np.ndarray
    """(M, 3) elbow position in TCS, m (the shoulder is the origin)."""
    wrist: np.ndarray
    """(M, 3) wrist (watch) position in TCS, m."""
    quat_watch: np.ndarray
    """(M, 4) R_watch in TCS (columns: watch axes), scalar-last quaternion."""
    yaw: np.ndarray
    """(M,) torso facing yaw psi, rad: R_ecs_from_tcs = Rz(psi)."""

    def __post_init__(self):
        owner = "ground truth"
        object.__setattr__(self, "t", _frozen("t", owner, self.t, 1))
        n = self.t.shape[0]
        for name, width in (("elbow", 3), ("wrist", 3), ("quat_watch", 4)):
            arr = _frozen(name, owner, getattr(self, name), 2, width)
            if arr.shape[0] != n:
                raise DataError(owner, name, f"has {arr.shape[0]} rows for {n} timestamps",
                                "give one row per ground-truth timestamp")
            object.__setattr__(self, name, arr)
        yaw = _frozen("yaw", owner, np.broadcast_to(np.asarray(self.yaw, float), (n,)), 1)
        object.__setattr__(self, "yaw", yaw)
        _check_times(self.t, owner, n)


@dataclass(frozen=True)
class TorsoView:
    """What the orientation pipeline hands the estimators: the watch in the torso frame.

    Built by an orientation source (oracle, gyro integration, AHRS filter, ... followed by the
    facing-direction module) from the raw streams; never from ground truth except by the oracle.
    """

    t: np.ndarray
    """(N,) timestamps, the accelerometer's."""
    quat_watch: np.ndarray
    """(N, 4) estimated R_watch in TCS, scalar-last."""
    accel: np.ndarray
    """(N, 3) linear acceleration of the wrist in TCS, gravity removed, m/s^2: R f + g."""
    source: str
    """Name of the orientation source that produced it, e.g. 'oracle'."""
    facing_ok: np.ndarray | None = None
    """(N,) bool, False where the facing-direction module had no fix yet (None: always fixed)."""

    def __post_init__(self):
        owner = f"torso view '{self.source}'"
        object.__setattr__(self, "t", _frozen("t", owner, self.t, 1))
        object.__setattr__(self, "quat_watch", _frozen("quat_watch", owner, self.quat_watch, 2, 4))
        object.__setattr__(self, "accel", _frozen("accel", owner, self.accel, 2, 3))
        _check_times(self.t, owner, self.quat_watch.shape[0])
        if self.accel.shape[0] != self.t.shape[0]:
            raise DataError(owner, "accel", "length differs from t", "give one row per timestamp")


@dataclass(frozen=True)
class Trace:
    """One recording of one user's left arm (right-arm data are mirrored by the loader)."""

    trace_id: str
    """Unique within its dataset; safe as a file name (letters, digits, '-', '_', '.')."""
    arm: ArmLengths
    accel: SensorStream
    """Specific force in the watch frame, m/s^2: f = R_w^T (a - g)."""
    gyro: SensorStream
    """Angular velocity in the watch frame, rad/s."""
    mag: SensorStream | None = None
    """Magnetic field in the watch frame, uT; None where the watch has no magnetometer."""
    truth: GroundTruth | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    """user, session, gesture, repetition, dataset, dataset_version, seed, ... (JSON-able scalars)."""
    torso: TorsoView | None = None
    """Filled by the runner's orientation source; estimators read the watch in TCS from here."""
    fused: Mapping[str, SensorStream] = field(default_factory=dict)
    """Optional Android-style fused streams ('linear_accel', 'rotation_vector'), by name."""

    def __post_init__(self):
        import re

        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,199}", self.trace_id or ""):
            raise DataError(f"trace '{self.trace_id}'", "trace_id",
                            "is not a safe identifier (it becomes a file name)",
                            "use letters, digits, '-', '_' and '.', starting with a letter or digit")
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        object.__setattr__(self, "fused", MappingProxyType(dict(self.fused)))

    @property
    def t0(self) -> float:
        return float(self.accel.t[0])

    @property
    def duration(self) -> float:
        """Seconds covered by the accelerometer."""
        return float(self.accel.t[-1] - self.accel.t[0])

    def without_truth(self) -> "Trace":
        """The same trace with ground truth removed: what an estimator is allowed to see."""
        return replace(self, truth=None)

    def with_torso(self, torso: TorsoView) -> "Trace":
        return replace(self, torso=torso)


@dataclass(frozen=True)
class Estimates:
    """An estimator's output: one elbow and wrist per output step, and when each was emitted."""

    t: np.ndarray
    """(K,) trace time the estimate refers to, seconds."""
    elbow: np.ndarray
    """(K, 3) TCS, m."""
    wrist: np.ndarray
    """(K, 3) TCS, m."""
    emitted_at: np.ndarray
    """(K,) trace time at which the estimate of t[k] became available; latency = emitted_at - t."""
    info: Mapping[str, Any] = field(default_factory=dict)
    """Diagnostics (JSON-able), e.g. {'lattice_resets': 0}."""

    def __post_init__(self):
        owner = "estimates"
        object.__setattr__(self, "t", _frozen("t", owner, self.t, 1))
        n = self.t.shape[0]
        for name, width in (("elbow", 3), ("wrist", 3)):
            arr = _frozen(name, owner, getattr(self, name), 2, width)
            if arr.shape[0] != n:
                raise DataError(owner, name, f"has {arr.shape[0]} rows for {n} times",
                                "emit one row per output time")
            object.__setattr__(self, name, arr)
        emitted = _frozen("emitted_at", owner, np.broadcast_to(self.emitted_at, (n,)), 1)
        object.__setattr__(self, "emitted_at", emitted)
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))
