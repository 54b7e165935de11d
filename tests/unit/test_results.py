"""The results store: atomic writes, stale temp files, schema versions, the tidy DataFrame."""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armtrak_bench.evaluation import results
from armtrak_bench.errors import DataError
from armtrak_bench.evaluation.results import (SCHEMA_VERSION, TEMP_PREFIX, CellKey,
                                   clean_stale_temp_files, find_finished, load_result, load_results,
                                   result_path, summary_table, write_json_atomic)
from armtrak_bench.hashing import canonical_json, to_jsonable
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.evaluation.runner import Cell, compute_cell

from runner_fakes import FakeDataset, ShoulderDown

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "result_schema_v1.json"


def _key(**kw):
    base = dict(estimator="e", knob_hash="k", dataset="d", dataset_version="1", orientation="oracle",
                orientation_hash="o", seed=0)
    return CellKey(**{**base, **kw})


def test_jsonable_converts_numpy_and_non_finite():
    out = to_jsonable({"a": np.float32(1.5), "b": np.arange(3), "c": float("nan"), "d": np.inf,
                       "e": np.bool_(True), "f": (1, 2)})
    assert out == {"a": 1.5, "b": [0, 1, 2], "c": None, "d": None, "e": True, "f": [1, 2]}
    json.dumps(out, allow_nan=False)
    assert canonical_json({"b": 1, "a": 2}) == canonical_json({"a": 2, "b": 1})


def test_cell_key_file_names_differ_by_every_field():
    base = _key()
    names = {base.file_name}
    for field, value in [("estimator", "f"), ("knob_hash", "x"), ("dataset", "q"), ("dataset_version", "2"),
                         ("orientation", "ahrs"), ("orientation_hash", "p"), ("seed", 1), ("prior", "loo")]:
        names.add(_key(**{field: value}).file_name)
    assert len(names) == 9
    weird = _key(estimator="../../etc/passwd x")
    assert "/" not in weird.file_name and weird.file_name.endswith(".json")


