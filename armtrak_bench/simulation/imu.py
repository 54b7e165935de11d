"""IMU synthesis: world-frame positions and rotations -> accelerometer, gyroscope, magnetometer.

Frames follow docs/conventions.md sec. 2 (ECS = East-North-Up; watch x along the forearm):

- accelerometer: specific force in the watch frame, f = R^T (a - g), g = (0, 0, -9.80665) m/s^2,
  so a watch at rest reads +9.81 m/s^2 along whichever of its axes points up;
- gyroscope: angular velocity in the watch frame, rad/s;
- magnetometer: R^T m_ecs, uT, with m_ecs pointing north (+y) and down (inclination below the
  horizontal).

The functions take arbitrary world positions (the wrist in ECS), so a dataset may include torso
motion of the shoulder; the simulator keeps the shoulder fixed. The noise model (white noise from
a noise density, a constant per-trace offset, a bias random walk) is documented on ``ImuSpec`` and
in docs/simulator.md.

Gyro convention (read this before integrating): sample k is the constant body rate over
[t_k, t_{k+1}], w_k = log(R_k^T R_{k+1}) / (t_{k+1} - t_k), so that R_{k+1} = R_k exp([w_k]x dt_k)
reproduces the rotations exactly; the last sample repeats the one before it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G, GRAVITY
from armtrak_bench.types import SensorStream

UG = G * 1e-6
"""One micro-g in m/s^2."""
MG = G * 1e-3
"""One milli-g in m/s^2."""


@dataclass(frozen=True)
class ImuSpec:
    """A watch-class IMU (numbers from the BMI160 / BMM150 class of sensors; see docs/simulator.md).

    White noise of density D (per sqrt(Hz)) sampled at rate fs has a per-sample standard deviation
    D * sqrt(fs / 2): the sensor's anti-aliasing filter limits the band to the Nyquist frequency.
    """

    imu_rate_hz: float = 200.0
    """Accelerometer and gyroscope sampling rate, Hz (ArmTrak: 200)."""
    mag_rate_hz: float = 100.0
    """Magnetometer sampling rate, Hz (ArmTrak: 100)."""
    accel_noise_ug: float = 180.0
    """Accelerometer noise density, ug/sqrt(Hz) (BMI160: 180; MPU-6500: 300)."""
    gyro_noise_dps: float = 0.008
    """Gyroscope noise density, deg/s/sqrt(Hz) (BMI160: 0.007; watch-class range 0.007-0.01)."""
    accel_offset_mg: float = 20.0
    """Standard deviation of the constant per-trace, per-axis accelerometer offset, mg (datasheets:
    tens of mg before calibration)."""
    gyro_offset_dps: float = 0.1
    """Standard deviation of the constant per-trace, per-axis gyroscope zero-rate offset left after
    the watch's own stationary calibration, deg/s. Uncalibrated zero-rate offsets are a few deg/s
    (BMI160: +-3); a phone/watch OS re-estimates the offset whenever the device is still, which
    leaves residuals of the order of 0.05-0.2 deg/s: 0.1 is the middle of that band."""
    accel_bias_walk_mg: float = 0.1
    """Accelerometer bias random walk: std of the bias change after one second, mg/sqrt(s)
    (after three minutes the bias has wandered by about 1.3 mg)."""
    gyro_bias_walk_dps: float = 0.002
    """Gyroscope bias random walk: std of the bias change after one second, deg/s/sqrt(s)
    (after three minutes about 0.03 deg/s)."""
    mag_noise_ut: float = 0.6
    """Magnetometer white noise, uT rms per axis (BMM150: 0.3-1.4 depending on the mode)."""
    mag_field_ut: float = 48.0
    """Strength of the earth's field, uT (25-65 on earth; 48 is mid-latitude Europe)."""
    mag_inclination_deg: float = 64.0
    """Inclination of the field below the horizontal, degrees (positive: pointing down, northern
    hemisphere; 64 is mid-latitude Europe)."""

    def __post_init__(self):
        where = "imu spec"
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(where, f.name, f"{value!r} is not a finite number",
                                  f"set imu.{f.name} to a finite number")
        for name in ("imu_rate_hz", "mag_rate_hz"):
            if not 1.0 <= getattr(self, name) <= 10_000.0:
                raise ConfigError(where, name, f"{getattr(self, name)!r} Hz is out of range",
                                  f"set imu.{name} to a rate in [1, 10000] Hz")
        if self.mag_rate_hz > self.imu_rate_hz:
            raise ConfigError(where, "mag_rate_hz", f"{self.mag_rate_hz} Hz exceeds imu_rate_hz "
                              f"{self.imu_rate_hz} Hz", "sample the magnetometer no faster than the IMU")
        for name in ("accel_noise_ug", "gyro_noise_dps", "accel_offset_mg", "gyro_offset_dps",
                     "accel_bias_walk_mg", "gyro_bias_walk_dps", "mag_noise_ut"):
            if getattr(self, name) < 0:
                raise ConfigError(where, name, f"{getattr(self, name)!r} is negative",
                                  f"set imu.{name} >= 0 (0 switches that error off)")
        if not 0.0 < self.mag_field_ut <= 1000.0:
            raise ConfigError(where, "mag_field_ut", f"{self.mag_field_ut!r} uT is out of range",
                              "set imu.mag_field_ut in (0, 1000] uT (earth: 25-65)")
        if not -90.0 <= self.mag_inclination_deg <= 90.0:
            raise ConfigError(where, "mag_inclination_deg", f"{self.mag_inclination_deg!r} is out of "
                              "range", "set imu.mag_inclination_deg in [-90, 90] degrees")

    def noiseless(self) -> "ImuSpec":
        """The same sensor with every error switched off (rates and field kept)."""
        return replace(self, accel_noise_ug=0.0, gyro_noise_dps=0.0, accel_offset_mg=0.0,
                       gyro_offset_dps=0.0, accel_bias_walk_mg=0.0, gyro_bias_walk_dps=0.0,
                       mag_noise_ut=0.0)

    @property
    def accel_white_std(self) -> float:
        """Per-sample accelerometer white-noise std, m/s^2: density * sqrt(rate / 2)."""
        return self.accel_noise_ug * UG * np.sqrt(self.imu_rate_hz / 2.0)

    @property
    def gyro_white_std(self) -> float:
        """Per-sample gyroscope white-noise std, rad/s: density * sqrt(rate / 2)."""
        return np.radians(self.gyro_noise_dps) * np.sqrt(self.imu_rate_hz / 2.0)

    def earth_field_ecs(self) -> np.ndarray:
        """The earth's field in ENU, uT: pointing north (+y) and down by the inclination."""
        inc = np.radians(self.mag_inclination_deg)
        return self.mag_field_ut * np.array([0.0, np.cos(inc), -np.sin(inc)])


