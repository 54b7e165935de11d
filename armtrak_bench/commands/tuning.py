"""The tuning command: cross-validated knobs per estimator over users (docs/tuning.md).

    python -m armtrak_bench.commands.tuning dataset=utd_mhad orientation=oracle --estimators averaging smoother

It composes the run's configuration like ``armtrak-bench`` (the same pre-check and cell builder),
runs every setting of every grid once over all users as ordinary stored cells (a killed run
resumes), and hands the stored per-trace records to ``armtrak_bench.evaluation.tuning`` for the folds, the
selection and the tables; then writes the tables and the tuned configs.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence
import logging

import numpy as np

from armtrak_bench.errors import ArmtrakError, ConfigError, DataError
from armtrak_bench.paths import CONF_DIR, RESULTS_DIR
from armtrak_bench.evaluation.tuning import (CRITERIA, TRACE_SELECTIONS, TUNED_DIR, KnobGrid, TuneProtocol, _slug,
                                             cross_validate, fold_rows, grid_labels, knobs_text, load_grid,
                                             make_folds, markdown, nested_prior_markdown, outcome_rows,
                                             output_suffix, parse_axis, select_traces, trace_selected,
                                             tuned_config_text, user_of)

log = logging.getLogger(__name__)


@dataclass
class Plan:
    """One estimator's settings as runner cells (index 0: the defaults)."""

    grid: KnobGrid
    settings: list
    cells: list
    estimator_config: dict
    """The defaults' estimator config (conf/estimator/NAME.yaml composed, with _target_)."""
    cell_of: list = dataclasses.field(default_factory=list)
    """For each of grid.expand()'s settings in order, the index of its cell (settings with the
    same knobs share one)."""


def _compose(overrides: Sequence[str]):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from armtrak_bench.commands import cli

    argv = cli.precheck(list(overrides))  # the armtrak-bench pre-check: one paragraph per bad value
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="armtrak_tuning"):
        cfg = compose(config_name="config", overrides=argv, return_hydra_config=True)
    return cfg, dict(cfg.hydra.runtime.choices)


def check_overrides(overrides: Sequence[str]) -> None:
    for ov in overrides:
        key = ov.split("=", 1)[0].lstrip("+~")
        if key.startswith("-"):
            raise ConfigError("command line", key, "is not an option of the tuning command",
                              "see python -m armtrak_bench.commands.tuning --help")
        if key.split(".", 1)[0] in ("estimator", "suite", "experiment", "hydra") or key == "rerun":
            raise ConfigError("command line", key, "cannot be set for a tuning run (the estimators and "
                              "their knobs come from the grids)",
                              "choose estimators with --estimators and knobs with conf/tune/LABEL.yaml "
                              "or --grid LABEL.KNOB=V1,V2")


def plan(grid: KnobGrid, overrides: Sequence[str], protocol: TuneProtocol, with_defaults: bool = True) -> Plan:
    """The cells of one estimator's settings, each validated before any work. ``with_defaults``:
    the defaults are setting 0 (False: only the grid's settings, for the prior protocol)."""
    from omegaconf import OmegaConf

    from armtrak_bench import registry

    from armtrak_bench.commands import cli

    cfg, choices = _compose([*overrides, f"estimator={grid.estimator}"])
    [base] = cli.build_cells(cfg, choices)
    base_cfg = OmegaConf.to_container(cfg.estimator, resolve=True)
    cls = registry.resolve_target(base_cfg["_target_"], grid.source, "estimator")
    valid = registry.knob_names(cls)
    for s in grid.expand():
        for knob in s:
            if knob not in valid or knob == "prior":
                raise ConfigError(grid.source, f"grid.{knob}", f"is not a tunable knob of {cls.__name__}",
                                  f"use one of: {registry.knob_table(cls)}")
    expanded = grid.expand()
    n = len(expanded) + 1
    if n > protocol.max_settings:
        sizes = " x ".join(f"{len(v)} ({k})" for k, v in grid.grid.items()) or "0"
        extra = f" + {len(grid.settings)} explicit" if grid.settings else ""
        raise ConfigError(grid.source, "grid", f"has {n} settings ({sizes}{extra} + the defaults), more "
                          f"than max_settings={protocol.max_settings}: each is one pass over the dataset",
                          f"shorten the value lists (or split them into separate runs), or raise "
                          f"--max-settings to {n} if that many passes are intended")
    settings, cells = ([{}], [base]) if with_defaults else ([], [])
    seen = {c.key().cell_id: i for i, c in enumerate(cells)}
    cell_of = []
    for i, s in enumerate(expanded):
        est_cfg = {**base_cfg, **s}
        est = registry.instantiate(est_cfg, f"{grid.source} setting {i + 1} {s}", "estimator")
        cell = dataclasses.replace(base, estimator=est, config={**base.config, "estimator": est_cfg})
        cid = cell.key().cell_id
        if cid not in seen:  # else: the same knobs as an earlier setting (often: the defaults)
            seen[cid] = len(cells)
            settings.append(dict(s))
            cells.append(cell)
        cell_of.append(seen[cid])
    return Plan(grid=grid, settings=settings, cells=cells, estimator_config=base_cfg, cell_of=cell_of)


