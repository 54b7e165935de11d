"""The elbow grid: quasi-uniform directions on the sphere the elbow can reach (docs/conventions.md sec. 4).

Construction. A Fibonacci (golden-angle) lattice of ``n_sphere`` points covers the whole unit
sphere almost uniformly. A hexagonal lattice of spacing d has (sqrt(3)/2) d^2 of area per point;
the Fibonacci lattice's mean nearest-neighbour distance is 0.891 of that hexagonal spacing at
every size from 100 to 100,000 points (measured; its cells are slightly irregular). So
``n_sphere = round(0.891^2 * 4 pi / ((sqrt(3)/2) d^2))`` makes the mean nearest-neighbour angle
d (the tests check it to 3%). The grid keeps only the
directions that some (theta1, theta2) inside the range of motion reaches (eq. 1), because the
other directions can never hold the elbow.

Spacing knob. The spacing is given either in degrees of arc, or in centimetres of chord on the
sphere of radius ``upper_arm_m`` (the distance between neighbouring elbow points): the two are
related by ``spacing_deg = degrees(2 asin(spacing_cm / 200 / upper_arm_m))``. 3 degrees at a
30 cm upper arm is 1.57 cm and about 2,400 reachable points; 5 cm at 30 cm is 9.6 degrees and
about 230 points.

Grids are deterministic and cached per spacing (``functools.lru_cache``): callers share one
read-only array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, shoulder_angles_from_direction, wrap_into_range
from armtrak_bench.errors import ConfigError

# Finer than this the grid has > 4 million points and nothing downstream can use it.
MIN_SPACING_DEG = 0.1
MAX_SPACING_DEG = 45.0

# Mean nearest-neighbour distance of the Fibonacci lattice / hexagonal spacing of equal density
# (measured: 0.8913 +- 0.0007 for 476 to 100,000 points).
FIBONACCI_NN_RATIO = 0.891


@dataclass(frozen=True, eq=False)
class ElbowGrid:
    """Unit elbow directions (TCS) reachable within the range of motion."""

    directions: np.ndarray
    """(N, 3) unit vectors, read-only; the elbow of a user is ``upper_arm_m * directions``."""
    spacing_deg: float
    """Target mean nearest-neighbour angle between directions, degrees."""
    n_sphere: int
    """Number of lattice points on the whole sphere before the reachability cut: a cloud of k
    points covers k / n_sphere of the sphere."""
    _tree: cKDTree = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        d = np.asarray(self.directions, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] == 0:
            raise ConfigError("ElbowGrid", "directions", f"shape {d.shape} is not (N, 3) with N > 0",
                              "build grids with make_elbow_grid")
        if not np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-9):
            raise ConfigError("ElbowGrid", "directions", "rows are not unit vectors",
                              "normalise the directions")
        if not (MIN_SPACING_DEG <= self.spacing_deg <= MAX_SPACING_DEG):
            raise ConfigError("ElbowGrid", "spacing_deg", f"{self.spacing_deg!r} is out of range",
                              f"use {MIN_SPACING_DEG}-{MAX_SPACING_DEG} degrees")
        if self.n_sphere < d.shape[0]:
            raise ConfigError("ElbowGrid", "n_sphere", f"{self.n_sphere} < N = {d.shape[0]}",
                              "give the lattice size on the whole sphere")
        d = d.copy()
        d.flags.writeable = False
        object.__setattr__(self, "directions", d)
        object.__setattr__(self, "_tree", cKDTree(d))

    @property
    def n(self) -> int:
        return self.directions.shape[0]

    def points(self, upper_arm_m: float) -> np.ndarray:
        """(N, 3) elbow positions in TCS, metres, for an upper arm of ``upper_arm_m``."""
        if not (np.isfinite(upper_arm_m) and upper_arm_m > 0):
            raise ConfigError("ElbowGrid.points", "upper_arm_m", f"{upper_arm_m!r} is not > 0",
                              "give the upper-arm length in metres")
        return upper_arm_m * self.directions

    def nearest(self, u: np.ndarray) -> np.ndarray:
        """Index of the grid direction nearest to each direction u (..., 3) -> (...,) int."""
        u = np.asarray(u, dtype=float)
        _, idx = self._tree.query(u.reshape(-1, 3))
        return idx.reshape(u.shape[:-1])

    def neighbours(self, radius_deg: float) -> list[np.ndarray]:
        """For each grid index, the sorted indices within ``radius_deg`` of arc (itself included)."""
        chord = 2.0 * math.sin(math.radians(min(radius_deg, 180.0)) / 2.0)
        return [np.asarray(sorted(j), dtype=np.intp)
                for j in self._tree.query_ball_point(self.directions, chord + 1e-12)]

    def dilate(self, mask: np.ndarray, radius_deg: float) -> np.ndarray:
        """Widen boolean masks (..., N): a point is set if any grid point within radius_deg is."""
        mask = np.asarray(mask, dtype=bool)
        pairs = self._tree.query_pairs(2.0 * math.sin(math.radians(radius_deg) / 2.0) + 1e-12,
                                       output_type="ndarray")
        out = mask.copy()
        if len(pairs):
            out[..., pairs[:, 0]] |= mask[..., pairs[:, 1]]
            out[..., pairs[:, 1]] |= mask[..., pairs[:, 0]]
        return out


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) golden-angle lattice on the unit sphere (equal-area in z, offset by half a step)."""
    i = np.arange(n, dtype=float) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def lattice_size_for_spacing(spacing_deg: float) -> int:
    """Points on the whole sphere whose hexagonal-lattice spacing is ``spacing_deg``."""
    d = math.radians(spacing_deg)
    return max(1, round(FIBONACCI_NN_RATIO**2 * 4.0 * math.pi / (math.sqrt(3.0) / 2.0 * d * d)))


