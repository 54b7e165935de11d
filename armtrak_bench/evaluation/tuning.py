"""Cross-validated tuning: every estimator at its own best setting, scored on held-out users.

    python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle
    python -m armtrak_bench.commands.tuning dataset=mocap orientation=complementary --estimators averaging smoother
    python -m armtrak_bench.commands.tuning dataset=utd_mhad --grid smoother.cloud_softness_deg=0,5,10

The protocol (docs/tuning.md):

1. Each estimator's settings are the product of the value lists in its grid file
   ``conf/tune/LABEL.yaml`` (plus any explicit ``settings:``), and always its defaults (the knobs
   of ``conf/estimator/NAME.yaml``). A grid knob that is not a knob of the estimator, or a grid
   with more than ``max_settings`` settings, is refused before any work.
2. Each setting is run ONCE over all traces of the dataset as an ordinary cell of the runner, in
   the ordinary results store: a killed run resumes where it stopped, and a cell an ordinary run
   made already (``armtrak-bench estimator=NAME estimator.KNOB=V ...``) is reused, and the other
   way round. The cost is settings x traces, not x folds.
3. The users (every trace's ``meta.user``) are split into k folds (default: one per user, i.e.
   leave one user out). For each fold, each estimator's setting is chosen by the criterion (default:
   the mean of the median elbow and median wrist error) over the training users' pooled steps,
   and its errors are read on the held-out users. The held-out errors of all folds are pooled into
   one cross-validated median and 90th percentile per joint, beside the defaults' errors on the
   same (all) users.
4. The setting chosen on ALL users is written as an ordinary estimator config,
   ``conf/estimator/tuned/DATASET_ORIENTATION/LABEL.yaml``, with the command in its header:
   ``armtrak-bench estimator=tuned/utd_mhad_oracle/smoother dataset=utd_mhad``.

Pooled errors of a subset of traces are computed from the per-trace records of the stored cells:
each record keeps its error at 21 quantiles (a compact CDF, piecewise linear between them); the
pooled CDF is the mixture of those weighted by each trace's number of scored steps (as the
runner's aggregates pool every step), inverted exactly. It is an approximation of the pooled
quantile of the raw errors (the raw errors are not stored); docs/tuning.md measures it against
the runner's exact pooled aggregates.

Why a module and not ``armtrak-bench experiment=tune``: a Hydra multirun runs its jobs apart, each
seeing only its own cells, while tuning needs every setting's cells of every estimator in one
place to cross the folds; and each estimator's grid has knobs of its own, which a sweep (one
product over all keys) cannot express. The module takes the same Hydra overrides for the
dataset, orientation, faults, seed and store, checked by the same pre-check as armtrak-bench, and
builds its cells through the same code (cli.build_cells), so a tuning cell is an ordinary cell.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.paths import CONF_DIR

log = logging.getLogger(__name__)

TUNE_DIR = CONF_DIR / "tune"
"""The grid files, one per estimator label: conf/tune/LABEL.yaml."""
TUNED_DIR = CONF_DIR / "estimator" / "tuned"
"""Where the configs fitted on all users are written: tuned/DATASET_ORIENTATION/LABEL.yaml."""
GRID_KEYS = ("estimator", "grid", "settings")
"""The keys a grid file may have."""

CENTROID = "averaging"
"""The baseline label the table compares every tuned estimator with (the cloud centroid)."""
JOINTS = ("elbow", "wrist")
STATS = ("median", "p90")
ERROR_COLS = tuple(f"{j}_{st}_cm" for j in JOINTS for st in STATS)
"""The four error columns of a summary: elbow median, elbow p90, wrist median, wrist p90."""
QUANTILE_OF = {"median": 0.5, "p90": 0.9}

MOVING_SHOULDER_MPS = 0.3
"""A trace is 'moving' when its shoulder travels faster than this on average (meta
``shoulder_path_m`` over the trace's duration): the motion-capture clips' walking, running and
dancing against their standing ones (docs/real_data.md; the one test, ``is_moving``, that the
tuning, the tail diagnosis and the torso experiment use)."""


def is_moving(shoulder_path_m: float, duration_s: float) -> bool:
    """Whether a trace is 'moving' (MOVING_SHOULDER_MPS): its shoulder's mean speed above 0.3 m/s."""
    return shoulder_path_m / max(float(duration_s), 1e-9) > MOVING_SHOULDER_MPS
TRACE_SELECTIONS = ("all", "moving", "still")
"""Which traces a tuning run fits and reports on (--traces): the selection is applied to every
setting's stored records before the folds, so the same cells serve every selection."""


def _mean(*xs: float) -> float:
    return float(sum(xs) / len(xs))


CRITERIA: dict[str, tuple[str, Callable[[Mapping[str, float]], float]]] = {
    "mean_median": ("mean of the median elbow and median wrist error",
                    lambda s: _mean(s["elbow_median_cm"], s["wrist_median_cm"])),
    "elbow_median": ("median elbow error", lambda s: s["elbow_median_cm"]),
    "wrist_median": ("median wrist error", lambda s: s["wrist_median_cm"]),
    "mean_p90": ("mean of the elbow and wrist 90th percentiles",
                 lambda s: _mean(s["elbow_p90_cm"], s["wrist_p90_cm"])),
    "mean_median_p90": ("mean of the elbow and wrist medians and 90th percentiles",
                        lambda s: _mean(s["elbow_median_cm"], s["wrist_median_cm"], s["elbow_p90_cm"],
                                        s["wrist_p90_cm"])),
}
"""Selection criteria (lower is better), each a function of a pooled summary (summarise())."""


@dataclass(frozen=True)
class TuneProtocol:
    """The knobs of the tuning protocol itself (the command's --folds, --criterion, --max-settings)."""

    folds: int = 0
    """Number of folds over users; 0 gives one fold per user (leave one user out). Users are
    dealt to folds by trace count, largest first, each to the fold with the fewest traces so far."""
    criterion: str = "mean_median"
    """What a setting is chosen by, on the training users' pooled steps (lower is better): one of
    CRITERIA. The default weighs elbow and wrist alike, since the watch tracks both."""
    max_settings: int = 16
    """The most settings (grid product plus the defaults) one estimator may have: every setting is
    one full pass over the dataset, so a larger grid is refused rather than left running."""
    traces: str = "all"
    """Which traces are fitted on and reported: 'all', or 'moving' / 'still' (the shoulder-speed
    test of MOVING_SHOULDER_MPS; the training users' moving traces choose, the held-out users'
    moving traces are scored). Every cell still runs over all traces (one pass serves every
    selection)."""

    def __post_init__(self):
        where = "tuning protocol"
        if not isinstance(self.folds, int) or isinstance(self.folds, bool) or self.folds < 0 or self.folds == 1:
            raise ConfigError(where, "folds", f"{self.folds!r} is not 0 or an integer >= 2",
                              "set --folds 0 (one fold per user) or a number of folds >= 2")
        if self.criterion not in CRITERIA:
            raise ConfigError(where, "criterion", f"{self.criterion!r} is not a criterion",
                              f"set --criterion to one of: {', '.join(CRITERIA)}")
        if not isinstance(self.max_settings, int) or isinstance(self.max_settings, bool) or self.max_settings < 1:
            raise ConfigError(where, "max_settings", f"{self.max_settings!r} is not an integer >= 1",
                              "set --max-settings to a positive integer")
        if self.traces not in TRACE_SELECTIONS:
            raise ConfigError(where, "traces", f"{self.traces!r} is not a trace selection",
                              f"set --traces to one of: {', '.join(TRACE_SELECTIONS)}")


# ---------------------------------------------------------------------------------------------
# Grids


@dataclass(frozen=True)
class KnobGrid:
    """One estimator's settings: the product of ``grid``'s value lists, then ``settings``."""

    label: str
    """The name in tables and of the tuned config (the grid file's name)."""
    estimator: str
    """The estimator config the settings start from (conf/estimator/NAME.yaml)."""
    grid: Mapping[str, tuple] = field(default_factory=dict)
    """knob -> the values to try; the settings are the product of these lists."""
    settings: tuple = ()
    """Explicit settings ({knob: value, ...}) tried besides the product."""
    source: str = ""
    """Where the grid came from (for error messages)."""

    def expand(self) -> list[dict[str, Any]]:
        """Every setting, in order: the product (first knob slowest), then the explicit ones."""
        out = []
        if self.grid:
            names = list(self.grid)
            for values in itertools.product(*(self.grid[n] for n in names)):
                out.append(dict(zip(names, values)))
        out += [dict(s) for s in self.settings]
        return out

    def with_axis(self, knob: str, values: Sequence[Any]) -> "KnobGrid":
        """This grid with one knob's value list replaced or added (--grid LABEL.KNOB=V1,V2)."""
        return dataclasses.replace(self, grid={**self.grid, knob: tuple(values)})


def grid_labels(tune_dir: Path = TUNE_DIR) -> list[str]:
    return sorted(p.stem for p in Path(tune_dir).glob("*.yaml"))


def load_grid(label: str, tune_dir: Path = TUNE_DIR) -> KnobGrid:
    """Read conf/tune/LABEL.yaml: ``estimator`` (default LABEL), ``grid`` and ``settings``."""
    import yaml

    path = Path(tune_dir) / f"{label}.yaml"
    where = f"tune grid '{label}' ({path.parent.name}/{path.name})"
    if not path.is_file():
        raise ConfigError(where, "file", "does not exist",
                          f"choose one of: {', '.join(grid_labels(tune_dir)) or '(none)'}, or write "
                          f"{path.parent.name}/{label}.yaml (see docs/tuning.md)")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(where, "yaml", f"cannot be parsed ({' '.join(str(exc).split())})",
                          "fix the file's yaml syntax") from None
    if not isinstance(data, dict):
        raise ConfigError(where, "file", "is not a mapping", "write estimator:, grid: and settings: keys")
    unknown = [k for k in data if k not in GRID_KEYS]
    if unknown:
        raise ConfigError(where, str(unknown[0]), "is not a key of a tune grid",
                          f"use one of: {', '.join(GRID_KEYS)}")
    grid = data.get("grid") or {}
    if not isinstance(grid, dict):
        raise ConfigError(where, "grid", "is not a mapping of knob: [values]",
                          "write grid: {KNOB: [V1, V2], ...}")
    axes = {}
    for knob, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(where, f"grid.{knob}", f"is {values!r}, not a non-empty list of values",
                              f"write {knob}: [V1, V2, ...]")
        axes[str(knob)] = tuple(values)
    settings = data.get("settings") or []
    if not isinstance(settings, list) or not all(isinstance(s, dict) for s in settings):
        raise ConfigError(where, "settings", "is not a list of mappings", "write settings: [{KNOB: V, ...}, ...]")
    estimator = data.get("estimator", label)
    if not isinstance(estimator, str):
        raise ConfigError(where, "estimator", f"is {estimator!r}, not a config name",
                          "name a file of conf/estimator/ (without .yaml)")
    return KnobGrid(label=label, estimator=estimator, grid=axes, settings=tuple(settings), source=where)


def parse_axis(text: str) -> tuple[str, str, list[Any]]:
    """'LABEL.KNOB=V1,V2' -> (label, knob, [values]); values are read as yaml scalars."""
    import yaml

    key, sep, values = text.partition("=")
    label, dot, knob = key.partition(".")
    if not sep or not dot or not label or not knob or not values:
        raise ConfigError("command line", "--grid", f"{text!r} is not LABEL.KNOB=V1,V2,...",
                          "write e.g. --grid smoother.sigma_accel=0.7,2,4")
    return label, knob, [yaml.safe_load(v) for v in values.split(",")]


# ---------------------------------------------------------------------------------------------
# Folds and pooled errors


def user_of(record: Mapping[str, Any], where: str = "dataset") -> Any:
    user = record.get("user")
    if user is None or (isinstance(user, str) and not user.strip()):
        raise DataError(where, f"trace '{record.get('trace_id')}' meta.user",
                        "is missing, so the traces cannot be split into folds over users",
                        "tune on a dataset whose traces carry a user (subject) id, or give them one "
                        "(meta.json 'user' for a recorded dataset)")
    return user


def output_suffix(traces: str = "all", criterion: str = "mean_median", tag: str = "") -> str:
    """The part of an output's name (tables, tuned-config folder) that says how it was tuned
    when that is not the default: '_moving', '_mean_median_p90', '_moving_mean_median_p90' or '',
    then '_TAG' for a run's own tag (--tag: e.g. another set of estimators on the same data).
    Runs under another protocol so never overwrite each other's tables or configs."""
    parts = [p for p, default in ((traces, "all"), (criterion, "mean_median"), (tag, "")) if p != default]
    return "".join(f"_{p}" for p in parts)


def trace_selected(meta: Mapping[str, Any], duration_s: float, selection: str, where: str = "dataset") -> bool:
    """Whether a trace (its meta and duration) is in a selection of TRACE_SELECTIONS."""
    if selection == "all":
        return True
    path = meta.get("shoulder_path_m")
    if not isinstance(path, (int, float)) or isinstance(path, bool) or not math.isfinite(path):
        raise DataError(where, f"trace '{meta.get('trace_id', '?')}' meta.shoulder_path_m",
                        f"is {path!r}, so the trace cannot be classed as moving or still",
                        "select moving or still traces only on a dataset whose traces carry the "
                        "shoulder's path length (the motion-capture clips do), or use --traces all")
    moving = is_moving(path, duration_s)
    return moving if selection == "moving" else not moving


def select_traces(docs: Sequence[Mapping[str, Any]], keep: set) -> list[dict]:
    """The documents with only the records of the trace ids in ``keep``."""
    return [{**d, "traces": [r for r in d["traces"] if r["trace_id"] in keep]} for d in docs]


def make_folds(trace_users: Sequence[Any], k: int = 0, where: str = "dataset") -> list[tuple[tuple, tuple]]:
    """(training users, held-out users) of each fold; ``trace_users``: the user of every trace.

    k = 0 (or the number of users): one fold per user, in sorted order. Otherwise the users are
    dealt, most traces first, each to the fold with the fewest traces so far (ties: lowest fold),
    so folds are balanced and the split does not depend on trace order. Every user is held out in
    exactly one fold and never trains that fold."""
    counts: dict[Any, int] = {}
    for u in trace_users:
        counts[u] = counts.get(u, 0) + 1
    users = sorted(counts, key=str)
    if len(users) < 2:
        raise DataError(where, "meta.user", f"has {len(users)} user{'s' if len(users) != 1 else ''} "
                        f"({', '.join(map(str, users)) or 'none'}), so no user can be held out",
                        "tune on a dataset with at least two users (e.g. more subjects)")
    if k == 0 or k == len(users):
        return [(tuple(u for u in users if u != held), (held,)) for held in users]
    if k > len(users):
        raise ConfigError("tuning protocol", "folds", f"asks for {k} folds but the dataset has "
                          f"{len(users)} users", f"set --folds to at most {len(users)} (or 0: one per user)")
    folds: list[list] = [[] for _ in range(k)]
    load = [0] * k
    for u in sorted(users, key=lambda u: (-counts[u], str(u))):
        i = min(range(k), key=lambda j: (load[j], j))
        folds[i].append(u)
        load[i] += counts[u]
    return [(tuple(u for u in users if u not in f), tuple(sorted(f, key=str))) for f in folds]


def _record_quantiles(record: Mapping[str, Any], joint: str) -> tuple[np.ndarray, np.ndarray] | None:
    eq = record.get("error_quantiles") or {}
    x = np.asarray([np.nan if v is None else v for v in eq.get(f"{joint}_cm", [])], dtype=float)
    q = np.asarray(eq.get("q", []), dtype=float)
    if x.size == 0 or x.size != q.size or not np.all(np.isfinite(x)):
        return None
    return q, x


def reconstructed_steps(records: Sequence[Mapping[str, Any]], joint: str) -> np.ndarray:
    """Stand-ins for the per-step errors of ``records`` (per-trace records of a result document).

    A record stores its errors' quantile function (numpy's linear one) at 21 levels and its number
    of scored steps n. That function passes through the k-th smallest error at level k / (n - 1),
    so the k-th error is read back there, by linear interpolation between the stored levels: exact
    where a stored level falls on k / (n - 1) (every level for n - 1 dividing 20, e.g. n = 5, 11,
    21), and for the minimum, the median (odd n) and the maximum always."""
    out = []
    for r in records:
        qx = _record_quantiles(r, joint)
        if qx is None:
            continue
        n = int(r.get("n_scored") or r.get("n_steps") or 0)
        if n <= 0:
            continue
        q, x = qx
        out.append(np.interp(np.linspace(0.0, 1.0, n) if n > 1 else np.array([0.5]), q, x))
    return np.concatenate(out) if out else np.empty(0)


def pooled_quantiles(records: Sequence[Mapping[str, Any]], joint: str, qs: Sequence[float]) -> np.ndarray:
    """Quantiles ``qs`` of the errors pooled over every step of ``records``, computed as the
    runner pools a cell's steps (np.quantile of the concatenated errors), on the steps that
    reconstructed_steps reads back from the stored quantiles."""
    steps = reconstructed_steps(records, joint)
    qs = np.asarray(qs, dtype=float)
    if steps.size == 0:
        return np.full(qs.shape, np.nan)
    return np.quantile(steps, qs)


def summarise(records: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Pooled median and p90 of elbow and wrist error (cm) over the records' steps."""
    out: dict[str, float] = {"n_traces": float(len(records)),
                             "n_steps": float(sum(int(r.get("n_scored") or r.get("n_steps") or 0) for r in records))}
    for joint in JOINTS:
        med, p90 = pooled_quantiles(records, joint, [QUANTILE_OF["median"], QUANTILE_OF["p90"]])
        out[f"{joint}_median_cm"] = float(med)
        out[f"{joint}_p90_cm"] = float(p90)
    return out


def criterion_value(summary: Mapping[str, float], criterion: str) -> float:
    value = CRITERIA[criterion][1](summary)
    return float(value) if math.isfinite(value) else math.inf


# ---------------------------------------------------------------------------------------------
# Cross-validation over stored documents


@dataclass(frozen=True)
class FoldChoice:
    fold: int
    train_users: tuple
    test_users: tuple
    setting: int
    """Index of the chosen setting (0 is the defaults)."""
    train_criterion: float
    """The chosen setting's criterion on the training users."""
    default_train_criterion: float
    test: dict
    """The chosen setting's pooled errors on this fold's held-out users (summarise())."""
    train_criteria: tuple = ()
    """Every setting's criterion on the training users, in the order of the settings (what the
    choice was made from; the leakage tests compare it across runs)."""


@dataclass(frozen=True)
class TuneOutcome:
    """The cross-validation of one estimator's settings."""

    label: str
    settings: list
    """The knobs each setting sets ({} for the defaults, always first)."""
    folds: list
    """FoldChoice per fold."""
    held_out: dict
    """Pooled errors of every user's traces at the setting its fold chose (summarise())."""
    default: dict
    """Pooled errors of the defaults on the same users."""
    all_users: list
    """Pooled errors of each setting over all users."""
    chosen_all: int
    """The setting chosen on all users (written as the tuned config)."""
    criterion: str


def records_by_user(label: str, docs: Sequence[Mapping[str, Any]]):
    """``records(i, users)``: the trace records of ``docs[i]`` (one result document per setting)
    whose user is in ``users``, in the users' order; a record without a user is refused."""
    by_user: list[dict] = [{} for _ in docs]
    for i, doc in enumerate(docs):
        for r in doc["traces"]:
            by_user[i].setdefault(user_of(r, f"estimator '{label}'"), []).append(r)

    def records(i: int, users) -> list:
        return [r for u in users for r in by_user[i].get(u, [])]

    return records


def cross_validate(label: str, settings: Sequence[Mapping[str, Any]], docs: Sequence[Mapping[str, Any]],
                   folds: Sequence[tuple[tuple, tuple]], criterion: str) -> TuneOutcome:
    """Choose a setting per fold on the training users and score it on the held-out ones.

    ``docs[i]`` is the result document of ``settings[i]`` (index 0: the defaults). Ties go to the
    lower index, so the defaults win a tie."""
    if len(settings) != len(docs) or not docs:
        raise ValueError("one document per setting, at least one")
    records = records_by_user(label, docs)

    choices, test_records = [], []
    for f, (train, test) in enumerate(folds):
        scores = [criterion_value(summarise(records(i, train)), criterion) for i in range(len(docs))]
        best = int(np.argmin(scores))  # first minimum: the defaults win a tie
        held = records(best, test)
        test_records += held
        choices.append(FoldChoice(fold=f, train_users=tuple(train), test_users=tuple(test), setting=best,
                                  train_criterion=scores[best], default_train_criterion=scores[0],
                                  test=summarise(held), train_criteria=tuple(scores)))
    users = sorted({u for _, test in folds for u in test}, key=str)
    all_users = [summarise(records(i, users)) for i in range(len(docs))]
    chosen_all = int(np.argmin([criterion_value(s, criterion) for s in all_users]))
    return TuneOutcome(label=label, settings=[dict(s) for s in settings], folds=choices,
                       held_out=summarise(test_records), default=all_users[0], all_users=all_users,
                       chosen_all=chosen_all, criterion=criterion)


# ---------------------------------------------------------------------------------------------
# Building the cells


# ---------------------------------------------------------------------------------------------
# Outputs


def _fmt(v: float) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.2f}"


def four(s: Mapping[str, float]) -> str:
    """A summary's four errors as the tables write them: elbow median / p90, wrist median / p90."""
    return f"{_fmt(s[ERROR_COLS[0]])} / {_fmt(s[ERROR_COLS[1]])}, {_fmt(s[ERROR_COLS[2]])} / {_fmt(s[ERROR_COLS[3]])}"


def fold_test_text(test_users: Sequence[Any]) -> str:
    """The held-out users of a fold as the folds table writes them (and the prior protocols
    compare them)."""
    return " ".join(map(str, test_users))


def knobs_text(setting: Mapping[str, Any]) -> str:
    return "defaults" if not setting else ", ".join(f"{k}={v}" for k, v in setting.items())


def outcome_rows(outcomes: Sequence[TuneOutcome]) -> list[dict]:
    """One row per (estimator, tuned|default): the csv of the main table."""
    rows = []
    for o in outcomes:
        for kind, s in (("default", o.default), ("tuned_held_out", o.held_out)):
            rows.append({"estimator": o.label, "kind": kind, "n_settings": len(o.settings),
                         "n_traces": int(s["n_traces"]), **{f"{j}_{st}_cm": s[f"{j}_{st}_cm"]
                                                            for j in JOINTS for st in STATS},
                         "criterion": o.criterion, "criterion_value": criterion_value(s, o.criterion),
                         "chosen_per_fold": " | ".join(knobs_text(o.settings[f.setting]) for f in o.folds),
                         "chosen_all_users": knobs_text(o.settings[o.chosen_all])})
    return rows


def fold_rows(outcomes: Sequence[TuneOutcome]) -> list[dict]:
    rows = []
    for o in outcomes:
        for f in o.folds:
            rows.append({"estimator": o.label, "fold": f.fold, "test_users": fold_test_text(f.test_users),
                         "chosen": knobs_text(o.settings[f.setting]), "train_criterion": f.train_criterion,
                         "default_train_criterion": f.default_train_criterion,
                         **{f"test_{j}_{st}_cm": f.test[f"{j}_{st}_cm"] for j in JOINTS for st in STATS}})
    return rows


def markdown(outcomes: Sequence[TuneOutcome], title: str, command: str, n_users: int, n_folds: int) -> str:
    crit = outcomes[0].criterion if outcomes else "mean_median"
    lines = [f"# {title}", "", f"`{command}`", "",
             f"{n_folds} folds over {n_users} users; each estimator's setting chosen per fold by "
             f"`{crit}` ({CRITERIA[crit][0]}) on the training users' pooled steps; errors in cm, pooled "
             "over every step of the held-out users (each user scored at the setting of the fold that "
             "held it out), beside the defaults on the same users. Pooled from the stored per-trace "
             "quantiles (docs/tuning.md).", "",
             "| estimator | settings | default elbow median / p90 | default wrist median / p90 | "
             "tuned elbow median / p90 (held out) | tuned wrist median / p90 (held out) | "
             "tuned vs tuned centroid (elbow median, p90; wrist median, p90) | chosen on all users |",
             "|---|---:|---|---|---|---|---|---|"]
    centroid = next((o for o in outcomes if o.label == CENTROID), None)

    def versus(o: TuneOutcome) -> str:
        if centroid is None or o is centroid:
            return "-"
        parts = []
        for joint in JOINTS:
            parts.append(", ".join(f"{100 * (o.held_out[f'{joint}_{st}_cm'] / centroid.held_out[f'{joint}_{st}_cm'] - 1):+.0f}%"
                                   for st in STATS))
        return "; ".join(parts)

    for o in sorted(outcomes, key=lambda o: criterion_value(o.held_out, o.criterion)):
        d, h = o.default, o.held_out
        lines.append(f"| {o.label} | {len(o.settings)} | {_fmt(d['elbow_median_cm'])} / {_fmt(d['elbow_p90_cm'])} | "
                     f"{_fmt(d['wrist_median_cm'])} / {_fmt(d['wrist_p90_cm'])} | "
                     f"**{_fmt(h['elbow_median_cm'])}** / {_fmt(h['elbow_p90_cm'])} | "
                     f"**{_fmt(h['wrist_median_cm'])}** / {_fmt(h['wrist_p90_cm'])} | {versus(o)} | "
                     f"{knobs_text(o.settings[o.chosen_all])} |")
    lines += ["", "The setting each fold chose on its training users, the training criterion at it and at "
              "the defaults, and the held-out users' errors at it:", "",
              "| estimator | held-out users | chosen | training criterion, chosen / defaults | "
              "held-out elbow median / p90 | held-out wrist median / p90 |", "|---|---|---|---|---|---|"]
    for o in outcomes:
        for f in o.folds:
            lines.append(f"| {o.label} | {' '.join(map(str, f.test_users))} | {knobs_text(o.settings[f.setting])} | "
                         f"{_fmt(f.train_criterion)} / {_fmt(f.default_train_criterion)} | "
                         f"{_fmt(f.test['elbow_median_cm'])} / {_fmt(f.test['elbow_p90_cm'])} | "
                         f"{_fmt(f.test['wrist_median_cm'])} / {_fmt(f.test['wrist_p90_cm'])} |")
    lines += ["", "Every setting over all users (pooled; elbow / wrist median, then the criterion):", "",
              "| estimator | setting | elbow median / p90 | wrist median / p90 | criterion |", "|---|---|---|---|---:|"]
    for o in outcomes:
        for i, s in enumerate(o.all_users):
            mark = " (chosen)" if i == o.chosen_all else ""
            lines.append(f"| {o.label} | {knobs_text(o.settings[i])}{mark} | {_fmt(s['elbow_median_cm'])} / "
                         f"{_fmt(s['elbow_p90_cm'])} | {_fmt(s['wrist_median_cm'])} / {_fmt(s['wrist_p90_cm'])} | "
                         f"{_fmt(criterion_value(s, o.criterion))} |")
    return "\n".join(lines) + "\n"


def _yaml_value(v: Any) -> str:
    import yaml

    return yaml.safe_dump(v, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()


def tuned_config_text(estimator_config: Mapping[str, Any], setting: Mapping[str, Any], label: str,
                      dataset: str, orientation: str, command: str, summary: Mapping[str, float],
                      criterion: str, n_users: int, n_settings: int, estimator_name: str,
                      traces: str = "all", tag: str = "") -> str:
    """An ordinary estimator config: ``_target_`` and the knobs that differ from the class, each
    with its reason, the command that made it in the header."""
    suffix = output_suffix(traces, criterion, tag)
    scope = f"all {n_users} users'" if traces == "all" else f"the {traces} traces of the {n_users} users'"
    lines = [f"# {label} tuned on {dataset} with orientation={orientation}: the setting of conf/tune/{label}.yaml",
             f"# ({n_settings} settings, from conf/estimator/{estimator_name}.yaml) with the lowest {criterion}",
             f"# ({CRITERIA[criterion][0]}) over {scope} pooled steps: elbow median "
             f"{_fmt(summary['elbow_median_cm'])} / p90 {_fmt(summary['elbow_p90_cm'])} cm, wrist median "
             f"{_fmt(summary['wrist_median_cm'])} / p90 {_fmt(summary['wrist_p90_cm'])} cm (in-sample).",
             f"# The cross-validated (held-out users) errors: results/tables/tune_{_slug(dataset)}_{_slug(orientation)}"
             f"{suffix}.md",
             "# Made by (docs/tuning.md):",
             f"#   {command}",
             "# Use:",
             f"#   armtrak-bench estimator=tuned/{_slug(dataset)}_{_slug(orientation)}{suffix}/{label} dataset={dataset} "
             f"orientation={orientation}",
             f"_target_: {estimator_config['_target_']}"]
    lines += _differing_lines(estimator_config, setting, f"tuned on {dataset}/{orientation}", estimator_name)
    return "\n".join(lines) + "\n"


def _differing_lines(estimator_config: Mapping[str, Any], setting: Mapping[str, Any],
                     why_set: "str | Callable[[str], str]", estimator_name: str) -> list[str]:
    """'knob: value   # differs: why' for every knob of config + setting that differs from the class."""
    from armtrak_bench import registry

    cls = registry.resolve_target(estimator_config["_target_"], f"config of '{estimator_name}'", "estimator")
    defaults = registry.class_defaults(cls)
    lines = []
    for k, v in {**estimator_config, **setting}.items():
        if k == "_target_" or (k in defaults and _same(v, defaults[k])):
            continue
        why = (why_set(k) if callable(why_set) else why_set) if k in setting else f"as conf/estimator/{estimator_name}.yaml"
        lines.append(f"{k}: {_yaml_value(v)}   # differs: {why}")
    return lines


def prior_config_text(estimator_config: Mapping[str, Any], setting: Mapping[str, Any], label: str,
                      no_prior: "NoPriorRun", command: str, table_stem: str, folder: str,
                      estimator_name: str) -> str:
    """An ordinary estimator config for a run with prior=leave_one_user_out: the knobs the run
    without a prior chose on all users, plus the prior's fixed weight where the estimator has one."""
    lines = [f"# {label} with a posture prior on {no_prior.dataset}, orientation={no_prior.orientation}: the knobs the",
             f"# run without a prior chose on all users ({no_prior.folds_csv.name}, criterion {no_prior.criterion}),",
             "# with the prior's weight fixed in advance (nothing chosen on a result with a prior).",
             "# It needs prior=leave_one_user_out (each user's prior fitted on the other users).",
             f"# The held-out errors: results/tables/{table_stem}.md",
             "# Made by (docs/tuning.md):",
             f"#   {command}",
             "# Use:",
             f"#   armtrak-bench estimator=tuned/{folder}/{label} dataset={no_prior.dataset} "
             f"orientation={no_prior.orientation} prior=leave_one_user_out",
             f"_target_: {estimator_config['_target_']}"]
    where = f"{no_prior.dataset}/{no_prior.orientation}"
    lines += _differing_lines(estimator_config, setting,
                              lambda k: "the prior's weight, fixed in advance" if k == "prior_weight"
                              else f"chosen without a prior on all users of {where}", estimator_name)
    return "\n".join(lines) + "\n"


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _slug(s: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", str(s))


# ---------------------------------------------------------------------------------------------
# The whole run


# ---------------------------------------------------------------------------------------------
# The targets of issue 14


TARGET_BELOW_CENTROID = {"all": 0.15, "moving": 0.10, "still": 0.15}
"""Issue 14: the best probabilistic estimator at least this far below the tuned centroid, at the
median and the p90 of the elbow and of the wrist, held-out users (15 %; 10 % on the moving mocap
clips on their own)."""


def _target_rows(path: str | Path):
    """(the table, its tuned centroid row, its best probabilistic row, the four relative
    differences, the target, whether each difference reaches it) of one tune_*.csv table."""
    import pandas as pd

    cols = ERROR_COLS
    df = pd.read_csv(path)
    where = f"tuning table {Path(path).name}"
    if not {"dataset", "orientation", "traces", "estimator", "kind", *cols} <= set(df.columns):
        raise DataError(where, "columns", "lack dataset / orientation / traces (written before they were added) "
                        "or the error columns", "re-run the tuning command that made it (its cells are reused)")
    held = df[df["kind"] == "tuned_held_out"]
    centroid = held[held["estimator"] == CENTROID]
    others = held[held["estimator"] != CENTROID]
    if centroid.empty or others.empty:
        raise DataError(where, "estimator", "has no probabilistic estimator" if others.empty
                        else f"has no centroid ('{CENTROID}')",
                        f"tune {CENTROID} and a probabilistic estimator in the same run")
    c = centroid.iloc[0]
    best = others.loc[others["criterion_value"].idxmin()]
    rel = [best[k] / c[k] - 1.0 for k in cols]
    need = TARGET_BELOW_CENTROID.get(str(c["traces"]), 0.15)
    reached = [r <= -need + 1e-9 for r in rel]  # 1e-9: 9 / 10 - 1 is 10 % below in decimal, not in binary
    return df, c, best, rel, need, reached


def _verdict(reached: Sequence[bool]) -> str:
    return "**met**" if all(reached) else f"no ({sum(reached)} of 4)"


def target_table(csv_paths: Sequence[str | Path]) -> str:
    """One row per tune_*.csv table: the tuned centroid's and the best probabilistic estimator's
    held-out errors, the four relative differences, and whether issue 14's target is met.

    'Best' is the non-centroid estimator with the lowest held-out criterion (the run's own
    criterion): a choice among a few estimator families, each already cross-validated."""
    lines = ["| data | orientation | traces | criterion | tuned centroid: elbow median / p90, wrist median / p90 | "
             "best probabilistic (held out) | elbow median / p90, wrist median / p90 | vs centroid: elbow median, "
             "p90; wrist median, p90 | target | met |", "|---|---|---|---|---|---|---|---|---|---|"]
    cols = ERROR_COLS
    for path in csv_paths:
        _, c, best, rel, need, reached = _target_rows(path)
        lines.append(f"| {c['dataset']} | {c['orientation']} | {c['traces']} | {c['criterion']} | "
                     f"{four(c)} | "
                     f"{best['estimator']} ({best['chosen_all_users']}) | "
                     f"{four(best)} | "
                     + ", ".join(f"{100 * r:+.1f}%" for r in rel[:2]) + "; "
                     + ", ".join(f"{100 * r:+.1f}%" for r in rel[2:]) + f" | -{100 * need:.0f}% | "
                     + _verdict(reached) + " |")
    return "\n".join(lines) + "\n"


def defaults_beside_tuned(csv_paths: Sequence[str | Path]) -> str:
    """The README's real-data table: per tune_*.csv table, the centroid and the best probabilistic
    estimator (as in ``target_table``) at their conf/estimator defaults and at their
    cross-validated knobs (held-out users), elbow median / p90 in cm."""
    lines = ["| data | orientation | clips | centroid: defaults | centroid: tuned | best probabilistic | "
             "its defaults | tuned (held out) | target |", "|---|---|---|---|---|---|---|---|---|"]
    for path in csv_paths:
        df, ct, best, _, _, reached = _target_rows(path)

        def default_of(est: str):
            sel = df[(df["estimator"] == est) & (df["kind"] == "default")]
            if sel.empty:
                raise DataError(f"tuning table {Path(path).name}", "estimator", f"has no 'default' row for '{est}'",
                                "re-run the tuning command that made it (its cells are reused)")
            return sel.iloc[0]

        def cell(r) -> str:
            return f"{_fmt(r['elbow_median_cm'])} / {_fmt(r['elbow_p90_cm'])}"

        lines.append(f"| {ct['dataset']} | {ct['orientation']} | {ct['traces']} | {cell(default_of(CENTROID))} | "
                     f"{cell(ct)} | {best['estimator']} | {cell(default_of(best['estimator']))} | "
                     f"**{cell(best)}** | {_verdict(reached)} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# Posture priors, held out (docs/tuning.md, "Posture priors on real data (held out)")
#
# With prior=leave_one_user_out the runner fits the prior of user u's traces on every other user.
# Choosing knobs on cells run that way would leak: in the fold that holds out user h, the
# training users' scores (which choose h's knobs) come from priors fitted on h's truth. The
# protocol here has no prior-dependent selection at all: each fold's knobs are the ones that fold
# chose in a run WITHOUT a prior (its ``tune_*_folds.csv``: chosen on the training users, no
# prior anywhere), the prior is added at a weight fixed in advance (``prior_weight`` 1, the
# Bayesian weight, for the estimators that have the knob; the centroid weighs its cloud by the
# prior density, i.e. at weight 1, always), and each held-out user is scored with the prior
# fitted on the other users only. Nothing of a held-out user's truth enters its own prior or the
# choice of its knobs (tests/unit/test_tuning_priors.py perturbs it and checks both).

NO_PRIOR_KINDS = ("tuned_held_out", "default")


def parse_knobs_text(text: str, where: str = "tuning table") -> dict[str, Any]:
    """The inverse of knobs_text: 'defaults' -> {}, 'k=v, k2=v2' -> {k: v, k2: v2} with each value
    read as yaml. Refused unless the result renders back to the same text (a value holding ', '
    or '=' could not be read back safely)."""
    import yaml

    text = str(text).strip()
    if text == "defaults":
        return {}
    out: dict[str, Any] = {}
    for part in text.split(", "):
        knob, sep, value = part.partition("=")
        if not sep or not knob:
            raise DataError(where, "chosen", f"{text!r} is not 'defaults' or 'KNOB=V, ...'",
                            "use a folds table written by the tuning command")
        try:
            out[knob] = yaml.safe_load(value)
        except yaml.YAMLError:
            out[knob] = value  # a string yaml cannot read ('['): knobs_text writes it as it is
    if knobs_text(out) != text:
        raise DataError(where, "chosen", f"{text!r} does not read back to the same knobs ({knobs_text(out)!r})",
                        "use a folds table written by the tuning command, whose knob values are scalars")
    return out


@dataclass(frozen=True)
class NoPriorRun:
    """What the prior protocol reads of a finished tuning run without a prior: each estimator's
    choice per fold (its ``_folds.csv``) and its held-out rows (the main csv)."""

    folds_csv: Path
    dataset: str
    orientation: str
    traces: str
    criterion: str
    command: str
    """The command of the run without a prior, as its table records it."""
    fold_tests: dict
    """label -> per fold, the held-out users as the folds table writes them. Every dict of a
    NoPriorRun has the same labels, at least one (read_no_prior_run refuses tables that differ)."""
    fold_settings: dict
    """label -> per fold, the knobs chosen on that fold's training users (without a prior)."""
    fold_held_out: dict
    """label -> per fold, the held-out users' errors at that choice, without a prior."""
    held_out: dict
    """label -> the pooled held-out errors without a prior (summary keys of summarise())."""
    chosen_all: dict
    """label -> the knobs chosen on all users without a prior (its tuned config)."""

    @property
    def stem(self) -> str:
        """The run's table name (tune_..., its folds table without ``_folds.csv``)."""
        return self.folds_csv.name.removesuffix("_folds.csv")


def _run_prior(main) -> str:
    """The prior mode a tuning run's main table says its cells ran with: its ``prior`` column
    (written since that column exists; a prior table's is 'leave_one_user_out'), or, in a table
    written before it (the committed ``tune_*.csv`` without a prior column), the ``prior=``
    override of its recorded command ('none' without one: the config's default). A table with
    neither column is refused by read_no_prior_run's column check."""
    import shlex

    if "prior" in main.columns:
        return str(main["prior"].iloc[0])
    prior = "none"
    for word in shlex.split(str(main["command"].iloc[0])):
        key, _, value = word.partition("=")
        if key.lstrip("+~") == "prior":
            prior = value
    return prior


def read_no_prior_run(folds_csv: str | Path) -> NoPriorRun:
    """Read a tuning run's ``tune_*_folds.csv`` and its main ``tune_*.csv`` (same stem), refused
    unless the run's cells ran without a prior (_run_prior)."""
    import pandas as pd

    folds_csv = Path(folds_csv)
    where = f"tuning table {folds_csv.name}"
    if not folds_csv.name.endswith("_folds.csv") or not folds_csv.is_file():
        raise DataError(where, "file", "is not an existing tune_*_folds.csv",
                        "pass the _folds.csv a tuning run without a prior wrote (results/tables/)")
    main_csv = folds_csv.with_name(folds_csv.name.removesuffix("_folds.csv") + ".csv")  # (NoPriorRun.stem)
    if not main_csv.is_file():
        raise DataError(where, "main table", f"{main_csv.name} is missing beside it",
                        "keep the main csv the same run wrote next to its folds table")
    folds_df, main = pd.read_csv(folds_csv), pd.read_csv(main_csv)
    need = {"dataset", "orientation", "traces", "command", "criterion", "estimator", "kind", "chosen_all_users"}
    if not need <= set(main.columns):
        raise DataError(f"tuning table {main_csv.name}", "columns", f"lack {sorted(need - set(main.columns))}",
                        "re-run the tuning command that made it (its cells are reused)")
    context = main.iloc[0]
    command = str(context["command"])
    prior = _run_prior(main)
    if prior != "none":
        raise DataError(where, "prior", f"is {prior}: its knobs were chosen on scores with priors fitted on the "
                        "held-out users' truth", "pass the folds table of a run without a prior")
    held = main[main["kind"] == "tuned_held_out"]
    in_folds, in_main = sorted(map(str, set(folds_df["estimator"]))), sorted(map(str, set(held["estimator"])))
    if not in_folds or in_folds != in_main:
        raise DataError(where, "estimator", f"names {in_folds or 'no estimator'}, and the held-out rows of "
                        f"{main_csv.name} name {in_main}: not the two tables of one run",
                        "pass the folds table that the tuning run wrote together with its main table")
    cols = ERROR_COLS
    fold_tests, fold_settings, fold_held = {}, {}, {}
    for label, rows in folds_df.groupby("estimator", sort=False):
        rows = rows.sort_values("fold")
        fold_tests[label] = [str(t) for t in rows["test_users"]]
        fold_settings[label] = [parse_knobs_text(c, where) for c in rows["chosen"]]
        fold_held[label] = [{c: float(r[f"test_{c}"]) for c in cols} for _, r in rows.iterrows()]
    return NoPriorRun(folds_csv=folds_csv, dataset=str(context["dataset"]), orientation=str(context["orientation"]),
                      traces=str(context["traces"]), criterion=str(context["criterion"]), command=command,
                      fold_tests=fold_tests, fold_settings=fold_settings, fold_held_out=fold_held,
                      held_out={str(r["estimator"]): {c: float(r[c]) for c in cols} for _, r in held.iterrows()},
                      chosen_all={str(r["estimator"]): parse_knobs_text(r["chosen_all_users"], where)
                                  for _, r in held.iterrows()})


@dataclass(frozen=True)
class PriorOutcome:
    """One estimator with the prior, at the knobs each fold chose without it."""

    label: str
    settings: list
    """The distinct knobs the folds chose (without a prior), each run with the prior; with
    ``prior_weight`` added for the estimators that have it."""
    fold_setting: list
    """Per fold, the index into settings."""
    folds: list
    """FoldChoice per fold (``test``: the held-out users' errors with the prior; no training
    criterion: nothing is chosen here)."""
    held_out: dict
    """Pooled errors of every held-out user with the prior (summarise())."""
    all_users: list
    """Each setting with the prior over all users (each user's prior fitted on the others)."""
    criterion: str


def held_out_with_prior(label: str, settings: Sequence[Mapping[str, Any]], docs: Sequence[Mapping[str, Any]],
                        folds: Sequence[tuple[tuple, tuple]], fold_setting: Sequence[int],
                        criterion: str) -> PriorOutcome:
    """Score each fold's held-out users on ``docs[fold_setting[f]]`` (cells run with
    prior=leave_one_user_out, so each user's records come from a prior fitted on the others) and
    pool them. ``fold_setting`` was fixed before any of these documents were read."""
    if len(settings) != len(docs) or len(fold_setting) != len(folds):
        raise ValueError("one document per setting and one setting per fold")
    records = records_by_user(label, docs)

    choices, test_records = [], []
    nan = float("nan")
    for f, (train, test) in enumerate(folds):
        held = records(fold_setting[f], test)
        test_records += held
        choices.append(FoldChoice(fold=f, train_users=tuple(train), test_users=tuple(test), setting=fold_setting[f],
                                  train_criterion=nan, default_train_criterion=nan, test=summarise(held)))
    users = sorted({u for _, test in folds for u in test}, key=str)
    return PriorOutcome(label=label, settings=[dict(s) for s in settings], fold_setting=list(fold_setting),
                        folds=choices, held_out=summarise(test_records),
                        all_users=[summarise(records(i, users)) for i in range(len(docs))], criterion=criterion)


def _rel(a: float, b: float) -> str:
    return "-" if not (math.isfinite(a) and math.isfinite(b) and b) else f"{100 * (a / b - 1):+.1f}%"


def prior_rows(outcomes: Sequence[PriorOutcome], no_prior: NoPriorRun) -> list[dict]:
    """The csv of a prior table: per estimator, 'tuned_held_out' (with the prior; what --summary
    reads) and 'no_prior_held_out' (the run without a prior, copied)."""
    cols = ERROR_COLS
    rows = []
    for o in outcomes:
        per_fold = " | ".join(knobs_text(o.settings[i]) for i in o.fold_setting)
        counts = [(i, o.fold_setting.count(i)) for i in sorted(set(o.fold_setting), key=o.fold_setting.index)]
        summary = "; ".join(f"{knobs_text(o.settings[i])} ({n} of {len(o.fold_setting)} folds)" for i, n in counts)
        rows.append({"estimator": o.label, "kind": "tuned_held_out", "n_settings": len(o.settings),
                     "n_traces": int(o.held_out["n_traces"]), **{c: o.held_out[c] for c in cols},
                     "criterion": o.criterion, "criterion_value": criterion_value(o.held_out, o.criterion),
                     "chosen_per_fold": per_fold, "chosen_all_users": "with the prior, per fold: " + summary})
        s = no_prior.held_out[o.label]
        rows.append({"estimator": o.label, "kind": "no_prior_held_out", "n_settings": len(o.settings),
                     "n_traces": int(o.held_out["n_traces"]), **s, "criterion": o.criterion,
                     "criterion_value": criterion_value(s, o.criterion),
                     "chosen_per_fold": " | ".join(knobs_text(x) for x in no_prior.fold_settings[o.label]),
                     "chosen_all_users": knobs_text(no_prior.chosen_all[o.label])})
    return rows


def prior_fold_rows(outcomes: Sequence[PriorOutcome], no_prior: NoPriorRun) -> list[dict]:
    rows = []
    for o in outcomes:
        for f in o.folds:
            before = no_prior.fold_held_out[o.label][f.fold]
            rows.append({"estimator": o.label, "fold": f.fold, "test_users": fold_test_text(f.test_users),
                         "chosen": knobs_text(o.settings[f.setting]),
                         **{f"test_{c}": f.test[c] for c in ERROR_COLS},
                         **{f"no_prior_test_{c}": before[c] for c in ERROR_COLS}})
    return rows


def prior_markdown(outcomes: Sequence[PriorOutcome], no_prior: NoPriorRun, title: str, command: str,
                   n_users: int, prior_weight: float) -> str:
    """The prior table: with / without the prior per estimator, against the centroid with the
    same prior, then per held-out user, then every setting with the prior over all users."""
    cols = ERROR_COLS
    lines = [f"# {title}", "", f"`{command}`", "",
             f"Protocol (docs/tuning.md, \"Posture priors on real data (held out)\"): {len(outcomes[0].folds)} "
             f"folds over {n_users} users, as in the run without a prior whose choices are used "
             f"(`{no_prior.folds_csv.name}`, criterion `{no_prior.criterion}`); each fold's knobs are the ones that "
             "fold chose without a prior, the prior is added at a weight fixed in advance "
             f"(prior_weight {prior_weight:g} where the estimator has the knob; the centroid weighs its cloud by "
             "the prior's density), and each held-out user is scored with the prior fitted on the other users "
             "(prior=leave_one_user_out). Nothing is chosen on a result with a prior. Errors in cm, pooled over "
             "the held-out users' steps.", "",
             "| estimator | no prior: elbow median / p90, wrist median / p90 | with the prior | change | "
             f"with the prior vs the centroid with the prior ({CENTROID}) | vs the centroid without a prior | "
             "knobs per fold (chosen without a prior) |",
             "|---|---|---|---|---|---|---|"]
    centroid = next((o for o in outcomes if o.label == CENTROID), None)
    plain = no_prior.held_out.get(CENTROID)

    def rel4(a: Mapping[str, float], b: Mapping[str, float]) -> str:
        r = [_rel(a[c], b[c]) for c in cols]
        return f"{r[0]}, {r[1]}; {r[2]}, {r[3]}"

    for o in sorted(outcomes, key=lambda o: criterion_value(o.held_out, o.criterion)):
        before = no_prior.held_out[o.label]
        vs = "-" if centroid is None or o is centroid else rel4(o.held_out, centroid.held_out)
        knobs = sorted({knobs_text(o.settings[i]) for i in o.fold_setting})
        vs_plain = "-" if plain is None else rel4(o.held_out, plain)
        lines.append(f"| {o.label} | {four(before)} | **{four(o.held_out)}** | "
                     f"{rel4(o.held_out, before)} | {vs} | {vs_plain} | {'; '.join(knobs)} |")
    lines += ["", "Per held-out user (its fold's knobs; its prior fitted on the other users):", "",
              "| estimator | held-out users | knobs | no prior: elbow median / p90, wrist median / p90 | with the prior |",
              "|---|---|---|---|---|"]
    for o in outcomes:
        for f in o.folds:
            before = no_prior.fold_held_out[o.label][f.fold]
            lines.append(f"| {o.label} | {fold_test_text(f.test_users)} | {knobs_text(o.settings[f.setting])} | "
                         f"{four(before)} | {four(f.test)} |")
    lines += ["", "Each setting with the prior over all users (each user's prior fitted on the others; in-sample "
              "for the knobs, shown for the shape):", "",
              "| estimator | setting | elbow median / p90, wrist median / p90 | criterion |", "|---|---|---|---:|"]
    for o in outcomes:
        for i, s in enumerate(o.all_users):
            lines.append(f"| {o.label} | {knobs_text(o.settings[i])} | {four(s)} | {_fmt(criterion_value(s, o.criterion))} |")
    return "\n".join(lines) + "\n"


def nested_prior_markdown(result: Mapping[str, Mapping[str, Any]], no_prior: NoPriorRun,
                          command: str) -> str:
    """The nested prior table (docs/tuning.md, "Nested: the prior chosen per fold"): per estimator
    the held-out errors without a prior and with the option each fold chose, against the centroid
    chosen the same way, then per fold the option, every option's training criterion and the
    held-out errors. ``result``: what commands.tuning.nested_prior returns (its options' .text()
    names them)."""
    cols = ERROR_COLS
    lines = [f"# Posture priors chosen per fold (nested), held out: {no_prior.dataset}, orientation="
             f"{no_prior.orientation}, traces {no_prior.traces}", "", f"`{command}`", "",
             "Each fold's knobs: its choice without a prior (`" + no_prior.folds_csv.name + "`). The prior option "
             "(none, or a floor and weight) is chosen per fold on the training users, each with a prior fitted on "
             "the users other than itself and the held-out ones; the held-out users are scored with a prior fitted "
             f"on every other user. Criterion `{no_prior.criterion}`. Errors in cm, pooled over the held-out users.", "",
             "| estimator | no prior (held out) | prior chosen per fold (held out) | vs the centroid, each chosen per fold | "
             "options chosen |", "|---|---|---|---|---|"]
    c = result.get(CENTROID)
    for label, r in result.items():
        vs = "-" if c is None or label == CENTROID else ", ".join(_rel(r["held_out"][k], c["held_out"][k]) for k in cols)
        counts: dict = {}
        for _, o, _ in r["folds"]:
            counts[o.text()] = counts.get(o.text(), 0) + 1
        lines.append(f"| {label} | {four(no_prior.held_out[label])} | **{four(r['held_out'])}** | {vs} | "
                     + "; ".join(f"{k} ({n})" for k, n in counts.items()) + " |")
    lines += ["", "| estimator | held-out users | knobs | option chosen | training criterion per option | held out |",
              "|---|---|---|---|---|---|"]
    for label, r in result.items():
        for (test, o, scores), knobs, s in zip(r["folds"], r["knobs"], r["per_user"]):
            sc = ", ".join(f"{x.text()}: {v:.2f}" for x, v in zip(r["options"], scores))
            lines.append(f"| {label} | {fold_test_text(test)} | {knobs_text(knobs)} | {o.text()} | {sc} | {four(s)} |")
    return "\n".join(lines) + "\n"
