"""The results store: one schema-versioned JSON file per finished cell, written atomically.

A cell is (estimator, knob hash, dataset name and version, orientation source and its knobs,
seed, prior mode). Its file name is derived from the cell key, so a re-run finds a finished cell
by name and skips it: a sweep killed at any moment (even SIGKILL) resumes with nothing lost,
duplicated or corrupt, because

- a result is first written to a temporary file in the same directory, flushed and fsynced, and
  only then renamed onto its final name with ``os.replace`` (atomic on POSIX); the directory is
  fsynced so that the rename itself survives a power cut;
- temporary files (``.tmp-*``) are never read as results; ones left by a dead writer are removed;
- a final file exists only once it is complete, so "exists" means "finished";
- a stored file is reused only after a full check against the cell (check_cell_document: schema
  version, required keys and types, its key, one record per trace of the dataset); one that fails
  (copied, hand-edited, from another version) is kept aside as NAME.json.broken-TIMESTAMP with a
  warning and the cell is recomputed: never silently trusted, never silently overwritten.

The output folders of a run are checked before any work (check_output_dir and friends), so a
store that cannot be written is refused before the first cell is computed, not after.

Files are plain JSON (no pickle); non-finite numbers are stored as null. Old schema versions keep
loading through ``_MIGRATIONS``; ``tests/golden/`` holds a committed historic file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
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

from armtrak_bench.errors import ArmtrakError, ConfigError, DataError
from armtrak_bench.hashing import canonical_json, stable_hash, to_jsonable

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


# to_jsonable, canonical_json and stable_hash live in armtrak_bench.hashing (imported above).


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
# Paths given on a command line or in a config, checked before any work starts


def _existing_ancestor(path: Path) -> Path:
    """The path itself or its nearest ancestor that exists (a file or a folder)."""
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _can_write_in(folder: Path) -> str | None:
    """None if a file can be created in the folder, else why not. os.access alone is not enough:
    root passes every permission check but not a read-only filesystem, so a file is really made
    (an anonymous temporary file, gone when closed)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return "is not writable"
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return f"is not writable ({exc.strerror or exc})"
    return None


def check_output_dir(path: str | Path, key: str, where: str = "config", fix: str | None = None) -> Path:
    """The folder ``path`` (``key`` names it in messages), after checking that it exists and is
    writable or can be created; ConfigError naming the key, the path and the problem otherwise.
    Nothing is created, so a refused command line leaves no trace."""
    p = Path(path).expanduser()
    fix = fix or f"set {key} to a folder that you can write, or remove what is in the way"
    if os.path.lexists(p) and not p.is_dir():
        raise ConfigError(where, key, f"'{p}' is a file, not a folder (a file is in the way)", fix)
    base = _existing_ancestor(p)
    if not base.is_dir():
        raise ConfigError(where, key, f"'{p}' cannot be created: '{base}' is a file, not a folder "
                          "(a file is in the way)", fix)
    why = _can_write_in(base)
    if why:
        what = f"'{p}' {why}" if base == p else f"'{p}' cannot be created: '{base}' {why}"
        raise ConfigError(where, key, what, fix)
    return p


def check_output_file(path: str | Path, key: str, where: str = "command line", fix: str | None = None) -> Path:
    """The file ``path``, after checking that it can be written: not a folder, its folder writable
    or creatable (see check_output_dir)."""
    p = Path(path).expanduser()
    fix = fix or f"give {key} a file path in a folder that you can write"
    if p.is_dir():
        raise ConfigError(where, key, f"'{p}' is a folder, not a file", fix)
    base = _existing_ancestor(p.parent)
    if not base.is_dir():
        raise ConfigError(where, key, f"'{p}' cannot be created: '{base}' is a file, not a folder "
                          "(a file is in the way)", fix)
    why = _can_write_in(base)
    if why:
        raise ConfigError(where, key, f"'{p}' cannot be written: '{base}' {why}", fix)
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(where, key, f"'{p}' is not writable", fix)
    return p


def command_line_error(prog: str, exc: ArmtrakError) -> int:
    """Print a bad path or value of an argparse command as one paragraph on stderr; return the
    exit code 2 (bad command-line use), the code argparse itself uses."""
    import sys

    print(f"{prog}: error: {exc}", file=sys.stderr)
    return 2


