"""The ``armtrak-bench`` command: a Hydra app that runs benchmark cells and writes a summary.

    armtrak-bench                                   # the default suite on sim_quick
    armtrak-bench estimator=viterbi estimator.grid_spacing_cm=6 dataset=sim_quick
    armtrak-bench -m estimator=viterbi estimator.grid_spacing_cm=4,6,8 seed=0,1

See docs/running.md for the syntax, the output files and the result schema.

Bad configuration (an unknown estimator, dataset, orientation source or knob, a knob out of
range) is reported as one paragraph naming what is wrong and what is valid, with exit code 2 and
no traceback; the overrides are checked (by composing the config with Hydra's compose API, each
sweep value separately) before Hydra starts any job. HYDRA_FULL_ERROR=1 shows the traceback.
"""

from __future__ import annotations

import logging
import os
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

from omegaconf import DictConfig, OmegaConf

from . import registry
from .errors import ArmtrakError, ConfigError
from .paths import CONF_DIR

log = logging.getLogger("armtrak_bench.cli")

SUMMARY_COLUMNS = ["estimator", "dataset", "session", "n_traces", "elbow_median_cm", "wrist_median_cm",
                   "elbow_p90_cm", "wrist_p90_cm", "runtime_s", "rtf", "latency_s", "peak_mem_mb",
                   "elbow_mean_cm", "wrist_mean_cm", "elbow_slope_cm_per_min", "wrist_slope_cm_per_min",
                   "orientation", "seed", "prior", "knob_hash", "dataset_version", "cell_id", "status"]
TABLE_COLUMNS = ["estimator", "dataset", "session", "n_traces", "elbow_median_cm", "wrist_median_cm",
                 "elbow_p90_cm", "wrist_p90_cm", "runtime_s", "rtf", "latency_s", "peak_mem_mb", "status"]

# Flags after which validation is left to Hydra (they print help or config, or change the config
# source, which the pre-check would not see).
_PASS_THROUGH_FLAGS = {"-h", "--help", "--hydra-help", "--info", "-i", "-c", "--cfg", "-p", "--package",
                       "-cn", "--config-name", "-cp", "--config-path", "-cd", "--config-dir",
                       "--shell-completion", "-sc", "--resolve", "--experimental-rerun"}
_GROUP_KEYS = ("estimator", "dataset", "orientation", "faults", "suite")


def _fail(exc: ArmtrakError) -> None:
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        raise exc
    text = textwrap.fill(f"armtrak-bench: error: {exc}", width=100, break_on_hyphens=False,
                         break_long_words=False)
    print(text, file=sys.stderr)
    sys.exit(2)


# ---------------------------------------------------------------------------------------------
# Building the run from a composed config


def estimator_configs(cfg: DictConfig, choices: dict) -> list[tuple[str, Any]]:
    """(registered name, config) of each estimator to run: the chosen one, else the suite's."""
    if cfg.get("estimator") is not None:
        return [(str(choices.get("estimator")), cfg.estimator)]
    suite = cfg.get("suite") or {}
    ests = suite.get("estimators") or {}
    if not ests:
        raise ConfigError("config", "suite", "lists no estimators and no estimator= was given",
                          f"choose estimator=NAME (one of: {', '.join(registry.group_names('estimator'))}) "
                          "or a suite with estimators")
    return [(str(name), ests[name]) for name in ests]


