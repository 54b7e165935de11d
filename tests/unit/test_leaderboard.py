"""The leaderboard guard: recomputed on the frozen suite, it must match results/leaderboard.csv;
a worse score, a better score, a missing or a new entry each fail until the update command runs."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from armtrak_bench.commands import leaderboard as leaderboard_command
from armtrak_bench.evaluation import leaderboard as L


@pytest.fixture(scope="module")
def current():
    return L.compute()


def test_committed_leaderboard_matches_recomputed_suite(current):
    findings = L.check(L.LEADERBOARD_CSV, current=current)
    assert findings == [], "\n".join(map(str, findings)) + "\nintended? python -m armtrak_bench.commands.leaderboard --update"


def test_every_suite_entry_is_on_the_leaderboard(current):
    stored = L.load()
    assert set(stored["estimator"]) == {e.name for e in L.FROZEN_SUITE}
    assert set(stored["session"]) == {"free_form", "gestures", "all"}
    assert set(stored["metric"]) == set(L.METRICS)


def test_the_stored_knob_hashes_are_the_frozen_suites():
    # A knob added to an estimator class must not move the key its stored scores are filed
    # under without an update on purpose (the knob_hash column is not among the values compared).
    from armtrak_bench.evaluation.runner import knob_hash

    stored = pd.read_csv(L.LEADERBOARD_CSV).groupby("estimator").knob_hash.first()
    assert {e.name: knob_hash(L.build_estimator(e)) for e in L.FROZEN_SUITE} == stored.to_dict()


def test_worsened_knob_fails_then_passes_after_update(current, tmp_path):
    csv = tmp_path / "leaderboard.csv"
    shutil.copy(L.LEADERBOARD_CSV, csv)
    # Widening every cloud by 45 degrees dilutes the centroid: averaging gets worse on every score
    # (measured: +4.4 cm wrist median over all traces; 25 degrees is worse overall but better on gestures).
    worse_avg = L.compute(["averaging"], overrides={"averaging": {"cloud_tolerance_deg": 45.0}})
    worse = pd.concat([current[current["estimator"] != "averaging"], worse_avg], ignore_index=True)
    findings = L.check(csv, current=worse)
    assert findings, "a worsened knob must fail the check"
    assert {f.kind for f in findings} == {"worse"}
    assert {f.estimator for f in findings} == {"averaging"}
    assert any(f.metric == "wrist_median_cm" and f.session == "all" for f in findings)
    assert leaderboard_command.main(["--csv", str(csv), "--markdown"]) == 0
    L.update(csv, worse)
    assert L.check(csv, current=worse) == []
    # ... and the original scores now count as "better" against the updated file.
    back = L.check(csv, current=current)
    assert back and {f.kind for f in back} == {"better"}


def _stored_copy():
    return L.load().copy()


def test_better_missing_and_new_entries_fail():
    stored = _stored_copy()
    cur = stored.copy()
    i = cur.index[(cur["estimator"] == "viterbi") & (cur["session"] == "all") & (cur["metric"] == "wrist_median_cm")][0]
    cur.loc[i, "value"] -= 5 * L.DETERMINISTIC_TOL_CM     # better by five times the precision
    j = cur.index[(cur["estimator"] == "averaging") & (cur["metric"] == "elbow_median_cm")][0]
    removed = cur.loc[j].copy()
    cur = cur.drop(index=j)
    extra = removed.copy()
    extra["estimator"] = "brand_new"
    cur = pd.concat([cur, extra.to_frame().T], ignore_index=True)
    kinds = {(f.kind, f.estimator) for f in L.compare(cur, stored)}
    assert kinds == {("better", "viterbi"), ("missing", "averaging"), ("new", "brand_new")}


def test_tolerances_deterministic_exact_stochastic_stated():
    stored = _stored_copy()
    cm = (stored["unit"] == "cm") & stored["value"].notna()
    det = stored[~stored["stochastic"].astype(bool) & cm]
    sto = stored[stored["stochastic"].astype(bool) & cm]
    assert np.allclose(det["tolerance"], np.maximum(L.DETERMINISTIC_TOL_CM, L.DETERMINISTIC_REL_TOL * det["value"].abs()))
    assert (det["tolerance"] == L.DETERMINISTIC_TOL_CM).sum() > len(det) / 2
    # Scores that are not in cm (coverage, log score) have their own precision; missing ones none.
    frac = stored[~stored["stochastic"].astype(bool) & (stored["unit"] != "cm") & stored["value"].notna()]
    assert len(frac) and np.all(frac["tolerance"] == L.FRACTION_TOL)
    assert np.all(stored.loc[stored["value"].isna(), "tolerance"] == 0)
    assert set(sto["estimator"]) == {"particle_filter"}
    assert np.allclose(sto["tolerance"], np.maximum(L.STOCHASTIC_REL_TOL * sto["value"].abs(), L.STOCHASTIC_ABS_TOL_CM))
    # Within tolerance passes, beyond it fails (both for the stochastic entry).
    cur = stored.copy()
    k = cur.index[cur["estimator"] == "particle_filter"][0]
    cur.loc[k, "value"] += 0.9 * cur.loc[k, "tolerance"]
    assert L.compare(cur, stored) == []
    cur.loc[k, "value"] += 0.2 * cur.loc[k, "tolerance"]
    assert [f.kind for f in L.compare(cur, stored)] == ["worse"]


def test_unknown_entry_is_a_config_error():
    from armtrak_bench.errors import ConfigError

    with pytest.raises(ConfigError, match="not in the frozen suite"):
        L.compute(["nope"])


def test_precision_passes_round_off_and_fails_a_real_change():
    """A library-sized difference (measured: at most about 2e-4 cm) passes in both directions;
    twice the stated precision fails, as worse and as better."""
    stored = _stored_copy()
    det = stored.index[~stored["stochastic"].astype(bool) & (stored["value"] < 100) & (stored["unit"] == "cm")]
    for delta in (2e-4, -2e-4):
        cur = stored.copy()
        cur.loc[det, "value"] += delta
        assert L.compare(cur, stored) == []
    for delta, kind in ((2 * L.DETERMINISTIC_TOL_CM, "worse"), (-2 * L.DETERMINISTIC_TOL_CM, "better")):
        cur = stored.copy()
        cur.loc[det[0], "value"] += delta
        assert [f.kind for f in L.compare(cur, stored)] == [kind]


def test_posterior_scores_are_guarded_and_missing_where_there_is_no_posterior():
    """The probabilistic scores are on the leaderboard for the estimators that return a posterior,
    NaN (missing, not zero) for the others, and a changed coverage fails the check."""
    stored = _stored_copy()
    cov = stored[(stored["metric"] == "elbow_cov90") & (stored["session"] == "all")].set_index("estimator")["value"]
    assert cov[["viterbi", "viterbi_fast", "fixed_lag_viterbi", "double_integration"]].isna().all()
    assert cov[["smoother", "averaging", "beam_search", "particle_filter"]].between(0, 1).all()
    cur = stored.copy()
    i = cur.index[(cur["estimator"] == "smoother") & (cur["metric"] == "elbow_cov90") & (cur["session"] == "all")][0]
    cur.loc[i, "value"] += 2 * L.FRACTION_TOL
    assert [(f.kind, f.metric) for f in L.compare(cur, stored)] == [("worse", "elbow_cov90")]


def test_environment_is_recorded_with_the_leaderboard(tmp_path):
    env = L.stored_env()
    assert env is not None, "results/leaderboard_env.json is missing: python -m armtrak_bench.commands.leaderboard --update"
    assert set(L.ENV_PACKAGES) <= set(env["packages"])
    assert env["packages"]["numpy"] and env["python"]
    now = L.current_env()
    assert L.env_differences(now, now) == []
    older = {**now, "packages": {**now["packages"], "numpy": "0.0"}}
    assert L.env_differences(older, now) == [f"numpy: 0.0 -> {now['packages']['numpy']}"]
    assert L.env_differences(None, now) == ["no environment is recorded with the stored leaderboard"]
    # update() writes the record beside the csv it writes.
    csv = tmp_path / "board.csv"
    L.update(csv, L.load())
    assert L.env_path(csv).name == "board_env.json" and L.stored_env(csv) == L.current_env()
