"""Does the simulator rank the estimators as real data does? Spearman rank correlations from stored cells.

For every simulated preset (default sim_real, sim_quick) and every real dataset (mocap,
utd_mhad), with the same orientation source on both sides (oracle, complementary), the
estimators' median elbow (and wrist) errors pooled over all traces (session 'all') are read from
the results store and correlated with ``scipy.stats.spearmanr``: +1 when the simulator orders the
estimators exactly as the real data, -1 when it orders them backwards. Nothing is run here; the
cells come from e.g.

    armtrak-bench suite=real dataset=sim_real orientation=oracle results_dir=results/runs/sim
    armtrak-bench suite=real dataset=mocap orientation=oracle results_dir=results/runs/real_v2

    python -m armtrak_bench.commands.rank_correlation results/runs/sim results/runs/real_v2 \\
        --out results/tables/rank_correlation.md

Where a store holds several cells of one (estimator, dataset, orientation) (other knobs, older
dataset versions), the newest one counts, and the table says which cells were used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from armtrak_bench.errors import ArmtrakError, DataError
from armtrak_bench.evaluation.metrics import check_metric_names
from armtrak_bench.evaluation.results import command_line_error, load_results

SUITE = "real"
"""conf/suite/NAME.yaml: the estimators correlated when none are named."""
METRICS = check_metric_names(("elbow_median_cm", "wrist_median_cm"), "rank_correlation.METRICS")
"""The pooled errors correlated (names of metrics.METRICS)."""


def error_table(stores: Sequence[Path], estimators: Sequence[str] | None = None):
    """(dataset, orientation, metric) x estimator errors, newest cell per key, pooled session 'all'.

    ``estimators``: conf/estimator names, in column order (default: the members of conf/suite/real.yaml).

    Returns the wide DataFrame (index dataset, orientation, metric; one column per estimator) and
    the cells used (estimator, dataset, orientation, cell_id, dataset_version, created_utc).
    """
    import pandas as pd

    from armtrak_bench import registry

    estimators = list(estimators) if estimators else registry.suite_members(SUITE)
    df = load_results(list(Path(p) for p in _files(stores)))
    if df.empty:
        raise DataError("rank correlation", "stores", "hold no result cells",
                        "run armtrak-bench suite=real ... results_dir=<store> first")
    sub = df[(df["level"] == "session") & (df["session"] == "all") & df["metric"].isin(METRICS)
             & df["estimator"].isin(estimators)]
    newest = (sub.sort_values("created_utc").groupby(["estimator", "dataset", "orientation"]).tail(1)
              [["estimator", "dataset", "orientation", "cell_id", "dataset_version", "created_utc"]])
    sub = sub[sub["cell_id"].isin(newest["cell_id"])]
    wide = sub.pivot_table(index=["dataset", "orientation", "metric"], columns="estimator", values="value")
    wide = wide.reindex(columns=[e for e in estimators if e in wide.columns])
    return wide, newest.sort_values(["dataset", "orientation", "estimator"]).reset_index(drop=True)


def _files(stores: Sequence[Path]) -> list[Path]:
    from armtrak_bench.evaluation.results import result_files

    files: list[Path] = []
    for s in stores:
        p = Path(s)
        if not p.is_dir():
            raise DataError("rank correlation", str(p), "is not a folder", "give result store folders")
        files += result_files(p)
    return files


def correlations(wide, simulated: Sequence[str], real: Sequence[str],
                 orientations: Sequence[str] = ("oracle", "complementary")) -> list[dict]:
    """Spearman rho (and p-value, n) per (simulated, real, orientation, metric), over the
    estimators present on both sides."""
    from scipy.stats import spearmanr

    rows = []
    for sim in simulated:
        for rd in real:
            for o in orientations:
                for m in METRICS:
                    try:
                        a, b = wide.loc[(sim, o, m)], wide.loc[(rd, o, m)]
                    except KeyError:
                        continue
                    both = a.notna() & b.notna()
                    n = int(both.sum())
                    if n < 3:
                        continue
                    rho, p = spearmanr(a[both].to_numpy(), b[both].to_numpy())
                    rows.append({"simulated": sim, "real": rd, "orientation": o, "metric": m,
                                 "rho": float(rho), "p": float(p), "n": n})
    return rows


def markdown(wide, rows: list[dict], used, command: str,
             heading: str = "# Rank correlation of the estimators: simulated presets against real data") -> str:
    lines = [heading, "", f"Made by `{command}`", "",
             "Spearman rho of the estimators' errors (median over all steps of all traces, cm) between a "
             "simulated preset and a real dataset, the same orientation source on both sides. "
             "+1: the simulator orders the estimators as the real data; -1: backwards.", "",
             "| simulated | real | orientation | rho elbow | rho wrist | n |", "|---|---|---|---|---|---|"]
    keyed = {(r["simulated"], r["real"], r["orientation"], r["metric"]): r for r in rows}
    seen = []
    for r in rows:
        k = (r["simulated"], r["real"], r["orientation"])
        if k in seen:
            continue
        seen.append(k)
        e = keyed.get((*k, "elbow_median_cm"))
        w = keyed.get((*k, "wrist_median_cm"))
        fmt = lambda x: f"{x['rho']:+.2f}" if x else "-"  # noqa: E731
        lines.append(f"| {k[0]} | {k[1]} | {k[2]} | {fmt(e)} | {fmt(w)} | {(e or w)['n']} |")
    lines += ["", "Errors used (cm):", "", "| dataset | orientation | metric | " + " | ".join(wide.columns) + " |",
              "|---|---|---|" + "---|" * len(wide.columns)]
    for (d, o, m), vals in wide.iterrows():
        lines.append(f"| {d} | {o} | {m} | " + " | ".join(f"{v:.2f}" if np.isfinite(v) else "-" for v in vals) + " |")
    lines += ["", "Cells (newest per estimator, dataset and orientation):", "",
              "| dataset | orientation | estimator | cell | dataset version | created |", "|---|---|---|---|---|---|"]
    for _, c in used.iterrows():
        lines.append(f"| {c['dataset']} | {c['orientation']} | {c['estimator']} | {c['cell_id']} | "
                     f"{c['dataset_version']} | {c['created_utc']} |")
    return "\n".join(lines) + "\n"


ABLATION_TRACES = ("u01-free_form-r00", "u02-free_form-r00", "u01-gestures-eating-r00", "u02-gestures-boxing-r00")
"""The few sim_real traces the knob ablation runs on (two free-form, two gestures)."""


def knob_ablation(estimators: Sequence[str] = ("averaging", "viterbi", "particle_filter"),
                  trace_ids: Sequence[str] = ABLATION_TRACES) -> dict[str, dict[str, float]]:
    """Median elbow error (cm, oracle orientation, pooled steps) of a few estimators on a few
    sim_real traces, with the whole preset and with each of its effects switched off in turn:
    which effect moves which estimator."""
    import dataclasses

    from armtrak_bench import registry
    from armtrak_bench.evaluation.runner import estimator_input, run_trace
    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.datasets.skeleton import SkeletonTruthSpec
    from armtrak_bench.simulation.torso_motion import TorsoSpec

    base = registry.build("dataset", "sim_real")
    base = dataclasses.replace(base, cache=False)
    variants = {"sim_real": base, "start_in_motion off": dataclasses.replace(base, start_in_motion=False),
                "torso off": dataclasses.replace(base, torso=TorsoSpec()),
                "mounting off": dataclasses.replace(base, mounting_error_deg=0.0),
                "skeleton truth off": dataclasses.replace(base, truth_skeleton=SkeletonTruthSpec())}
    ests = {n: registry.build("estimator", n) for n in estimators}
    oracle = OracleOrientation()
    out = {}
    for name, ds in variants.items():
        errs: dict[str, list] = {n: [] for n in ests}
        for tid in trace_ids:
            tr = ds.generate(tid)
            blind = estimator_input(tr, oracle, seed=0)
            for n, est in ests.items():  # as the runner runs a trace (its generators, seed 0)
                errs[n].append(run_trace(est, tr, oracle, seed=0, blind=blind).errors.elbow_cm)
        out[name] = {n: float(np.median(np.concatenate(v))) for n, v in errs.items()}
    return out
