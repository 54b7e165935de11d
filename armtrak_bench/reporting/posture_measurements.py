"""The arm-posture distribution of real people, for the ``sim_real`` preset's ``posture`` knob
(docs/simulator.md, "sim_real: the posture distribution measured from people").

From a trace's ground truth (elbow direction and watch orientation in TCS) the five joint angles
follow from the arm model's inverse (``point_cloud.inverse_postures``: four candidates, two
shoulder branches times two forearm Euler branches); the one inside the range of motion is kept
(the least out of it where none is inside, each angle's violation the circular distance to its
NEARER bound, then clipped to that bound), ties broken by continuity with the previous frame. The angles are summarised in the simulator's free coordinate x of
``motion.to_free`` (theta = lo + (hi - lo)(1 + tanh x) / 2, the full range of motion) by their
mean and covariance: what ``motion.PostureSpec`` holds.

The summary is FITTED on half of the motion-capture performers (``MOCAP_FIT_PERFORMERS``); the
other performers and UTD-MHAD are held out from this fit (only from it: sim_real's torso is
measured on all the clips, its truth_skeleton and mounting error on all UTD-MHAD trials), and the
command prints their summaries beside it.

    python -m armtrak_bench.commands.torso_motion --posture
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from armtrak_bench.arm.frames import quat_to_matrix
from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, ArmLengths, forward_kinematics
from armtrak_bench.arm.point_cloud import inverse_postures
from armtrak_bench.simulation.motion import (FULL_BOUNDS_DEG, TODAY_STEP_X, PostureSpec, free_form,
                                             posture_knot_walk,
                                             rms_knot_step_wrist_m, rms_knot_step_x, to_free, today_knot_walk,
                                             wrist_matched_step_x)

MOCAP_FIT_PERFORMERS = ("CMU 2", "CMU 5", "CMU 7", "CMU 13", "CMU 135")
"""The motion-capture performers the posture summary is fitted on: 9 clips, 107 s (about half of
the clips' 200 s). Held out: the Bandai actor (11 clips), CMU 6 (5 basketball clips), CMU 9 and
CMU 131 (18 clips, 91 s). Chosen by clip time, not by looking at any estimator's error."""

SUMMARY_RATE_HZ = 20.0
"""Truth frames are taken at this rate for the summary (neighbouring 200 Hz frames are nearly the
same posture; 20 Hz keeps every movement)."""

_ANY_ARM = ArmLengths(0.30, 0.25)  # where the elbow points does not depend on the lengths

STRAIGHT_ELBOW_DEG = 5.0
"""Below this elbow flexion theta3 and theta5 are ill-posed (only their sum is seen): counted."""


def circular_distances_outside(angle_deg: np.ndarray, lo: np.ndarray, hi: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray]:
    """How far angles (degrees, any wrapping) lie below ``lo`` and above ``hi`` around the circle:
    (lo - angle) mod 360 and (angle - hi) mod 360, both 0 for an angle inside [lo, hi] (ranges
    narrower than 360 deg). An angle outside the range is nearer to the bound of the smaller one:
    theta2 = -45 (the inverse wraps it to 315) is 5 deg below -40, not 195 above 120."""
    a = np.asarray(angle_deg, float)
    inside = ((a - lo) % 360.0) <= (hi - lo) + 1e-9
    below = np.where(inside, 0.0, (lo - a) % 360.0)
    above = np.where(inside, 0.0, (a - hi) % 360.0)
    return below, above


def joint_angles_from_truth(elbow: np.ndarray, r_watch: np.ndarray) -> dict[str, np.ndarray]:
    """Joint angles (N, 5), degrees, of truth frames: elbow (N, 3) and R_watch (N, 3, 3) in TCS.

    Returns ``theta`` (inside the range of motion), ``out_of_range_deg`` (N,: how far the best
    candidate lay outside the range, around the circle to the nearer bound, before it was clipped
    to that bound, summed over joints).
    """
    u = elbow / np.linalg.norm(elbow, axis=1, keepdims=True)
    cands = inverse_postures(u, r_watch)  # (N, 4, 5)
    lo, hi = RANGE_OF_MOTION_DEG[:, 0], RANGE_OF_MOTION_DEG[:, 1]
    below, above = circular_distances_outside(cands, lo, hi)
    viol = np.minimum(below, above).sum(axis=-1)  # (N, 4)
    # an angle outside the range goes to the bound it is nearer to around the circle
    cands = np.where((below > 0.0) & (below <= above), lo, np.where(above > 0.0, hi, cands))
    best = viol.min(axis=1)
    theta = np.empty((len(u), 5))
    prev = None
    for i in range(len(u)):
        ok = np.flatnonzero(viol[i] <= best[i] + 1e-6)
        if prev is None or len(ok) == 1:
            k = ok[0]
        else:  # several candidates as good: the one nearest the previous frame's posture
            k = ok[np.argmin(np.abs(cands[i, ok] - prev).sum(axis=1))]
        prev = cands[i, k]
        theta[i] = np.clip(prev, lo, hi)  # only the 1e-9 tolerance of the inside test is left to clip
    return {"theta": theta, "out_of_range_deg": best}


def trace_postures(trace, rate_hz: float = SUMMARY_RATE_HZ) -> dict[str, np.ndarray]:
    """A trace's truth at ``rate_hz``: joint angles (``joint_angles_from_truth``) and how well the
    model reproduces the truth's forearm direction from them (``forearm_err_deg``)."""
    tr = trace.truth
    fs = (len(tr.t) - 1) / (tr.t[-1] - tr.t[0])
    idx = np.arange(0, len(tr.t), max(int(round(fs / rate_hz)), 1))
    elbow, wrist = tr.elbow[idx], tr.wrist[idx]
    r_watch = quat_to_matrix(tr.quat_watch[idx])
    out = joint_angles_from_truth(elbow, r_watch)
    post = forward_kinematics(out["theta"], trace.arm)
    fa_model = post.wrist - post.elbow
    fa_truth = wrist - elbow
    cosang = np.einsum("ni,ni->n", fa_model, fa_truth) / (np.linalg.norm(fa_model, axis=1)
                                                         * np.linalg.norm(fa_truth, axis=1))
    out["forearm_err_deg"] = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    return out


def summarize(theta: np.ndarray, out_of_range: np.ndarray | None = None,
              forearm_err: np.ndarray | None = None) -> dict:
    """Mean and covariance of the free coordinate x of joint angles (N, 5), and descriptive extras."""
    x = to_free(theta, FULL_BOUNDS_DEG)
    s = {"n_frames": int(len(theta)), "mean_x": x.mean(axis=0), "cov_x": np.cov(x, rowvar=False),
         "theta_median_deg": np.median(theta, axis=0),
         "theta_iqr_deg": np.subtract(*np.percentile(theta, [75, 25], axis=0)),
         "straight_elbow_fraction": float(np.mean(theta[:, 3] < STRAIGHT_ELBOW_DEG)),
         "elbow_above_shoulder_fraction": float(np.mean(
             forward_kinematics(theta, _ANY_ARM).elbow[:, 2] > 0.0))}
    if out_of_range is not None:
        s["out_of_range_fraction"] = float(np.mean(out_of_range > 1.0))
    if forearm_err is not None:
        s["forearm_err_median_deg"] = float(np.median(forearm_err))
    return s


def _pooled(traces) -> dict:
    parts = [trace_postures(t) for t in traces]
    return summarize(np.concatenate([p["theta"] for p in parts]), np.concatenate([p["out_of_range_deg"] for p in parts]),
                     np.concatenate([p["forearm_err_deg"] for p in parts]))


def measure_posture(include_utd_mhad: bool = True) -> dict[str, dict]:
    """Summaries of the fitted mocap performers (``fit``: the preset's numbers), of the held-out
    performers, of UTD-MHAD (held out) and, for comparison, of the simulated free-form session,
    today's and with the fitted ``PostureSpec`` (its spline samples, not its knots)."""
    from armtrak_bench.datasets.mocap import MocapDataset

    ds = MocapDataset()
    traces = [ds.load(i) for i in ds.trace_ids()]
    fit = [t for t in traces if t.meta.get("user") in MOCAP_FIT_PERFORMERS]
    held = [t for t in traces if t.meta.get("user") not in MOCAP_FIT_PERFORMERS]
    out = {"fit": _pooled(fit), "mocap_held_out": _pooled(held)}
    out["fit"]["performers"] = sorted({t.meta["user"] for t in fit})
    out["mocap_held_out"]["performers"] = sorted({t.meta["user"] for t in held})
    if include_utd_mhad:
        from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

        u = UtdMhadDataset()
        out["utd_mhad"] = _pooled(u.load(i) for i in u.trace_ids())
    out["sim_free_form_today"] = simulated_free_form_summary()
    # the yaml's rounded numbers, so that the step is the one of the law the preset will hold
    fitted = PostureSpec(mean_x=tuple(np.round(out["fit"]["mean_x"], 3)),
                         cov_x=tuple(map(tuple, np.round(out["fit"]["cov_x"], 3))))
    fitted = replace(fitted, step_x=wrist_matched_step_x(fitted, _ANY_ARM))
    out["fit"]["step_x"] = fitted.step_x
    out["knot_steps"] = knot_steps(fitted)
    out["sim_free_form_posture"] = simulated_free_form_summary(posture=fitted)
    return out


def knot_steps(spec: PostureSpec, n_knots: int = 20000, seed: int = 0) -> dict[str, tuple[float, float]]:
    """RMS knot-to-knot steps (in x, of the wrist in m on the 0.30 / 0.25 m arm) of today's walk,
    of the posture walk at today's x step and at ``spec``'s step: what the choice of step_x rests on."""
    walks = {"today": today_knot_walk(n_knots, np.random.default_rng(seed)),
             f"posture, step_x {TODAY_STEP_X} (today's x step)":
                 posture_knot_walk(replace(spec, step_x=TODAY_STEP_X), n_knots, np.random.default_rng(seed)),
             f"posture, step_x {spec.step_x} (today's wrist step)":
                 posture_knot_walk(spec, n_knots, np.random.default_rng(seed))}
    return {k: (rms_knot_step_x(w), rms_knot_step_wrist_m(w, _ANY_ARM)) for k, w in walks.items()}


def simulated_free_form_summary(n: int = 8, duration_s: float = 120.0, seed: int = 0, posture=None) -> dict:
    """The same summary of the simulator's free-form session (n traces, one 0.30 / 0.25 m arm),
    today's (``posture`` None) or with a ``motion.PostureSpec``."""
    arm = _ANY_ARM
    thetas = []
    for k in range(n):
        rng = np.random.default_rng([seed, k])
        traj = free_form(duration_s, arm, rng, posture=posture)
        step = int(round(200.0 / SUMMARY_RATE_HZ))
        thetas.append(traj.theta_deg[::step])
    return summarize(np.concatenate(thetas))


def print_posture(m: dict[str, dict]) -> None:
    """The command's output: the yaml lines of the fitted summary, then every summary's extras."""
    fit = m["fit"]
    print(f"fitted on the mocap performers {', '.join(fit['performers'])} ({fit['n_frames']} frames at "
          f"{SUMMARY_RATE_HZ:g} Hz); dataset.posture for conf/dataset/sim_real.yaml:")
    print("posture:")
    print("  mean_x: [" + ", ".join(f"{v:.3f}" for v in fit["mean_x"]) + "]")
    print("  cov_x:")
    for row in fit["cov_x"]:
        print("    - [" + ", ".join(f"{v:.3f}" for v in row) + "]")
    print(f"  step_x: {fit['step_x']}   # the x step whose rms wrist step per knot is today's")
    print("\nrms knot-to-knot step (20000 knots of each walk):  in x   wrist (m, 0.30 / 0.25 m arm)")
    for name, (sx, sw) in m["knot_steps"].items():
        print(f"  {name:48s} {sx:5.3f}  {sw:5.3f}")
    names = {"fit": "mocap, fitted", "mocap_held_out": "mocap, held out", "utd_mhad": "UTD-MHAD (held out)",
             "sim_free_form_today": "simulated free-form, today",
             "sim_free_form_posture": "simulated, with that posture"}
    print(f"\n{'':28s} {'frames':>6s}  {'mean x (theta1..5)':34s} {'std x':29s} {'median theta, deg':30s} "
          f"{'straight':>8s} {'raised':>6s} {'clipped':>7s} {'fa err':>6s}")
    for key, s in m.items():
        if key == "knot_steps":
            continue
        sd = np.sqrt(np.diag(s["cov_x"]))
        print(f"{names.get(key, key):28s} {s['n_frames']:6d}  " + " ".join(f"{v:+6.2f}" for v in s["mean_x"])
              + "   " + " ".join(f"{v:5.2f}" for v in sd) + "   "
              + " ".join(f"{v:5.0f}" for v in s["theta_median_deg"])
              + f"   {s['straight_elbow_fraction']:8.2f} {s['elbow_above_shoulder_fraction']:6.2f}"
              + (f" {s['out_of_range_fraction']:7.2f} {s['forearm_err_median_deg']:6.1f}"
                 if "out_of_range_fraction" in s else ""))
        if "performers" in s:
            print(f"{'':28s} performers: {', '.join(s['performers'])}")
    print("(straight: elbow flexion < 5 deg, where theta3 / theta5 are ill-posed; raised: elbow above the "
          "shoulder; clipped: the inverse lay > 1 deg outside the range of motion; fa err: median angle "
          "between the model's forearm and the truth's, deg)")


def held_out_rank_correlation(sim_store, real_store) -> dict:
    """Spearman rho of the six real-suite estimators' median errors between sim_real (its pooled
    values, from ``sim_store``) and the mocap clips of the held-out performers only (pooled from
    per-clip quantiles, ``evaluation.tuning.pooled_quantiles``: the steps read back from each clip's
    21 stored levels; clips without finite quantiles are left out), per orientation and metric. Also
    the same rebuild over all clips against the stored exact value (its error, cm)."""
    from pathlib import Path

    from scipy.stats import spearmanr

    from armtrak_bench.evaluation.results import load_result, result_files
    from armtrak_bench.evaluation.tuning import pooled_quantiles
    from armtrak_bench.reporting.rank_correlation import error_table

    def pooled_median(records, joint):
        return float(pooled_quantiles(records, joint, [0.5])[0])

    wide, used = error_table([Path(sim_store), Path(real_store)])
    fit = set(MOCAP_FIT_PERFORMERS)
    files = {p.stem.split("__")[-1]: p for p in result_files(real_store)}
    docs = {}  # cell id -> its traces, read once for both joints and both metrics
    out = {}
    for orient in ("oracle", "complementary"):
        for metric, joint in (("elbow_median_cm", "elbow"), ("wrist_median_cm", "wrist")):
            held, approx_err = {}, []
            for _, row in used[(used["dataset"] == "mocap") & (used["orientation"] == orient)].iterrows():
                cid = row["cell_id"]
                if cid not in docs:
                    docs[cid] = load_result(files[cid])["traces"]
                traces = docs[cid]
                held[row["estimator"]] = pooled_median([t for t in traces if t["user"] not in fit], joint)
                approx_err.append(pooled_median(traces, joint) - wide.loc[("mocap", orient, metric), row["estimator"]])
            sim = wide.loc[("sim_real", orient, metric)]
            names = [e for e in wide.columns if e in held and np.isfinite(sim[e])]
            rho = spearmanr([sim[e] for e in names], [held[e] for e in names]).statistic
            out[(orient, metric)] = {"rho": float(rho), "held_out_cm": {e: held[e] for e in names},
                                     "approx_max_err_cm": float(np.max(np.abs(approx_err)))}
    return out
