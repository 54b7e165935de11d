"""Safe loading audit (issue 7 item 4).

1. No code path of the package unpickles or evaluates data: the source of armtrak_bench/ and
   estimators/ is parsed (ast, so comments and docstrings that *mention* pickle do not count) and
   every pickle-family import, ``allow_pickle=True``, ``np.load`` without ``allow_pickle=False``,
   ``eval``/``exec``, unsafe ``yaml`` loading, ``shell=True`` and Hydra's own ``instantiate``
   (which imports any ``_target_``) is a failure. The checker is itself tested on snippets.
2. Trace ids become file names only after validation: hostile ids are refused, and every id
   that is accepted is a single, ordinary path component.
3. A cached .npz carrying a pickle payload is refused without running it.
4. Configs instantiate only documented targets (armtrak_bench.registry, the fault configs), and
   every ``_target_`` shipped in conf/ is a class defined under an allowed package.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.paths import CONF_DIR, PROJECT_ROOT
from armtrak_bench.types import SensorStream, Trace

PACKAGES = ("armtrak_bench", "estimators")

PICKLE_MODULES = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "shelve", "marshal", "joblib"}
UNSAFE_CALL_ATTRS = {"read_pickle", "unsafe_load", "full_load", "load_all", "unsafe_load_all"}
SAFE_YAML_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "CBaseLoader"}
HYDRA_INSTANTIATORS = {"instantiate", "call", "get_class", "get_method", "get_object", "_locate"}
DYNAMIC_IMPORT_OK = {"armtrak_bench/registry.py", "armtrak_bench/evaluation/warmup.py"}
"""Files allowed to import a module named by a variable, each checking the name first against its
own table (the registry's targets; the warm-up's kernel families, ``warmup._dispatcher``)."""
PICKLE_IPC_OK = {"armtrak_bench/evaluation/warmup.py"}
"""Files allowed to use pickle, for inter-process hand-over only: the parallel warm-up passes its
own estimator objects to a child process it starts, through a private temporary folder (mode
0700, removed afterwards), as multiprocessing does. No file that the package did not write in
the same run is ever unpickled; test_warmup_unpickles_only_what_it_wrote_itself checks the
warm-up's use."""


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return f"{base}.{node.attr}" if base else node.attr
    return ""


def _kw(call: ast.Call, name: str):
    for k in call.keywords:
        if k.arg == name:
            return k.value
    return None


