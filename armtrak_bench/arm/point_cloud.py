"""Point clouds: the elbow directions feasible for a watch orientation (docs/conventions.md sec. 4).

Two ways, both returning boolean masks over a list of unit elbow directions (an ElbowGrid):

**Exact** (``exact_cloud``): the analytic inverse of the arm model. With the binding forward
kinematics (arm_model.py)

    R_upper = Ry(-t1) Rx(t2) Rz(-t3),   R_forearm = R_upper Ry(-t4) Rz(-t5) = R_watch C,

an elbow direction u fixes (t1, t2) up to two branches (arm_model.shoulder_angles_from_direction);
with R12 = Ry(-t1) Rx(t2), the rest is a ZYZ Euler decomposition

    M = R12^T R_forearm = Rz(a) Ry(b) Rz(c),   a = -t3, b = -t4, c = -t5.

(An earlier statement wrote Rz(t3) Ry(-t4) Rz(t5); the FK above is binding, and a test checks the
decomposition against it.) Since R12 e_z = -u, M22 = -u . f_z where f_z = R_forearm e_z, so
t4 = arccos(M22) is the angle between the upper arm and the forearm and does not depend on the
shoulder branch. ZYZ branch 1 has t4 in [0, 180] and

    t3 = -atan2(-M12, -M02),   t5 = -atan2(-M21, M20);

branch 2 is (t3 + 180, -t4, t5 + 180), in range only at t4 = 0. Angles are wrapped into their
range (arm_model.wrap_into_range) and u is kept when any of the 2 x 2 branches lies in the range
of motion (``inverse_postures`` spells this out; the vectorised kernel tests branch 1 without
computing angles and leaves branch 2 to the gimbal rule, which covers t4 = 0). Gimbal lock (t4 = 0, forearm straight along the upper arm): M = Rz(-(t3 + t5)), only
the sum s = t3 + t5 is determined, and u is feasible iff some t3 in [-30, 120], t5 in [0, 180]
add up to s modulo 360, i.e. s wrapped into [-30, 330) is <= 300. At the shoulder pole u = +y
(t2 = 90) t1 and t3 both twist the upper arm about y, and t1 - t3 covers the whole circle, so
t3 imposes nothing there. Boundaries are inclusive up to ``ANGLE_SLACK_DEG`` of float round-off.

**Tolerance** (``tolerance_deg > 0``): u is kept when some in-range posture with its elbow along u
has a forearm orientation within ``tolerance_deg`` (geodesic angle) of the observed one. For
fixed (t1, t2) this is the distance from M to the box {Rz(a) Ry(b) Rz(c)} of in-range angles. We
start from each ZYZ branch with its angles clamped to the box (circularly, to the nearer end) and
run ``TOLERANCE_SWEEPS`` sweeps of exact coordinate ascent: for two angles fixed,
tr(M^T Rz(a) Ry(b) Rz(c)) is A cos x + B sin x + const in the third, maximised over an interval in
closed form. Every candidate is a real in-range posture, so the widened cloud is a SUBSET of the
exact widened set (a local optimum can miss a far-away better posture, and the extra t1 / t3
freedom at the shoulder pole is not used); the tests compare it with a brute-force search. The widened cloud grows monotonically with the tolerance and equals
the exact cloud at 0.

**Soft clouds** (``soft_cloud``): membership as a likelihood instead of a set. The distance of u
from feasibility, ``cloud_distance_deg``, is the geodesic angle between the observed orientation
and the nearest in-range posture along u that the tolerance search finds (0 on the exact cloud;
the same candidates, traces and acceptance test as the tolerance widening, so d <= t holds
exactly on the cloud widened by t). The log membership is -0.5 ((d - tolerance) / width)^2 beyond
the tolerance, 0 within it, and the support is cut at tolerance + cutoff * width (the mask, equal
to ``exact_cloud(.., tolerance + cutoff * width)``). Width 0 is the hard cloud.

**Lookup table** (``CloudLookupTable``): the paper's Algorithm 1. Enumerate the five-angle grid
(``angle_step_deg``), run the FK, snap each elbow direction to the nearest grid direction and
bin the posture by its quantised watch orientation; a query returns the union of elbow indices
of the query's bin. ``shoulder='grid'`` is a variant that takes (t1, t2) from the elbow grid's
own directions instead of the angle grid, so that every grid direction is enumerated (the
paper's enumeration reaches only the ~425 directions of the (t1, t2) angle grid, a sparse subset
of a fine elbow grid). Quantisation: the cell centres are ``n_cells`` quasi-uniform rotations (a
super-Fibonacci spiral, Alexa, CVPR 2022), a rotation belongs to the cell of its nearest centre
(geodesic angle, found as the nearest unit quaternion of +-q by a k-d tree), and ``n_cells`` is
chosen so that a cell has the volume of a geodesic ball of diameter ``quant_deg``:
n_cells = pi / (r - sin r), r = quant_deg / 2 in radians (the Haar measure of a ball of radius r
is (r - sin r) / pi). The covering radius rho (largest angle of a rotation to its cell centre,
estimated by ``OrientationQuantiser.covering_radius_deg``: about 0.7 quant_deg) bounds how far
apart two rotations of one cell are (2 rho): the bound the tests check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import (
    RANGE_OF_MOTION_DEG,
    elbow_direction,
    shoulder_angles_from_direction,
    wrap_into_range,
)
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import WATCH_FROM_FOREARM, rot_x, rot_y, rot_z
from armtrak_bench.arm.sphere_grid import ElbowGrid

ANGLE_SLACK_DEG = 1e-7
"""Range-of-motion boundaries are inclusive up to this much float round-off, degrees."""

GIMBAL_SIN = 1e-9
"""Below this sin(t4) (t4 < 6e-8 degrees) t3 and t5 are round-off and only t3 + t5 is used (the
gimbal-lock rule); the orientation error of any split is then below pi * 1e-9."""

POLE_EPS = 1e-12
"""1 - u_y below this: the elbow is on the shoulder pole +y, where t1 and t3 are the same twist."""

TOLERANCE_SWEEPS = 3
"""Coordinate-ascent sweeps (c, a, b) of the tolerance search; measured: 1 to 4 sweeps give the
same clouds on 3,000 perturbed postures, 3 leaves a margin."""

_CHUNK_PAIRS = 1 << 20  # (orientation, direction) pairs per vectorised block: ~100 MB peak

_LO = np.radians(RANGE_OF_MOTION_DEG[:, 0])
_HI = np.radians(RANGE_OF_MOTION_DEG[:, 1])
# The arc tests of _exact_block need the t3 and t5 ranges no wider than a half-turn.
assert np.all(_HI[[2, 4]] - _LO[[2, 4]] <= np.pi + 1e-12)


def _directions_of(directions) -> np.ndarray:
    if isinstance(directions, ElbowGrid):
        return directions.directions
    u = np.asarray(directions, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3:
        raise ConfigError("point_cloud", "directions", f"shape {u.shape} is not (N, 3)",
                          "pass an ElbowGrid or unit vectors (N, 3)")
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _rotations_of(r_watch) -> tuple[np.ndarray, tuple[int, ...]]:
    r = np.asarray(r_watch, dtype=float)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise ConfigError("point_cloud", "r_watch", f"shape {r.shape} is not (..., 3, 3)",
                          "pass rotation matrices whose columns are the watch axes in TCS")
    return r.reshape(-1, 3, 3), r.shape[:-2]


def _check_tolerance(tolerance_deg: float, where: str) -> float:
    tol = float(tolerance_deg)
    if not (np.isfinite(tol) and 0.0 <= tol <= 180.0):
        raise ConfigError(where, "tolerance_deg", f"{tolerance_deg!r} is not in [0, 180]",
                          "give the orientation error to allow, in degrees (0 = exact)")
    return tol


def _in(angle_rad: np.ndarray, k: int, slack: float) -> np.ndarray:
    """Angle (radians) inside range k modulo 360 degrees, boundaries widened by slack (radians)."""
    lo, hi = _LO[k] - slack, _HI[k] + slack
    return lo + np.mod(angle_rad - lo, 2 * np.pi) <= hi


@dataclass(frozen=True)
class _ShoulderBranches:
    """Per-direction quantities of the two (t1, t2) branches."""

    u: np.ndarray  # (N, 3)
    ok: np.ndarray  # (N, 2) bool: (t1, t2) in range
    x: np.ndarray  # (N, 2, 3) R12 e_x
    y: np.ndarray  # (N, 2, 3) R12 e_y
    r12: np.ndarray  # (N, 2, 3, 3)
    pole: np.ndarray  # (N,) bool


def _shoulder_branches(u: np.ndarray) -> _ShoulderBranches:
    t1, t2 = shoulder_angles_from_direction(u)  # (N, 2) radians
    slack = math.radians(ANGLE_SLACK_DEG)
    ok = _in(t1, 0, slack) & _in(t2, 1, slack)
    r12 = rot_y(-t1) @ rot_x(t2)
    return _ShoulderBranches(u=u, ok=ok, x=r12[..., :, 0], y=r12[..., :, 1], r12=r12,
                             pole=(1.0 - u[:, 1]) < POLE_EPS)


def _in_arc(vx: np.ndarray, vy: np.ndarray, norm: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """atan2(vy, vx) inside the arc [lo, hi] (width <= 180 degrees), by two cross products.

    Cheaper than atan2 + wrapping, and exact: for an arc no wider than a half-turn, v lies in it
    iff it is left of the start ray and right of the end ray. ``norm`` = |v| scales the slack.
    """
    # The slack is an angle for long v, and for short v (near gimbal lock, |v| = sin t4) an
    # absolute 1e-15: the round-off of the entries of M, i.e. an orientation error below 1e-15.
    eps = math.sin(math.radians(ANGLE_SLACK_DEG)) * norm + 1e-15
    return ((math.cos(lo) * vy - math.sin(lo) * vx >= -eps)
            & (vx * math.sin(hi) - vy * math.cos(hi) >= -eps))


def _exact_block(sb: _ShoulderBranches, r_fo: np.ndarray) -> np.ndarray:
    """(T, N) exact mask for forearm rotations r_fo (T, 3, 3).

    ZYZ branch 1 (t4 in [0, 180]) is tested without computing angles: t4 <= 150 is
    M22 >= cos 150; t3 and t5 are tested as the directions of (-M02, -M12) and (M20, -M21),
    whose common length is sin t4 (see the module doc for the formulas). ZYZ branch 2 needs
    t4 = 0, which is the gimbal case, treated by the sum rule.
    """
    slack = math.radians(ANGLE_SLACK_DEG)
    n = sb.u.shape[0]
    fx, fy, fz = r_fo[:, :, 0], r_fo[:, :, 1], r_fo[:, :, 2]
    m22 = -(fz @ sb.u.T)  # (T, N)
    m02 = (fz @ sb.x.reshape(2 * n, 3).T).reshape(-1, n, 2)  # (T, N, 2)
    m12 = (fz @ sb.y.reshape(2 * n, 3).T).reshape(-1, n, 2)
    # sin t4 from the column (M02, M12), accurate near t4 = 0 where sqrt(1 - M22^2) is not.
    s4 = np.hypot(m02[..., 0], m12[..., 0])
    ok = m22 >= math.cos(_HI[3] + slack)
    ok &= _in_arc(-(fx @ sb.u.T), fy @ sb.u.T, s4, -_HI[4], -_LO[4])  # (M20, -M21): c = -t5
    ok3 = _in_arc(-m02, -m12, s4[..., None], -_HI[2], -_LO[2]) | sb.pole[None, :, None]  # a = -t3
    feasible = (ok3 & sb.ok[None]).any(axis=-1) & ok

    # Gimbal lock: the directions above have length ~0 and are noise; only t3 + t5 is defined.
    ti, ni = np.nonzero(s4 < GIMBAL_SIN)
    if ti.size:
        m00 = np.einsum("gk,gbk->gb", fx[ti], sb.x[ni])
        m10 = np.einsum("gk,gbk->gb", fx[ti], sb.y[ni])
        m01 = np.einsum("gk,gbk->gb", fy[ti], sb.x[ni])
        m11 = np.einsum("gk,gbk->gb", fy[ti], sb.y[ni])
        straight = (m22[ti, ni] > 0)[:, None]  # t4 = 0; t4 = 180 is out of range
        s = -np.arctan2(m10 - m01, m00 + m11)  # t3 + t5 (see inverse_postures)
        lo = _LO[2] + _LO[4] - slack
        ok_sum = (lo + np.mod(s - lo, 2 * np.pi) <= _HI[2] + _HI[4] + slack) | sb.pole[ni, None]
        feasible[ti, ni] = (straight & ok_sum & sb.ok[ni]).any(axis=-1)
    return feasible


def _clamp_circular(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Angle x (radians) moved to the nearest point of [lo, hi] on the circle."""
    xw = lo + np.mod(x - lo, 2 * np.pi)
    above = xw > hi
    to_hi = xw - hi
    to_lo = lo + 2 * np.pi - xw
    return np.where(above, np.where(to_hi <= to_lo, hi, lo), xw)


