"""Measurements of the torso-aware observation model (docs/torso_model.md), bounded and offline.

    python -m armtrak_bench.commands.torso_experiment --dataset mocap --orientation oracle \
        --variants viterbi,viterbi_t1 --out results/torso/mocap_oracle.csv

One row per (trace, variant): per-trace median elbow / wrist error and the step errors' pooled
quantiles are computed by ``summarise``. Variants are named in ``VARIANTS`` (estimator, knobs);
``*_truth``, ``*_rot_truth`` and ``*_both_truth`` variants run the default model on the
observation corrected from the truth (upper bounds: ``TRUTH_CORRECTIONS``), ``*_rot1`` and
``*_rot2`` the frame correction's knob (``frame_rotation_passes``), ``*_rot1_coriolis`` one
plug-in pass with the Coriolis term too, ``viterbi_student_t*`` the Student-t ablation.
"""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from armtrak_bench.errors import ConfigError
from armtrak_bench.hmm import torso_accel
from armtrak_bench.evaluation.metrics import TraceRun
from armtrak_bench.evaluation.runner import estimator_input, run_trace
from armtrak_bench.evaluation.tuning import is_moving  # the moving-clip test (docs/real_data.md)


def _variants() -> dict:
    v = {"viterbi": ("viterbi", {}), "smoother": ("smoother", {})}
    for est in ("viterbi", "smoother"):
        # upper bounds from the truth (TRUTH_CORRECTIONS), and the frame correction's knob
        for what in TRUTH_CORRECTIONS:
            v[f"{est}_{what}"] = (est, {})
        for n in (1, 2):
            v[f"{est}_rot{n}"] = (est, {"frame_rotation_passes": n})
        # the plug-in with the Coriolis term of the first pass's track (which the knob leaves
        # out): the estimator without the knob on the view corrected here (CORIOLIS_VARIANTS)
        v[f"{est}_rot1_coriolis"] = (est, {})
    # _t<tau>: time scale tau at dt = 0.2 s (phi = exp(-0.2 / tau)); _c<phi>: phi itself.
    phis = {f"t{tau:g}": float(np.exp(-0.2 / tau)) for tau in (0.2, 0.5, 1.0, 2.0)}
    phis.update({f"c{c:g}": c for c in (-0.6, -0.3, 0.0, 0.3)})
    for est in ("viterbi", "smoother"):
        for sig in (0.5, 1.0, 2.0, 4.0):
            for tag, phi in phis.items():
                knobs = {"torso_accel_sigma": sig, "torso_step_corr": round(phi, 6)}
                v[f"{est}_s{sig:g}_{tag}"] = (est, knobs)
                v[f"{est}_em_s{sig:g}_{tag}"] = (est, {**knobs, "torso_mode": "em"})
                v[f"{est}_hp_s{sig:g}_{tag}"] = (est, {**knobs, "torso_mode": "highpass"})
    # Controls: white torso noise (phi = 0) only adds sigma_s^2 to the residual variance, which
    # for the smoother is the same as raising sigma_accel to sqrt(0.7^2 + sigma_s^2).
    for sig in (0.5, 1.0, 2.0):
        sa = float(np.hypot(0.7, sig))
        v[f"smoother_sa{sa:.2f}"] = ("smoother", {"sigma_accel": round(sa, 4)})
        # The torso model on top of the widened residual: does it add anything there?
        for tag, phi in (("t2", float(np.exp(-0.1))), ("c-0.3", -0.3)):
            v[f"smoother_sa{sa:.2f}_s1_{tag}"] = ("smoother", {"sigma_accel": round(sa, 4),
                                                             "torso_accel_sigma": 1.0,
                                                             "torso_step_corr": round(phi, 6)})
    for nu in (1.0, 3.0, 10.0):
        v[f"viterbi_student_t{nu:g}"] = ("student_t", {"nu": nu})
    # The resonant gait prior (docs/torso_model.md, "A resonant gait prior"): an AR(2) fitted per
    # trace to the first pass's residual (watch-only), or to the TRUE shoulder acceleration
    # (``AR2_TRUTH_VARIANTS``, an upper bound for the prior family), on top of the frame
    # correction; at the defaults and at the smoother's tuned tail setting ("smoother_tail").
    tail = {"sigma_accel": 2.0, "project_to_sphere": False}
    v["smoother_tail_rot1"] = ("smoother", {**tail, "frame_rotation_passes": 1})
    for est, base in (("viterbi", {"torso_mode": "em"}), ("smoother", {}), ("smoother_tail", tail)):
        kind = est.split("_")[0]
        on = {**base, "frame_rotation_passes": 1, "torso_accel_sigma": 1.0, "torso_iterations": 8}
        for axes in ("z", "xyz") if est == "smoother" else ("z",):  # the runs of docs/torso_model.md
            v[f"{est}_rot1_ar2fit_{axes}"] = (kind, {**on, "torso_axes": axes, "torso_prior_fit": "residual"})
            v[f"{est}_rot1_ar2truth_{axes}"] = (kind, {**on, "torso_axes": axes})
    return v