def unsafe_patterns(source: str, rel_path: str = "<snippet>") -> list[str]:
    """Every unsafe loading pattern in one module's source, as 'path:line: what'."""
    found = []
    tree = ast.parse(source)

    def flag(node, what):
        found.append(f"{rel_path}:{node.lineno}: {what}")

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PICKLE_MODULES and not (
                        alias.name == "pickle" and rel_path in PICKLE_IPC_OK):
                    flag(node, f"imports {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if mod.split(".")[0] in PICKLE_MODULES:
                flag(node, f"imports from {mod}")
            if mod.startswith("hydra.utils") and any(a.name in HYDRA_INSTANTIATORS for a in node.names):
                flag(node, "imports Hydra's instantiate (use armtrak_bench.registry.instantiate)")
        elif isinstance(node, ast.Call):
            name = _dotted(node.func)
            last = name.rsplit(".", 1)[-1]
            allow = _kw(node, "allow_pickle")
            if allow is not None and not (isinstance(allow, ast.Constant) and allow.value is False):
                flag(node, f"{name}(allow_pickle=...) other than False")
            if name in ("np.load", "numpy.load") and allow is None:
                flag(node, f"{name} without allow_pickle=False")
            if name in ("eval", "exec", "__import__", "builtins.eval", "builtins.exec"):
                flag(node, f"calls {name}")
            if name in ("yaml.load",):
                loader = _kw(node, "Loader") or (node.args[1] if len(node.args) > 1 else None)
                if loader is None or _dotted(loader).rsplit(".", 1)[-1] not in SAFE_YAML_LOADERS:
                    flag(node, "yaml.load without a safe Loader (use yaml.safe_load)")
            if last in UNSAFE_CALL_ATTRS and ("yaml" in name or "pd" in name or "pandas" in name):
                flag(node, f"calls {name}")
            if name in ("torch.load", "os.system", "os.popen"):
                flag(node, f"calls {name}")
            shell = _kw(node, "shell")
            if shell is not None and not (isinstance(shell, ast.Constant) and shell.value is False):
                flag(node, f"{name}(shell=...)")
            if name.startswith("hydra.utils.") and last in HYDRA_INSTANTIATORS:
                flag(node, f"calls {name} (use armtrak_bench.registry.instantiate)")
            if name in ("importlib.import_module", "import_module") and rel_path not in DYNAMIC_IMPORT_OK:
                if not (node.args and isinstance(node.args[0], ast.Constant)):
                    flag(node, "imports a module named by a variable outside the registry")
    return found


def package_sources() -> list[Path]:
    files = [p for pkg in PACKAGES for p in sorted((PROJECT_ROOT / pkg).rglob("*.py"))]
    return [p for p in files if "__pycache__" not in p.parts]


# ---------------------------------------------------------------- 1. the source audit


@pytest.mark.parametrize("snippet", [
    "import pickle",
    "import cPickle as p",
    "from joblib import load",
    "import numpy as np\nnp.load('x.npy')",
    "import numpy as np\nnp.load('x.npz', allow_pickle=True)",
    "import numpy\nnumpy.load(f, mmap_mode='r')",
    "np.load(f, allow_pickle=flag)",
    "np.save(f, a, allow_pickle=True)",
    "eval('1 + 1')",
    "exec(code)",
    "__import__(name)",
    "import yaml\nyaml.load(text)",
    "import yaml\nyaml.load(text, Loader=yaml.Loader)",
    "yaml.load(text, yaml.FullLoader)",
    "yaml.unsafe_load(text)",
    "yaml.full_load(text)",
    "import pandas as pd\npd.read_pickle('x')",
    "torch.load('w.pt')",
    "import subprocess\nsubprocess.run(cmd, shell=True)",
    "os.system('ls')",
    "from hydra.utils import instantiate",
    "import hydra\nhydra.utils.instantiate(cfg)",
    "import importlib\nimportlib.import_module(cfg.target)",
])
def test_the_checker_flags_each_unsafe_pattern(snippet):
    assert unsafe_patterns(snippet), f"not flagged: {snippet!r}"


@pytest.mark.parametrize("snippet", [
    "import numpy as np\nnp.load(path, allow_pickle=False)",
    "import yaml\nyaml.safe_load(text)",
    "yaml.load(text, Loader=yaml.SafeLoader)",
    "yaml.load(text, Loader=CSafeLoader)",
    "ast.literal_eval(text)",
    "model.eval()",
    "subprocess.run(['git', 'rev-parse', 'HEAD'], shell=False)",
    "importlib.import_module('armtrak_bench.hmm.compiled')",
    '"""Files are plain JSON (no pickle), never eval()."""',
    "# import pickle",
])
def test_the_checker_passes_safe_code(snippet):
    assert unsafe_patterns(snippet) == []


def test_package_has_no_unsafe_loading():
    files = package_sources()
    names = {p.relative_to(PROJECT_ROOT).as_posix() for p in files}
    # The audit must actually see the package (a wrong root would pass vacuously).
    assert {"armtrak_bench/types.py", "armtrak_bench/registry.py", "armtrak_bench/datasets/faults.py"} <= names
    problems = []
    for path in files:
        rel = path.relative_to(PROJECT_ROOT).as_posix()
        problems += unsafe_patterns(path.read_text(encoding="utf-8"), rel)
    assert not problems, "unsafe loading:\n" + "\n".join(problems)


def test_warmup_unpickles_only_what_it_wrote_itself():
    """The one pickle exemption (PICKLE_IPC_OK): warmup.py writes its payload into a
    tempfile.TemporaryDirectory (private, removed) and its child reads the path it is given;
    nothing else in the module loads a pickle, and it refuses kernel names not in its table."""
    from armtrak_bench.evaluation import warmup

    source = (PROJECT_ROOT / "armtrak_bench/evaluation/warmup.py").read_text(encoding="utf-8")
    tree = ast.parse(source)
    loads = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and _dotted(n.func) in ("pickle.loads", "pickle.load")]
    dumps = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and _dotted(n.func) in ("pickle.dumps", "pickle.dump")]
    assert len(loads) == 1 and len(dumps) == 1
    child = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "_child")
    assert loads[0] in list(ast.walk(child))  # only the child unpickles, the file it was handed
    assert any(isinstance(n, ast.Call) and _dotted(n.func) == "tempfile.TemporaryDirectory"
               for n in ast.walk(tree))
    with pytest.raises(ValueError, match="not a kernel"):
        warmup._dispatcher("os:system")


