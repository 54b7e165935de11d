"""The armtrak-bench CLI: config composition, clear errors (exit 2), outputs, re-run skipping.

End-to-end runs use the fake dataset and estimator of runner_fakes through a temporary config
directory on hydra.searchpath, so they take about a second each.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from armtrak_bench import registry
from armtrak_bench.commands.cli import SUMMARY_COLUMNS, precheck
from armtrak_bench.errors import ConfigError
from armtrak_bench.paths import CONF_DIR, PROJECT_ROOT
from armtrak_bench.evaluation.results import load_results

FAKES_DIR = Path(__file__).resolve().parent
REQUIRED = ["estimator", "dataset", "session", "n_traces", "elbow_median_cm", "wrist_median_cm",
            "elbow_p90_cm", "wrist_p90_cm", "runtime_s", "rtf", "latency_s", "peak_mem_mb"]


@pytest.fixture
def fake_conf(tmp_path, monkeypatch):
    """A config dir with a fake dataset and estimator, trusted through ARMTRAK_EXTRA_TARGETS."""
    conf = tmp_path / "conf"
    (conf / "dataset").mkdir(parents=True)
    (conf / "estimator").mkdir()
    (conf / "dataset" / "fake.yaml").write_text("_target_: runner_fakes.FakeDataset\nn_users: 2\n"
                                                "duration_s: 4.0\n")
    (conf / "estimator" / "shoulder_down.yaml").write_text("_target_: runner_fakes.ShoulderDown\n"
                                                           "dt: 0.2\nlag_steps: 0\n")
    monkeypatch.setenv(registry.EXTRA_TARGETS_ENV, "runner_fakes")
    monkeypatch.syspath_prepend(str(FAKES_DIR))
    return conf


def _base(conf, tmp_path):
    return ["dataset=fake", f"hydra.searchpath=[file://{conf}]", f"results_dir={tmp_path / 'store'}",
            "progress=false"]


def _cli(args, cwd, env_extra=None):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(FAKES_DIR), str(PROJECT_ROOT)]),
           registry.EXTRA_TARGETS_ENV: "runner_fakes", **(env_extra or {})}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, "-m", "armtrak_bench.commands.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_default_config_runs_the_default_suite_on_sim_quick():
    """`armtrak-bench` with no arguments: the suite's estimators, the sim_quick dataset."""
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", return_hydra_config=True)
    assert cfg.hydra.runtime.choices["dataset"] == "sim_quick"
    assert cfg.get("estimator") is None
    suite = list(cfg.suite.estimators)
    assert suite and all(name in registry.group_names("estimator") for name in suite)
    assert {"double_integration", "averaging", "viterbi"} <= set(suite)
    for name in suite:  # each suite entry is that estimator's own config
        target = cfg.suite.estimators[name]._target_
        assert target.startswith("armtrak_bench.estimators.")


def test_the_default_suite_decodes_on_the_2_cm_grid_but_the_smoother():
    """Issue 18 item 4: the default run's grid-based estimators are built at 2 cm, the smoother at
    its class's 4 cm (no better at 2 cm for 23x its time); the classes keep 4 cm."""
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config")
    built = {name: registry.instantiate(cfg.suite.estimators[name], f"suite.estimators.{name}", "estimator")
             for name in cfg.suite.estimators}
    spacing = {name: est.grid_spacing_cm for name, est in built.items() if hasattr(est, "grid_spacing_cm")}
    assert spacing == {"averaging": 2.0, "viterbi": 2.0, "fixed_lag_viterbi": 2.0, "beam_search": 2.0,
                       "particle_filter": 2.0, "smoother": 4.0}
    assert registry.build("estimator", "viterbi").grid_spacing_cm == 4.0


