"""A metric is defined once (issue 16 item 2): its pooling rule and its summary / table columns
come from its Metric, and nothing else has to change when one is added.

The pooled aggregates derived from METRICS are checked against the hand-written
``pooled_aggregates`` that preceded them (kept here, verbatim, as the oracle) on runs with and
without a posterior; the summary and table columns against the hand lists they replace."""

from __future__ import annotations

import math

import numpy as np
import pytest

from armtrak_bench.commands.cli import SUMMARY_COLUMNS, TABLE_COLUMNS, format_table, summary_columns, summary_frame
from armtrak_bench.errors import ConfigError
from armtrak_bench.evaluation import metrics as M
from armtrak_bench.evaluation.metrics import (METRIC_BY_NAME, METRICS, Metric, RunGroup, TraceRun,
                                              check_metric_names, latency_s, pooled_aggregates,
                                              pooled_steps, slope_per_minute, truth_at)
from armtrak_bench.evaluation.runner import Cell, compute_cell, run_trace
from armtrak_bench.orientation.sources import OracleOrientation
from armtrak_bench.types import Estimates, Posterior

from runner_fakes import FakeDataset, Jittery, make_trace


def old_pooled_aggregates(runs: list[TraceRun]) -> dict[str, float]:
    """The hand-written pooling of metrics.py before issue 16 (verbatim): the oracle."""
    if not runs:
        return {}
    out: dict[str, float] = {}
    t_all = []
    for joint in ("elbow", "wrist"):
        err = np.concatenate([getattr(r.errors, f"{joint}_cm") for r in runs])
        out[f"{joint}_median_cm"] = float(np.median(err))
        out[f"{joint}_mean_cm"] = float(np.mean(err))
        out[f"{joint}_p90_cm"] = float(np.quantile(err, 0.9))
        # Slope of the pooled errors against time since each trace's start.
        t_all = np.concatenate([r.errors.t - r.trace.t0 for r in runs])
        out[f"{joint}_slope_cm_per_min"] = slope_per_minute(t_all, err)
    runtime = float(sum(r.runtime_s for r in runs))
    duration = float(sum(r.trace.duration for r in runs))
    out["runtime_s"] = runtime
    out["rtf"] = runtime / duration if duration > 0 else float("nan")
    out["latency_s"] = float(np.median([latency_s(r.estimates) for r in runs]))
    out["peak_mem_mb"] = float(np.max([r.peak_mem_mb for r in runs]))
    out["rss_delta_mb"] = float(np.max([r.rss_delta_mb for r in runs]))
    out["duration_s"] = duration
    out["n_steps"] = float(len(t_all))
    from armtrak_bench.evaluation.scoring import COVERAGE_LEVELS, concat, summarise

    scored = [r for r in runs if r.estimates.posterior is not None]
    if scored:
        out.update(summarise(concat([r.scores for r in scored]), COVERAGE_LEVELS))
    return out


OLD_SUMMARY_COLUMNS = [
    "estimator", "dataset", "session", "n_traces", "elbow_median_cm", "wrist_median_cm",
    "elbow_p90_cm", "wrist_p90_cm", "runtime_s", "rtf", "latency_s", "peak_mem_mb",
    "elbow_mean_cm", "wrist_mean_cm", "elbow_slope_cm_per_min", "wrist_slope_cm_per_min",
    "elbow_energy_cm", "wrist_energy_cm", "elbow_logscore", "wrist_logscore", "elbow_cov50", "elbow_cov90",
    "wrist_cov50", "wrist_cov90", "elbow_radius90_cm", "wrist_radius90_cm", "elbow_calib_ratio",
    "wrist_calib_ratio", "orientation", "seed", "prior", "knob_hash", "dataset_version", "cell_id", "status"]
OLD_TABLE_COLUMNS = ["estimator", "dataset", "session", "n_traces", "elbow_median_cm", "wrist_median_cm",
                     "elbow_p90_cm", "wrist_p90_cm", "runtime_s", "rtf", "latency_s", "peak_mem_mb", "status"]


