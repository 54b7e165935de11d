"""Orientation sources (OEM + FDM of the paper's Fig. 6): raw trace -> TorsoView.

Every source turns a trace into the watch orientation in TCS and the wrist's linear acceleration
in TCS (``R f + g``). Selected by the ``orientation`` config group. The oracle is the only source
allowed to read ground truth; it adds a slowly varying orientation error so that estimators can
be stressed with a known error level.

The estimated sources (``EstimatedOrientation``: gyro, complementary, a3 here; madgwick, mahony,
ekf in ahrs_adapter.py) run an earth-frame filter (OEM) and then the facing step: the
facing-direction module (facing.py), or with ``facing='oracle'`` the true torso yaw, the one
documented exception to truth-blindness, used by the ablation's "estimated orientation, true
facing" arm. ``orientation_metrics`` scores a run against ground truth. See
docs/sensor_pipeline.md.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.orientation.facing import FacingDetector, FacingTrack, facing_metrics
from armtrak_bench.arm.frames import GRAVITY, G, angle_between_rotations_deg, rot_z
from armtrak_bench.types import TorsoView, Trace


def linear_accel_tcs(quat_watch_tcs: np.ndarray, specific_force: np.ndarray) -> np.ndarray:
    """a = R f + g: the wrist's linear acceleration in TCS from the accelerometer (N, 3)."""
    # Copy: scipy's apply refuses the read-only views that Trace stores.
    return Rotation.from_quat(quat_watch_tcs).apply(np.array(specific_force, dtype=float)) + GRAVITY


def smooth_rotation_noise(n: int, fs: float, noise_deg: float, corr_time_s: float,
                          rng: np.random.Generator) -> Rotation:
    """n small rotations whose angle has rms ``noise_deg`` and correlation time ``corr_time_s``.

    Each axis component of the rotation vector is a stationary first-order Gauss-Markov process
    (discrete AR(1)), which models the slowly wandering error of a real orientation filter better
    than independent per-sample noise.
    """
    if noise_deg <= 0:
        return Rotation.identity(n)
    sigma = np.radians(noise_deg) / np.sqrt(3.0)  # per axis, so that the angle rms is noise_deg
    alpha = np.exp(-1.0 / (fs * corr_time_s)) if corr_time_s > 0 else 0.0
    drive = rng.normal(0.0, sigma * np.sqrt(1 - alpha**2), size=(n, 3))
    x = np.empty((n, 3))
    x[0] = rng.normal(0.0, sigma, size=3)
    for i in range(1, n):  # n is at most a few 1e5; a python loop over 3-vectors is fine here
        x[i] = alpha * x[i - 1] + drive[i]
    return Rotation.from_rotvec(x)


class OrientationSource(abc.ABC):
    """Raw trace -> TorsoView."""

    name: str = "orientation"
    causal: ClassVar[bool] = False
    """True: at every sample where the view's ``facing_ok`` holds (everywhere when it is None),
    the view depends only on the samples up to that one (the orientation conformance test checks
    it on a truncated trace). The FDM back-fills the yaw before its first fix, so the claim starts
    there."""

    @abc.abstractmethod
    def torso_view(self, trace: Trace, rng: np.random.Generator) -> TorsoView:
        """Watch orientation and linear acceleration in TCS at the accelerometer's timestamps."""


@dataclass(frozen=True)
class OracleOrientation(OrientationSource):
    """Ground-truth watch orientation in TCS, optionally with a smooth error."""

    noise_deg: float = 0.0
    """RMS angle of the orientation error, degrees (0: exact truth)."""
    corr_time_s: float = 2.0
    """Correlation time of the error, seconds (0: independent per sample)."""
    name: str = "oracle"

    def __post_init__(self):
        if not (np.isfinite(self.noise_deg) and 0 <= self.noise_deg <= 90):
            raise ConfigError("orientation 'oracle'", "noise_deg", f"{self.noise_deg!r} is out of range",
                              "set orientation.noise_deg to a value in [0, 90] degrees")
        if not (np.isfinite(self.corr_time_s) and self.corr_time_s >= 0):
            raise ConfigError("orientation 'oracle'", "corr_time_s", f"{self.corr_time_s!r} is negative",
                              "set orientation.corr_time_s >= 0 seconds")

    def torso_view(self, trace: Trace, rng: np.random.Generator) -> TorsoView:
        if trace.truth is None:
            raise DataError(f"trace '{trace.trace_id}'", "truth",
                            "has no ground-truth orientation, which the oracle source needs",
                            "choose an estimated orientation source (orientation=...) for this dataset")
        truth = trace.truth
        # The oracle exists only where the truth does: a recording longer than its truth
        # (crop_to_truth=false) gets a view of the truth's span, never a clamped, frozen orientation.
        keep = (trace.accel.t >= truth.t[0]) & (trace.accel.t <= truth.t[-1])
        if keep.sum() < 2:
            raise DataError(f"trace '{trace.trace_id}'", "truth",
                            "does not overlap the accelerometer's samples, so the oracle has no orientation",
                            "check the recording's time offsets or sync")
        t = trace.accel.t[keep]
        # Truth may sit on its own time base: interpolate orientations by slerp.
        from scipy.spatial.transform import Slerp

        tq = np.clip(t, truth.t[0], truth.t[-1])
        rot = Slerp(truth.t, Rotation.from_quat(truth.quat_watch))(tq)
        if self.noise_deg > 0:
            fs = trace.accel.rate_hz
            rot = rot * smooth_rotation_noise(len(t), fs, self.noise_deg, self.corr_time_s, rng)
        quat = rot.as_quat()
        return TorsoView(t=t, quat_watch=quat, accel=linear_accel_tcs(quat, trace.accel.data[keep]),
                         source="oracle" if self.noise_deg == 0 else f"oracle+{self.noise_deg:g}deg")


