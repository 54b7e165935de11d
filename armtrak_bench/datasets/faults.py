"""Fault injection: pure, seeded, composable Trace -> Trace transforms (issue 7, item 2).

Each fault is a small frozen dataclass whose fields are its knobs. It acts only inside its window,
``start_s`` seconds after the trace's first accelerometer sample (before any fault) for ``duration_s`` seconds
(``inf``: to the end), and it records in the trace's ``meta['faults']`` what it injected and when
(a JSON string; read it with :func:`fault_log`).

Two levels, because the trace carries raw sensor streams and the runner derives the watch
orientation in TCS (the TorsoView) with the configured orientation source *after* the dataset's
transforms:

- **Sensor faults** change the raw streams in :meth:`Fault.apply`: dropped samples and bursts,
  clock jitter, saturation, a magnetic disturbance, a gyro bias ramp.
- **Orientation faults** model a failing orientation pipeline: their :meth:`Fault.apply` only
  records them, and their :meth:`Fault.torso_view` hook changes the TorsoView. The runner applies
  every hook with one call, after building the view and before the estimator runs::

      view = orientation.torso_view(trace, rng)
      view = faults.apply_torso_faults(trace, view)

  This keeps the hooks independent of the orientation source (oracle or estimated): a view error
  is injected as the orientation error the estimators see, whatever produced the view.

Orientation errors are applied on the left, in TCS (``R' = R_err R``), and the view's linear
acceleration is recomputed as the source would have computed it with the wrong orientation:
``a' = R' f + g = R_err (a - g) + g`` with ``f = R^T (a - g)`` the accelerometer reading.

Randomness: ``apply(trace, rng)`` draws only from the rng passed in; a hook gets its own
generator seeded from a number the fault drew at ``apply`` time and stored in the log, so the
hooks are deterministic and do not disturb the runner's random stream.

Estimators must never read ``meta['faults']`` (it says where the fault is).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, Iterable, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import GRAVITY, G
from armtrak_bench.types import SensorStream, TorsoView, Trace

META_KEY = "faults"
"""Key of the fault log in ``Trace.meta``."""

ORIGIN_KEY = "faults_origin_t"
"""Key in ``Trace.meta`` of the time windows are measured from: the first accelerometer sample
of the trace as it was before the first fault (a drop at the start must not shift the windows of
the faults after it)."""

END_KEY = "faults_end_t"
"""Key in ``Trace.meta`` of the trace's last accelerometer sample before the first fault: a window
is checked against the trace as it was recorded, so that a drop that removed the tail does not
make a later fault of the same chain an error (that fault then finds no samples, and says so in
its log entry)."""

STREAMS = ("accel", "gyro", "mag")
"""Raw streams a sensor fault can act on."""


# --------------------------------------------------------------------------------------------
# helpers


def _unit(vec: Sequence[float], where: str, knob: str) -> np.ndarray:
    v = np.asarray(vec, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ConfigError(where, knob, f"{tuple(vec)!r} is not a non-zero 3-vector",
                          f"set {knob} to three finite numbers, e.g. [0, 0, 1]")
    return v / np.linalg.norm(v)


def _jsonable(value: Any) -> Any:
    """Knob values as plain JSON (tuples -> lists, inf -> 'inf') for logs and version hashes."""
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    return value


def _from_jsonable(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_from_jsonable(v) for v in value)
    if value in ("inf", "-inf", "nan"):
        return float(value)
    return value


def rotate_view(view: TorsoView, rot_err: Rotation, mask: np.ndarray, tag: str) -> TorsoView:
    """The view with R' = R_err R and a' = R_err (a - g) + g at the samples in ``mask``.

    ``rot_err`` holds one rotation per masked sample (or a single one for all of them).
    """
    if not mask.any():
        return view
    rot = Rotation.from_quat(view.quat_watch)
    quat = np.array(view.quat_watch, copy=True)
    accel = np.array(view.accel, copy=True)
    quat[mask] = (rot_err * rot[mask]).as_quat()
    accel[mask] = rot_err.apply(accel[mask] - GRAVITY) + GRAVITY
    return TorsoView(t=view.t, quat_watch=quat, accel=accel, source=f"{view.source}+{tag}",
                     facing_ok=view.facing_ok)


def _replace_stream(stream: SensorStream, t: np.ndarray, data: np.ndarray) -> SensorStream:
    return SensorStream(name=stream.name, t=t, data=data, unit=stream.unit)


# --------------------------------------------------------------------------------------------
# the base class


@dataclass(frozen=True, kw_only=True)
class Fault:
    """A fault acting inside one time window of a trace.

    Subclasses set ``name`` and override ``_apply_streams`` (sensor faults) and/or
    ``torso_view`` (orientation faults).
    """

    name: ClassVar[str] = "fault"
    torso_level: ClassVar[bool] = False
    """True if the fault acts on the TorsoView (through ``torso_view``), not on raw streams."""

    start_s: float = 0.0
    """Start of the window, seconds after the trace's first accelerometer sample (before any fault: see ORIGIN_KEY)."""
    duration_s: float = math.inf
    """Length of the window, seconds (inf: to the end of the trace)."""

    def __post_init__(self):
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            self._bad("start_s", "must be a finite number >= 0", "set start_s >= 0 seconds")
        if not (self.duration_s > 0):  # inf is allowed; NaN fails this test
            self._bad("duration_s", "must be > 0", "set duration_s > 0 seconds (inf: to the end)")

    def _bad(self, knob: str, problem: str, fix: str) -> None:
        raise ConfigError(f"fault '{self.name}'", knob, f"{getattr(self, knob)!r} {problem}", fix)

    @property
    def window(self) -> tuple[float, float]:
        """(start_s, duration_s), relative to the trace's first accelerometer sample."""
        return (self.start_s, self.duration_s)

    def params(self) -> dict[str, Any]:
        """The knob values as plain JSON."""
        return {f.name: _jsonable(getattr(self, f.name)) for f in fields(self)}

    def bounds(self, trace: Trace) -> tuple[float, float]:
        """Absolute trace times [start, end) of the window."""
        t_start = window_origin(trace) + self.start_s
        return t_start, t_start + self.duration_s

    def apply(self, trace: Trace, rng: np.random.Generator) -> Trace:
        """The trace with this fault injected, its log entry appended to meta['faults']."""
        t_start, t_end = self.bounds(trace)
        t_last = window_end(trace)
        if t_start >= t_last:
            raise DataError(f"trace '{trace.trace_id}'", f"fault '{self.name}'.start_s",
                            f"the window starts at {self.start_s:g} s but the trace lasts only "
                            f"{t_last - window_origin(trace):g} s", "use an earlier start_s or longer traces")
        hook_seed = int(rng.integers(0, 2**63 - 1))
        out, effect = self._apply_streams(trace, t_start, t_end, rng)
        if self.torso_level:
            t = out.accel.t
            effect = {"view_samples": int(np.count_nonzero((t >= t_start) & (t < t_end))), **effect}
        entry = {"fault": self.name, "start_t": _jsonable(float(t_start)),
                 "end_t": _jsonable(float(t_end)), "params": self.params(),
                 "effect": effect, "hook_seed": hook_seed}
        return _append_log(out, entry, window_origin(trace), t_last)

    def _apply_streams(self, trace: Trace, t_start: float, t_end: float,
                       rng: np.random.Generator) -> tuple[Trace, dict[str, Any]]:
        """(new trace, JSON-able effect summary). The default changes nothing."""
        return trace, {}

    def torso_view(self, view: TorsoView, t_start: float, t_end: float,
                   rng: np.random.Generator) -> TorsoView:
        """Hook applied by the runner to the orientation source's view (default: unchanged)."""
        return view