def dataset_users(cell) -> list:
    """The user of every trace of a cell's dataset, refused (DataError) where one is missing."""
    return dataset_selection(cell)[0]


def dataset_selection(cell, selection: str = "all") -> tuple[list, set]:
    """The user of every trace of a cell's dataset in ``selection`` (TRACE_SELECTIONS) and the
    selected trace ids; a missing user, or a selection that keeps no trace, is refused."""
    users, keep = [], set()
    where = f"dataset '{cell.dataset_name}'"
    for tid in cell.dataset.trace_ids():
        trace = cell.dataset.load(tid)
        meta = dict(trace.meta)
        user = user_of({"trace_id": tid, "user": meta.get("user")}, where)
        if trace_selected({"trace_id": tid, **meta}, trace.duration, selection, where):
            users.append(user)
            keep.add(tid)
    if not keep:
        raise DataError(where, "traces", f"has no {selection} trace", "use --traces all, or a dataset with "
                        f"{selection} traces")
    return users, keep


def run_plans(plans: Sequence[Plan], overrides: Sequence[str], keep: set, progress: bool,
              score: Callable[[Plan, list], Any]) -> tuple[list, int, int]:
    """Run or reuse every plan's cells in the results store of ``overrides`` (a killed run
    resumes there; cells an ordinary run stored are reused), and score each plan's result
    documents, their records kept to the trace ids ``keep``, with ``score(plan, docs)``, in turn.
    Returns (the scores, cells computed, cells reused): the run loop of both tuning protocols."""
    from armtrak_bench.evaluation.results import check_output_dir
    from armtrak_bench.evaluation.runner import run_cells

    cfg, _ = _compose([*overrides, f"estimator={plans[0].grid.estimator}"])
    store = check_output_dir(str(cfg.results_dir), "results_dir", "config")
    scores, ran, reused = [], 0, 0
    for p in plans:
        docs = run_cells(p.cells, store_dir=store, progress=progress, memory=str(cfg.get("memory", "rss")))
        ran += sum(r for _, r in docs)
        reused += sum(not r for _, r in docs)
        scores.append(score(p, select_traces([d for d, _ in docs], keep)))
        log.info("%s: %d settings done", p.grid.label, len(p.cells))
    return scores, ran, reused


@dataclass
class TuneRun:
    outcomes: list
    plans: list
    folds: list
    users: list
    ran: int
    reused: int
    traces: str = "all"
    """The trace selection the folds were made on (TuneProtocol.traces)."""
    n_traces: int = 0
    criterion: str = "mean_median"
    prior: str = "none"
    """The prior mode of the run's cells (the prior= override, 'none' without one): written as the
    main table's ``prior`` column, which the prior protocol reads (tuning.read_no_prior_run)."""


def tune(grids: Sequence[KnobGrid], overrides: Sequence[str] = (), protocol: TuneProtocol = TuneProtocol(),
         progress: bool = True) -> TuneRun:
    """Plan every estimator's cells (all checks first), run or reuse them, cross-validate."""
    check_overrides(overrides)
    if not grids:
        raise ConfigError("command line", "--estimators", "names no estimator",
                          f"choose some of: {', '.join(grid_labels())}")
    plans = [plan(g, overrides, protocol) for g in grids]
    first = plans[0].cells[0]
    users, keep = dataset_selection(first, protocol.traces)
    folds = make_folds(users, protocol.folds, f"dataset '{first.dataset_name}'")
    outcomes, ran, reused = run_plans(plans, overrides, keep, progress,
                                      lambda p, docs: cross_validate(p.grid.label, p.settings, docs, folds,
                                                                     protocol.criterion))
    return TuneRun(outcomes=outcomes, plans=plans, folds=folds, users=sorted(set(users), key=str),
                   ran=ran, reused=reused, traces=protocol.traces, n_traces=len(keep),
                   criterion=protocol.criterion, prior=first.prior)


