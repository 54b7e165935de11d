"""Leaderboard tables per session / action for one dataset, from stored cells (no recomputation).

    python -m armtrak_bench.commands.leaderboard_real results/runs/cells --dataset utd_mhad \
        --group gesture --out results/tables/leaderboard_utd_mhad.md

Rows are the groups of a trace-level column (``gesture`` for UTD-MHAD actions, ``trace_id`` for
the mocap clips, ``session`` for sim_paper) plus ``all``; columns are estimators; a cell is
"elbow / wrist", the median over the group's traces of each trace's median error (cm), with the
number of traces in the row. ``all`` is the session aggregate the runner pooled over every step
of every trace (the ``all`` row of summary.csv), so it weights long traces more. One table per
orientation source. The lowest elbow error of a row is in bold. A cell that ran on fewer traces
than the row has is shown as ``missing (k/n)``: a median over other traces is not comparable.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from armtrak_bench.errors import DataError


def leaderboard(df, dataset: str, group: str, orientation: str, estimators: Sequence[str] | None = None,
                prior: str = "none") -> tuple[list[str], list[tuple[str, int, dict[str, str]]]]:
    """(estimator columns, rows of (group, n_traces, {estimator: 'elbow / wrist'})) for one
    orientation source; per-group medians over traces of the per-trace medians."""
    d = df[(df["dataset"] == dataset) & (df["orientation"] == orientation) & (df["prior"] == prior)]
    if d.empty:
        raise DataError("leaderboard", "cells", f"no cell of dataset {dataset!r} with orientation "
                        f"{orientation!r} and prior {prior!r}", "run armtrak-bench on it first")
    ests = [e for e in (estimators or sorted(d["estimator"].unique())) if e in set(d["estimator"])]
    tr = d[d["level"] == "trace"]
    wide = tr.pivot_table(index=["estimator", "trace_id", group], columns="metric", values="value",
                          aggfunc="mean").reset_index()
    groups = sorted(wide[group].dropna().unique(), key=str)
    rows = []
    for g in groups:
        sub = wide[wide[group] == g]
        n = sub["trace_id"].nunique()
        cells = {}
        for e in ests:
            s = sub[sub["estimator"] == e]
            if s["trace_id"].nunique() < n:
                cells[e] = f"missing ({s['trace_id'].nunique()}/{n})"
            else:
                cells[e] = (float(np.median(s["elbow_median_cm"])), float(np.median(s["wrist_median_cm"])))
        rows.append((str(g), n, cells))
    ses = d[(d["level"] == "session") & (d["session"] == "all")]
    n_all = tr["trace_id"].nunique()
    cells = {}
    for e in ests:
        s = ses[ses["estimator"] == e].set_index("metric")["value"]
        k = tr[tr["estimator"] == e]["trace_id"].nunique()
        cells[e] = (float(s["elbow_median_cm"]), float(s["wrist_median_cm"])) if k == n_all else f"missing ({k}/{n_all})"
    rows.append(("all (pooled steps)", n_all, cells))
    return ests, rows


def markdown(ests: list[str], rows, group: str) -> str:
    lines = [f"| {group} | n | " + " | ".join(ests) + " |", "|---|---|" + "---|" * len(ests)]
    for g, n, cells in rows:
        vals = [c[0] for c in cells.values() if isinstance(c, tuple)]
        best = min(vals) if vals else None
        txt = []
        for e in ests:
            c = cells[e]
            if isinstance(c, tuple):
                s = f"{c[0]:.1f} / {c[1]:.1f}"
                txt.append(f"**{s}**" if c[0] == best else s)
            else:
                txt.append(c)
        lines.append(f"| {g} | {n} | " + " | ".join(txt) + " |")
    return "\n".join(lines)