# ---------------------------------------------------------------------------------------------
# Estimated orientation (OEM): raw streams -> R_watch in an earth frame -> FDM -> TCS.
# ---------------------------------------------------------------------------------------------

FACING_CHOICES = ("fdm", "oracle")


def resample_stream(stream, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of a SensorStream's components onto times t (held at the ends)."""
    return np.stack([np.interp(t, stream.t, stream.data[:, j]) for j in range(stream.data.shape[1])],
                    axis=1)


def triad_ecs(f_watch: np.ndarray, m_watch: np.ndarray | None) -> np.ndarray:
    """R_ecs_from_watch (ENU) from one specific-force and one magnetometer vector (watch frame).

    At rest f is "up" in the watch frame; east = m x up (the field points north and down), north =
    up x east. The rows of R are the ECS axes in watch coordinates. Without a magnetometer the
    heading is arbitrary: the watch-frame direction closest to watch x (else y) that is
    horizontal is taken as east, which gives a deterministic tilt-only rotation.
    """
    up = np.asarray(f_watch, float) / np.linalg.norm(f_watch)
    ref = None
    if m_watch is not None:
        ref = np.cross(m_watch, up)
    if ref is None or np.linalg.norm(ref) < 1e-9:
        base = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        ref = base - up * (base @ up)
    east = ref / np.linalg.norm(ref)
    north = np.cross(up, east)
    return np.stack([east, north, up])


def estimate_field_reference(f_watch: np.ndarray, m_watch: np.ndarray,
                             acc_tol: float = 0.5) -> tuple[float, float]:
    """(strength uT, dip rad, positive down) of the field from raw samples, where |f| is near 1 g.

    The angle between up (f) and the field is 90 deg + dip. A data-driven reference: no truth.
    """
    fn = np.linalg.norm(f_watch, axis=1)
    mn = np.linalg.norm(m_watch, axis=1)
    quiet = np.abs(fn - G) < acc_tol
    if not quiet.any():
        quiet = np.ones_like(fn, dtype=bool)
    cos_um = np.einsum("ij,ij->i", f_watch[quiet], m_watch[quiet]) / (fn[quiet] * mn[quiet])
    return float(np.median(mn)), float(np.median(np.arcsin(np.clip(-cos_um, -1, 1))))


@njit(cache=True)
def _exp_so3(v):
    """Rodrigues: rotation matrix of rotation vector v (3,)."""
    th = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = -v[2], v[1], v[2], -v[0], -v[1], v[0]
    if th < 1e-12:
        return np.eye(3) + k
    a = np.sin(th) / th
    b = (1.0 - np.cos(th)) / (th * th)
    return np.eye(3) + a * k + b * (k @ k)


GYRO_RULES = ("forward", "trapezoid")


def interval_rates(gyro: np.ndarray, rule: str) -> np.ndarray:
    """(N, 3) body rate to apply over [t_{k-1}, t_k] at row k (row 0 is unused).

    'forward': the project's simulator convention (imu.py): sample k is the constant rate over
    [t_k, t_{k+1}], so interval k-1 -> k uses sample k-1 and integration is exact. 'trapezoid':
    for gyros that sample the instantaneous rate, the mean of the two end samples.
    """
    g = np.asarray(gyro, dtype=float)
    out = np.empty_like(g)
    out[0] = g[0]
    if rule == "forward":
        out[1:] = g[:-1]
    elif rule == "trapezoid":
        out[1:] = 0.5 * (g[:-1] + g[1:])
    else:
        raise ConfigError("orientation", "gyro_rule", f"{rule!r} is not one of {GYRO_RULES}",
                          "set orientation.gyro_rule=forward or trapezoid")
    return out


@njit(cache=True)
def fuse_kernel(t, rates, acc, mag, r0, acc_gain, mag_gain, agree_rad=np.inf, agree_growth=0.0):
    """Gyro integration with per-sample accelerometer (tilt) and magnetometer (heading) corrections.

    R_k = R_{k-1} Exp(rates[k] dt) (body-frame rates over the interval, see interval_rates);
    then, if acc_gain[k] > 0,
    R is rotated in the earth frame by that fraction of the angle between R f_k and up; if
    mag_gain[k] > 0, about up by that fraction of the heading of the horizontal part of R m_k
    (east of north). Gains are fractions in [0, 1] per sample. Returns (N, 3, 3) R_ecs_from_watch.

    Agreement gate (A3): a tilt correction is applied only if the measured up is within
    agree_rad + agree_growth * (time since the last applied tilt correction) of the predicted
    up; the growth lets the gate reopen after gyro drift has exceeded the base tolerance.
    Heading corrections follow the same gate (they rely on the tilt). inf: no gate.
    """
    n = t.shape[0]
    out = np.empty((n, 3, 3))
    r = r0.copy()
    out[0] = r
    t_last = t[0]
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        w = rates[k] * dt
        r = r @ _exp_so3(w)
        agreed = True
        if acc_gain[k] > 0.0:
            f = acc[k]
            v = r @ f
            nv = np.sqrt(v @ v)
            if nv > 0.0:
                v = v / nv
                ax = np.array([v[1], -v[0], 0.0])  # v x up
                s = np.sqrt(ax @ ax)
                ang = np.arctan2(s, v[2])
                agreed = ang <= agree_rad + agree_growth * (t[k] - t_last)
                if agreed:
                    t_last = t[k]
                    if s > 1e-12:
                        r = _exp_so3(ax * (acc_gain[k] * ang / s)) @ r
        if mag_gain[k] > 0.0 and agreed:
            h = r @ mag[k]
            if h[0] * h[0] + h[1] * h[1] > 0.0:
                err = np.arctan2(h[0], h[1])
                r = _exp_so3(np.array([0.0, 0.0, mag_gain[k] * err])) @ r
        if k % 256 == 0:  # re-orthonormalise against round-off (Gram-Schmidt on the columns)
            c0 = r[:, 0].copy()
            c0 /= np.sqrt(c0 @ c0)
            c1 = r[:, 1].copy()
            c1 -= (c0 @ c1) * c0
            c1 /= np.sqrt(c1 @ c1)
            r[:, 0], r[:, 1], r[:, 2] = c0, c1, np.cross(c0, c1)
        out[k] = r
    return out


@dataclass(frozen=True)
class EarthOrientation:
    """An OEM's output: the watch in the filter's earth frame at the accelerometer timestamps."""

    t: np.ndarray
    r_ecs: np.ndarray
    """(N, 3, 3) R_ecs_from_watch (columns: watch axes in the earth frame)."""
    heading_known: bool
    """True if the earth frame's heading is ENU's (magnetometer used); False: arbitrary heading."""


@dataclass(frozen=True)
class PipelineResult:
    """Everything one estimated-orientation run produced, for metrics and the ablation."""

    earth: EarthOrientation
    facing: FacingTrack | None
    view: TorsoView


@dataclass(frozen=True)
class EstimatedOrientation(OrientationSource):
    """Base of the estimated sources: an earth-frame filter (OEM) followed by the facing step.

    ``facing='fdm'`` runs the facing-direction module on the filter output (no ground truth).
    ``facing='oracle'`` is the ablation's "estimated orientation, true facing" arm: it reads the
    true torso yaw ``trace.truth.yaw`` (the one documented exception to "only the oracle reads
    truth") and needs a filter whose heading is ENU's, i.e. one that uses the magnetometer.
    """

    facing: str = "fdm"
    """'fdm' (facing-direction module) or 'oracle' (true torso yaw, for the ablation)."""
    fdm: FacingDetector = FacingDetector()
    """Knobs of the facing-direction module."""
    init_s: float = 0.25
    """The initial orientation is TRIAD on the mean accel (and mag) of the first init_s seconds."""
    gyro_rule: str = "forward"
    """How gyro samples map to intervals: 'forward' (the simulator's convention, exact there) or
    'trapezoid' (instantaneous-rate gyros); see interval_rates."""
    name: str = "estimated"

    def _check_common(self) -> None:
        where = f"orientation '{self.name}'"
        if self.facing not in FACING_CHOICES:
            raise ConfigError(where, "facing", f"{self.facing!r} is not one of {FACING_CHOICES}",
                              "set orientation.facing=fdm or orientation.facing=oracle")
        if self.gyro_rule not in GYRO_RULES:
            raise ConfigError(where, "gyro_rule", f"{self.gyro_rule!r} is not one of {GYRO_RULES}",
                              "set orientation.gyro_rule=forward or trapezoid")
        if not (np.isfinite(self.init_s) and self.init_s >= 0):
            raise ConfigError(where, "init_s", f"{self.init_s!r} is negative",
                              "set orientation.init_s >= 0 seconds")

    def __post_init__(self):
        self._check_common()

    @abc.abstractmethod
    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        """R_watch in the filter's earth frame at the accelerometer timestamps."""

    # Helpers shared by the filters.
    def _streams(self, trace: Trace, need_mag: bool):
        t = trace.accel.t
        gyro = trace.gyro.data if np.array_equal(trace.gyro.t, t) else resample_stream(trace.gyro, t)
        mag = None
        if trace.mag is not None:
            mag = resample_stream(trace.mag, t)
        elif need_mag:
            raise DataError(f"trace '{trace.trace_id}'", "mag",
                            f"has no magnetometer, which orientation '{self.name}' needs",
                            "choose a filter that works without one (gyro, complementary with "
                            "use_mag=false, madgwick/mahony with use_mag=false, a3) or a dataset with mag")
        # Writable contiguous copies: the kernels and ahrs do not take read-only views.
        return (np.array(t, dtype=float), interval_rates(gyro, self.gyro_rule),
                np.array(trace.accel.data, dtype=float), None if mag is None else np.array(mag))

    def _initial(self, t, gyro, acc, mag) -> np.ndarray:
        """TRIAD on the accel (and mag) of the first init_s seconds, averaged in the first
        sample's watch frame (each sample is rotated back by the gyro-integrated relative
        rotation), so that a trace that starts moving does not bias the start."""
        k = int(np.searchsorted(t, t[0] + self.init_s, side="right"))
        k = max(k, 1)
        zeros = np.zeros(k)
        rel = fuse_kernel(t[:k], gyro[:k], acc[:k], acc[:k], np.eye(3), zeros, zeros)
        f0 = np.einsum("nij,nj->i", rel, acc[:k]) / k
        m0 = None if mag is None else np.einsum("nij,nj->i", rel, mag[:k]) / k
        return triad_ecs(f0, m0)

    def run(self, trace: Trace) -> PipelineResult:
        """Filter, facing step and TorsoView; deterministic (no randomness is used)."""
        earth = self.earth_orientation(trace)
        if self.facing == "oracle":
            if trace.truth is None:
                raise DataError(f"trace '{trace.trace_id}'", "truth",
                                "has no ground-truth yaw, which facing=oracle needs",
                                "set orientation.facing=fdm")
            if not earth.heading_known:
                raise ConfigError(f"orientation '{self.name}'", "facing",
                                  "oracle facing needs an earth frame with a known heading, but this "
                                  "filter runs without the magnetometer",
                                  "use facing=fdm, or a filter with the magnetometer enabled")
            yaw = np.interp(earth.t, trace.truth.t, np.unwrap(trace.truth.yaw))
            track = None
        else:
            track = self.fdm.track(earth.t, earth.r_ecs, resample_stream(trace.gyro, earth.t),
                                   np.array(trace.accel.data))
            yaw = track.yaw
        r_tcs = rot_z(-yaw) @ earth.r_ecs
        quat = Rotation.from_matrix(r_tcs).as_quat()
        view = TorsoView(t=earth.t, quat_watch=quat, accel=linear_accel_tcs(quat, trace.accel.data),
                         source=f"{self.name}+{self.facing}",
                         facing_ok=None if track is None else track.ok)
        return PipelineResult(earth=earth, facing=track, view=view)

    def torso_view(self, trace: Trace, rng: np.random.Generator) -> TorsoView:
        return self.run(trace).view


def _gain(dt: float, tau: float) -> float:
    """Per-sample correction fraction for a first-order time constant tau (0: no correction)."""
    return 0.0 if tau <= 0 or not np.isfinite(tau) else float(min(1.0, dt / tau))


@dataclass(frozen=True)
class GyroOrientation(EstimatedOrientation):
    """Plain gyro integration from a TRIAD start: drifts with the gyro bias, never corrected."""

    causal: ClassVar[bool] = True

    use_mag: bool = True
    """Use the magnetometer for the initial heading (if the trace has one)."""
    name: str = "gyro"

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        t, gyro, acc, mag = self._streams(trace, need_mag=False)
        mag = mag if self.use_mag else None
        zeros = np.zeros(len(t))
        r = fuse_kernel(t, gyro, acc, np.zeros_like(acc), self._initial(t, gyro, acc, mag), zeros, zeros)
        return EarthOrientation(t=t, r_ecs=r, heading_known=mag is not None)


@dataclass(frozen=True)
class ComplementaryOrientation(EstimatedOrientation):
    """Gyro integration pulled toward the accelerometer's tilt and the magnetometer's heading.

    Corrections are applied at every sample with first-order time constants; linear acceleration
    of the wrist leaks into the tilt in proportion to 1 / tau_acc.
    """

    causal: ClassVar[bool] = True
    tau_acc_s: float = 2.0
    """Time constant of the tilt correction, seconds (larger: trust the gyro longer)."""
    tau_mag_s: float = 5.0
    """Time constant of the heading correction, seconds."""
    use_mag: bool = True
    """Use the magnetometer (initial heading and heading correction) if the trace has one."""
    name: str = "complementary"

    def __post_init__(self):
        self._check_common()
        for knob in ("tau_acc_s", "tau_mag_s"):
            v = getattr(self, knob)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"orientation '{self.name}'", knob, f"{v!r} is not positive",
                                  f"set orientation.{knob} > 0 seconds")

    def _gains(self, t, acc, mag):
        dt = float(np.median(np.diff(t)))
        ka = np.full(len(t), _gain(dt, self.tau_acc_s))
        km = np.full(len(t), _gain(dt, self.tau_mag_s) if mag is not None else 0.0)
        return ka, km

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        t, gyro, acc, mag = self._streams(trace, need_mag=False)
        mag = mag if self.use_mag else None
        ka, km = self._gains(t, acc, mag)
        r = fuse_kernel(t, gyro, acc, np.zeros_like(acc) if mag is None else mag,
                        self._initial(t, gyro, acc, mag), ka, km)
        return EarthOrientation(t=t, r_ecs=r, heading_known=mag is not None)