@dataclass
class PriorRun:
    """A run of the prior protocol (docs/tuning.md, "Posture priors on real data (held out)")."""

    outcomes: list
    plans: list
    folds: list
    users: list
    no_prior: object
    """The NoPriorRun whose per-fold choices were used."""
    prior_weight: float
    ran: int
    reused: int
    n_traces: int


def prior_suffix(prior_weight: float) -> str:
    """'_prior', or '_prior_w0.5' at a weight other than the Bayesian 1."""
    return "_prior" if float(prior_weight) == 1.0 else f"_prior_w{float(prior_weight):g}"


def _prior_labels(no_prior, labels: Sequence[str] | None, overrides: Sequence[str]) -> list[str]:
    """The checks both prior protocols make before any work: the overrides (no prior=: the
    protocol sets it) and the estimator labels (those the run without a prior tuned)."""
    check_overrides(overrides)
    for ov in overrides:
        if ov.split("=", 1)[0].lstrip("+~") == "prior":
            raise ConfigError("command line", "prior", "is set by the prior protocol (prior=leave_one_user_out)",
                              "drop the prior= override")
    labels = list(labels) if labels else list(no_prior.fold_settings)
    missing = [lb for lb in labels if lb not in no_prior.fold_settings]
    if missing:
        raise ConfigError("command line", "--estimators", f"names {missing[0]!r}, which {no_prior.folds_csv.name} "
                          "did not tune", f"use some of: {', '.join(no_prior.fold_settings)}")
    return labels


def _prior_folds(no_prior, first, labels: Sequence[str]) -> tuple[list, set, list]:
    """(users, selected trace ids, folds) of the run without a prior, rebuilt on the dataset of
    ``first`` (a cell of this run) and checked to be that run's: the same dataset, orientation
    and test users per fold."""
    from armtrak_bench.evaluation.tuning import fold_test_text

    if first.dataset_name != no_prior.dataset or first.orientation_name != no_prior.orientation:
        raise ConfigError("command line", "dataset/orientation", f"are {first.dataset_name}/{first.orientation_name}, "
                          f"but {no_prior.folds_csv.name} was tuned on {no_prior.dataset}/{no_prior.orientation}",
                          f"pass dataset={no_prior.dataset} orientation={no_prior.orientation}")
    users, keep = dataset_selection(first, no_prior.traces)
    n_folds = len(next(iter(no_prior.fold_tests.values())))
    folds = make_folds(users, 0 if n_folds == len(set(users)) else n_folds, f"dataset '{first.dataset_name}'")
    for label in labels:
        if [fold_test_text(test) for _, test in folds] != no_prior.fold_tests[label]:
            raise DataError(f"tuning table {no_prior.folds_csv.name}", "test_users",
                            f"are not this dataset's folds for '{label}' ({[fold_test_text(t) for _, t in folds]})",
                            "use the folds table of a run on the same dataset, trace selection and --folds")
    return users, keep, folds