TRUTH_CORRECTIONS = ("truth", "rot_truth", "both_truth")
"""Variant suffixes whose observation is corrected from the truth (upper bounds): ``truth`` the
TRUE shoulder acceleration subtracted (mocap only), ``rot_truth`` the rotating frame's terms of
the TRUE wrist track and torso yaw rate (docs/torso_model.md, "The torso frame's rotation"),
``both_truth`` both (mocap only)."""

VARIANTS = _variants()
TRUTH_VARIANTS = {f"{est}_{c}": c for est in ("viterbi", "smoother") for c in TRUTH_CORRECTIONS}
"""Variant name -> its truth correction (``truth_correction``'s kind)."""
AR2_TRUTH_VARIANTS = {n for n in VARIANTS if "_ar2truth_" in n}
"""The AR(2) prior's sigma and coefficients fitted (``torso_accel.fit_torso_prior``) to the
clip's TRUE shoulder acceleration at the HMM rate: mocap only, the best this prior family can do."""
CORIOLIS_VARIANTS = {n for n in VARIANTS if n.endswith("_rot1_coriolis")}
"""One plug-in pass with all three frame terms of the first pass's wrist track (the knob's
correction plus the Coriolis term): the evidence for leaving that term out."""


def coriolis_corrected(kind: str, knobs: dict, extra: dict, blind):
    """The view of a ``CORIOLIS_VARIANTS`` run: the plain estimator's first pass, then its wrist
    track's Euler, centripetal AND Coriolis terms subtracted (hmm/frame_rotation.py)."""
    from armtrak_bench.hmm.frame_rotation import frame_corrected_trace

    est = _estimator(kind, knobs, extra)
    return frame_corrected_trace(lambda tr: est.estimate(tr, np.random.default_rng(0)), blind, 1,
                                 f"estimator '{kind}'", coriolis=True)[0]


def truth_correction(kind: str, trace, view, shoulder) -> np.ndarray | None:
    """(N, 3) what a ``TRUTH_CORRECTIONS`` variant subtracts from the view's acceleration, or None
    where the trace lacks it (no shoulder track: not mocap)."""
    from armtrak_bench.hmm.frame_rotation import frame_acceleration

    out = np.zeros_like(view.accel)
    if kind in ("truth", "both_truth"):
        if shoulder is None:
            return None
        out += shoulder
    if kind in ("rot_truth", "both_truth"):
        tr = trace.truth
        t = np.clip(view.t, tr.t[0], tr.t[-1])
        yaw = CubicSpline(tr.t, np.unwrap(tr.yaw))  # R_ecs_from_tcs = Rz(yaw): w = yaw' z
        omega, omega_dot = np.zeros_like(out), np.zeros_like(out)
        omega[:, 2], omega_dot[:, 2] = yaw(t, 1), yaw(t, 2)
        wrist = CubicSpline(tr.t, tr.wrist, axis=0)
        out += frame_acceleration(omega, omega_dot, wrist(t), wrist(t, 1))
    return out


def shoulder_at_steps(t: np.ndarray, shoulder: np.ndarray, dt: float) -> np.ndarray:
    """(T - 2, 3) the shoulder acceleration sampled at ``t`` at the interior HMM steps,
    triangular-filtered as eq. 13 filters the wrist's."""
    from armtrak_bench.hmm.observation import step_times, triangular_filter

    return triangular_filter(t, shoulder, step_times(t[0], t[-1], dt), dt)[1:-1]


