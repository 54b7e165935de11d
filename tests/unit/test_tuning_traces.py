"""Tuning on a selection of traces (--traces moving|still, docs/tuning.md): the shoulder-speed
test, the selection applied before the folds, and its refusals."""

from __future__ import annotations

import pytest

from armtrak_bench.commands import tuning as tuning_cli
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.evaluation import tuning

Q = [i / 20 for i in range(21)]


def record(user, trace_id, err, n=2001):
    values = [err - 1.0 + 2.0 * q for q in Q]  # U[err - 1, err + 1]
    return {"trace_id": trace_id, "user": user, "n_scored": n, "n_steps": n,
            "error_quantiles": {"q": Q, "elbow_cm": values, "wrist_cm": values}}


def test_the_moving_test_is_the_mean_shoulder_speed_against_0_3_m_per_s():
    assert tuning.MOVING_SHOULDER_MPS == 0.3
    fast, slow = {"shoulder_path_m": 3.1}, {"shoulder_path_m": 2.9}
    assert tuning.trace_selected(fast, 10.0, "moving") and not tuning.trace_selected(fast, 10.0, "still")
    assert tuning.trace_selected(slow, 10.0, "still") and not tuning.trace_selected(slow, 10.0, "moving")
    assert tuning.trace_selected({}, 10.0, "all")  # no meta needed to keep everything
    for bad in ({}, {"shoulder_path_m": None}, {"shoulder_path_m": float("nan")}):
        with pytest.raises(DataError, match="shoulder_path_m.*moving or still"):
            tuning.trace_selected({"trace_id": "t0", **bad}, 10.0, "moving")
    with pytest.raises(ConfigError, match="traces"):
        tuning.TuneProtocol(traces="fast")


# Two users x (one moving, one still trace); setting 1 is better on the still traces and much
# worse on the moving ones, setting 2 the other way round.
TRACES = {("u1", "u1-move"): (10.0, 20.0, 6.0), ("u1", "u1-still"): (10.0, 4.0, 12.0),
          ("u2", "u2-move"): (10.0, 20.0, 6.0), ("u2", "u2-still"): (10.0, 4.0, 12.0),
          ("u3", "u3-move"): (10.0, 20.0, 6.0), ("u3", "u3-still"): (10.0, 4.0, 12.0)}
DOCS = [{"traces": [record(u, t, errs[i]) for (u, t), errs in TRACES.items()]} for i in range(3)]
SETTINGS = [{}, {"sigma_accel": 0.7}, {"sigma_accel": 8.0}]


def test_the_selection_decides_the_choice_and_the_held_out_errors():
    folds = tuning.make_folds([u for u, _ in TRACES], 0)
    everything = tuning.cross_validate("smoother", SETTINGS, DOCS, folds, "mean_median")
    # All traces: each setting's pooled median is the midpoint of a two-uniform mixture; setting
    # 2's is 9 (U[5, 7] and U[11, 13]), setting 1's 12, the defaults' 10.
    assert [f.setting for f in everything.folds] == [2, 2, 2]
    moving = {t for _, t in TRACES if t.endswith("move")}
    only = tuning.cross_validate("smoother", SETTINGS, tuning.select_traces(DOCS, moving), folds, "mean_median")
    assert [f.setting for f in only.folds] == [2, 2, 2]
    assert only.held_out["elbow_median_cm"] == pytest.approx(6.0, abs=2e-3)
    assert only.held_out["n_traces"] == 3 and only.default["elbow_median_cm"] == pytest.approx(10.0, abs=2e-3)
    still = {t for _, t in TRACES if t.endswith("still")}
    only = tuning.cross_validate("smoother", SETTINGS, tuning.select_traces(DOCS, still), folds, "mean_median")
    assert [f.setting for f in only.folds] == [1, 1, 1]
    assert only.held_out["elbow_median_cm"] == pytest.approx(4.0, abs=2e-3)
    # The documents themselves are not changed by a selection.
    assert len(DOCS[0]["traces"]) == 6


class _Trace:
    def __init__(self, user, path, duration=10.0):
        self.meta = {"user": user, "shoulder_path_m": path}
        self.duration = duration


class _Cell:
    dataset_name = "fake"

    class dataset:
        TRACES = {"a": _Trace("u1", 10.0), "b": _Trace("u1", 1.0), "c": _Trace("u2", 5.0), "d": _Trace("u3", 0.5)}

        @classmethod
        def trace_ids(cls):
            return list(cls.TRACES)

        @classmethod
        def load(cls, tid):
            return cls.TRACES[tid]


def test_dataset_selection_keeps_the_users_of_the_selected_traces_only():
    users, keep = tuning_cli.dataset_selection(_Cell, "moving")
    assert keep == {"a", "c"} and users == ["u1", "u2"]  # u3 has no moving trace: in no fold
    users, keep = tuning_cli.dataset_selection(_Cell, "still")
    assert keep == {"b", "d"} and users == ["u1", "u3"]
    users, keep = tuning_cli.dataset_selection(_Cell, "all")
    assert keep == {"a", "b", "c", "d"} and users == ["u1", "u1", "u2", "u3"]


def test_a_selection_without_traces_or_without_the_shoulder_path_is_refused(monkeypatch):
    monkeypatch.setattr(_Cell.dataset, "TRACES", {"a": _Trace("u1", 0.1), "b": _Trace("u2", 0.2)})
    with pytest.raises(DataError, match="has no moving trace"):
        tuning_cli.dataset_selection(_Cell, "moving")
    monkeypatch.setattr(_Cell.dataset, "TRACES", {"a": _Trace("u1", None)})
    with pytest.raises(DataError, match="trace 'a' meta.shoulder_path_m"):
        tuning_cli.dataset_selection(_Cell, "moving")


