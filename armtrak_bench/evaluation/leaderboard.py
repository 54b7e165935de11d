"""The leaderboard: results/leaderboard.csv, recomputed on a small frozen suite and guarded.

The frozen suite is a tiny simulated dataset (2 users, one 12-s free-form trace and one circle
gesture each, fixed seed) and coarse grids (10 cm), so that every estimator runs in well under a
minute on one core. :func:`check` recomputes it and reports

- ``missing``: a stored entry that the suite no longer produces;
- ``new``:     an entry the suite produces that is not stored;
- ``worse``:   a score worse than stored by more than its tolerance;
- ``better``:  a score better than stored by more than its tolerance.

Better fails too, until the file is rewritten on purpose with the update command, so every
change of score shows in review:

    python -m armtrak_bench.commands.leaderboard            # check (exit code 1 on any finding)
    python -m armtrak_bench.commands.leaderboard --update   # rewrite results/leaderboard.csv
    armtrak-bench-report leaderboard [--update]    # the same

Precision. Deterministic estimators are compared at ``DETERMINISTIC_TOL_CM`` = 0.01 cm (0.1 mm),
or 1e-5 of the score where that is larger (only the diverging double integration's metres).
A score is a median of floating-point errors, and a change of platform or library (the CPU's
vector width in numpy's and numba's reductions, scipy's rotations, numba's code generation) moves
it in the last digits: the scores stored before this rule, made on another machine of the same
kind, differed from a recomputation here by up to 1.5e-4 cm (2e-7 of the diverging double
integration's metres), while the locked versions of constraints.txt and the oldest stack that
pyproject.toml allows (numpy 2.0.2, scipy 1.15.3, numba 0.60, pandas 2.2.3) gave identical scores
on one machine (docs/running.md, "Locked versions and the leaderboard's precision"). 0.01 cm is
some 70 times what such a change did by itself, and hundreds of times smaller than the knob change
the tests make (a 45-degree cloud tolerance moves averaging by centimetres).
The library versions that produced the stored file are kept beside it in ``leaderboard_env.json``;
a failing check prints both sets, so that a difference can be explained.

Stochastic ones (the particle filters) run with fixed seeds too and so reproduce exactly on one
machine, but their random streams pass through more library code (filterpy-style resampling,
compiled kernels), and an equivalent change of stream (a different draw order) moves the score by
the seed-to-seed spread. Measured on this suite over seeds 0-7, the particle filter's wrist median
has a standard deviation of 0.63 cm (free_form, mean 17.9), 0.83 cm (gestures, 20.2) and 0.47 cm
(all, 18.9); the tolerance ``max(STOCHASTIC_REL_TOL * value, STOCHASTIC_ABS_TOL_CM)`` = 8% (about
1.4-1.6 cm, roughly two of those standard deviations) passes such a change and fails a real one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.evaluation.metrics import METRIC_BY_NAME, check_metric_names
from armtrak_bench.paths import CONF_DIR, RESULTS_DIR

LEADERBOARD_CSV = RESULTS_DIR / "leaderboard.csv"
DETERMINISTIC_TOL_CM = 0.01
"""Precision of a deterministic score, cm (see the module doc for why this value)."""
DETERMINISTIC_REL_TOL = 1e-5
"""... or this share of the score where that is larger (the diverging double integration's scores
are metres, and round-off scales with the value: measured about 2e-7 of it)."""
ENV_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "pandas", "hydra-core", "omegaconf", "filterpy",
                "ahrs", "matplotlib")
"""Libraries whose versions are recorded with the leaderboard (they can move a score)."""
STOCHASTIC_REL_TOL = 0.08
STOCHASTIC_ABS_TOL_CM = 0.5
METRICS = check_metric_names(("elbow_median_cm", "wrist_median_cm", "wrist_p90_cm", "elbow_energy_cm",
                               "elbow_logscore", "elbow_cov90"), "leaderboard.METRICS")
"""Scores on the leaderboard, names of metrics.METRICS (their unit and direction come from there):
point errors (cm, lower is better) and, for the estimators with a posterior (missing, NaN, for the
others), its energy score (cm), log score (nats) and 90 % coverage (a fraction, best at 0.9: any
change of it fails the check, whichever way it moves)."""
FRACTION_TOL = 1e-3
"""Precision of a deterministic score that is not in cm (coverage, log score): coverage counts
steps, and one step of the suite's few hundred moves it by about 3e-3."""
SEED = 0
COLUMNS = ["estimator", "dataset", "session", "metric", "value", "tolerance", "stochastic",
           "higher_is_better", "unit", "knob_hash", "dataset_version", "seed"]

