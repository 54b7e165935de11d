"""Clock synchronisation of a watch and a skeleton tracker, from the motion both streams see.

The mapping takes skeleton time to watch time. Times on both sides are measured from each
stream's first sample (the skeleton's first frame, the accelerometer's first sample, after the
other streams' ``time_offsets_s``)::

    t_watch = offset_s + rate * t_skeleton               (linear)
    t_watch = interp(t_skeleton, knots_skeleton_s, knots_watch_s)   (warp; linear outside the knots)

So ``offset_s`` is when, on the watch clock, the skeleton's first frame was taken (a Kinect that
starts 3 s after the watch: 3.0), and ``rate`` is watch seconds per skeleton second.

Signals compared (all independent of the heading and of the forearm's twist, so neither the
torso frame nor a watch orientation is needed):

- ``forearm_force``: the specific force along the forearm. The watch measures it directly (its
  x axis is the forearm: ``f_x``); the skeleton predicts ``x . (a_wrist - g)`` from its forearm
  direction x and the wrist's second derivative (with a still arm this is ``g cos(elevation)``).
- ``turn_rate``: how fast the forearm direction turns: ``|(w_y, w_z)|`` of the gyroscope against
  ``|dx/dt|`` of the skeleton's forearm direction.
- ``force_magnitude``: ``|f|`` against ``|a_wrist - g|``.

Both sides go through the same zero-phase low-pass on the same watch-time grid. The estimate:
masked normalised cross-correlation (FFT) over a grid of rates for the coarse offset and rate,
Nelder-Mead on the mean correlation to refine both, then optionally a piecewise-linear warp
(per-knot shifts chosen by dynamic programming under a monotonicity constraint and a smoothness
penalty). Quality: the mean correlation at the optimum (and per channel), the rms residual of the
standardised signals, and the offset's standard deviation from a bootstrap over windows.
Streams without shared motion are refused with a DataError.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from armtrak_bench.errors import ArmtrakError, ConfigError, DataError
from armtrak_bench.arm.frames import G

CHANNELS = ("forearm_force", "turn_rate", "force_magnitude")
SYNC_VERSION = "1"
"""Bump when the estimate changes: cached estimates (UTD-MHAD's) are keyed by it."""


@dataclass(frozen=True)
class SyncOptions:
    """Knobs of the synchronisation (meta.json: ``"sync": {"auto": {<knob>: value, ...}}``)."""

    channels: tuple[str, ...] = ("forearm_force", "turn_rate")
    """Signals to match (see the module doc); their correlations are averaged."""
    grid_hz: float = 50.0
    """Rate of the common watch-time grid on which both sides are resampled and compared."""
    lowpass_hz: float = 3.0
    """Cut-off of the zero-phase 2nd-order Butterworth applied alike to both sides (and to the
    skeleton's positions before they are differentiated): Kinect-rate positions differentiated
    twice are noise above a few Hz, and the watch's f_x holds vibration the skeleton cannot see."""
    offset_guess_s: float | None = None
    """Where to centre the offset search; None: 0 (skeleton starts with the watch)."""
    max_offset_s: float | None = None
    """Search offsets within offset_guess_s +- this; None: any offset that leaves min_overlap."""
    rate_guess: float | None = 1.0
    """Centre of the rate search; None: the ratio of the spans (streams that start and stop
    together, as UTD-MHAD: then offset_guess_s defaults to 0)."""
    rate_tolerance: float = 0.02
    """Search rates within rate_guess * (1 +- this). Real clocks drift by ppm; a wrong nominal
    rate (UTD-MHAD's Kinect) needs more."""
    min_overlap: float = 0.6
    """The overlap must cover at least this fraction of the shorter stream."""
    min_correlation: float = 0.5
    """Refuse the estimate below this mean correlation: the streams share no motion."""
    min_motion: float = 0.05
    """A channel whose standardised scale (std / typical size: see _flat) is below this on either
    side is flat and left out; with every channel flat, the estimate is refused."""
    warp_knot_s: float | None = None
    """Fit a piecewise-linear warp with knots this far apart (skeleton seconds); None: linear."""
    max_warp_s: float = 0.25
    """Largest shift of a warp knot off the linear mapping, s."""
    warp_smoothness: float = 4.0
    """Penalty on the change of shift between neighbouring knots (per (s/knot-spacing)^2,
    relative to the mean squared residual per sample): larger keeps the warp nearer linear."""
    bootstrap: int = 200
    """Bootstrap resamples of the windows for the offset's standard deviation."""
    bootstrap_window_s: float = 1.0
    """Length of the bootstrap windows, s."""

    def __post_init__(self):
        where = "sync options"
        bad = [c for c in self.channels if c not in CHANNELS]
        if bad or not self.channels:
            raise ConfigError(where, "channels", f"{list(self.channels)} are not all known channels",
                              f"choose among {', '.join(CHANNELS)}")
        for name in ("grid_hz", "lowpass_hz", "rate_tolerance", "max_warp_s", "bootstrap_window_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(where, name, f"{v!r} is not a positive number", f"set {name} > 0")
        if self.lowpass_hz >= self.grid_hz / 2:
            raise ConfigError(where, "lowpass_hz", f"{self.lowpass_hz} Hz is not below the grid's Nyquist "
                              f"frequency ({self.grid_hz / 2} Hz)", "lower lowpass_hz or raise grid_hz")
        for name in ("min_overlap", "min_correlation"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < 1):
                raise ConfigError(where, name, f"{v!r} is not in (0, 1)", f"set {name} between 0 and 1")
        if self.rate_guess is not None and (isinstance(self.rate_guess, bool)
                                            or not (isinstance(self.rate_guess, (int, float)) and self.rate_guess > 0)):
            raise ConfigError(where, "rate_guess", f"{self.rate_guess!r} is not positive", "set a rate > 0 or null")
        for name in ("warp_knot_s", "max_offset_s"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
                raise ConfigError(where, name, f"{v!r} is not a positive number", "set > 0 s or null")
        if self.offset_guess_s is not None and (isinstance(self.offset_guess_s, bool)
                                                or not isinstance(self.offset_guess_s, (int, float))
                                                or not math.isfinite(self.offset_guess_s)):
            raise ConfigError(where, "offset_guess_s", f"{self.offset_guess_s!r} is not a number", "set seconds or null")
        for name in ("min_motion", "warp_smoothness"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(where, name, f"{v!r} is not a positive number", f"set {name} > 0")
        if isinstance(self.bootstrap, bool) or not isinstance(self.bootstrap, int) or self.bootstrap < 0:
            raise ConfigError(where, "bootstrap", f"{self.bootstrap!r} is not an integer >= 0", "set e.g. 200 (0: none)")

    @classmethod
    def from_meta(cls, value: Any, where: str) -> "SyncOptions":
        if value in (None, True, "auto"):
            return cls()
        if not isinstance(value, dict):
            raise ConfigError(where, "sync.auto", f"{value!r} is not an object of knobs",
                              "write \"sync\": \"auto\" or \"sync\": {\"auto\": {\"max_offset_s\": 5}}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigError(where, f"sync.auto.{unknown[0]}", "is not a sync knob",
                              f"use one of {', '.join(sorted(known))}")
        kw = dict(value)
        if "channels" in kw:
            if not isinstance(kw["channels"], (list, tuple)) or not all(isinstance(c, str) for c in kw["channels"]):
                raise ConfigError(where, "sync.auto.channels", f"{kw['channels']!r} is not a list of channel names",
                                  f"choose among {', '.join(CHANNELS)}")
            kw["channels"] = tuple(kw["channels"])
        try:
            return cls(**kw)
        except ConfigError as exc:
            raise ConfigError(where, f"sync.auto.{exc.field}", exc.problem, exc.fix) from None
        except TypeError as exc:  # a value of the wrong type where a comparison needs a number
            raise ConfigError(where, "sync.auto", f"has a value of the wrong type ({exc})",
                              "give numbers for the numeric knobs") from None


@dataclass(frozen=True)
class SyncResult:
    """A mapping skeleton clock -> watch clock and how well it fits."""

    offset_s: float
    """Watch time (s after the first accelerometer sample) of the skeleton's first frame."""
    rate: float
    """Watch seconds per skeleton second."""
    knots_skeleton_s: tuple[float, ...] = ()
    """Warp knots on the skeleton clock (from its first frame); empty for a linear mapping."""
    knots_watch_s: tuple[float, ...] = ()
    """The watch times of the warp knots."""
    correlation: float = float("nan")
    """Mean over the channels of the Pearson correlation at the mapping (1: identical shapes)."""
    channel_correlations: tuple[tuple[str, float], ...] = ()
    """(channel, correlation) pairs."""
    residual: float = float("nan")
    """Rms difference of the standardised signals over the overlap (0 perfect, 1.41 unrelated)."""
    offset_sd_s: float = float("nan")
    """Standard deviation of the time shift, s: bootstrap over windows of the overlap, rate fixed."""
    overlap_s: float = float("nan")
    """Watch seconds over which the two streams were compared."""
    source: str = "estimated"
    """'estimated' or 'given' (meta.json)."""

    def to_watch(self, t_skeleton: np.ndarray) -> np.ndarray:
        """Skeleton times (from its first frame) -> watch times (from the first accel sample)."""
        t = np.asarray(t_skeleton, float)
        lin = self.offset_s + self.rate * t
        if len(self.knots_skeleton_s) < 2:
            return lin
        ks, kw = np.asarray(self.knots_skeleton_s), np.asarray(self.knots_watch_s)
        out = np.interp(t, ks, kw)
        # Outside the knots: continue with the end segments' own rates.
        lo, hi = t < ks[0], t > ks[-1]
        out[lo] = kw[0] + (t[lo] - ks[0]) * (kw[1] - kw[0]) / (ks[1] - ks[0])
        out[hi] = kw[-1] + (t[hi] - ks[-1]) * (kw[-1] - kw[-2]) / (ks[-1] - ks[-2])
        return out

    def as_meta(self) -> dict[str, Any]:
        """JSON-able summary (trace.meta['sync'] and meta.json's "sync")."""
        d: dict[str, Any] = {"offset_s": float(self.offset_s), "rate": float(self.rate), "source": self.source}
        if self.knots_skeleton_s:
            d["knots"] = [[float(a), float(b)] for a, b in zip(self.knots_skeleton_s, self.knots_watch_s)]
        for key in ("correlation", "residual", "offset_sd_s", "overlap_s"):
            v = float(getattr(self, key))
            if math.isfinite(v):
                d[key] = v
        if self.channel_correlations:
            d["channels"] = {k: float(v) for k, v in self.channel_correlations}
        return d

    @classmethod
    def from_meta(cls, value: Any, where: str) -> "SyncResult":
        """A mapping written in meta.json: {"offset_s": .., "rate": .., optional "knots": [[ts, tw], ..]}."""
        fix = "write \"sync\": {\"offset_s\": 1.25, \"rate\": 1.0} (or \"sync\": \"auto\")"
        if not isinstance(value, dict) or "offset_s" not in value:
            raise DataError(where, "sync", f"{value!r} is neither 'auto' nor a mapping with offset_s", fix)
        off, rate = value.get("offset_s"), value.get("rate", 1.0)
        for name, v in (("offset_s", off), ("rate", rate)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DataError(where, f"sync.{name}", f"{v!r} is not a number", fix)
        if not rate > 0:
            raise DataError(where, "sync.rate", f"{rate!r} is not positive",
                            "give watch seconds per skeleton second (> 0)")
        knots = value.get("knots", [])
        try:
            k = np.asarray(knots, float).reshape(-1, 2) if len(knots) else np.zeros((0, 2))
        except (TypeError, ValueError):
            raise DataError(where, "sync.knots", "is not a list of [t_skeleton, t_watch] pairs", fix) from None
        if len(k) == 1 or (len(k) and (not np.all(np.isfinite(k)) or np.any(np.diff(k, axis=0) <= 0))):
            raise DataError(where, "sync.knots", "must be two or more finite pairs increasing in both times",
                            "write [[t_skeleton, t_watch], ...] with both columns strictly increasing, or drop the key")
        channels = value.get("channels") if isinstance(value.get("channels"), dict) else {}
        return cls(offset_s=float(off), rate=float(rate), knots_skeleton_s=tuple(k[:, 0]),
                   knots_watch_s=tuple(k[:, 1]),
                   source=value["source"] if isinstance(value.get("source"), str) else "given",
                   channel_correlations=tuple((str(c), float(v)) for c, v in channels.items()
                                              if isinstance(v, (int, float))),
                   **{key: float(value[key]) for key in ("correlation", "residual", "offset_sd_s", "overlap_s")
                      if isinstance(value.get(key), (int, float))})


# ---------------------------------------------------------------------------------------------
# Signals
# ---------------------------------------------------------------------------------------------


@lru_cache(maxsize=16)
def _sos(fc: float, fs: float) -> np.ndarray:
    from scipy.signal import butter

    return butter(2, fc, fs=fs, output="sos")


def _lowpass(x: np.ndarray, fc: float, fs: float) -> np.ndarray:
    from scipy.signal import sosfiltfilt

    if len(x) < 16:
        return x
    return sosfiltfilt(_sos(fc, fs), x, axis=0, padlen=min(len(x) - 1, 3 * int(fs / fc)))


def _interp(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t_new, t, x[:, k]) for k in range(x.shape[1])], axis=1)


@dataclass(frozen=True)
class _Watch:
    t: np.ndarray  # grid, s from the first accel sample
    sig: dict[str, np.ndarray]


def _watch_signals(t_acc, f, t_gyr, w, opt: SyncOptions) -> _Watch:
    h = 1.0 / opt.grid_hz
    t0 = float(t_acc[0])
    t = np.arange(0.0, float(t_acc[-1]) - t0 + 1e-9, h)
    f_g = _lowpass(_interp(t + t0, t_acc, f), opt.lowpass_hz, opt.grid_hz)
    sig = {"forearm_force": f_g[:, 0], "force_magnitude": np.linalg.norm(f_g, axis=1)}
    if w is not None:
        w_g = _interp(t + t0, t_gyr, w)
        sig["turn_rate"] = _lowpass(np.hypot(w_g[:, 1], w_g[:, 2]), opt.lowpass_hz, opt.grid_hz)
    return _Watch(t, sig)


class _Skel:
    """The skeleton's raw forearm and wrist on its own clock (from its first frame)."""

    def __init__(self, t: np.ndarray, elbow: np.ndarray, wrist: np.ndarray):
        self.t, self.joints = t, np.hstack([elbow, wrist])

    def signals(self, t_grid: np.ndarray, tau: np.ndarray, opt: SyncOptions) -> dict[str, np.ndarray]:
        """Signals at watch-grid times t_grid (uniform, step 1/grid_hz) whose skeleton times are tau.

        Positions are interpolated linearly (irregular or dropped frames are fine: only the
        timestamps matter), low-passed, then differentiated on the watch clock."""
        fs = opt.grid_hz
        ep = _lowpass(_interp(tau, self.t, self.joints), opt.lowpass_hz, fs)
        e, p = ep[:, :3], ep[:, 3:]
        x = p - e
        x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-9)
        h = 1.0 / fs
        acc = np.gradient(np.gradient(p, h, axis=0), h, axis=0)
        f = acc + np.array([0.0, 0.0, G])  # a - g with g = (0, 0, -G)
        out = {"forearm_force": np.einsum("ij,ij->i", x, f), "force_magnitude": np.linalg.norm(f, axis=1),
               "turn_rate": np.linalg.norm(np.gradient(x, h, axis=0), axis=1)}
        names = [k for k in out if k in opt.channels]
        lp = _lowpass(np.stack([out[k] for k in names], axis=1), opt.lowpass_hz, fs)
        return {k: lp[:, i] for i, k in enumerate(names)}


# Typical size of each channel, for the flatness test: a channel moving less than min_motion of
# this (std over the recording) carries no timing.
_SCALE = {"forearm_force": G, "force_magnitude": G, "turn_rate": 2.0}


def _flat(x: np.ndarray, channel: str, opt: SyncOptions) -> bool:
    return float(np.std(x)) < opt.min_motion * _SCALE[channel]


# ---------------------------------------------------------------------------------------------
# Matching
# ---------------------------------------------------------------------------------------------


def _masked_ncc(x: np.ndarray, y: np.ndarray, min_n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pearson correlation of x[j + L] with y[j] over their overlap, for every lag L.

    Returns (lags, r) with r = nan where the overlap is shorter than min_n samples. Sums over the
    overlap of each lag come from FFT correlations of the signals and of their masks."""
    from scipy.signal import correlate

    mx, my = np.ones_like(x), np.ones_like(y)

    def c(a, b):
        return correlate(a, b, mode="full", method="fft")

    n = np.rint(c(mx, my))
    sx, sy = c(x, my), c(mx, y)
    sxx, syy, sxy = c(x * x, my), c(mx, y * y), c(x, y)
    lags = np.arange(-(len(y) - 1), len(x))
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sxy - sx * sy / n
        vx = sxx - sx * sx / n
        vy = syy - sy * sy / n
        r = cov / np.sqrt(np.maximum(vx * vy, 1e-300))
    r[(n < min_n) | (vx <= 1e-12 * n) | (vy <= 1e-12 * n)] = np.nan
    return lags, r


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    d = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / d if d > 0 else float("nan")


class _Problem:
    """One synchronisation problem: the watch signals, the skeleton and the knobs."""

    def __init__(self, watch: _Watch, skel: _Skel, opt: SyncOptions, where: str):
        self.w, self.s, self.opt, self.where = watch, skel, opt, where
        self.h = 1.0 / opt.grid_hz
        self.span_w = float(watch.t[-1])
        self.span_s = float(skel.t[-1])
        self.margin = 0.5 / opt.lowpass_hz  # the filters' edge transients
        # Channels present on both sides and moving on both.
        tau = np.arange(0.0, self.span_s, self.h)
        own = skel.signals(tau, tau, replace(opt, channels=CHANNELS))
        self.channels = [c for c in opt.channels if c in watch.sig and not _flat(watch.sig[c], c, opt)
                         and not _flat(own[c], c, opt)]
        if not self.channels:
            raise DataError(where, "sync", "the streams share no motion to synchronise on: the watch's and the "
                            f"skeleton's {'/'.join(opt.channels)} signals are flat (arm still)",
                            "record a few arm raises or swings at the start, or give the mapping in meta.json "
                            "(\"sync\": {\"offset_s\": .., \"rate\": ..}) or time_offsets_s")
        self.min_n = int(opt.min_overlap * min(self.span_w, self.span_s) / self.h)

    def skeleton_on_grid(self, to_watch) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Indices of the watch grid inside the mapped skeleton span (minus edge margins), and the
        skeleton's signals there; ``to_watch`` maps skeleton times to watch times (monotone)."""
        t = self.w.t
        lo, hi = float(to_watch(np.array([0.0]))[0]), float(to_watch(np.array([self.span_s]))[0])
        inside = np.flatnonzero((t >= lo) & (t <= hi))
        if inside.size < 16:
            return inside[:0], {}
        tg = t[inside]
        # invert the monotone map on a fine table of skeleton times
        table_s = np.linspace(0.0, self.span_s, max(64, int(4 * self.span_s / self.h)))
        tau = np.interp(tg, to_watch(table_s), table_s)
        sig = self.s.signals(tg, tau, self.opt)
        keep = (tg >= max(lo, 0.0) + self.margin) & (tg <= min(hi, self.span_w) - self.margin)
        return inside[keep], {k: v[keep] for k, v in sig.items()}

    def score(self, to_watch) -> tuple[float, dict[str, float], np.ndarray, dict[str, np.ndarray]]:
        idx, sig = self.skeleton_on_grid(to_watch)
        if idx.size < max(self.min_n, 16):
            return -2.0, {}, idx, sig
        per = {c: _pearson(self.w.sig[c][idx], sig[c]) for c in self.channels}
        vals = [v for v in per.values() if math.isfinite(v)]
        return (float(np.mean(vals)) if vals else -2.0), per, idx, sig

    def coarse(self) -> tuple[float, float, float]:
        """(offset, rate, r) from masked NCC over a grid of rates."""
        opt = self.opt
        rate0 = opt.rate_guess if opt.rate_guess is not None else self.span_w / self.span_s
        off0 = opt.offset_guess_s if opt.offset_guess_s is not None else 0.0
        # Rate steps so that the drift over the skeleton span stays within a grid step.
        n_rates = int(min(201, max(1, 2 * math.ceil(rate0 * opt.rate_tolerance * self.span_s / self.h) + 1)))
        rates = rate0 * (1 + np.linspace(-opt.rate_tolerance, opt.rate_tolerance, n_rates)) if n_rates > 1 else [rate0]
        best = (-2.0, off0, rate0)
        for b in rates:
            u = np.arange(0.0, b * self.span_s, self.h)
            tau = u / b
            ssig = self.s.signals(u, tau, opt)
            total, count = None, 0
            for c in self.channels:
                lags, r = _masked_ncc(self.w.sig[c], ssig[c], self.min_n)
                total = r if total is None else total + r
                count += 1
            r = total / count
            a = lags * self.h
            ok = np.isfinite(r)
            if opt.max_offset_s is not None:
                ok &= np.abs(a - off0) <= opt.max_offset_s
            if not ok.any():
                continue
            k = int(np.flatnonzero(ok)[np.argmax(r[ok])])
            if r[k] > best[0]:
                best = (float(r[k]), float(a[k]), float(b))
        if best[0] <= -2.0:
            raise DataError(self.where, "sync", "no offset within the search range leaves enough overlap "
                            f"({opt.min_overlap:.0%} of the shorter stream)",
                            "widen sync.auto.max_offset_s, or give the mapping in meta.json")
        return best[1], best[2], best[0]

    def refine(self, a0: float, b0: float) -> tuple[float, float]:
        from scipy.optimize import minimize

        tol = self.opt.rate_tolerance
        rate0 = self.opt.rate_guess if self.opt.rate_guess is not None else self.span_w / self.span_s

        def cost(p):
            a, b = p
            if abs(b / rate0 - 1) > 1.5 * tol or b <= 0:
                return 2.0
            return -self.score(lambda ts: a + b * ts)[0]

        # Start simplex: one grid step in offset, the drift of one grid step over the span in rate.
        simplex = np.array([[a0, b0], [a0 + self.h, b0], [a0, b0 * (1 + self.h / max(self.span_s, 1e-3))]])
        res = minimize(cost, [a0, b0], method="Nelder-Mead",
                       options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-7, "maxiter": 400})
        a, b = res.x
        return (float(a), float(b)) if res.fun <= cost([a0, b0]) else (a0, b0)

    def bootstrap_sd(self, to_watch, rng: np.random.Generator) -> float:
        """Std of the best shift (rate fixed) when the windows of the overlap are resampled."""
        idx, sig = self.skeleton_on_grid(to_watch)
        if idx.size < 16:
            return float("nan")
        t = self.w.t[idx]
        shifts = np.arange(-0.2, 0.2 + 1e-9, self.h / 4)
        # z-score each channel over the overlap, then squared differences per sample and shift
        cost = np.zeros((len(shifts), idx.size))
        for c in self.channels:
            wz = self.w.sig[c][idx]
            wz = (wz - wz.mean()) / max(wz.std(), 1e-12)
            sz = (sig[c] - sig[c].mean()) / max(sig[c].std(), 1e-12)
            for k, d in enumerate(shifts):
                # skeleton shifted later by d: its value at t is the unshifted one at t - d
                cost[k] += (wz - np.interp(t - d, t, sz)) ** 2
        n_win = max(1, int(round((t[-1] - t[0]) / self.opt.bootstrap_window_s)))
        edges = np.linspace(0, idx.size, n_win + 1).astype(int)
        per_win = np.stack([cost[:, a:b].sum(axis=1) for a, b in zip(edges[:-1], edges[1:])], axis=1)
        if n_win < 2:
            return float("nan")
        best = []
        for _ in range(self.opt.bootstrap):
            pick = rng.integers(0, n_win, n_win)
            curve = per_win[:, pick].sum(axis=1)
            best.append(_parabolic_min(shifts, curve))
        return float(np.std(best))

    def warp(self, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        """Knots (skeleton s, watch s): per-knot shifts off a + b t by dynamic programming."""
        opt = self.opt
        n_k = max(2, int(round(self.span_s / opt.warp_knot_s)) + 1)
        ks = np.linspace(0.0, self.span_s, n_k)
        shifts = np.arange(-opt.max_warp_s, opt.max_warp_s + 1e-9, self.h / 2)
        idx, sig = self.skeleton_on_grid(lambda ts: a + b * ts)
        t = self.w.t
        # The skeleton signals as functions of skeleton time (filtered once, at the linear map).
        tau_lin = (t[idx] - a) / b
        zs, zw = {}, {}
        for c in self.channels:
            m, s = sig[c].mean(), max(sig[c].std(), 1e-12)
            zs[c] = (sig[c] - m) / s
            zw[c] = (self.w.sig[c] - self.w.sig[c][idx].mean()) / max(self.w.sig[c][idx].std(), 1e-12)
        lo_t, hi_t = t[idx[0]], t[idx[-1]]
        ns = len(shifts)
        # seg[k][i, j]: squared residual over segment k with shifts i (left knot) and j (right knot)
        segs = []
        n_samples = 0
        for k in range(n_k - 1):
            tl0, tr0 = a + b * ks[k], a + b * ks[k + 1]
            cost = np.full((ns, ns), np.inf)
            for i, di in enumerate(shifts):
                tl = tl0 + di
                tr = tr0 + shifts
                ok = (tr - tl) >= 0.5 * (tr0 - tl0)  # monotone, no segment faster than 2x
                # watch grid samples inside this segment's span under the linear map
                sel = np.flatnonzero((t >= tl0) & (t < tr0) & (t >= lo_t) & (t <= hi_t))
                if sel.size == 0:
                    cost[i, ok] = 0.0
                    continue
                frac = (t[sel] - tl0) / (tr0 - tl0)
                # under the warp, watch time of this fraction is tl + frac (tr - tl): the skeleton value
                # at warp time tw equals the linear-map value at tw - (di + frac (dj - di)).
                for j in np.flatnonzero(ok):
                    d = di + frac * (shifts[j] - di)
                    total = 0.0
                    for c in self.channels:
                        sv = np.interp(t[sel] - d, t[idx], zs[c])
                        total += float(np.sum((zw[c][sel] - sv) ** 2))
                    cost[i, j] = total
            n_samples += int(((t >= tl0) & (t < tr0) & (t >= lo_t) & (t <= hi_t)).sum())
            segs.append(cost)
        base = sum(float(np.sum((zw[c][idx] - zs[c]) ** 2)) for c in self.channels) / max(idx.size, 1)
        lam = opt.warp_smoothness * max(base, 1e-3) * (n_samples / max(n_k - 1, 1))
        pen = lam * ((shifts[None, :] - shifts[:, None]) / opt.max_warp_s) ** 2
        acc = np.zeros(ns)
        back = []
        for cost in segs:
            tot = acc[:, None] + cost + pen
            j_best = np.argmin(tot, axis=0)
            back.append(j_best)
            acc = tot[j_best, np.arange(ns)]
        path = [int(np.argmin(acc))]
        for bp in reversed(back):
            path.append(int(bp[path[-1]]))
        path.reverse()
        return ks, a + b * ks + shifts[path]


def _parabolic_min(x: np.ndarray, y: np.ndarray) -> float:
    k = int(np.argmin(y))
    if 0 < k < len(y) - 1:
        d = y[k - 1] - 2 * y[k] + y[k + 1]
        if d > 0:
            return float(x[k] + 0.5 * (y[k - 1] - y[k + 1]) / d * (x[1] - x[0]))
    return float(x[k])


def estimate_sync(t_accel: np.ndarray, accel: np.ndarray, t_gyro: np.ndarray | None, gyro: np.ndarray | None,
                  t_skeleton: np.ndarray, elbow: np.ndarray, wrist: np.ndarray,
                  options: SyncOptions = SyncOptions(), where: str = "recording",
                  seed: int = 0) -> SyncResult:
    """The mapping skeleton clock -> watch clock (see the module doc).

    accel (N, 3) and gyro in the WATCH frame (x along the forearm); elbow and wrist (M, 3) in a
    z-up world frame; any time origins (results are relative to t_accel[0] and t_skeleton[0]).
    Raises DataError when the streams share no motion or the best correlation is below
    ``options.min_correlation``.
    """
    opt = options
    t_accel = np.asarray(t_accel, float)
    ts = np.asarray(t_skeleton, float) - float(t_skeleton[0])
    if len(ts) < 4 or len(t_accel) < 4:
        raise DataError(where, "sync", "too few samples to synchronise", "record longer streams")
    if gyro is None and "turn_rate" in opt.channels and len(opt.channels) == 1:
        raise DataError(where, "sync", "the turn_rate channel needs a gyroscope", "add forearm_force to the channels")
    watch = _watch_signals(t_accel, np.asarray(accel, float), None if t_gyro is None else np.asarray(t_gyro, float),
                           None if gyro is None else np.asarray(gyro, float), opt)
    prob = _Problem(watch, _Skel(ts, np.asarray(elbow, float), np.asarray(wrist, float)), opt, where)
    a0, b0, _ = prob.coarse()
    a, b = prob.refine(a0, b0)

    def lin(x):
        return a + b * x

    r, per, idx, _ = prob.score(lin)
    knots_s: tuple[float, ...] = ()
    knots_w: tuple[float, ...] = ()
    mapping = lin
    if opt.warp_knot_s is not None:
        ks, kw = prob.warp(a, b)
        warped = SyncResult(offset_s=a, rate=b, knots_skeleton_s=tuple(ks), knots_watch_s=tuple(kw))
        r_w, per_w, idx_w, _ = prob.score(warped.to_watch)
        if r_w > r:  # keep the warp only where it fits better than the line
            knots_s, knots_w, mapping, r, per, idx = tuple(ks), tuple(kw), warped.to_watch, r_w, per_w, idx_w
    if not r >= opt.min_correlation:
        raise DataError(where, "sync", f"the streams share no motion: the best mean correlation of the watch's and "
                        f"the skeleton's {'/'.join(prob.channels)} is {r:.2f} (threshold {opt.min_correlation:.2f}), "
                        f"at offset {a:+.3f} s, rate {b:.4f}",
                        "check that skeleton.csv and the IMU streams are of the same session and wrist, widen the "
                        "search (sync.auto.max_offset_s, rate_tolerance), or give the mapping in meta.json")
    idx_m, sig = prob.skeleton_on_grid(mapping)
    res = []
    for c in prob.channels:
        wz = watch.sig[c][idx_m]
        wz = (wz - wz.mean()) / max(wz.std(), 1e-12)
        sz = (sig[c] - sig[c].mean()) / max(sig[c].std(), 1e-12)
        res.append(np.mean((wz - sz) ** 2))
    sd = prob.bootstrap_sd(mapping, np.random.default_rng(seed)) if opt.bootstrap > 0 else float("nan")
    return SyncResult(offset_s=a, rate=b, knots_skeleton_s=knots_s, knots_watch_s=knots_w, correlation=r,
                      channel_correlations=tuple((c, float(per[c])) for c in prob.channels),
                      residual=float(math.sqrt(np.mean(res))), offset_sd_s=sd,
                      overlap_s=float(idx_m.size * prob.h), source="estimated")


# ---------------------------------------------------------------------------------------------
# Recordings (docs/recording_format.md)
# ---------------------------------------------------------------------------------------------

STRETCH_OPTIONS = SyncOptions(rate_guess=None, rate_tolerance=0.15, max_offset_s=0.5)
"""Search around the start/end stretch, for recordings declared "align": "stretch" (streams that
start and stop together on clocks of different speeds, as UTD-MHAD): offsets within 0.5 s of the
skeleton's first frame on the watch's, rates within 15 % of the span ratio."""


def options_for(meta: Mapping[str, Any], where: str = "meta.json") -> SyncOptions:
    """The sync knobs of a recording: meta.json "sync": {"auto": {...}} over the defaults for its
    "align" (STRETCH_OPTIONS for "stretch", else SyncOptions())."""
    base = STRETCH_OPTIONS if meta.get("align") == "stretch" else SyncOptions()
    value = meta.get("sync")
    if isinstance(value, dict) and isinstance(value.get("auto"), dict):
        merged = {**{k: getattr(base, k) for k in base.__dataclass_fields__}, **value["auto"]}
        return SyncOptions.from_meta(merged, where)
    return base


def _watch_streams(rec, streams) -> tuple:
    """(t_accel, f, t_gyro, w) in the watch frame on the aligned watch clock."""
    if "accel" in streams:
        acc, gyr = streams["accel"], streams.get("gyro")
    else:
        from armtrak_bench.datasets.recorded import _from_fused

        acc, gyr = _from_fused(streams["linear_accel"], streams["rotation_vector"])
    m = np.asarray(rec.meta.get("sensor_to_watch") or np.eye(3), float)
    f = acc.data @ m.T
    w = None if gyr is None else gyr.data @ m.T
    return acc.t, f, (None if gyr is None else gyr.t), w


def estimate_for_recording(rec, streams, options: SyncOptions | None = None) -> SyncResult:
    """Estimate the mapping of an inspected recording (streams: recorded._align's IMU streams)."""
    where = str(rec.folder / "skeleton.csv")
    if rec.skeleton_t is None or not rec.skeleton:
        raise DataError(str(rec.folder), "sync", "there is no skeleton.csv to synchronise",
                        "drop the \"sync\" key, or add the skeleton stream")
    side = "right" if rec.meta.get("wrist") == "right" else "left"
    t_a, f, t_g, w = _watch_streams(rec, streams)
    opt = options if options is not None else options_for(rec.meta, str(rec.folder / "meta.json"))
    # Mirroring leaves f_x and |(w_y, w_z)| unchanged, and the skeleton's side is the worn one.
    return estimate_sync(t_a, f, t_g, w, rec.skeleton_t, rec.skeleton[f"{side}_elbow"],
                         rec.skeleton[f"{side}_wrist"], opt, where)


def correlation_at(rec, streams, mapping: SyncResult, options: SyncOptions | None = None) -> float:
    """The mean correlation of the channels under a given mapping (e.g. the stretch), on the
    same signals and overlap rules as the estimate: how well that mapping lines the streams up."""
    side = "right" if rec.meta.get("wrist") == "right" else "left"
    t_a, f, t_g, w = _watch_streams(rec, streams)
    opt = options if options is not None else options_for(rec.meta, str(rec.folder / "meta.json"))
    watch = _watch_signals(np.asarray(t_a), f, None if t_g is None else np.asarray(t_g), w, opt)
    ts = rec.skeleton_t - rec.skeleton_t[0]
    skel = _Skel(ts, rec.skeleton[f"{side}_elbow"], rec.skeleton[f"{side}_wrist"])
    r = _Problem(watch, skel, opt, str(rec.folder)).score(mapping.to_watch)[0]
    return r if r > -2.0 else float("nan")  # -2: the mapping leaves too little overlap


def resolve_for_recording(rec, streams) -> SyncResult | None:
    """The mapping meta.json's "sync" asks for: None without the key, estimated for "auto" (or
    {"auto": {knobs}}), else the mapping written there."""
    value = rec.meta.get("sync")
    if value is None:
        return None
    where = str(rec.folder / "meta.json")
    if value == "auto" or (isinstance(value, dict) and "auto" in value):
        try:
            return estimate_for_recording(rec, streams)
        except ConfigError as exc:
            raise DataError(exc.where, exc.field, exc.problem, exc.fix) from None
    return SyncResult.from_meta(value, where)


def trace_meta(result: SyncResult) -> dict[str, Any]:
    """Flat JSON-able scalars for trace.meta."""
    d = result.as_meta()
    out = {f"sync_{k}": v for k, v in d.items() if k not in ("knots", "channels")}
    out["sync_knots"] = len(result.knots_skeleton_s)
    for k, v in d.get("channels", {}).items():
        out[f"sync_corr_{k}"] = v
    return out


def _without_sync(rec):
    from dataclasses import replace as dc_replace

    return dc_replace(rec, meta={k: v for k, v in rec.meta.items() if k != "sync"})


POOR_CORRELATION = 0.7
"""The validator warns below this mean correlation (the loader refuses below min_correlation)."""
POOR_OFFSET_SD_S = 0.05
"""... and above this offset standard deviation, s."""
DISAGREE_S = 0.1
"""... and when the declared alignment differs from the estimate by more than this (rms over the
skeleton's frames), s: the acceleration-based estimators suffer from 0.1-0.3 s."""


def check_recording(rec) -> list:
    """The validator's sync report on an inspected recording without errors: one 'info' line with
    the estimated mapping, and warnings when its quality is poor or when the declared alignment
    (time_offsets_s, stretch or a given "sync") disagrees with it."""
    from armtrak_bench.datasets.recorded import Problem, _align

    if rec.skeleton_t is None or not rec.skeleton:
        return []
    where = str(rec.folder / "skeleton.csv")
    plain = _without_sync(rec)
    streams, sk_declared, _ = _align(plain)
    try:
        est = estimate_for_recording(rec, streams)
    except ArmtrakError as exc:
        return [Problem(where, "sync", f"the clocks could not be synchronised from the motion ({exc.problem})",
                        "check the alignment by hand (time_offsets_s or \"sync\" in meta.json)", "warning")]
    out = [Problem(where, "sync", f"estimated skeleton -> watch clock: offset {est.offset_s:+.3f} s "
                   f"(sd {est.offset_sd_s:.3f} s), rate {est.rate:.5f}, correlation {est.correlation:.2f}, "
                   f"overlap {est.overlap_s:.1f} s", "armtrak-sync --write FOLDER stores it in meta.json "
                   "(or set \"sync\": \"auto\")", "info")]
    if est.correlation < POOR_CORRELATION or not est.offset_sd_s <= POOR_OFFSET_SD_S:
        out.append(Problem(where, "sync", f"the synchronisation is poor (correlation {est.correlation:.2f}, offset "
                           f"sd {est.offset_sd_s:.3f} s)", "check that the streams are of the same session; record "
                           "a few distinct arm raises, or give the mapping by hand", "warning"))
    value = rec.meta.get("sync")
    if value is None:
        declared = sk_declared
        label = f"the declared alignment ('{rec.meta.get('align', 'offsets')}')"
    elif value == "auto" or (isinstance(value, dict) and "auto" in value):
        return out
    else:
        try:
            given = SyncResult.from_meta(value, str(rec.folder / "meta.json"))
            declared = given.to_watch(rec.skeleton_t - rec.skeleton_t[0])
        except ArmtrakError:
            return out  # the loader reports the malformed key
        label = "the mapping given in meta.json \"sync\""
    estimated = est.to_watch(rec.skeleton_t - rec.skeleton_t[0])
    inside = (estimated >= 0) & (estimated <= float(streams[next(iter(streams))].t[-1]))
    if inside.any():
        diff = float(np.sqrt(np.mean((declared[inside] - estimated[inside]) ** 2)))
        if diff > max(DISAGREE_S, 3 * est.offset_sd_s):
            out.append(Problem(where, "sync", f"{label} puts the skeleton {diff:.3f} s (rms) away from the estimated "
                               "mapping", "set \"sync\": \"auto\" or write the estimate with armtrak-sync --write",
                               "warning"))
    return out


def write_sync(folder: Path, result: SyncResult) -> Path:
    """Store the mapping as meta.json "sync", keeping every other key; atomic (temp file + os.replace)."""
    path = Path(folder) / "meta.json"
    meta = json.loads(path.read_text(encoding="utf-8"))
    meta["sync"] = result.as_meta()
    meta["sync"]["source"] = "armtrak-sync"
    tmp = path.with_name(f".meta.json.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def _describe(r: SyncResult) -> str:
    ch = ", ".join(f"{k} {v:.2f}" for k, v in r.channel_correlations)
    warp = f", warp with {len(r.knots_skeleton_s)} knots" if r.knots_skeleton_s else ""
    return (f"offset {r.offset_s:+.4f} s (sd {r.offset_sd_s:.4f} s), rate {r.rate:.6f}{warp}; correlation "
            f"{r.correlation:.3f} ({ch}), residual {r.residual:.3f}, overlap {r.overlap_s:.1f} s")


def sync_folder(folder: Path, options: Mapping[str, Any], write: bool) -> tuple[bool, str]:
    """(ok, line) for one recording folder."""
    from armtrak_bench.datasets.recorded import _align, inspect_recording

    rec = inspect_recording(folder)
    errors = [p for p in rec.problems if p.severity == "error"]
    if errors:
        e = errors[0]
        return False, f"FAIL: {folder}: {e.where}: field '{e.field}': {e.problem}. Fix: {e.fix}"
    try:
        opt = options_for(rec.meta, str(folder / "meta.json"))
        if options:
            opt = replace(opt, **options)
        streams, _, _ = _align(_without_sync(rec))
        result = estimate_for_recording(rec, streams, opt)
    except ArmtrakError as exc:
        return False, f"FAIL: {folder}: {exc}"
    line = f"ok: {folder}: {_describe(result)}"
    if write:
        write_sync(folder, result)
        line += " (written to meta.json \"sync\")"
    return True, line
