"""Every estimator through every fault (issue 7 item 2): finite estimates, and a return to the
no-fault error level within a stated time after the fault ends.

Small on purpose: three simulated users, one 15-s free-form trace each, a 12-cm grid; every fault
chain of conf/faults acts 4-7 s into the trace; the oracle orientation source, so that the
estimators' own recovery is measured (a filter's recovery, e.g. the complementary filter after
a magnetic disturbance, is in the fault table, docs/faults.md).

Recovery bounds, from each estimator's design (then measured; ``python -m
armtrak_bench.commands.fault_table`` prints the measured times):

- averaging (and any memoryless per-step estimator): the estimate of a step depends on that
  step's orientation only, so every estimate after the fault ends is exactly the clean one: 0 s.
- the HMM decoders (viterbi, beam_search, fixed_lag_viterbi, smoother): the fault enters only
  through the lattice. Observations are clean again one HMM step (the triangular kernel's
  half-width) after the window; a dead lattice restarts at the next step (hmm.py); the survivor
  paths then coalesce within a few steps, and the fixed-lag decoders emit a step ``lag`` steps
  (at most 2 s in the shipped configs) later. Measured: back to the no-fault level within 2.2 s
  on the 3 traces of this test (12-cm grid), within 1.8 s pooled over 6 traces with a 10-cm
  grid, up to 2.8 s on 3 traces with a 10-cm grid (a small set gives a noisy pooled median).
  Bound: 3 s. The criterion is the error LEVEL pooled over the traces
  (median over 3-s spans within 3 cm of the clean run's over the same spans): on one trace a
  perturbed decoder may settle on another near-optimal mode of the lattice (path scores within
  about 1 of each other) for several seconds, an ambiguity of the model, not a failure to
  recover.
- the particle filters: resampling on the cloud-membership (particle_filter) or orientation
  (particle_filter_joint) likelihood should pull the particles back within a few steps.
  Measured for particle_filter: 2.2 s (1.6 s on 6 traces); bound 3 s; two clean runs with
  different seeds agree within the criterion. particle_filter_joint fails the criterion after
  every fault, but its clean runs with seeds 0 and 2 fail it against each other too: its
  run-to-run spread exceeds the 3-cm tolerance on three traces, so its recovery is not resolved
  here (strict xfails, KNOWN_SLOW_RECOVERY; reported).
- double_integration: integrates once from rest, so an error is never forgotten (it is the
  paper's diverging baseline): finite estimates only, no recovery claimed.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from armtrak_bench.datasets import faults as F
from armtrak_bench import registry
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.datasets.transformed import from_config
from armtrak_bench.evaluation.runner import Cell, compute_cell, run_trace
from armtrak_bench.reporting.fault_table import (DEFAULT_SUITE, load_estimators, load_orientation, recovery_time,
                                                 run_one)
from armtrak_bench.orientation.sources import OracleOrientation

GRID_CM = 12.0
DURATION_S = 15.0
FAULT_END_S = 7.0  # every conf/faults chain ends by then (checked below)
AFTER_S = 3.0
TOL_CM = 3.0

# Faults that change what an estimator sees under the oracle source (the others act on the gyro
# and magnetometer, which the oracle does not read, or too little: 2 ms jitter).
RECOVERY_CHAINS = ("dropout", "cloud_miss", "empty_cloud", "all")
# Faults that only reach an estimator through a source that reads the gyro or the magnetometer:
# their finiteness is checked under the complementary filter (gyro + accelerometer + magnetometer).
ESTIMATED_SOURCE_CHAINS = ("saturation", "magnetic")
HMM_FAMILY = ("viterbi", "viterbi_reference", "beam_search", "beam_search_online", "fixed_lag_viterbi",
              "fixed_lag_viterbi_instant", "smoother", "smoother_fixed_lag")
RECOVERY_BOUND_S = {"averaging": 0.0, **{name: 3.0 for name in HMM_FAMILY},
                    "particle_filter": 3.0, "particle_filter_joint": 3.0}
"""Stated recovery time per estimator config, seconds (see the module docstring)."""
KNOWN_SLOW_RECOVERY = {
    ("particle_filter_joint", chain): "measured: its error level does not come back within the 5 s "
    "the traces allow; but two CLEAN runs with seeds 0 and 2 already differ by more than the 3-cm "
    "tolerance on this set, so the criterion cannot resolve its recovery (reported to its owner)"
    for chain in RECOVERY_CHAINS}
"""(estimator, chain) pairs measured to miss their bound: strict xfails, reported to the owner."""
NO_RECOVERY = {"double_integration": "integrates from rest once: a fault's error is never forgotten"}

ESTIMATORS = registry.suite_members(DEFAULT_SUITE)
TEST_OVERRIDES: dict = {}
"""Knobs changed for the tests besides the grid (none: the particle filters' recovery depends on
their particle count, measured 2.2 s with 1000 particles but never within 5 s with 300)."""
CHAINS = [c for c in F.chain_names() if c != "none"]


@pytest.fixture(scope="module")
def dataset():
    return SimulatedDataset(name="fault_recovery", n_users=3, sessions=("free_form",),
                            free_form_s=DURATION_S, seed=0)


@pytest.fixture(scope="module")
def estimators():
    return load_estimators(ESTIMATORS, GRID_CM, TEST_OVERRIDES)


@pytest.fixture(scope="module")
def runs(dataset, estimators):
    """Lazily computed runs, shared by the tests: (estimator, chain or 'none', trace id) -> Run.

    Keyed by the estimator's value, so configs that build the same estimator (viterbi and
    viterbi_reference) are run once.
    """
    faulty = {c: from_config(dataset, F.load_chain_config(c)) for c in CHAINS}
    cache = {}
    sources = {"oracle": OracleOrientation(), "complementary": load_orientation("complementary")}

    def get(name, chain, trace_id, source="oracle"):
        est = estimators[name]
        key = (type(est), repr(est), chain, trace_id, source)
        if key not in cache:
            ds = dataset if chain == "none" else faulty[chain]
            span = (4.0, FAULT_END_S if chain == "none"
                    else max(b for _, b in F.fault_windows(faulty[chain].load(trace_id))))
            cache[key] = run_one(est, ds.load(trace_id), sources[source], span=span)
        return cache[key]

    return get


def test_every_chain_ends_by_the_stated_time(dataset):
    tid = dataset.trace_ids()[0]
    for chain in CHAINS:
        windows = F.fault_windows(from_config(dataset, F.load_chain_config(chain)).load(tid))
        assert windows and max(b for _, b in windows) <= FAULT_END_S, chain
        assert min(a for a, _ in windows) >= 4.0, chain


@pytest.mark.parametrize("name", ESTIMATORS)
def test_estimates_stay_finite_through_every_fault(name, runs, dataset):
    """One trace, every chain; the gyro and magnetometer faults under the complementary filter."""
    tid = dataset.trace_ids()[0]
    for chain in CHAINS:
        source = "complementary" if chain in ESTIMATED_SOURCE_CHAINS else "oracle"
        clean = runs(name, "none", tid, source)
        assert clean.finite, f"{name} is not finite even without faults ({source})"
        run = runs(name, chain, tid, source)
        assert run.finite, f"{name} under {chain}: non-finite estimates"
        assert len(run.t) == len(clean.t) and np.all(np.isfinite(run.elbow_cm)), (name, chain)
        score = run.info.get("score")
        if score is not None:
            assert math.isfinite(score), f"{name} under {chain}: lattice score {score}"


def test_averaging_forgets_a_fault_at_once(dataset):
    """Memoryless: every estimate after the window is bit-identical to the clean run's."""
    est = load_estimators(["averaging"], GRID_CM)["averaging"]
    oracle = OracleOrientation()
    for tid in dataset.trace_ids()[:1]:
        clean = run_trace(est, dataset.load(tid), oracle).estimates
        for chain in CHAINS:
            tr = from_config(dataset, F.load_chain_config(chain)).load(tid)
            end = max(b for _, b in F.fault_windows(tr))
            got = run_trace(est, tr, oracle).estimates
            after = got.t > end
            assert after.sum() > 20
            np.testing.assert_array_equal(got.elbow[after], clean.elbow[after], err_msg=chain)
            np.testing.assert_array_equal(got.wrist[after], clean.wrist[after], err_msg=chain)
            # The step exactly at the window's end slerps from the last faulty sample (weight 0):
            # equal up to rounding.
            at_end = got.t == end
            np.testing.assert_allclose(got.wrist[at_end], clean.wrist[at_end], atol=1e-12)
            if chain in ("cloud_miss", "empty_cloud"):
                inside = (got.t >= 4.0) & (got.t < end)
                assert np.any(got.elbow[inside] != clean.elbow[inside]), "the fault did nothing"


