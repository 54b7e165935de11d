"""Posture priors, held out (docs/tuning.md, "Posture priors on real data (held out)"): no held-out
user's truth enters its own prior or the choice of its knobs.

The end-to-end test runs the whole protocol twice on a tiny simulated dataset, once as it is and
once with one user's truth changed where a prior reads it (``priors._elbow_directions``), and
compares: the knobs chosen for that user's fold (from the run without a prior) and that user's
held-out errors with the prior must not move; the other users' errors with the prior must move
(their priors are fitted on that user), and so must the training scores of a selection made on
prior cells (the leak the protocol avoids), which shows that the comparison can fail.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.arm import priors
from armtrak_bench.commands import tuning as tuning_cli
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.evaluation import runner, tuning
from armtrak_bench.paths import RESULTS_DIR

TINY3 = ["dataset=sim_quick", "dataset.n_users=3", "dataset.free_form_s=6", "dataset.below_shoulder_s=6",
         "dataset.gestures=[circle]"]
GRIDS = [tuning.KnobGrid(label="averaging", estimator="averaging",
                         grid={"grid_spacing_cm": (10.0,), "cloud_tolerance_deg": (0.0, 20.0)}, source="test grid"),
         tuning.KnobGrid(label="smoother", estimator="smoother",
                         grid={"grid_spacing_cm": (10.0,), "sigma_accel": (0.7, 4.0)}, source="test grid")]
TURN = Rotation.from_euler("x", 70, degrees=True)


def _corrupt(monkeypatch, corrupt_user):
    """Turn ``corrupt_user``'s elbow directions by 70 degrees wherever a prior is fitted on them
    (None: nobody's); return the real function, to restore."""
    real = priors._elbow_directions

    def directions(trace, every_s):
        u = real(trace, every_s)
        return TURN.apply(u) if trace.meta.get("user") == corrupt_user else u

    monkeypatch.setattr(priors, "_elbow_directions", directions)
    return real


def _no_prior_run(tmp_path, name: str):
    """The tuning run without a prior on its own store, its tables written: (run, its
    NoPriorRun read back from the folds table, the overrides)."""
    overrides = [*TINY3, f"results_dir={tmp_path / name / 'cells'}"]
    plain = tuning_cli.tune(GRIDS, overrides, progress=False)
    first = plain.plans[0].cells[0]
    tuning_cli.write_outputs(plain, first.dataset_name, first.orientation_name, "python -m ... (test)",
                             tmp_path / name / "tables", None)
    folds_csv = tmp_path / name / "tables" / f"tune_{first.dataset_name}_{first.orientation_name}_folds.csv"
    return plain, tuning.read_no_prior_run(folds_csv), overrides


def _pipeline(tmp_path, name: str, monkeypatch, corrupt_user=None, with_leaky=True):
    """The run without a prior (tables written), then the prior protocol on its folds table; with
    ``corrupt_user``, that user's elbow directions are turned by 70 degrees wherever a prior is
    fitted on them. Each run has its own store (a cell's key does not hold the truth). ``with_leaky``
    False skips the leaky run (None in its place) for tests that do not read it."""
    real = _corrupt(monkeypatch, corrupt_user)
    plain, no_prior, overrides = _no_prior_run(tmp_path, name)
    seen = []  # (the trace's user, the users its prior was fitted on)
    real_run_trace = runner.run_trace

    def spying(est, trace, *a, **k):
        if getattr(est, "prior", None) is not None:
            seen.append((trace.meta["user"], tuple(est.prior.users)))
        return real_run_trace(est, trace, *a, **k)

    monkeypatch.setattr(runner, "run_trace", spying)
    with_prior = tuning_cli.tune_with_prior(no_prior, None, overrides, progress=False)
    # The leaky way: choosing on cells run with prior=leave_one_user_out.
    leaky = (tuning_cli.tune(GRIDS, [*overrides, "prior=leave_one_user_out"], progress=False)
             if with_leaky else None)
    monkeypatch.setattr(runner, "run_trace", real_run_trace)
    monkeypatch.setattr(priors, "_elbow_directions", real)
    return plain, no_prior, with_prior, leaky, seen


def _records(outcome, user):
    return [f for f in outcome.folds if f.test_users == (user,)][0]


def test_no_held_out_truth_enters_its_own_prior_or_the_choice_of_its_knobs(tmp_path, monkeypatch):
    plain, no_prior, clean, leaky, seen = _pipeline(tmp_path, "clean", monkeypatch)
    users = plain.users
    assert len(users) == 3
    held = users[0]
    plain_bent, no_prior_bent, bent, leaky_bent, seen_bent = _pipeline(tmp_path, "bent", monkeypatch, corrupt_user=held)

    # Every trace was run with a prior fitted on the other users only, and every user's prior was
    # fitted on all the others.
    for log in (seen, seen_bent):
        assert log and all(u not in fitted for u, fitted in log)
        assert {(u, fitted) for u, fitted in log} == {(u, tuple(x for x in users if x != u)) for u in users}

    # The knobs per fold are the run's without a prior, in the order of its folds.
    for o, po in zip(plain.outcomes, clean.outcomes):
        chosen = [o.settings[f.setting] for f in o.folds]
        assert [{k: v for k, v in po.settings[i].items() if k != "prior_weight"} for i in po.fold_setting] == chosen
        assert all(po.settings[i].get("prior_weight") == (1.0 if o.label == "smoother" else None)
                   for i in po.fold_setting)

    for label_index in range(len(GRIDS)):
        a, b = clean.outcomes[label_index], bent.outcomes[label_index]
        # The held-out user's own errors with the prior do not depend on its truth ...
        assert _records(a, held).test == _records(b, held).test
        # ... while the other users' do (the change reaches the priors fitted on it): the
        # comparison above can fail.
        assert any(_records(a, u).test != _records(b, u).test for u in users[1:])

    # The choice of the held-out user's knobs: made without a prior. The three assertions below
    # hold by construction (the corruption reaches only the priors' fit, which a run without a
    # prior never calls); what makes the protocol's point is the contrast with the leaky choice
    # after them: chosen on prior cells, the training scores of the held-out user's fold move.
    assert no_prior_bent.fold_settings == no_prior.fold_settings
    assert no_prior_bent.held_out == no_prior.held_out
    for a, b in zip(plain.outcomes, plain_bent.outcomes):
        assert [f.train_criteria for f in a.folds] == [f.train_criteria for f in b.folds]
    fold_of_held = [i for i, (_, test) in enumerate(plain.folds) if test == (held,)][0]
    leak_moved = [lk.folds[fold_of_held].train_criteria != lb.folds[fold_of_held].train_criteria
                  for lk, lb in zip(leaky.outcomes, leaky_bent.outcomes)]
    assert any(leak_moved)
    # A run like the leaky one says so in its table, and the prior protocol refuses its choices.
    assert plain.prior == "none" and leaky.prior == "leave_one_user_out"
    first = leaky.plans[0].cells[0]
    tuning_cli.write_outputs(leaky, first.dataset_name, first.orientation_name, "python -m ... (test)",
                             tmp_path / "leaky", None)
    with pytest.raises(DataError, match="'prior': is leave_one_user_out"):
        tuning.read_no_prior_run(tmp_path / "leaky" / f"tune_{first.dataset_name}_{first.orientation_name}_folds.csv")


def test_the_prior_table_and_its_summary(tmp_path, monkeypatch):
    plain, no_prior, clean, _, _ = _pipeline(tmp_path, "t", monkeypatch, with_leaky=False)
    written = tuning_cli.write_prior_outputs(clean, "python -m ... --prior-at X", tmp_path / "out", tmp_path / "conf")
    md, csv, folds_csv = written[:3]
    assert md.name.endswith("_prior.md") and "Nothing is chosen on a result with a prior" in md.read_text()
    df = pd.read_csv(csv)
    assert set(df["kind"]) == {"tuned_held_out", "no_prior_held_out"}
    # The no-prior rows are the run without a prior's, to the digit.
    for o in plain.outcomes:
        row = df[(df["estimator"] == o.label) & (df["kind"] == "no_prior_held_out")].iloc[0]
        assert row["elbow_median_cm"] == pytest.approx(o.held_out["elbow_median_cm"], abs=1e-12)
    table = tuning.target_table([csv])
    assert "| -15% |" in table
    # ... and the summary reads the rows with the prior (the centroid's with-prior figures are
    # in it, not its figures without a prior, where the two differ)
    with_prior = [o for o in clean.outcomes if o.label == tuning.CENTROID][0].held_out
    without = [o for o in plain.outcomes if o.label == tuning.CENTROID][0].held_out
    assert tuning.four(with_prior) in table
    if tuning.four(without) != tuning.four(with_prior):
        assert tuning.four(without) not in table
    configs = [p for p in written if p.suffix == ".yaml"]
    assert {p.name for p in configs} == {"averaging.yaml", "smoother.yaml"}
    smoother = [p for p in configs if p.name == "smoother.yaml"][0].read_text()
    assert "prior=leave_one_user_out" in smoother and "prior_weight: 1.0" in smoother
    assert "prior_weight" not in [p for p in configs if p.name == "averaging.yaml"][0].read_text().split("_target_")[1]
    # A weight other than 1 is named apart.
    assert tuning_cli.prior_suffix(1.0) == "_prior" and tuning_cli.prior_suffix(0.5) == "_prior_w0.5"


def _header(path) -> list[str]:
    return Path(path).read_text().splitlines()[0].split(",")


def test_the_writers_write_the_tables_builders_text_in_the_committed_layout(tmp_path, monkeypatch):
    """Both writers (one shared table writer and config writer): each .md is its builder's text,
    and each csv has the columns, in the order, of the committed tables of its kind (so a new
    table reads as the committed ones do)."""
    plain, no_prior, clean, _, _ = _pipeline(tmp_path, "w", monkeypatch, with_leaky=False)
    tables = tmp_path / "w" / "tables"
    first = plain.plans[0].cells[0]
    stem = f"tune_{first.dataset_name}_{first.orientation_name}"
    title = f"Cross-validated tuning: {first.dataset_name}, orientation={first.orientation_name}"
    assert (tables / f"{stem}.md").read_text() == tuning.markdown(plain.outcomes, title, "python -m ... (test)",
                                                                  len(plain.users), len(plain.folds))
    committed = RESULTS_DIR / "tables"
    # The committed tables without a prior were written before the prior column (after the command).
    old = _header(committed / "tune_mocap_oracle_mean_median_p90.csv")
    at = old.index("command") + 1
    assert _header(tables / f"{stem}.csv") == [*old[:at], "prior", *old[at:]]
    assert _header(tables / f"{stem}_folds.csv") == _header(committed / "tune_mocap_oracle_mean_median_p90_folds.csv")

    written = tuning_cli.write_prior_outputs(clean, "python -m ... --prior-at X", tmp_path / "out", tmp_path / "conf")
    md, csv, folds_csv = written[:3]
    assert md.read_text() == tuning.prior_markdown(
        clean.outcomes, no_prior, f"Posture priors, held out: {no_prior.dataset}, orientation={no_prior.orientation}",
        "python -m ... --prior-at X", len(clean.users), 1.0)
    assert _header(csv) == _header(committed / "tune_mocap_oracle_mean_median_p90_prior.csv")
    assert _header(folds_csv) == _header(committed / "tune_mocap_oracle_mean_median_p90_prior_folds.csv")
    assert [p.parent.name for p in written[3:]] == [f"{stem.removeprefix('tune_')}_prior"] * 2


def test_knobs_text_reads_back():
    for setting in ({}, {"sigma_accel": 4.0, "project_to_sphere": False}, {"cloud_softness_deg": 0},
                    {"cloud_tolerance_deg": 25.0, "cloud_softness_deg": 5.0}):
        back = tuning.parse_knobs_text(tuning.knobs_text(setting))
        assert back == setting and [type(v) for v in back.values()] == [type(v) for v in setting.values()]
    with pytest.raises(DataError, match="not 'defaults'"):
        tuning.parse_knobs_text("sigma_accel 4")
    with pytest.raises(DataError, match="does not read back"):
        tuning.parse_knobs_text("v=0.50")
    # A string value yaml cannot read is written as it is, and read back as that string.
    assert tuning.knobs_text({"v": "["}) == "v=[" and tuning.parse_knobs_text("v=[") == {"v": "["}


def _tables(tmp_path, command: str, prior: str | None = None):
    """A main and a folds table of a run on two users, as the tuning command writes them; with
    ``prior``, the main table has the prior column (else: written before it, as committed ones)."""
    pd.DataFrame([{"dataset": "d", "orientation": "oracle", "traces": "all", "command": command,
                   **({} if prior is None else {"prior": prior}), "estimator": "averaging",
                   "kind": "tuned_held_out", "criterion": "mean_median",
                   "chosen_all_users": "defaults", "elbow_median_cm": 1.0, "elbow_p90_cm": 2.0,
                   "wrist_median_cm": 1.0, "wrist_p90_cm": 2.0}]).to_csv(tmp_path / "tune_d_oracle.csv", index=False)
    pd.DataFrame([{"estimator": "averaging", "fold": f, "test_users": u, "chosen": "defaults",
                   **{f"test_{j}_{s}_cm": 1.0 for j in ("elbow", "wrist") for s in ("median", "p90")}}
                  for f, u in enumerate(["a", "b"])]).to_csv(tmp_path / "tune_d_oracle_folds.csv", index=False)
    return tmp_path / "tune_d_oracle_folds.csv"


def test_a_run_that_chose_with_a_prior_is_refused(tmp_path):
    # The prior column says it (the command is not read then) ...
    for command in ("python -m armtrak_bench.commands.tuning dataset=d",
                    "python -m armtrak_bench.commands.tuning dataset=d prior=none"):
        path = _tables(tmp_path, command, prior="leave_one_user_out")
        with pytest.raises(DataError, match="'prior': is leave_one_user_out.*held-out users' truth"):
            tuning.read_no_prior_run(path)
    path = _tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d prior=leave_one_user_out",
                   prior="none")
    assert tuning.read_no_prior_run(path).fold_tests == {"averaging": ["a", "b"]}
    # ... and in a table written before the column, the command's prior= override (the fallback).
    path = _tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d prior=leave_one_user_out")
    with pytest.raises(DataError, match="'prior': is leave_one_user_out.*held-out users' truth"):
        tuning.read_no_prior_run(path)
    path = _tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d prior=none")
    assert tuning.read_no_prior_run(path).fold_tests == {"averaging": ["a", "b"]}
    path = _tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d")
    assert tuning.read_no_prior_run(path).fold_tests == {"averaging": ["a", "b"]}
    # The committed tables: one without a prior (written before the column) is read, a prior
    # table's own folds table is refused by its prior column.
    committed = RESULTS_DIR / "tables"
    assert set(tuning.read_no_prior_run(committed / "tune_mocap_oracle_mean_median_p90_folds.csv").fold_tests) \
        == {"averaging", "smoother", "smoother_tail"}
    with pytest.raises(DataError, match="'prior': is leave_one_user_out"):
        tuning.read_no_prior_run(committed / "tune_mocap_oracle_mean_median_p90_prior_folds.csv")
    with pytest.raises(DataError, match="_folds.csv"):
        tuning.read_no_prior_run(tmp_path / "tune_d_oracle.csv")


