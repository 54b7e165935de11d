"""The sensor-pipeline ablation (issue 4): every estimator under three orientation arms,

    (a) oracle       : true watch orientation in TCS (OracleOrientation);
    (b) est+oracle   : estimated earth-frame orientation (the chosen OEM), true torso yaw;
    (c) est+fdm      : estimated orientation and the facing-direction module (no truth at all),

plus a table of the orientation errors themselves (forearm-direction, full orientation and
facing error per trace) and, with ``--priors``, averaging with and without leave-one-user-out
posture priors. Cells run through the project's runner (``runner.compute_cell``), so the numbers
are those the benchmark itself reports. Tables are written as markdown under results/tables/.

    python -m armtrak_bench.commands.ablation --dataset sim_quick --orientation ekf \\
        --estimators averaging viterbi particle_filter --priors

``--sessions`` and ``--max-per-session`` run a documented subset of a large dataset (sim_paper):
the subset's trace ids enter the dataset version, so results of different subsets never mix.

``--fused-kinds rotation_vector game_rotation_vector`` adds the watch's own fusion
(``orientation=fused``): the simulated dataset is generated once per kind with that fused stream
(``dataset.fused.kind``; the raw streams do not change), the fused source enters the orientation
table beside the others and runs the estimator arms (the game kind has no oracle-facing arm: its
heading is arbitrary). ``--truth-table`` compares the truth-orientation constructions of a
skeleton dataset (``truth_orientation``: rotation rate against the gyroscope's, disagreement).
``--set KEY=VALUE`` overrides a dataset knob (e.g. ``--set subjects=[1]``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Sequence

import numpy as np

from armtrak_bench import registry
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.errors import ConfigError
from armtrak_bench.evaluation.metrics import check_metric_names
from armtrak_bench.orientation.sources import EstimatedOrientation, OracleOrientation, OrientationSource, orientation_metrics
from armtrak_bench.paths import RESULTS_DIR
from armtrak_bench.hashing import stable_hash

log = logging.getLogger(__name__)

ARMS = ("oracle", "est+oracle_facing", "est+fdm")
ARM_METRICS = check_metric_names(("elbow_median_cm", "wrist_median_cm", "rtf"), "ablation.ARM_METRICS")
"""The pooled metrics of each (estimator, arm) row (names of metrics.METRICS)."""


class SubsetDataset(Dataset):
    """A fixed subset of another dataset's traces; its version names the subset."""

    def __init__(self, base: Dataset, ids: Sequence[str]):
        self.base, self.ids = base, list(ids)

    @property
    def version(self) -> str:
        return f"{self.base.version}.subset-{stable_hash(self.ids, 10)}"

    def trace_ids(self) -> list[str]:
        return list(self.ids)

    def load(self, trace_id: str):
        return self.base.load(trace_id)


def _user_session(dataset: Dataset, tid: str) -> tuple[str, str]:
    """(user, session) from a simulated id 'uNN-<session>-...', else from the trace's meta."""
    import re

    m = re.match(r"(u\d+)-(free_form|below_shoulder|gestures)-", tid)
    if m:
        return m.group(1), m.group(2)
    meta = dataset.load(tid).meta
    return str(meta.get("user")), str(meta.get("session"))


def select_traces(dataset: Dataset, sessions: Sequence[str] | None, max_per_session: int | None,
                  max_repetition: int | None = None) -> Dataset:
    """The traces of the given sessions, at most max_per_session per (user, session), in id
    order (so every user stays in, as leave-one-user-out priors need), and only repetitions
    below max_repetition (ids ending in -rNN)."""
    import re

    if not sessions and not max_per_session and not max_repetition:
        return dataset
    keep, count = [], {}
    for tid in dataset.trace_ids():
        user, session = _user_session(dataset, tid)
        if sessions and session not in sessions:
            continue
        rep = re.search(r"-r(\d+)$", tid)
        if max_repetition and rep and int(rep.group(1)) >= max_repetition:
            continue
        if max_per_session and count.get((user, session), 0) >= max_per_session:
            continue
        count[(user, session)] = count.get((user, session), 0) + 1
        keep.append(tid)
    if not keep:
        raise ConfigError("ablation", "sessions", f"no trace of {list(sessions or [])} in the dataset",
                          "choose sessions the dataset has")
    return SubsetDataset(dataset, keep)


def arms(estimated: EstimatedOrientation, oracle_facing: bool = True) -> dict[str, OrientationSource]:
    """The three arms; ``oracle_facing=False`` drops (b) for sources without a known heading."""
    out = {"oracle": OracleOrientation(),
           "est+oracle_facing": dataclasses.replace(estimated, facing="oracle"),
           "est+fdm": dataclasses.replace(estimated, facing="fdm")}
    if not oracle_facing:
        out.pop("est+oracle_facing")
    return out


