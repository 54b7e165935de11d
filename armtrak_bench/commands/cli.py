"""The ``armtrak-bench`` command: a Hydra app that runs benchmark cells and writes a summary.

    armtrak-bench                                   # the default suite on sim_quick
    armtrak-bench estimator=viterbi estimator.grid_spacing_cm=6 dataset=sim_quick
    armtrak-bench -m estimator=viterbi estimator.grid_spacing_cm=4,6,8 seed=0,1

See docs/running.md for the syntax, the output files and the result schema.

Bad configuration (an unknown estimator, dataset, orientation source or knob, a knob out of
range) is reported as one paragraph naming what is wrong and what is valid, with exit code 2 and
no traceback; the overrides are checked (by composing the config with Hydra's compose API, each
sweep value separately) before Hydra starts any job. The same pre-check refuses wrong types of
every top-level key and knob, keys that nothing reads (a misspelt ``+seeed=3``), interpolations
that cannot be resolved (a missing environment variable), and output folders that cannot be
written or created (results_dir, hydra.run.dir / hydra.sweep.dir, the trace cache), so that no
work is lost to them. HYDRA_FULL_ERROR=1 shows the traceback.

Configs carry only the knobs that differ from their class (the dataclass is the one source of
truth), so the pre-check also hands Hydra ``++group.knob=value`` for a plain ``group.knob=value``
whose knob the class has but the composed yaml leaves out (docs/running.md, "Knobs and
overrides"): every knob is set without '+'.
"""

from __future__ import annotations

import logging
import os
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

from omegaconf import DictConfig, ListConfig, OmegaConf

from armtrak_bench import registry
from armtrak_bench.errors import ArmtrakError, ConfigError
from armtrak_bench.evaluation.metrics import METRICS, Metric, summary_metrics, table_metrics
from armtrak_bench.paths import CONF_DIR

log = logging.getLogger("armtrak_bench.commands.cli")

KEY_COLUMNS = ["estimator", "dataset", "session", "n_traces"]
"""The leading columns of summary.csv and of the printed table: what a row is."""
CELL_COLUMNS = ["orientation", "seed", "prior", "knob_hash", "dataset_version", "cell_id"]
"""The trailing columns of summary.csv before ``status``: the rest of the cell's identity."""


def summary_columns(metrics: Sequence[Metric] = METRICS) -> list[str]:
    """The columns of summary.csv: the key, every metric with ``summary`` set (in METRICS order),
    the cell's identity, and whether it ran or was reused."""
    return KEY_COLUMNS + summary_metrics(metrics) + CELL_COLUMNS + ["status"]


def table_columns(metrics: Sequence[Metric] = METRICS) -> list[str]:
    """The columns of the printed table: the key, every metric with ``in_table`` set, status."""
    return KEY_COLUMNS + table_metrics(metrics) + ["status"]


SUMMARY_COLUMNS = summary_columns()
TABLE_COLUMNS = table_columns()

# Flags after which validation is left to Hydra (they print help or config, or change the config
# source, which the pre-check would not see).
_PASS_THROUGH_FLAGS = {"-h", "--help", "--hydra-help", "--info", "-i", "-c", "--cfg", "-p", "--package",
                       "-cn", "--config-name", "-cp", "--config-path", "-cd", "--config-dir",
                       "--shell-completion", "-sc", "--resolve", "--experimental-rerun"}
_GROUP_KEYS = ("estimator", "dataset", "orientation", "faults", "suite")
APP_KEYS = {"seed": "an integer >= 0", "prior": "none or leave_one_user_out",
            "results_dir": "a folder path", "rerun": "true or false", "progress": "true or false",
            "memory": "rss, tracemalloc or none"}
