"""The facing error of each FDM mode on a dataset, through orientation filters (docs/sensor_pipeline.md):
``python -m armtrak_bench.commands.facing``."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from armtrak_bench.orientation.facing import cut_start, filter_frame_yaw, wrap_angle
from armtrak_bench.orientation.sources import orientation_metrics
from armtrak_bench import registry


def facing_table(dataset: str, overrides: Mapping[str, Any], orientations: Sequence[str], modes: Sequence[str],
                 cut_s: float = 0.0, every: int = 1, out: Callable[[str], None] = print) -> None:
    """One markdown row per (orientation, FDM mode): the facing error (deg) of every ``every``-th
    trace of conf/dataset/DATASET.yaml (with ``overrides``), each trace cut by its first ``cut_s``."""
    ds = registry.build("dataset", dataset, overrides)
    ids = ds.trace_ids()[::every]
    out("| orientation | fdm.mode | traces | with a fix | facing err deg (median of trace medians) "
        "| p90 of trace medians | facing err deg, every sample (median) | forearm err deg (median) |\n"
        "|---|---|---|---|---|---|---|---|")
    for oname in orientations:
        src = registry.build("orientation", oname)
        rows = {m: [] for m in modes}
        for tid in ids:
            trace = cut_start(ds.load(tid), cut_s) if cut_s > 0 else ds.load(tid)
            for mode in modes:
                s = dataclasses.replace(src, fdm=dataclasses.replace(src.fdm, mode=mode))
                res = s.run(trace.without_truth())
                ref = filter_frame_yaw(trace, res.earth.r_ecs, res.earth.t)
                err = np.degrees(np.abs(wrap_angle(res.facing.yaw - ref)))
                rows[mode].append((np.median(err[res.facing.ok]) if res.facing.ok.any() else np.nan,
                                   np.median(err),
                                   orientation_metrics(trace, res)["forearm_err_deg_median"]))
        for mode, v in rows.items():
            v = np.array(v)
            fixed = np.isfinite(v[:, 0])
            out(f"| {oname} | {mode} | {len(v)} | {fixed.sum()} | "
                f"{np.median(v[fixed, 0]) if fixed.any() else np.nan:.1f} | "
                f"{np.percentile(v[fixed, 0], 90) if fixed.any() else np.nan:.1f} | "
                f"{np.median(v[:, 1]):.1f} | {np.median(v[:, 2]):.1f} |")