def _recovery_cases():
    for name in ESTIMATORS:
        for chain in RECOVERY_CHAINS:
            marks = ()
            if (name, chain) in KNOWN_SLOW_RECOVERY:
                marks = pytest.mark.xfail(strict=True, reason=KNOWN_SLOW_RECOVERY[(name, chain)])
            yield pytest.param(name, chain, marks=marks, id=f"{name}-{chain}")


@pytest.mark.parametrize("name, chain", list(_recovery_cases()))
def test_error_returns_to_the_no_fault_level_within_the_stated_time(name, chain, runs, dataset):
    if name in NO_RECOVERY:
        pytest.skip(f"{name}: no recovery claimed ({NO_RECOVERY[name]})")
    if name not in RECOVERY_BOUND_S:
        pytest.skip(f"{name}: no recovery bound stated yet; measure it with "
                    "`python -m armtrak_bench.commands.fault_table` and add it to RECOVERY_BOUND_S")
    bound = RECOVERY_BOUND_S[name]
    ids = dataset.trace_ids()
    faulty = [runs(name, chain, t) for t in ids]
    clean = [replace(runs(name, "none", t), end=f.end) for t, f in zip(ids, faulty)]
    rec, tested = recovery_time(faulty, clean, AFTER_S, TOL_CM)
    assert tested >= bound + 1.0, "the traces are too short to test the bound"
    assert rec <= bound, f"{name} under {chain}: error level back only after {rec:.1f} s (bound {bound} s)"