"""The top-level keys the app reads (besides the config groups and hydra), with what they take."""
FAULT_KEYS = ("name", "seed", "transforms")
"""The keys of a faults config that datasets.transformed.from_config reads."""
SUITE_KEYS = ("estimators",)
_MULTIRUN_FLAGS = ("-m", "--multirun")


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
    if not isinstance(suite, DictConfig):
        raise ConfigError("config", "suite", f"is {registry.shown(suite)}, not a suite",
                          f"choose suite=NAME (one of: {', '.join(registry.group_names('suite'))})")
    ests = suite.get("estimators") or {}
    if not isinstance(ests, DictConfig):
        raise ConfigError(f"suite '{choices.get('suite')}'", "estimators",
                          f"is {registry.shown(ests)}, not a mapping of estimators",
                          "list estimators as suite.estimators.NAME (see conf/suite/default.yaml)")
    if not ests:
        raise ConfigError("config", "suite", "lists no estimators and no estimator= was given",
                          f"choose estimator=NAME (one of: {', '.join(registry.group_names('estimator'))}) "
                          "or a suite with estimators")
    return [(str(name), ests[name]) for name in ests]


def check_app_values(cfg: DictConfig) -> None:
    """The types of the top-level values that build_cells does not check itself (prior, memory
    and seed are): a results_dir of 123 or null, a rerun of 'yes' (bool('false') is True)."""

    def what(value) -> str:
        return f"is {registry.shown(value)} ({registry.type_name(value)})"

    results_dir = cfg.get("results_dir")
    if not isinstance(results_dir, str) or not results_dir.strip():
        raise ConfigError("config", "results_dir", f"{what(results_dir)}, not a folder path",
                          "set results_dir=PATH (quote a name made of digits: results_dir=\"'123'\")")
    for name in ("rerun", "progress"):
        value = cfg.get(name, False)
        if not isinstance(value, bool):
            raise ConfigError("config", name, f"{what(value)}, not true or false", f"set {name}=true or {name}=false")


def check_fault_config(fault_cfg: Any, name: str) -> None:
    """A faults entry is {name, seed, transforms}: unknown keys and wrong types are refused here
    rather than failing inside the fault chain."""
    where = f"faults '{name}'"
    if not isinstance(fault_cfg, DictConfig):
        raise ConfigError(where, "faults", f"is {registry.shown(fault_cfg)}, not a mapping",
                          "choose faults=NAME (a file of conf/faults/)")
    for key in fault_cfg:
        if key not in FAULT_KEYS:
            raise ConfigError(where, str(key), "is not a key of a faults config",
                              f"use one of: {', '.join(FAULT_KEYS)}")
    seed = fault_cfg.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(where, "seed", f"is {registry.shown(seed)}, not an integer >= 0",
                          "set faults.seed=0 (or 1, 2, ...)")
    if not isinstance(fault_cfg.get("name", ""), str):
        raise ConfigError(where, "name", f"is {registry.shown(fault_cfg.get('name'))}, not a string",
                          "set faults.name=LABEL")
    transforms = fault_cfg.get("transforms")
    if transforms is not None and not isinstance(transforms, ListConfig):
        raise ConfigError(where, "transforms", f"is {registry.shown(transforms)}, not a list of faults",
                          "give a list of {_target_: armtrak_bench.datasets.faults.NAME, ...} entries (conf/faults/)")


