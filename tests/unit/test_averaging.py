"""Averaging (eq. 22-23): the weighted centroid of each step's cloud, online, zero latency."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.point_cloud import exact_cloud
from armtrak_bench.arm.sphere_grid import make_elbow_grid
from armtrak_bench.estimators.averaging import Averaging, weighted_centroids
from test_observation import analytic_trace, with_oracle


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_weighted_centroids_match_a_plain_loop(seed):
    g = np.random.default_rng(seed)
    pts = g.normal(size=(12, 3))
    masks = g.random((5, 12)) < 0.4
    masks[0] = False
    w = g.random(12)
    got = weighted_centroids(pts, masks, w)
    assert np.isnan(got[0]).all()
    for k in range(1, 5):
        idx = np.flatnonzero(masks[k])
        if idx.size:
            expect = sum(w[i] * pts[i] for i in idx) / sum(w[i] for i in idx)
            np.testing.assert_allclose(got[k], expect, rtol=1e-12, atol=1e-12)


def test_estimate_is_the_centroid_of_the_exact_cloud_plus_the_forearm(rng):
    trace = analytic_trace(duration_s=3.0, seed=21)
    est = Averaging().estimate(with_oracle(trace), rng)
    k = np.searchsorted(trace.truth.t, est.t - 1e-9)
    grid = make_elbow_grid(spacing_cm=4.0, upper_arm_m=trace.arm.upper_arm)
    r_true = Rotation.from_quat(trace.truth.quat_watch[k]).as_matrix()
    masks = exact_cloud(grid, r_true)
    pts = grid.points(trace.arm.upper_arm)
    for j in range(len(k)):
        np.testing.assert_allclose(est.elbow[j], pts[masks[j]].mean(axis=0), atol=1e-12)
    forearm = trace.truth.wrist[k] - trace.truth.elbow[k]  # eq. (23): the static shift
    np.testing.assert_allclose(est.wrist - est.elbow, forearm, atol=1e-9)
    np.testing.assert_allclose(est.emitted_at, est.t)  # online, zero latency
    np.testing.assert_allclose(est.t, 0.2 * np.arange(16))


def test_projection_puts_the_elbow_on_the_upper_arm_sphere(rng):
    trace = with_oracle(analytic_trace(duration_s=2.0, seed=22))
    plain = Averaging().estimate(trace, rng)
    proj = Averaging(project_to_sphere=True).estimate(trace, rng)
    assert np.all(np.linalg.norm(plain.elbow, axis=1) < trace.arm.upper_arm - 1e-3)
    np.testing.assert_allclose(np.linalg.norm(proj.elbow, axis=1), trace.arm.upper_arm)
    cos = np.sum(plain.elbow * proj.elbow, axis=1) / np.linalg.norm(plain.elbow, axis=1) / 0.30
    np.testing.assert_allclose(cos, 1.0)  # same direction, only the length changes


class PointPrior:
    """A prior that puts (almost) all its mass on the grid point nearest a direction."""

    def __init__(self, direction):
        self.direction = np.asarray(direction, dtype=float)

    def log_prior(self, directions):
        d2 = np.sum((directions - self.direction) ** 2, axis=1)
        return np.where(d2 == d2.min(), 0.0, -200.0)


def test_a_prior_weights_the_mean(rng):
    trace = analytic_trace(duration_s=1.0, seed=23)
    view = with_oracle(trace)
    e_true = trace.truth.elbow[0] / trace.arm.upper_arm
    est = Averaging(prior=PointPrior(e_true)).estimate(view, rng)
    grid = make_elbow_grid(spacing_cm=4.0, upper_arm_m=trace.arm.upper_arm)
    n = grid.nearest(e_true)
    cloud0 = exact_cloud(grid, Rotation.from_quat(trace.truth.quat_watch[0]).as_matrix()[None])[0]
    assert cloud0[n]  # the true elbow's grid point is in its own cloud
    np.testing.assert_allclose(est.elbow[0], grid.points(trace.arm.upper_arm)[n], atol=1e-9)


def test_empty_clouds_repeat_the_previous_estimate(rng):
    trace = with_oracle(analytic_trace(duration_s=2.0, seed=24))
    grid = make_elbow_grid(spacing_cm=4.0, upper_arm_m=trace.arm.upper_arm)
    # An orientation no in-range posture produces: search a fixed random set for one.
    cand = Rotation.random(500, random_state=np.random.default_rng(5)).as_matrix()
    bad = cand[np.flatnonzero(~exact_cloud(grid, cand).any(axis=1))[0]]
    quat = np.array(trace.torso.quat_watch)
    t = trace.torso.t
    quat[(t > 0.9) & (t < 1.3)] = Rotation.from_matrix(bad).as_quat()  # steps 1.0 and 1.2
    broken = trace.with_torso(replace(trace.torso, quat_watch=quat))
    est = Averaging().estimate(broken, rng)
    assert est.info["empty_steps"] == 2
    np.testing.assert_allclose(est.elbow[5], est.elbow[4])
    np.testing.assert_allclose(est.elbow[6], est.elbow[4])


def test_estimates_are_causal(rng):
    # Changing the data after step k must not change the estimates up to k.
    trace = with_oracle(analytic_trace(duration_s=3.0, seed=25))
    est = Averaging().estimate(trace, rng)
    quat = np.array(trace.torso.quat_watch)
    cut = np.searchsorted(trace.torso.t, 1.6 + 1e-9)  # first sample after step 8
    quat[cut:] = Rotation.random(len(quat) - cut, random_state=np.random.default_rng(1)).as_quat()
    est2 = Averaging().estimate(trace.with_torso(replace(trace.torso, quat_watch=quat)), rng)
    np.testing.assert_array_equal(est2.elbow[:9], est.elbow[:9])
    assert not np.allclose(est2.elbow[9:], est.elbow[9:])


def test_lookup_variant_tracks_the_exact_one(rng):
    trace = analytic_trace(duration_s=4.0, seed=26, amp_scale=1.6)
    view = with_oracle(trace)
    exact = Averaging().estimate(view, rng)
    lookup = Averaging(cloud_method="lookup", lookup_angle_step_deg=15.0,
                       lookup_quant_deg=15.0).estimate(view, rng)
    k = np.searchsorted(trace.truth.t, exact.t - 1e-9)
    err_exact = np.median(np.linalg.norm(exact.elbow - trace.truth.elbow[k], axis=1))
    err_lookup = np.median(np.linalg.norm(lookup.elbow - trace.truth.elbow[k], axis=1))
    # Coarse quantisation blurs the cloud; it must still be the same kind of estimate.
    assert err_lookup < 1.5 * err_exact, (err_exact, err_lookup)
    assert np.median(np.linalg.norm(lookup.elbow - exact.elbow, axis=1)) < 0.08


@pytest.mark.parametrize("knob,value", [
    ("grid_spacing_cm", 0.0), ("grid_spacing_cm", -1.0), ("dt_s", 0.0), ("cloud_method", "magic"),
    ("cloud_tolerance_deg", -1.0), ("cloud_tolerance_deg", float("nan")),
    ("lookup_quant_deg", 0.0), ("lookup_quant_deg", 1.5), ("lookup_shoulder", "elbow"), ("project_to_sphere", "yes"), ("prior", object()),
])
def test_bad_knobs_are_refused(knob, value):
    with pytest.raises(ConfigError, match=knob):
        Averaging(**{knob: value})