DATASET_KNOBS: Mapping[str, Any] = {
    "name": "sim_leaderboard", "n_users": 2, "sessions": ("free_form", "gestures"),
    "free_form_s": 12.0, "below_shoulder_s": 12.0, "gestures": ("circle",), "gesture_repetitions": 1,
    "seed": 0,
}
"""The frozen dataset (a SimulatedDataset; the IMU is the default watch-class IMU)."""


@dataclass(frozen=True)
class Entry:
    """One estimator of the frozen suite."""

    name: str
    """Leaderboard name."""
    config: str
    """conf/estimator/CONFIG.yaml it is built from."""
    knobs: Mapping[str, Any] = field(default_factory=dict)
    """Knob overrides (coarse grids so the suite runs fast)."""
    stochastic: bool = False
    """Draws from the rng (gets the stochastic tolerance)."""


COARSE = {"grid_spacing_cm": 10.0}
FROZEN_SUITE: tuple[Entry, ...] = (
    Entry("double_integration", "double_integration"),
    Entry("averaging", "averaging", COARSE),
    Entry("averaging_lookup", "averaging_lookup", {**COARSE, "lookup_angle_step_deg": 15.0,
                                                   "lookup_quant_deg": 15.0}),
    Entry("viterbi", "viterbi", {**COARSE, "decoder": "reference"}),  # the plain decoder, pinned
    Entry("viterbi_fast", "viterbi", {**COARSE, "decoder": "fast"}),
    Entry("fixed_lag_viterbi", "fixed_lag_viterbi", {**COARSE, "lag_steps": 5}),
    Entry("beam_search", "beam_search", {**COARSE, "beam_width": 50}),
    Entry("smoother", "smoother", COARSE),
    Entry("particle_filter", "particle_filter", {**COARSE, "particles": 300}, stochastic=True),
)


def frozen_dataset():
    from armtrak_bench.datasets.simulated import SimulatedDataset

    return SimulatedDataset(**DATASET_KNOBS)


def build_estimator(entry: Entry, overrides: Mapping[str, Any] | None = None):
    """The entry's estimator: its yaml, the entry's knobs, then ``overrides``."""
    from armtrak_bench import registry

    if not (CONF_DIR / "estimator" / f"{entry.config}.yaml").is_file():
        raise ConfigError(f"leaderboard entry '{entry.name}'", "config", f"conf/estimator/{entry.config}.yaml "
                          "does not exist", "fix FROZEN_SUITE in armtrak_bench/evaluation/leaderboard.py")
    return registry.build("estimator", entry.config, {**dict(entry.knobs), **dict(overrides or {})},
                          where=f"leaderboard entry '{entry.name}'")


def compute(names: Sequence[str] | None = None,
            overrides: Mapping[str, Mapping[str, Any]] | None = None):
    """The leaderboard rows of the frozen suite (or of the entries ``names``), recomputed.

    ``overrides`` maps an entry name to knob values (used by tests to worsen a knob on purpose).
    """
    import pandas as pd

    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.evaluation.runner import Cell, compute_cell, knob_hash

    known = {e.name for e in FROZEN_SUITE}
    for n in list(names or []) + list(overrides or {}):
        if n not in known:
            raise ConfigError("leaderboard", "names", f"{n!r} is not in the frozen suite",
                              f"choose from: {', '.join(sorted(known))}")
    ds = frozen_dataset()
    rows = []
    for entry in FROZEN_SUITE:
        if names is not None and entry.name not in names:
            continue
        est = build_estimator(entry, (overrides or {}).get(entry.name))
        cell = Cell(estimator_name=entry.name, estimator=est, dataset_name=DATASET_KNOBS["name"],
                    dataset=ds, orientation=OracleOrientation(), seed=SEED)
        doc = compute_cell(cell, progress=False, memory="none")
        for agg in doc["aggregates"]:
            for metric in METRICS:
                value = agg["metrics"].get(metric)
                value = float("nan") if value is None else float(value)
                unit = METRIC_BY_NAME[metric].unit
                rows.append({"estimator": entry.name, "dataset": DATASET_KNOBS["name"],
                             "session": agg["session"], "metric": metric, "value": value,
                             "tolerance": tolerance(value, entry.stochastic, unit),
                             "stochastic": entry.stochastic,
                             "higher_is_better": METRIC_BY_NAME[metric].higher_is_better, "unit": unit,
                             "knob_hash": knob_hash(est), "dataset_version": str(ds.version), "seed": SEED})
    return pd.DataFrame(rows, columns=COLUMNS)