def build_cells(cfg: DictConfig, choices: dict, with_dataset: bool = True) -> list:
    """The cells of one job. with_dataset=False builds a placeholder (for the pre-check)."""
    from armtrak_bench.evaluation.runner import PRIOR_MODES, Cell

    prior = str(cfg.get("prior", "none"))
    if prior not in PRIOR_MODES:
        raise ConfigError("config", "prior", f"{prior!r} is not a prior mode",
                          f"set prior to one of: {', '.join(PRIOR_MODES)}")
    from armtrak_bench.evaluation.metrics import MEMORY_MODES

    if str(cfg.get("memory", "rss")) not in MEMORY_MODES:
        raise ConfigError("config", "memory", f"{cfg.get('memory')!r} is not a memory mode",
                          f"set memory to one of: {', '.join(MEMORY_MODES)}")
    seed = cfg.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        hint = ""
        if isinstance(seed, str) and seed.strip().isdigit():
            # ${oc.env:VAR} gives a string: the user wanted the number.
            hint = " (a value from ${oc.env:VAR} is text: write seed=\"'${oc.decode:${oc.env:VAR}}'\")"
        raise ConfigError("config", "seed", f"{registry.shown(seed)} is not an integer >= 0",
                          f"set seed=0 (or 1, 2, ...){hint}")
    check_app_values(cfg)
    orientation = registry.instantiate(cfg.orientation, f"orientation '{choices.get('orientation')}'",
                                       "orientation")
    ds_where = f"dataset '{choices.get('dataset')}'"
    fault_cfg = cfg.get("faults")
    fault_name = str(choices.get("faults") or "none")
    if fault_cfg is not None:
        from armtrak_bench.datasets.faults import chain_from_config

        check_fault_config(fault_cfg, fault_name)

        chain_from_config(fault_cfg.get("transforms"))  # refuses unknown faults and knobs
    dataset_name = str(choices.get("dataset"))
    if fault_cfg is not None and fault_cfg.get("transforms"):
        dataset_name = f"{dataset_name}+{fault_name}"  # tables keep faulty and clean runs apart
    if with_dataset:
        dataset = registry.instantiate(cfg.dataset, ds_where, "dataset")
        if fault_cfg is not None:
            from armtrak_bench.datasets.transformed import from_config

            dataset = from_config(dataset, fault_cfg)
    else:
        cls = registry.resolve_target(OmegaConf.select(cfg, "dataset._target_"), ds_where, "dataset")
        unknown = [k for k in cfg.dataset if k != "_target_" and k not in registry.knob_names(cls)]
        if unknown:
            raise ConfigError(ds_where, unknown[0], f"is not a knob of {cls.__name__}",
                              f"use one of: {registry.knob_table(cls)}")
        knobs = OmegaConf.to_container(cfg.dataset, resolve=True)
        registry.check_knob_types(cls, {k: v for k, v in knobs.items() if k != "_target_"}, ds_where, "dataset")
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
    import re

    if isinstance(exc, ValueError) and "Config group override" in str(exc):
        for ov in overrides:
            key, _, value = ov.partition("=")
            key = key.lstrip("+~")
            if "." not in key and _is_group(loader, key, overrides):
                from hydra.core.override_parser.overrides_parser import OverridesParser

                parsed = OverridesParser.create().parse_override(ov).value()
                if not isinstance(parsed, (str, list)):
                    return registry.unknown_name_error(key, value, options=_options(loader, key, overrides))
    missing_key = re.search(r"Could not override '([^'.]+)'", str(exc))
    if missing_key:
        key = missing_key.group(1)
        return ConfigError("command line", key, "is not a key of the config", _top_level_keys_help())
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
    """Overrides inside a group must name what the group's class reads: a field of the estimator
    (or dataset/orientation) class, a key of a faults config, suite.estimators.NAME.KNOB."""
    for ov in overrides:
        key = ov.split("=", 1)[0].lstrip("+~")
        parts = key.split(".")
        if len(parts) < 2 or parts[0] not in _GROUP_KEYS:
            continue
        if parts[0] == "faults":
            if parts[1] not in FAULT_KEYS:
                raise ConfigError(f"faults '{choices.get('faults')}'", parts[1], "is not a key of a faults config",
                                  f"use one of: {', '.join(FAULT_KEYS)} (the fault chains are the files "
                                  "of conf/faults/)")
            continue
        if parts[0] == "suite":
            if parts[1] not in SUITE_KEYS:
                raise ConfigError(f"suite '{choices.get('suite')}'", parts[1], "is not a key of a suite",
                                  "set an estimator's knob with suite.estimators.NAME.KNOB=VALUE")
            if len(parts) < 4:
                continue
            suite_ests = OmegaConf.select(cfg, "suite.estimators") or {}
            if parts[2] not in suite_ests:
                raise ConfigError(f"suite '{choices.get('suite')}'", parts[2], "is not in the suite",
                                  f"the suite runs: {', '.join(suite_ests) or '(nothing)'}")
            node, group, name, knob = suite_ests[parts[2]], "estimator", parts[2], parts[3]
        else:
            node, group, name, knob = cfg.get(parts[0]), parts[0], choices.get(parts[0]), parts[1]
        if not isinstance(node, DictConfig):
            continue
        cls = registry.resolve_target(node.get("_target_"), f"{group} '{name}'", group)
        if knob not in registry.knob_names(cls):
            raise ConfigError(f"{group} '{name}'", knob, f"is not a knob of {cls.__name__}",
                              f"use one of: {registry.knob_table(cls)}")
        # a knob inside a dataclass-valued knob (orientation.fdm.window_s, dataset.imu.X)
        start = 4 if parts[0] == "suite" else 2
        path, inner = [knob], registry.nested_class(cls, knob)
        for part in parts[start:]:
            if inner is None:
                break
            if part not in registry.knob_names(inner):
                raise ConfigError(f"{group} '{name}'", ".".join([*path, part]), f"is not a knob of {inner.__name__}",
                                  f"use one of: {registry.knob_table(inner)}")
            path.append(part)
            inner = registry.nested_class(inner, part)