# ---------------------------------------------------------------------------------------------
# Ideal (noiseless) sensor readings
# ---------------------------------------------------------------------------------------------

def _check_inputs(t: np.ndarray, pos: np.ndarray | None, rot: np.ndarray) -> None:
    n = t.shape[0]
    if t.ndim != 1 or n < 3:
        raise DataError("imu synthesis", "t", f"has shape {t.shape}, expected (N,) with N >= 3",
                        "pass at least three timestamps")
    if not np.all(np.diff(t) > 0):
        raise DataError("imu synthesis", "t", "timestamps are not strictly increasing",
                        "sort the samples and drop duplicates")
    if pos is not None and pos.shape != (n, 3):
        raise DataError("imu synthesis", "positions", f"has shape {pos.shape}, expected ({n}, 3)",
                        "give one world position (metres) per timestamp")
    if rot.shape != (n, 3, 3):
        raise DataError("imu synthesis", "r_watch_ecs", f"has shape {rot.shape}, expected ({n}, 3, 3)",
                        "give one rotation matrix (columns: watch axes in ECS) per timestamp")


def second_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Acceleration of samples x (N, k) by the three-point central difference (any spacing).

    Interior: 2 [(x+ - x)/h+ - (x - x-)/h-] / (h- + h+); the first and last samples take the value
    of their neighbour (the one-sided second difference is the same three points).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    hm = (t[1:-1] - t[:-2])[:, None]
    hp = (t[2:] - t[1:-1])[:, None]
    a = np.empty_like(x)
    a[1:-1] = 2.0 * ((x[2:] - x[1:-1]) / hp - (x[1:-1] - x[:-2]) / hm) / (hm + hp)
    a[0] = a[1]
    a[-1] = a[-2]
    return a


def ideal_specific_force(t: np.ndarray, pos_ecs: np.ndarray, r_watch_ecs: np.ndarray) -> np.ndarray:
    """Noiseless accelerometer (N, 3): f = R^T (a - g), a by central differences of the positions."""
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos_ecs, dtype=float)
    rot = np.asarray(r_watch_ecs, dtype=float)
    _check_inputs(t, pos, rot)
    a = second_difference(t, pos)
    return np.einsum("nji,nj->ni", rot, a - GRAVITY)