def ar2_truth_knobs(knobs: dict, view, shoulder) -> dict | None:
    """An ``AR2_TRUTH_VARIANTS`` run's knobs: its prior fitted to the TRUE shoulder acceleration
    at the HMM steps (``shoulder_at_steps``, dt_s of the knobs or the class's 0.2 s), or None
    without it."""
    from armtrak_bench.hmm.pipeline import TORSO_AXES

    if shoulder is None:
        return None
    s = shoulder_at_steps(view.t, shoulder, float(knobs.get("dt_s", 0.2)))
    fit = torso_accel.fit_torso_prior(s, TORSO_AXES[knobs["torso_axes"]])
    if fit is None:
        return None
    return {**knobs, "torso_accel_sigma": fit.sigma, "torso_step_corr": fit.phi, "torso_step_corr2": fit.phi2}


def _estimator(kind: str, knobs: dict, extra: dict):
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    if kind == "viterbi":
        return Viterbi(**{**extra, **knobs})
    if kind == "smoother":
        return Smoother(**{**extra, **knobs})
    raise ValueError(kind)


def load_mocap_with_shoulder():
    """Mocap traces with the true shoulder acceleration in TCS at the accelerometer's times.

    The dataset does not keep the shoulder's world track, so ``torso_frame`` is wrapped while
    loading to catch the (resampled) left shoulder and R_world_from_tcs it is called with."""
    from armtrak_bench.datasets import mocap

    ds = mocap.MocapDataset()
    caught = {}
    original = mocap.torso_frame

    def catching(l_sh, r_sh, s_lo, s_hi, where="skeleton"):
        out = original(l_sh, r_sh, s_lo, s_hi, where)
        caught["l_sh"], caught["r"] = np.array(l_sh), np.array(out["r_world_from_tcs"])
        return out

    mocap.torso_frame = catching
    try:
        for tid in ds.trace_ids():
            trace = ds.load(tid)
            t = trace.truth.t
            a_world = CubicSpline(t, caught["l_sh"], axis=0)(trace.accel.t, 2)
            i = np.clip(np.searchsorted(t, trace.accel.t), 0, len(t) - 1)
            shoulder_tcs = np.einsum("nji,nj->ni", caught["r"][i], a_world)
            yield trace, shoulder_tcs
    finally:
        mocap.torso_frame = original


def load_utd(users):
    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

    ds = UtdMhadDataset()
    for tid in ds.trace_ids():
        if users is None or tid.split("_")[1] in users:  # ids are a<action>_s<subject>_t<trial>
            yield ds.load(tid), None