def _top_level_keys_help(cfg: DictConfig | None = None, added: str | None = None) -> str:
    extra = sorted(k for k in (cfg or {})
                   if k not in APP_KEYS and k not in _GROUP_KEYS and k not in ("hydra", added))
    keys = [f"{k} ({what})" for k, what in APP_KEYS.items()] + extra
    return ("use one of: " + ", ".join(keys) + "; config groups: " + ", ".join(f"{g}=NAME" for g in _GROUP_KEYS)
            + ", experiment=NAME; or hydra.* (see docs/running.md)")


def _is_group(loader, name: str, overrides: list[str]) -> bool:
    return name in _GROUP_KEYS or name == "experiment" or bool(_options(loader, name, overrides))


def _check_added_keys(variant: list[str], cfg: DictConfig, loader) -> None:
    """A '+key=value' (or '++key=value') adding a top-level key that nothing reads is refused:
    Hydra accepts it, so a misspelt '+seeed=3' would run with the default seed."""
    from hydra import compose

    for i, ov in enumerate(variant):
        raw, _, value = ov.partition("=")
        if not raw.startswith("+"):
            continue
        key = raw.lstrip("+")
        if "." in key or "/" in key or key == "hydra" or key in APP_KEYS or _is_group(loader, key, variant):
            continue
        if raw.startswith("++"):
            # '++key' also overrides an existing key: allowed when the config defines it (an
            # experiment's own parameter, e.g. hmm_grid_cm).
            try:
                without = compose(config_name="config", overrides=variant[:i] + variant[i + 1:])
                if key in without:
                    continue
            except Exception:  # noqa: BLE001 - then the key is judged on its own
                pass
        raise ConfigError("command line", key, f"'{ov}' adds a top-level key that armtrak-bench does not read",
                          _top_level_keys_help(cfg, key))


def _resolve_all(cfg: DictConfig, multirun: bool) -> None:
    """Resolve every interpolation now (they are lazy): a missing environment variable in
    ``seed=${oc.env:UNSET}`` would otherwise fail with a traceback in the middle of a run."""
    from omegaconf.errors import OmegaConfBaseException

    keys = [k for k in cfg if k != "hydra"]
    nodes = [(k, lambda k=k: cfg[k]) for k in keys]
    hydra_keys = ["hydra.sweep.dir"] if multirun else ["hydra.run.dir"]
    if OmegaConf.select(cfg, "hydra.launcher.submitit_folder", default=None) is not None or multirun:
        hydra_keys.append("hydra.launcher")
    nodes += [(k, lambda k=k: OmegaConf.select(cfg, k, throw_on_missing=False)) for k in hydra_keys]
    for key, get in nodes:
        try:
            value = get()
            if isinstance(value, (DictConfig, ListConfig)):
                OmegaConf.to_container(value, resolve=True)
        except OmegaConfBaseException as exc:
            raise _interpolation_error(exc, key) from None


