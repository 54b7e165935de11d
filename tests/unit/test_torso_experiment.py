"""The torso measurements' summary (armtrak_bench.reporting.torso_experiment.summarise): groups, users and
the traces shared by every variant."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from armtrak_bench.reporting.torso_experiment import VARIANTS, summarise


def _write(path, rows):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trace", "user", "moving", "variant", "elbow_median_cm", "wrist_median_cm",
                    "runtime_s", "iterations", "elbow_cm", "wrist_cm"])
        for trace, user, moving, variant, el, wr in rows:
            w.writerow([trace, user, moving, variant, np.median(el), np.median(wr), 1.0, "",
                        " ".join(map(str, el)), " ".join(map(str, wr))])


def test_summary_pools_steps_and_keeps_shared_traces(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _write(a, [("t1", "s1", 1, "viterbi", [1, 2, 3], [2, 2, 2]),
               ("t2", "s3", 0, "viterbi", [10, 20], [5, 5]),
               ("t3", "s3", 0, "viterbi", [7], [7])])
    _write(b, [("t1", "s1", 1, "smoother", [4, 5, 6], [1, 1, 1]),
               ("t2", "s3", 0, "smoother", [30, 40], [6, 6])])
    out = {r["variant"]: r for r in summarise([a, b])}
    assert out["viterbi"]["n"] == 2  # t3 has no smoother row: left out of both
    assert out["viterbi"]["elbow_median"] == pytest.approx(np.median([1, 2, 3, 10, 20]))
    assert out["viterbi"]["elbow_p90"] == pytest.approx(np.percentile([1, 2, 3, 10, 20], 90))
    assert out["viterbi"]["trace_median_elbow"] == pytest.approx(np.median([2, 15]))
    moving = {r["variant"]: r for r in summarise([a, b], group="moving")}
    assert moving["smoother"]["n"] == 1 and moving["smoother"]["wrist_median"] == 1.0
    users = {r["variant"]: r for r in summarise([a, b], users={"s3"}, variants=["viterbi"])}
    assert users["viterbi"]["n"] == 2 and users["viterbi"]["elbow_median"] == pytest.approx(10.0)


def test_variants_are_valid_estimator_knobs():
    from armtrak_bench.estimators.smoother import Smoother
    from armtrak_bench.estimators.viterbi import Viterbi

    for name, (kind, knobs) in VARIANTS.items():
        if kind == "viterbi":
            Viterbi(**knobs)
        elif kind == "smoother":
            Smoother(**knobs)
        else:
            assert kind == "student_t" and knobs["nu"] > 0, name


def test_truth_corrected_variants_are_refused_off_the_oracle_before_any_data(tmp_path):
    from armtrak_bench.errors import ConfigError
    from armtrak_bench.reporting.torso_experiment import run

    with pytest.raises(ConfigError, match="oracle"):
        run("mocap", "complementary", ["smoother", "smoother_rot_truth"], tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()


def test_the_variant_maps_name_their_corrections():
    from armtrak_bench.reporting.torso_experiment import CORIOLIS_VARIANTS, TRUTH_VARIANTS

    assert TRUTH_VARIANTS["viterbi_rot_truth"] == "rot_truth"
    assert TRUTH_VARIANTS["smoother_truth"] == "truth"
    assert TRUTH_VARIANTS["smoother_both_truth"] == "both_truth"
    assert "viterbi_rot1" not in TRUTH_VARIANTS and "viterbi_rot1" not in CORIOLIS_VARIANTS
    assert CORIOLIS_VARIANTS <= set(VARIANTS)
    assert VARIANTS["smoother_rot1"] == ("smoother", {"frame_rotation_passes": 1})


def test_ar2_truth_variants_fit_the_true_shoulder_at_the_hmm_rate(tmp_path):
    from types import SimpleNamespace

    from scipy.signal import lfilter

    from armtrak_bench.errors import ConfigError
    from armtrak_bench.hmm import torso_accel
    from armtrak_bench.hmm.observation import step_times, triangular_filter
    from armtrak_bench.reporting.torso_experiment import AR2_TRUTH_VARIANTS, ar2_truth_knobs, run

    assert "smoother_rot1_ar2truth_z" in AR2_TRUTH_VARIANTS and "smoother_rot1_ar2fit_z" not in AR2_TRUTH_VARIANTS
    kind, knobs = VARIANTS["smoother_tail_rot1_ar2truth_z"]
    t = np.arange(0.0, 60.0, 0.01)
    rng = np.random.default_rng(0)
    shoulder = np.zeros((len(t), 3))
    shoulder[:, 2] = lfilter([1.0], [1.0, 1.2, 0.6], rng.normal(size=len(t)))  # any process
    got = ar2_truth_knobs(knobs, SimpleNamespace(t=t), shoulder)
    want = torso_accel.fit_torso_prior(
        triangular_filter(t, shoulder, step_times(t[0], t[-1], 0.2), 0.2)[1:-1], (2,))
    assert got["torso_accel_sigma"] == pytest.approx(want.sigma, abs=1e-6)
    assert (got["torso_step_corr"], got["torso_step_corr2"]) == pytest.approx((want.phi, want.phi2), abs=1e-6)
    assert got["sigma_accel"] == 2.0 and "torso_prior_fit" not in got  # the variant's other knobs; a fixed prior
    assert ar2_truth_knobs(knobs, SimpleNamespace(t=t), None) is None  # no shoulder track: skipped
    with pytest.raises(ConfigError, match="oracle"):
        run("mocap", "complementary", ["smoother_rot1_ar2truth_z"], tmp_path / "y.csv")