def tune_with_prior(no_prior, labels: Sequence[str] | None = None, overrides: Sequence[str] = (),
                    prior_weight: float = 1.0, progress: bool = True, tune_dir: Path | None = None) -> PriorRun:
    """Score each held-out user with a posture prior fitted on the other users, at the knobs its
    fold chose WITHOUT a prior (``no_prior``: tuning.read_no_prior_run of that run's folds table).

    Nothing here chooses anything: the knobs per fold come from the run without a prior and the
    prior's weight is ``prior_weight`` (for the estimators with a ``prior_weight`` knob; the
    centroid always weighs its cloud by the prior's density). Cells run with
    prior=leave_one_user_out, as ordinary stored cells (a re-run reuses them)."""
    from armtrak_bench import registry
    from armtrak_bench.evaluation.tuning import TUNE_DIR, held_out_with_prior

    labels = _prior_labels(no_prior, labels, overrides)
    w = prior_weight
    if not (isinstance(w, (int, float)) and not isinstance(w, bool) and 0 < w <= 1e3):
        raise ConfigError("command line", "--prior-weight", f"{w!r} is not a number in (0, 1000]",
                          "use the Bayesian weight 1, or e.g. 0.5 or 2 for a sensitivity row")
    prior_overrides = [*overrides, "prior=leave_one_user_out"]
    protocol = TuneProtocol(traces=no_prior.traces, criterion=no_prior.criterion, max_settings=10_000)
    plans = []
    for label in labels:
        grid = load_grid(label, tune_dir or TUNE_DIR)
        cfg, _ = _compose([*prior_overrides, f"estimator={grid.estimator}"])
        cls = registry.resolve_target(str(cfg.estimator["_target_"]), grid.source, "estimator")
        extra = {"prior_weight": float(w)} if "prior_weight" in registry.knob_names(cls) else {}
        per_fold = [{**s, **extra} for s in no_prior.fold_settings[label]]
        plans.append(plan(dataclasses.replace(grid, grid={}, settings=tuple(per_fold)), prior_overrides, protocol,
                          with_defaults=False))
    users, keep, folds = _prior_folds(no_prior, plans[0].cells[0], labels)
    # Fold f's setting is the f-th expanded one: its cell is p.cell_of[f].
    outcomes, ran, reused = run_plans(plans, prior_overrides, keep, progress,
                                      lambda p, docs: held_out_with_prior(p.grid.label, p.settings, docs, folds,
                                                                          p.cell_of, no_prior.criterion))
    return PriorRun(outcomes=outcomes, plans=plans, folds=folds, users=sorted(set(users), key=str),
                    no_prior=no_prior, prior_weight=float(w), ran=ran, reused=reused, n_traces=len(keep))


@dataclass(frozen=True)
class PriorOption:
    """One candidate of the nested prior selection: no prior, or a prior fitted with ``floor``
    (fit_prior's uniform mass) at ``weight`` (prior_weight, for the estimators with the knob)."""

    floor: float | None
    """None: no prior at all."""
    weight: float = 1.0

    def text(self) -> str:
        return "no prior" if self.floor is None else f"prior floor {self.floor:g}, weight {self.weight:g}"


def parse_prior_option(text: str) -> PriorOption:
    """'FLOOR:WEIGHT' (or 'FLOOR', weight 1) -> PriorOption, checked before any work."""
    parts = text.split(":")
    try:
        floor, weight = float(parts[0]), float(parts[1]) if len(parts) > 1 else 1.0
    except (ValueError, IndexError):
        floor = weight = float("nan")
    if len(parts) > 2 or not (0 < floor < 1) or not (0 < weight <= 1e3):
        raise ConfigError("command line", "--nested-prior", f"{text!r} is not FLOOR:WEIGHT with the floor in "
                          "(0, 1) and the weight in (0, 1000]", "write e.g. --nested-prior 0.05:1 0.8:0.5")
    return PriorOption(floor, weight)