@dataclass(frozen=True)
class A3Orientation(ComplementaryOrientation):
    """A3-style fusion (Zhou et al., MobiCom 2014): gyro first, corrected only when trustworthy.

    The accelerometer corrects the tilt only at samples where |f| is within ``acc_tol`` of 1 g
    and the watch turns slowly (then f is nearly pure gravity); the magnetometer corrects the
    heading only where its strength and its dip against the measured gravity match the trace's
    field reference (estimated from the raw data, see ``estimate_field_reference``) within
    tolerances, which rejects magnetic disturbances. Corrections use the short time constants.
    """

    causal: ClassVar[bool] = False  # the field reference is a median over the whole trace
    tau_acc_s: float = 0.5
    """Time constant of the tilt correction at trusted samples, seconds."""
    tau_mag_s: float = 1.0
    """Time constant of the heading correction at trusted samples, seconds."""
    acc_tol: float = 0.3
    """Largest | |f| - g | for a trusted accelerometer sample, m/s^2."""
    gyro_tol_rad_s: float = 1.0
    """Largest gyro norm for a trusted accelerometer sample, rad/s."""
    mag_tol_uT: float = 3.0
    """Largest deviation of |m| from the reference strength for a trusted magnetometer sample, uT."""
    dip_tol_deg: float = 5.0
    """Largest deviation of the dip from the reference for a trusted magnetometer sample, deg."""
    still_s: float = 0.1
    """The accelerometer is trusted only where |f| stayed within acc_tol of 1 g over this window
    (centred), so that brief passes of |f| through 1 g during motion do not count, seconds."""
    agree_deg: float = 2.0
    """A tilt correction needs the measured up within this angle of the gyro-predicted up, deg
    (rejects accelerations perpendicular to gravity, which leave |f| near 1 g)..."""
    agree_growth_deg_s: float = 2.0
    """...plus this many degrees per second since the last accepted correction (gyro drift)."""
    name: str = "a3"

    def __post_init__(self):
        super().__post_init__()
        for knob in ("acc_tol", "gyro_tol_rad_s", "mag_tol_uT", "dip_tol_deg", "still_s",
                     "agree_deg", "agree_growth_deg_s"):
            v = getattr(self, knob)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"orientation '{self.name}'", knob, f"{v!r} is not positive",
                                  f"set orientation.{knob} > 0")

    def _gains_a3(self, t, gyro, acc, mag):
        dt = float(np.median(np.diff(t)))
        fn = np.linalg.norm(acc, axis=1)
        near_g = np.abs(fn - G) < self.acc_tol
        half = max(0, int(round(self.still_s / dt / 2)))
        if half:  # every sample of the centred window must be near 1 g (a running minimum)
            from scipy.ndimage import minimum_filter1d

            near_g = minimum_filter1d(near_g.astype(np.uint8), 2 * half + 1, mode="nearest") > 0
        acc_ok = near_g & (np.linalg.norm(gyro, axis=1) < self.gyro_tol_rad_s)
        ka = np.where(acc_ok, _gain(dt, self.tau_acc_s), 0.0)
        km = np.zeros(len(t))
        if mag is not None:
            strength, dip = estimate_field_reference(acc, mag, self.acc_tol)
            mn = np.linalg.norm(mag, axis=1)
            cos_um = np.einsum("ij,ij->i", acc, mag) / (fn * mn)
            dip_k = np.arcsin(np.clip(-cos_um, -1, 1))
            mag_ok = (acc_ok & (np.abs(mn - strength) < self.mag_tol_uT)
                      & (np.abs(dip_k - dip) < np.radians(self.dip_tol_deg)))
            km = np.where(mag_ok, _gain(dt, self.tau_mag_s), 0.0)
        return ka, km

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        t, gyro, acc, mag = self._streams(trace, need_mag=False)
        mag = mag if self.use_mag else None
        ka, km = self._gains_a3(t, gyro, acc, mag)
        r = fuse_kernel(t, gyro, acc, np.zeros_like(acc) if mag is None else mag,
                        self._initial(t, gyro, acc, mag), ka, km, np.radians(self.agree_deg),
                        np.radians(self.agree_growth_deg_s))
        return EarthOrientation(t=t, r_ecs=r, heading_known=mag is not None)


