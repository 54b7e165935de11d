"""The results store: one schema-versioned JSON file per finished cell, written atomically.

A cell is (estimator, knob hash, dataset name and version, orientation source and its knobs,
seed, prior mode). Its file name is derived from the cell key, so a re-run finds a finished cell
by name and skips it: a sweep killed at any moment (even SIGKILL) resumes with nothing lost,
duplicated or corrupt, because

- a result is first written to a temporary file in the same directory, flushed and fsynced, and
  only then renamed onto its final name with ``os.replace`` (atomic on POSIX); the directory is
  fsynced so that the rename itself survives a power cut;
- temporary files (``.tmp-*``) are never read as results; ones left by a dead writer are removed;
- a final file exists only once it is complete, so "exists" means "finished".

Files are plain JSON (no pickle); non-finite numbers are stored as null. Old schema versions keep
loading through ``_MIGRATIONS``; ``tests/golden/`` holds a committed historic file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import logging
import math
import os
import platform
import re
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .errors import DataError

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
"""Bump when the document layout changes, and add a migration from the previous version."""

TEMP_PREFIX = ".tmp-"
STALE_TEMP_S = 24 * 3600.0
"""A temp file older than this is removed even if its writer cannot be checked (other host)."""

PACKAGES = ("armtrak-bench", "numpy", "scipy", "pandas", "hydra-core", "omegaconf", "numba",
            "filterpy", "ahrs")


# ---------------------------------------------------------------------------------------------
# Canonical JSON and hashes


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types for numpy values, dataclasses, mappings and paths; NaN/inf become None."""
    if isinstance(obj, float) or isinstance(obj, np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"_type": type(obj).__qualname__,
                **{f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if hasattr(obj, "items"):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v) for v in items]
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def canonical_json(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def stable_hash(obj: Any, n: int = 16) -> str:
    """A short hex digest of the canonical JSON of obj (stable across runs and machines)."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


# ---------------------------------------------------------------------------------------------
# Cell keys


@dataclass(frozen=True)
class CellKey:
    """Identifies one result file. Two runs with equal keys compute the same thing."""

    estimator: str
    """Registered estimator name (its conf/estimator/NAME.yaml)."""
    knob_hash: str
    """stable_hash of the estimator's knobs (and code version, if it declares one)."""
    dataset: str
    dataset_version: str
    orientation: str
    orientation_hash: str
    seed: int
    prior: str = "none"

    @property
    def cell_id(self) -> str:
        return stable_hash(dataclasses.asdict(self), 20)

    @property
    def file_name(self) -> str:
        slug = "__".join(_slug(s) for s in (self.estimator, self.dataset, self.orientation))
        return f"{slug}__s{self.seed}__{self.cell_id}.json"


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.\-]+", "-", str(s))[:40] or "x"


def result_path(store_dir: Path, key: CellKey) -> Path:
    return Path(store_dir) / key.file_name


# ---------------------------------------------------------------------------------------------
# Atomic writes


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # some filesystems do not allow opening a directory
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, doc: Any) -> Path:
    """Write doc as JSON to path so that path is either absent, the old file, or complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(to_jsonable(doc), indent=1, sort_keys=False, allow_nan=False) + "\n"
    prefix = f"{TEMP_PREFIX}{socket.gethostname()}-{os.getpid()}-"
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".json", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)
    return path


def clean_stale_temp_files(store_dir: Path) -> list[Path]:
    """Remove temp files whose writer died (same host, pid gone) or that are older than a day.

    A temp file of a live writer (another worker of the same sweep) is left alone.
    """
    removed = []
    store_dir = Path(store_dir)
    if not store_dir.is_dir():
        return removed
    host = socket.gethostname()
    for p in store_dir.glob(f"{TEMP_PREFIX}*"):
        m = re.match(re.escape(TEMP_PREFIX) + r"(.*)-(\d+)-[^-]*$", p.name)
        stale = False
        try:
            stale = time.time() - p.stat().st_mtime > STALE_TEMP_S
        except FileNotFoundError:
            continue
        if m and m.group(1) == host and not _pid_alive(int(m.group(2))):
            stale = True
        if stale:
            try:
                p.unlink()
                removed.append(p)
                log.info("removed the unfinished temp file %s", p.name)
            except FileNotFoundError:
                pass
    return removed


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---------------------------------------------------------------------------------------------
# Provenance


def package_versions() -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_revision() -> dict[str, Any]:
    """The checkout's commit and whether it has uncommitted changes (None outside git)."""
    from .paths import PROJECT_ROOT

    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return {"revision": None, "dirty": None}
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=10)
        return {"revision": rev.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}


def environment() -> dict[str, Any]:
    return {"packages": package_versions(), "python": platform.python_version(),
            "platform": platform.platform(), "git": git_revision()}


def make_document(key: CellKey, config: Any, traces: list[dict], aggregates: list[dict],
                  knobs: Mapping[str, Any] | None = None, env: dict | None = None) -> dict:
    """A result document of the current schema version."""
    return {
        "schema_version": SCHEMA_VERSION,
        "cell_id": key.cell_id,
        "key": dataclasses.asdict(key),
        "knobs": to_jsonable(dict(knobs or {})),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "config": to_jsonable(config),
        "environment": env if env is not None else environment(),
        "traces": traces,
        "aggregates": aggregates,
    }


# ---------------------------------------------------------------------------------------------
# Loading

REQUIRED = ("schema_version", "cell_id", "key", "knobs", "config", "traces", "aggregates")

# version -> function upgrading a document of that version to version + 1.
_MIGRATIONS: dict[int, Callable[[dict], dict]] = {}


