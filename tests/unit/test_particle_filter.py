"""Particle filters: resampling equals filterpy's given the same draws, randomness only from the
rng, causality, and basic sanity of both filters on a small constructed trace."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.monte_carlo import (multinomial_resample, residual_resample, stratified_resample,
                                  systematic_resample)
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import ArmLengths, forward_kinematics
from armtrak_bench.errors import ConfigError
from armtrak_bench.types import SensorStream, TorsoView, Trace
from armtrak_bench.estimators.particle_filter import (ParticleFilter, direction_raster, effective_sample_size,
                                        propagate_weigh_numba, propagate_weigh_numpy, raster_lookup,
                                        resample, resample_indices, resampling_draws)
from armtrak_bench.arm.sphere_grid import make_elbow_grid
from armtrak_bench.estimators.particle_filter_joint import JointParticleFilter, reflect_into_range

FILTERPY = {"systematic": systematic_resample, "stratified": stratified_resample,
            "residual": residual_resample, "multinomial": multinomial_resample}
ARM = ArmLengths(0.29, 0.26)


@pytest.mark.parametrize("scheme", sorted(FILTERPY))
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 300), concentration=st.floats(0.05, 5.0))
@settings(max_examples=40, deadline=None)
def test_resampling_equals_filterpy_given_the_same_draws(scheme, seed, n, concentration):
    weights = np.random.default_rng(seed).dirichlet(np.full(n, concentration))
    saved = np.random.get_state()
    try:
        np.random.seed(seed % 2**32)
        expected = FILTERPY[scheme](weights)
        np.random.seed(seed % 2**32)
        # Draw exactly what filterpy drew from the global state, in the same shapes.
        if scheme == "systematic":
            draws = np.array([np.random.random()])
        elif scheme == "residual":
            draws = np.random.random(n - int(np.floor(n * weights).astype(int).sum()))
        else:
            draws = np.random.random(n)
    finally:
        np.random.set_state(saved)
    got = resample_indices(scheme, weights, draws)
    # filterpy's loop can run past the end when round-off leaves cumsum[-1] < position; we clip.
    if not (scheme in ("systematic", "stratified") and np.cumsum(weights)[-1] < 1.0 - 1e-12):
        assert np.array_equal(got, expected)
    assert len(got) == n and got.min() >= 0 and got.max() < n


def test_resampling_uses_only_the_rng():
    w = np.random.default_rng(0).dirichlet(np.ones(50))
    state = np.random.get_state()[1].copy()
    a = [resample(s, w, np.random.default_rng(7)) for s in FILTERPY]
    b = [resample(s, w, np.random.default_rng(7)) for s in FILTERPY]
    assert np.array_equal(np.random.get_state()[1], state)  # the global state was not touched
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert len(resampling_draws("residual", 50, w, np.random.default_rng(0))) == 50 - int(
        np.floor(50 * w).sum())


def test_systematic_resampling_keeps_counts_within_one_of_n_w():
    w = np.random.default_rng(3).dirichlet(np.ones(200) * 0.3)
    idx = resample("systematic", w, np.random.default_rng(1))
    counts = np.bincount(idx, minlength=200)
    assert np.all(np.abs(counts - 200 * w) < 1.0 + 1e-9)
    assert np.isclose(effective_sample_size(np.full(10, 0.1)), 10.0)


def arm_trace(seconds: float = 6.0, fs: float = 100.0) -> tuple[Trace, np.ndarray]:
    """A smooth arm motion with its exact torso view (truth-free trace) and the true elbows."""
    t = np.arange(int(seconds * fs)) / fs
    base = np.array([40.0, 20.0, 20.0, 60.0, 90.0])
    amp = np.array([25.0, 10.0, 10.0, 25.0, 20.0])
    theta = base + amp * np.sin(2 * np.pi * np.outer(t, [0.3, 0.5, 0.2, 0.4, 0.35]))
    post = forward_kinematics(theta, ARM)
    acc = np.gradient(np.gradient(post.wrist, t, axis=0), t, axis=0)
    view = TorsoView(t=t, quat_watch=Rotation.from_matrix(post.r_watch).as_quat(), accel=acc,
                     source="test")
    zeros = SensorStream("accel", t, np.zeros((len(t), 3)), "m/s^2")
    trace = Trace(trace_id="arm", arm=ARM, accel=zeros,
                  gyro=SensorStream("gyro", t, np.zeros((len(t), 3)), "rad/s"), torso=view)
    return trace, post.elbow


def elbow_error_cm(trace_elbow, t_full, est):
    idx = np.searchsorted(t_full, est.t - 1e-9)
    return 100 * np.linalg.norm(est.elbow - trace_elbow[idx], axis=1)


@pytest.fixture(scope="module")
def small_trace():
    return arm_trace()


def test_particle_filter_is_reproducible_and_seeded_by_the_rng(small_trace):
    trace, _ = small_trace
    pf = ParticleFilter(particles=200, grid_spacing_cm=6.0)
    a = pf.estimate(trace, np.random.default_rng(5))
    b = pf.estimate(trace, np.random.default_rng(5))
    c = pf.estimate(trace, np.random.default_rng(6))
    assert np.array_equal(a.elbow, b.elbow)
    assert not np.array_equal(a.elbow, c.elbow)
    # On the sphere's inside (a mean of points on it), and the wrist is elbow + forearm.
    assert np.all(np.linalg.norm(a.elbow, axis=1) <= ARM.upper_arm + 1e-9)
    assert np.all(a.emitted_at == a.t)


def test_particle_filter_is_causal(small_trace):
    """Estimates of steps 0..K do not change when the trace ends just after step K."""
    trace, _ = small_trace
    pf = ParticleFilter(particles=200, grid_spacing_cm=6.0)
    full = pf.estimate(trace, np.random.default_rng(2))
    cut = 3.0
    v = trace.torso
    keep = v.t <= cut + 1e-9
    short_view = TorsoView(t=v.t[keep], quat_watch=v.quat_watch[keep], accel=v.accel[keep], source="test")
    short = pf.estimate(trace.with_torso(short_view), np.random.default_rng(2))
    k = len(short.t) - 1
    assert k > 5
    # The last step of the short trace lacks a_obs[k-1]'s right half: compare up to k - 1.
    assert np.allclose(short.elbow[:k], full.elbow[:k])


def test_particle_filter_is_no_worse_than_the_centroid_on_a_noiseless_arm(small_trace):
    """On exact data the truth is always in its cloud; a filter that lost the cloud (frame or
    indexing error) would be far worse than the centroid baseline."""
    from armtrak_bench.estimators.averaging import Averaging

    trace, elbow = small_trace
    pf = ParticleFilter(particles=500, grid_spacing_cm=4.0).estimate(trace, np.random.default_rng(0))
    avg = Averaging(grid_spacing_cm=4.0).estimate(trace, np.random.default_rng(0))
    err_pf = np.median(elbow_error_cm(elbow, trace.torso.t, pf))
    err_avg = np.median(elbow_error_cm(elbow, trace.torso.t, avg))
    assert err_pf < 1.1 * err_avg, (err_pf, err_avg)


def test_joint_filter_runs_and_reports_its_degeneracy(small_trace):
    trace, elbow = small_trace
    est = JointParticleFilter(particles=300, grid_spacing_cm=6.0).estimate(trace, np.random.default_rng(0))
    assert est.elbow.shape == (len(est.t), 3)
    assert {"resamples", "min_ess", "mean_ess", "best_orient_err_deg_median"} <= set(est.info)
    assert 1.0 <= est.info["min_ess"] <= 300
    # Particles start consistent with the orientation: the best one is close to it.
    assert est.info["best_orient_err_deg_median"] < 15.0


@given(st.lists(st.floats(-20, 20), min_size=5, max_size=5))
@settings(max_examples=50, deadline=None)
def test_reflection_lands_in_range(theta):
    th, rate = reflect_into_range(np.array([theta]), np.ones((1, 5)))
    lo = np.radians([-60, -40, -30, 0, 0])
    hi = np.radians([180, 120, 120, 150, 180])
    assert np.all(th >= lo - 1e-12) and np.all(th <= hi + 1e-12)
    inside = (np.array(theta) >= lo) & (np.array(theta) <= hi)
    assert np.allclose(th[0][inside], np.array(theta)[inside])
    assert np.all(rate[0][inside] == 1.0)


def test_bad_knobs_are_refused():
    with pytest.raises(ConfigError, match="resampling"):
        ParticleFilter(resampling="roulette")
    with pytest.raises(ConfigError, match="ess_threshold"):
        ParticleFilter(ess_threshold=0.0)
    with pytest.raises(ConfigError, match="init"):
        JointParticleFilter(init="everywhere")


@pytest.mark.parametrize("have_a,use_mask", [(True, True), (False, True), (True, False)])
def test_compiled_step_equals_the_numpy_reference(have_a, use_mask):
    rng = np.random.default_rng(4)
    grid = make_elbow_grid(spacing_deg=8.0)
    raster = direction_raster(grid)
    n, radius = 500, 0.3
    u = rng.normal(size=(n, 3))
    p = radius * u / np.linalg.norm(u, axis=1, keepdims=True)
    v = rng.normal(0, 1.0, (n, 3))
    eps = rng.normal(0, 1.0, (n, 3))
    mask = rng.random(grid.n) < 0.3
    args = (p, v, np.array([0.3, -1.0, 2.0]), have_a, eps, 0.2, radius, 2.0, 1.0, raster[0],
            raster[1], mask, use_mask, 2 * np.sin(np.radians(12.0) / 2), np.log(0.05))
    for x, y in zip(propagate_weigh_numpy(*args), propagate_weigh_numba(*args)):
        assert np.allclose(x, y, rtol=1e-12, atol=1e-12)
    assert np.all(np.isclose(np.linalg.norm(propagate_weigh_numba(*args)[0], axis=1), radius))


def test_raster_lookup_agrees_with_the_kd_tree():
    grid = make_elbow_grid(spacing_deg=6.0)
    u = np.random.default_rng(1).normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    idx, _ = raster_lookup(direction_raster(grid), u)
    exact = grid.nearest(u)
    # Off only where two grid points are nearly equidistant (within the raster's half cell).
    d_got = np.linalg.norm(u - grid.directions[idx], axis=1)
    d_best = np.linalg.norm(u - grid.directions[exact], axis=1)
    assert np.mean(idx == exact) > 0.95
    assert np.all(d_got - d_best < np.radians(0.5))