def orientation_metrics(trace: Trace, result: PipelineResult) -> dict[str, float]:
    """Per-trace errors of an orientation pipeline against ground truth (degrees).

    forearm_err: angle between estimated and true watch x (the forearm direction) in TCS;
    orient_err: full geodesic angle between estimated and true R_watch in TCS; earth_* the same in
    ECS (truth R_ecs = Rz(yaw) R_tcs), NaN when the filter's heading is arbitrary; tilt_err:
    the angle between estimated and true gravity direction in the watch frame (heading-free).
    Facing metrics come from ``facing.facing_metrics`` when the filter's heading is ENU's.
    """
    if trace.truth is None:
        raise DataError(f"trace '{trace.trace_id}'", "truth", "has no ground truth to score against",
                        "score orientation on simulated or motion-capture traces")
    from scipy.spatial.transform import Slerp

    truth = trace.truth
    t = result.view.t
    tq = np.clip(t, truth.t[0], truth.t[-1])
    r_true = Slerp(truth.t, Rotation.from_quat(truth.quat_watch))(tq).as_matrix()
    yaw_true = np.interp(tq, truth.t, np.unwrap(truth.yaw))
    r_est = Rotation.from_quat(result.view.quat_watch).as_matrix()
    fx = np.einsum("nij,nij->n", r_est[:, :, :1], r_true[:, :, :1])
    forearm = np.degrees(np.arccos(np.clip(fx, -1, 1)))
    orient = angle_between_rotations_deg(r_est, r_true)
    r_true_ecs = rot_z(yaw_true) @ r_true
    up_est = result.earth.r_ecs[:, 2, :]  # up in watch coordinates = third row
    up_true = r_true_ecs[:, 2, :]
    tilt = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", up_est, up_true), -1, 1)))
    out = {
        "forearm_err_deg_median": float(np.median(forearm)),
        "forearm_err_deg_p90": float(np.percentile(forearm, 90)),
        "orient_err_deg_median": float(np.median(orient)),
        "tilt_err_deg_median": float(np.median(tilt)),
    }
    if result.earth.heading_known:
        out["earth_orient_err_deg_median"] = float(np.median(
            angle_between_rotations_deg(result.earth.r_ecs, r_true_ecs)))
        if result.facing is not None:
            out.update(facing_metrics(result.facing, yaw_true, t))
    else:
        out["earth_orient_err_deg_median"] = float("nan")
    if result.facing is not None and "facing_no_fix_s" not in out:
        dt = np.diff(t, append=t[-1])
        out["facing_no_fix_s"] = float(dt[~result.facing.ok].sum())
    return out