def tolerance(value: float, stochastic: bool, unit: str = "cm") -> float:
    """The stated precision of a score (module doc); NaN scores (no posterior) get 0."""
    if not np.isfinite(value):
        return 0.0
    if unit != "cm":
        return float(STOCHASTIC_REL_TOL * abs(value) if stochastic else FRACTION_TOL)
    if not stochastic:
        return float(max(DETERMINISTIC_TOL_CM, DETERMINISTIC_REL_TOL * abs(value)))
    return float(max(STOCHASTIC_REL_TOL * abs(value), STOCHASTIC_ABS_TOL_CM))


def load(path: Path = LEADERBOARD_CSV):
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), "file", "does not exist",
                        "create it with: python -m armtrak_bench.commands.leaderboard --update")
    df = pd.read_csv(path)
    missing = [c for c in ("estimator", "dataset", "session", "metric", "value", "tolerance") if c not in df.columns]
    if missing:
        raise DataError(str(path), missing[0], "column is missing", "regenerate it with --update")
    return df


@dataclass(frozen=True)
class Finding:
    kind: str
    """missing | new | worse | better"""
    estimator: str
    dataset: str
    session: str
    metric: str
    stored: float = float("nan")
    current: float = float("nan")
    tolerance: float = float("nan")

    def __str__(self) -> str:
        where = f"{self.estimator} / {self.dataset} / {self.session} / {self.metric}"
        if self.kind == "missing":
            return f"missing: {where} is in the leaderboard but was not recomputed"
        if self.kind == "new":
            return f"new: {where} = {self.current:.6g} is not in the leaderboard"
        return (f"{self.kind}: {where}: {self.current:.6g} against stored {self.stored:.6g} "
                f"(difference {self.current - self.stored:+.3g}, tolerance {self.tolerance:.3g})")


KEY = ["estimator", "dataset", "session", "metric"]


def compare(current, stored) -> list[Finding]:
    """Every difference between a recomputed and a stored leaderboard (see the module doc)."""
    cur = {tuple(r[k] for k in KEY): r for r in current.to_dict("records")}
    old = {tuple(r[k] for k in KEY): r for r in stored.to_dict("records")}
    out = []
    for key, r in old.items():
        if key not in cur:
            out.append(Finding("missing", *key, stored=float(r["value"])))
            continue
        c = float(cur[key]["value"])
        s = float(r["value"])
        tol = float(r["tolerance"])
        higher = bool(r.get("higher_is_better", False))
        if np.isnan(c) and np.isnan(s):
            continue
        if np.isnan(c) != np.isnan(s) or abs(c - s) > tol:
            improved = (c > s) if higher else (c < s)
            if np.isnan(c) or np.isnan(s):
                improved = np.isnan(s)
            out.append(Finding("better" if improved else "worse", *key, stored=s, current=c, tolerance=tol))
    for key, r in cur.items():
        if key not in old:
            out.append(Finding("new", *key, current=float(r["value"])))
    order = {"missing": 0, "worse": 1, "better": 2, "new": 3}
    return sorted(out, key=lambda f: (order[f.kind], f.estimator, f.session, f.metric))


def check(path: Path = LEADERBOARD_CSV, current=None) -> list[Finding]:
    """Recompute (unless ``current`` is given) and compare with the stored file."""
    stored = load(path)
    if current is None:
        current = compute()
    return compare(current, stored)


def env_path(csv: Path) -> Path:
    """The file beside ``csv`` that records the environment it was computed in."""
    csv = Path(csv)
    return csv.with_name(csv.stem + "_env.json")


