"""Safe instantiation of configured objects, and the lists of what is valid.

A config may name only documented targets: classes under ``estimators.`` or ``armtrak_bench.``
(plus prefixes listed in the environment variable ARMTRAK_EXTRA_TARGETS, comma-separated, for
third-party estimator packages: an environment setting, so that a config file cannot widen its
own permissions), and of the right kind for its group (an Estimator for ``estimator``, a Dataset
for ``dataset``, an OrientationSource for ``orientation``). Anything else is refused before it is
imported, so a config file cannot run arbitrary code.

Unknown knobs and out-of-range values become ConfigError messages that list what is valid.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, ListConfig, OmegaConf

from .errors import ArmtrakError, ConfigError
from .paths import CONF_DIR, PROJECT_ROOT

ALLOWED_PREFIXES = ("estimators.", "armtrak_bench.")
EXTRA_TARGETS_ENV = "ARMTRAK_EXTRA_TARGETS"
GROUPS = ("estimator", "dataset", "orientation", "suite")

if not OmegaConf.has_resolver("armtrak_root"):
    # ${armtrak_root:} in configs: the checkout, so that default output paths do not depend on cwd.
    OmegaConf.register_new_resolver("armtrak_root", lambda: str(PROJECT_ROOT))


def allowed_prefixes() -> tuple[str, ...]:
    extra = [p.strip() for p in os.environ.get(EXTRA_TARGETS_ENV, "").split(",") if p.strip()]
    return ALLOWED_PREFIXES + tuple(p if p.endswith(".") else p + "." for p in extra)


def group_names(group: str, conf_dir: Path = CONF_DIR) -> list[str]:
    """Config names in conf/GROUP/*.yaml (the registered names)."""
    return sorted(p.stem for p in (Path(conf_dir) / group).glob("*.yaml"))


def _base_for(group: str):
    from .datasets.base import Dataset
    from .estimator import Estimator
    from .orientation import OrientationSource

    return {"estimator": Estimator, "dataset": Dataset, "orientation": OrientationSource}.get(group)


def resolve_target(target: Any, where: str, group: str | None = None) -> type:
    """The class a ``_target_`` names, after checking that it is allowed."""
    if not isinstance(target, str) or not target:
        raise ConfigError(where, "_target_", f"is {target!r}", "name a class, e.g. estimators.viterbi.Viterbi")
    prefixes = allowed_prefixes()
    if not target.startswith(prefixes):
        raise ConfigError(where, "_target_", f"'{target}' is not a documented target",
                          f"configs may instantiate only classes under {', '.join(prefixes)} "
                          f"(set {EXTRA_TARGETS_ENV} to trust another package)")
    module_name, _, attr = target.rpartition(".")
    try:
        module = importlib.import_module(module_name)
        obj = getattr(module, attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(where, "_target_", f"'{target}' cannot be imported ({exc})",
                          "check the module and class name") from None
    # The class must be DEFINED under an allowed prefix: a name an allowed module merely imports
    # (armtrak_bench.paths.Path is pathlib's) is not documented.
    defined_in = f"{getattr(obj, '__module__', '')}."
    if not defined_in.startswith(prefixes):
        raise ConfigError(where, "_target_", f"'{target}' is defined in {defined_in[:-1]!r}, "
                          "not in a documented package",
                          f"name the class where it is defined, under {', '.join(prefixes)}")
    base = _base_for(group) if group else None
    if not inspect.isclass(obj) or (base is not None and not issubclass(obj, base)):
        kind = base.__name__ if base is not None else "class"
        article = "an" if kind[0].lower() in "aeiou" else "a"
        raise ConfigError(where, "_target_", f"'{target}' is not {article} {kind}",
                          f"point _target_ at a subclass of armtrak_bench's {kind}")
    return obj


def knob_table(cls: type) -> str:
    """'name: type = default' for every init field of a dataclass, for error messages."""
    if not dataclasses.is_dataclass(cls):
        params = inspect.signature(cls).parameters
        return ", ".join(n for n in params if n != "self")
    parts = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        typ = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        default = "" if f.default is dataclasses.MISSING else f" = {f.default!r}"
        parts.append(f"{f.name}: {typ}{default}")
    return ", ".join(parts)


def knob_names(cls: type) -> list[str]:
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls) if f.init]
    return [n for n in inspect.signature(cls).parameters if n != "self"]


def _plain(cfg: Any) -> Any:
    if isinstance(cfg, (DictConfig, ListConfig)):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def instantiate(cfg: Any, where: str, group: str | None = None) -> Any:
    """Build the object a config describes (``_target_`` plus keyword knobs), safely.

    Nested mappings with a ``_target_`` are built the same way; every other value is passed as
    plain Python data.
    """
    cfg = _plain(cfg)
    if not isinstance(cfg, Mapping) or "_target_" not in cfg:
        raise ConfigError(where, "_target_", "is missing", "give the config a _target_ class")
    cls = resolve_target(cfg["_target_"], where, group)
    kwargs = {k: v for k, v in cfg.items() if k != "_target_"}
    valid = knob_names(cls)
    unknown = [k for k in kwargs if k not in valid]
    if unknown:
        prefix = f"{group}." if group else ""
        raise ConfigError(where, unknown[0], f"is not a knob of {cls.__name__}",
                          f"use one of: {knob_table(cls)} (e.g. {prefix}{valid[0]}=...)" if valid
                          else f"{cls.__name__} takes no knobs")
    for k, v in list(kwargs.items()):
        if isinstance(v, Mapping) and "_target_" in v:
            kwargs[k] = instantiate(v, f"{where}.{k}")
    try:
        return cls(**kwargs)
    except ArmtrakError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(where, "knobs", f"{cls.__name__} refused them ({exc})",
                          f"knobs are: {knob_table(cls)}") from None


def unknown_name_error(group: str, name: str, conf_dir: Path = CONF_DIR,
                       options: list[str] | None = None) -> ConfigError:
    options = options if options is not None else group_names(group, conf_dir)
    return ConfigError(f"config group '{group}'", group, f"there is no {group} called '{name}'",
                       f"choose one of: {', '.join(options) or '(none installed)'} "
                       f"(files {group}/NAME.yaml under {CONF_DIR.name}/)")