# ---------------------------------------------------------------- 2. trace ids


def _trace(trace_id: str) -> Trace:
    t = np.arange(3) * 0.01
    s = SensorStream("accel", t, np.zeros((3, 3)), "m/s^2")
    return Trace(trace_id=trace_id, arm=ArmLengths(0.3, 0.25), accel=s,
                 gyro=SensorStream("gyro", t, np.zeros((3, 3)), "rad/s"))


HOSTILE_IDS = ["", ".", "..", "../x", "../../etc/passwd", "a/b", "a\\b", "/abs", ".hidden",
               "-rf", "a b", "a\x00b", "a\nb", "trace\n", "C:x", "é", "x" * 201, "a/../b", "~user",
               "a:b", "a*b", "$(rm)", "a;b"]


@pytest.mark.parametrize("trace_id", HOSTILE_IDS)
def test_hostile_trace_ids_are_refused(trace_id):
    with pytest.raises(DataError) as err:
        _trace(trace_id)
    assert err.value.field == "trace_id" and "file name" in str(err.value)


@pytest.mark.parametrize("trace_id", ["s01_a01_t01", "free_form.3", "u-1", "A", "x" * 200, "0..1"])
def test_ordinary_trace_ids_are_accepted(trace_id):
    assert _trace(trace_id).trace_id == trace_id


@settings(max_examples=100, deadline=None)
@given(st.text(min_size=0, max_size=12))
def test_every_accepted_trace_id_is_one_plain_path_component(trace_id):
    try:
        _trace(trace_id)
    except DataError:
        return
    assert trace_id not in ("", ".", "..")
    assert Path(trace_id).name == trace_id and len(Path(trace_id).parts) == 1
    assert not any(sep and sep in trace_id for sep in ("/", "\\", os.sep, os.altsep, "\x00"))
    assert not trace_id.startswith((".", "-", "~"))
    assert trace_id.isascii() and trace_id.isprintable()


def test_cache_files_of_accepted_ids_stay_in_their_folder():
    from armtrak_bench.datasets.cache import cache_path
    from armtrak_bench.paths import cache_dir

    for trace_id in ("s01", "0..1", "a.b-c_d"):
        p = cache_path("sim", "v1", trace_id)
        assert p.parent == cache_dir() / "sim" / "v1" and p.name == f"{trace_id}.npz"


@pytest.mark.parametrize("where", ["dataset_name", "version", "trace_id"])
@pytest.mark.parametrize("part", ["../x", "a/b", "..", ".", ""])
def test_cache_path_never_leaves_its_folder(where, part):
    """Each part of a cache path is one component directly under its parent, whatever it is."""
    from armtrak_bench.datasets.cache import cache_path
    from armtrak_bench.paths import cache_dir

    args = {"dataset_name": "sim", "version": "v1", "trace_id": "t1", where: part}
    p = cache_path(**args)
    rel = p.resolve().relative_to(cache_dir().resolve())  # raises if it escaped
    assert len(rel.parts) == 3, rel