def test_end_to_end_outputs_and_rerun_skips(fake_conf, tmp_path):
    run1, run2 = tmp_path / "run1", tmp_path / "run2"
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()  # the app must not depend on the working directory
    args = _base(fake_conf, tmp_path) + ["estimator=shoulder_down", "estimator.dt=0.5"]
    r1 = _cli(args + [f"hydra.run.dir={run1}"], cwd=elsewhere)
    assert r1.returncode == 0, r1.stderr
    assert "| shoulder_down | fake | all | 4 |" in r1.stdout
    summary = pd.read_csv(run1 / "summary.csv")
    assert list(summary.columns[: len(REQUIRED)]) == REQUIRED
    assert list(summary.columns) == SUMMARY_COLUMNS
    assert set(summary.session) == {"free_form", "gestures", "all"}
    assert (summary.status == "ran").all()
    (result,) = (run1 / "results").glob("*.json")
    doc = json.loads(result.read_text())
    assert doc["knobs"]["dt"] == 0.5 and doc["config"]["estimator"]["dt"] == 0.5
    assert doc["config"]["dataset_name"] == "fake"
    # The second run reuses the stored cell and reports the same numbers.
    r2 = _cli(args + [f"hydra.run.dir={run2}"], cwd=elsewhere)
    assert r2.returncode == 0, r2.stderr
    summary2 = pd.read_csv(run2 / "summary.csv")
    assert (summary2.status == "reused").all()
    pd.testing.assert_series_equal(summary.wrist_median_cm, summary2.wrist_median_cm)
    assert load_results(tmp_path)["cell_id"].nunique() == 1
    assert not list(elsewhere.iterdir())  # nothing written to the cwd


