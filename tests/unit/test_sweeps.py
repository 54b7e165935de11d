"""Named experiments and launchers: composed with Hydra's compose() (nothing runs), every suite
entry instantiated, the pre-check of the CLI accepts them; and one tiny sweep in submitit's
local mode and one with joblib, run end to end in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from armtrak_bench import registry
from armtrak_bench.paths import CONF_DIR, PROJECT_ROOT

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="test"):
        return compose("config", overrides=overrides, return_hydra_config=True)


def _estimators(cfg):
    if cfg.get("estimator") is not None:
        return {str(cfg.hydra.runtime.choices.estimator): cfg.estimator}
    return dict(cfg.suite.estimators)


def test_expected_experiments_exist():
    assert {"hmm_latency", "grid", "paper", "paper_priors"} <= set(EXPERIMENTS)
    for name in EXPERIMENTS:
        assert (CONF_DIR / "experiment" / f"{name}.yaml").read_text().startswith("# @package _global_")


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_composes_and_every_estimator_builds(name):
    cfg = _compose([f"experiment={name}"])
    ests = _estimators(cfg)
    assert ests
    for label, est_cfg in ests.items():
        est = registry.instantiate(OmegaConf.to_container(est_cfg, resolve=True), label, "estimator")
        assert est is not None
    registry.instantiate(OmegaConf.to_container(cfg.dataset, resolve=True), "dataset", "dataset")


def test_hmm_latency_sweeps_lag_and_beam_width_at_one_grid():
    cfg = _compose(["experiment=hmm_latency", "hmm_grid_cm=8"])
    ests = {k: OmegaConf.to_container(v, resolve=True) for k, v in cfg.suite.estimators.items()}
    lags = sorted(v["lag_steps"] for k, v in ests.items() if k.startswith("fixed_lag_"))
    widths = sorted(v["beam_width"] for k, v in ests.items() if k.startswith("beam_K"))
    assert lags == [0, 1, 5, 10, 25] and widths == [20, 100, 1000]
    assert {v["grid_spacing_cm"] for v in ests.values()} == {8.0}
    assert {"viterbi", "averaging", "double_integration"} & set(ests) == {"viterbi", "averaging"}
    assert ests["viterbi"]["decoder"] == "fast"
    assert cfg.hydra.sweeper.params.seed == "0,1"


def test_grid_and_paper_experiments():
    g = _compose(["experiment=grid"])
    assert g.hydra.sweeper.params["estimator.grid_spacing_cm"] == "3,4,6,8,10"
    assert g.hydra.sweeper.params["estimator"] == "viterbi,averaging"
    p = _compose(["experiment=paper"])
    assert p.hydra.runtime.choices.dataset == "sim_paper" and p.dataset.n_users == 8
    assert {"double_integration", "averaging", "viterbi", "fixed_lag_L0"} <= set(p.suite.estimators)
    # A documented reduced run is the same experiment with dataset overrides.
    r = _compose(["experiment=paper", "dataset.n_users=3", "dataset.free_form_s=60"])
    assert r.dataset.n_users == 3 and list(r.suite.estimators) == list(p.suite.estimators)
    q = _compose(["experiment=paper_priors"])
    assert q.prior == "leave_one_user_out" and set(q.suite.estimators) == {"averaging", "viterbi"}
    assert q.suite.estimators.viterbi.prior_weight > 0


@pytest.mark.parametrize("overrides, target, field, value", [
    (["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], "joblib_launcher.JoblibLauncher", "n_jobs", 2),
    (["hydra/launcher=local2"], "joblib_launcher.JoblibLauncher", "n_jobs", 2),
    (["hydra/launcher=submitit_local"], "submitit_launcher.LocalLauncher", None, None),
    (["hydra/launcher=submitit_slurm"], "submitit_launcher.SlurmLauncher", None, None),
    (["hydra/launcher=slurm", "hydra.launcher.partition=cpu"], "submitit_launcher.SlurmLauncher", "partition", "cpu"),
])
def test_launcher_configs_compose(overrides, target, field, value):
    cfg = _compose(overrides + ["experiment=grid"])
    assert cfg.hydra.launcher._target_.endswith(target)
    if field:
        assert cfg.hydra.launcher[field] == value


def test_cli_precheck_accepts_experiments_and_sweeps():
    from armtrak_bench.commands.cli import precheck

    precheck(["-m", "experiment=paper,paper_priors", "dataset.n_users=3"])
    precheck(["-m", "experiment=hmm_latency", "hmm_grid_cm=8", "seed=0,1"])
    precheck(["-m", "experiment=grid", "estimator.grid_spacing_cm=6,8"])


TINY = ["estimator=averaging", "estimator.grid_spacing_cm=10,14", "dataset.free_form_s=6",
        "dataset.sessions=[free_form]", "dataset.n_users=1", "dataset.name=sim_sweeptest", "progress=false"]


@pytest.mark.parametrize("launcher", [["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5"],
                                      ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]],
                         ids=["submitit_local", "joblib"])
def test_tiny_sweep_runs_under_launcher(launcher, tmp_path):
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    cmd = [sys.executable, "-m", "armtrak_bench.commands.cli", "-m", *TINY, *launcher,
           f"results_dir={tmp_path}/cells", f"hydra.sweep.dir={tmp_path}/sweep"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=PROJECT_ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    files = sorted((tmp_path / "cells").glob("*.json"))
    assert len(files) == 2
    spacings = sorted(json.loads(f.read_text())["knobs"]["grid_spacing_cm"] for f in files)
    assert spacings == [10, 14]
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir() if p.is_dir() and p.name.isdigit()) == ["0", "1"]
    for job in ("0", "1"):
        assert (tmp_path / "sweep" / job / "summary.csv").is_file()