class _Payload:
    """Unpickling this creates a marker file: proof that a loader ran the pickle."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_cached_trace_with_a_pickle_payload_is_refused_unrun(tmp_path):
    from armtrak_bench.datasets.cache import load_trace, save_trace

    good = tmp_path / "good.npz"
    save_trace(good, _trace("t1"), key="k")
    assert load_trace(good, key="k").trace_id == "t1"
    marker = tmp_path / "pwned"
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array([_Payload(marker)], dtype=object)  # stored with pickle by np.savez
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(DataError, match="cannot be read"):
        load_trace(bad, key="k")
    assert not marker.exists(), "the loader unpickled the payload"


# ---------------------------------------------------------------- 4. config targets


@pytest.mark.parametrize("target", ["os.system", "builtins.eval", "subprocess.Popen", "pathlib.Path",
                                    "armtrak_bench_evil.X", "estimatorsX.y.Z", "", None, 3])
def test_registry_refuses_undocumented_targets(target):
    from armtrak_bench import registry

    with pytest.raises(ConfigError) as err:
        registry.resolve_target(target, "test", None)
    assert err.value.field == "_target_"


def test_registry_refuses_the_wrong_kind_for_a_group():
    from armtrak_bench import registry

    with pytest.raises(ConfigError, match="is not a Estimator|is not an Estimator"):
        registry.resolve_target("armtrak_bench.orientation.sources.OracleOrientation", "test", "estimator")
    with pytest.raises(ConfigError):
        registry.resolve_target("armtrak_bench.datasets.faults.rotate_view", "test", None)  # a function


def test_registry_refuses_a_hostile_nested_target():
    from armtrak_bench import registry

    cfg = {"_target_": "armtrak_bench.orientation.sources.OracleOrientation",
           "noise_deg": {"_target_": "os.system", "command": "touch pwned"}}
    with pytest.raises(ConfigError) as err:
        registry.instantiate(cfg, "orientation 'x'", "orientation")
    assert err.value.field == "_target_"


def test_registry_refuses_classes_only_reexported_by_the_package():
    from armtrak_bench import registry

    with pytest.raises(ConfigError):
        registry.resolve_target("armtrak_bench.paths.Path", "test", None)


def _targets(node, where):
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "_target_":
                yield where, v
            yield from _targets(v, f"{where}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _targets(v, f"{where}[{i}]")


def test_every_shipped_config_target_is_a_documented_class():
    import inspect

    from omegaconf import OmegaConf

    from armtrak_bench import registry

    from armtrak_bench.datasets import faults

    seen = 0
    for path in sorted(CONF_DIR.rglob("*.yaml")):
        if "hydra" in path.relative_to(CONF_DIR).parts:
            continue  # launcher plugins: Hydra's own, not instantiated by the project
        cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        for where, target in _targets(cfg, path.relative_to(CONF_DIR).as_posix()):
            seen += 1
            if path.parent.name == "faults":
                assert target in faults.TARGETS, where
                continue
            cls = registry.resolve_target(target, where, None)
            assert inspect.isclass(cls), where
            assert cls.__module__.startswith(("armtrak_bench", "estimators")), (where, cls.__module__)
    assert seen >= 10, "the audit found almost no targets: wrong conf folder?"


@pytest.mark.parametrize("override", [
    # Nested, on a real knob: the registry refuses it on its way down (the top-level case is
    # test_registry_refuses_undocumented_targets; one CLI run keeps the suite fast).
    "estimator.prior={_target_: os.system, command: 'touch MARKER'}",
])
def test_cli_refuses_an_undocumented_target_before_running(tmp_path, override):
    env = dict(os.environ, ARMTRAK_CACHE=str(tmp_path / "cache"))
    env.pop("HYDRA_FULL_ERROR", None)
    marker = tmp_path / "pwned"
    proc = subprocess.run(
        [sys.executable, "-m", "armtrak_bench.commands.cli", "estimator=averaging",
         override.replace("MARKER", str(marker)),
         f"results_dir={tmp_path / 'runs'}", f"hydra.run.dir={tmp_path / 'hydra'}"],
        capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    message = " ".join(proc.stderr.split())  # the CLI wraps its message at 100 columns
    assert "not a documented target" in message and "Traceback" not in message
    assert not marker.exists()
    assert not (tmp_path / "runs").exists(), "a cell ran although the config was refused"