def test_a_folds_table_and_a_main_table_of_different_runs_are_refused(tmp_path):
    """Every estimator of the folds table has held-out rows in the main table and the other way
    round (what the prior tables' rows rely on), and there is at least one."""
    path = _tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d")
    folds = pd.read_csv(path)
    pd.concat([folds, folds.assign(estimator="smoother")]).to_csv(path, index=False)
    with pytest.raises(DataError, match=r"names \['averaging', 'smoother'\].*name \['averaging'\]"):
        tuning.read_no_prior_run(path)
    folds.iloc[:0].to_csv(path, index=False)
    with pytest.raises(DataError, match="names no estimator"):
        tuning.read_no_prior_run(path)


def test_the_nested_prior_needs_an_option(tmp_path):
    no_prior = tuning.read_no_prior_run(_tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d"))
    with pytest.raises(ConfigError, match="has no option"):
        tuning_cli.nested_prior(no_prior, None, TINY3, [])


def test_folds_of_another_dataset_and_a_prior_override_are_refused(tmp_path):
    no_prior = tuning.read_no_prior_run(_tables(tmp_path, "python -m armtrak_bench.commands.tuning dataset=d"))
    overrides = [*TINY3, f"results_dir={tmp_path / 'cells'}"]
    with pytest.raises(ConfigError, match="prior"):
        tuning_cli.tune_with_prior(no_prior, None, [*overrides, "prior=leave_one_user_out"], progress=False)
    with pytest.raises(ConfigError, match="prior-weight"):
        tuning_cli.tune_with_prior(no_prior, None, overrides, prior_weight=0.0, progress=False)
    with pytest.raises(ConfigError, match="were tuned on d/oracle|was tuned on d/oracle"):
        tuning_cli.tune_with_prior(no_prior, None, overrides, progress=False)


def test_the_nested_prior_choice_never_sees_the_held_out_truth(tmp_path, monkeypatch):
    """The nested selection (--nested-prior): with one user's truth turned where priors read it,
    the option chosen for that user's fold, every option's training score there and that user's
    held-out errors stay the same; the other folds' training scores move (their training users'
    priors see that user), so the comparison can fail."""
    options = [tuning_cli.PriorOption(None), tuning_cli.PriorOption(0.05, 1.0), tuning_cli.PriorOption(0.8, 0.5)]

    def nested(name, corrupt_user=None):
        real = _corrupt(monkeypatch, corrupt_user)
        plain, no_prior, overrides = _no_prior_run(tmp_path, name)
        result = tuning_cli.nested_prior(no_prior, None, overrides, options)
        monkeypatch.setattr(priors, "_elbow_directions", real)
        return plain, result

    plain, clean = nested("clean")
    held = plain.users[0]
    _, bent = nested("bent", corrupt_user=held)
    moved = []
    for label in clean:
        for (test, chosen, scores), (test_b, chosen_b, scores_b), s, s_b in zip(
                clean[label]["folds"], bent[label]["folds"], clean[label]["per_user"], bent[label]["per_user"]):
            assert test == test_b
            if test == (held,):
                assert chosen == chosen_b and scores == scores_b and s == s_b
            else:
                moved.append(scores != scores_b)
        # 'no prior' is an option, scored without any prior: equal in every fold
        for (_, _, scores), (_, _, scores_b) in zip(clean[label]["folds"], bent[label]["folds"]):
            assert scores[0] == scores_b[0]
    assert any(moved)
    md = tuning.nested_prior_markdown(clean, tuning.read_no_prior_run(
        tmp_path / "clean" / "tables" / "tune_sim_quick_oracle_folds.csv"), "python -m ...")
    assert "chosen per fold (nested)" in md and "| smoother |" in md


def test_prior_options_are_checked_before_any_work():
    assert tuning_cli.parse_prior_option("0.8:0.5") == tuning_cli.PriorOption(0.8, 0.5)
    assert tuning_cli.parse_prior_option("0.05") == tuning_cli.PriorOption(0.05, 1.0)
    for bad in ("1.5:1", "0.5:0", "x", "0.5:1:2", "0:1"):
        with pytest.raises(ConfigError, match="FLOOR:WEIGHT"):
            tuning_cli.parse_prior_option(bad)