def run(dataset: str, orientation: str, variants: list[str], out: Path, users=None,
        grid_spacing_cm: float = 4.0, limit: int | None = None, start: int = 0, stride: int = 1,
        only_moving: bool = False) -> None:
    from armtrak_bench.orientation.sources import ComplementaryOrientation, OracleOrientation

    source = OracleOrientation() if orientation == "oracle" else ComplementaryOrientation()
    truth_corrected = [n for n in variants if n in TRUTH_VARIANTS or n in AR2_TRUTH_VARIANTS]
    if orientation != "oracle" and truth_corrected:
        # the truth's torso frame turns, an estimated view's need not: its corrections would be
        # subtracted in a frame they do not belong to
        raise ConfigError("torso_experiment run", "--orientation", f"is {orientation!r} with the "
                          f"truth-corrected variants {', '.join(truth_corrected)}, upper bounds "
                          "for the oracle view only", "run them with --orientation oracle")
    traces = load_mocap_with_shoulder() if dataset == "mocap" else load_utd(users)
    out.parent.mkdir(parents=True, exist_ok=True)
    extra = {"grid_spacing_cm": grid_spacing_cm}
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trace", "user", "moving", "variant", "elbow_median_cm", "wrist_median_cm",
                    "runtime_s", "iterations", "elbow_cm", "wrist_cm"])
        for n, (trace, shoulder) in enumerate(traces):
            if limit is not None and n >= limit:
                break
            if n < start or (n - start) % stride:
                continue
            moving = is_moving(trace.meta.get("shoulder_path_m", 0.0), trace.duration)
            if only_moving and not moving:
                continue
            blind = estimator_input(trace, source, seed=0)  # the runner's view and generators
            view = blind.torso
            for name in variants:
                kind, knobs = VARIANTS[name]
                b = blind
                if name in TRUTH_VARIANTS:
                    corr = truth_correction(TRUTH_VARIANTS[name], trace, view, shoulder)
                    if corr is None:
                        continue
                    b = trace.without_truth().with_torso(dataclasses.replace(view, accel=view.accel - corr))
                elif name in CORIOLIS_VARIANTS:
                    b = coriolis_corrected(kind, knobs, extra, blind)
                elif name in AR2_TRUTH_VARIANTS:
                    knobs = ar2_truth_knobs(knobs, view, shoulder)
                    if knobs is None:
                        continue
                t0 = time.perf_counter()
                if kind == "student_t":
                    from armtrak_bench.estimators.viterbi import Viterbi
                    from armtrak_bench.hmm.pipeline import path_to_estimates

                    v = Viterbi(decoder="reference", **extra)
                    problem, obs, grid = v.build_problem(b, 8)
                    dec = torso_accel.viterbi_student_t(problem, knobs["nu"])
                    est = path_to_estimates(dec.path, obs, grid, b, emitted_at=0.0)
                    trace_run = TraceRun(trace=trace, estimates=est, runtime_s=float("nan"))  # timed by rt
                else:
                    trace_run = run_trace(_estimator(kind, knobs, extra), trace, source, seed=0, blind=b)
                    est = trace_run.estimates
                rt = time.perf_counter() - t0
                e = trace_run.errors  # the benchmark's per-step errors (steps with truth), as the metrics see them
                w.writerow([trace.trace_id, trace.meta.get("user"), int(moving), name,
                            f"{np.median(e.elbow_cm):.3f}", f"{np.median(e.wrist_cm):.3f}", f"{rt:.2f}",
                            est.info.get("torso_iterations", ""),
                            " ".join(f"{x:.2f}" for x in e.elbow_cm), " ".join(f"{x:.2f}" for x in e.wrist_cm)])
                fh.flush()
                print(f"{trace.trace_id} {name}: elbow {np.median(e.elbow_cm):.1f} wrist "
                      f"{np.median(e.wrist_cm):.1f} cm ({rt:.1f} s)", flush=True)


def summarise(paths: list[Path], group: str = "all", users=None, variants=None) -> list[dict]:
    """Per variant: median over traces of the per-trace median, and the pooled step errors'
    median and p90 (elbow, wrist), for group 'all', 'moving' or 'still', optionally some users."""
    rows = []
    for p in paths:
        with Path(p).open() as fh:
            rows += list(csv.DictReader(fh))
    if group != "all":
        rows = [r for r in rows if int(r["moving"]) == (group == "moving")]
    if users is not None:
        rows = [r for r in rows if str(r["user"]) in users]
    if variants is not None:
        rows = [r for r in rows if r["variant"] in variants]
    # Only the traces every variant has (a run still in progress, or *_truth rows on mocap only).
    names = list(dict.fromkeys(r["variant"] for r in rows))
    have = {n: {r["trace"] for r in rows if r["variant"] == n} for n in names}
    common = set.intersection(*have.values()) if have else set()
    rows = [r for r in rows if r["trace"] in common]
    out = []
    for name in names:
        sel = [r for r in rows if r["variant"] == name]
        el = np.concatenate([np.array(r["elbow_cm"].split(), float) for r in sel])
        wr = np.concatenate([np.array(r["wrist_cm"].split(), float) for r in sel])
        out.append({"variant": name, "n": len(sel),
                    "trace_median_elbow": float(np.median([float(r["elbow_median_cm"]) for r in sel])),
                    "trace_median_wrist": float(np.median([float(r["wrist_median_cm"]) for r in sel])),
                    "elbow_median": float(np.median(el)), "elbow_p90": float(np.percentile(el, 90)),
                    "wrist_median": float(np.median(wr)), "wrist_p90": float(np.percentile(wr, 90)),
                    "runtime_s": float(sum(float(r["runtime_s"]) for r in sel))})
    return out