def window_origin(trace: Trace) -> float:
    """The time fault windows are measured from (see ORIGIN_KEY)."""
    return float(trace.meta.get(ORIGIN_KEY, trace.t0))


def window_end(trace: Trace) -> float:
    """The last accelerometer sample of the trace before any fault (see END_KEY)."""
    return float(trace.meta.get(END_KEY, trace.accel.t[-1]))


def _append_log(trace: Trace, entry: dict[str, Any], origin: float, end: float) -> Trace:
    log = fault_log(trace)
    log.append(entry)
    meta = dict(trace.meta)
    meta[META_KEY] = json.dumps(log, sort_keys=True)
    meta.setdefault(ORIGIN_KEY, origin)
    meta.setdefault(END_KEY, end)
    return replace(trace, meta=meta)


def fault_log(trace: Trace) -> list[dict[str, Any]]:
    """What was injected into the trace and when: one dict per fault, in order of application.

    Keys: fault (name), start_t and end_t (absolute trace times of the window [start_t, end_t),
    seconds; end_t may be 'inf' or lie past the trace end), params (knobs), effect (what changed, e.g. samples dropped per
    stream), hook_seed (seeds the fault's torso-view hook).
    """
    raw = trace.meta.get(META_KEY)
    return json.loads(raw) if raw else []