def _run(trace_id: str, seed: int, n_steps: int, posterior: bool, lag_s: float = 0.0) -> TraceRun:
    """A run with random errors (and, if asked, a random weighted support around the estimate)
    on a fake trace; times are irregular so that the pooled slope has something to fit."""
    rng = np.random.default_rng(seed)
    trace = make_trace(trace_id, seed % 3, "free_form", duration_s=4.0 + seed, phase=0.1 * seed)
    t = np.sort(rng.uniform(trace.truth.t[0], trace.truth.t[-1], n_steps))
    elbow, wrist = truth_at(trace.truth, t)
    elbow = elbow + rng.normal(0, 0.05, elbow.shape) * (1 + t[:, None] / 4)
    wrist = wrist + rng.normal(0, 0.08, wrist.shape)
    post = None
    if posterior:
        s = 7
        pts = elbow[:, None, :] + rng.normal(0, 0.06, (n_steps, s, 3))
        w = rng.uniform(0, 1, (n_steps, s))
        w[:, -1] = 0.0  # a padding column
        w /= w.sum(axis=1, keepdims=True)
        post = Posterior(elbow=pts, weight=w, kind="cloud", bandwidth_m=0.04, forearm=wrist - elbow)
    est = Estimates(t=t, elbow=elbow, wrist=wrist, emitted_at=t + lag_s * rng.uniform(0.5, 1.5),
                    posterior=post)
    return TraceRun(trace=trace, estimates=est, runtime_s=float(rng.uniform(0.1, 2.0)),
                    peak_mem_mb=float(rng.uniform(1, 50)), rss_delta_mb=float(rng.uniform(0, 5)))


def _same(a: dict, b: dict) -> None:
    assert set(a) == set(b), sorted(set(a) ^ set(b))
    for k in a:  # identical, not close: stored aggregates must not move
        assert a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])), (k, a[k], b[k])


@pytest.mark.parametrize("posteriors", [(False,), (False, False, False), (True,), (True, True),
                                        (True, False, True), (False, True)])
def test_derived_pooling_equals_the_hand_written_one(posteriors):
    runs = [_run(f"u{i}_free_form", 11 * i + 3, 20 + 13 * i, p, lag_s=0.2 * i)
            for i, p in enumerate(posteriors)]
    new, old = pooled_aggregates(runs), old_pooled_aggregates(runs)
    _same(new, old)
    if any(posteriors):
        assert "elbow_cov10" in new and "wrist_energy_cm" in new
    else:
        assert not any(m.name in new for m in METRICS if m.needs_posterior)


def test_derived_pooling_equals_the_hand_written_one_on_a_runner_cell():
    """On the runs of a real cell (the runner's own TraceRuns), session by session."""
    cell = Cell(estimator_name="jittery", estimator=Jittery(), dataset_name="fake",
                dataset=FakeDataset(n_users=3), orientation=OracleOrientation(), seed=4)
    runs = [run_trace(cell.estimator, cell.dataset.load(i), cell.orientation, cell.seed)
            for i in cell.dataset.trace_ids()]
    doc = compute_cell(cell, progress=False, memory="none", warmup=False)
    sessions = list(dict.fromkeys(r.trace.meta["session"] for r in runs))
    for agg in doc["aggregates"]:
        # In the runner's order: 'all' is the sessions one after the other, in order of appearance.
        group = [r for s in sessions for r in runs
                 if r.trace.meta["session"] == s and agg["session"] in ("all", s)]
        expected = old_pooled_aggregates(group)
        # runtime and memory are measured anew on every call: compare them by presence only.
        for k in ("runtime_s", "rtf", "peak_mem_mb", "rss_delta_mb"):
            assert k in agg["metrics"]
            expected.pop(k)
            agg["metrics"].pop(k)
        _same(agg["metrics"], expected)


def test_the_summary_and_table_columns_are_the_hand_lists_they_replace():
    assert SUMMARY_COLUMNS == OLD_SUMMARY_COLUMNS
    assert TABLE_COLUMNS == OLD_TABLE_COLUMNS


def test_every_metric_has_a_pooling_rule_and_every_table_column_is_a_summary_column():
    names = [m.name for m in METRICS]
    assert len(set(names)) == len(names)
    for m in METRICS:
        assert callable(m.pool) and callable(m.compute)
        assert m.summary or not m.in_table


P95 = Metric("wrist_p95_cm", "cm", False, lambda run: float(np.quantile(run.errors.wrist_cm, 0.95)),
             pooled_steps(lambda e: np.quantile(e.wrist_cm, 0.95)), "95th percentile of the wrist error",
             in_table=True)


