"""Particle filter over the elbow on the upper-arm sphere (issue 4; the paper's section 4 mentions
particle filtering as the alternative it tried).

State per particle: elbow position p (TCS, m, on the sphere of radius l_u) and velocity v, kept
in the discrete form v_k = (p_k - p_{k-1}) / dt so that the acceleration the filter scores is the
same second difference the HMM scores (docs/conventions.md sec. 5). One step k-1 -> k:

1. propagate by the observed elbow acceleration (eq. 13) plus process noise,
   p' = p + v dt + (a_obs[k-1] + eps) dt^2,  eps ~ N(0, process_noise^2 I);
2. keep it on the sphere: p' <- l_u p' / |p'|, and v' = (p' - p) / dt, its speed capped at v_max;
3. weight by the acceleration likelihood of the realised (projected) second difference,
   N((p' - 2 p + p_prev) / dt^2 ; a_obs[k-1], sigma_accel^2), and by soft point-cloud membership:
   1 if the particle's nearest grid point (found on a fine raster, see direction_raster) is in step k's cloud (the shared exact/lookup clouds of
   hmm_pipeline.CloudKnobs, with their tolerance), ``outside_weight`` otherwise; with a soft
   cloud (``cloud_softness_deg`` > 0) the cloud is its support and a particle inside it takes
   the membership of its grid point instead of 1 (point_cloud.soft_cloud);
4. estimate = the weighted mean of the particles (the elbow; wrist = elbow + forearm vector);
5. resample when the effective sample size falls below ``ess_threshold`` * particles.

Step 0 draws the particles from step 0's cloud, weighted by the posture prior if one is set.
The proposal (step 1) is not the prior of the weighting (step 3): the weights are a heuristic
score, not an exact importance ratio, as in most tracking particle filters.

Randomness. filterpy's resampling functions draw from numpy's GLOBAL random state. We do not
call them in the filter: ``resample_indices`` re-implements the four filterpy schemes
(systematic, stratified, residual, multinomial) vectorised, as functions of uniform draws that
come from the rng passed to ``estimate``; tests/unit/test_particle_filter.py checks index for
index that they equal filterpy's functions fed the same draws (by seeding the global state and
drawing the same uniforms). The vectorised forms are also faster than filterpy's Python loops.

Posterior (docs/scoring.md): the weighted particles of each step (before resampling), thinned to
``posterior_support`` points by deterministic systematic sampling (no draw from the rng, so the
point estimates are those of a run without a posterior).

Online and causal: step k uses a_obs[k-1] (which needs data up to t_k) and the cloud at t_k.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar

import numpy as np

from numba import njit

from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.hmm.pipeline import CloudKnobs
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.types import PosteriorBuilder, Trace, check_support_knob

RESAMPLING_SCHEMES = ("systematic", "stratified", "residual", "multinomial")


# ---------------------------------------------------------------------------------------------
# Resampling: filterpy.monte_carlo's schemes as functions of explicit uniform draws.

def resampling_draws(scheme: str, n: int, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The uniform draws filterpy's ``scheme`` would take from the global state, from rng instead."""
    if scheme == "systematic":
        return rng.random(1)
    if scheme in ("stratified", "multinomial"):
        return rng.random(n)
    if scheme == "residual":
        k = int(np.floor(n * np.asarray(weights)).astype(int).sum())
        return rng.random(n - k)
    raise ValueError(f"unknown resampling scheme {scheme!r}")


def resample_indices(scheme: str, weights: np.ndarray, draws: np.ndarray) -> np.ndarray:
    """Indices (N,) of filterpy.monte_carlo.<scheme>_resample(weights) given its uniform draws.

    systematic/stratified: filterpy walks positions (u + i) / N against the cumulative sum and
    takes the first j with position < cumsum[j], which is searchsorted(side='right'); the clip
    guards round-off where cumsum[-1] < 1 (filterpy would index past the end there).
    """
    w = np.asarray(weights, dtype=float)
    n = w.shape[0]
    cumsum = np.cumsum(w)
    if scheme in ("systematic", "stratified"):
        u = draws[0] if scheme == "systematic" else draws
        positions = (u + np.arange(n)) / n
        return np.minimum(np.searchsorted(cumsum, positions, side="right"), n - 1)
    if scheme == "multinomial":
        cumsum[-1] = 1.0
        return np.searchsorted(cumsum, draws)
    if scheme == "residual":
        copies = np.floor(n * w).astype(int)
        head = np.repeat(np.arange(n), copies)
        if head.size >= n:  # the weights were exact multiples of 1/N: nothing left to draw
            return head[:n].astype(np.intp)
        residual = w - copies  # filterpy subtracts the integer copies from the weights, as here
        residual = residual / residual.sum()
        cs = np.cumsum(residual)
        cs[-1] = 1.0
        return np.concatenate([head, np.searchsorted(cs, draws)]).astype(np.intp)
    raise ValueError(f"unknown resampling scheme {scheme!r}")