def reachable(u: np.ndarray, margin_deg: float = 1e-9) -> np.ndarray:
    """True where some (theta1, theta2) in the range of motion puts the elbow along u (..., 3)."""
    t1, t2 = shoulder_angles_from_direction(u)
    (lo1, hi1), (lo2, hi2) = RANGE_OF_MOTION_DEG[0], RANGE_OF_MOTION_DEG[1]
    a1 = wrap_into_range(np.degrees(t1), lo1 - margin_deg, hi1)
    a2 = wrap_into_range(np.degrees(t2), lo2 - margin_deg, hi2)
    return np.any((a1 <= hi1 + margin_deg) & (a2 <= hi2 + margin_deg), axis=-1)


def spacing_cm_to_deg(spacing_cm: float, upper_arm_m: float) -> float:
    """Chord length on the elbow sphere (cm) -> arc angle (degrees)."""
    half = spacing_cm / 100.0 / (2.0 * upper_arm_m)
    if not 0.0 < half <= 1.0:
        raise ConfigError("make_elbow_grid", "spacing_cm",
                          f"{spacing_cm!r} cm is not a chord of a sphere of radius {upper_arm_m} m",
                          "use a positive spacing smaller than the upper-arm diameter")
    return math.degrees(2.0 * math.asin(half))


def make_elbow_grid(spacing_cm: float | None = None, spacing_deg: float | None = None,
                    upper_arm_m: float = 0.30) -> ElbowGrid:
    """The reachable elbow grid for a spacing given in cm (chord at ``upper_arm_m``) or degrees.

    Exactly one of ``spacing_cm`` and ``spacing_deg`` must be given.
    """
    if (spacing_cm is None) == (spacing_deg is None):
        raise ConfigError("make_elbow_grid", "spacing_cm/spacing_deg",
                          "give exactly one of them", "e.g. spacing_deg=3 or spacing_cm=2")
    if spacing_deg is None:
        if not (np.isfinite(upper_arm_m) and upper_arm_m > 0):
            raise ConfigError("make_elbow_grid", "upper_arm_m", f"{upper_arm_m!r} is not > 0",
                              "give the upper-arm length in metres")
        spacing_deg = spacing_cm_to_deg(float(spacing_cm), float(upper_arm_m))
    spacing_deg = float(spacing_deg)
    if not (MIN_SPACING_DEG <= spacing_deg <= MAX_SPACING_DEG):
        raise ConfigError("make_elbow_grid", "spacing_deg", f"{spacing_deg!r} degrees is out of range",
                          f"use {MIN_SPACING_DEG}-{MAX_SPACING_DEG} degrees (or the cm equivalent)")
    # Round so that 3 and 3.0000000001 share one cache entry.
    return _grid_for_spacing(round(spacing_deg, 9))


@lru_cache(maxsize=32)
def _grid_for_spacing(spacing_deg: float) -> ElbowGrid:
    n_sphere = lattice_size_for_spacing(spacing_deg)
    lattice = fibonacci_sphere(n_sphere)
    return ElbowGrid(directions=lattice[reachable(lattice)], spacing_deg=spacing_deg,
                     n_sphere=n_sphere)
