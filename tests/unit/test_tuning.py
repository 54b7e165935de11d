"""Cross-validated tuning (armtrak_bench.evaluation.tuning, docs/tuning.md): folds over users, pooled errors
from stored quantiles, the selection on a fake store, resumption, the written configs, errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from armtrak_bench import registry

from armtrak_bench.evaluation import runner

from armtrak_bench.evaluation import tuning

from armtrak_bench.commands import tuning as tuning_cli
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.paths import CONF_DIR

Q = [i / 20 for i in range(21)]


def uniform_record(user, lo, hi, n=100, trace_id=None):
    """A per-trace record whose errors are uniform on [lo, hi] at both joints: its stored
    quantiles are then exactly linear, so the pooled CDF of such records is known in closed form."""
    values = [lo + q * (hi - lo) for q in Q]
    return {"trace_id": trace_id or f"{user}-{lo}-{hi}", "user": user, "n_scored": n, "n_steps": n,
            "error_quantiles": {"q": Q, "elbow_cm": values, "wrist_cm": values}}


# ---------------------------------------------------------------------------------------------
# Folds


def test_leave_one_user_out_folds():
    users = ["s2", "s1", "s3", "s1", "s2", "s4"]
    folds = tuning.make_folds(users, 0)
    assert [test for _, test in folds] == [("s1",), ("s2",), ("s3",), ("s4",)]
    for train, test in folds:
        assert set(train) | set(test) == {"s1", "s2", "s3", "s4"}
        assert not set(train) & set(test)
    assert tuning.make_folds(users, 4) == folds  # k = number of users is leave one user out


def test_k_folds_are_balanced_greedily_and_never_share_a_user():
    users = ["a"] * 5 + ["b"] * 4 + ["c"] * 3 + ["d"] * 2 + ["e"]
    folds = tuning.make_folds(users, 2)
    # Dealt most traces first to the emptiest fold: a->0 (5), b->1 (4), c->1 (7), d->0 (7), e->0 (tie).
    assert [test for _, test in folds] == [("a", "d", "e"), ("b", "c")]
    rng = np.random.default_rng(0)
    for _ in range(50):
        n_users = int(rng.integers(2, 9))
        k = int(rng.integers(2, n_users + 1))
        users = [f"u{int(rng.integers(n_users))}" for _ in range(40)]
        distinct = set(users)
        if len(distinct) < k:
            continue
        folds = tuning.make_folds(users, k)
        held = [u for _, test in folds for u in test]
        assert sorted(held) == sorted(distinct)  # every user held out exactly once
        for train, test in folds:
            assert not set(train) & set(test) and set(train) | set(test) == distinct and test


def test_fold_errors():
    with pytest.raises(DataError, match="1 user .*no user can be held out"):
        tuning.make_folds(["s1", "s1"], 0)
    with pytest.raises(ConfigError, match="asks for 3 folds but the dataset has 2 users"):
        tuning.make_folds(["s1", "s2"], 3)
    with pytest.raises(DataError, match="meta.user"):
        tuning.user_of({"trace_id": "t0", "user": None})
    with pytest.raises(ConfigError, match="folds"):
        tuning.TuneProtocol(folds=1)
    with pytest.raises(ConfigError, match="criterion"):
        tuning.TuneProtocol(criterion="best")


# ---------------------------------------------------------------------------------------------
# Pooled quantiles from stored per-trace quantiles


def test_pooled_quantiles_closed_forms():
    """Records of uniform errors on a fine grid of steps: the pooled quantiles of their mixture."""
    n = 2001
    one = [uniform_record("a", 2.0, 6.0, n=n)]
    assert tuning.pooled_quantiles(one, "elbow", Q) == pytest.approx([2 + 4 * q for q in Q], abs=1e-9)
    # U[0, 2] and U[1, 3], equal weight: F(x) = (2x - 1) / 4 on [1, 2], 1/2 + (x - 1) / 4 on [2, 3].
    two = [uniform_record("a", 0.0, 2.0, n=n), uniform_record("b", 1.0, 3.0, n=n)]
    med, p90, p10 = tuning.pooled_quantiles(two, "wrist", [0.5, 0.9, 0.1])
    assert (med, p90, p10) == pytest.approx((1.5, 2.6, 0.4), abs=2e-3)
    # Weighted by scored steps: 3:1 of U[0, 1] and U[1, 2] gives F(x) = 0.75 x on [0, 1].
    weighted = [uniform_record("a", 0.0, 1.0, n=3 * n), uniform_record("b", 1.0, 2.0, n=n)]
    assert tuning.pooled_quantiles(weighted, "elbow", [0.5])[0] == pytest.approx(2 / 3, abs=2e-3)
    assert np.isnan(tuning.pooled_quantiles([], "elbow", [0.5])[0])


def _records(raw):
    from armtrak_bench.evaluation.metrics import error_quantiles

    return [{"trace_id": f"t{i}", "user": "u", "n_scored": e.size,
             "error_quantiles": {"q": Q, "elbow_cm": error_quantiles(e), "wrist_cm": error_quantiles(e)}}
            for i, e in enumerate(raw)]


def test_short_traces_are_read_back_exactly():
    """With n - 1 dividing 20 the stored quantiles hold every step's error, so the pooled
    quantiles equal those of the raw errors exactly (as the runner computes them)."""
    rng = np.random.default_rng(3)
    raw = [rng.gamma(2.0, rng.uniform(2, 9), size=int(rng.choice([2, 3, 5, 6, 11, 21]))) for _ in range(40)]
    steps = tuning.reconstructed_steps(_records(raw), "elbow")
    assert np.sort(steps) == pytest.approx(np.sort(np.concatenate(raw)), abs=1e-9)
    qs = [0.1, 0.5, 0.9]
    assert tuning.pooled_quantiles(_records(raw), "wrist", qs) == pytest.approx(
        np.quantile(np.concatenate(raw), qs), abs=1e-9)


def test_pooled_quantiles_against_the_raw_pooled_errors():
    """Long traces (gamma errors, 50-800 steps, scales 2-8 cm): the pooled median read from 21
    stored quantiles per trace is within 2% of the raw pooled one, the p90 within 5%: there the
    pooled p90 falls in the top 5% of the small-scale traces, which the stored quantiles model as
    linear from their 95th percentile to their maximum (3.2% off at worst in these draws; on the
    stored UTD-MHAD and mocap cells at most 1.9%, docs/tuning.md)."""
    rng = np.random.default_rng(7)
    for _ in range(5):
        raw = [rng.gamma(shape=rng.uniform(1.5, 4), scale=rng.uniform(2, 8), size=int(rng.integers(50, 800)))
               for _ in range(12)]
        pooled = np.concatenate(raw)
        med, p90 = tuning.pooled_quantiles(_records(raw), "elbow", [0.5, 0.9])
        assert med == pytest.approx(np.median(pooled), rel=0.02)
        assert p90 == pytest.approx(np.quantile(pooled, 0.9), rel=0.05)


# ---------------------------------------------------------------------------------------------
# Selection on a fake store


def fake_doc(errors_by_user):
    return {"traces": [uniform_record(u, e - 1.0, e + 1.0, n=2001, trace_id=f"{u}-{k}")
                       for u, e in errors_by_user.items() for k in range(2)]}


USERS = ["u1", "u2", "u3", "u4"]
SETTINGS = [{}, {"cloud_tolerance_deg": 20.0}, {"cloud_tolerance_deg": 10.0}]
DOCS = [fake_doc({u: 10.0 for u in USERS}),                              # defaults: 10 everywhere
        fake_doc({"u1": 5.0, "u2": 5.0, "u3": 5.0, "u4": 30.0}),        # best median, awful on u4
        fake_doc({u: 8.0 for u in USERS})]                               # uniform 8


def test_selection_picks_the_known_best_setting_per_fold_and_scores_held_out_users():
    folds = tuning.make_folds(USERS, 0)
    out = tuning.cross_validate("averaging", SETTINGS, DOCS, folds, "mean_median")
    # Every fold's training users have two thirds or more of their steps at 5 cm under setting 1.
    assert [f.setting for f in out.folds] == [1, 1, 1, 1]
    assert [f.test["elbow_median_cm"] for f in out.folds] == pytest.approx([5.0, 5.0, 5.0, 30.0], abs=2e-3)
    assert out.folds[0].train_criterion == pytest.approx(5.5, abs=2e-3)  # F = (2/3)(x - 4) / 2 = 1/2 at 5.5
    assert out.folds[0].default_train_criterion == pytest.approx(10.0, abs=2e-3)
    # Held out: 3/4 of the steps U[4, 6], 1/4 U[29, 31]: F = 0.75 (x - 4) / 2 = 1/2 at x = 4 + 4/3.
    assert out.held_out["elbow_median_cm"] == pytest.approx(4 + 4 / 3, abs=2e-3)
    assert out.held_out["wrist_p90_cm"] == pytest.approx(29 + 2 * 0.6, abs=2e-3)   # 0.75 + 0.25 (x - 29) / 2 = 0.9
    assert out.default["elbow_median_cm"] == pytest.approx(10.0, abs=2e-3)
    assert out.chosen_all == 1
    # The tail criterion sees setting 1's 30-cm user and chooses the uniform 8 cm instead.
    tail = tuning.cross_validate("averaging", SETTINGS, DOCS, folds, "mean_p90")
    # With u4 in training its 30 cm decide the p90 (30.4 against 8.8); without it setting 1 is best.
    assert [f.setting for f in tail.folds] == [2, 2, 2, 1]
    assert tail.folds[0].train_criterion == pytest.approx(8.8, abs=2e-3)
    assert tail.chosen_all == 2


def test_a_tie_keeps_the_defaults():
    docs = [fake_doc({u: 7.0 for u in USERS})] * 2
    out = tuning.cross_validate("averaging", [{}, {"cloud_tolerance_deg": 5.0}], docs,
                                tuning.make_folds(USERS, 2), "mean_median")
    assert [f.setting for f in out.folds] == [0, 0] and out.chosen_all == 0


def test_a_store_without_user_ids_is_refused():
    doc = fake_doc({"u1": 5.0})
    doc["traces"][0]["user"] = None
    with pytest.raises(DataError, match="meta.user"):
        tuning.cross_validate("averaging", [{}], [doc], [(("u1",), ("u2",))], "mean_median")


# ---------------------------------------------------------------------------------------------
# Grids


def test_every_committed_grid_loads_and_names_only_knobs_of_its_estimator():
    labels = tuning.grid_labels()
    assert {"averaging", "viterbi", "smoother", "particle_filter"} <= set(labels)
    for label in labels:
        grid = tuning.load_grid(label)
        cfg = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "estimator" / f"{grid.estimator}.yaml"))
        cls = registry.resolve_target(cfg["_target_"], label, "estimator")
        settings = grid.expand()
        assert settings and len(settings) + 1 <= tuning.TuneProtocol().max_settings
        for s in settings:
            assert set(s) <= set(registry.knob_names(cls))
            registry.instantiate({**cfg, **s}, label, "estimator")  # every value in range


def test_grid_expansion_and_axis_override():
    g = tuning.KnobGrid(label="x", estimator="smoother", grid={"a": (1, 2), "b": (3, 4, 5)},
                        settings=({"a": 9},))
    assert g.expand() == [dict(zip("ab", v)) for v in itertools.product((1, 2), (3, 4, 5))] + [{"a": 9}]
    assert g.with_axis("c", [0, 1]).expand()[:2] == [{"a": 1, "b": 3, "c": 0}, {"a": 1, "b": 3, "c": 1}]
    assert tuning.parse_axis("smoother.sigma_accel=0.7,2,4") == ("smoother", "sigma_accel", [0.7, 2, 4])
    with pytest.raises(ConfigError, match="LABEL.KNOB"):
        tuning.parse_axis("sigma_accel=1")


def test_bad_grid_files(tmp_path):
    (tmp_path / "a.yaml").write_text("estimator: averaging\ngird: {x: [1]}\n")
    with pytest.raises(ConfigError, match="'gird'.*not a key"):
        tuning.load_grid("a", tmp_path)
    (tmp_path / "b.yaml").write_text("grid: {cloud_tolerance_deg: 5}\n")
    with pytest.raises(ConfigError, match="not a non-empty list"):
        tuning.load_grid("b", tmp_path)
    with pytest.raises(ConfigError, match="does not exist"):
        tuning.load_grid("nothing", tmp_path)


# ---------------------------------------------------------------------------------------------
# Real cells on a tiny simulated dataset: resumption, the written config, the plan's errors

TINY = ["dataset=sim_quick", "dataset.n_users=2", "dataset.free_form_s=6", "dataset.below_shoulder_s=6",
        "dataset.gestures=[circle]"]


def _grid(**axes):
    return tuning.KnobGrid(label="averaging", estimator="averaging",
                           grid={"grid_spacing_cm": (10.0,), **axes}, source="test grid")


def test_tuning_resumes_and_reuses_every_stored_cell(tmp_path, monkeypatch):
    overrides = [*TINY, f"results_dir={tmp_path / 'cells'}"]
    grid = _grid(cloud_tolerance_deg=(0.0, 20.0))
    computed = []
    real = runner.compute_cell

    def dies_after_two(cell, *a, **k):
        if len(computed) == 2:
            raise KeyboardInterrupt("killed")
        computed.append(cell.key().cell_id)
        return real(cell, *a, **k)

    monkeypatch.setattr(runner, "compute_cell", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        tuning_cli.tune([grid], overrides, progress=False)
    assert len(computed) == 2  # defaults + one setting stored before the kill
    report = tuning_cli.dry_run([grid], overrides, tuning.TuneProtocol())
    assert "averaging: 3 settings, 2 stored, 1 to run" in report and "2 users" in report

    def counting(cell, *a, **k):
        computed.append(cell.key().cell_id)
        return real(cell, *a, **k)

    monkeypatch.setattr(runner, "compute_cell", counting)
    run = tuning_cli.tune([grid], overrides, progress=False)
    assert len(computed) == 3 and run.ran == 1 and run.reused == 2  # only the missing cell ran
    assert len(set(computed)) == 3
    again = tuning_cli.tune([grid], overrides, progress=False)
    assert again.ran == 0 and again.reused == 3 and len(computed) == 3
    # The same numbers either way.
    assert again.outcomes[0].held_out == run.outcomes[0].held_out

    # The tuned config fitted on all users loads as an ordinary estimator config with its knobs.
    written = tuning_cli.write_outputs(run, "sim_quick", "oracle", "python -m armtrak_bench.commands.tuning ...",
                                   tmp_path / "tables", tmp_path / "conf")
    [cfg_path] = [p for p in written if p.suffix == ".yaml"]
    assert cfg_path.parent.name == "sim_quick_oracle" and cfg_path.name == "averaging.yaml"
    text = cfg_path.read_text()
    assert "# Made by" in text and "python -m armtrak_bench.commands.tuning" in text
    out = run.outcomes[0]
    est = registry.instantiate(OmegaConf.to_container(OmegaConf.load(cfg_path)), "tuned", "estimator")
    chosen = run.plans[0].cells[out.chosen_all].estimator
    assert est.knobs() == chosen.knobs()
    for knob, value in out.settings[out.chosen_all].items():
        assert getattr(est, knob) == value
    # Only values that differ from the class, each with its reason.
    for line in text.splitlines():
        if not line.startswith(("#", "_target_")):
            assert "# differs:" in line
    assert (tmp_path / "tables" / "tune_sim_quick_oracle.md").read_text().count("| averaging |") >= 2
    # The held-out errors are the stored cells' records pooled: the defaults' all-users figure
    # matches the runner's own pooled aggregate of the cell within the quantile approximation.
    doc0 = runner.run_cells([run.plans[0].cells[0]], store_dir=tmp_path / "cells", progress=False)[0][0]
    exact = doc0["aggregates"][-1]["metrics"]["elbow_median_cm"]
    assert out.default["elbow_median_cm"] == pytest.approx(exact, rel=0.03)


def test_plan_refuses_a_knob_the_estimator_does_not_have(tmp_path):
    grid = _grid(sigma_acel=(1.0, 2.0))
    with pytest.raises(ConfigError, match="grid.sigma_acel.*not a tunable knob of Averaging.*cloud_tolerance_deg"):
        tuning_cli.plan(grid, [*TINY, f"results_dir={tmp_path}"], tuning.TuneProtocol())


def test_plan_refuses_a_grid_too_large_with_the_count_and_the_fix(tmp_path):
    grid = _grid(cloud_tolerance_deg=tuple(float(x) for x in range(0, 40, 2)))
    with pytest.raises(ConfigError) as err:
        tuning_cli.plan(grid, [*TINY, f"results_dir={tmp_path}"], tuning.TuneProtocol(max_settings=8))
    assert "has 21 settings" in str(err.value) and "max_settings=8" in str(err.value)
    assert "--max-settings to 21" in err.value.fix


def test_plan_refuses_an_out_of_range_value(tmp_path):
    with pytest.raises(ConfigError, match="cloud_tolerance_deg"):
        tuning_cli.plan(_grid(cloud_tolerance_deg=(500.0,)), [*TINY, f"results_dir={tmp_path}"], tuning.TuneProtocol())


def test_a_single_user_dataset_is_refused_before_any_cell_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "compute_cell", lambda *a, **k: pytest.fail("a cell ran"))
    overrides = [*TINY[:1], "dataset.n_users=1", *TINY[2:], f"results_dir={tmp_path}"]
    with pytest.raises(DataError, match="1 user"):
        tuning_cli.tune([_grid()], overrides, progress=False)


def test_a_dataset_without_user_ids_is_refused(monkeypatch):
    class NoUsers:
        dataset_name = "nousers"

        class dataset:
            @staticmethod
            def trace_ids():
                return ["t0", "t1"]

            @staticmethod
            def load(tid):
                class T:
                    meta = {"session": "free_form"}
                return T()

    with pytest.raises(DataError, match="trace 't0' meta.user.*missing"):
        tuning_cli.dataset_users(NoUsers)


def test_estimator_overrides_are_refused():
    for ov in ("estimator=viterbi", "estimator.sigma_accel=2", "suite=real", "experiment=grid"):
        with pytest.raises(ConfigError, match="cannot be set for a tuning run"):
            tuning_cli.check_overrides([ov])


def test_main_prints_one_paragraph_and_exits_2(capsys):
    assert tuning_cli.main(["--estimators", "no_such_grid"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("armtrak-tuning: error: tune grid 'no_such_grid'") and "Traceback" not in err
    assert tuning_cli.main(["--folds", "1"]) == 2
    assert tuning_cli.main(["estimator=viterbi"]) == 2


# ---------------------------------------------------------------------------------------------
# The committed tuned configs


TUNED = sorted(p for p in (CONF_DIR / "estimator" / "tuned").glob("*/*.yaml"))


@pytest.mark.parametrize("path", TUNED, ids=[f"{p.parent.name}/{p.stem}" for p in TUNED])
def test_committed_tuned_configs_compose_as_estimator_configs(path):
    from hydra import compose, initialize_config_dir

    name = f"tuned/{path.parent.name}/{path.stem}"
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="test"):
        cfg = compose("config", overrides=[f"estimator={name}"])
    est = registry.instantiate(OmegaConf.to_container(cfg.estimator, resolve=True), name, "estimator")
    raw = yaml.safe_load(path.read_text())
    for knob, value in raw.items():
        if knob != "_target_":
            assert getattr(est, knob) == value
    from armtrak_bench.commands import cli

    cli.precheck([f"estimator={name}"])  # armtrak-bench accepts it as it accepts any estimator config
    text = path.read_text()
    assert "python -m armtrak_bench.commands.tuning" in text
    for line in text.splitlines():
        if not line.startswith(("#", "_target_")):
            assert "# differs:" in line