def test_multirun_sweeps_a_knob(fake_conf, tmp_path):
    sweep = tmp_path / "sweep"
    r = _cli(["-m", *_base(fake_conf, tmp_path), "estimator=shoulder_down", "estimator.lag_steps=0,2",
              f"hydra.sweep.dir={sweep}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    latencies = sorted(pd.read_csv(p).query("session == 'all'").latency_s.item()
                       for p in sweep.glob("*/summary.csv"))
    assert latencies == pytest.approx([0.0, 0.4])  # lag_steps * dt


@pytest.mark.parametrize("extra, where, listed", [
    (["estimator=nope"], "no estimator called 'nope'", "shoulder_down"),
    (["dataset=nope"], "no dataset called 'nope'", "fake"),
    (["orientation=nope"], "no orientation called 'nope'", "oracle"),
    (["estimator=shoulder_down", "estimator.foo=1"], "'foo': is not a knob of ShoulderDown", "lag_steps"),
    (["estimator=shoulder_down", "+estimator.foo=1"], "'foo': is not a knob of ShoulderDown", "dt"),
    (["estimator=shoulder_down", "estimator.dt=-1"], "out of range", "positive number"),
    (["estimator=shoulder_down", "estimator.dt=0.1,-2"], "value -2.0 is out of range", "positive"),
    (["estimator.dt=1"], "no estimator was chosen", "shoulder_down"),
    (["estimator=shoulder_down", "dataset.bogus=1"], "'bogus': is not a knob of FakeDataset", "n_users"),
    (["suite.estimators.viterbi.nope=1"], "'nope': is not a knob of Viterbi", "grid_spacing_cm"),
    (["estimator=shoulder_down", "prior=leave_one_user_out"], "no 'prior' knob", "prior=none"),
    (["estimator=shoulder_down", "prior=maybe"], "not a prior mode", "leave_one_user_out"),
    (["estimator=shoulder_down", "seed=-1"], "'seed'", "seed=0"),
])
def test_bad_command_lines_give_errors_that_list_what_is_valid(fake_conf, tmp_path, extra, where, listed):
    with pytest.raises(ConfigError) as info:
        precheck(_base(fake_conf, tmp_path) + extra)
    assert where in str(info.value) and listed in str(info.value)


def test_bad_command_line_exits_2_with_one_paragraph_and_no_traceback(fake_conf, tmp_path):
    r = _cli(_base(fake_conf, tmp_path) + ["estimator=shoulder_down", "estimator.dt=-1"], cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "HYDRA_FULL_ERROR" not in r.stderr
    assert r.stderr.startswith("armtrak-bench: error: estimator 'shoulder_down': field 'dt'")
    assert r.stdout == ""


def test_only_documented_targets_are_instantiated(monkeypatch):
    monkeypatch.delenv(registry.EXTRA_TARGETS_ENV, raising=False)
    with pytest.raises(ConfigError, match="not a documented target"):
        registry.instantiate({"_target_": "os.system", "command": "echo hi"}, "estimator 'x'", "estimator")
    with pytest.raises(ConfigError, match="not a documented target"):
        registry.instantiate({"_target_": "runner_fakes.ShoulderDown"}, "estimator 'x'", "estimator")
    # An allowed module, but not an estimator.
    with pytest.raises(ConfigError, match="is not an Estimator"):
        registry.instantiate({"_target_": "armtrak_bench.orientation.sources.OracleOrientation"},
                             "estimator 'x'", "estimator")
    # A class an allowed module merely imports is not documented (pathlib.Path via paths.py).
    with pytest.raises(ConfigError, match="not in a documented package"):
        registry.resolve_target("armtrak_bench.paths.Path", "x", None)
    # Nested targets are checked too.
    monkeypatch.setenv(registry.EXTRA_TARGETS_ENV, "runner_fakes")
    monkeypatch.syspath_prepend(str(FAKES_DIR))
    with pytest.raises(ConfigError, match="not a documented target"):
        registry.instantiate({"_target_": "runner_fakes.WithPrior",
                              "prior": {"_target_": "subprocess.Popen", "args": ["true"]}},
                             "estimator 'x'", "estimator")


def test_a_fault_chain_wraps_the_dataset_and_names_it(fake_conf, tmp_path):
    from armtrak_bench.commands.cli import build_cells
    from armtrak_bench.datasets.transformed import TransformedDataset

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for faults, name, wrapped in (("dropout", "fake+dropout", True), ("none", "fake", False)):
            cfg = compose(config_name="config", return_hydra_config=True,
                          overrides=_base(fake_conf, tmp_path) + ["estimator=shoulder_down", f"faults={faults}"])
            (cell,) = build_cells(cfg, dict(cfg.hydra.runtime.choices))
            assert cell.dataset_name == name
            assert isinstance(cell.dataset, TransformedDataset) == wrapped
            assert cell.config["faults"] == faults
    with pytest.raises(ConfigError, match="no faults called 'nope'"):
        precheck(_base(fake_conf, tmp_path) + ["faults=nope"])


def test_a_sigkilled_cli_sweep_resumes_without_losing_or_duplicating_cells(fake_conf, tmp_path):
    """The kill-and-resume test through the real entry point: a 5-seed multirun."""
    import signal
    import time

    from armtrak_bench.evaluation.results import TEMP_PREFIX, load_result

    (fake_conf / "estimator" / "slow.yaml").write_text("_target_: runner_fakes.Slow\nsleep_s: 0.05\n")
    store = tmp_path / "store"
    args = ["-m", *_base(fake_conf, tmp_path), "estimator=slow", "seed=0,1,2,3,4"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(FAKES_DIR), str(PROJECT_ROOT)]),
           registry.EXTRA_TARGETS_ENV: "runner_fakes"}

    def finals():
        return [p for p in store.glob("*.json") if not p.name.startswith(TEMP_PREFIX)] if store.is_dir() else []

    proc = subprocess.Popen([sys.executable, "-m", "armtrak_bench.commands.cli", *args, f"hydra.sweep.dir={tmp_path / 's1'}"],
                            cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and len(finals()) < 2:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    before = {p.name: p.read_bytes() for p in finals()}
    assert 2 <= len(before) < 5, "the kill came too late to test resuming"
    r = _cli([*args, f"hydra.sweep.dir={tmp_path / 's2'}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert [p.name for p in store.iterdir() if p.name.startswith(TEMP_PREFIX)] == []
    docs = [load_result(p) for p in finals()]
    assert sorted(d["key"]["seed"] for d in docs) == [0, 1, 2, 3, 4]  # none lost, none twice
    for name, data in before.items():
        assert (store / name).read_bytes() == data  # finished cells were reused, not rewritten
    status = pd.concat([pd.read_csv(p) for p in (tmp_path / "s2").glob("*/summary.csv")])
    status = status[status.session == "all"]
    assert (status.status == "reused").sum() == len(before)
    assert (status.status == "ran").sum() == 5 - len(before)


@pytest.mark.parametrize("launcher, n_jobs, expect", [
    ("basic", None, 1), ("local2", None, 2), ("joblib", 3, 3), ("joblib", -1, 8), ("joblib", -2, 7),
    ("joblib", 100, 100), ("slurm", None, 1)])
def test_the_command_tells_the_runner_how_many_jobs_decode_at_once(monkeypatch, launcher, n_jobs, expect):
    # From the launcher that hydra composes: joblib's n_jobs as joblib counts it (8 usable
    # cores here), 1 where each job has the machine (basic) or an allocation of its own (slurm).
    from armtrak_bench.commands.cli import concurrent_jobs
    from armtrak_bench.hmm import compiled

    monkeypatch.setattr(compiled, "usable_cores", lambda: 8)
    overrides = [f"hydra/launcher={launcher}"] + ([] if n_jobs is None else [f"hydra.launcher.n_jobs={n_jobs}"])
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides, return_hydra_config=True)
    assert concurrent_jobs(cfg.hydra.launcher) == expect