def nested_prior(no_prior, labels: Sequence[str] | None, overrides: Sequence[str], options: Sequence[PriorOption],
                 tune_dir: Path | None = None) -> dict:
    """Nested selection of the prior (docs/tuning.md, "Nested: the prior chosen per fold").

    Fold f holds out users H; its knobs are the ones it chose without a prior (``no_prior``). Each
    option is scored on the training users, each training user u with a prior fitted on the users
    other than u and H (so H's truth enters no training score); the option with the lowest
    criterion is chosen (ties: the earlier option, so 'no prior' first keeps it on a tie), and H
    is scored with a prior fitted on every user but H. Traces run through runner.run_trace (the
    benchmark's one way to run a trace), not as stored cells: a fold's training priors exist for
    that fold only. Returns {label: dict(folds=[(test users, chosen option, training scores)],
    held_out=summary, per_user=[summary per fold])}."""
    from armtrak_bench.arm.priors import fit_prior
    from armtrak_bench.evaluation.runner import estimator_input, run_trace, trace_record
    from armtrak_bench.evaluation.tuning import TUNE_DIR, criterion_value, fold_test_text, summarise

    labels = _prior_labels(no_prior, labels, overrides)
    if not options:
        raise ConfigError("command line", "--nested-prior", "has no option", "give at least one prior option")
    protocol = TuneProtocol(traces=no_prior.traces, criterion=no_prior.criterion, max_settings=10_000)
    plans = [plan(dataclasses.replace(grid, grid={}, settings=tuple(no_prior.fold_settings[label])), overrides,
                  protocol, with_defaults=False)
             for label in labels for grid in [load_grid(label, tune_dir or TUNE_DIR)]]
    first = plans[0].cells[0]
    users, keep, folds = _prior_folds(no_prior, first, labels)
    # The prior is fitted on every trace of a training user (as the runner's leave-one-user-out
    # mode does); only the selected traces are run.
    traces = [first.dataset.load(t) for t in first.dataset.trace_ids()]
    blind = {tr.trace_id: estimator_input(tr, first.orientation, first.seed) for tr in traces
             if tr.trace_id in keep}
    by_user: dict = {}
    for tr in traces:
        by_user.setdefault(tr.meta["user"], []).append(tr)
    prior_cache: dict = {}  # shared by every estimator: the same fits

    def prior_without(excluded: frozenset, floor: float):
        key = (excluded, floor)
        if key not in prior_cache:
            prior_cache[key] = fit_prior([t for u, ts in by_user.items() if u not in excluded for t in ts],
                                         floor=floor)
        return prior_cache[key]

    out = {}
    for label, p in zip(labels, plans):
        has_weight = "prior_weight" in p.cells[0].estimator.knobs()
        run_cache: dict = {}

        def records(cell_index: int, user, option: PriorOption, excluded: frozenset) -> list:
            """The records of ``user``'s selected traces at the fold's knobs and ``option``, the
            prior fitted on every user not in ``excluded`` (which holds ``user``)."""
            assert user in excluded
            ckey = (cell_index, user, option, excluded if option.floor is not None else None)
            if ckey not in run_cache:
                est = p.cells[cell_index].estimator
                if option.floor is not None:
                    est = dataclasses.replace(est, prior=prior_without(excluded, option.floor),
                                              **({"prior_weight": option.weight} if has_weight else {}))
                recs = []
                for tr in by_user[user]:
                    if tr.trace_id not in keep:
                        continue
                    run = run_trace(est, tr, first.orientation, first.seed, blind=blind[tr.trace_id])
                    recs.append(trace_record(run, first.seed, metrics=()))
                run_cache[ckey] = recs
            return run_cache[ckey]

        choices, held_records, per_user = [], [], []
        usable = [o for o in options if o.floor is None or has_weight or o.weight == 1.0]
        for f, (train, test) in enumerate(folds):
            ci = p.cell_of[f]
            scores = []
            for o in usable:
                recs = [r for u in train for r in records(ci, u, o, frozenset({u, *test}))]
                scores.append(criterion_value(summarise(recs), no_prior.criterion))
            best = usable[int(np.argmin(scores))]
            held = [r for u in test for r in records(ci, u, best, frozenset(test))]
            held_records += held
            choices.append((tuple(test), best, tuple(scores)))
            per_user.append(summarise(held))
            log.info("%s fold %d (%s): %s", label, f, fold_test_text(test), best.text())
        out[label] = dict(folds=choices, held_out=summarise(held_records), per_user=per_user,
                          options=usable, knobs=list(no_prior.fold_settings[label]))
    return out


def write_markdown(tables_dir: Path, stem: str, text: str) -> Path:
    """Write ``tables_dir/STEM.md`` (the folder made if missing) and return its path."""
    from armtrak_bench.evaluation.results import check_output_dir

    tables_dir = check_output_dir(tables_dir, "--tables-dir", "command line")
    tables_dir.mkdir(parents=True, exist_ok=True)
    md = tables_dir / f"{stem}.md"
    md.write_text(text)
    return md


def write_tables(tables_dir: Path, stem: str, markdown_text: str, rows: Sequence[dict],
                 folds_rows: Sequence[dict], context: dict) -> list[Path]:
    """Write a run's tables into ``tables_dir``: STEM.md, STEM.csv (each row after the run's
    ``context`` columns) and STEM_folds.csv. Returns their paths."""
    import pandas as pd

    md = write_markdown(tables_dir, stem, markdown_text)
    csv, folds_csv = md.with_name(f"{stem}.csv"), md.with_name(f"{stem}_folds.csv")
    pd.DataFrame([{**context, **r} for r in rows]).to_csv(csv, index=False)
    pd.DataFrame(list(folds_rows)).to_csv(folds_csv, index=False)
    return [md, csv, folds_csv]