# ---------------------------------------------------------------------------------------------
# The watch's own fusion: Android's rotation vector / game rotation vector (orientation=fused).
# ---------------------------------------------------------------------------------------------

ROTATION_VECTOR_KINDS = ("rotation_vector", "game_rotation_vector")
"""The kinds of a fused rotation-vector stream (meta 'rotation_vector_kind'): Android's
TYPE_ROTATION_VECTOR (ENU, heading referenced to the magnetometer) and TYPE_GAME_ROTATION_VECTOR
(no magnetometer: the heading's reference is arbitrary and drifts slowly)."""
DEFAULT_ROTATION_VECTOR_KIND = "rotation_vector"
"""A recording's rotation_vector.csv is TYPE_ROTATION_VECTOR unless its meta.json says otherwise
(the recording format has always described that file so)."""


def rotation_vector_kind(trace: Trace) -> str:
    """The declared kind of the trace's fused rotation vector (DataError if it is not a kind)."""
    kind = trace.meta.get("rotation_vector_kind", DEFAULT_ROTATION_VECTOR_KIND)
    if kind not in ROTATION_VECTOR_KINDS:
        raise DataError(f"trace '{trace.trace_id}'", "rotation_vector_kind",
                        f"{kind!r} is not one of {ROTATION_VECTOR_KINDS}",
                        "declare \"rotation_vector_kind\": \"rotation_vector\" (Android "
                        "TYPE_ROTATION_VECTOR) or \"game_rotation_vector\" in meta.json")
    return kind


