"""Safe instantiation of configured objects, and the lists of what is valid.

A config may name only documented targets: classes under ``armtrak_bench.``
(plus prefixes listed in the environment variable ARMTRAK_EXTRA_TARGETS, comma-separated, for
third-party estimator packages: an environment setting, so that a config file cannot widen its
own permissions), and of the right kind for its group (an Estimator for ``estimator``, a Dataset
for ``dataset``, an OrientationSource for ``orientation``). Anything else is refused before it is
imported, so a config file cannot run arbitrary code.

Unknown knobs and out-of-range values become ConfigError messages that list what is valid.
``build(group, name, overrides)`` is the one way to build a component from conf/GROUP/NAME.yaml.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from omegaconf import DictConfig, ListConfig, OmegaConf

from armtrak_bench.errors import ArmtrakError, ConfigError
from armtrak_bench.paths import CONF_DIR, PROJECT_ROOT

ALLOWED_PREFIXES = ("armtrak_bench.",)
# Module paths of the flat layout (before the package was laid out by role, issue 16): configs
# and stored results that name them keep loading. Old module -> where it lives now.
MOVED_MODULES = {
    "estimators": "armtrak_bench.estimators",
    **{f"armtrak_bench.{old}": f"armtrak_bench.{new}" for old, new in {
        "frames": "arm.frames", "arm_model": "arm.model", "point_cloud": "arm.point_cloud",
        "sphere_grid": "arm.sphere_grid", "priors": "arm.priors", "hmm": "hmm.problem",
        "hmm_fast": "hmm.compiled", "hmm_family": "hmm.family", "observation": "hmm.observation",
        "hmm_pipeline": "hmm.pipeline", "orientation": "orientation.sources",
        "ahrs_adapter": "orientation.ahrs_adapter", "facing": "orientation.facing",
        "motion": "simulation.motion", "imu": "simulation.imu", "skeleton": "datasets.skeleton",
        "faults": "datasets.faults", "sync": "datasets.sync", "calibration": "datasets.calibration",
        "validate": "datasets.validate", "runner": "evaluation.runner",
        "metrics": "evaluation.metrics", "scoring": "evaluation.scoring",
        "results": "evaluation.results", "leaderboard": "evaluation.leaderboard",
        "leaderboard_real": "evaluation.leaderboard_real", "reporting": "reporting.paper",
        "ablation": "reporting.ablation", "fault_table": "reporting.fault_table",
        "bench": "reporting.bench", "cli": "commands.cli", "report_cli": "commands.report",
        "clouds_cli": "commands.clouds"}.items()},
}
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
    from armtrak_bench.datasets.base import Dataset
    from armtrak_bench.estimator import Estimator
    from armtrak_bench.orientation.sources import OrientationSource

    return {"estimator": Estimator, "dataset": Dataset, "orientation": OrientationSource}.get(group)


def current_target(target: str) -> str:
    """``target`` with a module path of the flat layout replaced by where the class lives now
    (``estimators.viterbi.Viterbi`` -> ``armtrak_bench.estimators.viterbi.Viterbi``)."""
    module, _, attr = target.rpartition(".")
    for old, new in MOVED_MODULES.items():
        if module == old or (old == "estimators" and module.startswith("estimators.")):
            return f"{new}{module[len(old):]}.{attr}"
    return target


def resolve_target(target: Any, where: str, group: str | None = None) -> type:
    """The class a ``_target_`` names, after checking that it is allowed. Targets written for
    the flat layout (``MOVED_MODULES``) resolve to the same classes."""
    if not isinstance(target, str) or not target:
        raise ConfigError(where, "_target_", f"is {target!r}", "name a class, e.g. armtrak_bench.estimators.viterbi.Viterbi")
    target = current_target(target)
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


def knob_default(cls: type, name: str) -> Any:
    """The class default of knob ``name`` (dataclasses.MISSING when it has none): the value the
    knob takes when a config leaves it out (configs carry only what deliberately differs)."""
    if not dataclasses.is_dataclass(cls):
        param = inspect.signature(cls).parameters.get(name)
        return dataclasses.MISSING if param is None or param.default is inspect.Parameter.empty else param.default
    for f in dataclasses.fields(cls):
        if f.name == name and f.init:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    return dataclasses.MISSING


def class_defaults(cls: type) -> dict[str, Any]:
    """{knob: class default} for every knob that has one."""
    out = {}
    for name in knob_names(cls):
        value = knob_default(cls, name)
        if value is not dataclasses.MISSING:
            out[name] = value
    return out


def nested_class(cls: type, name: str) -> type | None:
    """The dataclass of a knob whose default is a dataclass instance (orientation's fdm, a
    dataset's imu), else None: such a knob is set knob by knob (orientation.fdm.window_s=1)."""
    default = knob_default(cls, name)
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return type(default)
    return None


def is_knob_path(cls: type, path: Sequence[str]) -> bool:
    """True if ``path`` (['fdm', 'window_s'], ['sigma_accel']) names a knob of ``cls``, through
    knobs whose defaults are dataclasses."""
    if not path or path[0] not in knob_names(cls):
        return False
    if len(path) == 1:
        return True
    inner = nested_class(cls, path[0])
    return inner is not None and is_knob_path(inner, path[1:])


def type_name(value: Any) -> str:
    if isinstance(value, ListConfig):
        return "list"
    if isinstance(value, DictConfig):
        return "mapping"
    return "null" if value is None else type(value).__name__


def shown(value: Any) -> str:
    """A value as the user wrote it on the command line, shortened (null, not None)."""
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value, resolve=False)
    text = "null" if value is None else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _expects(hint: Any) -> tuple[Any, str] | None:
    """(a predicate, what it accepts) for the simple knob annotations; None: not checked here
    (Any, nested dataclasses, ... are left to the class itself)."""
    import types
    import typing

    number = (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number")
    simple = {float: number,
              int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
              bool: (lambda v: isinstance(v, bool), "true or false"),
              str: (lambda v: isinstance(v, str), "a string")}
    if hint in simple:
        return simple[hint]
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        inner = _expects(rest[0]) if len(rest) == 1 else None
        if inner is None:
            return None
        return (lambda v: v is None or inner[0](v), f"{inner[1]} or null")
    if origin is tuple and args:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _expects(args[0])
            if item is None:
                return None
            return (lambda v: isinstance(v, (list, tuple)) and all(item[0](x) for x in v),
                    f"a list of {item[1].split(' ', 1)[1]}s, e.g. [{'a' if args[0] is str else '1'}]")
        items = [_expects(a) for a in args]
        if any(i is None for i in items):
            return None
        return (lambda v: isinstance(v, (list, tuple)) and len(v) == len(items)
                and all(i[0](x) for i, x in zip(items, v)), f"a list of {len(items)} values")
    return None


@functools.lru_cache(maxsize=None)
def knob_hints(cls: type) -> Mapping[str, Any]:
    """The resolved annotations of a dataclass's knobs, read once per class (the type check and
    the float conversion of every instantiation both use them); empty for a class that is not a
    dataclass or whose annotations do not resolve (then the class itself checks its knobs)."""
    import types
    import typing

    if not dataclasses.is_dataclass(cls):
        return types.MappingProxyType({})
    try:
        return types.MappingProxyType(typing.get_type_hints(cls))  # read-only: one copy is shared
    except Exception:  # noqa: BLE001 - unresolvable annotations: nothing to check or convert
        return types.MappingProxyType({})


def check_knob_types(cls: type, kwargs: Mapping[str, Any], where: str, group: str | None = None) -> None:
    """A ConfigError for the first knob whose value has the wrong type for its annotation (a
    string for a number, 1.5 for an integer, 'yes' for a boolean, a number for a string), before
    the class sees it: otherwise a wrong type fails deep inside a computation, or not at all."""
    hints = knob_hints(cls)
    prefix = f"{group}." if group else ""
    for name, value in kwargs.items():
        rule = _expects(hints.get(name))
        if rule is not None and not rule[0](value):
            raise ConfigError(where, name, f"is {shown(value)} ({type_name(value)}), not {rule[1]}",
                              f"set {prefix}{name} to {rule[1]} (the knob is documented on {cls.__name__})")


def float_knobs(cls: type, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` with every integer given to a float knob (or to a list of floats) as a float: a
    config or the command line may write ``25`` for ``25.0`` (Hydra reads ``knob=25`` as an
    integer), and the two must be one estimator with one result key, not two cells."""
    import typing

    hints = knob_hints(cls)

    def as_float(v: Any) -> Any:
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v

    out = dict(kwargs)
    for name, value in kwargs.items():
        hint = hints.get(name)
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        if hint is float or (hint is not None and origin is not tuple and float in args and
                             all(a in (float, type(None)) for a in args)):
            out[name] = as_float(value)
        elif origin is tuple and args and all(a in (float, Ellipsis) for a in args) \
                and isinstance(value, (list, tuple)):
            out[name] = type(value)(as_float(v) for v in value)
    return out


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
    # Nested targets are resolved (refused unless allowed) before any type check, so that a
    # hostile _target_ is always reported as such, whatever knob it hides in.
    for k, v in kwargs.items():
        if isinstance(v, Mapping) and "_target_" in v:
            resolve_target(v["_target_"], f"{where}.{k}")
    check_knob_types(cls, kwargs, where, group)
    kwargs = float_knobs(cls, kwargs)
    for k, v in list(kwargs.items()):
        if isinstance(v, Mapping) and "_target_" in v:
            kwargs[k] = instantiate(v, f"{where}.{k}")
        elif isinstance(v, Mapping) and nested_class(cls, k) is not None:
            kwargs[k] = _nested(cls, k, v, where, group)
    try:
        return cls(**kwargs)
    except ArmtrakError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(where, "knobs", f"{cls.__name__} refused them ({exc})",
                          f"knobs are: {knob_table(cls)}") from None


def _nested(cls: type, name: str, values: Mapping[str, Any], where: str, group: str | None) -> Any:
    """A knob whose default is a dataclass, given as a mapping of some of its knobs (a config
    that leaves the node out, plus orientation.fdm.window_s=1 on the command line): the class
    default with those knobs replaced, so that the unset ones keep the class's values."""
    default = knob_default(cls, name)
    inner = type(default)
    valid = knob_names(inner)
    unknown = [str(k) for k in values if k not in valid]
    if unknown:
        prefix = f"{group}.{name}." if group else f"{name}."
        raise ConfigError(where, f"{name}.{unknown[0]}", f"is not a knob of {inner.__name__}",
                          f"use one of: {knob_table(inner)} (e.g. {prefix}{valid[0]}=...)")
    check_knob_types(inner, values, where, f"{group}.{name}" if group else name)
    kwargs = float_knobs(inner, {str(k): v for k, v in values.items()})
    for k, v in list(kwargs.items()):
        if isinstance(v, Mapping) and "_target_" in v:
            kwargs[k] = instantiate(v, f"{where}.{name}.{k}")
        elif isinstance(v, Mapping) and nested_class(inner, k) is not None:
            kwargs[k] = _nested(inner, k, v, where, f"{group}.{name}" if group else name)
    try:
        return dataclasses.replace(default, **kwargs)
    except ArmtrakError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(where, name, f"{inner.__name__} refused {dict(values)!r} ({exc})",
                          f"knobs are: {knob_table(inner)}") from None


def unknown_name_error(group: str, name: str, conf_dir: Path = CONF_DIR,
                       options: list[str] | None = None) -> ConfigError:
    options = options if options is not None else group_names(group, conf_dir)
    return ConfigError(f"config group '{group}'", group, f"there is no {group} called '{name}'",
                       f"choose one of: {', '.join(options) or '(none installed)'} "
                       f"(files {group}/NAME.yaml under {CONF_DIR.name}/)")


def load_config(group: str, name: str, conf_dir: Path = CONF_DIR) -> dict[str, Any]:
    """conf/GROUP/NAME.yaml as a plain, resolved dict; an unknown name lists the valid ones."""
    path = Path(conf_dir) / group / f"{name}.yaml"
    if not isinstance(name, str) or not name or not path.is_file():
        raise unknown_name_error(group, str(name), conf_dir)
    return OmegaConf.to_container(OmegaConf.load(path), resolve=True)


def suite_members(name: str, conf_dir: Path = CONF_DIR) -> list[str]:
    """The estimator configs of conf/suite/NAME.yaml, in its order (its defaults list entries
    ``/estimator@estimators.LABEL: CONFIG``); each must exist in conf/estimator/."""
    where = f"conf/suite/{name}.yaml"
    out = []
    for entry in load_config("suite", name, conf_dir).get("defaults", []):
        if not (isinstance(entry, dict) and len(entry) == 1):
            continue  # e.g. _self_
        (key, config), = entry.items()
        if not str(key).startswith("/estimator@"):
            continue
        if str(config) not in group_names("estimator", conf_dir):
            raise ConfigError(where, str(key), f"names estimator config '{config}', which does not exist",
                              f"choose one of: {', '.join(group_names('estimator', conf_dir))}")
        out.append(str(config))
    return out


def build(group: str, name: str, overrides: Mapping[str, Any] | None = None, where: str | None = None,
          known_only: bool = False, conf_dir: Path = CONF_DIR) -> Any:
    """The one way to build a component from its config: conf/GROUP/NAME.yaml, then ``overrides``
    (dotted keys reach nested configs: ``{"fused.kind": "game_rotation_vector"}``), instantiated
    safely (``instantiate``: allowed targets of the group's kind, knobs checked).

    ``known_only``: drop the overrides whose first key is not a knob of the class, so that one
    setting can be applied to several estimators of which only some have the knob (a grid
    spacing, a posterior temperature)."""
    cfg = OmegaConf.create(load_config(group, name, conf_dir))
    where = where or f"{group} '{name}'"
    if overrides:
        have = set(knob_names(resolve_target(cfg.get("_target_"), where, group))) if known_only else None
        for key, value in overrides.items():
            if have is None or str(key).split(".")[0] in have:
                OmegaConf.update(cfg, str(key), value, force_add=True)
    return instantiate(cfg, where, group)
