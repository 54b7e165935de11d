"""HMM-rate observations (docs/conventions.md sec. 5, paper eq. 13): what the HMM family sees at each step.

The elbow is e(t) = w(t) - F(t), with w the wrist and F(t) = R_watch(t) (l_f, 0, 0) the forearm
vector (eq. 7). The HMM scores the second difference of elbow positions at spacing dt,

    (e[k+1] - 2 e[k] + e[k-1]) / dt^2 = D2 w[k] - (F[k+1] - 2 F[k] + F[k-1]) / dt^2,

and the second difference of the wrist is exactly the wrist's acceleration averaged with the
triangular kernel of half-width dt (Taylor with integral remainder):

    (w(t + dt) - 2 w(t) + w(t - dt)) / dt^2 = integral_{-dt}^{dt} a(t + s) (dt - |s|) / dt^2 ds.

So the observation is the triangular-filtered linear acceleration of the wrist (TorsoView.accel,
gravity already removed, in TCS) minus the forearm vector's second difference at the HMM rate.
This is an identity, not an approximation: on noiseless data it equals the true elbow's second
difference up to the integration error of the sampled acceleration (O(h^2) in the IMU period h).

The kernel is applied exactly to the piecewise-linear interpolant of the samples: the acceleration
is integrated twice in closed form (X), and the filtered value is the second difference of X at
t +- dt. The mean acceleration is taken out first (the kernel has unit mass, so it passes a
constant through unchanged) to keep X small and the cancellation harmless on long traces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.types import TorsoView


@dataclass(frozen=True)
class StepObservations:
    """Per-HMM-step observations of one trace (T steps, every dt from the trace start)."""

    t: np.ndarray
    """(T,) step times, seconds: t0 + k dt for every such time inside the torso view."""
    dt: float
    """Seconds between steps."""
    r_watch: np.ndarray
    """(T, 3, 3) watch orientation in TCS at the steps (slerp of the torso view)."""
    forearm: np.ndarray
    """(T, 3) forearm vector F = R_watch (l_f, 0, 0), m: wrist = elbow + F (eq. 7)."""
    wrist_accel: np.ndarray
    """(T, 3) wrist linear acceleration in TCS, triangular-filtered (half-width dt), m/s^2.
    Rows 0 and T-1 are NaN: their kernel would reach outside the trace."""
    elbow_accel: np.ndarray
    """(T, 3) observed elbow acceleration of eq. (13), m/s^2: wrist_accel minus the forearm
    vector's second difference. Rows 0 and T-1 are NaN (the HMM does not use them)."""

    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])


def step_times(t_start: float, t_end: float, dt: float) -> np.ndarray:
    """t_start + k dt for k = 0, 1, ... while inside [t_start, t_end] (a 1e-9 s slack for rounding)."""
    n = int(np.floor((t_end - t_start) / dt + 1e-9)) + 1
    return t_start + dt * np.arange(n)


def triangular_filter(t: np.ndarray, values: np.ndarray, centers: np.ndarray, half_width: float) -> np.ndarray:
    """Average of the piecewise-linear interpolant of ``values`` (N, k) sampled at ``t`` (N,)
    with the triangular kernel (h - |s|) / h^2, |s| < h, centred at each of ``centers`` (M,).

    Exact for piecewise-linear signals. Centres whose kernel reaches outside [t[0], t[-1]] give NaN.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    centers = np.asarray(centers, dtype=float)
    mean = v.mean(axis=0)
    a = v - mean
    h = np.diff(t)[:, None]
    # Closed-form double integral of the linear interpolant: V' = a, X' = V.
    vel = np.concatenate([np.zeros((1, a.shape[1])), np.cumsum(0.5 * (a[:-1] + a[1:]) * h, axis=0)])
    pos_inc = vel[:-1] * h + a[:-1] * h**2 / 3.0 + a[1:] * h**2 / 6.0
    pos = np.concatenate([np.zeros((1, a.shape[1])), np.cumsum(pos_inc, axis=0)])

    def x_at(q):
        i = np.clip(np.searchsorted(t, q, side="right") - 1, 0, len(t) - 2)
        s = (q - t[i])[:, None]
        hi = h[i]
        slope = (a[i + 1] - a[i]) / hi
        return pos[i] + vel[i] * s + a[i] * s**2 / 2.0 + slope * s**3 / 6.0

    out = (x_at(centers + half_width) - 2.0 * x_at(centers) + x_at(centers - half_width)) / half_width**2
    out += mean
    slack = 1e-9
    outside = (centers - half_width < t[0] - slack) | (centers + half_width > t[-1] + slack)
    out[outside] = np.nan
    return out


def step_observations(torso: TorsoView, arm: ArmLengths, dt: float) -> StepObservations:
    """The HMM-rate observations of one torso view (see the module docstring)."""
    where = f"torso view '{torso.source}'"
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigError("step_observations", "dt", f"{dt!r} must be a positive number of seconds",
                          "set the estimator's dt_s > 0 (e.g. 0.2)")
    t = torso.t
    if len(t) < 2 or t[-1] - t[0] < 2 * dt:
        raise DataError(where, "t", f"covers {t[-1] - t[0] if len(t) else 0:.3f} s, shorter than "
                        f"two HMM steps of {dt} s", "use a longer trace or a smaller dt_s")
    times = step_times(float(t[0]), float(t[-1]), dt)
    times = np.minimum(times, t[-1])  # rounding slack must not leave the slerp range
    r_watch = Slerp(t, Rotation.from_quat(torso.quat_watch))(times).as_matrix()
    forearm = arm.forearm * r_watch[:, :, 0]
    wrist_accel = triangular_filter(t, torso.accel, times, dt)
    second = np.full_like(forearm, np.nan)
    second[1:-1] = (forearm[2:] - 2.0 * forearm[1:-1] + forearm[:-2]) / dt**2
    elbow_accel = wrist_accel - second
    for arr in (times, r_watch, forearm, wrist_accel, elbow_accel):
        arr.flags.writeable = False
    return StepObservations(t=times, dt=float(dt), r_watch=r_watch, forearm=forearm,
                            wrist_accel=wrist_accel, elbow_accel=elbow_accel)