def body_rates_from_rotations(t: np.ndarray, rot: Rotation) -> tuple[np.ndarray, np.ndarray]:
    """(midpoint times (N-1,), body rates (N-1, 3) rad/s) of consecutive rotations: log(R_k^T R_k+1)/dt."""
    dt = np.diff(t)
    return t[:-1] + 0.5 * dt, (rot[:-1].inv() * rot[1:]).as_rotvec() / dt[:, None]


def estimate_stream_delay(t_rot: np.ndarray, rot: Rotation, t_gyro: np.ndarray, gyro: np.ndarray,
                          max_delay_s: float, step_s: float = 0.001) -> float:
    """Delay (s, >= 0) of a rotation stream behind the gyroscope, from their body rates.

    The rate implied by consecutive rotations at time t is compared with the gyro rate at t - d
    (linear interpolation; the gyro's sample times as given) for d on a grid of ``step_s`` in
    [0, max_delay_s]; the d of least squared difference is refined by a parabola through its
    neighbours. Needs motion: on a still trace every d fits and 0 is returned.
    """
    tm, w = body_rates_from_rotations(np.asarray(t_rot, float), rot)
    delays = np.arange(0.0, max_delay_s + 0.5 * step_s, step_s)
    keep = (tm - max_delay_s >= t_gyro[0]) & (tm <= t_gyro[-1])
    if keep.sum() < 10 or np.max(np.linalg.norm(w[keep], axis=1)) < 1e-3:
        return 0.0
    tm, w = tm[keep], w[keep]
    cost = np.array([np.mean(np.sum((w - resample_stream_arrays(t_gyro, gyro, tm - d)) ** 2, axis=1))
                     for d in delays])
    i = int(np.argmin(cost))
    if 0 < i < len(delays) - 1:
        c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
        den = c0 - 2 * c1 + c2
        if den > 0:
            return float(delays[i] + 0.5 * step_s * (c0 - c2) / den)
    return float(delays[i])