def shoulder_stats(dt: float = 0.2) -> None:
    """Per mocap clip: the true shoulder acceleration in TCS at the HMM rate (triangular-filtered
    as eq. 13 filters the wrist's), its per-axis rms and lag-1 correlation between steps."""
    table = []
    for trace, shoulder in load_mocap_with_shoulder():
        s = shoulder_at_steps(trace.accel.t, shoulder, dt)
        moving = is_moving(trace.meta["shoulder_path_m"], trace.duration)
        rms = np.sqrt(np.mean(s**2, axis=0))
        r1 = np.array([np.corrcoef(s[:-1, i], s[1:, i])[0, 1] for i in range(3)])
        table.append((moving, rms, r1))
        print(f"{trace.trace_id:40s} moving={int(moving)} {trace.duration:5.1f} s  rms x y z "
              f"{np.round(rms, 2)}  lag-1 corr {np.round(r1, 2)}", flush=True)
    for moving in (True, False):
        sel = [x for x in table if x[0] == moving]
        print(f"{'moving' if moving else 'still'} ({len(sel)} clips): median rms x y z "
              f"{np.round(np.median([x[1] for x in sel], axis=0), 2)}, median lag-1 corr "
              f"{np.round(np.median([x[2] for x in sel], axis=0), 2)}")


def residual_stats(dt: float = 0.2) -> list[dict]:
    """The observation's residual against the TRUE arm, per part removed (mocap, oracle view):
    the rms per axis, over the HMM steps of the moving and of the still clips, of eq. 13's
    elbow acceleration minus the true elbow path's second difference, then also minus the true
    shoulder acceleration, the true frame terms (``truth_correction``), both, the frame terms
    with the rate from the gyro and the view (``frame_rotation.tcs_angular_velocity``) and the
    true wrist track, and the plug-in's terms (that rate, no Coriolis term, the wrist track of
    the default viterbi's and smoother's first pass: what ``frame_rotation_passes=1``
    subtracts; and with the Coriolis term of that track, which the plug-in leaves out). Printed,
    and returned as rows."""
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi
    from armtrak_bench.hmm.frame_rotation import frame_terms_of_track, tcs_angular_velocity
    from armtrak_bench.hmm.observation import triangular_filter
    from armtrak_bench.orientation.sources import OracleOrientation

    firsts = {"viterbi": Viterbi(dt_s=dt), "smoother": Smoother(dt_s=dt)}
    parts = {}
    moving_steps = []
    for trace, shoulder in load_mocap_with_shoulder():
        blind = estimator_input(trace, OracleOrientation(), seed=0)
        view, tr = blind.torso, trace.truth
        obs = firsts["viterbi"].observations(blind)
        at = lambda x: triangular_filter(view.t, x, obs.t, dt)[1:-1]  # noqa: E731
        elbow = np.stack([np.interp(obs.t, tr.t, tr.elbow[:, i]) for i in range(3)], axis=1)
        resid = obs.elbow_accel[1:-1] - (elbow[2:] - 2 * elbow[1:-1] + elbow[:-2]) / dt**2
        shoulder_k = at(shoulder)
        frame_k = at(truth_correction("rot_truth", trace, view, None))
        omega = tcs_angular_velocity(view, trace.gyro)
        omega_dot = np.gradient(omega, view.t, axis=0)
        gyro_k = at(frame_terms_of_track(omega, omega_dot, view.t, tr.t, tr.wrist, "residuals",
                                         coriolis=True))
        rows = {"observation": resid, "minus shoulder": resid - shoulder_k,
                "minus frame terms": resid - frame_k, "minus both": resid - shoulder_k - frame_k,
                "minus frame terms (gyro rate)": resid - gyro_k}
        for name, est in firsts.items():
            first = est.estimate(blind, np.random.default_rng(0))
            for coriolis in (False, True):
                rows[f"minus plug-in terms ({name}{', Coriolis' if coriolis else ''})"] = resid - at(
                    frame_terms_of_track(omega, omega_dot, view.t, first.t, first.wrist,
                                         "residuals", coriolis=coriolis))
        for name, x in rows.items():
            parts.setdefault(name, []).append(x)
        moving_steps.append(np.full(len(resid), is_moving(trace.meta["shoulder_path_m"], trace.duration)))
    moving = np.concatenate(moving_steps)
    out = []
    for group, sel in (("moving", moving), ("still", ~moving)):
        for name, xs in parts.items():
            rms = np.sqrt(np.mean(np.concatenate(xs)[sel] ** 2, axis=0))
            out.append({"group": group, "residual": name, "x": rms[0], "y": rms[1], "z": rms[2]})
            print(f"{group:7s} {name:44s} rms x y z {rms[0]:.2f} {rms[1]:.2f} {rms[2]:.2f} m/s^2")
    return out
