"""The runner: truth never reaches an estimator, per-trace seeding, store skipping, priors."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from armtrak_bench.arm.model import ArmLengths, forward_kinematics
from armtrak_bench.errors import ConfigError
from armtrak_bench.orientation.sources import GyroOrientation, OracleOrientation
from armtrak_bench.evaluation.runner import Cell, compute_cell, run_cell, run_cells, trace_hash, trace_rngs

from runner_fakes import FakeDataset, Jittery, ShoulderDown, Spy, WithPrior


def _cell(est, seed=0, prior="none", dataset=None, orientation=None, name=None):
    return Cell(estimator_name=name or est.name, estimator=est, dataset_name="fake",
                dataset=dataset or FakeDataset(), orientation=orientation or OracleOrientation(),
                seed=seed, prior=prior)


def _per_trace(doc, metric):
    return {tr["trace_id"]: tr["metrics"][metric] for tr in doc["traces"]}


def test_estimator_never_sees_truth_and_gets_a_torso_view():
    doc = compute_cell(_cell(Spy()), progress=False)
    assert len(doc["traces"]) == 4


def test_shoulder_down_errors_match_forward_kinematics_directly():
    """The fake trace is theta1 = 40 + 40 sin(pi t + phase): recompute the error independently."""
    doc = compute_cell(_cell(ShoulderDown(dt=0.25)), progress=False)
    for tr in doc["traces"]:
        u = int(tr["trace_id"][1])
        arm = ArmLengths(0.28 + 0.01 * u, 0.25)
        t = np.arange(0.0, 4.0 - 0.02 + 1e-9, 0.25)
        theta = np.zeros((len(t), 5))
        theta[:, 0] = 40 + 40 * np.sin(np.pi * t + 0.3 * u)
        theta[:, 3], theta[:, 4] = 30.0, 90.0
        pose = forward_kinematics(theta, arm)
        elbow_err = 100 * np.linalg.norm(pose.elbow - [0, 0, -arm.upper_arm], axis=1)
        wrist_err = 100 * np.linalg.norm(pose.wrist - [0, 0, -arm.total], axis=1)
        # Truth is sampled at 50 Hz and linearly interpolated: sub-millimetre differences.
        assert tr["metrics"]["elbow_median_cm"] == pytest.approx(np.median(elbow_err), abs=0.05)
        assert tr["metrics"]["wrist_p90_cm"] == pytest.approx(np.quantile(wrist_err, 0.9), abs=0.05)
        assert tr["n_steps"] == len(t)


def test_aggregates_per_session_and_all():
    doc = compute_cell(_cell(ShoulderDown()), progress=False)
    aggs = {a["session"]: a for a in doc["aggregates"]}
    assert set(aggs) == {"free_form", "gestures", "all"}
    assert aggs["free_form"]["n_traces"] == 2 and aggs["all"]["n_traces"] == 4
    total = sum(tr["metrics"]["runtime_s"] for tr in doc["traces"])
    assert aggs["all"]["metrics"]["runtime_s"] == pytest.approx(total)


def test_trace_rng_is_default_rng_of_seed_and_trace_hash():
    rng, orient = trace_rngs(7, "u0_free_form")
    h = trace_hash("u0_free_form")
    assert rng.random() == np.random.default_rng([7, h]).random()
    assert orient.random() == np.random.default_rng([7, h, 1]).random()
    # Stable across processes: a fixed value of sha256, not Python's salted hash().
    assert trace_hash("abc") == int.from_bytes(bytes.fromhex("ba7816bf8f01cfea"), "little")


def test_same_seed_same_result_other_seed_differs_and_order_does_not_matter():
    a = _per_trace(compute_cell(_cell(Jittery()), progress=False), "wrist_mean_cm")
    b = _per_trace(compute_cell(_cell(Jittery()), progress=False), "wrist_mean_cm")
    c = _per_trace(compute_cell(_cell(Jittery(), seed=1), progress=False), "wrist_mean_cm")
    assert a == b
    assert all(a[k] != c[k] for k in a)

    class Reversed(FakeDataset):
        def trace_ids(self):
            return super().trace_ids()[::-1]

    d = _per_trace(compute_cell(_cell(Jittery(), dataset=Reversed()), progress=False), "wrist_mean_cm")
    assert d == a


def test_orientation_noise_uses_its_own_stream():
    """Adding orientation noise must not change the estimator's random draws."""
    quiet = compute_cell(_cell(Jittery()), progress=False)
    noisy = compute_cell(_cell(Jittery(), orientation=OracleOrientation(noise_deg=5.0)), progress=False)
    # Jittery ignores the torso view, so its output (hence its errors) must be identical.
    assert _per_trace(quiet, "wrist_mean_cm") == _per_trace(noisy, "wrist_mean_cm")
    assert quiet["cell_id"] != noisy["cell_id"]


