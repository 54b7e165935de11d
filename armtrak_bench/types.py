"""Data types shared by every dataset, estimator and metric (docs/conventions.md sec. 6.1).

All are frozen dataclasses; their arrays are stored as read-only views so that nothing downstream
can change a trace in place. Positions are metres in TCS, times seconds from the trace start,
quaternions scalar-last (x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.errors import DataError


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
    posterior: "Posterior | None" = None
    """Optional per-step weighted support of the elbow/wrist posterior (docs/scoring.md); None
    for estimators that give a point estimate only."""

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
        if self.posterior is not None and self.posterior.n_steps != n:
            raise DataError(owner, "posterior", f"has {self.posterior.n_steps} steps for {n} times",
                            "give one posterior row per output time")


POSTERIOR_KINDS = ("marginal", "fixed_lag_marginal", "particles", "cloud", "beam")
"""What a posterior's support points are (docs/scoring.md): the smoother's grid marginals (offline
or fixed-lag), a particle filter's weighted particles, averaging's prior-weighted cloud, beam
search's beam with normalised scores (a filtering distribution: step k given data up to k)."""


@dataclass(frozen=True)
class Posterior:
    """Per-step weighted support points of the elbow (and wrist) posterior, padded to S per step.

    Row k holds the points of output step k; padding rows have weight 0 (and position 0). The
    wrist support is ``elbow + forearm[k]`` (the estimator's forearm vector of the step) unless
    the estimator gives each point its own wrist (the joint-angle filter). float32 positions keep
    a 3-minute trace at 5 Hz with S = 256 under 4 MB.
    """

    elbow: np.ndarray
    """(K, S, 3) float32 support points, TCS, m."""
    weight: np.ndarray
    """(K, S) float32, non-negative, each row summing to 1 (to float32 round-off)."""
    kind: str
    """One of POSTERIOR_KINDS."""
    bandwidth_m: float
    """Std of the Gaussian kernel of the posterior's stated density (log score), m."""
    forearm: np.ndarray | None = None
    """(K, 3) forearm vector per step, m: wrist support = elbow support + forearm."""
    wrist_points: np.ndarray | None = None
    """(K, S, 3) float32 wrist of each support point, when not elbow + forearm."""

    def __post_init__(self):
        owner = "posterior"
        e = np.asarray(self.elbow, dtype=np.float32)
        w = np.asarray(self.weight, dtype=np.float32)
        if e.ndim != 3 or e.shape[2] != 3 or w.shape != e.shape[:2]:
            raise DataError(owner, "elbow", f"has shape {e.shape} with weights {w.shape}",
                            "give elbow (K, S, 3) and weight (K, S)")
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(w)) and np.all(w >= 0)):
            raise DataError(owner, "weight", "has NaN, inf or negative values",
                            "give finite points and non-negative weights")
        sums = w.sum(axis=1, dtype=np.float64)
        if w.shape[0] and np.max(np.abs(sums - 1.0)) > 1e-4:
            k = int(np.argmax(np.abs(sums - 1.0)))
            raise DataError(owner, "weight", f"row {k} sums to {sums[k]:.6f}, not 1",
                            "normalise each step's weights")
        if self.kind not in POSTERIOR_KINDS:
            raise DataError(owner, "kind", f"{self.kind!r} is unknown", f"use one of {POSTERIOR_KINDS}")
        if not (np.isfinite(self.bandwidth_m) and self.bandwidth_m > 0):
            raise DataError(owner, "bandwidth_m", f"{self.bandwidth_m!r} is not > 0", "give the kernel std in m")
        if (self.forearm is None) == (self.wrist_points is None):
            raise DataError(owner, "forearm", "exactly one of forearm and wrist_points must be given",
                            "pass the per-step forearm vectors, or one wrist per support point")
        if self.forearm is not None:
            object.__setattr__(self, "forearm", _frozen("forearm", owner, self.forearm, 2, 3))
        else:
            wp = np.asarray(self.wrist_points, dtype=np.float32)
            if wp.shape != e.shape or not np.all(np.isfinite(wp)):
                raise DataError(owner, "wrist_points", f"has shape {wp.shape}, expected {e.shape}",
                                "give one finite wrist per support point")
            wp.flags.writeable = False
            object.__setattr__(self, "wrist_points", wp)
        e.flags.writeable = False
        w.flags.writeable = False
        object.__setattr__(self, "elbow", e)
        object.__setattr__(self, "weight", w)

    @property
    def n_steps(self) -> int:
        return int(self.weight.shape[0])

    def wrist(self) -> np.ndarray:
        """(K, S, 3) wrist support points (float32)."""
        if self.wrist_points is not None:
            return self.wrist_points
        return self.elbow + self.forearm.astype(np.float32)[:, None, :]

    def nbytes(self) -> int:
        extra = 0 if self.wrist_points is None else self.wrist_points.nbytes
        return int(self.elbow.nbytes + self.weight.nbytes + extra)


