"""Careless input through the command lines (issue 15, CLI side): every top-level key and config
group with wrong types, unknown keys, missing environment variables, every path option pointed at
the wrong kind of thing, and stored cells that must not be reused.

Each bad command line must give one paragraph ``<prog>: error: <where>: field '<field>': ...
Fix: ...`` on stderr, exit code 2, no traceback, an empty stdout, and leave nothing written and no
work started. The catalogue of what users see is docs/bad_input.md ("Configuration" and "Output
folders and stored results"); keep the two in step.

Commands run in-process through their main(argv) (a few seconds in all); two console-script
subprocess tests check the installed entry points. Unwritable places are made by putting a path
below a regular file (root can write anywhere else); chmod-based cases skip when run as root.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from armtrak_bench.commands import cli

from armtrak_bench.evaluation import results
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.evaluation.results import (SCHEMA_VERSION, check_cell_document, find_finished, keep_aside,
                                   load_result, result_path, write_json_atomic)
from armtrak_bench.evaluation.runner import Cell, run_cell, run_cells

from runner_fakes import FakeDataset, ShoulderDown
from test_cli import _base, _cli

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _text(err: str) -> str:
    return " ".join(err.split())  # messages are wrapped at 100 columns


def _assert_one_error(code, out: str, err: str, prog: str, where: str, field: str, fix: str) -> str:
    """prog '' for the commands that print a bare 'error: ...'."""
    text = _text(err)
    assert code == 2, (code, err)
    assert out == "" and "Traceback" not in err, err
    prefix = f"{prog}: error:" if prog else "error:"
    assert text.startswith(f"{prefix} {where}: field '{field}': "), text
    assert "Fix:" in text and fix in text.split("Fix:", 1)[1], text
    return text


@pytest.fixture
def blocker(tmp_path):
    """A regular file: any path below it can be neither created nor written, even by root."""
    f = tmp_path / "a_file"
    f.write_text("not a folder\n")
    return f


# ---------------------------------------------------------------------------------------------
# armtrak-bench: a battery of wrong types, unknown keys and unresolvable values

# case -> (overrides, where, field, a word of the fix). {blocker} is a regular file.
CONFIG_CASES = {
    # seed
    "seed_text": (["seed=abc"], "config", "seed", "seed=0"),
    "seed_float": (["seed=1.5"], "config", "seed", "seed=0"),
    "seed_negative": (["seed=-1"], "config", "seed", "seed=0"),
    "seed_bool": (["seed=true"], "config", "seed", "seed=0"),
    "seed_null": (["seed=null"], "config", "seed", "seed=0"),
    "seed_list": (["seed=[1,2]"], "config", "seed", "seed=0"),
    "seed_from_env_as_text": (["seed=${oc.env:ARMTRAK_TEST_SET_VAR}"], "config", "seed", "oc.decode"),
    # results_dir
    "results_dir_int": (["results_dir=123"], "config", "results_dir", "quote"),
    "results_dir_null": (["results_dir=null"], "config", "results_dir", "results_dir=PATH"),
    "results_dir_empty": (["results_dir=''"], "config", "results_dir", "results_dir=PATH"),
    "results_dir_list": (["results_dir=[a,b]"], "config", "results_dir", "results_dir=PATH"),
    # rerun, progress, prior, memory
    "rerun_text": (["rerun=yes"], "config", "rerun", "rerun=true"),
    "rerun_int": (["rerun=1"], "config", "rerun", "rerun=false"),
    "rerun_null": (["rerun=null"], "config", "rerun", "rerun=true"),
    "progress_text": (["progress=maybe"], "config", "progress", "progress=false"),
    "prior_unknown": (["prior=maybe"], "config", "prior", "leave_one_user_out"),
    "prior_int": (["prior=3"], "config", "prior", "leave_one_user_out"),
    "memory_unknown": (["memory=lots"], "config", "memory", "tracemalloc"),
    "memory_int": (["memory=5"], "config", "memory", "rss"),
    # unknown top-level keys
    "misspelt_added_key": (["+seeed=3"], "command line", "seeed", "seed (an integer >= 0)"),
    "misspelt_forced_key": (["++seeed=3"], "command line", "seeed", "results_dir"),
    "misspelt_key_without_plus": (["seeed=3"], "command line", "seeed", "seed (an integer >= 0)"),
    "added_unknown_path_key": (["+output_dir=out"], "command line", "output_dir", "results_dir"),
    # unknown keys inside a group
    "unknown_fault_key": (["faults.bogus=1"], "faults 'none'", "bogus", "transforms"),
    "added_unknown_fault_key": (["+faults.bogus=1"], "faults 'none'", "bogus", "transforms"),
    "unknown_suite_key": (["+suite.bogus=1"], "suite 'default'", "bogus", "suite.estimators.NAME.KNOB"),
    "unknown_suite_estimator": (["suite.estimators.nope.grid_spacing_cm=3"], "suite 'default'", "nope",
                                "viterbi"),
    "unknown_nested_estimator_knob": (["estimator=viterbi", "+estimator.foo.bar=1"], "estimator 'viterbi'",
                                      "foo", "grid_spacing_cm"),
    "added_unknown_dataset_knob": (["+dataset.bogus=1"], "dataset 'sim_quick'", "bogus", "n_users"),
    "added_unknown_orientation_knob": (["+orientation.bogus=1"], "orientation 'oracle'", "bogus", "noise_deg"),
    # wrong types inside a group
    "estimator_knob_text": (["estimator=viterbi", "estimator.grid_spacing_cm=abc"], "estimator 'viterbi'",
                            "grid_spacing_cm", "a number"),
    "estimator_knob_list": (["estimator=viterbi", "estimator.sigma_accel=[1,2]"], "estimator 'viterbi'",
                            "sigma_accel", "a number"),
    "estimator_int_knob_float": (["estimator=fixed_lag_viterbi", "estimator.lag_steps=1.5"],
                                 "estimator 'fixed_lag_viterbi'", "lag_steps", "an integer"),
    "estimator_str_knob_int": (["estimator=viterbi", "estimator.decoder=3"], "estimator 'viterbi'", "decoder",
                               "a string"),
    "suite_knob_text": (["suite.estimators.viterbi.grid_spacing_cm=abc"], "estimator 'viterbi'",
                        "grid_spacing_cm", "a number"),
    "suite_estimators_not_a_mapping": (["suite.estimators=5"], "suite 'default'", "estimators",
                                       "suite.estimators.NAME"),
    "dataset_int_knob_text": (["dataset.n_users=abc"], "dataset 'sim_quick'", "n_users", "an integer"),
    "dataset_int_knob_float": (["dataset.n_users=1.5"], "dataset 'sim_quick'", "n_users", "an integer"),
    "dataset_list_knob_int": (["dataset.sessions=5"], "dataset 'sim_quick'", "sessions", "a list of strings"),
    "dataset_bool_knob_text": (["dataset.cache=maybe"], "dataset 'sim_quick'", "cache", "true or false"),
    "dataset_unknown_name": (["dataset=5"], "config group 'dataset'", "dataset", "sim_quick"),
    "orientation_knob_text": (["orientation.noise_deg=abc"], "orientation 'oracle'", "noise_deg", "a number"),
    "fault_seed_negative": (["faults=dropout", "faults.seed=-1"], "faults 'dropout'", "seed", "faults.seed=0"),
    "fault_seed_text": (["faults=dropout", "faults.seed=abc"], "faults 'dropout'", "seed", "faults.seed=0"),
    "fault_transforms_not_a_list": (["faults.transforms=5"], "faults 'none'", "transforms", "_target_"),
    "fault_name_not_a_string": (["faults.name=[1]"], "faults 'none'", "name", "faults.name"),
    # interpolations that cannot be resolved
    "missing_env_var_in_seed": (["seed=${oc.env:ARMTRAK_TEST_UNSET_VAR}"], "config", "seed",
                                "export ARMTRAK_TEST_UNSET_VAR"),
    "missing_env_var_in_results_dir": (["results_dir=${oc.env:ARMTRAK_TEST_UNSET_VAR}/cells"], "config",
                                       "results_dir", "${oc.env:ARMTRAK_TEST_UNSET_VAR,DEFAULT}"),
    "missing_env_var_in_run_dir": (["hydra.run.dir=${oc.env:ARMTRAK_TEST_UNSET_VAR}/run"], "config",
                                   "hydra.run.dir", "export ARMTRAK_TEST_UNSET_VAR"),
    "missing_env_var_in_a_knob": (["estimator=viterbi", "estimator.sigma_accel=${oc.env:ARMTRAK_TEST_UNSET_VAR}"],
                                  "config", "estimator.sigma_accel", "export ARMTRAK_TEST_UNSET_VAR"),
    "missing_env_var_in_a_sweep_value": (["-m", "seed=0,${oc.env:ARMTRAK_TEST_UNSET_VAR}"], "config", "seed",
                                         "export ARMTRAK_TEST_UNSET_VAR"),
    "unknown_interpolation_key": (["seed=${nope}"], "config", "seed", "existing key"),
    # output folders (a regular file is in the way)
    "results_dir_below_a_file": (["results_dir={blocker}/cells"], "config", "results_dir", "results_dir"),
    "results_dir_is_a_file": (["results_dir={blocker}"], "config", "results_dir", "remove what is in the way"),
    "run_dir_below_a_file": (["hydra.run.dir={blocker}/run"], "config", "hydra.run.dir", "hydra.run.dir"),
    "run_dir_is_a_file": (["hydra.run.dir={blocker}"], "config", "hydra.run.dir", "hydra.run.dir"),
    "sweep_dir_below_a_file": (["-m", "seed=0,1", "hydra.sweep.dir={blocker}/sweep"], "config",
                               "hydra.sweep.dir", "hydra.sweep.dir"),
    "submitit_folder_below_a_file": (["-m", "hydra/launcher=submitit_local", "seed=0,1",
                                      "hydra.launcher.submitit_folder={blocker}/x/%j"], "config",
                                     "hydra.launcher.submitit_folder", "remove what is in the way"),
    # input folders of datasets
    "recorded_dataset_without_a_path": (["dataset=recorded"], "dataset 'recorded'", "path", "dataset.path"),
    "recorded_dataset_path_missing": (["dataset=recorded", "dataset.path={tmp}/no/such/folder"],
                                      "dataset 'recorded'", "path", "dataset.path"),
    "recorded_dataset_path_is_a_file": (["dataset=recorded", "dataset.path={blocker}"], "dataset 'recorded'",
                                        "path", "existing folder"),
    "recorded_dataset_path_below_a_file": (["dataset=recorded", "dataset.path={blocker}/rec"],
                                           "dataset 'recorded'", "path", "existing folder"),
    "mocap_root_is_a_file": (["dataset=mocap", "dataset.root={blocker}"], "dataset 'mocap'", "root",
                             "dataset.root"),
    "utd_mhad_root_missing": (["dataset=utd_mhad", "orientation=complementary", "dataset.root={tmp}/nope"],
                              "dataset 'utd_mhad'", "root", "dataset.root"),
}

# What the message must also say, beyond where/field/fix (the path, the variable, the problem).
CONFIG_DETAILS = {
    "results_dir_below_a_file": ["{blocker}/cells' cannot be created", "a file is in the way"],
    "results_dir_is_a_file": ["{blocker}' is a file, not a folder"],
    "run_dir_below_a_file": ["{blocker}/run' cannot be created", "a file is in the way"],
    "sweep_dir_below_a_file": ["{blocker}/sweep' cannot be created"],
    "missing_env_var_in_seed": ["'ARMTRAK_TEST_UNSET_VAR', which is not set"],
    "misspelt_added_key": ["'+seeed=3' adds a top-level key that armtrak-bench does not read"],
    "seed_float": ["1.5 is not an integer >= 0"],
    "results_dir_int": ["is 123 (int), not a folder path"],
    "estimator_knob_text": ["is 'abc' (str), not a number"],
    "recorded_dataset_path_missing": ["no/such/folder' does not exist"],
    "recorded_dataset_path_below_a_file": ["is a file, not a folder"],
}


def _fill(items, tmp_path, blocker):
    return [s.format(blocker=blocker, tmp=tmp_path) if "{blocker}" in s or "{tmp}" in s else s for s in items]


def _main_exit(argv, monkeypatch, capsys) -> tuple[int, str, str]:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr("sys.argv", ["armtrak-bench"])
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    out, err = capsys.readouterr()
    return info.value.code, out, err


@pytest.mark.parametrize("case", sorted(CONFIG_CASES))
def test_bad_config_value(case, monkeypatch, capsys, tmp_path, blocker):
    """cli.main: exit 2, one paragraph naming where, the key and a fix; nothing written or run."""
    overrides, where, field, fix = CONFIG_CASES[case]
    monkeypatch.delenv("ARMTRAK_TEST_UNSET_VAR", raising=False)
    monkeypatch.setenv("ARMTRAK_TEST_SET_VAR", "4")
    monkeypatch.setattr("armtrak_bench.evaluation.runner.run_cells", _work_started)
    defaults = [f"results_dir={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'run'}",
                f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    argv = _fill(overrides, tmp_path, blocker)
    keys = {a.split("=", 1)[0] for a in argv}
    argv = [d for d in defaults if d.split("=", 1)[0] not in keys] + argv
    code, out, err = _main_exit(argv, monkeypatch, capsys)
    text = _assert_one_error(code, out, err, "armtrak-bench", where, field, fix)
    for detail in CONFIG_DETAILS.get(case, []):
        assert detail.format(blocker=blocker) in text, text
    left = {p.name for p in tmp_path.iterdir()}
    assert left <= {"a_file"}, left  # no store, no run or sweep folder
    assert blocker.read_text() == "not a folder\n"


def _work_started(*args, **kwargs):
    raise AssertionError("work started although the command line is bad")


def test_trace_cache_below_a_file_is_refused_before_any_work(monkeypatch, capsys, tmp_path, blocker):
    """The trace cache (ARMTRAK_CACHE) is written by the cached datasets: checked like the others."""
    monkeypatch.setenv("ARMTRAK_CACHE", str(blocker / "cache"))
    monkeypatch.setattr("armtrak_bench.evaluation.runner.run_cells", _work_started)
    code, out, err = _main_exit([f"results_dir={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'run'}"],
                                monkeypatch, capsys)
    _assert_one_error(code, out, err, "armtrak-bench", "environment", "ARMTRAK_CACHE", "dataset.cache=false")
    # Without caching the same environment is fine: the cache is not checked.
    cli.precheck(["dataset.cache=false", f"results_dir={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'run'}"])


def test_valid_command_lines_still_pass_the_precheck(tmp_path, monkeypatch):
    """The checks refuse only what is wrong: experiments' own keys, ++ on existing keys, env
    variables that are set, integer values of float knobs, folders that do not exist yet."""
    monkeypatch.setenv("ARMTRAK_TEST_SET_VAR", "4")
    cli.precheck(["estimator=viterbi", "estimator.grid_spacing_cm=6", "seed='${oc.decode:${oc.env:ARMTRAK_TEST_SET_VAR}}'",
                  f"results_dir={tmp_path}/not/yet/there", f"hydra.run.dir={tmp_path}/also/new"])
    cli.precheck(["++seed=3", "rerun=true", "progress=false", "memory=none", "faults=dropout", "faults.seed=2"])
    cli.precheck(["-m", "experiment=hmm_latency", "hmm_grid_cm=8", "++hmm_grid_cm=10"])
    cli.precheck(["results_dir=${oc.env:ARMTRAK_TEST_UNSET_VAR," + str(tmp_path / "default") + "}"])
    assert not (tmp_path / "not").exists() and not (tmp_path / "also").exists()  # nothing created


@pytest.mark.skipif(IS_ROOT, reason="root writes into a read-only (chmod 500) folder; the blocker cases cover it")
def test_unwritable_results_dir_by_permission(tmp_path, monkeypatch, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        code, out, err = _main_exit([f"results_dir={locked}/cells", f"hydra.run.dir={tmp_path / 'run'}"],
                                    monkeypatch, capsys)
        _assert_one_error(code, out, err, "armtrak-bench", "config", "results_dir", "results_dir")
        assert "is not writable" in _text(err)
    finally:
        locked.chmod(0o700)


def test_results_dir_below_a_file_through_the_console_script(tmp_path, blocker):
    """The installed script: before the fix this was a traceback after the first cell was computed."""
    beside = Path(sys.executable).with_name("armtrak-bench")
    exe = str(beside) if beside.is_file() else shutil.which("armtrak-bench")
    assert exe, "armtrak-bench is not installed (pip install -e .)"
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    r = subprocess.run([exe, "estimator=averaging", f"results_dir={blocker}/cells",
                        f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr, r.stderr
    assert _text(r.stderr).startswith(f"armtrak-bench: error: config: field 'results_dir': '{blocker}/cells' "
                                      "cannot be created"), r.stderr
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------------------------------------
# Stored cells: validated in full before reuse, a broken one kept aside and recomputed


def _cell(seed=0, n_users=2):
    return Cell("shoulder_down", ShoulderDown(dt=0.5), "fake", FakeDataset(n_users=n_users, duration_s=2.0),
                OracleOrientation(), seed=seed)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A valid stored cell: (its document, its bytes)."""
    store = tmp_path_factory.mktemp("valid_store")
    doc, ran = run_cell(_cell(), store, progress=False)
    assert ran
    path = result_path(store, _cell().key())
    return doc, path.read_bytes()