def fused_sources(fused: EstimatedOrientation, kind: str) -> dict[str, EstimatedOrientation]:
    """The fused source's rows for one rotation-vector kind (the game kind: FDM only)."""
    out = {}
    if kind == "rotation_vector":
        out[f"fused[{kind}]+oracle_facing"] = dataclasses.replace(fused, facing="oracle")
    out[f"fused[{kind}]+fdm"] = dataclasses.replace(fused, facing="fdm")
    return out


def truth_orientation_table(datasets: dict[str, Dataset]) -> tuple[list[dict], list[dict]]:
    """Per truth construction (name -> the same dataset built with it): the truth orientation's
    RMS rotation rate against the gyroscope's, and its disagreement with the first construction.

    Returns (summary rows, per-trace rows). Rates: deg/s RMS over each trace (the truth's
    |log(R_k^T R_k+1)| / dt; the gyro's |w|), medians over traces; disagreement: median over
    traces of the per-trace median angle to the first construction, deg; forearm residual: angle
    between the truth's watch x and the skeleton forearm (the truth's elbow -> wrist), deg.
    """
    from armtrak_bench.arm.frames import angle_between_rotations_deg, quat_to_matrix
    from armtrak_bench.orientation.sources import rotation_rate_rms_deg

    names = list(datasets)
    ref_ds = datasets[names[0]]
    per = []
    for tid in ref_ds.trace_ids():
        loaded = {n: ds.load(tid) for n, ds in datasets.items()}
        ref = quat_to_matrix(loaded[names[0]].truth.quat_watch)
        tr0 = loaded[names[0]]
        row = {"trace": tid, "gyro_rate_rms_deg_s": float(np.degrees(np.sqrt(np.mean(np.sum(
            np.asarray(tr0.gyro.data) ** 2, axis=1)))))}
        for n, tr in loaded.items():
            r = quat_to_matrix(tr.truth.quat_watch)
            fore = tr.truth.wrist - tr.truth.elbow
            fore /= np.linalg.norm(fore, axis=1, keepdims=True)
            row[f"{n}: rate_rms_deg_s"] = rotation_rate_rms_deg(tr.truth.t, tr.truth.quat_watch)
            row[f"{n}: vs {names[0]} deg"] = float(np.median(angle_between_rotations_deg(r, ref)))
            row[f"{n}: forearm_residual_deg"] = float(np.median(np.degrees(np.arccos(np.clip(
                np.einsum("ni,ni->n", r[:, :, 0], fore), -1, 1)))))
        per.append(row)
    summary = []
    for n in names:
        rate = np.array([r[f"{n}: rate_rms_deg_s"] for r in per])
        gyro = np.array([r["gyro_rate_rms_deg_s"] for r in per])
        summary.append({"truth_orientation": n, "traces": len(per),
                        "truth rate RMS deg/s (median)": float(np.median(rate)),
                        "gyro rate RMS deg/s (median)": float(np.median(gyro)),
                        "truth / gyro rate (median)": float(np.median(rate / gyro)),
                        f"disagreement with {names[0]}, deg (median)":
                            float(np.median([r[f"{n}: vs {names[0]} deg"] for r in per])),
                        "forearm residual to skeleton, deg (median)":
                            float(np.median([r[f"{n}: forearm_residual_deg"] for r in per]))})
    return summary, per


def orientation_table(dataset: Dataset, sources: dict[str, EstimatedOrientation]) -> list[dict]:
    """Per source: medians over traces of the per-trace orientation metrics, and the worst trace."""
    per: dict[str, list[dict]] = {name: [] for name in sources}
    for tid in dataset.trace_ids():
        trace = dataset.load(tid)
        for name, src in sources.items():
            t0 = time.perf_counter()
            m = orientation_metrics(trace, src.run(trace))
            m["runtime_s"] = time.perf_counter() - t0
            per[name].append(m)
    rows = []
    for name, ms in per.items():
        def col(k, agg=np.nanmedian):
            vals = np.array([m.get(k, np.nan) for m in ms], dtype=float)
            return float(agg(vals)) if np.isfinite(vals).any() else float("nan")
        rows.append({"orientation": name, "traces": len(ms),
                     "forearm_err_deg (median of trace medians)": col("forearm_err_deg_median"),
                     "forearm_err_deg p90 (median)": col("forearm_err_deg_p90"),
                     "orient_err_deg TCS (median)": col("orient_err_deg_median"),
                     "earth_orient_err_deg (median)": col("earth_orient_err_deg_median"),
                     "facing_err_deg (median)": col("facing_err_deg_median"),
                     "facing_err_deg (worst trace)": col("facing_err_deg_median", np.nanmax),
                     "no-fix s (median)": col("facing_no_fix_s"),
                     "runtime_s (sum)": col("runtime_s", np.nansum)})
    return rows