def thin_support(points: np.ndarray, weights: np.ndarray, cap: int, mode: str = "top"
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At most ``cap`` of the weighted points (n, 3), renormalised: (points, weights, source index).

    mode 'top' keeps the largest weights (grid marginals: smooth, the tail beyond cap points
    holds little mass); 'systematic' takes cap evenly spaced quantiles of the cumulative weight
    (offset 1/2, so no random draw: the estimators' rng streams stay untouched) and merges
    repeats -- for particles, whose equal weights after resampling make 'top' an arbitrary, and
    after systematic resampling spatially biased, subset.
    """
    w = np.asarray(weights, dtype=float)
    total = w.sum()
    if not (total > 0):
        raise ValueError("weights sum to zero")
    w = w / total
    nz = np.flatnonzero(w > 0)
    if nz.size <= cap:
        return points[nz], w[nz], nz
    if mode == "top":
        # kind='stable' on -w: among equal weights the lowest index wins, reproducibly.
        keep = np.sort(np.argsort(-w, kind="stable")[:cap])
        kw = w[keep]
        return points[keep], kw / kw.sum(), keep
    if mode == "systematic":
        cs = np.cumsum(w)
        pos = (np.arange(cap) + 0.5) / cap
        idx = np.minimum(np.searchsorted(cs, pos, side="right"), w.size - 1)
        # idx is sorted (positions increase): runs of repeats, cheaper than np.unique's sort.
        first = np.flatnonzero(np.concatenate(([True], idx[1:] != idx[:-1])))
        counts = np.diff(np.append(first, cap))
        uniq = idx[first]
        return points[uniq], counts / float(cap), uniq
    raise ValueError(f"unknown thinning mode {mode!r}")


class PosteriorBuilder:
    """Collects the support of each step into padded (K, S, 3) / (K, S) arrays."""

    def __init__(self, n_steps: int, cap: int, mode: str = "top", wrist: bool = False):
        self.cap, self.mode = int(cap), mode
        self.elbow = np.zeros((n_steps, self.cap, 3), dtype=np.float32)
        self.weight = np.zeros((n_steps, self.cap), dtype=np.float32)
        self.wrist = np.zeros((n_steps, self.cap, 3), dtype=np.float32) if wrist else None
        self.filled = np.zeros(n_steps, dtype=bool)
        self.count = np.zeros(n_steps, dtype=np.int64)  # support points used per row

    def set(self, k: int, points: np.ndarray, weights: np.ndarray,
            wrist_points: np.ndarray | None = None) -> None:
        p, w, src = thin_support(np.asarray(points), weights, self.cap, self.mode)
        n = len(w)
        self.elbow[k, :n] = p
        self.elbow[k, n:] = 0.0
        self.weight[k, :n] = w
        self.weight[k, n:] = 0.0
        if self.wrist is not None:
            self.wrist[k, :n] = np.asarray(wrist_points)[src]
            self.wrist[k, n:] = 0.0
        # float32 weights: renormalise after the cast so rows sum to 1 to float32 precision.
        self.weight[k, :n] /= self.weight[k, :n].sum(dtype=np.float64)
        self.filled[k] = True
        self.count[k] = n

    def copy_row(self, k: int, src: int) -> None:
        self.elbow[k], self.weight[k] = self.elbow[src], self.weight[src]
        if self.wrist is not None:
            self.wrist[k] = self.wrist[src]
        self.filled[k] = True
        self.count[k] = self.count[src]

    def build(self, kind: str, bandwidth_m: float, forearm: np.ndarray | None = None) -> Posterior:
        if not self.filled.all():
            missing = np.flatnonzero(~self.filled)[:5].tolist()
            raise RuntimeError(f"posterior rows {missing} were never set")
        # Trim padding columns that no step uses (by count: a tiny weight may be 0 in float32).
        s = max(1, int(self.count.max())) if len(self.count) else 1
        return Posterior(elbow=self.elbow[:, :s], weight=self.weight[:, :s], kind=kind,
                         bandwidth_m=float(bandwidth_m), forearm=forearm,
                         wrist_points=None if self.wrist is None else self.wrist[:, :s])


def check_support_knob(est, knob: str = "posterior_support") -> None:
    """Validate an estimator's support-cap knob (0 disables the posterior)."""
    v = getattr(est, knob)
    est._require(knob, isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 100_000,
                 "an integer in [0, 100000] (0: no posterior)")