def _argmax_sinusoid(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """argmax of a cos x + b sin x over x in [lo, hi]: the peak if inside, else the nearer end.

    A sinusoid decreases monotonically on both sides of its peak up to the antipode, so the
    constrained maximum is the end of the interval closest (on the circle) to the peak.
    """
    return _clamp_circular(np.arctan2(b, a), lo, hi)


def _ascend(m: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, sweeps: int) -> np.ndarray:
    """Largest f = tr(M^T Rz(a) Ry(b) Rz(c)) found by coordinate ascent inside the box.

    With K = Rz(a) Ry(b) Rz(c) written out (ZYZ), f is A cos x + B sin x + const in each of
    a, b, c with the other two fixed; the coefficients below are read off K's entries.
    """
    a_lo, a_hi = -_HI[2], -_LO[2]
    b_lo, b_hi = -_HI[3], -_LO[3]
    c_lo, c_hi = -_HI[4], -_LO[4]
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = [
        [np.ascontiguousarray(m[:, i, j]) for j in range(3)] for i in range(3)]
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    for _ in range(sweeps):
        c = _argmax_sinusoid(m00 * ca * cb - m01 * sa + m10 * sa * cb + m11 * ca - m20 * sb,
                             -m00 * sa - m01 * ca * cb + m10 * ca - m11 * sa * cb + m21 * sb,
                             c_lo, c_hi)
        cc, sc = np.cos(c), np.sin(c)
        a = _argmax_sinusoid(m00 * cb * cc - m01 * cb * sc + m02 * sb + m10 * sc + m11 * cc,
                             -m00 * sc - m01 * cc + m10 * cb * cc - m11 * cb * sc + m12 * sb,
                             a_lo, a_hi)
        ca, sa = np.cos(a), np.sin(a)
        b = _argmax_sinusoid(m00 * ca * cc - m01 * ca * sc + m10 * sa * cc - m11 * sa * sc + m22,
                             m02 * ca + m12 * sa - m20 * cc + m21 * sc,
                             b_lo, b_hi)
        cb, sb = np.cos(b), np.sin(b)
    return (m00 * (ca * cb * cc - sa * sc) + m01 * (-ca * cb * sc - sa * cc) + m02 * ca * sb
            + m10 * (sa * cb * cc + ca * sc) + m11 * (-sa * cb * sc + ca * cc) + m12 * sa * sb
            - m20 * sb * cc + m21 * sb * sc + m22 * cb)


def _best_traces(sb: _ShoulderBranches, r_fo: np.ndarray, exact: np.ndarray, tol_rad: float,
                 sweeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (ti, ni) outside the exact cloud that the cheap bounds leave within tol_rad of r_fo,
    and for each the largest tr(M^T K) over in-range K found (see module doc)."""
    m22 = -(r_fo[:, :, 2] @ sb.u.T)
    m21 = -(r_fo[:, :, 1] @ sb.u.T)
    # Cheap lower bounds on the geodesic angle to any in-range K prune the search: it is at
    # least the angle between the images of e_z under M and K (K e_z is t4 <= 150 degrees from
    # e_z) and between the images under M^T and K^T (K^T e_z = (-sin b cos c, sin b sin c, cos b)
    # has y = K21 >= 0 for b, c <= 0, so its distance to M^T e_z is >= asin(-M21)).
    cand = ~exact & (np.arccos(np.clip(m22, -1, 1)) <= _HI[3] + tol_rad) & sb.ok.any(axis=1)[None]
    if tol_rad < np.pi / 2:
        cand &= m21 >= -math.sin(tol_rad)
    ti, ni = np.nonzero(cand)
    best = np.full(ti.size, -np.inf)
    if ti.size == 0:
        return ti, ni, best
    for branch in (0, 1):
        live = sb.ok[ni, branch]
        m = np.swapaxes(sb.r12[ni[live], branch], -1, -2) @ r_fo[ti[live]]
        t4 = np.arccos(np.clip(m[:, 2, 2], -1.0, 1.0))
        a1 = np.arctan2(-m[:, 1, 2], -m[:, 0, 2])
        c1 = np.arctan2(-m[:, 2, 1], m[:, 2, 0])
        for a0, b0, c0 in ((a1, -t4, c1), (a1 + np.pi, t4, c1 + np.pi)):
            f = _ascend(m, _clamp_circular(a0, -_HI[2], -_LO[2]),
                        _clamp_circular(b0, -_HI[3], -_LO[3]),
                        _clamp_circular(c0, -_HI[4], -_LO[4]), sweeps)
            sub = best[live]
            best[live] = np.maximum(sub, f)
    return ti, ni, best


def _within(best: np.ndarray, tol_rad: float) -> np.ndarray:
    """Trace test of a rotation angle <= tol_rad: trace = 1 + 2 cos(angle), with 1e-12 of slack."""
    return best >= 1.0 + 2.0 * math.cos(tol_rad) - 1e-12


def _widened_block(sb: _ShoulderBranches, r_fo: np.ndarray, exact: np.ndarray, tol_rad: float,
                   sweeps: int) -> np.ndarray:
    """(T, N) mask: exact, or some in-range posture along u within tol of r_fo (see module doc)."""
    out = exact.copy()
    ti, ni, best = _best_traces(sb, r_fo, exact, tol_rad, sweeps)
    out[ti, ni] = _within(best, tol_rad)
    return out


def _distance_block(sb: _ShoulderBranches, r_fo: np.ndarray, exact: np.ndarray, max_rad: float,
                    sweeps: int) -> np.ndarray:
    """(T, N) geodesic distance (radians) from r_fo to the best in-range posture found along u:
    0 on the exact cloud, inf where it is farther than max_rad. Finite exactly on the mask of
    ``_widened_block`` at max_rad (the same candidates, traces and test)."""
    out = np.where(exact, 0.0, np.inf)
    ti, ni, best = _best_traces(sb, r_fo, exact, max_rad, sweeps)
    near = _within(best, max_rad)
    # Inside the test's 1e-12 slack the angle may exceed max_rad by ~1e-6 rad: clamp, so that
    # the support is exactly {d <= max_rad}.
    ang = np.arccos(np.clip((best[near] - 1.0) / 2.0, -1.0, 1.0))
    out[ti[near], ni[near]] = np.minimum(ang, max_rad)
    return out


def exact_cloud(directions, r_watch, tolerance_deg: float = 0.0) -> np.ndarray:
    """Feasible elbow directions for watch orientations: bool (..., N) for r_watch (..., 3, 3).

    ``directions``: an ElbowGrid or unit vectors (N, 3). ``tolerance_deg`` widens each cloud to
    the directions whose best in-range posture is within that geodesic angle (see module doc).
    """
    u = _directions_of(directions)
    r, lead = _rotations_of(r_watch)
    tol = _check_tolerance(tolerance_deg, "exact_cloud")
    out = np.zeros((r.shape[0], u.shape[0]), dtype=bool)
    if out.size == 0:
        return out.reshape(lead + (u.shape[0],))
    sb = _shoulder_branches(u)
    r_fo = r @ WATCH_FROM_FOREARM
    step = max(1, _CHUNK_PAIRS // max(1, u.shape[0]) // (8 if tol > 0 else 1))
    for s in range(0, r.shape[0], step):
        block = _exact_block(sb, r_fo[s:s + step])
        if tol > 0:
            block = _widened_block(sb, r_fo[s:s + step], block, math.radians(tol), TOLERANCE_SWEEPS)
        out[s:s + step] = block
    return out.reshape(lead + (u.shape[0],))



def cloud_distance_deg(directions, r_watch, max_deg: float) -> np.ndarray:
    """Angular distance from feasibility, degrees, (..., N) for r_watch (..., 3, 3): for each
    direction u, the geodesic angle between the observed watch orientation and the nearest
    in-range posture with its elbow along u that the tolerance search finds (0 on the exact
    cloud; an upper bound of the true distance elsewhere, see module doc), inf where it is
    farther than ``max_deg`` (not searched beyond). ``d <= t`` holds exactly on
    ``exact_cloud(directions, r_watch, t)`` for t = max_deg."""
    u = _directions_of(directions)
    r, lead = _rotations_of(r_watch)
    top = _check_tolerance(max_deg, "cloud_distance_deg")
    out = np.full((r.shape[0], u.shape[0]), np.inf)
    if out.size == 0:
        return out.reshape(lead + (u.shape[0],))
    sb = _shoulder_branches(u)
    r_fo = r @ WATCH_FROM_FOREARM
    step = max(1, _CHUNK_PAIRS // max(1, u.shape[0]) // (8 if top > 0 else 1))  # as exact_cloud
    for s in range(0, r.shape[0], step):
        block = _exact_block(sb, r_fo[s:s + step])
        if top > 0:
            out[s:s + step] = np.degrees(_distance_block(sb, r_fo[s:s + step], block,
                                                         math.radians(top), TOLERANCE_SWEEPS))
        else:
            out[s:s + step] = np.where(block, 0.0, np.inf)
    return out.reshape(lead + (u.shape[0],))


def soft_log_weight(distance_deg: np.ndarray, width_deg: float, tolerance_deg: float = 0.0,
                    cutoff_widths: float = 3.0) -> np.ndarray:
    """Log membership of a soft cloud: -0.5 ((d - tolerance) / width)^2 for d beyond the
    tolerance, 0 within it, -inf beyond tolerance + cutoff_widths * width (and everywhere
    outside the tolerance cloud at width 0, the hard cloud)."""
    d = np.asarray(distance_deg, dtype=float)
    excess = np.maximum(d - tolerance_deg, 0.0)
    if width_deg == 0:
        return np.where(excess == 0.0, 0.0, -np.inf)
    lw = -0.5 * np.square(excess / width_deg)
    return np.where(d <= tolerance_deg + cutoff_widths * width_deg, lw, -np.inf)


@dataclass(frozen=True)
class SoftCloud:
    """A soft point cloud per step: its support and the log membership on it."""

    mask: np.ndarray
    """(..., N) bool: the support (the cloud widened by tolerance + cutoff * width)."""
    log_weight: np.ndarray
    """(..., N) log membership, 0 within the tolerance, -inf exactly outside ``mask``."""


def soft_cloud(directions, r_watch, width_deg: float, tolerance_deg: float = 0.0,
               cutoff_widths: float = 3.0) -> SoftCloud:
    """Soft cloud: membership exp(-0.5 ((d - tolerance) / width)^2), d the angular distance from
    feasibility (``cloud_distance_deg``), truncated at tolerance + cutoff_widths * width.

    width_deg = 0 is the hard cloud: ``mask`` is ``exact_cloud(directions, r_watch,
    tolerance_deg)`` and the weight is 0 on it. For width_deg > 0 the mask equals
    ``exact_cloud(directions, r_watch, tolerance_deg + cutoff_widths * width_deg)``.
    """
    w = float(width_deg)
    if not (np.isfinite(w) and w >= 0):
        raise ConfigError("soft_cloud", "width_deg", f"{width_deg!r} is not >= 0",
                          "give the orientation source's expected error, degrees (0 = hard cloud)")
    c = float(cutoff_widths)
    if not (np.isfinite(c) and c > 0):
        raise ConfigError("soft_cloud", "cutoff_widths", f"{cutoff_widths!r} is not > 0",
                          "truncate the membership a few widths out (3 keeps weights >= 1.1%)")
    tol = _check_tolerance(tolerance_deg, "soft_cloud")
    if w == 0:
        mask = exact_cloud(directions, r_watch, tol)
        return SoftCloud(mask=mask, log_weight=np.where(mask, 0.0, -np.inf))
    d = cloud_distance_deg(directions, r_watch, _check_tolerance(tol + c * w, "soft_cloud"))
    lw = soft_log_weight(d, w, tol, c)
    return SoftCloud(mask=np.isfinite(d), log_weight=np.where(np.isfinite(d), lw, -np.inf))


# ---------------------------------------------------------------------------------------------
# Orientation quantisation and the lookup table (Algorithm 1)

_PSI = 1.533751168755204288118041  # root of psi^4 = psi + 4 (super-Fibonacci spiral)


def super_fibonacci_quaternions(n: int) -> np.ndarray:
    """(n, 4) quasi-uniform unit quaternions (Alexa, "Super-Fibonacci spirals", CVPR 2022)."""
    s = np.arange(n, dtype=float) + 0.5
    r = np.sqrt(s / n)
    big_r = np.sqrt(1.0 - s / n)
    alpha = 2.0 * np.pi * s / math.sqrt(2.0)
    beta = 2.0 * np.pi * s / _PSI
    return np.stack([r * np.sin(alpha), r * np.cos(alpha), big_r * np.sin(beta),
                     big_r * np.cos(beta)], axis=1)


def cells_for_quant(quant_deg: float) -> int:
    """Number of cells whose volume equals that of a geodesic ball of diameter quant_deg."""
    r = math.radians(quant_deg) / 2.0
    return max(1, math.ceil(math.pi / (r - math.sin(r))))


@dataclass(frozen=True, eq=False)
class OrientationQuantiser:
    """Bins rotations by their nearest of ``n_cells`` quasi-uniform cell centres."""

    quant_deg: float
    """Cell size: a cell has the volume of a geodesic ball of this diameter, degrees."""
    _centres: np.ndarray = field(init=False, repr=False)
    _tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self):
        if not (np.isfinite(self.quant_deg) and 2.0 <= self.quant_deg <= 90.0):
            raise ConfigError("OrientationQuantiser", "quant_deg", f"{self.quant_deg!r} is out of range",
                              "use 2-90 degrees (finer than 2 needs > 3 million cells)")
        q = super_fibonacci_quaternions(cells_for_quant(self.quant_deg))
        object.__setattr__(self, "_centres", q)
        # q and -q are one rotation: index both, map back modulo n.
        object.__setattr__(self, "_tree", cKDTree(np.concatenate([q, -q])))

    @property
    def n_cells(self) -> int:
        return self._centres.shape[0]

    @property
    def centres(self) -> np.ndarray:
        """(n_cells, 4) unit quaternions (x, y, z, w) of the cell centres."""
        return self._centres

    def centre_matrices(self) -> np.ndarray:
        return Rotation.from_quat(self._centres).as_matrix()

    def cells(self, r: np.ndarray, k: int = 1) -> np.ndarray:
        """Cell index of rotations r (M, 3, 3): (M,) for k = 1, else the k nearest cells (M, k)."""
        q = Rotation.from_matrix(r).as_quat()
        _, idx = self._tree.query(q, k=k)
        return np.asarray(idx) % self.n_cells

    def cells_within(self, r: np.ndarray, radius_deg: float) -> list[np.ndarray]:
        """Cells whose centre lies within radius_deg (geodesic) of each rotation, own cell included."""
        q = Rotation.from_matrix(r).as_quat()
        chord = 2.0 * math.sin(math.radians(radius_deg) / 4.0)  # |q - q'| = 2 sin(angle / 4)
        own = self.cells(r)
        near = self._tree.query_ball_point(q, chord + 1e-12)
        return [np.unique(np.concatenate([np.asarray(j, dtype=np.intp) % self.n_cells, [o]]))
                for j, o in zip(near, own)]

    def covering_radius_deg(self, rng: np.random.Generator, n_samples: int = 200_000) -> float:
        """Largest angle from a random rotation to its cell centre over n_samples (estimate)."""
        r = Rotation.random(n_samples, random_state=rng).as_matrix()
        centres = self.centre_matrices()[self.cells(r)]
        rel = np.einsum("nji,njk->nik", r, centres)
        cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max())


def angle_grid(angle_step_deg: float) -> list[np.ndarray]:
    """Per joint, the grid values lo, lo + step, ... <= hi, plus hi itself (degrees)."""
    out = []
    for lo, hi in RANGE_OF_MOTION_DEG:
        v = np.arange(lo, hi + 1e-9, angle_step_deg)
        if hi - v[-1] > 1e-9:
            v = np.append(v, hi)
        out.append(v)
    return out


@dataclass(frozen=True, eq=False)
class CloudLookupTable:
    """Algorithm 1: per orientation cell, the grid directions some grid posture puts the elbow at."""

    directions: np.ndarray
    """(N, 3) unit elbow directions the masks index."""
    angle_step_deg: float
    """Step of the five-angle enumeration grid, degrees."""
    quantiser: OrientationQuantiser
    """Orientation binning (cell size quant_deg)."""
    table: sparse.csr_matrix
    """(n_cells, N) bool: direction n occurs in cell c."""
    n_postures: int
    """Postures enumerated."""
    shoulder: str = "angles"
    """Where (t1, t2) come from: 'angles' (the angle grid, as in the paper) or 'grid'."""

    @classmethod
    def build(cls, directions, angle_step_deg: float = 10.0, quant_deg: float = 10.0,
              shoulder: str = "angles", chunk_postures: int = 200_000) -> "CloudLookupTable":
        """Enumerate postures and bin them (Algorithm 1).

        ``shoulder``: 'angles' (the paper) puts (t1, t2) on the angle grid too and snaps each
        elbow to its nearest grid direction; 'grid' takes (t1, t2) from every grid direction's
        in-range shoulder branches instead, so that every grid direction is enumerated (with
        the angle grid for t3, t4, t5 only). ``chunk_postures`` bounds the postures processed
        at once (~1 kB of temporaries each).
        """
        if not (np.isfinite(angle_step_deg) and 1.0 <= angle_step_deg <= 60.0):
            raise ConfigError("CloudLookupTable.build", "angle_step_deg",
                              f"{angle_step_deg!r} is out of range",
                              "use 1-60 degrees (5 degrees enumerates ~52 million postures)")
        if chunk_postures < 1:
            raise ConfigError("CloudLookupTable.build", "chunk_postures", f"{chunk_postures!r} < 1",
                              "use a positive chunk size")
        if shoulder not in ("angles", "grid"):
            raise ConfigError("CloudLookupTable.build", "shoulder", f"{shoulder!r} is unknown",
                              "use 'angles' (Algorithm 1 as in the paper) or 'grid'")
        u = _directions_of(directions)
        tree = directions._tree if isinstance(directions, ElbowGrid) else cKDTree(u)
        quantiser = _quantiser(float(quant_deg))
        axes = angle_grid(float(angle_step_deg))
        if shoulder == "angles":
            t12 = np.radians(np.stack(np.meshgrid(axes[0], axes[1], indexing="ij"), -1).reshape(-1, 2))
            _, g12 = tree.query(elbow_direction(t12[:, 0], t12[:, 1]))  # the elbow needs t1, t2 only
        else:
            t1, t2 = shoulder_angles_from_direction(u)
            slack = math.radians(ANGLE_SLACK_DEG)
            ok = _in(t1, 0, slack) & _in(t2, 1, slack)
            n_idx, branch = np.nonzero(ok)
            t12 = np.stack([t1[n_idx, branch], t2[n_idx, branch]], axis=1)
            g12 = n_idx
        tail = np.radians(np.stack(np.meshgrid(*axes[2:], indexing="ij"), -1).reshape(-1, 3))
        r_tail = rot_z(-tail[:, 0]) @ rot_y(-tail[:, 1]) @ rot_z(-tail[:, 2]) @ WATCH_FROM_FOREARM
        per_chunk = max(1, chunk_postures // len(tail))
        keys = []
        for s in range(0, len(t12), per_chunk):
            r12 = rot_y(-t12[s:s + per_chunk, 0]) @ rot_x(t12[s:s + per_chunk, 1])
            r_watch = (r12[:, None] @ r_tail[None]).reshape(-1, 3, 3)
            cell = quantiser.cells(r_watch).astype(np.int64)
            g = np.repeat(g12[s:s + per_chunk], len(tail))
            keys.append(np.unique(cell * u.shape[0] + g))
        keys = np.unique(np.concatenate(keys))
        rows, cols = np.divmod(keys, u.shape[0])
        table = sparse.csr_matrix((np.ones(keys.size, dtype=bool), (rows, cols)),
                                  shape=(quantiser.n_cells, u.shape[0]))
        return cls(directions=u, angle_step_deg=float(angle_step_deg), quantiser=quantiser,
                   table=table, n_postures=len(t12) * len(tail), shoulder=shoulder)

    @property
    def quant_deg(self) -> float:
        return self.quantiser.quant_deg

    def query(self, r_watch, neighbour_bins: int = 0, tolerance_deg: float = 0.0) -> np.ndarray:
        """Cloud masks (..., N) for r_watch (..., 3, 3).

        ``neighbour_bins``: also take the union over this many next-nearest cells. ``tolerance_deg``:
        also every cell whose centre lies within that angle of the query.
        """
        r, lead = _rotations_of(r_watch)
        tol = _check_tolerance(tolerance_deg, "CloudLookupTable.query")
        if neighbour_bins < 0:
            raise ConfigError("CloudLookupTable.query", "neighbour_bins", f"{neighbour_bins!r} < 0",
                              "use 0 (own cell only) or more")
        cells = self.quantiser.cells(r, k=1 + neighbour_bins).reshape(r.shape[0], -1)
        if tol > 0:
            near = self.quantiser.cells_within(r, tol)
            cells = [np.union1d(c, w) for c, w in zip(cells, near)]
        else:
            cells = list(cells)
        # Union of the selected rows as one sparse product: S (M x cells) @ table (cells x N).
        rows = np.repeat(np.arange(len(cells)), [len(c) for c in cells])
        cols = np.concatenate(cells) if cells else np.zeros(0, dtype=np.intp)
        pick = sparse.csr_matrix((np.ones(rows.size, dtype=np.int32), (rows, cols)),
                                 shape=(len(cells), self.quantiser.n_cells))
        out = (pick @ self.table.astype(np.int32)).toarray() > 0
        return out.reshape(lead + (self.directions.shape[0],))


@lru_cache(maxsize=4)
def lookup_table_for(grid: ElbowGrid, angle_step_deg: float = 10.0, quant_deg: float = 10.0,
                     shoulder: str = "angles") -> CloudLookupTable:
    """CloudLookupTable.build, cached per (grid, knobs) in this process: a build takes seconds
    to a minute (see docs/point_clouds.md), so estimators share one table."""
    return CloudLookupTable.build(grid, angle_step_deg, quant_deg, shoulder=shoulder)


@lru_cache(maxsize=8)
def _quantiser(quant_deg: float) -> OrientationQuantiser:
    return OrientationQuantiser(quant_deg)


def cloud_masks(directions, r_watch_seq, method: str = "exact", tolerance_deg: float = 0.0,
                table: CloudLookupTable | None = None) -> np.ndarray:
    """Masks (..., N) by ``method`` 'exact' (exact_cloud) or 'lookup' (``table`` required)."""
    if method == "exact":
        return exact_cloud(directions, r_watch_seq, tolerance_deg)
    if method == "lookup":
        if table is None:
            raise ConfigError("cloud_masks", "table", "method 'lookup' needs a CloudLookupTable",
                              "build one with CloudLookupTable.build(grid)")
        if not np.array_equal(table.directions, _directions_of(directions)):
            raise ConfigError("cloud_masks", "table", "the table was built for other directions",
                              "build the table with the same grid")
        return table.query(r_watch_seq, tolerance_deg=tolerance_deg)
    raise ConfigError("cloud_masks", "method", f"{method!r} is unknown", "use 'exact' or 'lookup'")


def inverse_postures(u: np.ndarray, r_watch: np.ndarray) -> np.ndarray:
    """All four (shoulder x ZYZ) joint-angle vectors, degrees, putting the elbow along u (..., 3)
    with watch orientation r_watch (..., 3, 3) -> (..., 4, 5), each angle wrapped into
    [lo - ANGLE_SLACK_DEG, lo - ANGLE_SLACK_DEG + 360) of its range. Rows: (shoulder 0, zyz 1), (0, 2), (1, 1), (1, 2).

    The readable form of what exact_cloud vectorises. At gimbal lock (t4 = 0) t3 + t5 is split
    as described in the code; at t4 = 180 the same split is used (out of range anyway). At the
    shoulder pole the split of t1 / t3 is whatever shoulder_angles_from_direction gives, so a
    pole posture may look out of range here although exact_cloud (which frees t3) keeps it.
    """
    u = np.asarray(u, dtype=float)
    r_fo = np.asarray(r_watch, dtype=float) @ WATCH_FROM_FOREARM
    t1, t2 = shoulder_angles_from_direction(u)  # (..., 2)
    r12 = rot_y(-t1) @ rot_x(t2)  # (..., 2, 3, 3)
    m = np.swapaxes(r12, -1, -2) @ r_fo[..., None, :, :]
    # atan2 of (sin, cos) keeps t4 accurate near 0, where arccos loses half the digits.
    t4 = np.arctan2(np.hypot(m[..., 0, 2], m[..., 1, 2]), m[..., 2, 2])
    t3 = -np.arctan2(-m[..., 1, 2], -m[..., 0, 2])
    t5 = -np.arctan2(-m[..., 2, 1], m[..., 2, 0])
    # Near t4 = 0 the atan2 of (~sin t4)-long vectors loses digits and t3 + t5, which is what
    # the orientation depends on there, would err by ~1e-16 / sin t4. The sum is exact from
    # M00 + M11 = (1 + cos t4) cos(t3 + t5), M10 - M01 = -(1 + cos t4) sin(t3 + t5), so for
    # t4 < 90 degrees t5 is taken as (that sum) - t3.
    total = -np.arctan2(m[..., 1, 0] - m[..., 0, 1], m[..., 0, 0] + m[..., 1, 1])  # t3 + t5
    t5 = np.where(m[..., 2, 2] > 0, total - t3, t5)
    # Gimbal lock (t4 = 0, M = Rz(-(t3 + t5))): split the sum, wrapped into [-30, 330), as
    # t3 = min(sum, 120), t5 = sum - t3, which is in range whenever any split is.
    lock = np.sin(t4) < GIMBAL_SIN
    if np.any(lock):
        lo = _LO[2] + _LO[4]
        s = lo + np.mod(total - lo, 2 * np.pi)
        t3 = np.where(lock, np.minimum(s, _HI[2]), t3)
        t5 = np.where(lock, s - np.minimum(s, _HI[2]), t5)
    t1, t2 = np.broadcast_to(t1, t3.shape), np.broadcast_to(t2, t3.shape)
    zyz1 = np.stack([t1, t2, t3, t4, t5], axis=-1)
    zyz2 = np.stack([t1, t2, t3 + np.pi, -t4, t5 + np.pi], axis=-1)
    out = np.stack([zyz1, zyz2], axis=-2).reshape(t3.shape[:-1] + (4, 5))
    deg = np.degrees(out)
    for k in range(5):
        # Wrap from just below lo so that -1e-15 stays -1e-15 rather than becoming 360.
        deg[..., k] = wrap_into_range(deg[..., k], RANGE_OF_MOTION_DEG[k, 0] - ANGLE_SLACK_DEG,
                                      RANGE_OF_MOTION_DEG[k, 1])
    return deg