def _missing(p: Path) -> str:
    base = _existing_ancestor(p)
    if base != p and os.path.lexists(base) and not base.is_dir():
        return f"'{p}' does not exist: '{base}' is a file, not a folder"
    return f"'{p}' does not exist"


def check_input_dir(path: str | Path, key: str, where: str = "command line", fix: str | None = None) -> Path:
    """The existing, readable folder ``path``; ConfigError naming the key otherwise."""
    p = Path(path).expanduser()
    fix = fix or f"give {key} an existing folder"
    if not p.exists():
        raise ConfigError(where, key, _missing(p), fix)
    if not p.is_dir():
        raise ConfigError(where, key, f"'{p}' is a file, not a folder", fix)
    if not os.access(p, os.R_OK | os.X_OK):
        raise ConfigError(where, key, f"'{p}' is not readable", fix)
    return p


def check_input_file(path: str | Path, key: str, where: str = "command line", fix: str | None = None) -> Path:
    """The existing, readable file ``path``; ConfigError naming the key otherwise."""
    p = Path(path).expanduser()
    fix = fix or f"give {key} an existing file"
    if not p.exists():
        raise ConfigError(where, key, _missing(p), fix)
    if p.is_dir():
        raise ConfigError(where, key, f"'{p}' is a folder, not a file", fix)
    if not os.access(p, os.R_OK):
        raise ConfigError(where, key, f"'{p}' is not readable", fix)
    return p


# ---------------------------------------------------------------------------------------------
# Provenance