def _without(key):
    def edit(d):
        del d[key]
    return edit


def _set(path, value):
    def edit(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return edit


def _drop_a_trace(d):
    d["traces"].pop()


def _other_cells_doc(d):
    other = run_cell(_cell(seed=7), None, progress=False)[0]
    d.clear()
    d.update(json.loads(json.dumps(other)))


# case -> (edit of a valid document, or raw text; the field the warning names)
BROKEN_CELLS = {
    "lost_traces": (_without("traces"), "traces"),
    "lost_aggregates": (_without("aggregates"), "aggregates"),
    "empty_traces": (_set(["traces"], []), "traces"),
    "one_trace_fewer": (_drop_a_trace, "traces"),
    "schema_version_zero": (_set(["schema_version"], 0), "schema_version"),
    "schema_version_newer": (_set(["schema_version"], SCHEMA_VERSION + 1), "schema_version"),
    "schema_version_text": (_set(["schema_version"], "1"), "schema_version"),
    "key_seed_differs": (_set(["key", "seed"], 5), "key.seed"),
    "key_seed_as_text": (_set(["key", "seed"], "0"), "key.seed"),
    "key_dataset_version_differs": (_set(["key", "dataset_version"], "old"), "key.dataset_version"),
    "cell_id_differs": (_set(["cell_id"], "0" * 20), "cell_id"),
    "another_cells_document": (_other_cells_doc, "key.seed"),
    "traces_a_mapping": (_set(["traces"], {"a": 1}), "traces"),
    "trace_metrics_a_list": (_set(["traces", 0, "metrics"], [1, 2]), "traces[0].metrics"),
    "trace_metric_text": (_set(["traces", 0, "metrics", "wrist_median_cm"], "12"),
                          "traces[0].metrics.wrist_median_cm"),
    "trace_without_id": (lambda d: d["traces"][0].pop("trace_id"), "traces[0].trace_id"),
    "aggregate_n_traces_text": (_set(["aggregates", 0, "n_traces"], "2"), "aggregates[0].n_traces"),
    "aggregates_without_all": (lambda d: d.__setitem__("aggregates", [a for a in d["aggregates"]
                                                                      if a["session"] != "all"]), "aggregates"),
    "knobs_a_list": (_set(["knobs"], [1]), "knobs"),
    "not_json": ('{"schema_version": 1, "cell_id": ', "file"),
    "not_an_object": ("[1, 2, 3]\n", "schema_version"),
}


@pytest.mark.parametrize("case", sorted(BROKEN_CELLS))
def test_broken_stored_cell_is_kept_aside_and_recomputed(case, stored, tmp_path, caplog):
    doc, good = stored
    edit, field = BROKEN_CELLS[case]
    if isinstance(edit, str):
        broken = edit.encode()
    else:
        bad = json.loads(good)
        edit(bad)
        broken = (json.dumps(bad, indent=1) + "\n").encode()
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    path.write_bytes(broken)
    with caplog.at_level(logging.WARNING, logger="armtrak_bench.evaluation.results"):
        new, ran = run_cell(cell, tmp_path, progress=False)
    assert ran, "a broken stored cell was reused"
    (aside,) = tmp_path.glob(f"{path.name}{results.BROKEN_INFIX}*")
    assert aside.read_bytes() == broken  # kept as it was, not overwritten
    assert not aside.name.endswith(".json")  # never read back as a result
    assert len(load_result(path)["traces"]) == 4
    check_cell_document(load_result(path), cell.key(), str(path), path.name, cell.dataset.trace_ids())
    warning = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert f"field '{field}'" in warning and aside.name in warning and "recomputed" in warning, warning
    assert str(path) in warning and "Fix:" in warning
    # The recomputed cell is now reused, and the kept-aside file is still there.
    again, ran2 = run_cell(cell, tmp_path, progress=False)
    assert not ran2 and again["cell_id"] == new["cell_id"] and aside.exists()


def test_valid_stored_cell_is_reused_byte_for_byte(stored, tmp_path):
    doc, good = stored
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    path.write_bytes(good)
    again, ran = run_cell(cell, tmp_path, progress=False)
    assert not ran and path.read_bytes() == good
    assert not list(tmp_path.glob(f"*{results.BROKEN_INFIX}*"))


def test_a_stored_cell_of_a_dataset_with_more_traces_now_is_recomputed(stored, tmp_path):
    """The dataset grew (same key, e.g. a dataset whose version ignores a new trace): the trace
    ids no longer match, so the stored cell is not reused."""
    doc, good = stored
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    path.write_bytes(good)
    more = ["u0_free_form", "u0_gestures", "u1_free_form", "u1_gestures", "u2_free_form"]
    assert find_finished(tmp_path, cell.key(), more) is None
    assert list(tmp_path.glob(f"{path.name}{results.BROKEN_INFIX}*"))


def test_a_folder_at_the_cell_name_is_moved_aside_with_its_content(tmp_path, caplog):
    """Choice: nothing computed may be lost and nothing in the folder either. The folder is renamed
    aside (content untouched), the cell recomputed and stored under its proper name."""
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    path.mkdir()
    (path / "inside.txt").write_text("keep me")
    with caplog.at_level(logging.WARNING, logger="armtrak_bench.evaluation.results"):
        doc, ran = run_cell(cell, tmp_path, progress=False)
    assert ran and path.is_file() and load_result(path)["cell_id"] == cell.key().cell_id
    (aside,) = tmp_path.glob(f"{path.name}{results.BROKEN_INFIX}*")
    assert (aside / "inside.txt").read_text() == "keep me"
    assert "is a folder, not a result file" in caplog.text and aside.name in caplog.text


def test_a_folder_at_the_cell_name_under_rerun_is_moved_aside_too(tmp_path):
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    (path / "sub").mkdir(parents=True)
    doc, ran = run_cell(cell, tmp_path, rerun=True, progress=False)
    assert ran and path.is_file()
    (aside,) = tmp_path.glob(f"{path.name}{results.BROKEN_INFIX}*")
    assert (aside / "sub").is_dir()


def test_kept_aside_files_are_never_overwritten(stored, tmp_path):
    doc, good = stored
    cell = _cell()
    path = result_path(tmp_path, cell.key())
    for i in range(3):
        path.write_text(f"broken {i}")
        run_cell(cell, tmp_path, progress=False, rerun=False)
        path.unlink()
    asides = sorted(tmp_path.glob(f"{path.name}{results.BROKEN_INFIX}*"))
    assert sorted(p.read_text() for p in asides) == ["broken 0", "broken 1", "broken 2"]


def test_a_file_replaced_by_a_concurrent_writer_is_not_moved_aside(stored, tmp_path):
    """Another worker stored a fresh result after this one read the broken file: its file stays."""
    doc, good = stored
    path = tmp_path / "cell.json"
    path.write_text("broken")
    seen = os.stat(path)
    write_json_atomic(path, json.loads(good))  # the other worker's atomic replace: a new inode
    err = DataError(str(path), "file", "is not valid JSON", "")
    assert keep_aside(path, err, seen) is None
    assert json.loads(path.read_bytes()) == json.loads(good)


def test_an_unwritable_store_is_refused_before_any_cell_is_computed(tmp_path, blocker, monkeypatch):
    monkeypatch.setattr("armtrak_bench.evaluation.runner.compute_cell", _work_started)
    with pytest.raises(ConfigError) as info:
        run_cells([_cell()], store_dir=blocker / "store", progress=False)
    assert info.value.field == "store_dir" and "a file is in the way" in str(info.value)


def test_a_failed_store_write_after_computing_keeps_the_result(tmp_path, monkeypatch):
    """The store breaks while the cell computes: the result is saved in the temp folder and the
    error names it, so the work is not lost; the saved file is reused once copied back."""
    import tempfile

    from armtrak_bench.evaluation import runner

    store, rescue_dir = tmp_path / "store", tmp_path / "tmp"
    store.mkdir()
    rescue_dir.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(rescue_dir))
    real = runner.compute_cell

    def compute_then_break_the_store(*args, **kwargs):
        doc = real(*args, **kwargs)
        shutil.rmtree(store)
        store.write_text("now a file")
        return doc

    monkeypatch.setattr(runner, "compute_cell", compute_then_break_the_store)
    cell = _cell()
    with pytest.raises(DataError) as info:
        run_cell(cell, store, progress=False)
    (saved,) = rescue_dir.glob("armtrak-unsaved-*.json")
    assert str(saved) in str(info.value) and "cannot be written" in str(info.value)
    store.unlink()
    store.mkdir()
    shutil.copy(saved, store / cell.key().file_name)
    monkeypatch.setattr(runner, "compute_cell", _work_started)
    _, ran = run_cell(cell, store, progress=False)
    assert not ran


