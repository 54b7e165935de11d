"""The UTD-MHAD report on clock synchronisation (docs/sync_and_calibration.md): the estimated
mappings against the start/end stretch, then the estimators' errors with each sync variant through
the runner (``python -m armtrak_bench.commands.sync --report utd_mhad``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from armtrak_bench.datasets.sync import SyncResult, correlation_at
from armtrak_bench.errors import ArmtrakError, ConfigError


def _pct(x, qs=(5, 25, 50, 75, 95)) -> str:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return " / ".join(f"{v:.3f}" for v in np.percentile(x, qs)) if x.size else "-"


def report_utd_mhad(every: int = 1, eval_every: int = 4,
                    estimators: tuple[str, ...] = ("averaging", "viterbi", "smoother"),
                    orientation: str = "oracle", variants: tuple[str, ...] = ("stretch", "auto"),
                    out=print) -> dict[str, Any]:
    """Stretch against the estimated sync on UTD-MHAD: the distribution of the estimated mappings
    over every ``every``-th trial, then the estimators' errors through the runner on every
    ``eval_every``-th trial with each variant of ``variants`` (UtdMhadDataset.sync values)."""
    import time

    from armtrak_bench.datasets.recorded import _align, inspect_recording
    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset, _cached_sync
    from armtrak_bench.registry import build
    from armtrak_bench.evaluation.runner import run_trace

    base = UtdMhadDataset()
    ids = base.trace_ids()
    rows, refused = [], []
    t0 = time.perf_counter()
    for tid in ids[::every]:
        rec = inspect_recording(base.recording_folder(tid))
        streams, _, _ = _align(rec)
        span_w = float(streams["accel"].t[-1])
        span_s = float(rec.skeleton_t[-1] - rec.skeleton_t[0])
        found = _cached_sync(rec)  # the loader's estimate (kept beside the conversion)
        if "refused" in found:
            refused.append((tid, found["refused"]))
            continue
        r = SyncResult.from_meta(found, tid)
        try:
            r_stretch = correlation_at(rec, streams, SyncResult(0.0, span_w / span_s))
        except ArmtrakError:
            r_stretch = float("nan")
        rows.append({"corr_stretch": r_stretch, "start": r.offset_s, "end": r.offset_s + r.rate * span_s - span_w,
                     "rate_ratio": r.rate / (span_w / span_s), "rate_hz": NOMINAL_KINECT_HZ / r.rate,
                     "corr": r.correlation, "sd": r.offset_sd_s,
                     **{f"corr_{k}": v for k, v in r.channel_correlations}})
    est_s = time.perf_counter() - t0
    out(f"## Estimated sync on UTD-MHAD ({len(rows)} of {len(ids[::every])} trials synchronised, "
        f"{len(refused)} refused; {est_s:.0f} s)\n")
    out("Percentiles 5 / 25 / 50 / 75 / 95 over the trials; differences to the start/end stretch in s "
        "(positive: the estimate puts the skeleton later on the IMU clock).\n")
    out("| quantity | 5 / 25 / 50 / 75 / 95 % |\n|---|---|")
    labels = {"start": "shift of the first frame vs stretch, s", "end": "shift of the last frame vs stretch, s",
              "rate_ratio": "rate / stretch rate", "rate_hz": "implied skeleton frame rate, fps (IMU at 50 Hz)",
              "corr": "mean correlation", "corr_stretch": "mean correlation at the stretch",
              "sd": "offset sd (bootstrap), s"}
    for k in list(labels) + sorted({k for r in rows for k in r if k.startswith("corr_") and k not in labels}):
        out(f"| {labels.get(k, k.replace('corr_', 'correlation, '))} | {_pct([r[k] for r in rows if k in r])} |")
    for tid, why in refused[:10]:
        out(f"\nrefused: {tid}: {why}")
    # Estimator errors with each variant, through the runner's per-trace path.
    orient = build("orientation", orientation)
    ests = {n: build("estimator", n) for n in estimators}
    subset = ids[::eval_every]
    errs: dict[tuple[str, str], list[np.ndarray]] = {}
    t0 = time.perf_counter()
    for v in variants:
        ds = UtdMhadDataset(**variant_knobs(v))
        for tid in subset:
            try:
                trace = ds.load(tid)
            except ArmtrakError:  # sync refused: the loader would need the stretch
                trace = UtdMhadDataset(**{**variant_knobs(v), "sync": "stretch"}).load(tid)
            for name, est in ests.items():
                run = run_trace(est, trace, orient)
                errs.setdefault((v, name), []).append(np.asarray(run.errors.elbow_cm))
    run_s = time.perf_counter() - t0
    out(f"\n## Elbow error by alignment ({len(subset)} trials: every {eval_every}th; orientation={orientation}; "
        f"{run_s:.0f} s)\n")
    out("pooled: median over every step of every trial; per-trial: median of the per-trial medians.\n")
    out(f"better: trials whose median error is lower than with {variants[0]}; sign test p (two-sided); "
        "mean difference of the per-trial medians with a 95 % bootstrap interval (negative: lower error).\n")
    out("| estimator | " + " | ".join(f"{v} pooled / per-trial (cm)" for v in variants)
        + " | " + " | ".join(f"{v}: better, p, mean diff (cm)" for v in variants[1:]) + " |")
    out("|---" * (1 + 2 * len(variants) - 1) + "|")
    summary: dict[str, Any] = {"mappings": rows, "refused": refused}
    rng = np.random.default_rng(0)
    for name in estimators:
        cells, better = [], []
        med0 = np.array([np.median(e) for e in errs[(variants[0], name)]])
        for v in variants:
            e = errs[(v, name)]
            med = np.array([np.median(x) for x in e])
            cells.append(f"{np.median(np.concatenate(e)):.1f} / {np.median(med):.1f}")
            summary[f"{v}/{name}"] = float(np.median(np.concatenate(e)))
            if v != variants[0]:
                d = med - med0
                boot = [np.mean(rng.choice(d, d.size)) for _ in range(2000)]
                better.append(f"{int(np.sum(d < 0))}/{d.size}, p {_sign_test(int(np.sum(d < 0)), int(np.sum(d != 0))):.2f}, "
                              f"{np.mean(d):+.2f} [{np.percentile(boot, 2.5):+.2f}, {np.percentile(boot, 97.5):+.2f}]")
        out(f"| {name} | " + " | ".join(cells) + " | " + " | ".join(better) + " |")
    return summary


def _sign_test(k: int, n: int) -> float:
    """Two-sided binomial sign test of k successes in n (p = 1/2)."""
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(k, n, 0.5).pvalue)


def variant_knobs(name: str) -> dict[str, Any]:
    """UtdMhadDataset knobs of a report variant: 'stretch', 'auto', and '+cal' for calibrate=True."""
    sync_name, _, extra = name.partition("+")
    if sync_name not in ("stretch", "auto") or extra not in ("", "cal"):
        raise ConfigError("armtrak-sync --variants", name, "is not a variant", "use stretch, auto, stretch+cal or auto+cal")
    return {"sync": sync_name, "calibrate": extra == "cal"}


NOMINAL_KINECT_HZ = 30.0
"""UTD-MHAD's skeleton timestamps are frame / 30 s (the converter's nominal rate)."""