def resample(scheme: str, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Resampling indices with all randomness from rng."""
    return resample_indices(scheme, weights, resampling_draws(scheme, len(weights), weights, rng))


def effective_sample_size(weights: np.ndarray) -> float:
    """1 / sum w^2 for normalised weights."""
    return float(1.0 / np.sum(np.square(weights)))


def normalise_log_weights(logw: np.ndarray) -> np.ndarray:
    m = np.max(logw)
    w = np.exp(logw - m)
    return w / w.sum()


# ---------------------------------------------------------------------------------------------
# Nearest grid point of many directions, fast: a KD-tree query of every particle each step was
# most of the filter's time; a polar/azimuth raster of the nearest grid index answers it several
# times faster (measured in docs/estimators.md, *Particle filter*). The raster cell's centre stands for every direction in the cell, so
# a direction within half a cell (RASTER_DEG / 2) of a Voronoi boundary may get the neighbouring
# grid point: negligible against grid spacings of several degrees.

RASTER_DEG = 0.5


@lru_cache(maxsize=8)
def direction_raster(grid) -> tuple[np.ndarray, np.ndarray]:
    """(nearest grid index, chord distance to it) for the centres of a RASTER_DEG polar/azimuth
    raster, each (n_polar, n_azimuth). Cached per grid object (grids are cached themselves)."""
    n_pol, n_az = int(round(180 / RASTER_DEG)), int(round(360 / RASTER_DEG))
    pol = np.radians((np.arange(n_pol) + 0.5) * RASTER_DEG)
    az = np.radians((np.arange(n_az) + 0.5) * RASTER_DEG)
    sp = np.sin(pol)[:, None]
    dirs = np.stack([sp * np.cos(az)[None], sp * np.sin(az)[None],
                     np.broadcast_to(np.cos(pol)[:, None], (n_pol, n_az))], axis=-1)
    idx = grid.nearest(dirs.reshape(-1, 3))
    dist = np.linalg.norm(dirs.reshape(-1, 3) - grid.directions[idx], axis=1)
    return idx.reshape(n_pol, n_az), dist.reshape(n_pol, n_az)


def raster_lookup(raster: tuple[np.ndarray, np.ndarray], u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest grid index and (approximate) chord distance for unit directions u (P, 3)."""
    idx, dist = raster
    n_pol, n_az = idx.shape
    i = np.minimum((np.arccos(np.clip(u[:, 2], -1, 1)) * (n_pol / np.pi)).astype(np.intp), n_pol - 1)
    j = np.minimum((np.mod(np.arctan2(u[:, 1], u[:, 0]), 2 * np.pi) * (n_az / (2 * np.pi))).astype(np.intp),
                   n_az - 1)
    return idx[i, j], dist[i, j]


# ---------------------------------------------------------------------------------------------
# One propagation + weighting step (steps 1-3 of the module doc), as a plain numpy reference and
# a compiled twin (tests check they agree); the noise eps is drawn by the caller from the rng.

def propagate_weigh_numpy(p, v, a, have_a, eps, dt, radius, v_max, sigma, r_idx, r_dist, mask,
                          use_mask, max_chord, log_out, log_in=None):
    """(p', v', dlogw) for particles p, v (P, 3), observed accel a (3,), noise eps (P, 3).

    ``log_in`` (N,): the log weight of a particle whose grid point n is in the mask (a soft
    cloud's membership), or None for 0."""
    p_new = p + v * dt + (a + eps) * dt**2
    p_new = p_new * (radius / np.linalg.norm(p_new, axis=1, keepdims=True))
    realised = (p_new - p - v * dt) / dt**2  # = (p' - 2 p + p_prev) / dt^2
    v_new = (p_new - p) / dt
    speed = np.linalg.norm(v_new, axis=1, keepdims=True)
    v_new = v_new * np.minimum(1.0, v_max / np.maximum(speed, 1e-12))
    dlogw = np.zeros(p.shape[0])
    if have_a:
        r = realised - a
        dlogw -= np.einsum("ij,ij->i", r, r) / (2 * sigma**2)
    if use_mask:
        idx, dist = raster_lookup((r_idx, r_dist), p_new / radius)
        dlogw += np.where(mask[idx] & (dist <= max_chord), 0.0 if log_in is None else log_in[idx],
                          log_out)
    return p_new, v_new, dlogw


@njit(cache=True)
def propagate_weigh_numba(p, v, a, have_a, eps, dt, radius, v_max, sigma, r_idx, r_dist, mask,
                          use_mask, max_chord, log_out, log_in=None):
    """Compiled twin of propagate_weigh_numpy (same arguments, same results)."""
    n = p.shape[0]
    n_pol, n_az = r_idx.shape
    p_new = np.empty_like(p)
    v_new = np.empty_like(v)
    dlogw = np.zeros(n)
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    for i in range(n):
        q = np.empty(3)
        for j in range(3):
            q[j] = p[i, j] + v[i, j] * dt + (a[j] + eps[i, j]) * dt * dt
        scale = radius / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
        sp = 0.0
        rr = 0.0
        for j in range(3):
            q[j] *= scale
            p_new[i, j] = q[j]
            vj = (q[j] - p[i, j]) / dt
            v_new[i, j] = vj
            sp += vj * vj
            res = (q[j] - p[i, j] - v[i, j] * dt) / (dt * dt) - a[j]
            rr += res * res
        speed = np.sqrt(sp)
        cap = min(1.0, v_max / max(speed, 1e-12))
        for j in range(3):
            v_new[i, j] *= cap
        if have_a:
            dlogw[i] -= rr * inv2s2
        if use_mask:
            uz = min(1.0, max(-1.0, q[2] / radius))
            ii = min(int(np.arccos(uz) * (n_pol / np.pi)), n_pol - 1)
            az = np.arctan2(q[1], q[0]) % (2 * np.pi)
            jj = min(int(az * (n_az / (2 * np.pi))), n_az - 1)
            g = r_idx[ii, jj]
            if not (mask[g] and r_dist[ii, jj] <= max_chord):
                dlogw[i] += log_out
            elif log_in is not None:
                dlogw[i] += log_in[g]
    return p_new, v_new, dlogw


# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PfKnobs:
    """Knobs shared by the particle filters."""

    particles: int = 1000
    """Number of particles."""
    resampling: str = "systematic"
    """Resampling scheme: systematic, stratified, residual or multinomial (filterpy's four)."""
    ess_threshold: float = 0.5
    """Resample when the effective sample size is below this fraction of the particles (1: always)."""
    sigma_accel: float = 1.0
    """Std of the acceleration likelihood, m/s^2 (the HMM's default, see hmm_pipeline)."""
    v_max: float = 4.0
    """Largest elbow speed, m/s; faster particles are slowed to it."""
    posterior_support: int = 256
    """Particles kept per step in the posterior (systematic thinning of the weighted cloud); 0:
    none. 256 float32 points cost 4 kB per step, under 4 MB for a 3-minute trace at 5 Hz."""

    def _check_pf(self) -> None:
        self._require("particles", isinstance(self.particles, int) and 10 <= self.particles <= 10**6,
                      "an integer in [10, 1e6]")
        self._require("resampling", self.resampling in RESAMPLING_SCHEMES,
                      f"one of {', '.join(RESAMPLING_SCHEMES)}")
        self._require("ess_threshold", 0.0 < self.ess_threshold <= 1.0, "a number in (0, 1]")
        self._require("sigma_accel", np.isfinite(self.sigma_accel) and self.sigma_accel > 0, "> 0 m/s^2")
        self._require("v_max", np.isfinite(self.v_max) and self.v_max > 0, "> 0 m/s")
        check_support_knob(self)


class _SpherePfState(OnlineState):
    def __init__(self, est: "ParticleFilter", trace: Trace, rng: np.random.Generator, resampler=None):
        self.est, self.rng = est, rng
        self.resample = resample if resampler is None else resampler  # (scheme, weights, rng) -> indices
        grid = est.grid_for(trace)
        obs = est.observations(trace)
        self.grid, self.obs = grid, obs
        self.masks, self.soft = est.soft_clouds(grid, obs)  # soft: (T, N) log membership or None
        self.raster = direction_raster(grid)
        self.radius = trace.arm.upper_arm
        self.dt = obs.dt
        # A particle counts as "on the grid" within 1.5 nearest-neighbour spacings (chord).
        self.max_chord = 2 * np.sin(np.radians(1.5 * grid.spacing_deg) / 2)
        self.log_out = np.log(est.outside_weight)
        self.info = {"resamples": 0, "empty_steps": 0, "min_ess": float(est.particles)}
        self.ess = []
        self.post = (PosteriorBuilder(len(obs.forearm), est.posterior_support, "systematic")
                     if est.posterior_support else None)
        self.bandwidth_m = est.grid_spacing_cm / 100.0

    def _membership(self, p: np.ndarray, k: int) -> np.ndarray:
        mask = self.masks[k]
        if not mask.any():
            self.info["empty_steps"] += 1
            return np.zeros(p.shape[0])
        idx, dist = raster_lookup(self.raster, p / self.radius)
        inside = mask[idx] & (dist <= self.max_chord)
        return np.where(inside, 0.0 if self.soft is None else self.soft[k][idx], self.log_out)

    def _init(self):
        est, rng = self.est, self.rng
        n = est.particles
        mask = self.masks[0] if self.masks[0].any() else np.ones(self.grid.n, bool)
        w = mask.astype(float)
        lp = est.log_prior(self.grid)
        if lp is not None:
            w = w * np.exp(lp - lp[mask].max())
        idx = rng.choice(self.grid.n, size=n, p=w / w.sum())
        # Jitter within a grid cell so that the particles are not stacked on grid points.
        u = self.grid.directions[idx] + rng.normal(0, np.radians(self.grid.spacing_deg) / 2, (n, 3))
        self.p = self.radius * u / np.linalg.norm(u, axis=1, keepdims=True)
        self.v = np.zeros((n, 3))
        self.logw = np.zeros(n)

    def step(self, k: int):
        est = self.est
        if k == 0:
            self._init()
        else:
            a = np.array(self.obs.elbow_accel[k - 1])
            have_a = bool(np.all(np.isfinite(a)))
            a = a if have_a else np.zeros(3)
            eps = self.rng.normal(0.0, est.process_noise, self.p.shape)
            mask = self.masks[k]
            use_mask = bool(mask.any())
            if not use_mask:
                self.info["empty_steps"] += 1
            self.p, self.v, dlogw = propagate_weigh_numba(
                self.p, self.v, a, have_a, eps, self.dt, self.radius, est.v_max, est.sigma_accel,
                self.raster[0], self.raster[1], mask, use_mask, self.max_chord, self.log_out,
                None if self.soft is None else self.soft[k])
            self.logw += dlogw
        if k == 0:
            self.logw += self._membership(self.p, 0)
        w = normalise_log_weights(self.logw)
        elbow = w @ self.p
        if self.post is not None:
            self.post.set(k, self.p, w)
        ess = effective_sample_size(w)
        self.info["min_ess"] = min(self.info["min_ess"], ess)
        self.ess.append(ess)
        if ess < est.ess_threshold * est.particles:
            idx = self.resample(est.resampling, w, self.rng)
            self.p, self.v = self.p[idx], self.v[idx]
            self.logw = np.zeros(est.particles)
            self.info["resamples"] += 1
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return [(k, elbow, elbow + self.obs.forearm[k])]

    def flush(self):
        self.info["mean_ess"] = float(np.mean(self.ess)) if self.ess else float("nan")
        return []

    def posterior(self):
        if self.post is None:
            return None
        return self.post.build("particles", self.bandwidth_m, forearm=self.obs.forearm)


@dataclass(frozen=True)
class ParticleFilter(PfKnobs, CloudKnobs, OnlineEstimator):
    """Elbow-on-the-sphere particle filter (position and velocity), zero latency."""

    name: ClassVar[str] = "particle_filter"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test

    process_noise: float = 1.0
    """Std of the acceleration noise added in the propagation, m/s^2 per axis."""
    outside_weight: float = 0.05
    """Likelihood factor of a particle outside the step's point cloud (soft membership; 1: ignore
    the cloud, tiny: a hard cloud)."""

    def __post_init__(self):
        CloudKnobs.__post_init__(self)
        self._check_pf()
        self._require("process_noise", np.isfinite(self.process_noise) and self.process_noise >= 0,
                      ">= 0 m/s^2")
        self._require("outside_weight", 0.0 < self.outside_weight <= 1.0, "a number in (0, 1]")

    def output_times(self, trace: Trace) -> np.ndarray:
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator, resampler=None) -> _SpherePfState:
        """``resampler(scheme, weights, rng) -> indices`` replaces ``resample`` (benchmarks only)."""
        return _SpherePfState(self, trace, rng, resampler)