def package_versions(names: Iterable[str] = PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution in ``names`` (None where it is not installed)."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_revision() -> dict[str, Any]:
    """The checkout's commit and whether it has uncommitted changes (None outside git)."""
    from armtrak_bench.paths import PROJECT_ROOT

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
    except OSError as exc:  # a folder at the name, no permission, an I/O error
        raise DataError(str(path), "file", f"cannot be read ({exc.strerror or exc})",
                        "check the file; a stored cell that cannot be read is recomputed") from None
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


# ---------------------------------------------------------------------------------------------
# Reusing a stored cell: validated in full, a broken file kept aside


BROKEN_INFIX = ".broken-"
"""A stored cell that cannot be reused is renamed NAME.json.broken-TIMESTAMP: it no longer ends
in .json, so no loader or glob reads it as a result, and its content stays for inspection."""


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check_cell_document(doc: Any, key: CellKey, where: str = "result", file_name: str | None = None,
                        trace_ids: Iterable[str] | None = None) -> None:
    """Raise DataError unless ``doc`` is a complete result of exactly this cell: the current schema
    version, every required key with its type, its key fields equal to ``key`` (and to the file
    name), one trace record per trace of the dataset (``trace_ids``, when given) and the session
    aggregates with one 'all' entry over every trace. Reusing anything less would put a partial or
    foreign cell into the tables."""

    def fail(field: str, problem: str):
        raise DataError(where, field, problem, "the cell is recomputed when it runs again")

    def typed(value: Any, types: tuple, field: str, what: str) -> None:
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            fail(field, f"is {type(value).__name__} {_short(value)}, not {what}")

    def metrics(m: Any, field: str) -> None:
        typed(m, (dict,), field, "a mapping of metric -> number")
        for name, v in m.items():
            if v is not None:
                typed(v, (int, float), f"{field}.{name}", "a number or null")

    typed(doc, (dict,), "document", "a JSON object")
    if doc.get("schema_version") != SCHEMA_VERSION:
        fail("schema_version", f"is {_short(doc.get('schema_version'))}, not {SCHEMA_VERSION}")
    for name, types, what in (("cell_id", (str,), "a string"), ("key", (dict,), "a mapping"),
                              ("knobs", (dict,), "a mapping"), ("config", (dict,), "a mapping"),
                              ("traces", (list,), "a list"), ("aggregates", (list,), "a list")):
        if name not in doc:
            fail(name, "is missing")
        typed(doc[name], types, name, what)
    for name, expected in dataclasses.asdict(key).items():
        if name not in doc["key"]:
            fail(f"key.{name}", "is missing")
        got = doc["key"][name]
        if type(got) is not type(expected) or got != expected:
            fail(f"key.{name}", f"is {_short(got)}, but the cell's is {_short(expected)}")
    if doc["cell_id"] != key.cell_id:
        fail("cell_id", f"is {_short(doc['cell_id'])}, but the cell's is {key.cell_id}")
    if file_name is not None and file_name != key.file_name:
        fail("file name", f"is {file_name}, but the key makes it {key.file_name}")
    if not doc["traces"]:
        fail("traces", "is empty")
    seen = []
    for i, tr in enumerate(doc["traces"]):
        typed(tr, (dict,), f"traces[{i}]", "a mapping")
        for name in ("trace_id", "metrics"):
            if name not in tr:
                fail(f"traces[{i}].{name}", "is missing")
        typed(tr["trace_id"], (str,), f"traces[{i}].trace_id", "a string")
        metrics(tr["metrics"], f"traces[{i}].metrics")
        seen.append(tr["trace_id"])
    if len(set(seen)) != len(seen):
        fail("traces", "lists a trace twice")
    if trace_ids is not None:
        expected_ids = list(trace_ids)
        if len(seen) != len(expected_ids) or set(seen) != set(expected_ids):
            missing = sorted(set(expected_ids) - set(seen))
            more = ", ..." if len(missing) > 3 else ""
            listed = f" (missing: {', '.join(missing[:3])}{more})" if missing else ""
            fail("traces", f"has {len(seen)} trace(s), the dataset {len(expected_ids)}{listed}")
    for i, agg in enumerate(doc["aggregates"]):
        typed(agg, (dict,), f"aggregates[{i}]", "a mapping")
        for name in ("session", "n_traces", "metrics"):
            if name not in agg:
                fail(f"aggregates[{i}].{name}", "is missing")
        typed(agg["session"], (str,), f"aggregates[{i}].session", "a string")
        typed(agg["n_traces"], (int,), f"aggregates[{i}].n_traces", "an integer")
        metrics(agg["metrics"], f"aggregates[{i}].metrics")
    every = [a for a in doc["aggregates"] if a["session"] == "all"]
    if len(every) != 1:
        fail("aggregates", f"has {len(every)} entries for session 'all', not 1")
    if every[0]["n_traces"] != len(seen):
        fail("aggregates", f"session 'all' counts {every[0]['n_traces']} traces, the file holds {len(seen)}")


def _aside_name(path: Path) -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    aside = path.with_name(f"{path.name}{BROKEN_INFIX}{stamp}")
    n = 1
    while os.path.lexists(aside):  # never overwrite an earlier broken file
        aside = path.with_name(f"{path.name}{BROKEN_INFIX}{stamp}-{n}")
        n += 1
    return aside


def keep_aside(path: Path, problem: ArmtrakError, seen: os.stat_result | None = None) -> Path | None:
    """Rename a stored cell that cannot be reused to NAME.broken-TIMESTAMP, with a warning naming
    it, so that it is neither trusted nor silently overwritten. Returns the new name, or None when
    another writer replaced or moved the file meanwhile (its new content is then left alone)."""
    try:
        now = os.stat(path)
    except FileNotFoundError:
        return None
    if seen is not None and (now.st_ino, now.st_mtime_ns) != (seen.st_ino, seen.st_mtime_ns):
        return None  # a concurrent writer stored a fresh result after we read the broken one
    aside = _aside_name(path)
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise DataError(str(path), problem.field, f"{problem.problem}, and it cannot be moved aside ({exc})",
                        "move or delete it by hand; the cell is then recomputed") from None
    log.warning("%s", DataError(str(path), problem.field,
                                f"{problem.problem}: the stored cell is not reused; kept aside as {aside.name} "
                                "and the cell is recomputed",
                                f"inspect or delete {aside.name}; it is never read as a result"))
    return aside


def find_finished(store_dir: Path, key: CellKey, trace_ids: Iterable[str] | None = None) -> dict | None:
    """The stored result of a cell, or None if it has not finished.

    A stored file is reused only if it passes check_cell_document (schema version, required keys
    and types, its key equal to the cell's, one record per trace of ``trace_ids`` when given).
    Anything else at the cell's name (a file that does not load or does not match, a folder) is
    renamed aside by keep_aside with a warning, and the cell is recomputed.
    """
    path = result_path(store_dir, key)
    if not os.path.lexists(path):
        return None
    try:
        seen = os.stat(path)
    except OSError:
        seen = None
    try:
        if path.is_dir():
            raise DataError(str(path), "file", "is a folder, not a result file", "")
        doc = load_result(path)
        check_cell_document(doc, key, str(path), path.name, trace_ids)
    except DataError as exc:
        keep_aside(path, exc, seen)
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