def current_env() -> dict[str, Any]:
    """Python, machine and the versions of the libraries that can move a score."""
    import platform

    from armtrak_bench.evaluation.results import package_versions

    return {"python": platform.python_version(), "machine": platform.machine(),
            "system": platform.system(), "cpu": _host_cpu(), "packages": package_versions(ENV_PACKAGES)}


def _host_cpu() -> str | None:
    """The CPU that numba compiles for (e.g. 'znver3'): vector widths, and so round-off, follow it."""
    try:
        import llvmlite.binding

        return str(llvmlite.binding.get_host_cpu_name())
    except Exception:  # an environment without llvmlite simply records nothing
        return None


def stored_env(csv: Path = LEADERBOARD_CSV) -> dict[str, Any] | None:
    """The environment recorded with ``csv`` (None if there is no record)."""
    import json

    path = env_path(csv)
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DataError(str(path), "file", f"cannot be read as JSON ({exc})",
                        "regenerate it with: python -m armtrak_bench.commands.leaderboard --update") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("packages"), dict):
        raise DataError(str(path), "packages", "is missing or not an object",
                        "regenerate it with: python -m armtrak_bench.commands.leaderboard --update")
    return doc


def env_differences(stored: Mapping[str, Any] | None, now: Mapping[str, Any]) -> list[str]:
    """Lines 'name: stored -> now' for every recorded item that differs (all if nothing is stored)."""
    if stored is None:
        return ["no environment is recorded with the stored leaderboard"]
    out = [f"{k}: {stored.get(k)} -> {now[k]}" for k in ("python", "machine", "system", "cpu")
           if stored.get(k) != now[k]]
    old, new = stored.get("packages", {}), now["packages"]
    out += [f"{name}: {old.get(name)} -> {new.get(name)}" for name in sorted(set(old) | set(new))
            if old.get(name) != new.get(name)]
    return out


def update(path: Path = LEADERBOARD_CSV, current=None) -> Path:
    """Write the recomputed leaderboard to path (the only way the stored scores change)."""
    if current is None:
        current = compute()
    path = Path(path)
    current = current.copy()
    if path.is_file():
        # Entries within tolerance keep their stored value, so that the diff under review shows
        # only the scores that changed (not round-off of the last digits). The tolerance is always
        # today's rule.
        old = {tuple(r[k] for k in KEY): r for r in load(path).to_dict("records")}
        for i, r in current.iterrows():
            prev = old.get(tuple(r[k] for k in KEY))
            if prev is not None and abs(float(r["value"]) - float(prev["value"])) <= float(r["tolerance"]):
                current.loc[i, "value"] = float(prev["value"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    current.sort_values(KEY).to_csv(tmp, index=False, float_format="%.15g")
    tmp.replace(path)
    from armtrak_bench.evaluation.results import write_json_atomic

    write_json_atomic(env_path(path), current_env())
    return path


def markdown(stored, metric: str = "wrist_median_cm") -> str:
    """The leaderboard as a markdown table: one row per estimator, one column per session."""
    sub = stored[stored["metric"] == metric]
    sessions = [s for s in ("free_form", "below_shoulder", "gestures", "all") if s in set(sub["session"])]
    sessions += sorted(set(sub["session"]) - set(sessions))
    wide = sub.pivot_table(index="estimator", columns="session", values="value", aggfunc="first")
    wide = wide.reindex(columns=sessions).sort_values("all" if "all" in sessions else sessions[0])
    stoch = dict(zip(stored["estimator"], stored["stochastic"])) if "stochastic" in stored else {}
    ds = ", ".join(sorted(set(sub["dataset"])))
    lines = [f"| estimator ({metric}, {ds}) | " + " | ".join(sessions) + " | tolerance |",
             "|---|" + "---:|" * len(sessions) + "---|"]
    for est, row in wide.iterrows():
        tol = (f"max({STOCHASTIC_REL_TOL:.0%}, {STOCHASTIC_ABS_TOL_CM} cm)" if bool(stoch.get(est))
               else f"max({DETERMINISTIC_TOL_CM:g} cm, {DETERMINISTIC_REL_TOL:g})")
        lines.append(f"| {est} | " + " | ".join("-" if np.isnan(v) else f"{v:.2f}" for v in row) + f" | {tol} |")
    return "\n".join(lines) + "\n"
