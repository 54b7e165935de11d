"""The UTD-MHAD self-calibration report (docs/sync_and_calibration.md): per-trial estimates and
one fit per subject (``python -m armtrak_bench.commands.calibration --report utd_mhad``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from armtrak_bench.arm.frames import G
from armtrak_bench.datasets.calibration import CalibrationOptions, estimate_calibration, find_windows, fit_accel


def report_utd_mhad(opt: CalibrationOptions = CalibrationOptions(), every: int = 1, out=print) -> dict[str, Any]:
    """Per-trial estimates over every ``every``-th trial, and one fit per subject over the slow
    windows of all its trials (one sensor per subject; the trials' poses together cover more of
    the sphere than one trial's)."""
    from armtrak_bench.datasets.recorded import _align, inspect_recording
    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

    ds = UtdMhadDataset()
    ids = ds.trace_ids()[::every]
    per_trial, pooled = [], {}
    for tid in ids:
        rec = inspect_recording(ds.recording_folder(tid))
        streams, _, _ = _align(rec)
        a, g = streams["accel"], streams["gyro"]
        c = estimate_calibration(a, g, opt)
        win = find_windows(a, g, opt)
        p = pooled.setdefault(str(rec.meta.get("user")), {"means": [], "gyro": [], "norm": []})
        p["means"].append(win.accel_mean[win.slow])
        p["gyro"].append(win.gyro_mean[win.still])
        p["norm"].append(np.linalg.norm(a.data, axis=1))
        per_trial.append(c)
    n = len(per_trial)
    ok = [c for c in per_trial if c.accel_ok]
    gy = [c for c in per_trial if c.gyro_ok]
    out(f"## Self-calibration on UTD-MHAD ({n} trials; window {opt.window_s} s, accel std < {opt.max_accel_std} "
        f"m/s^2, mean |gyro| < {opt.max_slow_rate} rad/s, still: gyro std < {opt.max_gyro_std} rad/s)\n")
    med = float(np.median(np.concatenate([np.concatenate(p["norm"]) for p in pooled.values()])))
    out(f"- median |f| over every sample of these trials: {med:.2f} m/s^2 ({med / G - 1:+.1%} against g)")
    out(f"- slow windows per trial: median {np.median([c.slow_windows for c in per_trial]):.0f}, "
        f"still windows: median {np.median([c.still_windows for c in per_trial]):.0f}; accelerometer fit possible "
        f"(>= {opt.min_windows} slow windows) in {len(ok)} trials, gyro bias in {len(gy)}")
    if ok:
        out(f"- per-trial fits: scale {_q([c.accel_scale[0] for c in ok])}, |bias| "
            f"{_q([np.linalg.norm(c.accel_bias) for c in ok])} m/s^2 (posterior sd of a component "
            f"{_q([max(c.accel_bias_sd) for c in ok])}), direction spread {_q([c.direction_spread for c in ok])}")
    if gy:
        out(f"- per-trial gyro bias |b_g|: {_q([np.linalg.norm(c.gyro_bias) for c in gy])} rad/s")
    out("\nOne fit per subject over the slow windows of all its trials (percentiles are 5 / 50 / 95 %):\n")
    out("| subject | slow windows | spread | scale (sd) | bias m/s^2 (sd of a component) | median |m| before -> after | gyro bias rad/s (still windows) |")
    out("|---|---|---|---|---|---|---|")
    summary: dict[str, Any] = {"per_trial": [c.as_meta() for c in per_trial], "subjects": {}}
    for user, p in sorted(pooled.items()):
        means = np.concatenate(p["means"]) if p["means"] else np.zeros((0, 3))
        gyro = np.concatenate(p["gyro"]) if p["gyro"] else np.zeros((0, 3))
        if len(means) < opt.min_windows:
            out(f"| {user} | {len(means)} | - | - | - | - | - |")
            continue
        s, b, s_sd, b_sd = fit_accel(means, opt)
        u = means / np.linalg.norm(means, axis=1, keepdims=True)
        spread = float(np.sqrt(max(np.linalg.eigvalsh(np.cov(u.T))[0], 0.0)))
        before = float(np.median(np.linalg.norm(means, axis=1)))
        after = float(np.median(np.linalg.norm((means - b) / s, axis=1)))
        gb = np.median(gyro, axis=0) if len(gyro) else np.full(3, np.nan)
        out(f"| {user} | {len(means)} | {spread:.2f} | {s[0]:.3f} ({s_sd:.3f}) | "
            f"({b[0]:+.2f}, {b[1]:+.2f}, {b[2]:+.2f}), |b| {np.linalg.norm(b):.2f} ({max(b_sd):.2f}) | "
            f"{before:.2f} -> {after:.2f} | ({gb[0]:+.3f}, {gb[1]:+.3f}, {gb[2]:+.3f}) ({len(gyro)}) |")
        summary["subjects"][user] = {"scale": s.tolist(), "bias": b.tolist(), "spread": spread}
    return summary


def _q(x) -> str:
    return " / ".join(f"{v:.3f}" for v in np.percentile(np.asarray(x, float), [5, 50, 95]))