@pytest.mark.parametrize("name", ["viterbi", "fixed_lag_viterbi", "beam_search", "smoother"])
def test_a_dead_lattice_restarts_and_recovers(name, dataset):
    """With v_max = 1 m/s (20 cm per step) the 120-degree heading jump of cloud_miss moves the
    cloud farther than any transition reaches: the lattice dies, a new segment starts, and the
    decoder goes on with finite estimates and recovers like any other fault."""
    est = replace(load_estimators([name], GRID_CM)[name], v_max=1.0)
    oracle = OracleOrientation()
    ds = from_config(dataset, F.load_chain_config("cloud_miss"))
    deaths, faulty_runs, clean_runs = 0, [], []
    for tid in dataset.trace_ids():
        faulty = run_one(est, ds.load(tid), oracle)
        clean = run_one(est, dataset.load(tid), oracle, span=(faulty.start, faulty.end))
        restarts = faulty.info.get("lattice_resets", faulty.info.get("segments", 1) - 1)
        clean_restarts = clean.info.get("lattice_resets", clean.info.get("segments", 1) - 1)
        deaths += restarts > clean_restarts
        assert faulty.finite
        if "score" in faulty.info:
            assert math.isfinite(faulty.info["score"])
        faulty_runs.append(faulty)
        clean_runs.append(clean)
    assert deaths >= 1, "no trace's lattice died: the test no longer exercises a restart"
    rec, _ = recovery_time(faulty_runs, clean_runs, AFTER_S, TOL_CM)
    assert rec <= RECOVERY_BOUND_S[name], rec


def test_the_runner_applies_the_torso_view_faults(dataset):
    """The benchmark's own path (a cell of the faulty dataset) sees the orientation faults, and
    the fault table scores exactly what the cell scores."""
    est = load_estimators(["averaging"], GRID_CM)["averaging"]
    faulty = from_config(dataset, F.load_chain_config("cloud_miss"))
    tid = dataset.trace_ids()[0]
    trace = faulty.load(tid)
    run = run_trace(est, trace, OracleOrientation())
    clean = run_trace(est, dataset.load(tid), OracleOrientation())
    start, end = F.fault_windows(trace)[0]
    inside = (run.estimates.t > start) & (run.estimates.t < end)
    assert np.abs(run.estimates.elbow[inside] - clean.estimates.elbow[inside]).max() > 0.05  # > 5 cm
    table = run_one(est, trace, OracleOrientation())
    np.testing.assert_array_equal(table.t, run.errors.t)
    np.testing.assert_array_equal(table.elbow_cm, run.errors.elbow_cm)
    cell = Cell(estimator_name="averaging", estimator=est, dataset_name="fault_recovery", dataset=faulty,
                orientation=OracleOrientation())
    doc = compute_cell(cell, progress=False, memory="none", warmup=False)
    record = next(r for r in doc["traces"] if r["trace_id"] == tid)
    assert record["metrics"]["elbow_median_cm"] == float(np.quantile(table.elbow_cm, 0.5))
    assert record["error_quantiles"]["elbow_cm"][-1] == float(table.elbow_cm.max())


@pytest.mark.parametrize("chain", ["magnetic", "saturation", "drift", "dropout"])
def test_sensor_faults_reach_a_causal_source_only_from_their_window(chain, dataset):
    """Through the complementary filter (causal; gyro + accelerometer + magnetometer): the view is
    bit-identical before the window, and differs inside it: the fault reaches the estimators."""
    from scipy.spatial.transform import Rotation

    from armtrak_bench.evaluation.runner import trace_rngs

    source = load_orientation("complementary")
    tid = dataset.trace_ids()[0]
    clean_tr = dataset.load(tid)
    tr = from_config(dataset, F.load_chain_config(chain)).load(tid)
    start = min(a for a, _ in F.fault_windows(tr))
    clean = F.apply_torso_faults(clean_tr, source.torso_view(clean_tr, trace_rngs(0, tid)[1]))
    view = F.apply_torso_faults(tr, source.torso_view(tr, trace_rngs(0, tid)[1]))
    before_c, before_f = clean.t < start, view.t < start
    np.testing.assert_array_equal(view.t[before_f], clean.t[before_c])
    # Identical up to rounding: numpy's vectorised loops may round differently for arrays of
    # different lengths (about 1e-16 here); a causality leak shows as about 1e-4.
    np.testing.assert_allclose(view.quat_watch[before_f], clean.quat_watch[before_c], rtol=0, atol=1e-12)
    # Inside the window (same timestamps only: dropout removes some), the orientation differs.
    common, ia, ib = np.intersect1d(view.t, clean.t, return_indices=True)
    win = (common >= start) & (common < FAULT_END_S)
    angle = np.degrees((Rotation.from_quat(view.quat_watch[ia[win]]).inv()
                        * Rotation.from_quat(clean.quat_watch[ib[win]])).magnitude())
    assert angle.max() > 0.5, f"{chain}: the fault did not reach the orientation source"
