"""Where the smoother's tail comes from on real data (docs/tuning.md, "The tail").

    python -m armtrak_bench.commands.tail_diagnosis --dataset mocap --orientation oracle \
        --smoother sigma_accel=0.7 --smoother sigma_accel=8 --out results/runs/tail/mocap_oracle.csv

Runs the centroid and one or more smoother settings on every trace (the runner's orientation view
and seeds, so the errors are the stored cells' errors), and writes one row per (trace, step,
estimator) with what could explain a large error at that step:

- ``moving``: the clip's shoulder travels faster than 0.3 m/s (reporting/torso_experiment.py);
- ``segment_start``: the smoother's lattice died before this step and a new segment started
  (every path of the previous segment was infeasible: the clouds are too far apart for v_max);
- ``empty``: the step's cloud was empty (or cleared by unlink_inconsistent_clouds) and stands in
  as the whole grid;
- ``truth_in_cloud``: the true elbow's nearest grid point is in the step's cloud (support);
- ``cloud_frac``: the cloud's share of the grid;
- ``elbow_speed``: the true elbow's speed, m/s (central difference at the HMM rate);
- ``post_spread_cm``: the posterior's rms distance from its mean (smoother only);
- ``mean_norm``: |posterior mean| / upper arm (1: on the sphere; small: a split posterior);
- ``err_unprojected_cm`` / ``err_map_cm``: the elbow error of the unprojected mean and of the
  marginal MAP point (the same marginals), beside ``err_cm`` (the estimator's own output).

``summary`` then attributes the steps above a pooled error quantile to these causes.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from armtrak_bench.evaluation.tuning import is_moving  # the moving-clip test (docs/real_data.md)

FIELDS = ["trace", "user", "moving", "estimator", "step", "t", "err_cm", "wrist_err_cm", "err_unprojected_cm",
          "err_map_cm", "segment_start", "empty", "truth_in_cloud", "cloud_frac", "elbow_speed", "post_spread_cm",
          "mean_norm"]


def _parse_knobs(text: str) -> dict:
    import yaml

    out = {}
    for part in filter(None, text.split(",")):
        k, _, v = part.partition("=")
        out[k.strip()] = yaml.safe_load(v)
    return out


def diagnose_trace(trace, source, name: str, estimator, blind=None) -> list[dict]:
    """The per-step rows of one estimator on one trace (see the module doc), run as the runner
    runs it (runner.run_trace, seed 0; ``blind``: its estimator_input, if already built)."""
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.evaluation.metrics import truth_at
    from armtrak_bench.hmm.family import OnlineSmoother

    from armtrak_bench.evaluation.runner import estimator_input, run_trace

    blind = blind if blind is not None else estimator_input(trace, source, seed=0)
    run = run_trace(estimator, trace, source, seed=0, blind=blind)
    est, e = run.estimates, run.errors
    t = np.asarray(est.t, float)
    elbow_true, _ = truth_at(trace.truth, e.t)
    n = len(e.t)
    speed = np.full(n, np.nan)
    if n > 2:
        speed[1:-1] = np.linalg.norm(elbow_true[2:] - elbow_true[:-2], axis=1) / np.maximum(e.t[2:] - e.t[:-2], 1e-9)
    moving = int(is_moving(trace.meta.get("shoulder_path_m", 0.0), trace.duration))
    rows = [{"trace": trace.trace_id, "user": trace.meta.get("user"), "moving": moving, "estimator": name,
             "step": k, "t": round(float(e.t[k]), 3), "err_cm": round(float(e.elbow_cm[k]), 3),
             "wrist_err_cm": round(float(e.wrist_cm[k]), 3), "elbow_speed": round(float(speed[k]), 4)}
            for k in range(n)]
    # Clouds, restarts and the posterior, rebuilt from the same problem the estimator decoded.
    if e.t.shape != t.shape or not np.allclose(e.t, t):
        raise ValueError(f"{trace.trace_id}: truth does not cover every output step; diagnosis needs it")
    if hasattr(estimator, "build_problem"):
        problem, obs, grid = estimator.build_problem(blind, 16)
        allowed, empty = problem.allowed, set(problem.empty_steps)
    else:  # the centroid: its (support) clouds
        grid = estimator.grid_for(blind)
        allowed, _ = estimator.soft_clouds(grid, estimator.observations(blind))
        empty = {k for k in range(allowed.shape[0]) if not allowed[k].any()}
    points = grid.points(trace.arm.upper_arm)
    nearest = np.argmax((elbow_true / np.linalg.norm(elbow_true, axis=1, keepdims=True)) @ grid.directions.T, axis=1)
    for k, row in enumerate(rows):
        row["truth_in_cloud"] = int(allowed[k, nearest[k]])
        row["cloud_frac"] = round(float(allowed[k].mean()), 4)
        row["empty"] = int(k in empty)
    if isinstance(estimator, Smoother) and estimator.lag_steps is None and estimator.torso_accel_sigma == 0:
        sm = OnlineSmoother(problem, lag=problem.n_steps)
        for k in range(problem.n_steps):
            sm.step(k)
        margs = dict(sm.flush())
        radius = trace.arm.upper_arm
        for k, row in enumerate(rows):
            pts = points[sm.lat.idx[k]]
            m = margs[k]
            mean = m @ pts
            row["segment_start"] = int(k in sm.starts and k > 1)
            row["post_spread_cm"] = round(100 * float(np.sqrt(m @ np.sum((pts - mean) ** 2, axis=1))), 3)
            row["mean_norm"] = round(float(np.linalg.norm(mean) / radius), 4)
            row["err_unprojected_cm"] = round(100 * float(np.linalg.norm(mean - elbow_true[k])), 3)
            row["err_map_cm"] = round(100 * float(np.linalg.norm(pts[int(np.argmax(m))] - elbow_true[k])), 3)
    return rows


def run(dataset: str, orientation: str, smoothers: list[dict], out: Path, grid_spacing_cm: float = 4.0,
        averaging: dict | None = None, limit: int | None = None) -> None:
    from armtrak_bench import registry
    from armtrak_bench.evaluation.runner import estimator_input

    ds = registry.build("dataset", dataset, {})
    source = registry.build("orientation", orientation, {})
    estimators = [("averaging" + ("" if not averaging else "_" + _tag(averaging)),
                   registry.build("estimator", "averaging", {"grid_spacing_cm": grid_spacing_cm, **(averaging or {})}))]
    for knobs in smoothers:
        estimators.append(("smoother_" + _tag(knobs),
                           registry.build("estimator", "smoother", {"grid_spacing_cm": grid_spacing_cm, **knobs})))
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS, restval="")
        w.writeheader()
        for tid in ds.trace_ids()[:limit]:
            trace = ds.load(tid)
            blind = estimator_input(trace, source, seed=0)
            for name, est in estimators:
                t0 = time.perf_counter()
                rows = diagnose_trace(trace, source, name, est, blind)
                w.writerows(rows)
                fh.flush()
                print(f"{tid} {name}: median {np.median([r['err_cm'] for r in rows]):.1f} cm "
                      f"({time.perf_counter() - t0:.1f} s)", flush=True)


def _tag(knobs: dict) -> str:
    return "_".join(f"{k}={v}" for k, v in knobs.items()) or "defaults"


def load(paths) -> list[dict]:
    rows = []
    for p in paths:
        with Path(p).open() as fh:
            rows += list(csv.DictReader(fh))
    return rows


def summary(paths, quantile: float = 0.9, group: str = "all") -> str:
    """Per estimator: pooled median / p90, moving vs still, and of the steps above the pooled
    ``quantile`` of the estimator's errors, the share at or after a restart, with the truth out of
    the cloud, in fast motion, and the share of the tail the unprojected mean would remove."""
    rows = load(paths)
    if group != "all":
        rows = [r for r in rows if int(r["moving"]) == (group == "moving")]
    names = list(dict.fromkeys(r["estimator"] for r in rows))
    lines = [f"group={group}; tail = steps above each estimator's pooled {quantile:.0%} quantile", "",
             "| estimator | median / p90 all | moving | still | tail steps: moving clips | truth out of cloud (tail / all) | "
             "within 5 steps after a restart (tail / all) | elbow speed > 1 m/s (tail / all) | "
             "p90 unprojected / MAP | posterior spread, tail / rest (cm) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        sel = [r for r in rows if r["estimator"] == name]
        err = np.array([float(r["err_cm"]) for r in sel])
        mov = np.array([int(r["moving"]) for r in sel], bool)
        thr = np.quantile(err, quantile)
        tail = err > thr
        out_cloud = np.array([r["truth_in_cloud"] == "0" for r in sel])
        fast = np.array([float(r["elbow_speed"]) > 1.0 if r["elbow_speed"] not in ("", "nan") else False for r in sel])
        after = _after_restart(sel, 5)
        spread = np.array([float(r["post_spread_cm"]) if r["post_spread_cm"] else np.nan for r in sel])
        unproj = np.array([float(r["err_unprojected_cm"]) if r["err_unprojected_cm"] else np.nan for r in sel])
        mapp = np.array([float(r["err_map_cm"]) if r["err_map_cm"] else np.nan for r in sel])

        def pm(x):
            return f"{np.median(x):.1f} / {np.quantile(x, 0.9):.1f}" if x.size else "-"

        lines.append(
            f"| {name} | {pm(err)} | {pm(err[mov])} | {pm(err[~mov])} | {tail[mov].sum() / max(tail.sum(), 1):.0%} | "
            f"{out_cloud[tail].mean():.0%} / {out_cloud.mean():.0%} | {after[tail].mean():.0%} / {after.mean():.0%} | "
            f"{fast[tail].mean():.0%} / {fast.mean():.0%} | "
            + (f"{np.nanquantile(unproj, 0.9):.1f} / {np.nanquantile(mapp, 0.9):.1f} | "
               f"{np.nanmedian(spread[tail]):.1f} / {np.nanmedian(spread[~tail]):.1f} |"
               if np.isfinite(spread).any() else "- | - |"))
    return "\n".join(lines)


def _after_restart(sel: list[dict], window: int) -> np.ndarray:
    """True at the steps within ``window`` steps at or after a lattice restart of the same trace."""
    out = np.zeros(len(sel), bool)
    last = {}
    for i, r in enumerate(sel):
        if r["segment_start"] == "1":
            last[r["trace"]] = int(r["step"])
        k = last.get(r["trace"])
        out[i] = k is not None and 0 <= int(r["step"]) - k < window
    return out


def per_trace(paths, estimators: list[str], quantile: float = 0.9) -> str:
    """Per trace: steps, moving, and each estimator's median / p90 and count of steps above the
    first estimator's pooled ``quantile`` threshold (which clips make the tail)."""
    rows = load(paths)
    by = {}
    for r in rows:
        by.setdefault((r["estimator"], r["trace"]), []).append(r)
    traces = list(dict.fromkeys(r["trace"] for r in rows))
    thr = {e: np.quantile([float(r["err_cm"]) for r in rows if r["estimator"] == e], quantile) for e in estimators}
    head = "| trace | user | moving | steps | " + " | ".join(
        f"{e} median / p90 (tail steps, restarts)" for e in estimators) + " |"
    lines = [head, "|" + "---|" * (4 + len(estimators))]
    for tid in traces:
        first = by.get((estimators[0], tid))
        if not first:
            continue
        cells = []
        for e in estimators:
            sel = by.get((e, tid), [])
            err = np.array([float(r["err_cm"]) for r in sel])
            restarts = sum(r["segment_start"] == "1" for r in sel)
            cells.append(f"{np.median(err):.1f} / {np.quantile(err, 0.9):.1f} ({int((err > thr[e]).sum())}, {restarts})")
        lines.append(f"| {tid} | {first[0]['user']} | {first[0]['moving']} | {len(first)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def log_marginal_likelihood(problem) -> tuple[float, int]:
    """log p(accel | sigma) up to a constant that does not depend on sigma_accel, and the number
    of acceleration terms: the forward pass's log-sum over paths of exp(score) (a uniform prior
    over the allowed paths of each segment), minus 3 n log(sigma) for the n Gaussian terms. A
    lattice restart closes a segment, whose log-sum is added before the new one starts."""
    from scipy.special import logsumexp

    from armtrak_bench.hmm.family import OnlineSmoother

    sm = OnlineSmoother(problem, lag=problem.n_steps)
    ll, n_terms, start = 0.0, 0, 1
    for k in range(problem.n_steps):
        sm.step(k)
        if k >= 2 and k in sm.starts:  # layer k starts a new segment: close the one ending at k - 1
            ll += float(logsumexp(sm.alpha[k - 1]))
            n_terms += (k - 1) - start
            start = k
    ll += float(logsumexp(sm.alpha[problem.n_steps - 1]))
    n_terms += (problem.n_steps - 1) - start
    return ll - 3 * n_terms * float(np.log(problem.sigma_accel)), n_terms


ML_SIGMAS = (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6, 8.0, 16.0)


def ml_sigma(dataset: str, orientation: str, sigmas=ML_SIGMAS, scales=(1.0, 1.4, 2.0, 2.8, 4.0)) -> str:
    """Per trace: the smoother's errors at each sigma_accel and the sigma of maximum marginal
    likelihood; pooled errors at each fixed sigma and at the per-trace ML sigma times each scale
    (the nearest sigma of the list), all, moving and still clips."""
    from armtrak_bench import registry
    from armtrak_bench.evaluation.runner import estimator_input, run_trace

    ds = registry.build("dataset", dataset, {})
    source = registry.build("orientation", orientation, {})
    per = {}
    for tid in ds.trace_ids():
        trace = ds.load(tid)
        blind = estimator_input(trace, source, seed=0)
        moving = is_moving(trace.meta.get("shoulder_path_m", 0.0), trace.duration)
        errs, lls = {}, {}
        for sig in sigmas:
            est = registry.build("estimator", "smoother", {"sigma_accel": sig})
            lls[sig] = log_marginal_likelihood(est.build_problem(blind, 16)[0])[0]
            errs[sig] = run_trace(est, trace, source, seed=0, blind=blind).errors.elbow_cm
        per[tid] = (moving, max(lls, key=lls.get), errs)
        print(f"{tid}: ML sigma {per[tid][1]}", flush=True)

    def pooled(pick, group):
        e = np.concatenate([errs[pick(ml)] for mv, ml, errs in per.values() if group is None or mv == group])
        return f"{np.median(e):.2f} / {np.quantile(e, 0.9):.2f}"

    def nearest(x):
        return min(sigmas, key=lambda s: abs(np.log(s) - np.log(x)))

    lines = ["| sigma_accel | all | moving | still |", "|---|---|---|---|"]
    for sig in sigmas:
        lines.append(f"| {sig} | " + " | ".join(pooled(lambda ml, s=sig: s, g) for g in (None, True, False)) + " |")
    for c in scales:
        lines.append(f"| per-trace ML x {c} | "
                     + " | ".join(pooled(lambda ml, c=c: nearest(ml * c), g) for g in (None, True, False)) + " |")
    return "\n".join(lines)