def test_store_skips_finished_cells(tmp_path):
    cell = _cell(Jittery())
    doc1, ran1 = run_cell(cell, tmp_path, progress=False)
    doc2, ran2 = run_cell(cell, tmp_path, progress=False)
    assert ran1 and not ran2
    assert doc2["traces"] == doc1["traces"]
    _, ran3 = run_cell(cell, tmp_path, rerun=True, progress=False)
    assert ran3
    assert len(list(tmp_path.glob("*.json"))) == 1
    # A changed knob is a different cell.
    _, ran4 = run_cell(_cell(Jittery(noise_m=0.06)), tmp_path, progress=False)
    assert ran4 and len(list(tmp_path.glob("*.json"))) == 2


def test_duplicate_cells_in_a_suite_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="same cell twice"):
        run_cells([_cell(Jittery()), _cell(Jittery())], tmp_path, progress=False)


def test_leave_one_user_out_prior(monkeypatch):
    seen = []

    def fit_prior(train):
        users = sorted({t.meta["user"] for t in train})
        assert all(t.truth is not None for t in train)  # priors are fitted on truth of OTHER users
        seen.append(users)
        return f"prior-from-{users}"

    monkeypatch.setitem(sys.modules, "armtrak_bench.arm.priors", types.SimpleNamespace(fit_prior=fit_prior))
    doc = compute_cell(_cell(WithPrior(), prior="leave_one_user_out", dataset=FakeDataset(n_users=3)),
                       progress=False)
    assert sorted(seen) == [[0, 1], [0, 2], [1, 2]]  # fitted once per held-out user
    for tr in doc["traces"]:
        others = [u for u in range(3) if u != tr["user"]]
        assert tr["info"]["prior"] == repr(f"prior-from-{others}")
    assert doc["key"]["prior"] == "leave_one_user_out"


def test_prior_on_an_estimator_without_a_prior_knob_is_a_config_error():
    with pytest.raises(ConfigError, match="no 'prior' knob"):
        _cell(ShoulderDown(), prior="leave_one_user_out")
    with pytest.raises(ConfigError, match="prior mode"):
        _cell(WithPrior(), prior="sometimes")


def test_suite_estimators_share_orientation_views_with_identical_results(tmp_path):
    from dataclasses import dataclass

    calls = []

    @dataclass(frozen=True)
    class Counting(OracleOrientation):
        noise_deg: float = 3.0  # a random view: sharing must reuse the very same draws

        def torso_view(self, trace, rng):
            calls.append(trace.trace_id)
            return super().torso_view(trace, rng)

    from runner_fakes import ViewEcho

    cells = [_cell(Spy(), orientation=Counting()), _cell(ViewEcho(dt=0.25), orientation=Counting())]
    from armtrak_bench.evaluation.runner import ViewCache

    shared = [doc for doc, _ in run_cells(cells, progress=False, views=ViewCache())]
    assert len(calls) == 4  # one view per trace, not per (estimator, trace)
    alone = compute_cell(cells[1], progress=False)  # no cache
    assert _per_trace(alone, "wrist_mean_cm") == _per_trace(shared[1], "wrist_mean_cm")
    assert len(calls) == 8
    # And the view really matters to ViewEcho: another orientation noise changes its errors.
    other = compute_cell(_cell(ViewEcho(dt=0.25), orientation=Counting(noise_deg=6.0)), progress=False)
    assert _per_trace(other, "wrist_mean_cm") != _per_trace(alone, "wrist_mean_cm")


def test_a_configured_prior_object_enters_the_key_a_fitted_one_does_not():
    plain = _cell(WithPrior()).key()
    assert _cell(WithPrior(prior="hand-made")).key() != plain
    fitted = _cell(WithPrior(), prior="leave_one_user_out").key()
    assert fitted.knob_hash == _cell(WithPrior(prior="other"), prior="leave_one_user_out").key().knob_hash
    assert fitted.cell_id != plain.cell_id