def write_configs(configs_dir: Path, folder_name: str, texts: Sequence[tuple[str, str]]) -> list[Path]:
    """Write each (label, config text) as ``configs_dir/folder_name/LABEL.yaml`` (the folder made
    if missing). Returns their paths."""
    from armtrak_bench.evaluation.results import check_output_dir

    folder = check_output_dir(Path(configs_dir) / folder_name, "--configs-dir", "command line")
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for label, text in texts:
        path = folder / f"{label}.yaml"
        path.write_text(text)
        out.append(path)
    return out


def write_prior_outputs(run: PriorRun, command: str, tables_dir: Path, configs_dir: Path | None,
                        tag: str = "") -> list[Path]:
    from armtrak_bench.evaluation.tuning import prior_config_text, prior_fold_rows, prior_markdown, prior_rows

    npr = run.no_prior
    # Named after the run without a prior (its tables' stem, so its own tag too), then _prior[_wW],
    # then this run's --tag: two prior runs on different runs' choices never share outputs.
    no_prior_stem = npr.stem
    folder_name = no_prior_stem.removeprefix("tune_") + prior_suffix(run.prior_weight) + (f"_{tag}" if tag else "")
    stem = f"tune_{folder_name}"
    title = f"Posture priors, held out: {npr.dataset}, orientation={npr.orientation}"
    if npr.traces != "all":
        title += f", {npr.traces} traces only ({run.n_traces})"
    context = {"dataset": npr.dataset, "orientation": npr.orientation, "traces": npr.traces, "command": command,
               "prior": "leave_one_user_out", "prior_weight": run.prior_weight,
               "knobs_from": npr.folds_csv.name}
    out = write_tables(tables_dir, stem, prior_markdown(run.outcomes, npr, title, command, len(run.users),
                                                        run.prior_weight),
                       prior_rows(run.outcomes, npr), prior_fold_rows(run.outcomes, npr), context)
    if configs_dir is not None:
        texts = []
        for o, p in zip(run.outcomes, run.plans):
            setting = dict(npr.chosen_all[o.label])
            if "prior_weight" in p.cells[0].estimator.knobs():
                setting["prior_weight"] = run.prior_weight
            texts.append((o.label, prior_config_text(p.estimator_config, setting, o.label, npr, command, stem,
                                                     folder_name, p.grid.estimator)))
        out += write_configs(configs_dir, folder_name, texts)
    return out


def dry_run(grids: Sequence[KnobGrid], overrides: Sequence[str], protocol: TuneProtocol) -> str:
    """What a run would do: per estimator, its settings and how many of their cells are stored."""
    from armtrak_bench.evaluation.results import find_finished

    check_overrides(overrides)
    plans = [plan(g, overrides, protocol) for g in grids]
    users, _ = dataset_selection(plans[0].cells[0], protocol.traces)
    folds = make_folds(users, protocol.folds, f"dataset '{plans[0].cells[0].dataset_name}'")
    cfg, _ = _compose([*overrides, f"estimator={grids[0].estimator}"])
    selected = "" if protocol.traces == "all" else f" {protocol.traces}"
    lines = [f"{len(set(users))} users, {len(users)}{selected} traces, {len(folds)} folds"]
    for p in plans:
        stored = sum(find_finished(Path(str(cfg.results_dir)), c.key(), c.dataset.trace_ids()) is not None
                     for c in p.cells) if Path(str(cfg.results_dir)).is_dir() else 0
        lines.append(f"{p.grid.label}: {len(p.cells)} settings, {stored} stored, {len(p.cells) - stored} to run")
        lines += [f"  {knobs_text(s)}" for s in p.settings]
    return "\n".join(lines)


