"""Adapters around the ``ahrs`` library's Madgwick, Mahony and EKF filters (OEM).

The filters are the library's; this module only converts conventions, checked by
tests/unit/test_orientation.py with known rotations:

- ahrs quaternions are scalar-first (w, x, y, z) and give R_frame_from_sensor; the project's are
  scalar-last (docs/conventions.md sec. 2).
- Madgwick's earth frame is x toward magnetic north (horizontal), z up, i.e. North-West-Up; we
  convert with R_enu = A^T R_nwu, A = R_nwu_from_enu = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]].
- Mahony's magnetometer reference is (0, |h_xy|, h_z): north on y, z up, i.e. ENU already.
  Mahony also skips an update whenever the gyro reads exactly zero (a property of ahrs 0.4).
- The EKF is run with ``frame='ENU'`` and the field direction given explicitly as an ENU vector
  (0, cos dip, -sin dip), the dip estimated from the raw data (no truth). Its accelerometer model
  expects the gravity direction ("down", a_ref = (0, 0, -1) in ENU), not specific force, so it is
  fed -f. With +f it still matches a noiseless pure rotation (the innovation is then parallel to
  the prediction and corrects nothing) but diverges as soon as the wrist accelerates: the
  adapter test with linear acceleration guards this.

All three start from the project's TRIAD initial orientation (converted to their frame), so that
they do not spend the first seconds converging. Without a magnetometer they run in IMU mode and
the heading is arbitrary (``heading_known=False``); the EKF needs the magnetometer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.orientation.sources import EarthOrientation, EstimatedOrientation, estimate_field_reference
from armtrak_bench.types import Trace

NWU_FROM_ENU = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Scalar-first (ahrs) -> scalar-last (project, scipy) quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Scalar-last -> scalar-first quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def _to_ahrs_q0(r_enu: np.ndarray, frame_from_enu: np.ndarray) -> np.ndarray:
    return xyzw_to_wxyz(Rotation.from_matrix(frame_from_enu @ r_enu).as_quat())


def _from_ahrs(q_wxyz: np.ndarray, frame_from_enu: np.ndarray) -> np.ndarray:
    r = Rotation.from_quat(wxyz_to_xyzw(q_wxyz)).as_matrix()
    return frame_from_enu.T @ r


def _rate(t: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t)))


@dataclass(frozen=True)
class MadgwickOrientation(EstimatedOrientation):
    """ahrs.filters.Madgwick (gradient descent on the gravity and field directions)."""

    causal: ClassVar[bool] = True

    gain: float = 0.033
    """Madgwick's beta (rad/s of gyro-error correction); the library's IMU/MARG defaults are 0.033/0.041."""
    use_mag: bool = True
    """MARG mode if the trace has a magnetometer; False forces IMU mode (arbitrary heading)."""
    name: str = "madgwick"

    def __post_init__(self):
        self._check_common()
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ConfigError(f"orientation '{self.name}'", "gain", f"{self.gain!r} is not positive",
                              "set orientation.gain > 0 (typically 0.01-0.1)")

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        from ahrs.filters import Madgwick

        t, gyro, acc, mag = self._streams(trace, need_mag=False)
        mag = mag if self.use_mag else None
        q0 = _to_ahrs_q0(self._initial(t, gyro, acc, mag), NWU_FROM_ENU)
        # Dt per sample via the 'frequency' of the median step: the traces are uniformly sampled.
        flt = Madgwick(gyr=gyro, acc=acc, mag=mag, frequency=_rate(t), gain=self.gain, q0=q0)
        return EarthOrientation(t=t, r_ecs=_from_ahrs(flt.Q, NWU_FROM_ENU),
                                heading_known=mag is not None)


@dataclass(frozen=True)
class MahonyOrientation(EstimatedOrientation):
    """ahrs.filters.Mahony (explicit complementary filter with gyro-bias integral term)."""

    causal: ClassVar[bool] = True

    k_p: float = 1.0
    """Proportional gain (rad/s per unit vector error)."""
    k_i: float = 0.3
    """Integral gain of the gyro-bias estimate."""
    use_mag: bool = True
    """MARG mode if the trace has a magnetometer; False forces IMU mode (arbitrary heading)."""
    name: str = "mahony"

    def __post_init__(self):
        self._check_common()
        for knob in ("k_p", "k_i"):
            v = getattr(self, knob)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"orientation '{self.name}'", knob, f"{v!r} is negative",
                                  f"set orientation.{knob} >= 0")

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        from ahrs.filters import Mahony

        t, gyro, acc, mag = self._streams(trace, need_mag=False)
        mag = mag if self.use_mag else None
        q0 = _to_ahrs_q0(self._initial(t, gyro, acc, mag), np.eye(3))
        flt = Mahony(gyr=gyro, acc=acc, mag=mag, frequency=_rate(t), k_P=self.k_p, k_I=self.k_i,
                     q0=q0)
        return EarthOrientation(t=t, r_ecs=_from_ahrs(flt.Q, np.eye(3)),
                                heading_known=mag is not None)


@dataclass(frozen=True)
class EkfOrientation(EstimatedOrientation):
    """ahrs.filters.EKF (quaternion EKF with accelerometer and magnetometer updates), ENU frame."""

    gyro_noise: float = 0.3
    """Gyro noise std the filter assumes, rad/s (enters its process noise; library default)."""
    acc_noise: float = 0.5
    """Accelerometer noise std on the normalised (unit) vector the filter assumes (library default)."""
    mag_noise: float = 0.8
    """Magnetometer noise std on the normalised (unit) vector the filter assumes (library default)."""
    name: str = "ekf"

    def __post_init__(self):
        self._check_common()
        for knob in ("gyro_noise", "acc_noise", "mag_noise"):
            v = getattr(self, knob)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"orientation '{self.name}'", knob, f"{v!r} is not positive",
                                  f"set orientation.{knob} > 0")

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        from ahrs.filters import EKF

        if trace.mag is None:
            raise DataError(f"trace '{trace.trace_id}'", "mag",
                            "has no magnetometer, which orientation 'ekf' needs (it is set up "
                            "with an ENU field reference)",
                            "choose orientation=madgwick/mahony/a3/complementary with use_mag=false")
        t, gyro, acc, mag = self._streams(trace, need_mag=True)
        _, dip = estimate_field_reference(acc, mag)
        m_ref = np.array([0.0, np.cos(dip), -np.sin(dip)])
        q0 = _to_ahrs_q0(self._initial(t, gyro, acc, mag), np.eye(3))
        # ahrs's EKF models the accelerometer as reading the gravity direction (its a_ref is
        # "down": (0, 0, 1) in NED, (0, 0, -1) in ENU), the opposite of specific force: pass -f.
        flt = EKF(gyr=gyro, acc=-acc, mag=mag, frequency=_rate(t), frame="ENU", magnetic_ref=m_ref,
                  q0=q0, noises=[self.gyro_noise**2, self.acc_noise**2, self.mag_noise**2])
        return EarthOrientation(t=t, r_ecs=_from_ahrs(flt.Q, np.eye(3)), heading_known=True)