def resample_stream_arrays(t: np.ndarray, data: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, k) samples at times t onto tq (held at the ends)."""
    return np.stack([np.interp(tq, t, data[:, j]) for j in range(data.shape[1])], axis=1)


@dataclass(frozen=True)
class FusedOrientation(EstimatedOrientation):
    """The watch's own sensor fusion: the recording's fused rotation vector (Trace.fused).

    The stream is R_ecs_from_watch as scalar-last quaternions (recorded.py has already applied
    ``sensor_to_watch`` and the right-wrist mirroring, so Android's device frame is the watch
    frame here). Its kind comes from the trace's meta 'rotation_vector_kind' (meta.json; default
    rotation_vector). TYPE_ROTATION_VECTOR's earth frame is ENU with a magnetometer heading, so
    ``facing='oracle'`` can use it; TYPE_GAME_ROTATION_VECTOR's heading is arbitrary and drifts,
    so only the facing-direction module fixes the torso yaw (as for the magnetometer-free filters:
    Rz(-psi) R_ecs does not depend on the heading offset).

    The fused stream lags the raw sensors (the OS filters and buffers it): by default the delay
    is estimated per trace from the gyroscope (``estimate_stream_delay``) and the stream is read
    that much later, then slerped onto the accelerometer's timestamps.

    Linear acceleration: R f + g from the fused orientation and the raw accelerometer, like every
    other source, rather than the recording's linear_accel stream: the raw accelerometer is on the
    timestamps the TorsoView uses, and R f + g is consistent with the orientation the estimators
    get, whereas Android's linear acceleration subtracts the OS's own gravity estimate with the
    OS's delay. (A recording with only the fused pair gets an accelerometer derived by the loader
    as f = lin + R^T (0, 0, g), for which R f + g is the recording's linear_accel turned into the
    earth frame.)
    """

    latency_s: float | None = None
    """Delay of the fused stream behind the raw sensors, s; None estimates it per trace from the
    gyroscope (the stream is then read that much later)."""
    max_latency_s: float = 0.2
    """Largest delay the estimate considers, s."""
    use_heading: bool = True
    """Trust a TYPE_ROTATION_VECTOR's magnetometer heading (needed by facing='oracle'); False
    treats it as arbitrary, like the game rotation vector's."""
    name: str = "fused"

    def __post_init__(self):
        self._check_common()
        where = f"orientation '{self.name}'"
        if self.latency_s is not None and not (isinstance(self.latency_s, (int, float))
                                               and np.isfinite(self.latency_s) and 0 <= self.latency_s <= 1):
            raise ConfigError(where, "latency_s", f"{self.latency_s!r} is not a delay in [0, 1] s",
                              "set orientation.latency_s to seconds in [0, 1], or null to estimate it")
        if not (isinstance(self.max_latency_s, (int, float)) and 0 < self.max_latency_s <= 1):
            raise ConfigError(where, "max_latency_s", f"{self.max_latency_s!r} is out of range",
                              "set orientation.max_latency_s in (0, 1] s")
        if not isinstance(self.use_heading, bool):
            raise ConfigError(where, "use_heading", f"{self.use_heading!r} is not a boolean",
                              "set orientation.use_heading=true or false")

    def _stream(self, trace: Trace):
        rv = trace.fused.get("rotation_vector")
        if rv is None:
            have = ", ".join(sorted(trace.fused)) or "none"
            raise DataError(f"trace '{trace.trace_id}'", "fused.rotation_vector",
                            f"has no fused rotation-vector stream (fused streams: {have}), which "
                            f"orientation '{self.name}' reads",
                            "choose another orientation source (orientation=complementary, madgwick, "
                            "a3, ...), or record the watch's rotation vector (rotation_vector.csv; "
                            "simulated: dataset.fused.kind=rotation_vector)")
        return rv, rotation_vector_kind(trace)

    def delay(self, trace: Trace) -> float:
        """The fused stream's delay used for this trace, s (the knob, or the gyro-based estimate)."""
        if self.latency_s is not None:
            return float(self.latency_s)
        rv, _ = self._stream(trace)
        gyro = np.asarray(trace.gyro.data, float)
        t_g = np.asarray(trace.gyro.t, float)
        if self.gyro_rule == "forward":  # sample k is the rate over [t_k, t_k+1]: its time is the midpoint
            t_g = t_g + 0.5 * np.median(np.diff(t_g))
        return estimate_stream_delay(rv.t, Rotation.from_quat(rv.data), t_g, gyro, self.max_latency_s)

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        from scipy.spatial.transform import Slerp

        rv, kind = self._stream(trace)
        t = np.array(trace.accel.t, dtype=float)
        d = self.delay(trace)
        rot = Slerp(rv.t, Rotation.from_quat(rv.data))(np.clip(t + d, rv.t[0], rv.t[-1]))
        return EarthOrientation(t=t, r_ecs=rot.as_matrix(),
                                heading_known=kind == "rotation_vector" and self.use_heading)