def test_atomic_write_round_trip_and_failed_replace_leaves_nothing(tmp_path, monkeypatch):
    path = tmp_path / "r.json"
    write_json_atomic(path, {"x": [1.0, float("nan")]})
    assert json.loads(path.read_text()) == {"x": [1.0, None]}

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(results.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_json_atomic(path, {"x": 2})
    assert json.loads(path.read_text()) == {"x": [1.0, None]}  # the old file is intact
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # and no temp file is left


def test_stale_temp_files_of_dead_writers_are_removed_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    host = socket.gethostname()
    stale = tmp_path / f"{TEMP_PREFIX}{host}-{dead}-abc.json"
    live = tmp_path / f"{TEMP_PREFIX}{host}-{os.getpid()}-def.json"
    other_host = tmp_path / f"{TEMP_PREFIX}elsewhere-{dead}-ghi.json"
    for p in (stale, live, other_host):
        p.write_text("{half")
    removed = clean_stale_temp_files(tmp_path)
    assert removed == [stale]
    assert live.exists() and other_host.exists()
    os.utime(other_host, (0, 0))  # older than a day: removed even though the host differs
    assert clean_stale_temp_files(tmp_path) == [other_host]


def test_corrupt_or_foreign_result_is_moved_aside_and_recomputed(tmp_path):
    key = _key()
    path = result_path(tmp_path, key)
    path.write_text('{"schema_version": 1, "cell_id": "x"')  # truncated
    assert find_finished(tmp_path, key) is None
    # Kept aside under a new name (never overwriting an earlier one), no longer ending in .json.
    (aside,) = tmp_path.glob(f"{path.name}.broken-*")
    assert not path.exists() and aside.read_text() == '{"schema_version": 1, "cell_id": "x"'


def test_future_and_missing_schema_versions_are_refused(tmp_path):
    p = tmp_path / "a.json"
    p.write_text(json.dumps({"schema_version": SCHEMA_VERSION + 1}))
    with pytest.raises(DataError, match="upgrade armtrak-bench"):
        load_result(p)
    p.write_text(json.dumps({"hello": 1}))
    with pytest.raises(DataError, match="schema_version"):
        load_result(p)


def _fresh_doc():
    cell = Cell("shoulder_down", ShoulderDown(dt=0.5), "fake", FakeDataset(n_users=2, duration_s=2.0),
                OracleOrientation(), seed=0)
    return compute_cell(cell, progress=False)


def test_historic_v1_file_loads_with_the_columns_of_a_fresh_result(tmp_path):
    """tests/golden/result_schema_v1.json was written by schema version 1 and must keep loading."""
    raw = json.loads(GOLDEN.read_text())
    assert raw["schema_version"] == 1
    old = load_results([GOLDEN])
    write_json_atomic(tmp_path / "fresh.json", _fresh_doc())
    new = load_results(tmp_path)
    assert list(old.columns) == list(new.columns)
    assert set(old["metric"]) == set(new["metric"])  # no metric disappeared from the schema
    # Values are carried over from the file unchanged (null -> NaN).
    first = raw["traces"][0]
    row = old[(old.level == "trace") & (old.trace_id == first["trace_id"]) & (old.metric == "wrist_median_cm")]
    assert row["value"].item() == first["metrics"]["wrist_median_cm"]
    n_rows = (sum(len(t["metrics"]) for t in raw["traces"])
              + sum(len(a["metrics"]) for a in raw["aggregates"]))
    assert len(old) == n_rows
    assert old["knob.dt"].unique().tolist() == [0.5]


def test_load_results_tidy_frame_counts_a_copied_cell_once(tmp_path):
    doc = _fresh_doc()
    write_json_atomic(tmp_path / "store" / "a.json", doc)
    write_json_atomic(tmp_path / "run" / "a.json", doc)  # the run directory's copy
    (tmp_path / "store" / f"{TEMP_PREFIX}x-1-y.json").write_text("{half")  # never read
    df = load_results(tmp_path)
    assert df["cell_id"].nunique() == 1
    assert not df.duplicated(subset=["cell_id", "level", "session", "trace_id", "metric"]).any()
    wide = summary_table(df)
    assert set(wide["session"]) == {"free_form", "gestures", "all"}
    all_row = wide[wide.session == "all"].iloc[0]
    assert all_row["n_traces"] == 4
    assert math.isclose(all_row["wrist_median_cm"],
                        next(a for a in doc["aggregates"] if a["session"] == "all")["metrics"]["wrist_median_cm"])


def test_empty_results_dir_gives_an_empty_frame_with_columns(tmp_path):
    df = load_results(tmp_path)
    assert df.empty and "metric" in df.columns


# ---------------------------------------------------------------------------------------------
# Crash safety: SIGKILL mid-sweep and mid-write, then resume.

N_CELLS = 6

_DRIVER = r'''
import os, signal, sys
sys.path[:0] = [{fakes!r}, {root!r}]
from runner_fakes import FakeDataset, Slow
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.evaluation import results
from armtrak_bench.evaluation.runner import Cell, run_cell

store, kill_on_replace = sys.argv[1], int(sys.argv[2])
if kill_on_replace:
    real_replace, calls = os.replace, [0]

    def replace(src, dst):
        calls[0] += 1
        if calls[0] == kill_on_replace:  # the temp file is complete and fsynced; die before the rename
            os.kill(os.getpid(), signal.SIGKILL)
        real_replace(src, dst)

    results.os.replace = replace
cells = [Cell("slow", Slow(sleep_s=0.05), "fake", FakeDataset(n_users=2), OracleOrientation(), seed=s)
         for s in range({n})]
for cell in cells:
    doc, ran = run_cell(cell, store, progress=False)
    print(("ran " if ran else "reused ") + doc["cell_id"], flush=True)
'''


def _driver(tmp_path):
    path = tmp_path / "driver.py"
    root = str(Path(__file__).resolve().parents[2])
    path.write_text(_DRIVER.format(fakes=str(Path(__file__).resolve().parent), root=root, n=N_CELLS))
    return path


def _finals(store: Path) -> list[Path]:
    return [p for p in store.glob("*.json") if not p.name.startswith(TEMP_PREFIX)]


def _expected_ids():
    from runner_fakes import Slow

    return {Cell("slow", Slow(sleep_s=0.05), "fake", FakeDataset(n_users=2), OracleOrientation(), seed=s)
            .key().cell_id for s in range(N_CELLS)}


def _check_store(store: Path):
    finals = sorted(p for p in store.iterdir() if not p.name.startswith(TEMP_PREFIX))
    assert [p for p in store.iterdir() if p.name.startswith(TEMP_PREFIX)] == []
    assert all(p.suffix == ".json" for p in finals), finals  # nothing moved aside as corrupt
    docs = [load_result(p) for p in finals]  # every file is complete, valid JSON
    ids = [d["cell_id"] for d in docs]
    assert len(ids) == len(set(ids)) == N_CELLS  # none lost, none duplicated
    assert set(ids) == _expected_ids()
    assert all(len(d["traces"]) == 4 for d in docs)
    return {p.name: p.read_bytes() for p in finals}


def test_sigkill_mid_sweep_resumes_with_nothing_lost_duplicated_or_corrupt(tmp_path):
    import signal
    import time

    store = tmp_path / "store"
    driver = _driver(tmp_path)
    proc = subprocess.Popen([sys.executable, str(driver), str(store), "0"], stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # kill once at least two cells are stored
        if store.is_dir() and len(_finals(store)) >= 2:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    before = {p.name: p.read_bytes() for p in _finals(store)}
    assert 2 <= len(before) < N_CELLS, "the kill came too late to test resuming"
    out = subprocess.run([sys.executable, str(driver), str(store), "0"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert lines.count("reused") == len(before) and lines.count("ran") == N_CELLS - len(before)
    after = _check_store(store)
    for name, data in before.items():  # finished cells were not recomputed or rewritten
        assert after[name] == data


def test_sigkill_between_temp_write_and_rename_loses_only_that_cell(tmp_path):
    store = tmp_path / "store"
    driver = _driver(tmp_path)
    # Die on the 3rd rename: cells 0 and 1 are stored, cell 2's complete temp file is left behind.
    first = subprocess.run([sys.executable, str(driver), str(store), "3"], capture_output=True, text=True,
                           timeout=120)
    assert first.returncode == -9
    temps = [p for p in store.iterdir() if p.name.startswith(TEMP_PREFIX)]
    assert len(temps) == 1 and len(_finals(store)) == 2
    assert load_results(store)["cell_id"].nunique() == 2  # the temp file is never read as a result
    out = subprocess.run([sys.executable, str(driver), str(store), "0"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split().count("ran") == N_CELLS - 2
    _check_store(store)
