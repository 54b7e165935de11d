"""Sensor calibration from the recording itself: accelerometer scale and bias, gyroscope bias.

Where the arm is still or moves slowly, the accelerometer reads gravity alone (|f| = g) and a
still gyroscope reads zero. The recording is cut into windows; a window is

- *slow* when every accelerometer axis varies little in it (std below ``max_accel_std``) and the
  arm turns slowly (mean |gyro| below ``max_slow_rate``): its mean accelerometer vector m lies on
  the sphere |m - b| = s g (scalar model) or |(m - b) / s| = g per axis (``model='per_axis'``);
- *still* when it is slow and the gyroscope varies little as well (std below ``max_gyro_std``):
  its mean gyro is an estimate of the gyroscope's bias (the median over still windows is kept).

The accelerometer model is fitted by least squares over the slow windows' means with a weak
Gaussian prior on the bias (``bias_prior``) and the scale (``scale_prior``): a recording whose
still poses all point the same way cannot separate a bias along that direction from a scale
error, and the prior then keeps the estimate near "no correction" instead of inventing one
(``direction_spread`` reports how well the poses cover the sphere). Applying the calibration:
``f = (m - b) / s`` and ``w = w_measured - b_gyro``, in the sensor's axes, before mounting and
mirroring. Loader step: meta.json ``"calibrate": true`` (or ``{knob: value}``), or the UTD-MHAD
knob ``calibrate``; estimates go into trace.meta as ``calib_*``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G
from armtrak_bench.types import SensorStream


@dataclass(frozen=True)
class CalibrationOptions:
    """Knobs of the self-calibration (meta.json ``"calibrate": {<knob>: value}``)."""

    window_s: float = 0.3
    """Length of the windows the stillness tests look at, s."""
    max_accel_std: float = 0.5
    """A window is slow when every accelerometer axis has a std below this, m/s^2 (UTD-MHAD's
    accelerometer at rest: about 0.3-0.4 m/s^2 per sample, so tighter values find no window)."""
    max_slow_rate: float = 0.8
    """... and its mean |gyro| is below this, rad/s (the centripetal and tangential acceleration
    of a slowly turning forearm stay below a few 0.1 m/s^2)."""
    max_gyro_std: float = 0.1
    """A slow window is still when every gyro axis has a std below this, rad/s."""
    model: str = "scalar"
    """'scalar' (one scale and a bias vector: 4 unknowns) or 'per_axis' (three scales: 6)."""
    bias_prior: float = 1.0
    """Prior std of each accelerometer bias component, m/s^2."""
    scale_prior: float = 0.1
    """Prior std of the accelerometer scale about 1."""
    window_noise: float = 0.1
    """Assumed std of one slow window's |m| about its model value, m/s^2 (weighs the prior)."""
    min_windows: int = 3
    """Fewer slow windows than this: no accelerometer estimate (the trace is left as it is)."""
    accel: bool = True
    """Estimate and apply the accelerometer's scale and bias."""
    gyro: bool = True
    """Estimate and apply the gyroscope's bias."""

    def __post_init__(self):
        where = "calibration options"
        for name in ("window_s", "max_accel_std", "max_slow_rate", "max_gyro_std", "bias_prior", "scale_prior",
                     "window_noise"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(where, name, f"{v!r} is not a positive number", f"set {name} > 0")
        if self.model not in ("scalar", "per_axis"):
            raise ConfigError(where, "model", f"{self.model!r} is unknown", "use 'scalar' or 'per_axis'")
        if not (isinstance(self.min_windows, int) and self.min_windows >= 1):
            raise ConfigError(where, "min_windows", f"{self.min_windows!r} is not a positive integer", "set >= 1")

    @classmethod
    def from_meta(cls, value: Any, where: str) -> "CalibrationOptions":
        if value is True:
            return cls()
        if not isinstance(value, dict):
            raise ConfigError(where, "calibrate", f"{value!r} is neither true nor an object of knobs",
                              "write \"calibrate\": true or \"calibrate\": {\"model\": \"per_axis\"}")
        unknown = sorted(set(value) - set(cls.__dataclass_fields__))
        if unknown:
            raise ConfigError(where, f"calibrate.{unknown[0]}", "is not a calibration knob",
                              f"use one of {', '.join(cls.__dataclass_fields__)}")
        try:
            return cls(**value)
        except ConfigError as exc:
            raise ConfigError(where, f"calibrate.{exc.field}", exc.problem, exc.fix) from None
        except TypeError as exc:
            raise ConfigError(where, "calibrate", str(exc), "give knobs by name") from None


@dataclass(frozen=True)
class Calibration:
    """Estimated corrections and how well they are determined."""

    accel_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-axis scale s (all equal for the scalar model): f = (m - b) / s."""
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """b, m/s^2, sensor axes."""
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """rad/s, sensor axes."""
    accel_ok: bool = False
    """False: too few slow windows, no accelerometer correction."""
    gyro_ok: bool = False
    """False: no still window, no gyro correction."""
    slow_windows: int = 0
    still_windows: int = 0
    accel_scale_sd: float = float("nan")
    """Posterior std of the (mean) scale."""
    accel_bias_sd: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    """Posterior std of the bias components, m/s^2 (near bias_prior: not determined by the data)."""
    direction_spread: float = 0.0
    """sqrt of the smallest eigenvalue of the covariance of the slow windows' directions: 0 when
    they all point one way (or lie in a plane), about 0.58 when they cover the sphere."""
    median_norm_before: float = float("nan")
    """Median |m| of the slow windows before the correction, m/s^2."""
    median_norm_after: float = float("nan")
    """... and after it."""

    def apply_accel(self, data: np.ndarray) -> np.ndarray:
        if not self.accel_ok:
            return np.asarray(data)
        return (np.asarray(data) - np.array(self.accel_bias)) / np.array(self.accel_scale)

    def apply_gyro(self, data: np.ndarray) -> np.ndarray:
        if not self.gyro_ok:
            return np.asarray(data)
        return np.asarray(data) - np.array(self.gyro_bias)

    def as_meta(self) -> dict[str, Any]:
        """Flat JSON-able values for trace.meta."""
        def f(x):
            return [float(v) for v in x]

        d: dict[str, Any] = {"calib_accel_ok": self.accel_ok, "calib_gyro_ok": self.gyro_ok,
                             "calib_slow_windows": self.slow_windows, "calib_still_windows": self.still_windows,
                             "calib_direction_spread": float(self.direction_spread)}
        if self.accel_ok:
            d.update({"calib_accel_scale": f(self.accel_scale), "calib_accel_bias": f(self.accel_bias),
                      "calib_accel_scale_sd": float(self.accel_scale_sd), "calib_accel_bias_sd": f(self.accel_bias_sd),
                      "calib_norm_before": float(self.median_norm_before),
                      "calib_norm_after": float(self.median_norm_after)})
        if self.gyro_ok:
            d["calib_gyro_bias"] = f(self.gyro_bias)
        return d


@dataclass(frozen=True)
class Windows:
    """Per-window statistics of a recording (accelerometer and gyroscope on the accel's clock)."""

    accel_mean: np.ndarray
    gyro_mean: np.ndarray
    slow: np.ndarray
    still: np.ndarray


def find_windows(accel: SensorStream, gyro: SensorStream, opt: CalibrationOptions = CalibrationOptions()) -> Windows:
    """Cut the recording into windows and classify them (module doc)."""
    t = accel.t
    n = max(2, int(round(opt.window_s * accel.rate_hz)))
    k = len(t) // n
    if k == 0:
        z = np.zeros((0, 3))
        return Windows(z, z, np.zeros(0, bool), np.zeros(0, bool))
    a = accel.data[:k * n].reshape(k, n, 3)
    w = np.stack([np.interp(t[:k * n], gyro.t, gyro.data[:, i]) for i in range(3)], axis=1).reshape(k, n, 3)
    a_std, w_std = a.std(axis=1).max(axis=1), w.std(axis=1).max(axis=1)
    w_mean = w.mean(axis=1)
    slow = (a_std < opt.max_accel_std) & (np.linalg.norm(w_mean, axis=1) < opt.max_slow_rate)
    still = slow & (w_std < opt.max_gyro_std)
    return Windows(a.mean(axis=1), w_mean, slow, still)


def fit_accel(means: np.ndarray, opt: CalibrationOptions = CalibrationOptions()) -> tuple:
    """(scale (3,), bias (3,), scale_sd, bias_sd (3,)) from slow-window means (K, 3), MAP with the priors."""
    from scipy.optimize import least_squares

    m = np.asarray(means, float)
    per_axis = opt.model == "per_axis"
    sig = opt.window_noise

    def unpack(p):
        s = p[:3] if per_axis else np.full(3, p[0])
        b = p[3:6] if per_axis else p[1:4]
        return s, b

    def residuals(p):
        s, b = unpack(p)
        data = (np.linalg.norm((m - b) / s, axis=1) - G) * (np.mean(s) / sig)  # in m/s^2 of the sensor, / noise
        scales = p[:3] if per_axis else p[:1]
        prior = np.concatenate([(scales - 1.0) / opt.scale_prior, b / opt.bias_prior])
        return np.concatenate([data, prior])

    p0 = np.concatenate([np.ones(3 if per_axis else 1), np.zeros(3)])
    # Start from the scale that fits the median norm: the bias prior then only has to move the centre.
    p0[:len(p0) - 3] = np.median(np.linalg.norm(m, axis=1)) / G
    res = least_squares(residuals, p0, method="lm")  # the priors make it over-determined
    s, b = unpack(res.x)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac)
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        sd = np.full(len(res.x), np.nan)
    scale_sd = float(np.mean(sd[:3])) if per_axis else float(sd[0])
    return s, b, scale_sd, sd[-3:]


def estimate_calibration(accel: SensorStream, gyro: SensorStream | None,
                         opt: CalibrationOptions = CalibrationOptions()) -> Calibration:
    """The calibration of one recording's raw streams (any fixed sensor frame)."""
    if gyro is None:
        raise DataError(f"stream '{accel.name}'", "gyro", "calibration needs the gyroscope to find the still windows",
                        "record the gyroscope, or turn the calibration off")
    win = find_windows(accel, gyro, opt)
    means = win.accel_mean[win.slow]
    out: dict[str, Any] = {"slow_windows": int(win.slow.sum()), "still_windows": int(win.still.sum())}
    if opt.gyro and win.still.any():
        out.update(gyro_bias=tuple(float(v) for v in np.median(win.gyro_mean[win.still], axis=0)), gyro_ok=True)
    if len(means) >= 2:
        u = means / np.linalg.norm(means, axis=1, keepdims=True)
        out["direction_spread"] = float(np.sqrt(max(np.linalg.eigvalsh(np.cov(u.T))[0], 0.0)))
    if opt.accel and len(means) >= opt.min_windows:
        s, b, s_sd, b_sd = fit_accel(means, opt)
        before = float(np.median(np.linalg.norm(means, axis=1)))
        after = float(np.median(np.linalg.norm((means - b) / s, axis=1)))
        out.update(accel_scale=tuple(float(v) for v in s), accel_bias=tuple(float(v) for v in b), accel_ok=True,
                   accel_scale_sd=s_sd, accel_bias_sd=tuple(float(v) for v in b_sd),
                   median_norm_before=before, median_norm_after=after)
    return Calibration(**out)


def calibrate_streams(streams: Mapping[str, SensorStream], value: Any,
                      where: str = "meta.json") -> tuple[dict[str, SensorStream], dict[str, Any]]:
    """The loader step (meta.json "calibrate"): corrected raw accel and gyro, and the trace.meta entries.

    Only raw streams are corrected (fused-only recordings carry the phone's own calibration)."""
    streams = dict(streams)
    if not value:
        return streams, {}
    try:
        opt = CalibrationOptions.from_meta(value, where)
    except ConfigError as exc:
        raise DataError(exc.where, exc.field, exc.problem, exc.fix) from None
    if "accel" not in streams or "gyro" not in streams:
        return streams, {"calib_accel_ok": False, "calib_gyro_ok": False, "calib_note": "no raw accel/gyro"}
    cal = estimate_calibration(streams["accel"], streams["gyro"], opt)
    a, g = streams["accel"], streams["gyro"]
    streams["accel"] = SensorStream(a.name, a.t, cal.apply_accel(a.data), a.unit)
    streams["gyro"] = SensorStream(g.name, g.t, cal.apply_gyro(g.data), g.unit)
    return streams, cal.as_meta()