def _interpolation_error(exc: Exception, key: str) -> ConfigError:
    import re

    full_key = getattr(exc, "full_key", None) or key
    text = " ".join(str(exc).split("full_key:")[0].split())
    env = re.search(r"Environment variable '([^']+)' not found", text)
    if env:
        var = env.group(1)
        return ConfigError("config", str(full_key), f"uses the environment variable '{var}', which is not set",
                           f"export {var}=..., or give a default: ${{oc.env:{var},DEFAULT}}")
    ref = re.search(r"Interpolation key '([^']+)' not found", text)
    if ref:
        return ConfigError("config", str(full_key), f"refers to '${{{ref.group(1)}}}', which is not in the config",
                           "refer to an existing key (see docs/running.md), or give the value itself")
    return ConfigError("config", str(full_key), f"cannot be resolved ({text})",
                       "fix the interpolation ${...} (see docs/running.md)")


def _trace_cache_path() -> Path:
    """Where datasets cache traces (paths.cache_dir() without creating it)."""
    from armtrak_bench.paths import CACHE_ENV, RESULTS_DIR

    value = os.environ.get(CACHE_ENV)
    return Path(value).expanduser() if value else RESULTS_DIR / "cache"


def check_output_paths(cfg: DictConfig, choices: dict, multirun: bool) -> None:
    """Every folder the run writes to, and the dataset's input folder, BEFORE any work starts:
    a store that cannot be written would otherwise be found only after the first cell was
    computed (and the work lost), a run dir below a file only in a traceback from Hydra."""
    from armtrak_bench.paths import CACHE_ENV
    from armtrak_bench.evaluation.results import check_input_dir, check_output_dir

    check_output_dir(str(cfg.results_dir), "results_dir", "config")
    run_key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    run_dir = OmegaConf.select(cfg, run_key)
    check_output_dir(str(run_dir), run_key, "config")
    submitit = OmegaConf.select(cfg, "hydra.launcher.submitit_folder", default=None)
    if multirun and submitit:
        check_output_dir(str(submitit), "hydra.launcher.submitit_folder", "config")
    ds = cfg.get("dataset")
    if isinstance(ds, DictConfig):
        target = str(ds.get("_target_", ""))
        ds_cls = _class_of(ds, "dataset", "dataset")
        # the knobs the yaml leaves out take the class defaults (e.g. recorded's path "")
        ds = {**(registry.class_defaults(ds_cls) if ds_cls is not None else {}),
              **OmegaConf.to_container(ds, resolve=True)}
        if ds.get("cache") is True or target.endswith("UtdMhadDataset"):  # both write the trace cache
            check_output_dir(_trace_cache_path(), CACHE_ENV, "environment",
                             f"set {CACHE_ENV} to a folder that you can write (the trace cache)"
                             + (", or dataset.cache=false" if "cache" in ds else ""))
        for knob in ("path", "root"):
            value = ds.get(knob)
            if isinstance(value, str) and value:
                check_input_dir(value, knob, f"dataset '{choices.get('dataset')}'",
                                f"set dataset.{knob} to an existing folder of the dataset")
            elif knob == "path" and knob in ds:
                raise ConfigError(f"dataset '{choices.get('dataset')}'", "path", "is empty",
                                  "set dataset.path to the folder of the recordings")


_ABSENT = object()


def _class_of(node: Any, where: str, group: str) -> type | None:
    if not isinstance(node, DictConfig) or not isinstance(node.get("_target_"), str):
        return None
    try:
        return registry.resolve_target(node.get("_target_"), where, group)
    except ArmtrakError:
        return None  # the checks after composition say what is wrong with it