def test_the_outputs_of_a_selection_are_named_apart(tmp_path):
    outcome = tuning.cross_validate("averaging", [{}], DOCS[:1], tuning.make_folds(["u1", "u2"], 0), "mean_median")
    run = tuning_cli.TuneRun(outcomes=[outcome], plans=[], folds=[], users=["u1", "u2"], ran=0, reused=1,
                             traces="moving", n_traces=3)
    written = tuning_cli.write_outputs(run, "mocap", "oracle", "cmd", tmp_path, None)
    assert [p.name for p in written] == ["tune_mocap_oracle_moving.md", "tune_mocap_oracle_moving.csv",
                                         "tune_mocap_oracle_moving_folds.csv"]
    assert "moving traces only (3" in written[0].read_text()


def test_runs_under_another_protocol_never_overwrite_each_others_outputs(tmp_path):
    assert tuning.output_suffix() == ""
    assert tuning.output_suffix("moving") == "_moving"
    assert tuning.output_suffix("all", "mean_median_p90") == "_mean_median_p90"
    assert tuning.output_suffix("still", "mean_p90") == "_still_mean_p90"
    outcome = tuning.cross_validate("averaging", [{}], DOCS[:1], tuning.make_folds(["u1", "u2"], 0), "mean_p90")
    run = tuning_cli.TuneRun(outcomes=[outcome], plans=[], folds=[], users=["u1", "u2"], ran=0, reused=1,
                             traces="moving", n_traces=3, criterion="mean_p90")
    [md, *_] = tuning_cli.write_outputs(run, "mocap", "oracle", "cmd", tmp_path, None)
    assert md.name == "tune_mocap_oracle_moving_mean_p90.md"
    assert tuning.output_suffix("all", "mean_median", "online") == "_online"
    [md, *_] = tuning_cli.write_outputs(run, "mocap", "oracle", "cmd", tmp_path, None, tag="online")
    assert md.name == "tune_mocap_oracle_moving_mean_p90_online.md"


def test_a_tag_that_is_not_a_plain_name_is_refused(capsys):
    assert tuning_cli.main(["dataset=mocap", "--estimators", "averaging", "--tag", "a/b", "--dry-run"]) == 2
    assert "--tag" in capsys.readouterr().err


def _table(tmp_path, name, traces, centroid, others):
    import pandas as pd

    rows = []
    for est, errs in [("averaging", centroid), *others]:
        rows.append({"dataset": "mocap", "orientation": "oracle", "traces": traces, "command": "cmd",
                     "estimator": est, "kind": "tuned_held_out", "criterion": "mean_median_p90",
                     "criterion_value": sum(errs) / 4, "chosen_all_users": "defaults",
                     **dict(zip(["elbow_median_cm", "elbow_p90_cm", "wrist_median_cm", "wrist_p90_cm"], errs))})
        rows.append({**rows[-1], "kind": "default", "criterion_value": 0.0})  # never read
    pd.DataFrame(rows).to_csv(tmp_path / name, index=False)
    return tmp_path / name


def test_the_target_table_takes_the_best_held_out_estimator_and_checks_all_four_numbers(tmp_path):
    met = _table(tmp_path, "a.csv", "all", (10.0, 20.0, 10.0, 20.0),
                 [("smoother", (8.4, 17.0, 8.5, 16.0)), ("viterbi", (8.0, 30.0, 8.0, 30.0))])
    short = _table(tmp_path, "b.csv", "moving", (10.0, 20.0, 10.0, 20.0), [("smoother", (8.9, 19.0, 9.0, 17.0))])
    text = tuning.target_table([met, short])
    first, second = text.splitlines()[2:]
    # smoother (criterion 12.475) beats viterbi (19.0); -16%, -15%; -15%, -20% all reach -15%.
    assert "| smoother (defaults) |" in first and "-16.0%, -15.0%; -15.0%, -20.0%" in first
    assert first.endswith("| -15% | **met** |")
    # Moving clips: the target is 10 %; -11%, -5%; -10%, -15%: three of four.
    assert "| moving |" in second and "-11.0%, -5.0%; -10.0%, -15.0%" in second
    assert second.endswith("| -10% | no (3 of 4) |")
    import pandas as pd

    pd.read_csv(met).drop(columns=["traces"]).to_csv(tmp_path / "old.csv", index=False)
    with pytest.raises(DataError, match="re-run the tuning command"):
        tuning.target_table([tmp_path / "old.csv"])


def test_the_readme_table_puts_each_estimators_defaults_beside_its_held_out_errors(tmp_path):
    import pandas as pd

    path = _table(tmp_path, "a.csv", "all", (10.0, 20.0, 10.0, 20.0), [("smoother", (8.4, 17.0, 8.5, 16.0))])
    df = pd.read_csv(path)
    df.loc[df["kind"] == "default", ["elbow_median_cm", "elbow_p90_cm"]] = [[11.0, 21.0], [12.5, 29.0]]
    df.to_csv(path, index=False)
    [row] = tuning.defaults_beside_tuned([path]).splitlines()[2:]
    assert row == ("| mocap | oracle | all | 11.00 / 21.00 | 10.00 / 20.00 | smoother | 12.50 / 29.00 | "
                   "**8.40 / 17.00** | **met** |")
    df[df["estimator"] != "smoother"].to_csv(tmp_path / "lone.csv", index=False)
    with pytest.raises(DataError, match="no probabilistic estimator"):
        tuning.defaults_beside_tuned([tmp_path / "lone.csv"])