def _compiled_kernel():
    """A real numba kernel made fresh per call, so that its first call compiles (tens to hundreds
    of ms) and later calls of the same object do not."""
    from numba import njit

    @njit
    def kernel(x):
        acc = 0.0
        for i in range(x.shape[0]):
            acc += np.sin(x[i]) * np.cos(x[i])
        return acc

    return kernel


def test_stored_runtime_excludes_compilation():
    """The first call of a compiled estimator pays numba's compile time; the runner's untimed
    warm-up takes it, so no trace's runtime (nor the cell's) includes it."""
    from runner_fakes import Compiling

    est = Compiling(kernel=_compiled_kernel())
    doc = compute_cell(_cell(est, name="compiling"), progress=False)
    warm = doc["measurement"]["warmup_s"]
    runtimes = [tr["metrics"]["runtime_s"] for tr in doc["traces"]]
    # The warm-up holds the compilation: it costs far more than any timed call.
    assert warm > 0.05
    assert max(runtimes) < warm / 5, (warm, runtimes)
    # Without the warm-up the first timed trace pays the compilation instead: the test can fail.
    cold = compute_cell(_cell(Compiling(kernel=_compiled_kernel()), name="compiling"), progress=False,
                        warmup=False)
    first = cold["traces"][0]["metrics"]["runtime_s"]
    assert cold["measurement"]["warmup_s"] is None
    assert first > 5 * max(tr["metrics"]["runtime_s"] for tr in cold["traces"][1:])


def test_warm_up_changes_no_result():
    """The warm-up draws from a generator of its own: a stochastic estimator's scores are the same
    with and without it."""
    a = compute_cell(_cell(Jittery()), progress=False)
    b = compute_cell(_cell(Jittery()), progress=False, warmup=False)
    assert _per_trace(a, "wrist_mean_cm") == _per_trace(b, "wrist_mean_cm")


def test_run_trace_is_the_cells_own_path():
    """runner.run_trace(estimator, trace, source, seed) gives exactly the records of a cell: the
    one implementation the reports (fault table, paper, scoring, soft clouds, sync) rerun."""
    from armtrak_bench.evaluation.runner import run_trace, trace_record

    est, ds = Jittery(), FakeDataset()
    doc = compute_cell(_cell(est, seed=3), progress=False, memory="none", warmup=False)
    for stored in doc["traces"]:
        run = run_trace(est, ds.load(stored["trace_id"]), OracleOrientation(), 3)
        record = trace_record(run, 3)
        for k in ("runtime_s", "rtf", "rss_delta_mb"):  # measured anew on every call
            record["metrics"].pop(k), stored["metrics"].pop(k)
        # memory='none': NaN, which never equals itself
        assert np.isnan(record["metrics"].pop("peak_mem_mb")) and np.isnan(stored["metrics"].pop("peak_mem_mb"))
        assert record == stored


def test_run_trace_refuses_what_is_not_estimates_and_traces_without_truth():
    from armtrak_bench.errors import DataError
    from armtrak_bench.evaluation.runner import run_trace

    class Bad(ShoulderDown):
        def estimate(self, trace, rng):
            return {"t": []}

    trace = FakeDataset().load("u0_free_form")
    with pytest.raises(DataError, match="returned dict, not Estimates"):
        run_trace(Bad(), trace, OracleOrientation())
    # (the gyro source reads no truth: only run_trace's own check can refuse here)
    with pytest.raises(DataError, match="truth"):
        run_trace(ShoulderDown(), trace.without_truth(), GyroOrientation())


def test_run_cells_shares_the_cores_among_the_launchers_workers_for_threads_zero(monkeypatch):
    # A decoder with threads=0 asks hmm.compiled.decode_threads(0) inside the run: the usable
    # cores divided by the workers the command passes; outside a run, every usable core.
    from armtrak_bench.evaluation import runner
    from armtrak_bench.hmm import compiled

    monkeypatch.setattr(compiled, "usable_cores", lambda: 4)
    monkeypatch.setattr(compiled.numba.config, "NUMBA_NUM_THREADS", 4)
    seen = []
    monkeypatch.setattr(runner, "run_cell", lambda *a, **k: seen.append(compiled.decode_threads(0)))
    cell = Cell("shoulder_down", ShoulderDown(), "fake", FakeDataset(n_users=1, duration_s=2.0),
                OracleOrientation())
    run_cells([cell], workers=2, prewarm=False)
    run_cells([cell], prewarm=False)
    assert seen == [2, 4] and compiled.decode_threads(0) == 4
