"""Metrics against closed forms and an independent library (scipy.stats.linregress)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.evaluation.metrics import (METRIC_BY_NAME, TraceRun, compute_metrics, error_over_time,
                                   latency_s, measure, pooled_aggregates, slope_per_minute,
                                   step_errors, truth_at)
from armtrak_bench.types import Estimates, GroundTruth

from runner_fakes import make_trace


def _linear_truth(t):
    """Truth moving on a straight line: linear interpolation is exact for it."""
    elbow = np.column_stack([0.1 * t, -0.2 * t, 0.05 * t - 0.3])
    wrist = elbow + np.array([0.0, 0.0, -0.25])
    return GroundTruth(t=t, elbow=elbow, wrist=wrist, quat_watch=np.tile([0, 0, 0, 1.0], (len(t), 1)),
                       yaw=0.0)


def test_truth_interpolation_is_exact_on_a_line():
    truth = _linear_truth(np.linspace(0, 10, 101))
    tq = np.array([0.0, 0.037, 3.3333, 9.99])
    elbow, wrist = truth_at(truth, tq)
    np.testing.assert_allclose(elbow[:, 0], 0.1 * tq, atol=1e-12)
    np.testing.assert_allclose(wrist[:, 2], 0.05 * tq - 0.55, atol=1e-12)


def test_estimates_outside_the_truth_span_are_refused():
    truth = _linear_truth(np.linspace(0, 10, 101))
    est = Estimates(t=[0.0, 11.0], elbow=np.zeros((2, 3)), wrist=np.zeros((2, 3)), emitted_at=0.0)
    with pytest.raises(DataError, match="outside the ground truth"):
        step_errors(est, truth)


def test_a_trace_longer_than_its_truth_is_scored_where_truth_exists():
    """crop_to_truth=false: the estimator runs on the whole recording (0-20 s), the truth covers
    5-15 s; the errors are those of the steps inside the truth, the others are left out."""
    truth = _linear_truth(np.linspace(5, 15, 101))
    trace_t = np.linspace(0, 20, 1001)
    t = np.arange(0.0, 20.0 + 1e-9, 0.5)
    elbow, _ = truth_at(truth, np.clip(t, 5, 15))
    offset = np.where((t >= 5) & (t <= 15), 0.02, 7.0)[:, None] * np.array([1.0, 0, 0])
    est = Estimates(t=t, elbow=elbow + offset, wrist=elbow + offset + [0, 0, -0.25], emitted_at=t)
    err = step_errors(est, truth, trace_t)
    assert err.t.min() == 5.0 and err.t.max() == 15.0 and len(err.t) == 21
    np.testing.assert_allclose(err.elbow_cm, 2.0, atol=1e-9)
    # Outside the trace itself is still refused, and so is an estimate with no step in the truth.
    late = Estimates(t=[1.0, 21.0], elbow=np.zeros((2, 3)), wrist=np.zeros((2, 3)), emitted_at=0.0)
    with pytest.raises(DataError, match="outside the trace"):
        step_errors(late, truth, trace_t)
    early = Estimates(t=[1.0, 2.0], elbow=np.zeros((2, 3)), wrist=np.zeros((2, 3)), emitted_at=0.0)
    with pytest.raises(DataError, match="none of the 2 output times"):
        step_errors(early, truth, trace_t)


def test_known_offsets_give_known_errors_and_aggregates():
    t = np.linspace(0, 10, 101)
    truth = _linear_truth(t)
    tq = np.linspace(0, 10, 11)
    elbow, wrist = truth_at(truth, tq)
    # Offsets of k cm along a fixed unit direction, k = 0..10, so that the median is 5 cm.
    direction = np.array([2.0, -1.0, 2.0]) / 3.0
    k = np.arange(11.0)
    est = Estimates(t=tq, elbow=elbow + 0.01 * k[:, None] * direction, wrist=wrist + 0.03 * direction,
                    emitted_at=tq + 0.5)
    err = step_errors(est, truth)
    np.testing.assert_allclose(err.elbow_cm, k, atol=1e-9)
    np.testing.assert_allclose(err.wrist_cm, 3.0, atol=1e-9)
    trace = make_trace("x", 0, "free_form", duration_s=10.0)
    # The errors were computed against the line truth above; hand them in precomputed.
    run = TraceRun(trace=trace, estimates=est, runtime_s=2.5, peak_mem_mb=1.0, rss_delta_mb=0.0,
                   _errors=[err])
    m = compute_metrics(run)
    assert m["elbow_median_cm"] == pytest.approx(5.0)
    assert m["elbow_mean_cm"] == pytest.approx(5.0)
    assert m["elbow_p90_cm"] == pytest.approx(9.0)  # numpy's linear quantile of 0..10 at 0.9
    assert m["wrist_median_cm"] == pytest.approx(3.0)
    # error = k = t (cm): 1 cm per second is 60 cm per minute.
    assert m["elbow_slope_cm_per_min"] == pytest.approx(60.0)
    assert m["wrist_slope_cm_per_min"] == pytest.approx(0.0, abs=1e-9)
    assert m["latency_s"] == pytest.approx(0.5)
    assert m["runtime_s"] == 2.5
    assert m["rtf"] == pytest.approx(2.5 / trace.duration)


@settings(max_examples=50, deadline=None)
@given(st.integers(3, 60), st.integers(0, 2**31 - 1))
def test_slope_matches_scipy_linregress(n, seed):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 300, n))
    if np.ptp(t) < 1e-6:
        return
    y = rng.normal(size=n) * 10 + 0.02 * t
    assert slope_per_minute(t, y) == pytest.approx(stats.linregress(t / 60.0, y).slope, rel=1e-9, abs=1e-9)


def test_slope_of_too_few_steps_is_nan():
    assert np.isnan(slope_per_minute([1.0], [2.0]))
    assert np.isnan(slope_per_minute([1.0, 1.0], [2.0, 3.0]))


def test_latency_is_the_median_of_emission_delays():
    t = np.arange(5.0)
    est = Estimates(t=t, elbow=np.zeros((5, 3)), wrist=np.zeros((5, 3)),
                    emitted_at=t + np.array([0.0, 1.0, 2.0, 10.0, 10.0]))
    assert latency_s(est) == 2.0


def test_measure_sees_a_known_allocation():
    import time

    n_bytes = 40_000_000
    calls = []

    def work():
        a = np.ones(n_bytes // 8)
        time.sleep(0.05)
        calls.append(1)
        return float(a.sum())

    value, elapsed, peak_mb, _ = measure(work, memory="tracemalloc")
    assert value == n_bytes // 8 and len(calls) == 2  # timed call, then the traced call
    assert elapsed >= 0.05
    assert 40.0 <= peak_mb < 41.0
    # The RSS check allocates a fresh anonymous mapping: the 40 MB numpy block of work() can be
    # served from heap pages that are still resident from earlier tests (the allocator keeps
    # them), and then RSS does not rise at all: a full suite read 0.004 MB twice. A new mapping's
    # pages become resident exactly when they are written.
    import mmap

    def touch_fresh_pages():
        block = mmap.mmap(-1, n_bytes)
        np.frombuffer(block, dtype=np.uint8)[::mmap.PAGESIZE] = 1  # one write per page
        time.sleep(0.2)  # hold it while the 5 ms sampler thread looks
        block.close()
        return n_bytes

    _, _, rss_mb, _ = measure(touch_fresh_pages, memory="rss")
    assert 36.0 <= rss_mb < 60.0
    _, _, none_mb, _ = measure(work, memory="none")
    assert np.isnan(none_mb)
    with pytest.raises(ConfigError, match="memory mode"):
        measure(work, memory="psutil")


def test_pooled_median_is_over_all_steps_not_a_median_of_medians():
    trace = make_trace("x", 0, "free_form", duration_s=4.0)

    def run_with_offset(offsets_cm):
        n = len(offsets_cm)
        tq = np.linspace(0, 3.9, n)
        elbow, wrist = truth_at(trace.truth, tq)
        shift = np.array(offsets_cm)[:, None] * np.array([[0.01, 0, 0]])
        est = Estimates(t=tq, elbow=elbow + shift, wrist=wrist + shift, emitted_at=tq)
        return TraceRun(trace=trace, estimates=est, runtime_s=1.0, peak_mem_mb=2.0, rss_delta_mb=0.0)

    a = run_with_offset([1.0, 2.0, 3.0])            # median 2
    b = run_with_offset([10.0, 10.0, 10.0, 10.0, 10.0, 10.0])  # median 10
    agg = pooled_aggregates([a, b])
    assert agg["elbow_median_cm"] == pytest.approx(10.0)  # median of the 9 pooled steps
    assert agg["elbow_mean_cm"] == pytest.approx(66.0 / 9)
    assert agg["runtime_s"] == 2.0
    assert agg["rtf"] == pytest.approx(2.0 / (2 * trace.duration))
    assert agg["peak_mem_mb"] == 2.0
    assert agg["n_steps"] == 9


def test_error_over_time_bins():
    trace = make_trace("x", 0, "free_form", duration_s=4.0)
    tq = np.array([0.0, 0.5, 1.0, 2.5, 3.0])
    elbow, wrist = truth_at(trace.truth, tq)
    est = Estimates(t=tq, elbow=elbow + [[0.01, 0, 0]], wrist=wrist + np.array([[0.01], [0.03], [0.0], [0.02], [0.04]]) * [1, 0, 0],
                    emitted_at=tq)
    run = TraceRun(trace=trace, estimates=est, runtime_s=1.0)
    bins = error_over_time(run, bin_s=2.0)
    assert bins["t_s"] == [1.0, 3.0]
    assert bins["wrist_cm"] == pytest.approx([4.0 / 3, 3.0])


def test_every_metric_declares_unit_and_direction():
    for m in METRIC_BY_NAME.values():
        assert m.unit and isinstance(m.higher_is_better, bool) and m.doc


def test_the_benchmark_error_columns_score_as_the_runner_does():
    """reporting/bench.py scores against the truth interpolated at the steps (metrics.step_errors),
    not against the next truth sample: exact on a truth that moves on a line, with steps between
    its samples (the next sample is up to 10 cm away at this speed)."""
    from types import SimpleNamespace

    from armtrak_bench.reporting.bench import wrist_error_cm

    truth = _linear_truth(np.linspace(0, 10, 11))  # 1 Hz truth, moving 22 cm/s
    t = np.arange(0.25, 9.9, 0.5)
    elbow, _ = truth_at(truth, t)
    obs = SimpleNamespace(t=t, forearm=np.tile([0.0, 0.03, -0.25], (len(t), 1)))
    trace = SimpleNamespace(truth=truth, accel=SimpleNamespace(t=truth.t))
    e, w = wrist_error_cm(trace, obs, elbow + [0.02, 0.0, 0.0])
    assert e == pytest.approx(2.0, abs=1e-9)
    assert w == pytest.approx(np.hypot(2.0, 3.0), abs=1e-9)