def run_cells(dataset_name: str, dataset: Dataset, estimator_names: Sequence[str],
              sources: dict[str, OrientationSource], seed: int, prior: str = "none",
              estimator_overrides: dict | None = None, store: bool = True) -> list[dict]:
    """One row per (estimator, arm): pooled medians per session and over all traces."""
    from armtrak_bench.evaluation.runner import Cell, run_cell

    rows = []
    for est_name in estimator_names:
        est = registry.build("estimator", est_name, (estimator_overrides or {}).get(est_name, {}))
        for arm, src in sources.items():
            cell = Cell(estimator_name=est_name, estimator=est, dataset_name=dataset_name,
                        dataset=dataset, orientation=src, seed=seed, prior=prior,
                        config={"ablation_arm": arm, "prior": prior})
            doc, _ = run_cell(cell, store_dir=RESULTS_DIR / "runs" if store else None, progress=False)
            for agg in doc["aggregates"]:
                m = agg["metrics"]
                rows.append({"estimator": est_name, "arm": arm, "prior": prior,
                             "session": agg["session"], "traces": agg["n_traces"],
                             **{name: m.get(name) for name in ARM_METRICS}})
            log.info("%s / %s done", est_name, arm)
    return rows


def markdown_table(rows: list[dict], columns: Sequence[str] | None = None, digits: int = 2) -> str:
    if not rows:
        return "(no rows)\n"
    cols = list(columns or rows[0].keys())

    def fmt(v):
        if isinstance(v, float):
            return "NaN" if not np.isfinite(v) else f"{v:.{digits}f}"
        return str(v)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def pivot_arms(rows: list[dict], session: str, value: str) -> list[dict]:
    """estimator x arm table of one value for one session."""
    out: dict[str, dict] = {}
    for r in rows:
        if r["session"] != session:
            continue
        out.setdefault(r["estimator"], {"estimator": r["estimator"]})[r["arm"]] = r[value]
    return [{"estimator": k, **{a: v.get(a, float("nan")) for a in ARMS}} for k, v in out.items()]


def pf_speed(trace, particles: int = 1000, repeats: int = 3) -> dict[str, float]:
    """HMM-rate steps per second of particle_filter's filtering loop (precomputation of the
    clouds and observations excluded and timed apart), with a same-run reference: the same loop
    with filterpy's own systematic_resample (seeded from the rng, a Python loop) in place of the
    vectorised one. Best of ``repeats``."""
    from armtrak_bench.estimators import particle_filter as pfm
    from armtrak_bench.evaluation.runner import estimator_input

    x = estimator_input(trace, OracleOrientation())  # what the runner gives an estimator
    est = pfm.ParticleFilter(particles=particles, ess_threshold=1.0)  # resample every step: worst case

    def loop(resampler):
        best_loop, best_pre, best_cpu = np.inf, np.inf, np.inf
        for r in range(repeats):
            rng = np.random.default_rng(r)
            t0 = time.perf_counter()
            state = est.start(x, rng, resampler=resampler)
            t1, c1 = time.perf_counter(), time.process_time()
            for k in range(len(est.output_times(x))):
                state.step(k)
            t2, c2 = time.perf_counter(), time.process_time()
            best_pre, best_loop = min(best_pre, t1 - t0), min(best_loop, t2 - t1)
            best_cpu = min(best_cpu, c2 - c1)
        return best_pre, best_loop, best_cpu

    def filterpy_systematic(scheme, weights, rng):
        from filterpy.monte_carlo import systematic_resample

        saved = np.random.get_state()
        np.random.seed(int(rng.integers(2**32)))
        try:
            return systematic_resample(weights)
        finally:
            np.random.set_state(saved)

    import os

    steps = len(est.output_times(x))
    loop(pfm.resample)  # warm-up: numba's cached kernels load on first call
    pre, ours, cpu = loop(pfm.resample)
    _, ref, _ = loop(filterpy_systematic)
    return {"steps": steps, "particles": particles, "precompute_s": pre,
            "steps_per_s (wall)": steps / ours, "steps_per_s (process CPU)": steps / cpu,
            "load_avg_1min": os.getloadavg()[0],
            "steps_per_s_filterpy_loop (wall)": steps / ref,
            "speedup_vs_filterpy_resampling": ref / ours,
            "steps_per_s_including_precompute": steps / (ours + pre)}
