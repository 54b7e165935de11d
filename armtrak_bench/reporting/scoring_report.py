"""Runs for the probabilistic scores (docs/scoring.md): estimators on a dataset through the runner,
the calibration and spread-vs-error figures, the cost of posteriors
(``python -m armtrak_bench.commands.scoring``; the scores: armtrak_bench/evaluation/scoring.py)."""

from __future__ import annotations

import numpy as np

from armtrak_bench.evaluation.scoring import COVERAGE_LEVELS, JOINTS, concat, summarise


def cells_runs(dataset_name: str, estimators: list[str], knobs: dict, orientation: str,
                max_traces: int | None, seed: int = 0):
    """{estimator: [TraceRun]} over the first ``max_traces`` traces of the dataset."""
    from armtrak_bench import registry
    from armtrak_bench.evaluation.runner import Cell, blind_trace, run_trace

    dataset = registry.build("dataset", dataset_name)
    orient = registry.build("orientation", orientation)
    ids = list(dataset.trace_ids())
    if max_traces:
        # Evenly spread over the list (its order groups users / sessions / actions).
        ids = [ids[i] for i in np.unique(np.linspace(0, len(ids) - 1, max_traces).round().astype(int))]
    traces = [dataset.load(i) for i in ids]
    out = {}
    for name in estimators:
        # A knob applies to the estimators that have it (posterior_temperature: the smoother only).
        est = registry.build("estimator", name, knobs, known_only=True)
        cell = Cell(estimator_name=name, estimator=est, dataset_name=dataset_name, dataset=dataset,
                    orientation=orient, seed=seed)
        out[name] = [run_trace(est, tr, orient, seed, blind=blind_trace(cell, tr)) for tr in traces]
    return out


def figures(runs: dict, title: str, out_dir, stem: str) -> dict:
    """Calibration (nominal vs observed coverage) and spread-vs-error figures; returns the numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    levels = np.linspace(0.05, 0.95, 19)
    numbers = {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    fig2, axes2 = plt.subplots(1, 2, figsize=(10, 4.5))
    for name, rs in runs.items():
        sc = concat([r.scores for r in rs])
        summ = summarise(sc, COVERAGE_LEVELS)
        summ["elbow_median_cm"] = float(np.median(sc["elbow"].error_cm)) if sc["elbow"].error_cm.size else float("nan")
        numbers[name] = summ
        for ax, ax2, j in zip(axes, axes2, JOINTS):
            s = sc[j]
            if np.all(np.isnan(s.u)):
                continue
            ax.plot(levels, [np.mean(s.u < a) for a in levels], marker=".", label=name)
            # Steps binned by predicted spread (deciles): mean error per bin against mean spread.
            edges = np.unique(np.quantile(s.spread_cm, np.linspace(0, 1, 11)))
            b = np.clip(np.searchsorted(edges, s.spread_cm, side="right") - 1, 0, len(edges) - 2)
            xs = [s.spread_cm[b == i].mean() for i in range(len(edges) - 1) if np.any(b == i)]
            ys = [s.error_cm[b == i].mean() for i in range(len(edges) - 1) if np.any(b == i)]
            ax2.plot(xs, ys, marker="o", label=name)
    for ax, ax2, j in zip(axes, axes2, JOINTS):
        ax.plot([0, 1], [0, 1], "k--", lw=1, label="calibrated")
        ax.set(xlabel="nominal coverage", ylabel="observed coverage", title=f"{j}", xlim=(0, 1), ylim=(0, 1))
        lim = max([1.0] + [l.get_xdata().max() for l in ax2.get_lines()] + [l.get_ydata().max() for l in ax2.get_lines()])
        ax2.plot([0, lim], [0, lim], "k--", lw=1, label="error = spread")
        ax2.set(xlabel="predicted mean distance (spread), cm", ylabel="mean error, cm", title=f"{j}")
        ax.legend(fontsize=7)
        ax2.legend(fontsize=7)
    fig.suptitle(f"Calibration: {title}")
    fig2.suptitle(f"Spread vs error (steps binned by spread deciles): {title}")
    for f, kind in ((fig, "calibration"), (fig2, "spread_error")):
        f.tight_layout()
        f.savefig(out_dir / f"{kind}_{stem}.png", dpi=110)
        plt.close(f)
    return numbers


def overhead(dataset_name: str, estimators: list[str]) -> dict:
    """Wall seconds of each estimator's whole cell (runner.compute_cell: warm-up, estimates,
    metrics) with its yaml knobs and, where it has a posterior, with posterior_support=0."""
    import dataclasses
    import time

    from armtrak_bench import registry
    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.evaluation.runner import Cell, compute_cell

    dataset = registry.build("dataset", dataset_name)
    out: dict = {}
    for name in estimators:
        est = registry.build("estimator", name)
        variants = [("with", est)]
        if hasattr(est, "posterior_support"):
            variants.append(("without", dataclasses.replace(est, posterior_support=0)))
        for label, e in variants:
            cell = Cell(estimator_name=name, estimator=e, dataset_name=dataset_name, dataset=dataset,
                        orientation=OracleOrientation(), seed=0)
            t0 = time.perf_counter()
            compute_cell(cell, progress=False, memory="none")
            out[f"{name}/{label}"] = time.perf_counter() - t0
    out["total_with"] = sum(v for k, v in out.items() if k.endswith("/with"))
    out["total_without"] = sum(out.get(f"{n}/without", out[f"{n}/with"]) for n in estimators)
    return out