def fault_windows(trace: Trace) -> list[tuple[float, float]]:
    """The [start, end) trace times of every injected fault, in order of application, with the
    end clipped to the trace's last accelerometer sample (an empty window, end = start, for a
    fault whose window lies after the samples an earlier fault left)."""
    t_last = float(trace.accel.t[-1])
    return [(float(e["start_t"]), max(float(e["start_t"]), min(float(e["end_t"]), t_last)))
            for e in fault_log(trace)]


# --------------------------------------------------------------------------------------------
# sensor faults


@dataclass(frozen=True, kw_only=True)
class _StreamFault(Fault):
    streams: tuple[str, ...] = STREAMS
    """Which raw streams the fault acts on (any of accel, gyro, mag; absent streams are skipped)."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "streams", tuple(self.streams))
        if not self.streams or any(s not in STREAMS for s in self.streams):
            self._bad("streams", f"must be a non-empty subset of {list(STREAMS)}",
                      f"list some of {list(STREAMS)}")

    def _each_stream(self, trace: Trace, func) -> tuple[Trace, dict[str, Any]]:
        changes, effect = {}, {}
        for name in self.streams:
            stream = getattr(trace, name)
            if stream is None:
                effect[name] = "absent"
                continue
            new, count = func(stream)
            if len(new.t) < 2:
                raise DataError(f"trace '{trace.trace_id}'", f"fault '{self.name}'",
                                f"leaves {len(new.t)} samples in stream '{name}'",
                                "shorten the fault window or lower its probability")
            changes[name] = new
            effect[name] = count
        return replace(trace, **changes), effect


@dataclass(frozen=True, kw_only=True)
class DropSamples(_StreamFault):
    """Lost samples: each sample in the window is removed independently with ``probability``
    (probability 1 is a burst: the whole window becomes a gap). Each stream is thinned on its own,
    as a watch that buffers sensors separately loses them."""

    name: ClassVar[str] = "drop_samples"
    probability: float = 0.2
    """Chance that a sample in the window is lost, in (0, 1]."""

    def __post_init__(self):
        super().__post_init__()
        if not (0 < self.probability <= 1):
            self._bad("probability", "is not in (0, 1]", "set probability in (0, 1]")

    def _apply_streams(self, trace, t_start, t_end, rng):
        def drop(stream):
            inside = (stream.t >= t_start) & (stream.t < t_end)
            lost = inside & (rng.random(len(stream.t)) < self.probability)
            return _replace_stream(stream, stream.t[~lost], stream.data[~lost]), int(lost.sum())

        out, effect = self._each_stream(trace, drop)
        return out, {"dropped": effect}


@dataclass(frozen=True, kw_only=True)
class DropBurst(DropSamples):
    """A burst of lost samples: every sample in the window is removed, leaving a gap."""

    name: ClassVar[str] = "drop_burst"
    probability: float = 1.0
    """Chance that a sample in the window is lost; 1 for a burst."""


@dataclass(frozen=True, kw_only=True)
class ClockJitter(_StreamFault):
    """Timestamp noise: each timestamp in the window moves by Gaussian noise of ``sigma_ms``,
    clipped to 0.49 times the interval to either neighbour so that the samples keep their order
    (a reordering would be a different fault). The sample values are unchanged."""

    name: ClassVar[str] = "clock_jitter"
    sigma_ms: float = 2.0
    """Standard deviation of the timestamp error before clipping, milliseconds."""

    def __post_init__(self):
        super().__post_init__()
        if not (math.isfinite(self.sigma_ms) and self.sigma_ms > 0):
            self._bad("sigma_ms", "must be a positive number", "set sigma_ms > 0 milliseconds")

    def _apply_streams(self, trace, t_start, t_end, rng):
        def jitter(stream):
            t = stream.t
            gaps = np.diff(t)
            # Bound by the nearer neighbour: |e_i| < 0.49 min(dt_{i-1}, dt_i) keeps t strictly
            # increasing, since t_{i+1} + e_{i+1} - t_i - e_i > dt_i (1 - 2 * 0.49) > 0.
            near = np.minimum(np.r_[gaps[:1], gaps], np.r_[gaps, gaps[-1:]])
            noise = np.clip(rng.normal(0.0, self.sigma_ms * 1e-3, len(t)), -0.49 * near, 0.49 * near)
            inside = (t >= t_start) & (t < t_end)
            new_t = np.where(inside, t + noise, t)
            shift = np.abs(new_t - t)
            return (_replace_stream(stream, new_t, stream.data),
                    {"samples": int(inside.sum()), "max_shift_ms": float(shift.max() * 1e3)})

        out, effect = self._each_stream(trace, jitter)
        return out, {"jittered": effect}


@dataclass(frozen=True, kw_only=True)
class Saturation(Fault):
    """Sensor range limits: each axis of the accelerometer and gyroscope clips at its full scale
    inside the window (a phone-class IMU configured for 16 g and 2000 deg/s by default)."""

    name: ClassVar[str] = "saturation"
    accel_limit_g: float = 16.0
    """Accelerometer full scale per axis, in g (9.80665 m/s^2); inf: no clipping."""
    gyro_limit_dps: float = 2000.0
    """Gyroscope full scale per axis, deg/s; inf: no clipping."""

    def __post_init__(self):
        super().__post_init__()
        for knob in ("accel_limit_g", "gyro_limit_dps"):
            if not (getattr(self, knob) > 0):
                self._bad(knob, "must be > 0", f"set {knob} > 0 (inf: no clipping)")

    def _apply_streams(self, trace, t_start, t_end, rng):
        changes, effect = {}, {}
        for name, limit in (("accel", self.accel_limit_g * G),
                            ("gyro", math.radians(self.gyro_limit_dps))):
            stream = getattr(trace, name)
            inside = ((stream.t >= t_start) & (stream.t < t_end))[:, None]
            clipped = np.where(inside, np.clip(stream.data, -limit, limit), stream.data)
            changes[name] = _replace_stream(stream, stream.t, clipped)
            effect[name] = int(np.count_nonzero(clipped != stream.data))
        return replace(trace, **changes), {"clipped_values": effect}


def _envelope(t: np.ndarray, t_start: float, t_end: float, ramp_s: float) -> np.ndarray:
    """Trapezoid in [0, 1]: 0 outside the window, rising and falling linearly over ramp_s."""
    inside = (t >= t_start) & (t < t_end)
    if ramp_s <= 0:
        return inside.astype(float)
    rise = np.clip((t - t_start) / ramp_s, 0.0, 1.0)
    fall = np.clip((t_end - t) / ramp_s, 0.0, 1.0)
    return np.where(inside, np.minimum(rise, fall), 0.0)


@dataclass(frozen=True, kw_only=True)
class MagneticDisturbance(Fault):
    """A ferromagnetic object near the watch (a tool in the hand, a steel desk): inside the window
    the magnetometer reads m' = m + e(t) (D m + b), with b a hard-iron offset and D a soft-iron
    distortion, both in the watch frame, and e(t) a trapezoid that ramps in and out over
    ``ramp_s`` as the object approaches and leaves. No-op on traces without a magnetometer."""

    name: ClassVar[str] = "magnetic"
    offset_ut: tuple[float, float, float] = (40.0, -25.0, 30.0)
    """Hard-iron offset b in the watch frame, uT (the Earth's field is about 25-65 uT)."""
    distortion: tuple[float, ...] = (0.3, 0.1, 0.0, 0.1, -0.2, 0.0, 0.0, 0.0, 0.25)
    """Soft-iron matrix D (row-major 3x3) added to the identity, dimensionless."""
    ramp_s: float = 0.5
    """Seconds over which the disturbance builds up and fades at the window's edges (0: a step)."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "offset_ut", tuple(float(v) for v in self.offset_ut))
        object.__setattr__(self, "distortion", tuple(float(v) for v in self.distortion))
        if len(self.offset_ut) != 3 or not np.all(np.isfinite(self.offset_ut)):
            self._bad("offset_ut", "is not three finite numbers", "set offset_ut to [bx, by, bz] uT")
        if len(self.distortion) != 9 or not np.all(np.isfinite(self.distortion)):
            self._bad("distortion", "is not nine finite numbers",
                      "set distortion to a row-major 3x3 matrix (nine numbers)")
        if not (math.isfinite(self.ramp_s) and self.ramp_s >= 0):
            self._bad("ramp_s", "must be a finite number >= 0", "set ramp_s >= 0 seconds")

    def _apply_streams(self, trace, t_start, t_end, rng):
        if trace.mag is None:
            return trace, {"mag": "absent"}
        m = trace.mag.data
        env = _envelope(trace.mag.t, t_start, t_end, self.ramp_s)[:, None]
        d = np.asarray(self.distortion).reshape(3, 3)
        new = m + env * (m @ d.T + np.asarray(self.offset_ut))
        return (replace(trace, mag=_replace_stream(trace.mag, trace.mag.t, new)),
                {"mag_samples": int(np.count_nonzero(env > 0))})


# --------------------------------------------------------------------------------------------
# orientation faults


@dataclass(frozen=True, kw_only=True)
class OrientationDrift(Fault):
    """Slow orientation drift, at either level (or both):

    - raw: a gyro bias that grows linearly inside the window, ``gyro_bias_ramp_dps_per_s`` times
      the time since the window started, about ``gyro_axis`` (watch frame); it vanishes after
      the window. Sources that integrate the gyro drift quadratically until corrected.
    - view: the TorsoView's orientation turns about ``torso_axis`` (TCS, default z: a heading
      drift, the error gravity cannot correct) at ``torso_rate_deg_per_s`` inside the window and
      is re-anchored (error 0) after it, as when the facing-direction module re-fixes the heading.
    """

    name: ClassVar[str] = "drift"
    torso_level: ClassVar[bool] = True
    torso_rate_deg_per_s: float = 3.0
    """Drift rate of the view's orientation, deg/s (0: leave the view alone)."""
    torso_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Axis of the view's drift in TCS."""
    gyro_bias_ramp_dps_per_s: float = 0.0
    """Growth of the gyro bias, deg/s per second (0: leave the gyro alone)."""
    gyro_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Axis of the gyro bias in the watch frame."""

    def __post_init__(self):
        super().__post_init__()
        for knob in ("torso_axis", "gyro_axis"):
            object.__setattr__(self, knob, tuple(float(v) for v in getattr(self, knob)))
            _unit(getattr(self, knob), f"fault '{self.name}'", knob)
        for knob in ("torso_rate_deg_per_s", "gyro_bias_ramp_dps_per_s"):
            if not math.isfinite(getattr(self, knob)):
                self._bad(knob, "must be finite", f"set {knob} to a number (0: off)")

    def _apply_streams(self, trace, t_start, t_end, rng):
        if self.gyro_bias_ramp_dps_per_s == 0:
            return trace, {}
        t = trace.gyro.t
        inside = (t >= t_start) & (t < t_end)
        bias = np.where(inside, np.radians(self.gyro_bias_ramp_dps_per_s) * (t - t_start), 0.0)
        axis = _unit(self.gyro_axis, f"fault '{self.name}'", "gyro_axis")
        new = trace.gyro.data + bias[:, None] * axis
        peak = float(np.degrees(np.abs(bias).max()))
        return (replace(trace, gyro=_replace_stream(trace.gyro, t, new)),
                {"gyro_samples": int(inside.sum()), "peak_bias_dps": peak})

    def torso_view(self, view, t_start, t_end, rng):
        if self.torso_rate_deg_per_s == 0:
            return view
        mask = (view.t >= t_start) & (view.t < t_end)
        angle = np.radians(self.torso_rate_deg_per_s) * (view.t[mask] - t_start)
        axis = _unit(self.torso_axis, f"fault '{self.name}'", "torso_axis")
        return rotate_view(view, Rotation.from_rotvec(angle[:, None] * axis), mask, self.name)


@dataclass(frozen=True, kw_only=True)
class CloudMiss(Fault):
    """An orientation error so large that the point cloud misses the true elbow: inside the
    window the view's orientation is turned by ``angle_deg`` about ``axis_tcs`` (left-multiplied,
    in TCS), e.g. a heading that jumped by 120 degrees. The error ends with the window.

    Measured on a smooth free-form motion (tests/unit/test_faults.py), a heading error of 90 deg
    still leaves the true elbow inside the cloud at ~5% of the steps (median miss 37 deg), 120
    deg at ~1% (median miss 52 deg, the cloud empty at ~9%): hence the default of 120."""

    name: ClassVar[str] = "cloud_miss"
    torso_level: ClassVar[bool] = True
    angle_deg: float = 120.0
    """Size of the orientation error, degrees."""
    axis_tcs: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Axis of the error in TCS."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "axis_tcs", tuple(float(v) for v in self.axis_tcs))
        _unit(self.axis_tcs, f"fault '{self.name}'", "axis_tcs")
        if not (math.isfinite(self.angle_deg) and 0 < abs(self.angle_deg) <= 180):
            self._bad("angle_deg", "is not in (0, 180] in magnitude", "set angle_deg in (0, 180]")

    def torso_view(self, view, t_start, t_end, rng):
        mask = (view.t >= t_start) & (view.t < t_end)
        axis = _unit(self.axis_tcs, f"fault '{self.name}'", "axis_tcs")
        return rotate_view(view, Rotation.from_rotvec(np.radians(self.angle_deg) * axis), mask,
                           self.name)


UNREACHABLE_ROTVEC_DEG = (105.86, 75.87, -118.0)
"""A watch orientation (rotation vector of R_watch in TCS, degrees) that no posture inside the
range of motion produces. Found by a search maximising the cloud tolerance at which its cloud
(point_cloud.exact_cloud, 3000 directions) stops being empty: about 13 degrees, the largest found
(so an orientation filter error below that can never make an empty cloud). The forearm points
down, out to the left and slightly back, the watch face backward and inward: a forearm twisted
past full pronation. Uniformly sampled postures miss it by more (about 24 degrees from 1.5
million samples): the nearest postures sit at corners of the range of motion that uniform
sampling rarely reaches."""


@dataclass(frozen=True, kw_only=True)
class EmptyCloud(Fault):
    """An orientation outside the range of motion: inside the window the view reports the fixed
    watch orientation ``rotvec_deg`` (TCS), whose point cloud is empty; the linear acceleration
    is recomputed with it, as a source holding that orientation would."""

    name: ClassVar[str] = "empty_cloud"
    torso_level: ClassVar[bool] = True
    rotvec_deg: tuple[float, float, float] = UNREACHABLE_ROTVEC_DEG
    """R_watch reported inside the window, as a rotation vector in TCS, degrees."""

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "rotvec_deg", tuple(float(v) for v in self.rotvec_deg))
        if len(self.rotvec_deg) != 3 or not np.all(np.isfinite(self.rotvec_deg)):
            self._bad("rotvec_deg", "is not three finite numbers", "set rotvec_deg to [x, y, z] degrees")

    def torso_view(self, view, t_start, t_end, rng):
        mask = (view.t >= t_start) & (view.t < t_end)
        target = Rotation.from_rotvec(np.radians(self.rotvec_deg))
        rot_err = target * Rotation.from_quat(view.quat_watch[mask]).inv()  # R_err R = target
        return rotate_view(view, rot_err, mask, self.name)


# --------------------------------------------------------------------------------------------
# registry, chains, the runner's hook


FAULTS: Mapping[str, type[Fault]] = {
    cls.name: cls
    for cls in (DropSamples, DropBurst, ClockJitter, Saturation, MagneticDisturbance,
                OrientationDrift, CloudMiss, EmptyCloud)
}
"""Every fault by name: the only classes a fault config may instantiate."""

TARGETS: Mapping[str, type[Fault]] = {f"{__name__}.{cls.__name__}": cls for cls in FAULTS.values()}
"""The documented ``_target_`` paths of fault configs."""


def make_fault(spec: Mapping[str, Any]) -> Fault:
    """One fault from a config mapping ``{_target_: armtrak_bench.datasets.faults.X, knob: value, ...}``.

    Only the classes in TARGETS are instantiated; anything else is refused (a config is data,
    not code).
    """
    spec = dict(spec)
    target = spec.pop("_target_", None)
    if target not in TARGETS:
        raise ConfigError("faults config", "_target_", f"{target!r} is not a known fault",
                          f"use one of {sorted(TARGETS)}")
    cls = TARGETS[target]
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise ConfigError(f"fault '{cls.name}'", unknown[0], "is not a knob of this fault",
                          f"use only {sorted(known)}")
    return cls(**{k: _from_jsonable(list(v) if isinstance(v, (list, tuple)) else v)
                  for k, v in spec.items()})


def chain_from_config(transforms: Iterable[Mapping[str, Any]] | None) -> tuple[Fault, ...]:
    """The fault chain of a ``faults`` config group entry (its ``transforms`` list; plain
    lists of dicts or OmegaConf containers)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(transforms, (DictConfig, ListConfig)):
        transforms = OmegaConf.to_container(transforms, resolve=True)
    return tuple(make_fault(t) for t in (transforms or ()))