def ideal_angular_rate(t: np.ndarray, r_watch_ecs: np.ndarray) -> np.ndarray:
    """Noiseless gyroscope (N, 3), rad/s, in the watch frame.

    w_k = log(R_k^T R_{k+1}) / (t_{k+1} - t_k): integrating R_{k+1} = R_k exp([w_k]x dt_k) gives
    the rotations back exactly. The last sample repeats w_{N-2}. Rotations between successive
    samples must be below 180 degrees (any real motion sampled above a few Hz is).
    """
    t = np.asarray(t, dtype=float)
    rot = np.asarray(r_watch_ecs, dtype=float)
    _check_inputs(t, None, rot)
    rel = np.einsum("nji,njk->nik", rot[:-1], rot[1:])  # R_k^T R_{k+1}
    w = Rotation.from_matrix(rel).as_rotvec() / np.diff(t)[:, None]
    return np.vstack([w, w[-1:]])


def ideal_magnetic(r_watch_ecs: np.ndarray, spec: ImuSpec) -> np.ndarray:
    """Noiseless magnetometer (N, 3), uT: R^T m_ecs."""
    rot = np.asarray(r_watch_ecs, dtype=float)
    return np.einsum("nji,j->ni", rot, spec.earth_field_ecs())


# ---------------------------------------------------------------------------------------------
# Sensor errors
# ---------------------------------------------------------------------------------------------