def write_outputs(run: TuneRun, dataset: str, orientation: str, command: str, tables_dir: Path,
                  configs_dir: Path | None, tag: str = "") -> list[Path]:
    suffix = output_suffix(run.traces, run.criterion, tag)
    stem = f"tune_{_slug(dataset)}_{_slug(orientation)}{suffix}"
    title = f"Cross-validated tuning: {dataset}, orientation={orientation}"
    if run.traces != "all":
        title += f", {run.traces} traces only ({run.n_traces}; fitted and scored on them)"
    context = {"dataset": dataset, "orientation": orientation, "traces": run.traces, "command": command,
               "prior": run.prior}
    out = write_tables(tables_dir, stem, markdown(run.outcomes, title, command, len(run.users), len(run.folds)),
                       outcome_rows(run.outcomes), fold_rows(run.outcomes), context)
    if configs_dir is not None:
        out += write_configs(configs_dir, f"{_slug(dataset)}_{_slug(orientation)}{suffix}",
                             [(o.label, tuned_config_text(p.estimator_config, o.settings[o.chosen_all], o.label,
                                                          dataset, orientation, command, o.all_users[o.chosen_all],
                                                          o.criterion, len(run.users), len(o.settings),
                                                          p.grid.estimator, run.traces, tag))
                              for o, p in zip(run.outcomes, run.plans)])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m armtrak_bench.commands.tuning",
        description="Cross-validated tuning over users: every estimator at its own best setting "
                    "(docs/tuning.md). Positional arguments are armtrak-bench overrides of the "
                    "dataset, orientation, faults, seed and store (e.g. dataset=utd_mhad orientation=oracle).")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (dataset=..., orientation=..., results_dir=...)")
    parser.add_argument("--estimators", nargs="+", default=None,
                        help=f"grid labels of conf/tune/ (default: all: {', '.join(grid_labels())})")
    parser.add_argument("--grid", action="append", default=[], metavar="LABEL.KNOB=V1,V2",
                        help="replace or add one knob's values in a grid (repeatable)")
    defaults = TuneProtocol()
    parser.add_argument("--folds", type=int, default=defaults.folds, help="folds over users (0: one per user)")
    parser.add_argument("--criterion", default=defaults.criterion,
                        help=f"one of: {', '.join(CRITERIA)} (outputs of another than mean_median are named "
                             "with its name, e.g. tune_mocap_oracle_mean_median_p90.md)")
    parser.add_argument("--max-settings", type=int, default=defaults.max_settings)
    parser.add_argument("--traces", default=defaults.traces, choices=TRACE_SELECTIONS,
                        help="fit and report on all traces, or only the moving (still) ones: the shoulder "
                             "travels faster (slower) than 0.3 m/s on average (mocap); outputs get a _moving suffix")
    parser.add_argument("--tables-dir", default=str(RESULTS_DIR / "tables"))
    parser.add_argument("--configs-dir", default=str(TUNED_DIR))
    parser.add_argument("--no-configs", action="store_true", help="do not write the tuned configs")
    parser.add_argument("--tag", default="", help="appended to the outputs' names (tables and config folder): "
                        "e.g. --tag online for another set of estimators on the same dataset and orientation")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--summary", nargs="+", metavar="TUNE_CSV", default=None,
                        help="print the issue-14 target table of these tune_*.csv tables (no run)")
    parser.add_argument("--defaults-beside-tuned", action="store_true",
                        help="with --summary: the README's table instead (elbow median / p90, the centroid "
                        "and the best probabilistic estimator at their defaults and tuned)")
    parser.add_argument("--prior-at", metavar="TUNE_FOLDS_CSV", default=None,
                        help="posture priors, held out (docs/tuning.md): score each held-out user with a prior "
                        "fitted on the other users, at the knobs its fold chose in the run WITHOUT a prior that "
                        "wrote this tune_*_folds.csv (nothing is chosen on a result with a prior); its dataset "
                        "and orientation must be given as usual, its trace selection and criterion are taken "
                        "from it; outputs get a _prior suffix")
    parser.add_argument("--prior-weight", type=float, default=1.0,
                        help="with --prior-at: the prior's weight for the estimators with a prior_weight knob, "
                        "fixed in advance (default 1, the Bayesian weight; another value is a sensitivity row, "
                        "its outputs named _prior_wW)")
    parser.add_argument("--nested-prior", metavar="FLOOR:WEIGHT", nargs="+", default=None,
                        help="with --prior-at: choose per fold among no prior and these priors (fit_prior floor, "
                        "prior_weight), nested (docs/tuning.md); writes tune_<run>_nested_prior.md")
    parser.add_argument("--dry-run", action="store_true",
                        help="check everything and print the cells to run and to reuse, run nothing")
    args = parser.parse_args(argv)
    from armtrak_bench.evaluation.results import check_output_dir, command_line_error

    try:
        if args.summary:
            from armtrak_bench.evaluation.tuning import defaults_beside_tuned, target_table

            print((defaults_beside_tuned if args.defaults_beside_tuned else target_table)(args.summary))
            return 0
        protocol = TuneProtocol(folds=args.folds, criterion=args.criterion, max_settings=args.max_settings,
                                traces=args.traces)
        labels = args.estimators or grid_labels()
        grids = {label: load_grid(label) for label in labels}
        for text in args.grid:
            label, knob, values = parse_axis(text)
            if label not in grids:
                raise ConfigError("command line", "--grid", f"names '{label}', which is not tuned in this run",
                                  f"use one of: {', '.join(grids)}")
            grids[label] = grids[label].with_axis(knob, values)
        if args.tag and _slug(args.tag) != args.tag:
            raise ConfigError("command line", "--tag", f"{args.tag!r} is not a plain name",
                              "use letters, digits, '_', '-' and '.' only (it becomes part of file names)")
        command = "python -m armtrak_bench.commands.tuning " + shlex.join(argv if argv is not None else sys.argv[1:])
        if (args.nested_prior or args.prior_weight != 1.0) and not args.prior_at:
            raise ConfigError("command line", "--nested-prior/--prior-weight", "are read only with --prior-at",
                              "add --prior-at TUNE_FOLDS_CSV (the folds table of the run without a prior)")
        if args.prior_at:
            from armtrak_bench.evaluation.tuning import read_no_prior_run

            if args.grid or args.traces != defaults.traces or args.criterion != defaults.criterion \
                    or args.folds != defaults.folds or args.dry_run:
                raise ConfigError("command line", "--prior-at", "takes the knobs, folds, trace selection and "
                                  "criterion from the run without a prior", "drop --grid, --traces, --criterion, "
                                  "--folds and --dry-run")
            check_output_dir(args.tables_dir, "--tables-dir", "command line")
            if not args.no_configs:
                check_output_dir(args.configs_dir, "--configs-dir", "command line")
            if args.nested_prior:
                if args.prior_weight != 1.0:  # (its default)
                    raise ConfigError("command line", "--prior-weight", "is not read by --nested-prior (each "
                                      "option carries its weight)", "drop --prior-weight, or write the weights "
                                      "into the options (FLOOR:WEIGHT)")
                npr = read_no_prior_run(args.prior_at)
                opts = [PriorOption(None)] + [parse_prior_option(o) for o in args.nested_prior]
                result = nested_prior(npr, args.estimators, args.overrides, opts)
                stem = npr.stem + "_nested_prior" + (f"_{args.tag}" if args.tag else "")
                md = write_markdown(Path(args.tables_dir), stem, nested_prior_markdown(result, npr, command))
                print(md.read_text())
                return 0
            prun = tune_with_prior(read_no_prior_run(args.prior_at), args.estimators, args.overrides,
                                   args.prior_weight, progress=not args.no_progress)
            written = write_prior_outputs(prun, command, Path(args.tables_dir),
                                          None if args.no_configs else Path(args.configs_dir), args.tag)
            print(Path(written[0]).read_text())
            print(f"{prun.ran} cell(s) computed, {prun.reused} reused; wrote {', '.join(str(p) for p in written)}")
            return 0
        if args.dry_run:
            print(dry_run(list(grids.values()), args.overrides, protocol))
            return 0
        # Before any work: outputs that cannot be written would lose the run's tables.
        check_output_dir(args.tables_dir, "--tables-dir", "command line")
        if not args.no_configs:
            check_output_dir(args.configs_dir, "--configs-dir", "command line")
        run = tune(list(grids.values()), args.overrides, protocol, progress=not args.no_progress)
        first = run.plans[0].cells[0]
        written = write_outputs(run, first.dataset_name, first.orientation_name, command, Path(args.tables_dir),
                                None if args.no_configs else Path(args.configs_dir), args.tag)
    except ArmtrakError as exc:
        return command_line_error("armtrak-tuning", exc)
    print(Path(written[0]).read_text())
    print(f"{run.ran} cell(s) computed, {run.reused} reused; wrote {', '.join(str(p) for p in written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