def test_a_folder_at_a_cell_name_through_the_cli(tmp_path):
    """End to end (fake dataset, subprocess): the second run moves the folder aside, recomputes,
    exits 0 and names the kept-aside folder in its warning."""
    conf = tmp_path / "conf"
    (conf / "dataset").mkdir(parents=True)
    (conf / "estimator").mkdir()
    (conf / "dataset" / "fake.yaml").write_text("_target_: runner_fakes.FakeDataset\nn_users: 1\nduration_s: 2.0\n")
    (conf / "estimator" / "shoulder_down.yaml").write_text("_target_: runner_fakes.ShoulderDown\ndt: 0.5\n")
    args = _base(conf, tmp_path) + ["estimator=shoulder_down"]
    r1 = _cli(args + [f"hydra.run.dir={tmp_path / 'run1'}"], cwd=tmp_path)
    assert r1.returncode == 0, r1.stderr
    (cell_file,) = (tmp_path / "store").glob("*.json")
    good = json.loads(cell_file.read_text())
    cell_file.unlink()
    cell_file.mkdir()
    r2 = _cli(args + [f"hydra.run.dir={tmp_path / 'run2'}"], cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    assert "Traceback" not in r2.stderr
    (aside,) = (tmp_path / "store").glob(f"{cell_file.name}{results.BROKEN_INFIX}*")
    assert aside.is_dir() and aside.name in r2.stdout + r2.stderr
    assert json.loads(cell_file.read_text())["cell_id"] == good["cell_id"]
    assert "| shoulder_down | fake | all | 2 |" in r2.stdout


# ---------------------------------------------------------------------------------------------
# The path options of every other command


def _poison(monkeypatch, *targets):
    """The command's work functions: a path check that does not fire makes the test fail fast
    instead of running minutes of work."""
    for target in targets:
        monkeypatch.setattr(target, _work_started)


# command -> (prog, main, poisoned work functions, {kind: (argv, field, a word of the fix)})
# kinds: missing, file_for_folder, folder_for_file, below_a_file. {f}: a regular file, {d}: a folder.
def _commands():
    from armtrak_bench.commands import clouds as clouds_cli
    from armtrak_bench.commands import report as report_cli
    from armtrak_bench.commands import ablation, bench, fault_table, leaderboard, leaderboard_real, validate

    return {
        "validate_folder": ("python -m armtrak_bench.commands.validate", validate.main,
                            ["armtrak_bench.commands.validate.validate_folder"], {
                                "missing": (["{d}/nope"], "folder", "recording folder"),
                                "file_for_folder": (["{f}"], "folder", "recording folder"),
                                "below_a_file": (["{f}/rec"], "folder", "recording folder")}),
        "report_tables_results": ("armtrak-bench-report", report_cli.main, ["armtrak_bench.commands.report.cmd_tables"], {
            "missing": (["tables", "{d}/nope", "--out", "{d}/out"], "RESULTS_DIR", "results folder"),
            "file_for_folder": (["tables", "{f}", "--out", "{d}/out"], "RESULTS_DIR", "results folder"),
            "below_a_file": (["tables", "{f}/x", "--out", "{d}/out"], "RESULTS_DIR", "results folder")}),
        "report_tables_out": ("armtrak-bench-report", report_cli.main, ["armtrak_bench.commands.report.cmd_tables"], {
            "file_for_folder": (["tables", "{d}", "--out", "{f}"], "--out", "folder"),
            "below_a_file": (["tables", "{d}", "--out", "{f}/tables"], "--out", "folder")}),
        "report_figures_out": ("armtrak-bench-report", report_cli.main, ["armtrak_bench.commands.report.cmd_figures"], {
            "missing": (["figures", "{d}/nope", "--out", "{d}/out"], "RESULTS_DIR", "results folder"),
            "file_for_folder": (["figures", "{d}", "--out", "{f}"], "--out", "folder"),
            "below_a_file": (["figures", "{d}", "--out", "{f}/figs"], "--out", "folder")}),
        "report_paper": ("armtrak-bench-report", report_cli.main, ["armtrak_bench.commands.report.cmd_paper"], {
            "missing": (["paper", "{d}", "--out", "{d}/out", "--notes", "{d}/notes.md"], "--notes", "markdown"),
            "folder_for_file": (["paper", "{d}", "--out", "{d}/out", "--notes", "{d}"], "--notes", "markdown"),
            "below_a_file": (["paper", "{d}", "--out", "{f}/paper"], "--out", "folder")}),
        "report_leaderboard_csv": ("armtrak-bench-report", report_cli.main,
                                   ["armtrak_bench.commands.leaderboard.compute"], {
            "missing": (["leaderboard", "--csv", "{d}/none.csv"], "--csv", "--update"),
            "folder_for_file": (["leaderboard", "--csv", "{d}"], "--csv", "--update"),
            "below_a_file": (["leaderboard", "--update", "--csv", "{f}/lb.csv"], "--csv", "file path")}),
        "report_speedup_out": ("armtrak-bench-report", report_cli.main, ["armtrak_bench.commands.report.run_speedup"], {
            "folder_for_file": (["speedup", "--out", "{d}"], "--out", "PNG"),
            "below_a_file": (["speedup", "--out", "{f}/s.png"], "--out", "PNG")}),
        "leaderboard_csv": ("leaderboard", leaderboard.main, ["armtrak_bench.commands.leaderboard.compute"], {
            "missing": (["--csv", "{d}/none.csv"], "--csv", "--update"),
            "folder_for_file": (["--csv", "{d}"], "--csv", "--update"),
            "below_a_file": (["--csv", "{f}/lb.csv"], "--csv", "--update")}),
        "leaderboard_csv_update": ("leaderboard", leaderboard.main, ["armtrak_bench.commands.leaderboard.compute"], {
            "folder_for_file": (["--update", "--csv", "{d}"], "--csv", "file path"),
            "below_a_file": (["--update", "--csv", "{f}/lb.csv"], "--csv", "file path")}),
        "leaderboard_real": ("python -m armtrak_bench.commands.leaderboard_real", leaderboard_real.main,
                             ["armtrak_bench.commands.leaderboard_real.load_results"], {
            "missing": (["{d}/nope", "--dataset", "x"], "results", "results folder"),
            "file_for_folder": (["{f}", "--dataset", "x"], "results", "results folder"),
            "folder_for_file": (["{d}", "--dataset", "x", "--out", "{d}"], "--out", "markdown"),
            "below_a_file": (["{d}", "--dataset", "x", "--out", "{f}/lb.md"], "--out", "markdown")}),
        "bench_out": ("python -m armtrak_bench.commands.bench", bench.main, ["armtrak_bench.commands.bench.run", "armtrak_bench.commands.bench.figures"], {
            "file_for_folder": (["--out", "{f}"], "--out", "folder"),
            "below_a_file": (["figures", "--out", "{f}/figs"], "--out", "folder")}),
        "ablation_out": ("", ablation.main, ["armtrak_bench.commands.ablation.select_traces"], {
            "folder_for_file": (["--out", "{d}"], "--out", "markdown"),
            "below_a_file": (["--out", "{f}/a.md"], "--out", "markdown")}),
        "clouds_out": ("", clouds_cli.main, ["armtrak_bench.commands.clouds.make_elbow_grid"], {
            "folder_for_file": (["--out", "{d}"], "--out", "PNG"),
            "below_a_file": (["--out", "{f}/c.png"], "--out", "PNG")}),
        "fault_table_out": ("fault_table", fault_table.main, ["armtrak_bench.commands.fault_table.fault_set"], {
            "folder_for_file": (["--out", "{d}"], "--out", "markdown"),
            "below_a_file": (["--out", "{f}/f.md"], "--out", "markdown")}),
    }


PATH_CASES = [(cmd, kind) for cmd, (_, _, _, kinds) in _commands().items() for kind in kinds]


@pytest.mark.parametrize("command, kind", PATH_CASES, ids=[f"{c}-{k}" for c, k in PATH_CASES])
def test_bad_path_option(command, kind, tmp_path, blocker, monkeypatch, capsys):
    prog, main, work, kinds = _commands()[command]
    argv, field, fix = kinds[kind]
    folder = tmp_path / "folder"
    folder.mkdir()
    _poison(monkeypatch, *work)
    argv = [a.format(f=blocker, d=folder) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # bench.main exits instead of returning
        code = exc.code
    out, err = capsys.readouterr()
    text = _assert_one_error(code, out, err, prog, "command line", field, fix)
    assert len(err.strip().splitlines()) == 1, err  # one line
    problem = {"missing": "does not exist", "file_for_folder": "is a file, not a folder",
               "folder_for_file": "is a folder, not a file", "below_a_file": "is a file, not a folder"}[kind]
    assert problem in text, text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "folder"] and not list(folder.iterdir())


@pytest.mark.skipif(IS_ROOT, reason="root reads and writes regardless of permission bits")
def test_unreadable_and_unwritable_paths_by_permission(tmp_path, capsys):
    from armtrak_bench.commands import report as report_cli
    from armtrak_bench.commands import validate

    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o000)
    try:
        assert validate.main([str(locked)]) == 2
        assert "is not readable" in capsys.readouterr().err
        assert report_cli.main(["tables", str(tmp_path), "--out", str(locked / "t")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        locked.chmod(0o700)


def test_validate_console_script_with_a_missing_folder(tmp_path):
    beside = Path(sys.executable).with_name("armtrak-validate")
    exe = str(beside) if beside.is_file() else shutil.which("armtrak-validate")
    assert exe, "armtrak-validate is not installed (pip install -e .)"
    r = subprocess.run([exe, str(tmp_path / "nope")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "field 'folder'" in r.stderr and "does not exist" in r.stderr