def sensor_errors(n: int, rate_hz: float, white_std: float, offset_std: float, walk_std_per_sqrt_s: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Additive error (n, 3) of one 3-axis sensor: constant offset + bias random walk + white noise.

    offset ~ N(0, offset_std) per axis, fixed for the stream; the walk starts at 0 and moves by
    N(0, walk * sqrt(dt)) per sample; white ~ N(0, white_std) per sample. Draws are made in that
    order, and skipped when their std is 0 (a noiseless spec consumes no randomness).
    """
    err = np.zeros((n, 3))
    if offset_std > 0:
        err += rng.normal(0.0, offset_std, size=3)
    if walk_std_per_sqrt_s > 0:
        steps = rng.normal(0.0, walk_std_per_sqrt_s / np.sqrt(rate_hz), size=(n, 3))
        steps[0] = 0.0
        err += np.cumsum(steps, axis=0)
    if white_std > 0:
        err += rng.normal(0.0, white_std, size=(n, 3))
    return err


# ---------------------------------------------------------------------------------------------
# Synthesis
# ---------------------------------------------------------------------------------------------

def _uniform_at(t: np.ndarray, rate_hz: float) -> bool:
    """True if t is (to 1e-6 of a period) the grid t0 + k / rate_hz."""
    k = np.arange(t.shape[0])
    return bool(np.max(np.abs((t - t[0]) * rate_hz - k)) < 1e-6)


def resample_motion(t: np.ndarray, pos: np.ndarray, rot: np.ndarray, rate_hz: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and rotations on the uniform grid t0 + k / rate_hz covering [t0, t_end].

    Positions by a cubic spline and rotations by scipy's RotationSpline: both twice continuously
    differentiable, so the synthesised accelerometer and gyroscope stay continuous.
    """
    n = int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    tq = t[0] + np.arange(n) / rate_hz
    pos_q = CubicSpline(t, pos, axis=0)(tq)
    rot_q = RotationSpline(t, Rotation.from_matrix(rot))(tq).as_matrix()
    return tq, pos_q, rot_q


def synthesize_imu(t: np.ndarray, wrist_ecs: np.ndarray, r_watch_ecs: np.ndarray, spec: ImuSpec,
                   rng: np.random.Generator) -> tuple[SensorStream, SensorStream, SensorStream]:
    """Accelerometer (m/s^2), gyroscope (rad/s) and magnetometer (uT) streams of a watch.

    t (N,), wrist_ecs (N, 3) world positions of the watch in metres (any origin), r_watch_ecs
    (N, 3, 3) watch axes in ECS. If t is not already the grid t0 + k / imu_rate_hz, the motion is
    resampled onto it (cubic position spline, RotationSpline for rotations). The magnetometer is
    sampled at t0 + k / mag_rate_hz from the IMU-rate rotations (slerp; exact samples when the rates
    divide). Errors follow ``sensor_errors`` with random draws in the order accel, gyro, mag.
    """
    t = np.asarray(t, dtype=float)
    pos = np.asarray(wrist_ecs, dtype=float)
    rot = np.asarray(r_watch_ecs, dtype=float)
    _check_inputs(t, pos, rot)
    if not _uniform_at(t, spec.imu_rate_hz):
        t, pos, rot = resample_motion(t, pos, rot, spec.imu_rate_hz)
    n = t.shape[0]
    fs = spec.imu_rate_hz

    accel = ideal_specific_force(t, pos, rot)
    gyro = ideal_angular_rate(t, rot)
    accel = accel + sensor_errors(n, fs, spec.accel_white_std, spec.accel_offset_mg * MG,
                                  spec.accel_bias_walk_mg * MG, rng)
    gyro = gyro + sensor_errors(n, fs, spec.gyro_white_std, np.radians(spec.gyro_offset_dps),
                                np.radians(spec.gyro_bias_walk_dps), rng)

    n_mag = int(np.floor((t[-1] - t[0]) * spec.mag_rate_hz + 1e-9)) + 1
    t_mag = t[0] + np.arange(n_mag) / spec.mag_rate_hz
    ratio = spec.imu_rate_hz / spec.mag_rate_hz
    if abs(ratio - round(ratio)) < 1e-9:
        rot_mag = rot[:: int(round(ratio))][:n_mag]
    else:
        rot_mag = Slerp(t, Rotation.from_matrix(rot))(np.clip(t_mag, t[0], t[-1])).as_matrix()
    mag = ideal_magnetic(rot_mag, spec)
    if spec.mag_noise_ut > 0:
        mag = mag + rng.normal(0.0, spec.mag_noise_ut, size=mag.shape)

    return (SensorStream("accel", t, accel, "m/s^2"), SensorStream("gyro", t, gyro, "rad/s"),
            SensorStream("mag", t_mag, mag, "uT"))


# ---------------------------------------------------------------------------------------------
# The watch's own sensor fusion (Android TYPE_ROTATION_VECTOR / TYPE_GAME_ROTATION_VECTOR)
# ---------------------------------------------------------------------------------------------

FUSED_KINDS = ("none", "rotation_vector", "game_rotation_vector")
"""What a simulated watch's OS fusion emits: nothing, Android's TYPE_ROTATION_VECTOR (earth frame
ENU, heading referenced to the magnetometer) or TYPE_GAME_ROTATION_VECTOR (no magnetometer:
arbitrary, slowly drifting heading)."""


@dataclass(frozen=True)
class FusedSpec:
    """The error behaviour of the watch's own orientation fusion (a black box to the benchmark).

    The fused rotation is R_fused(t) = Rz(h(t)) E(t) R_true(t - latency) in ENU: E(t) a small
    rotation about a horizontal axis (tilt error, slowly varying), h(t) the heading error. For the
    rotation vector h is a bounded, slowly varying error (the magnetometer pulls it back); for the
    game rotation vector h starts at a uniformly drawn angle (its reference is arbitrary) and
    random-walks (gyro drift about the vertical is never corrected). Defaults are of the order
    that phone/watch fusion shows in practice (a few degrees of tilt, tens of ms of delay).
    """

    kind: str = "none"
    """none | rotation_vector | game_rotation_vector (FUSED_KINDS); none emits no fused stream."""
    rate_hz: float = 100.0
    """Output rate of the fused stream, Hz (Android's fastest rotation-vector rate is of this order)."""
    latency_s: float = 0.04
    """Delay of the fused stream behind the raw sensors, s: sample t reports the motion at t - latency."""
    tilt_error_deg: float = 2.0
    """RMS tilt error (rotation about a horizontal axis), degrees."""
    tilt_corr_s: float = 5.0
    """Correlation time of the tilt error, s (first-order Gauss-Markov)."""
    heading_error_deg: float = 4.0
    """rotation_vector only: RMS heading error, degrees (bounded: the magnetometer corrects it)."""
    heading_corr_s: float = 10.0
    """rotation_vector only: correlation time of the heading error, s."""
    heading_walk_deg_per_sqrt_s: float = 0.5
    """game_rotation_vector only: heading random walk, deg/sqrt(s) (about 4 deg after a minute)."""

    def __post_init__(self):
        where = "fused spec"
        if self.kind not in FUSED_KINDS:
            raise ConfigError(where, "kind", f"{self.kind!r} is not one of {FUSED_KINDS}",
                              "set dataset.fused.kind=none, rotation_vector or game_rotation_vector")
        for f in fields(self):
            if f.name == "kind":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ConfigError(where, f.name, f"{value!r} is not a finite number >= 0",
                                  f"set dataset.fused.{f.name} >= 0 (0 switches that error off)")
        if not 1.0 <= self.rate_hz <= 10_000.0:
            raise ConfigError(where, "rate_hz", f"{self.rate_hz!r} Hz is out of range",
                              "set dataset.fused.rate_hz in [1, 10000] Hz")
        if self.latency_s > 1.0:
            raise ConfigError(where, "latency_s", f"{self.latency_s!r} s is out of range",
                              "set dataset.fused.latency_s in [0, 1] s (tens of ms is typical)")

    def errorless(self) -> "FusedSpec":
        """The same kind and rate with every error (tilt, heading, latency) switched off."""
        return replace(self, latency_s=0.0, tilt_error_deg=0.0, heading_error_deg=0.0,
                       heading_walk_deg_per_sqrt_s=0.0)


def gauss_markov(n: int, rate_hz: float, rms: float, corr_s: float, dims: int,
                 rng: np.random.Generator) -> np.ndarray:
    """(n, dims) stationary first-order Gauss-Markov process (discrete AR(1)) of the given rms.

    corr_s = 0 gives white noise. No draw is made when rms is 0.
    """
    if rms <= 0:
        return np.zeros((n, dims))
    alpha = np.exp(-1.0 / (rate_hz * corr_s)) if corr_s > 0 else 0.0
    drive = rng.normal(0.0, rms * np.sqrt(1.0 - alpha**2), size=(n, dims))
    x = np.empty((n, dims))
    x[0] = rng.normal(0.0, rms, size=dims)
    for i in range(1, n):  # at most a few 1e5 short rows
        x[i] = alpha * x[i - 1] + drive[i]
    return x


def synthesize_fused(t: np.ndarray, r_watch_ecs: np.ndarray, spec: FusedSpec,
                     rng: np.random.Generator) -> SensorStream | None:
    """The fused 'rotation_vector' stream (R_ecs_from_watch, scalar-last) of a watch, or None.

    t (N,) and r_watch_ecs (N, 3, 3) are the true motion (any rate; rotations are slerped).
    Samples at t0 + k / rate_hz; errors as documented on ``FusedSpec``, drawn in the order tilt,
    heading. Both kinds go into the same stream name, the kind is the trace's
    meta['rotation_vector_kind'] (as a recording's meta.json declares it).
    """
    if spec.kind == "none":
        return None
    t = np.asarray(t, dtype=float)
    rot = np.asarray(r_watch_ecs, dtype=float)
    _check_inputs(t, None, rot)
    n = int(np.floor((t[-1] - t[0]) * spec.rate_hz + 1e-9)) + 1
    tq = t[0] + np.arange(n) / spec.rate_hz
    # The delayed truth; before t0 + latency the fusion reports the first pose (it held still).
    r_true = Slerp(t, Rotation.from_matrix(rot))(np.clip(tq - spec.latency_s, t[0], t[-1]))
    fs = spec.rate_hz
    # Tilt: a rotation vector in the horizontal plane of ENU, per axis rms / sqrt(2).
    tilt = gauss_markov(n, fs, np.radians(spec.tilt_error_deg) / np.sqrt(2.0), spec.tilt_corr_s, 2, rng)
    err = Rotation.from_rotvec(np.column_stack([tilt, np.zeros(n)]))
    if spec.kind == "rotation_vector":
        heading = gauss_markov(n, fs, np.radians(spec.heading_error_deg), spec.heading_corr_s, 1, rng)[:, 0]
    else:
        h0 = rng.uniform(0.0, 2.0 * np.pi)
        steps = np.zeros(n)
        if spec.heading_walk_deg_per_sqrt_s > 0:
            steps[1:] = rng.normal(0.0, np.radians(spec.heading_walk_deg_per_sqrt_s) / np.sqrt(fs), size=n - 1)
        heading = h0 + np.cumsum(steps)
    err = Rotation.from_rotvec(np.column_stack([np.zeros((n, 2)), heading])) * err
    quat = (err * r_true).as_quat()
    # Android reports the hemisphere with w >= 0 (w = sqrt(1 - |xyz|^2)); keep that convention.
    quat *= np.where(quat[:, 3:] < 0, -1.0, 1.0)
    return SensorStream("rotation_vector", tq, quat, "quat_xyzw")
