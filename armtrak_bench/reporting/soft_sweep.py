"""Soft point clouds against hard and widened ones on a dataset (docs/point_clouds.md, "Soft clouds").

Runs each estimator at each cloud setting through the project's runner (``runner.run_trace``,
the orientation view computed once per trace) and reports the median and p90 elbow and wrist
errors (cm, pooled over the steps of the traces) separately for training and held-out users.
The width is chosen on the training users only: the setting with the lowest training median
elbow error, per estimator.

    python -m armtrak_bench.commands.soft_sweep --dataset utd_mhad --orientation oracle \\
        --estimators averaging viterbi smoother --train 1 2 \\
        --settings hard t15 t25 w3 w6 w10 w15 --max-per-user 10 --out results/tables/soft_utd_oracle.md

A setting is ``hard`` (today's defaults), ``tX`` (cloud_tolerance_deg = X), ``wX``
(cloud_softness_deg = X) or ``tX_wY`` (both). ``--set KEY=VALUE`` overrides a knob of every
estimator (e.g. ``--set grid_spacing_cm=4``). The summary of docs/point_clouds.md (hard, best
tolerance and best soft setting per estimator, chosen on the training users):

    python -m armtrak_bench.commands.soft_sweep --dataset results/tables/soft_clouds_utd_mhad_oracle.json \
        results/tables/soft_clouds_utd_mhad_complementary.json ...
"""

from __future__ import annotations

import json
import re
import time
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np

from armtrak_bench.errors import ConfigError

SETTING = re.compile(r"^(?:hard|t(?P<t>[\d.]+)(?:_w(?P<w1>[\d.]+))?|w(?P<w>[\d.]+))$")


def setting_knobs(name: str) -> dict:
    """'hard' -> {}, 't25' -> tolerance 25, 'w6' -> softness 6, 't10_w5' -> both."""
    m = SETTING.match(name)
    if not m:
        raise ConfigError("soft_sweep", "settings", f"{name!r} is not hard, tX, wX or tX_wY",
                          "e.g. --settings hard t25 w6 t10_w5")
    out = {}
    if m["t"]:
        out["cloud_tolerance_deg"] = float(m["t"])
    if m["w"] or m["w1"]:
        out["cloud_softness_deg"] = float(m["w"] or m["w1"])
    return out


def estimator_with(name: str, knobs: dict):
    """The registered estimator with the knobs it has set."""
    from armtrak_bench import registry

    return registry.build("estimator", name, knobs, known_only=True)


def pick_traces(dataset, max_per_user: int | None) -> list[str]:
    """Trace ids, at most ``max_per_user`` per user, evenly spread over each user's list."""
    by_user = defaultdict(list)
    for tid in dataset.trace_ids():
        by_user[str(dataset.load(tid).meta.get("user"))].append(tid)
    out = []
    for user in sorted(by_user):
        ids = by_user[user]
        if max_per_user and len(ids) > max_per_user:
            ids = [ids[i] for i in np.unique(np.linspace(0, len(ids) - 1, max_per_user).round().astype(int))]
        out.extend(ids)
    return out


def summary(errors: list[np.ndarray]) -> dict:
    e = np.concatenate(errors) if errors else np.zeros(0)
    return {"median": float(np.median(e)) if e.size else float("nan"),
            "p90": float(np.quantile(e, 0.9)) if e.size else float("nan")}


def run(dataset_name: str, orientation: str, estimators: Sequence[str], settings: Sequence[str],
        train: Sequence[str], max_per_user: int | None, overrides: dict, seed: int = 0) -> list[dict]:
    from armtrak_bench.evaluation.runner import Cell, ViewCache, blind_trace, run_trace

    from armtrak_bench import registry

    dataset = registry.build("dataset", dataset_name)
    orient = registry.build("orientation", orientation)
    ids = pick_traces(dataset, max_per_user)
    traces = [dataset.load(i) for i in ids]
    views = ViewCache(max_mb=2048)
    rows = []
    train = {str(u) for u in train}
    for name in estimators:
        for setting in settings:
            est = estimator_with(name, {**overrides, **setting_knobs(setting)})
            cell = Cell(estimator_name=name, estimator=est, dataset_name=dataset_name,
                        dataset=dataset, orientation=orient, seed=seed)
            errs = {("train", j): [] for j in ("elbow", "wrist")}
            errs.update({("test", j): [] for j in ("elbow", "wrist")})
            per_trace = []
            t0 = time.perf_counter()
            for tr in traces:
                r = run_trace(est, tr, orient, seed, blind=blind_trace(cell, tr, views))
                part = "train" if str(tr.meta.get("user")) in train else "test"
                errs[(part, "elbow")].append(r.errors.elbow_cm)
                errs[(part, "wrist")].append(r.errors.wrist_cm)
                per_trace.append({"trace_id": tr.trace_id, "part": part,
                                  "elbow_cm": np.round(r.errors.elbow_cm, 3).tolist(),
                                  "wrist_cm": np.round(r.errors.wrist_cm, 3).tolist()})
            row = {"estimator": name, "setting": setting, "seconds": time.perf_counter() - t0}
            for (part, joint), e in errs.items():
                s = summary(e)
                row[f"{part}_{joint}_median"] = s["median"]
                row[f"{part}_{joint}_p90"] = s["p90"]
            print(json.dumps(row), flush=True)
            rows.append({**row, "traces": per_trace})
    return rows