def _is_class_knob(cfg: DictConfig, key: str) -> bool:
    """True if ``key`` (estimator.lookup_shoulder, orientation.fdm.window_s, dataset.imu.X,
    suite.estimators.NAME.KNOB, faults.transforms.I.KNOB) names a field of the class that the
    group's ``_target_`` (or a nested node's) names."""
    parts = key.split(".")
    if parts[0] in ("estimator", "dataset", "orientation") and len(parts) >= 2:
        node, path, group = cfg.get(parts[0]), parts[1:], parts[0]
    elif parts[0] == "suite" and len(parts) >= 4 and parts[1] == "estimators":
        node, path, group = OmegaConf.select(cfg, f"suite.estimators.{parts[2]}"), parts[3:], "estimator"
    elif parts[0] == "faults" and len(parts) >= 4 and parts[1] == "transforms" and parts[2].isdigit():
        node, path, group = OmegaConf.select(cfg, ".".join(parts[:3])), parts[3:], None
    else:
        return False
    while True:
        cls = _class_of(node, key, group)
        if cls is None:
            return False
        if registry.is_knob_path(cls, path):
            return True
        # a nested node that names its own class (an older config's fdm: {_target_: ...})
        if len(path) < 2 or path[0] not in registry.knob_names(cls) or not isinstance(node.get(path[0]), DictConfig):
            return False
        node, path, group = node.get(path[0]), path[1:], None


def _force_class_knobs(variant: list[str]) -> set[str]:
    """The keys of plain ``group.knob=value`` overrides that the composed config lacks but the
    group's class has: a config carries only the values that differ from the class (the class
    is the one source of truth), so every other knob must be added with '++' for Hydra's struct
    mode to accept it. Unknown knobs are left alone: the checks after composition list the
    valid ones."""
    from hydra import compose

    candidates = [ov for ov in variant
                  if not ov.startswith(("+", "~")) and "=" in ov and "." in ov.split("=", 1)[0]
                  and ov.split("=", 1)[0].split(".", 1)[0] in _GROUP_KEYS]
    if not candidates:
        return set()
    try:
        base = compose(config_name="config", overrides=[o for o in variant if o not in candidates])
    except Exception:  # noqa: BLE001 - the full composition reports the error
        return set()
    forced = set()
    for ov in candidates:
        key = ov.split("=", 1)[0]
        if OmegaConf.select(base, key, default=_ABSENT) is _ABSENT and _is_class_knob(base, key):
            forced.add(key)
    return forced