def apply_chain(trace: Trace, chain: Sequence[Fault], rng: np.random.Generator) -> Trace:
    """Apply the faults in order; each draws from its own child of ``rng``."""
    for fault, child in zip(chain, rng.spawn(len(chain))):
        trace = fault.apply(trace, child)
    return trace


def apply_torso_faults(trace: Trace, view: TorsoView) -> TorsoView:
    """The runner's one call: apply the torso-view hooks of every fault logged in the trace.

    A no-op for traces without faults. Deterministic (each hook's rng is seeded from its log).
    """
    for entry in fault_log(trace):
        cls = FAULTS.get(entry["fault"])
        if cls is None:
            raise DataError(f"trace '{trace.trace_id}'", "meta.faults",
                            f"names an unknown fault {entry['fault']!r}",
                            "regenerate the trace with this version of armtrak_bench")
        if not cls.torso_level:
            continue
        fault = cls(**{k: _from_jsonable(v) for k, v in entry["params"].items()})
        view = fault.torso_view(view, float(entry["start_t"]), float(entry["end_t"]),
                                np.random.default_rng(entry["hook_seed"]))
    return view


def chain_names() -> list[str]:
    """The named fault chains of the ``faults`` config group (conf/faults/*.yaml)."""
    from armtrak_bench.paths import CONF_DIR

    return sorted(p.stem for p in (CONF_DIR / "faults").glob("*.yaml"))


def load_chain_config(name: str) -> dict[str, Any]:
    """conf/faults/NAME.yaml as a plain dict {name, seed, transforms} (parsed as data only)."""
    from omegaconf import OmegaConf

    from armtrak_bench.paths import CONF_DIR

    names = chain_names()
    if name not in names:
        raise ConfigError("faults config", "name", f"{name!r} is not a fault chain",
                          f"use one of {names} (conf/faults/*.yaml)")
    cfg = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "faults" / f"{name}.yaml"), resolve=True)
    chain_from_config(cfg.get("transforms"))  # validate now, with the config's name in errors
    return cfg