def markdown(rows: list[dict]) -> str:
    """One line per (estimator, setting); '*' marks the setting chosen on the training users."""
    best = {}
    for r in rows:
        if r["estimator"] not in best or r["train_elbow_median"] < best[r["estimator"]]["train_elbow_median"]:
            best[r["estimator"]] = r
    head = ("| estimator | setting | train elbow med / p90 | train wrist med / p90 | "
            "held-out elbow med / p90 | held-out wrist med / p90 |\n|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        mark = " *" if best[r["estimator"]] is r else ""
        lines.append(f"| {r['estimator']} | {r['setting']}{mark} | "
                     + " | ".join(f"{r[f'{p}_{j}_median']:.1f} / {r[f'{p}_{j}_p90']:.1f}"
                                  for p in ("train", "test") for j in ("elbow", "wrist")) + " |")
    return "\n".join(lines) + "\n"


def family(setting: str) -> str:
    """'hard', 'tolerance' (tX) or 'soft' (wX, tX_wY)."""
    knobs = setting_knobs(setting)
    return "soft" if "cloud_softness_deg" in knobs else ("tolerance" if knobs else "hard")


def summary_table(tables: dict[str, list[dict]]) -> str:
    """Per (table, estimator): the hard cloud, and the tolerance and soft settings chosen on the
    training users (lowest training median elbow error), with their held-out numbers."""
    lines = ["| data | estimator | hard | best tolerance (train) | best soft (train) |",
             "|---|---|---|---|---|"]

    def cell(r):
        return (f"{r['test_elbow_median']:.1f} / {r['test_elbow_p90']:.1f}, "
                f"{r['test_wrist_median']:.1f} / {r['test_wrist_p90']:.1f}")

    for label, rows in tables.items():
        for name in dict.fromkeys(r["estimator"] for r in rows):
            mine = [r for r in rows if r["estimator"] == name]
            pick = {}
            for fam in ("hard", "tolerance", "soft"):
                cand = [r for r in mine if family(r["setting"]) == fam]
                pick[fam] = min(cand, key=lambda r: r["train_elbow_median"]) if cand else None
            out = [f"{cell(pick['hard'])}" if pick["hard"] else "-"]
            for fam in ("tolerance", "soft"):
                r = pick[fam]
                out.append(f"{r['setting']}: {cell(r)}" if r else "-")
            lines.append(f"| {label} | {name} | " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def paired_bootstrap(rows: list[dict], estimator: str, a: str, b: str, joint: str = "elbow",
                     n_boot: int = 2000, seed: int = 0) -> dict:
    """Held-out pooled median error of setting b minus that of a, with a 95% interval from
    resampling the held-out traces (the same draw for both settings: a paired comparison)."""
    pick = {r["setting"]: r for r in rows if r["estimator"] == estimator}
    ta = [t for t in pick[a]["traces"] if t["part"] == "test"]
    tb = [t for t in pick[b]["traces"] if t["part"] == "test"]
    if [t["trace_id"] for t in ta] != [t["trace_id"] for t in tb]:
        raise ValueError("the two settings were run on different traces")
    ea = [np.asarray(t[f"{joint}_cm"]) for t in ta]
    eb = [np.asarray(t[f"{joint}_cm"]) for t in tb]
    rng = np.random.default_rng(seed)
    diffs = np.empty(n_boot)
    for i in range(n_boot):
        k = rng.integers(0, len(ea), len(ea))
        diffs[i] = (np.median(np.concatenate([eb[j] for j in k]))
                    - np.median(np.concatenate([ea[j] for j in k])))
    point = float(np.median(np.concatenate(eb)) - np.median(np.concatenate(ea)))
    better = float(np.mean([np.median(y) < np.median(x) for x, y in zip(ea, eb)]))
    return {"estimator": estimator, "a": a, "b": b, "joint": joint, "diff_cm": point,
            "ci95_cm": [float(np.quantile(diffs, 0.025)), float(np.quantile(diffs, 0.975))],
            "traces": len(ea), "share_b_better": better}