def build_cells(cfg: DictConfig, choices: dict, with_dataset: bool = True) -> list:
    """The cells of one job. with_dataset=False builds a placeholder (for the pre-check)."""
    from .runner import PRIOR_MODES, Cell

    prior = str(cfg.get("prior", "none"))
    if prior not in PRIOR_MODES:
        raise ConfigError("config", "prior", f"{prior!r} is not a prior mode",
                          f"set prior to one of: {', '.join(PRIOR_MODES)}")
    from .metrics import MEMORY_MODES

    if str(cfg.get("memory", "rss")) not in MEMORY_MODES:
        raise ConfigError("config", "memory", f"{cfg.get('memory')!r} is not a memory mode",
                          f"set memory to one of: {', '.join(MEMORY_MODES)}")
    seed = cfg.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError("config", "seed", f"{seed!r} is not an integer >= 0", "set seed=0 (or 1, 2, ...)")
    orientation = registry.instantiate(cfg.orientation, f"orientation '{choices.get('orientation')}'",
                                       "orientation")
    ds_where = f"dataset '{choices.get('dataset')}'"
    fault_cfg = cfg.get("faults")
    fault_name = str(choices.get("faults") or "none")
    if fault_cfg is not None:
        from .faults import chain_from_config

        chain_from_config(fault_cfg.get("transforms"))  # refuses unknown faults and knobs
    dataset_name = str(choices.get("dataset"))
    if fault_cfg is not None and fault_cfg.get("transforms"):
        dataset_name = f"{dataset_name}+{fault_name}"  # tables keep faulty and clean runs apart
    if with_dataset:
        dataset = registry.instantiate(cfg.dataset, ds_where, "dataset")
        if fault_cfg is not None:
            from .datasets.transformed import from_config

            dataset = from_config(dataset, fault_cfg)
    else:
        cls = registry.resolve_target(OmegaConf.select(cfg, "dataset._target_"), ds_where, "dataset")
        unknown = [k for k in cfg.dataset if k != "_target_" and k not in registry.knob_names(cls)]
        if unknown:
            raise ConfigError(ds_where, unknown[0], f"is not a knob of {cls.__name__}",
                              f"use one of: {registry.knob_table(cls)}")
        dataset = None
    cells = []
    for name, est_cfg in estimator_configs(cfg, choices):
        est = registry.instantiate(est_cfg, f"estimator '{name}'", "estimator")
        resolved = {"estimator_name": name, "estimator": OmegaConf.to_container(est_cfg, resolve=True),
                    "dataset_name": dataset_name, "faults": fault_name,
                    "dataset": OmegaConf.to_container(cfg.dataset, resolve=True),
                    "orientation_name": choices.get("orientation"),
                    "orientation": OmegaConf.to_container(cfg.orientation, resolve=True),
                    "seed": seed, "prior": prior}
        if dataset is None:
            # Cell's own checks need a dataset; check the prior knob here instead.
            if prior != "none" and "prior" not in registry.knob_names(type(est)):
                raise ConfigError(f"estimator '{name}'", "prior",
                                  f"prior={prior} was asked for, but this estimator has no 'prior' knob",
                                  "set prior=none, or choose an estimator that takes a posture prior")
            continue
        cells.append(Cell(estimator_name=name, estimator=est, dataset_name=dataset_name,
                          dataset=dataset, orientation=orientation, seed=seed, prior=prior, config=resolved))
    return cells


# ---------------------------------------------------------------------------------------------
# The pre-check of the command line


def _variants(overrides: list[str]) -> list[list[str]]:
    """Override lists with every sweep replaced by one value: each value is checked once."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    firsts, sweeps = [], []
    for i, o in enumerate(parsed):
        if o.is_sweep_override():
            values = list(o.sweep_string_iterator())
            firsts.append(f"{o.get_key_element()}={values[0]}")
            sweeps.append((i, [f"{o.get_key_element()}={v}" for v in values]))
        else:
            firsts.append(overrides[i])
    out = [firsts]
    for i, alternatives in sweeps:
        for alt in alternatives[1:]:
            out.append(firsts[:i] + [alt] + firsts[i + 1:])
    return out


def _options(loader, group: str, overrides: list[str]) -> list[str]:
    """Config names of a group, including those found through hydra.searchpath overrides."""
    search = [o for o in overrides if o.split("=", 1)[0].lstrip("+") == "hydra.searchpath"]
    try:
        return sorted(loader.get_group_options(group, config_name="config", overrides=search))
    except Exception:  # noqa: BLE001 - a listing for an error message must never fail itself
        return registry.group_names(group)


def _explain_composition_error(exc: Exception, overrides: list[str], loader) -> ConfigError:
    from hydra import compose
    from hydra.errors import MissingConfigException

    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file:
        group, _, name = str(exc.missing_cfg_file).rpartition("/")
        if group:
            return registry.unknown_name_error(group, name, options=_options(loader, group, overrides))
    knob_overrides = [o for o in overrides
                      if "." in o.split("=", 1)[0] and not o.lstrip("+~").startswith("hydra.")]
    for ov in knob_overrides:
        key = ov.split("=", 1)[0].lstrip("+~")
        if key.startswith("estimator.") and not any(o.split("=", 1)[0] == "estimator" for o in overrides):
            return ConfigError("command line", key, "sets an estimator knob but no estimator was chosen",
                               "add estimator=NAME (one of: "
                               f"{', '.join(_options(loader, 'estimator', overrides))}), or set a suite "
                               "estimator's knob with suite.estimators.NAME.KNOB=VALUE")
    # Most often a knob that does not exist: compose without the knob overrides and name it.
    try:
        base = compose(config_name="config", overrides=[o for o in overrides if o not in knob_overrides],
                       return_hydra_config=True)
        _check_knob_overrides(knob_overrides, base, dict(base.hydra.runtime.choices))
    except ArmtrakError as known:
        return known
    except Exception:  # noqa: BLE001 - fall through to Hydra's own message
        pass
    msg = " ".join(str(exc).split())
    return ConfigError("command line", "overrides", msg,
                       "see docs/running.md for the syntax; valid groups: " + "; ".join(
                           f"{g}: {', '.join(_options(loader, g, overrides))}" for g in _GROUP_KEYS))


def _check_knob_overrides(overrides: list[str], cfg: DictConfig, choices: dict) -> None:
    """Knob overrides must name fields of the estimator (or dataset/orientation) class."""
    for ov in overrides:
        key = ov.split("=", 1)[0].lstrip("+~")
        parts = key.split(".")
        if len(parts) == 2 and parts[0] in ("estimator", "dataset", "orientation"):
            node, group, name, knob = cfg.get(parts[0]), parts[0], choices.get(parts[0]), parts[1]
        elif len(parts) == 4 and parts[:2] == ["suite", "estimators"]:
            suite_ests = OmegaConf.select(cfg, "suite.estimators") or {}
            if parts[2] not in suite_ests:
                raise ConfigError(f"suite '{choices.get('suite')}'", parts[2], "is not in the suite",
                                  f"the suite runs: {', '.join(suite_ests) or '(nothing)'}")
            node, group, name, knob = suite_ests[parts[2]], "estimator", parts[2], parts[3]
        else:
            continue
        if node is None:
            continue
        cls = registry.resolve_target(node.get("_target_"), f"{group} '{name}'", group)
        if knob not in registry.knob_names(cls):
            raise ConfigError(f"{group} '{name}'", knob, f"is not a knob of {cls.__name__}",
                              f"use one of: {registry.knob_table(cls)}")


def precheck(argv: Sequence[str]) -> None:
    """Compose the config for the command line (every sweep value) and build every object
    except the dataset's traces; raise ConfigError on anything invalid."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(a.split("=", 1)[0] in _PASS_THROUGH_FLAGS for a in argv):
        return
    overrides = [a for a in argv if not a.startswith("-")]
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    try:
        variants = _variants(overrides)
    except HydraException as exc:
        raise ConfigError("command line", "overrides", " ".join(str(exc).split()),
                          "write overrides as key=value (see docs/running.md)") from None
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="armtrak_bench"):
        loader = GlobalHydra.instance().config_loader()
        for variant in variants:
            try:
                cfg = compose(config_name="config", overrides=variant, return_hydra_config=True)
            except (HydraException, OmegaConfBaseException) as exc:
                raise _explain_composition_error(exc, variant, loader) from None
            choices = dict(cfg.hydra.runtime.choices)
            _check_knob_overrides(variant, cfg, choices)
            build_cells(cfg, choices, with_dataset=False)