def precheck(argv: Sequence[str], composed: list | None = None) -> list[str]:
    """Compose the config for the command line (every sweep value) and build every object
    except the dataset's traces; raise ConfigError on anything invalid.

    Returns the command line for Hydra: ``group.knob=value`` overrides of class knobs that the
    composed yaml leaves out become ``++group.knob=value`` (see _force_class_knobs). ``composed``,
    if given, receives each variant's composed config (for tests)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(a.split("=", 1)[0] in _PASS_THROUGH_FLAGS for a in argv):
        return list(argv)
    overrides = [a for a in argv if not a.startswith("-")]
    multirun = any(a in _MULTIRUN_FLAGS for a in argv)
    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    try:
        variants = _variants(overrides)
    except HydraException as exc:
        raise ConfigError("command line", "overrides", " ".join(str(exc).split()),
                          "write overrides as key=value (see docs/running.md)") from None
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="armtrak_bench"):
        loader = GlobalHydra.instance().config_loader()
        forced: set[str] = set()
        for variant in variants:
            force = _force_class_knobs(variant)
            forced |= force
            variant = [f"++{ov}" if ov.split("=", 1)[0] in force else ov for ov in variant]
            try:
                cfg = compose(config_name="config", overrides=variant, return_hydra_config=True)
            except (HydraException, OmegaConfBaseException, ValueError) as exc:
                # ValueError: Hydra's own check of a group choice that is not a name (dataset=5).
                raise _explain_composition_error(exc, variant, loader) from None
            choices = dict(cfg.hydra.runtime.choices)
            if composed is not None:
                composed.append(cfg)
            _resolve_all(cfg, multirun)
            _check_added_keys(variant, cfg, loader)
            _check_knob_overrides(variant, cfg, choices)
            build_cells(cfg, choices, with_dataset=False)
            check_output_paths(cfg, choices, multirun)
    return [f"++{a}" if not a.startswith(("-", "+", "~")) and a.split("=", 1)[0] in forced else a
            for a in argv]


# ---------------------------------------------------------------------------------------------
# Running


def summary_frame(docs_status: list[tuple[dict, bool]], metrics: Sequence[Metric] = METRICS):
    """One row per (cell, session) with the summary columns (summary_columns(metrics))."""
    import pandas as pd

    columns = summary_columns(metrics)
    rows = []
    for doc, ran in docs_status:
        key = doc["key"]
        for agg in doc["aggregates"]:
            m = agg["metrics"]
            rows.append({"estimator": key["estimator"], "dataset": key["dataset"], "session": agg["session"],
                         "n_traces": agg["n_traces"], **{c: m.get(c) for c in columns if c in m},
                         "orientation": key["orientation"], "seed": key["seed"], "prior": key["prior"],
                         "knob_hash": key["knob_hash"], "dataset_version": key["dataset_version"],
                         "cell_id": doc["cell_id"], "status": "ran" if ran else "reused"})
    df = pd.DataFrame(rows)
    return df.reindex(columns=columns)


def format_table(df, metrics: Sequence[Metric] = METRICS) -> str:
    """A markdown table of the main columns (numbers to 2 decimals; missing values as '-')."""
    cols = [c for c in table_columns(metrics) if c in df.columns]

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


def concurrent_jobs(launcher) -> int:
    """How many jobs of this launch decode at the same time on this machine, from hydra's
    launcher config: joblib's ``n_jobs`` (-1 every usable core, -2 all but one, as joblib
    counts), 1 for the basic launcher and for a cluster's (each job has its own allocation,
    which the CPU affinity reports: ``hmm.compiled.usable_cores``)."""
    from armtrak_bench.hmm.compiled import usable_cores

    if launcher is None or "JoblibLauncher" not in str(launcher.get("_target_", "")):
        return 1
    n = launcher.get("n_jobs")
    if n is None:
        return 1
    n = int(n)
    return max(1, usable_cores() + 1 + n if n < 0 else n)


def run_from_config(cfg: DictConfig, choices: dict, run_dir: Path, workers: int = 1) -> Any:
    from armtrak_bench.errors import DataError
    from armtrak_bench.evaluation.results import check_output_dir, write_json_atomic
    from armtrak_bench.evaluation.runner import run_cells

    cells = build_cells(cfg, choices)
    # Checked again in the job (the pre-check ran in the launching process, maybe elsewhere):
    # before the first cell, so that no computed cell is lost to an unwritable store.
    store = check_output_dir(str(cfg.results_dir), "results_dir", "config")
    docs = run_cells(cells, store_dir=store, rerun=bool(cfg.get("rerun", False)),
                     progress=bool(cfg.get("progress", True)), memory=str(cfg.get("memory", "rss")),
                     workers=workers)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        for cell, (doc, _) in zip(cells, docs):
            write_json_atomic(run_dir / "results" / cell.key().file_name, doc)
        df = summary_frame(docs)
        df.to_csv(run_dir / "summary.csv", index=False)
    except OSError as exc:  # every cell is in the store already: only the run's copies are missing
        raise DataError(str(exc.filename or run_dir), "file", f"cannot be written ({exc.strerror or exc})",
                        f"the cells are stored in {store}; fix the run folder and run again "
                        "(the cells are reused)") from None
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
            run_from_config(cfg, dict(hc.runtime.choices), Path(hc.runtime.output_dir),
                            workers=concurrent_jobs(hc.launcher))
        except ArmtrakError as exc:
            _fail(exc)

    return app


def main(argv: Sequence[str] | None = None) -> None:
    """Console script ``armtrak-bench``."""
    if argv is not None:
        sys.argv = [sys.argv[0] if sys.argv else "armtrak-bench", *argv]
    try:
        sys.argv = [sys.argv[0], *precheck(sys.argv[1:])]
    except ArmtrakError as exc:
        _fail(exc)
    _hydra_app()()


if __name__ == "__main__":
    main()
