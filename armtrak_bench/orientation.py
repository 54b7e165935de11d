"""Orientation sources (OEM + FDM of the paper's Fig. 6): raw trace -> TorsoView.

Every source turns a trace into the watch orientation in TCS and the wrist's linear acceleration
in TCS (``R f + g``). Selected by the ``orientation`` config group. The oracle is the only source
allowed to read ground truth; it adds a slowly varying orientation error so that estimators can
be stressed with a known error level.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import ConfigError, DataError
from .frames import GRAVITY
from .types import TorsoView, Trace


def linear_accel_tcs(quat_watch_tcs: np.ndarray, specific_force: np.ndarray) -> np.ndarray:
    """a = R f + g: the wrist's linear acceleration in TCS from the accelerometer (N, 3)."""
    return Rotation.from_quat(quat_watch_tcs).apply(specific_force) + GRAVITY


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
        t = trace.accel.t
        truth = trace.truth
        # Truth may sit on its own time base: interpolate orientations by slerp.
        from scipy.spatial.transform import Slerp

        tq = np.clip(t, truth.t[0], truth.t[-1])
        rot = Slerp(truth.t, Rotation.from_quat(truth.quat_watch))(tq)
        if self.noise_deg > 0:
            fs = trace.accel.rate_hz
            rot = rot * smooth_rotation_noise(len(t), fs, self.noise_deg, self.corr_time_s, rng)
        quat = rot.as_quat()
        return TorsoView(t=t, quat_watch=quat, accel=linear_accel_tcs(quat, trace.accel.data),
                         source="oracle" if self.noise_deg == 0 else f"oracle+{self.noise_deg:g}deg")
