"""Point clouds: the exact inverse, the tolerance widening and the lookup table (Algorithm 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import (
    RANGE_OF_MOTION_DEG,
    ArmLengths,
    forward_kinematics,
    in_range_of_motion,
    sample_in_range,
    shoulder_angles_from_direction,
    wrap_into_range,
)
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import WATCH_FROM_FOREARM, angle_between_rotations_deg, rot_x, rot_y, rot_z
from armtrak_bench.arm.point_cloud import (
    CloudLookupTable,
    angle_grid,
    cloud_distance_deg,
    cloud_masks,
    exact_cloud,
    inverse_postures,
)
from armtrak_bench.arm.sphere_grid import make_elbow_grid

ARM = ArmLengths(upper_arm=0.30, forearm=0.25)

angles = st.tuples(*[st.floats(float(lo), float(hi)) for lo, hi in RANGE_OF_MOTION_DEG])


def _posture(theta):
    p = forward_kinematics(np.asarray(theta, dtype=float), ARM)
    return p.elbow / ARM.upper_arm, p.r_watch


def _random_rotations(rng, n, angle_deg):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return Rotation.from_rotvec(axis * np.radians(angle_deg)).as_matrix()


# --- the analytic inverse --------------------------------------------------------------------


@settings(max_examples=300, deadline=None, derandomize=True)
@given(angles)
def test_inverse_postures_reproduce_fk_and_contain_the_truth(theta):
    u, r = _posture(theta)
    cand = inverse_postures(u, r)  # (4, 5)
    back = forward_kinematics(cand, ARM)
    # Every branch is a genuine preimage: same elbow, same watch orientation.
    # (At gimbal lock below GIMBAL_SIN the t3 / t5 split can err by pi * 1e-9.)
    np.testing.assert_allclose(back.elbow / ARM.upper_arm, np.broadcast_to(u, (4, 3)), atol=1e-9)
    np.testing.assert_allclose(back.r_watch, np.broadcast_to(r, (4, 3, 3)), atol=1e-8)
    if math.cos(math.radians(theta[1])) > 1e-6 and math.sin(math.radians(theta[3])) > 1e-6:
        # Away from the shoulder pole and gimbal lock the decomposition is unique per branch,
        # and branch (0, 1) is the posture itself.
        diff = np.mod(cand[0] - np.asarray(theta) + 180.0, 360.0) - 180.0
        np.testing.assert_allclose(diff, 0.0, atol=1e-6)
    assert exact_cloud(u[None], r)[0]


def test_decomposition_signs_follow_the_fk():
    # R12^T R_forearm must be Rz(-t3) Ry(-t4) Rz(-t5) (the binding FK), as docs/conventions.md sec. 4 writes it.
    theta = np.array([35.0, 20.0, 50.0, 70.0, 40.0])
    t = np.radians(theta)
    u, r = _posture(theta)
    m = (rot_y(-t[0]) @ rot_x(t[1])).T @ r @ WATCH_FROM_FOREARM
    np.testing.assert_allclose(m, rot_z(-t[2]) @ rot_y(-t[3]) @ rot_z(-t[4]), atol=1e-12)
    assert not np.allclose(m, rot_z(t[2]) @ rot_y(-t[3]) @ rot_z(t[4]), atol=1e-3)
    np.testing.assert_allclose(inverse_postures(u, r)[0], theta, atol=1e-9)


def test_exact_cloud_equals_any_in_range_branch(rng):
    g = make_elbow_grid(spacing_deg=6.0)
    _, r = _posture(sample_in_range(rng, 40))
    mask = exact_cloud(g, r)
    cand = inverse_postures(g.directions[None], r[:, None])  # (40, N, 4, 5)
    np.testing.assert_array_equal(mask, in_range_of_motion(cand, 1e-7).any(axis=-1))
    assert 0 < mask.mean() < 1


def test_shapes_and_sources(rng):
    g = make_elbow_grid(spacing_deg=10.0)
    _, r = _posture(sample_in_range(rng, 6))
    batch = exact_cloud(g, r.reshape(2, 3, 3, 3))
    assert batch.shape == (2, 3, g.n) and batch.dtype == bool
    np.testing.assert_array_equal(batch.reshape(6, -1), exact_cloud(g.directions, r))
    assert exact_cloud(g, r[0]).shape == (g.n,)
    np.testing.assert_array_equal(cloud_masks(g, r), exact_cloud(g, r))
    with pytest.raises(ConfigError, match="method"):
        cloud_masks(g, r, method="nearest")
    with pytest.raises(ConfigError, match="table"):
        cloud_masks(g, r, method="lookup")
    with pytest.raises(ConfigError, match="tolerance_deg"):
        exact_cloud(g, r, tolerance_deg=-1)


@pytest.mark.parametrize("boundary", range(10))
def test_range_boundaries_are_inclusive(boundary, rng):
    theta = sample_in_range(rng, 200)
    theta[:, boundary // 2] = RANGE_OF_MOTION_DEG[boundary // 2, boundary % 2]
    u, r = _posture(theta)
    assert all(exact_cloud(u[i:i + 1], r[i])[0] for i in range(len(theta)))


def test_true_elbow_in_its_own_grid_cloud(rng):
    # Grid snapping: the nearest grid point of the true elbow, or one of its immediate
    # neighbours, must be in the cloud (the true direction itself always is, see above).
    g = make_elbow_grid(spacing_deg=2.5)
    theta = sample_in_range(rng, 400)
    u, r = _posture(theta)
    cloud = exact_cloud(g, r)
    near = g.nearest(u)
    neighbours = g.neighbours(1.5 * g.spacing_deg)
    hit = np.array([cloud[i, neighbours[near[i]]].any() for i in range(len(theta))])
    assert hit.mean() >= 0.99
    assert cloud[np.arange(len(theta)), near].mean() >= 0.9  # nearest alone: measured 96%


# --- gimbal lock and the shoulder pole ---------------------------------------------------------


def test_gimbal_lock_straight_arm(rng):
    theta = sample_in_range(rng, 300)
    theta[:, 3] = 0.0  # forearm along the upper arm: only t3 + t5 is determined
    u, r = _posture(theta)
    assert all(exact_cloud(u[i:i + 1], r[i])[0] for i in range(len(theta)))
    # A straight arm twisted to t3 + t5 = -40 (mod 360) is infeasible: t3 + t5 covers [-30, 300].
    # With t2 = 0 the other shoulder branch (t2 = 180) is out of range, so only branch 0 counts.
    twist = np.array([20.0, 0.0, -30.0, 0.0, 0.0])
    u, r0 = _posture(twist)
    r = r0 @ WATCH_FROM_FOREARM @ rot_z(np.radians(10.0)) @ WATCH_FROM_FOREARM  # t3 + t5 -> -40
    assert not exact_cloud(u[None], r)[0]
    assert exact_cloud(u[None], r, tolerance_deg=10.001)[0]
    assert not exact_cloud(u[None], r, tolerance_deg=9.9)[0]
    # Within the sum range both ends are feasible.
    for t3, t5 in ((-30.0, 0.0), (120.0, 180.0), (-30.0, 180.0)):
        u, r = _posture([20.0, 0.0, t3, 0.0, t5])
        assert exact_cloud(u[None], r)[0]


@pytest.mark.parametrize("t4", [1e-12, 6e-8, 1e-6, 1e-3, 0.1])
@pytest.mark.parametrize("t3,t5", [(0.0, 0.0), (-30.0, 180.0), (120.0, 0.0), (45.0, 90.0)])
def test_near_gimbal_lock_at_range_boundaries(t4, t3, t5):
    # Found by a long hypothesis run: at t4 ~ 1e-9 rad the separate atan2s of t3 and t5 err by
    # ~1e-8 rad; boundary postures must stay in their own cloud and invert to the orientation.
    for t1, t2 in ((0.0, 6.0), (70.0, -30.0), (150.0, 100.0)):
        theta = np.array([t1, t2, t3, t4, t5])
        u, r = _posture(theta)
        assert exact_cloud(u[None], r)[0]
        back = forward_kinematics(inverse_postures(u, r), ARM)
        np.testing.assert_allclose(back.r_watch, np.broadcast_to(r, (4, 3, 3)), atol=1e-8)


def test_shoulder_pole_twist_is_free():
    # Elbow straight out to the side (t2 = 90): t1 and t3 twist the upper arm about y alike,
    # so a t3 outside its range is reachable through t1.
    u = np.array([0.0, 1.0, 0.0])
    r12 = rot_x(np.radians(90.0))  # Ry(-t1) Rx(90) = Rx(90) Rz(t1): take t1 = 0
    for twist in (-100.0, 150.0, 170.0):
        r_watch = r12 @ rot_z(np.radians(-twist)) @ rot_y(np.radians(-60)) @ rot_z(np.radians(-90)) \
            @ WATCH_FROM_FOREARM
        # The same orientation from in-range angles: t1 = twist - t3 with t3 in range.
        t3 = min(max(twist - 0.0, -30.0), 120.0)
        t1_deg = t3 - twist  # R_upper = Rx(90) Rz(t1 - t3) at the pole
        p = forward_kinematics(np.array([t1_deg, 90.0, t3, 60.0, 90.0]), ARM)
        assert in_range_of_motion(np.array([t1_deg, 90.0, t3, 60.0, 90.0]))
        np.testing.assert_allclose(p.r_watch, r_watch, atol=1e-9)
        assert exact_cloud(u[None], r_watch)[0]


# --- brute force -------------------------------------------------------------------------------

_BF_STEP = 1.0  # degrees; the brute force overestimates the true distance by at most 2 x half a step


def _brute_force_distance_deg(u, r_watch):
    """min over in-range (t3, t4, t5) of the angle between R12(u) Rz(-t3)Ry(-t4)Rz(-t5) and
    R_forearm: t4, t5 on a 1-degree grid, t3 exactly (a sinusoid over an interval peaks at its
    maximum if inside, else at an end)."""
    t4 = np.radians(np.arange(0.0, 150.0 + 1e-9, _BF_STEP))
    t5 = np.radians(np.arange(0.0, 180.0 + 1e-9, _BF_STEP))
    t4, t5 = (x.ravel() for x in np.meshgrid(t4, t5, indexing="ij"))
    tail = rot_y(-t4) @ rot_z(-t5)
    r_fo = r_watch @ WATCH_FROM_FOREARM
    t1, t2 = shoulder_angles_from_direction(u)
    best = 180.0
    for b in range(2):
        (lo1, hi1), (lo2, hi2) = RANGE_OF_MOTION_DEG[:2]
        if (wrap_into_range(np.degrees(t1[b]), lo1, hi1) > hi1
                or wrap_into_range(np.degrees(t2[b]), lo2, hi2) > hi2):
            continue
        m = (rot_y(-t1[b]) @ rot_x(t2[b])).T @ r_fo
        w = tail @ m.T  # trace(M^T Rz(-t3) tail) = trace(Rz(-t3) tail M^T)
        a_cos, a_sin = w[:, 0, 0] + w[:, 1, 1], w[:, 0, 1] - w[:, 1, 0]
        cands = [np.radians(-120.0), np.radians(30.0)]  # the ends of -t3
        peak = np.arctan2(a_sin, a_cos)
        inside = (peak >= cands[0]) & (peak <= cands[1])
        f = np.maximum.reduce([a_cos * np.cos(c) + a_sin * np.sin(c) for c in cands])
        f = np.where(inside, np.hypot(a_cos, a_sin), f) + w[:, 2, 2]
        best = min(best, float(np.degrees(np.arccos(np.clip((f.max() - 1) / 2, -1, 1)))))
    return best


def test_exact_and_widened_clouds_agree_with_brute_force():
    rng = np.random.default_rng(7)
    g = make_elbow_grid(spacing_deg=15.0)
    _, r = _posture(sample_in_range(rng, 2))
    slack = _BF_STEP  # bound on the brute force's overestimate (half-steps in t4 and t5)
    for rw in r:
        d = np.array([_brute_force_distance_deg(u, rw) for u in g.directions])
        exact = exact_cloud(g, rw)
        assert exact.any()
        assert np.all(d[exact] <= slack)
        for tol in (4.0, 12.0):
            wide = exact_cloud(g, rw, tol)
            assert np.all(d[wide] <= tol + slack)  # nothing farther than tol is let in
            assert np.all(wide[d <= tol])  # everything the brute force finds within tol is in
            assert np.all(wide[exact])


def test_distance_from_feasibility_agrees_with_brute_force():
    # The soft cloud's distance is the tolerance search's best posture, so it is an upper bound
    # of the true distance, and the brute force overestimates that by at most its grid step.
    rng = np.random.default_rng(11)
    g = make_elbow_grid(spacing_deg=15.0)
    _, r = _posture(sample_in_range(rng, 2))
    for rw in _random_rotations(rng, 2, 10.0) @ r:
        bf = np.array([_brute_force_distance_deg(u, rw) for u in g.directions])
        d = cloud_distance_deg(g, rw, 40.0)
        near = bf <= 40.0 - _BF_STEP
        assert np.all(np.isfinite(d[near]))  # everything within reach is found
        fin = np.isfinite(d)
        assert np.all(d[fin] >= bf[fin] - _BF_STEP - 1e-9)  # never closer than possible
        assert np.all(d[fin] <= bf[fin] + 1e-6)  # and as close as the brute force finds
        assert (d[fin] > 0).sum() >= 5


# --- tolerance -----------------------------------------------------------------------------


def test_tolerance_widens_monotonically(rng):
    g = make_elbow_grid(spacing_deg=8.0)
    _, r = _posture(sample_in_range(rng, 30))
    prev = exact_cloud(g, r)
    np.testing.assert_array_equal(exact_cloud(g, r, 0.0), prev)
    sizes = [prev.sum()]
    for tol in (1.0, 3.0, 10.0, 30.0):
        cur = exact_cloud(g, r, tol)
        assert np.all(cur[prev])
        sizes.append(cur.sum())
        prev = cur
    assert sizes[-1] > sizes[0]


@settings(max_examples=150, deadline=None, derandomize=True)
@given(angles, st.floats(0.5, 25.0), st.integers(0, 2**32 - 1))
def test_tolerance_recovers_a_perturbed_truth(theta, err_deg, seed):
    # The true posture is in range and err_deg away from the perturbed orientation, so the
    # widened cloud at tolerance err_deg must hold the true elbow.
    u, r = _posture(theta)
    r_obs = _random_rotations(np.random.default_rng(seed), 1, err_deg)[0] @ r
    assert exact_cloud(u[None], r_obs, tolerance_deg=err_deg * (1 + 1e-6))[0]


# --- the lookup table (Algorithm 1) ---------------------------------------------------------


@pytest.fixture(scope="module", params=["angles", "grid"])
def small_table(request):
    g = make_elbow_grid(spacing_deg=15.0)
    return g, CloudLookupTable.build(g, angle_step_deg=30.0, quant_deg=30.0, chunk_postures=997,
                                     shoulder=request.param)


def _enumerated(step, table=None, grid=None):
    """The postures Algorithm 1 enumerates, written out independently of the table."""
    axes = angle_grid(step)
    if table is None or table.shoulder == "angles":
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 5)
    t1, t2 = shoulder_angles_from_direction(grid.directions)
    t12 = np.degrees(np.stack([t1, t2], axis=-1).reshape(-1, 2))
    (lo1, hi1), (lo2, hi2) = RANGE_OF_MOTION_DEG[:2]
    t12[:, 0] = wrap_into_range(t12[:, 0], lo1 - 1e-7, hi1)
    t12[:, 1] = wrap_into_range(t12[:, 1], lo2 - 1e-7, hi2)
    t12 = t12[(t12[:, 0] <= hi1 + 1e-7) & (t12[:, 1] <= hi2 + 1e-7)]
    tail = np.stack(np.meshgrid(*axes[2:], indexing="ij"), axis=-1).reshape(-1, 3)
    return np.concatenate([np.repeat(t12, len(tail), axis=0), np.tile(tail, (len(t12), 1))], axis=1)


def _nearest_centre_brute(table, r):
    """Cell index and angle to it, by comparing with every centre (not the k-d tree):
    the geodesic angle between rotations with quaternions q, c is 2 arccos |q . c|."""
    q = Rotation.from_matrix(r).as_quat()
    best = np.empty(len(q), dtype=np.intp)
    top = np.empty(len(q))
    for s in range(0, len(q), 1000):
        dots = np.abs(q[s:s + 1000] @ table.quantiser.centres.T)
        best[s:s + 1000] = dots.argmax(axis=1)
        top[s:s + 1000] = dots.max(axis=1)
    return best, np.degrees(2 * np.arccos(np.clip(top, 0, 1)))


def test_lookup_equals_brute_force_algorithm_1(small_table):
    g, table = small_table
    theta = _enumerated(30.0, table, g)
    assert table.n_postures == len(theta)
    p = forward_kinematics(theta, ARM)
    cell, _ = _nearest_centre_brute(table, p.r_watch)
    snapped = np.array([np.argmax(g.directions @ e) for e in p.elbow / ARM.upper_arm])
    rng = np.random.default_rng(3)
    queries = Rotation.random(40, random_state=rng).as_matrix()
    q_cell, _ = _nearest_centre_brute(table, queries)
    got = table.query(queries)
    for i in range(len(queries)):
        expected = np.zeros(g.n, dtype=bool)
        expected[snapped[cell == q_cell[i]]] = True
        np.testing.assert_array_equal(got[i], expected)


def test_lookup_has_every_grid_posture(small_table):
    g, table = small_table
    theta = _enumerated(30.0, table, g)[::7]
    p = forward_kinematics(theta, ARM)
    got = table.query(p.r_watch)
    assert got[np.arange(len(theta)), g.nearest(p.elbow / ARM.upper_arm)].all()


def test_lookup_is_sound_up_to_the_quantisation(small_table):
    # Every direction of a lookup cloud comes from a grid posture whose orientation lies in the
    # query's cell, hence within 2 rho of the query (rho: largest distance of a rotation to its
    # cell centre, here measured over exactly the rotations involved), and whose elbow is
    # therefore in the exact cloud widened by 2 rho.
    g, table = small_table
    theta = _enumerated(30.0, table, g)
    p = forward_kinematics(theta, ARM)
    _, d_post = _nearest_centre_brute(table, p.r_watch)
    rng = np.random.default_rng(4)
    _, r = _posture(sample_in_range(rng, 25))
    _, d_query = _nearest_centre_brute(table, r)
    rho = max(d_post.max(), d_query.max())
    assert rho < table.quant_deg  # the quantiser's cells are as small as promised
    snapped = g.nearest(p.elbow / ARM.upper_arm)
    got = table.query(r)
    for i in range(len(r)):
        dist = angle_between_rotations_deg(p.r_watch, r[i])
        best = []
        for n in np.flatnonzero(got[i]):
            witness = np.flatnonzero(snapped == n)
            best.append(witness[np.argmin(dist[witness])])
        assert np.all(dist[best] <= 2 * rho + 1e-9)
        elbows = p.elbow[best] / ARM.upper_arm
        assert exact_cloud(elbows, r[i], tolerance_deg=2 * rho + 1e-6).all()


def test_lookup_neighbours_and_tolerance_only_add(small_table):
    g, table = small_table
    rng = np.random.default_rng(5)
    _, r = _posture(sample_in_range(rng, 20))
    own = table.query(r)
    more = table.query(r, neighbour_bins=3)
    wide = table.query(r, tolerance_deg=25.0)
    assert np.all(more[own]) and np.all(wide[own])
    assert more.sum() > own.sum() and wide.sum() > own.sum()
    np.testing.assert_array_equal(cloud_masks(g, r, method="lookup", table=table), own)
    with pytest.raises(ConfigError, match="angle_step_deg"):
        CloudLookupTable.build(g, angle_step_deg=0.1)
    with pytest.raises(ConfigError, match="quant_deg"):
        CloudLookupTable.build(g, angle_step_deg=30.0, quant_deg=0.5)


# --- the Fig. 5 command ------------------------------------------------------------------------


def test_clouds_cli_prints_and_plots(tmp_path, capsys):
    from armtrak_bench.commands.clouds import main, summarise

    out = tmp_path / "cdf.png"
    assert main(["--n", "40", "--spacing-deg", "12", "--lookup", "30:30,30:30:grid",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8.3%" in text and "exact (analytic inverse)" in text and "lookup 30:30:grid" in text
    assert out.stat().st_size > 10_000
    assert main(["--lookup", "10"]) == 2
    s = summarise(np.array([0.1, 0.2, 0.3, 0.0]))
    assert s["median"] == pytest.approx(0.15) and s["under_quarter"] == 0.75 and s["empty"] == 0.25