def test_a_metric_added_to_a_copy_of_metrics_reaches_records_aggregates_and_both_tables():
    """One edit: the new Metric in the tuple. Nothing in the runner, the aggregates or the CLI."""
    extended = METRICS + (P95,)
    assert "wrist_p95_cm" not in SUMMARY_COLUMNS
    cols = summary_columns(extended)
    assert cols[:-7][-1] == "wrist_p95_cm" and cols[-7:] == SUMMARY_COLUMNS[-7:]
    cell = Cell(estimator_name="jittery", estimator=Jittery(), dataset_name="fake", dataset=FakeDataset(),
                orientation=OracleOrientation(), seed=1)
    doc = compute_cell(cell, progress=False, memory="none", warmup=False, metrics=extended)
    runs = {i: run_trace(cell.estimator, cell.dataset.load(i), cell.orientation, 1) for i in cell.dataset.trace_ids()}
    for tr in doc["traces"]:  # per trace: the 95th percentile of that trace's wrist errors
        assert tr["metrics"]["wrist_p95_cm"] == np.quantile(runs[tr["trace_id"]].errors.wrist_cm, 0.95)
    pooled = np.concatenate([r.errors.wrist_cm for r in runs.values()])
    agg = next(a for a in doc["aggregates"] if a["session"] == "all")
    assert agg["metrics"]["wrist_p95_cm"] == np.quantile(pooled, 0.95)  # over every step
    df = summary_frame([(doc, True)], extended)
    assert list(df.columns) == cols
    assert df.loc[df["session"] == "all", "wrist_p95_cm"].iloc[0] == np.quantile(pooled, 0.95)
    assert "wrist_p95_cm" in format_table(df, extended).splitlines()[0]
    # ... and the default set is untouched.
    assert "wrist_p95_cm" not in summary_frame([(doc, True)]).columns


def test_a_metric_without_a_pooling_rule_is_refused():
    with pytest.raises(ConfigError, match="pool"):
        Metric("x_cm", "cm", False, lambda run: 0.0, None)
    with pytest.raises(ConfigError, match="summary"):
        Metric("x_cm", "cm", False, lambda run: 0.0, pooled_steps(np.median), summary=False, in_table=True)
    with pytest.raises(ConfigError, match="identifier"):
        Metric("x cm", "cm", False, lambda run: 0.0, pooled_steps(np.median))


def test_the_explicit_selections_of_metrics_name_metrics():
    from armtrak_bench.evaluation import leaderboard
    from armtrak_bench.reporting import ablation, paper, rank_correlation

    for where, names in (("leaderboard", leaderboard.METRICS), ("paper", paper.ERROR_METRICS),
                         ("rank_correlation", rank_correlation.METRICS), ("ablation", ablation.ARM_METRICS)):
        assert names and set(names) <= set(METRIC_BY_NAME), where
    # Their unit and direction are the metric's own (the leaderboard's csv columns).
    assert {n: METRIC_BY_NAME[n].unit for n in leaderboard.METRICS} == {
        "elbow_median_cm": "cm", "wrist_median_cm": "cm", "wrist_p90_cm": "cm", "elbow_energy_cm": "cm",
        "elbow_logscore": "nats", "elbow_cov90": "1"}


def test_a_renamed_metric_fails_loudly():
    assert check_metric_names(("wrist_median_cm",), "here") == ("wrist_median_cm",)
    with pytest.raises(ConfigError, match="'wrist_median'.*not a metric"):
        check_metric_names(("elbow_median_cm", "wrist_median"), "leaderboard.METRICS")


def test_run_group_pools_steps_with_times_since_each_trace_start():
    a, b = _run("a", 1, 5, False), _run("b", 2, 8, False)
    g = RunGroup([a, b])
    np.testing.assert_array_equal(g.errors.t, np.concatenate([a.errors.t - a.trace.t0, b.errors.t - b.trace.t0]))
    np.testing.assert_array_equal(g.errors.wrist_cm, np.concatenate([a.errors.wrist_cm, b.errors.wrist_cm]))
    assert g.runtime_s == a.runtime_s + b.runtime_s
    assert g.score_summary == {} and not g.has_posterior
    assert M.METRIC_BY_NAME["peak_mem_mb"].pool(g) == max(a.peak_mem_mb, b.peak_mem_mb)
    assert M.METRIC_BY_NAME["latency_s"].pool(g) == np.median([latency_s(a.estimates), latency_s(b.estimates)])