def load_result(path: Path) -> dict:
    """One result document, validated and upgraded to the current schema."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(str(path), "file", "does not exist", "check the results directory") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(str(path), "file", f"is not valid JSON ({exc})",
                        "delete it; the cell is recomputed on the next run") from None
    if not isinstance(doc, dict) or "schema_version" not in doc:
        raise DataError(str(path), "schema_version", "is missing", "this is not an armtrak-bench result")
    version = doc["schema_version"]
    if not isinstance(version, int) or version > SCHEMA_VERSION or version < 1:
        raise DataError(str(path), "schema_version",
                        f"is {version!r}; this armtrak-bench reads versions 1..{SCHEMA_VERSION}",
                        "upgrade armtrak-bench to read newer result files")
    while version < SCHEMA_VERSION:
        doc = _MIGRATIONS[version](doc)
        version = doc["schema_version"]
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise DataError(str(path), missing[0], "is missing", "delete the file; the cell is recomputed")
    return doc


def find_finished(store_dir: Path, key: CellKey) -> dict | None:
    """The stored result of a cell, or None if it has not finished.

    A file that exists but does not load (it cannot come from this store's atomic writes, but
    may from a copied or hand-edited file) is renamed to ``*.corrupt`` and treated as missing.
    """
    path = result_path(store_dir, key)
    if not path.exists():
        return None
    try:
        doc = load_result(path)
    except DataError as exc:
        log.warning("%s; recomputing the cell", exc)
        os.replace(path, path.with_suffix(".corrupt"))
        return None
    if doc["cell_id"] != key.cell_id:
        log.warning("%s holds cell %s, not %s; recomputing", path, doc["cell_id"], key.cell_id)
        os.replace(path, path.with_suffix(".corrupt"))
        return None
    return doc


def result_files(results_dir: Path) -> list[Path]:
    """Every finished result file under results_dir (recursively), temp files excluded."""
    return sorted(p for p in Path(results_dir).rglob("*.json") if not p.name.startswith(TEMP_PREFIX))


def _key_columns(doc: dict) -> dict[str, Any]:
    key = doc["key"]
    cols = {"cell_id": doc["cell_id"], "schema_version": doc["schema_version"],
            "estimator": key["estimator"], "knob_hash": key["knob_hash"], "dataset": key["dataset"],
            "dataset_version": key["dataset_version"], "orientation": key["orientation"],
            "seed": key["seed"], "prior": key.get("prior", "none"),
            "created_utc": doc.get("created_utc")}
    for name, value in (doc.get("knobs") or {}).items():
        if name != "_target_" and not isinstance(value, (dict, list)):
            cols[f"knob.{name}"] = value
    return cols


def _value(v: Any) -> float:
    return float("nan") if v is None else float(v)


def tidy_rows(doc: dict) -> Iterable[dict]:
    """Long rows: one per (level, session or trace, metric)."""
    base = _key_columns(doc)
    for tr in doc["traces"]:
        for metric, value in tr["metrics"].items():
            yield {**base, "level": "trace", "session": tr.get("session"), "trace_id": tr["trace_id"],
                   "user": tr.get("user"), "gesture": tr.get("gesture"), "n_traces": 1,
                   "metric": metric, "value": _value(value)}
    for agg in doc["aggregates"]:
        for metric, value in agg["metrics"].items():
            yield {**base, "level": "session", "session": agg["session"], "trace_id": None,
                   "user": None, "gesture": None, "n_traces": agg["n_traces"],
                   "metric": metric, "value": _value(value)}


def load_results(results_dir: Path | Iterable[Path]):
    """Every result under results_dir as one tidy pandas DataFrame.

    One row per (cell, level, session or trace, metric): ``level`` is 'trace' (per-trace metrics)
    or 'session' (pooled over the traces of a session; session 'all' pools every trace). Key
    columns: cell_id, estimator, knob_hash, dataset, dataset_version, orientation, seed, prior,
    plus one ``knob.NAME`` column per scalar estimator knob. NaN marks a metric that could not be
    computed, never a missing cell (a missing cell has no rows).
    """
    files = (result_files(results_dir) if isinstance(results_dir, (str, Path))
             else [Path(p) for p in results_dir])
    return frame_from_documents(load_result(path) for path in files)


def frame_from_documents(docs: Iterable[dict]):
    """The tidy DataFrame of load_results, from documents already in memory."""
    import pandas as pd

    rows = [row for doc in docs for row in tidy_rows(doc)]
    cols = ["cell_id", "schema_version", "estimator", "knob_hash", "dataset", "dataset_version",
            "orientation", "seed", "prior", "created_utc", "level", "session", "trace_id", "user",
            "gesture", "n_traces", "metric", "value"]
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=cols)
    knob_cols = sorted(c for c in df.columns if c.startswith("knob."))
    # The same cell found twice (a run dir's copy beside the store) counts once.
    df = df.drop_duplicates(subset=["cell_id", "level", "session", "trace_id", "metric"])
    return df[cols + knob_cols].reset_index(drop=True)


def summary_table(df, sessions: bool = True):
    """Wide table: one row per (cell, session) with one column per metric."""
    import pandas as pd

    sub = df[df["level"] == "session"]
    if not sessions:
        sub = sub[sub["session"] == "all"]
    if sub.empty:
        return pd.DataFrame()
    index = ["estimator", "dataset", "session", "orientation", "seed", "prior", "knob_hash", "n_traces"]
    # unstack, not pivot_table: a pivot with dropna=False makes every combination of the index.
    wide = sub.set_index(index + ["metric"])["value"].unstack("metric")
    wide.columns.name = None
    return wide.reset_index()