# ---------------------------------------------------------------------------------------------
# Ground-truth orientation for skeleton datasets: gyro smoothness, skeleton direction.
# ---------------------------------------------------------------------------------------------

def rotation_rate_rms_deg(t: np.ndarray, quat: np.ndarray) -> float:
    """RMS angular rate (deg/s) of a rotation sequence: |log(R_k^T R_k+1)| / dt over its intervals."""
    _, w = body_rates_from_rotations(np.asarray(t, float), Rotation.from_quat(quat))
    return float(np.degrees(np.sqrt(np.mean(np.sum(w**2, axis=1)))))


def integrate_gyro(t: np.ndarray, gyro: np.ndarray, rule: str = "trapezoid") -> np.ndarray:
    """(N, 3, 3) rotations G_k of the watch relative to its first sample (G_0 = I) from the gyro."""
    t = np.array(t, dtype=float)
    zeros = np.zeros(len(t))
    dummy = np.zeros((len(t), 3))
    return fuse_kernel(t, interval_rates(gyro, rule), dummy, dummy, np.eye(3), zeros, zeros)


def anchored_rotations(t: np.ndarray, base: np.ndarray, forearm_world: np.ndarray, f_watch: np.ndarray,
                       window_s: float, forearm_sigma_deg: float = 5.0,
                       gravity_sigma_deg: float = 15.0) -> np.ndarray:
    """R_world_from_watch = C_k base_k, with C_k a slowly varying correction fitted to anchors.

    ``base`` (N, 3, 3) carries the high frequencies (integrated gyro, or a fused rotation vector);
    the anchors carry the absolute direction: the skeleton forearm (watch x, world unit vectors
    (N, 3)) and gravity (the specific force f_watch (N, 3): R f = a - g, whose window average is
    nearly -g because a bounded motion's mean acceleration is small). C_k solves the weighted
    Wahba problem over a Gaussian window of std ``window_s`` about sample k (inf: one C for the
    whole trace), with weights 1 / sigma^2 per vector pair; the sum of the pairs' outer products
    is low-passed and each C_k read off its SVD. Offline (the window is centred): ground truth only.
    """
    t = np.asarray(t, float)
    base = np.asarray(base, float)
    n = len(t)
    ex = base[:, :, 0]  # base_k e_x
    g_body = np.einsum("nij,nj->ni", base, np.asarray(f_watch, float)) / G
    up = np.array([0.0, 0.0, 1.0])
    a = 1.0 / np.radians(forearm_sigma_deg) ** 2
    b = 1.0 / np.radians(gravity_sigma_deg) ** 2
    pairs = a * np.einsum("ni,nj->nij", np.asarray(forearm_world, float), ex) \
        + b * np.einsum("i,nj->nij", up, g_body)
    if np.isfinite(window_s):
        from scipy.ndimage import gaussian_filter1d

        fs = (n - 1) / (t[-1] - t[0]) if n > 1 else 1.0
        sigma = max(window_s * fs, 1e-6)
        # mode='constant': near the ends the window is cut, not mirrored (the SVD ignores the scale).
        acc = gaussian_filter1d(pairs.reshape(n, 9), sigma, axis=0, mode="constant", truncate=4.0).reshape(n, 3, 3)
    else:
        acc = np.broadcast_to(pairs.sum(axis=0), (n, 3, 3))
    u, _, vt = np.linalg.svd(acc)
    det = np.sign(np.linalg.det(u @ vt))
    dmat = np.zeros((n, 3, 3))
    dmat[:, 0, 0] = dmat[:, 1, 1] = 1.0
    dmat[:, 2, 2] = det
    c = u @ dmat @ vt
    return c @ base
