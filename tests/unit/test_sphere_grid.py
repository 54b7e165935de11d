"""The elbow grid: spacing, reachability, determinism, neighbours."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from armtrak_bench.arm.model import ArmLengths, forward_kinematics, sample_in_range
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.sphere_grid import (
    fibonacci_sphere,
    make_elbow_grid,
    reachable,
    spacing_cm_to_deg,
)


def _nn_deg(d):
    dist, _ = cKDTree(d).query(d, k=2)
    return np.degrees(2 * np.arcsin(dist[:, 1] / 2))


@pytest.mark.parametrize("spacing", [3.0, 6.0, 12.0])
def test_mean_nearest_neighbour_spacing_matches(spacing):
    g = make_elbow_grid(spacing_deg=spacing)
    # The lattice on the whole sphere, and the reachable part (the cut leaves the spacing alone).
    assert _nn_deg(fibonacci_sphere(g.n_sphere)).mean() == pytest.approx(spacing, rel=0.03)
    assert _nn_deg(g.directions).mean() == pytest.approx(spacing, rel=0.03)
    np.testing.assert_allclose(np.linalg.norm(g.directions, axis=1), 1.0, atol=1e-12)


def test_quasi_uniform_equal_area():
    # Equal counts in equal-area caps: the z-slab [-1, -0.5] holds a quarter of the sphere.
    p = fibonacci_sphere(10_000)
    assert np.mean(p[:, 2] < -0.5) == pytest.approx(0.25, abs=0.002)
    assert np.mean(p[:, 0] > 0) == pytest.approx(0.5, abs=0.005)


def test_cm_and_deg_agree():
    deg = spacing_cm_to_deg(2.0, 0.30)
    assert deg == pytest.approx(math.degrees(2 * math.asin(0.01 / 0.30)))
    a = make_elbow_grid(spacing_cm=2.0, upper_arm_m=0.30)
    b = make_elbow_grid(spacing_deg=deg)
    assert a is b  # one cache entry
    np.testing.assert_allclose(a.points(0.30)[:5], 0.30 * a.directions[:5])


def test_deterministic_and_cached():
    a = make_elbow_grid(spacing_deg=7.0)
    b = make_elbow_grid(spacing_deg=7.0)
    assert a is b
    assert not a.directions.flags.writeable


def test_reachable_matches_sampled_postures(rng):
    g = make_elbow_grid(spacing_deg=5.0)
    arm = ArmLengths(0.3, 0.25)
    u = forward_kinematics(sample_in_range(rng, 20_000), arm).elbow / arm.upper_arm
    assert reachable(u).all()
    # Every grid point has a sampled elbow near it, and unreachable lattice points have none as
    # close as the reachable ones do (beyond sampling density).
    dist, _ = cKDTree(u).query(g.directions)
    assert np.degrees(dist).max() < 5.0
    lattice = fibonacci_sphere(g.n_sphere)
    far = lattice[~reachable(lattice)]
    d_far, _ = cKDTree(u).query(far)
    # Unreachable directions lie outside; the farthest is the -y pole region (t2 < -40).
    assert np.degrees(d_far).max() > 30.0
    assert reachable(np.array([0.0, 1.0, 0.0])) and not reachable(np.array([0.0, -1.0, 0.0]))
    # t2 = -40 is the boundary; just below it is unreachable.
    s = math.sin(math.radians(-40.5))
    assert not reachable(np.array([0.0, s, -math.sqrt(1 - s * s)]))


def test_neighbours_and_nearest():
    g = make_elbow_grid(spacing_deg=8.0)
    nb = g.neighbours(1.5 * g.spacing_deg)
    assert all(i in nb[i] for i in range(g.n))
    sizes = np.array([len(x) for x in nb])
    assert 4 <= np.median(sizes) <= 9  # hexagon-like: itself plus ~6
    assert np.array_equal(g.nearest(g.directions), np.arange(g.n))
    mask = np.zeros(g.n, dtype=bool)
    mask[0] = True
    dil = g.dilate(mask, 1.5 * g.spacing_deg)
    assert set(np.flatnonzero(dil)) == set(nb[0])


@pytest.mark.parametrize("kw", [{}, {"spacing_cm": 2, "spacing_deg": 3}, {"spacing_deg": 0.01},
                                {"spacing_cm": 100.0}, {"spacing_cm": 2, "upper_arm_m": -1}])
def test_bad_spacing_refused(kw):
    with pytest.raises(ConfigError):
        make_elbow_grid(**kw)