# ---------------------------------------------------------------------------------------------
# Running


def summary_frame(docs_status: list[tuple[dict, bool]]):
    """One row per (cell, session) with the SUMMARY_COLUMNS."""
    import pandas as pd

    rows = []
    for doc, ran in docs_status:
        key = doc["key"]
        for agg in doc["aggregates"]:
            m = agg["metrics"]
            rows.append({"estimator": key["estimator"], "dataset": key["dataset"], "session": agg["session"],
                         "n_traces": agg["n_traces"], **{c: m.get(c) for c in SUMMARY_COLUMNS if c in m},
                         "orientation": key["orientation"], "seed": key["seed"], "prior": key["prior"],
                         "knob_hash": key["knob_hash"], "dataset_version": key["dataset_version"],
                         "cell_id": doc["cell_id"], "status": "ran" if ran else "reused"})
    df = pd.DataFrame(rows)
    return df.reindex(columns=SUMMARY_COLUMNS)


def format_table(df) -> str:
    """A markdown table of the main columns (numbers to 2 decimals; missing values as '-')."""
    cols = [c for c in TABLE_COLUMNS if c in df.columns]

    def fmt(v):
        if v is None or (isinstance(v, float) and v != v):
            return "-"
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 0.01 and v != 0 else f"{v:.2f}"
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(fmt(row[c]) for c in cols) + " |")
    return "\n".join(lines)


def run_from_config(cfg: DictConfig, choices: dict, run_dir: Path) -> Any:
    from .results import write_json_atomic
    from .runner import run_cells

    cells = build_cells(cfg, choices)
    store = Path(str(cfg.results_dir)).expanduser()
    docs = run_cells(cells, store_dir=store, rerun=bool(cfg.get("rerun", False)),
                     progress=bool(cfg.get("progress", True)), memory=str(cfg.get("memory", "rss")))
    run_dir.mkdir(parents=True, exist_ok=True)
    for cell, (doc, _) in zip(cells, docs):
        write_json_atomic(run_dir / "results" / cell.key().file_name, doc)
    df = summary_frame(docs)
    df.to_csv(run_dir / "summary.csv", index=False)
    n_ran = sum(ran for _, ran in docs)
    print(format_table(df))
    print(f"\n{n_ran} cell(s) computed, {len(docs) - n_ran} reused from {store}; "
          f"outputs in {run_dir} (summary.csv, results/*.json)")
    return df


def _hydra_app():
    import hydra
    from hydra.core.hydra_config import HydraConfig

    @hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
    def app(cfg: DictConfig) -> None:
        try:
            hc = HydraConfig.get()
            run_from_config(cfg, dict(hc.runtime.choices), Path(hc.runtime.output_dir))
        except ArmtrakError as exc:
            _fail(exc)

    return app


def main(argv: Sequence[str] | None = None) -> None:
    """Console script ``armtrak-bench``."""
    if argv is not None:
        sys.argv = [sys.argv[0] if sys.argv else "armtrak-bench", *argv]
    try:
        precheck(sys.argv[1:])
    except ArmtrakError as exc:
        _fail(exc)
    _hydra_app()()


if __name__ == "__main__":
    main()
