"""The shared front end of the cloud-based estimators (averaging, the HMM/Viterbi family).

Two knob sets, meant to be inherited by estimator dataclasses so that every knob is flat on the
command line (``estimator.grid_spacing_cm=2``):

- ``CloudKnobs``: the elbow grid, the step rate, how point clouds are computed, an optional
  posture prior. Used by ``averaging``.
- ``HmmKnobs(CloudKnobs)``: adds the HMM's motion model (v_max, sigma_accel), the prior's weight
  and the memory budget. Used by ``viterbi`` and the fixed-lag / beam / smoother estimators.

Per trace: the grid is built for the user's upper arm (spacing is a chord in cm on that sphere),
the observations at the HMM rate come from ``observation.step_observations``, the allowed set at
each step is the point cloud of the watch orientation there, and ``build_problem`` packs them into
an ``hmm.HmmProblem`` after ``hmm.check_memory`` has accepted the lattice size.

Choice of sigma_accel (default 0.7 m/s^2). It is the per-axis standard deviation of the residual
between a grid path's second difference and the observation. Budget at the defaults (4 cm grid,
dt = 0.2 s): snapping the elbow to the grid moves each point by about spacing / sqrt(12) = 1.2 cm
per tangent axis, and c - 2b + a combines three such errors with weights 1, 2, 1, so snapping
alone gives sqrt(6) * 1.2 cm / dt^2 = 0.7 m/s^2; a watch accelerometer's offset of tens of mg
adds 0.1-0.5 m/s^2; an orientation error of 2-3 degrees misplaces gravity by 0.3-0.5 m/s^2;
white accelerometer noise (about 180 ug/sqrt(Hz)) averaged by the kernel is only ~3e-3 m/s^2.
Measured on sim_quick's free-form traces (oracle orientation, 0 or 3 degrees of noise): the
residual of the true elbow path is 0.20-0.37 m/s^2 per axis, that of the true path snapped to
the 4 cm grid 0.63-0.70 (0.37-0.48 at 2 cm). With a flat prior (prior_weight = 0) the Viterbi
path does not depend on sigma at all (it scales every path's score alike); it sets the prior's
relative weight and the spread of posterior (smoother) estimators. At finer grids a smaller
sigma is more faithful.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numpy as np

from armtrak_bench.errors import ConfigError, DataError, MemoryBudgetError
from armtrak_bench.hmm.problem import HmmProblem, check_memory, format_bytes, make_problem
from armtrak_bench.hmm.observation import StepObservations, step_observations
from armtrak_bench.arm.sphere_grid import ElbowGrid, make_elbow_grid
from armtrak_bench.hmm.torso_accel import (TORSO_MODES, PriorFit, TorsoFit, TorsoPrior, fit_torso_prior,
                                           is_stationary)
from armtrak_bench.types import Estimates, Trace

CLOUD_METHODS = ("exact", "lookup")


def _where(obj) -> str:
    return f"estimator '{getattr(obj, 'name', type(obj).__name__)}'"


def _is_number(value) -> bool:
    """An int or float knob value (bools refused)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _choice(obj, knob: str, options) -> None:
    """A string knob that must be one of ``options``."""
    value = getattr(obj, knob)
    if not isinstance(value, str) or value not in options:
        raise ConfigError(_where(obj), knob, f"{value!r} is unknown",
                          f"set estimator.{knob} to one of {', '.join(options)}")


def _positive(obj, knob: str, lo: float | None = None, hi: float | None = None, zero_ok=False):
    value = getattr(obj, knob)
    ok = _is_number(value) and np.isfinite(value)
    ok = ok and (value >= 0 if zero_ok else value > 0)
    ok = ok and (lo is None or value >= lo) and (hi is None or value <= hi)
    if not ok:
        rng = f"{'>= 0' if zero_ok else '> 0'}" + (f", in [{lo}, {hi}]" if lo is not None else "")
        raise ConfigError(_where(obj), knob, f"value {value!r} is out of range",
                          f"set estimator.{knob} to a number {rng}")


def _integer(obj, knob: str, lo: int, hi: int) -> None:
    """An integer knob in [lo, hi] (bools refused), with _positive's error texts."""
    v = getattr(obj, knob)
    if not (isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi):
        raise ConfigError(_where(obj), knob, f"value {v!r} is out of range",
                          f"set estimator.{knob} to an integer in [{lo}, {hi}]")


def check_threads_knob(obj) -> None:
    """The ``threads`` knob of a decoder that runs the compiled step kernel (viterbi, fixed-lag,
    beam search): 0 (the usable cores, shared among the launcher's workers) or a thread count."""
    v = obj.threads
    obj._require("threads", isinstance(v, int) and not isinstance(v, bool) and v >= 0,
                 "0 (every usable core, shared among the launcher's workers) or a number of "
                 "threads >= 1")


@dataclass(frozen=True)
class CloudKnobs:
    """Grid, step rate and point-cloud knobs shared by averaging and the HMM family."""

    resolution_knobs: ClassVar[tuple[str, ...]] = ("grid_spacing_cm",)  # see Estimator.resolution_knobs
    grid_spacing_cm: float = 4.0
    """Distance between neighbouring elbow grid points on the user's upper-arm sphere, cm.
    4 cm is about the accuracy the paper reports; finer grids cost N^3 in the HMM."""
    dt_s: float = 0.2
    """Seconds between steps (the paper's 5 Hz HMM rate); also the output rate."""
    cloud_method: str = "exact"
    """'exact' (analytic inverse of the arm model) or 'lookup' (Algorithm 1's quantised table,
    what the paper's real-time mode runs on the watch)."""
    cloud_tolerance_deg: float = 0.0
    """Widens each cloud by this orientation error, degrees (0: the cloud of the orientation as
    given). Raise it with the orientation error of the source."""
    cloud_softness_deg: float = 0.0
    """Soft point clouds (docs/point_clouds.md, "Soft clouds"): the width w, degrees, of the
    membership likelihood exp(-0.5 (e / w)^2) of an elbow direction, e the geodesic angle by
    which its nearest in-range posture misses the observed watch orientation beyond
    cloud_tolerance_deg. Set it to the orientation source's expected error (about its per-axis
    standard deviation, degrees). 0: the hard cloud (today's behaviour). 'exact' clouds only."""
    cloud_softness_cutoff: float = 3.0
    """Soft clouds only: directions farther than this many widths beyond the tolerance are out
    (their weight would be below exp(-cutoff^2 / 2), 1.1% at 3); the support is the cloud
    widened by cloud_tolerance_deg + cutoff * cloud_softness_deg."""
    lookup_angle_step_deg: float = 10.0
    """cloud_method='lookup' only: step of Algorithm 1's five-angle enumeration, degrees."""
    lookup_quant_deg: float = 10.0
    """cloud_method='lookup' only: size of the orientation cells of the table, degrees (>= 2)."""
    lookup_shoulder: str = "angles"
    """cloud_method='lookup' only: 'angles' enumerates the shoulder angles too (the paper's
    Algorithm 1; sparse clouds, about 9% recall of the exact cloud at 10/10 degrees), 'grid' takes
    them from the elbow grid's own directions (agrees with the exact cloud at quant 20 degrees;
    docs/point_clouds.md)."""
    prior: Any = None
    """Posture prior (issue 4): an object with ``log_prior(directions) -> (N,)``, or None (flat)."""

    def __post_init__(self):
        _positive(self, "grid_spacing_cm", 0.2, 30.0)
        _positive(self, "dt_s", 0.005, 5.0)
        _choice(self, "cloud_method", CLOUD_METHODS)
        _positive(self, "cloud_tolerance_deg", 0.0, 90.0, zero_ok=True)
        _positive(self, "cloud_softness_deg", 0.0, 60.0, zero_ok=True)
        _positive(self, "cloud_softness_cutoff", 0.5, 10.0)
        if self.cloud_softness_deg > 0 and self.cloud_method != "exact":
            raise ConfigError(_where(self), "cloud_softness_deg", "soft clouds need the distance "
                              "from feasibility, which only the exact cloud computes",
                              "set estimator.cloud_method=exact or estimator.cloud_softness_deg=0")
        reach = self.cloud_tolerance_deg + self.cloud_softness_cutoff * self.cloud_softness_deg
        if reach > 180.0:
            raise ConfigError(_where(self), "cloud_softness_deg", f"the support reaches {reach:g} "
                              "degrees, beyond 180", "lower cloud_softness_deg, "
                              "cloud_softness_cutoff or cloud_tolerance_deg")
        _positive(self, "lookup_angle_step_deg", 1.0, 60.0)
        _positive(self, "lookup_quant_deg", 2.0, 90.0)  # the orientation quantiser needs >= 2
        if self.lookup_shoulder not in ("angles", "grid"):
            raise ConfigError(_where(self), "lookup_shoulder", f"{self.lookup_shoulder!r} is unknown",
                              "set estimator.lookup_shoulder to angles or grid")
        if self.prior is not None and not callable(getattr(self.prior, "log_prior", None)):
            raise ConfigError(_where(self), "prior", f"{type(self.prior).__name__} has no "
                              "log_prior(directions) method", "pass a posture prior object or null")

    # -- per-trace pieces ---------------------------------------------------------------------

    def grid_for(self, trace: Trace) -> ElbowGrid:
        return make_elbow_grid(spacing_cm=self.grid_spacing_cm, upper_arm_m=trace.arm.upper_arm)

    def observations(self, trace: Trace) -> StepObservations:
        if trace.torso is None:
            raise DataError(f"trace '{trace.trace_id}'", "torso",
                            "has no torso view (watch orientation in TCS)",
                            "run estimators through the runner, which attaches the configured "
                            "orientation source's view, or call trace.with_torso(view)")
        return step_observations(trace.torso, trace.arm, self.dt_s)

    def clouds(self, grid: ElbowGrid, obs: StepObservations) -> np.ndarray:
        """(T, N) bool: grid point n is in the point cloud at step k."""
        from armtrak_bench.arm.point_cloud import cloud_masks

        table = None
        if self.cloud_method == "lookup":
            from armtrak_bench.arm.point_cloud import lookup_table_for  # cached per (grid, knobs) in the process

            table = lookup_table_for(grid, float(self.lookup_angle_step_deg), float(self.lookup_quant_deg),
                                     shoulder=self.lookup_shoulder)
        return cloud_masks(grid, obs.r_watch, method=self.cloud_method,
                           tolerance_deg=self.cloud_tolerance_deg, table=table)

    def soft_clouds(self, grid: ElbowGrid, obs: StepObservations
                    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(T, N) support masks and (T, N) log membership (-inf off the support), or None for
        the log membership of a hard cloud (cloud_softness_deg = 0: exactly ``clouds``)."""
        if self.cloud_softness_deg == 0:
            return self.clouds(grid, obs), None
        from armtrak_bench.arm.point_cloud import soft_cloud

        soft = soft_cloud(grid, obs.r_watch, self.cloud_softness_deg, self.cloud_tolerance_deg,
                          self.cloud_softness_cutoff)
        return soft.mask, soft.log_weight

    def log_prior(self, grid: ElbowGrid) -> np.ndarray | None:
        """(N,) log prior over the grid, or None for a flat prior."""
        if self.prior is None:
            return None
        lp = np.asarray(self.prior.log_prior(grid.directions), dtype=float)
        if lp.shape != (grid.n,) or np.isnan(lp).any() or np.isposinf(lp).any():
            raise DataError(_where(self), "prior", f"log_prior returned shape {lp.shape} "
                            "or NaN/+inf values", f"return ({grid.n},) finite log values or -inf")
        return lp


TORSO_AXES = {"xyz": (0, 1, 2), "z": (2,)}
"""torso_axes -> the TCS axes that carry the torso term."""
TORSO_PRIOR_FITS = ("fixed", "residual")
_LATER_KNOBS_OFF = {"frame_rotation_passes": 0, "torso_step_corr2": 0.0, "torso_axes": "xyz",
                    "torso_prior_fit": "fixed"}
"""HmmKnobs added after stored cells existed, at the values that leave the model as it was: left
out of ``knobs()`` there, so those cells' hashes stay valid."""
_INERT_WITHOUT_TORSO_MODEL = ("torso_step_corr2", "torso_axes", "torso_prior_fit")
"""Later knobs of the torso model that do nothing while torso_accel_sigma is 0: left out of
``knobs()`` then too, so a grid that switches the model on and off reuses the off cells."""


@dataclass(frozen=True)
class HmmKnobs(CloudKnobs):
    """CloudKnobs plus the pair-state HMM's motion model (docs/conventions.md sec. 5)."""

    v_max: float = 2.0
    """Largest elbow speed, m/s: consecutive elbow points farther apart than v_max * dt_s are
    not states. 2 m/s is a fast human elbow (the simulator's free-form motion stays below it)."""
    sigma_accel: float = 0.7
    """Per-axis standard deviation of the elbow-acceleration residual, m/s^2 (budget and
    measurement in the module doc; it does not change the Viterbi path under a flat prior)."""
    prior_weight: float = 0.0
    """Multiplies the prior's log density in the path score (0: the prior is ignored)."""
    memory_budget_gb: float = 4.0
    """A decode whose lattice (backpointers) would need more is refused before allocating."""
    torso_accel_sigma: float = 0.0
    """Torso-aware observation (docs/torso_model.md): per-axis spread of the shoulder's own
    acceleration, a latent AR(1) process subtracted from eq. 13's observation, m/s^2. 0: off
    (today's model exactly). Only the offline viterbi and smoother use it."""
    torso_step_corr: float = 0.67
    """Correlation phi of the torso acceleration between consecutive HMM steps (its AR(1)
    prior), in [-0.99, 0.99]: > 0 low-frequency (time scale -dt_s / ln(phi); 0.67 is 0.5 s at
    dt_s = 0.2), < 0 alternating near the HMM's Nyquist rate, as a walking gait does at 5 Hz.
    With torso_step_corr2 != 0 it is the AR(2)'s coefficient of s[k-1] instead, in [-1.99, 1.99]
    (a resonance needs |phi| up to 2)."""
    torso_step_corr2: float = 0.0
    """The AR(2) coefficient phi2 of s[k-2] in s[k] (docs/torso_model.md, "A resonant gait
    prior"): 0 is the AR(1) above; torso_step_corr is then phi, the coefficient of s[k-1]. The
    pair must be stationary (|phi2| < 1, phi + phi2 < 1, phi2 - phi < 1)."""
    torso_axes: str = "xyz"
    """The TCS axes that carry the torso term: 'xyz' or 'z' (the vertical only: the gait's bounce;
    the horizontal residual is then the frame's rotation's, frame_rotation_passes)."""
    torso_prior_fit: str = "fixed"
    """'fixed': the prior of the knobs above. 'residual': the AR(2) prior fitted per trace by
    Yule-Walker to the first pass's residual on torso_axes (watch-only; torso_accel_sigma > 0
    then only switches the model on, the sigma and coefficients are the fit's)."""
    torso_iterations: int = 4
    """Most s-updates: joint-MAP alternation (viterbi) or EM steps (smoother); stops earlier at
    a fixed point."""
    torso_mode: str = "joint"
    """'joint': block-coordinate ascent from zero torso acceleration (viterbi) / EM (smoother);
    'em': the torso acceleration by EM with the path marginalised, then the ascent (viterbi; the
    smoother's 'joint' is already EM); 'highpass': band separation, the torso acceleration
    estimated from the observation alone, one decode."""
    frame_rotation_passes: int = 0
    """The torso frame's rotation (docs/torso_model.md, "The torso frame's rotation"): when the
    torso turns, the observation carries the rotating frame's terms of the wrist track. n >= 1:
    estimate, subtract the Euler and centripetal terms w' x p + w x (w x p) of the estimated wrist
    track p (w the TCS's yaw rate, from the gyro against the view's orientation; the Coriolis
    term is left out, measured there), estimate again on the corrected view, n times (n + 1
    decodes). 0: off (today's model exactly). Only the offline viterbi and smoother use it."""

    def __post_init__(self):
        super().__post_init__()
        _positive(self, "v_max", 0.05, 20.0)
        _positive(self, "sigma_accel", 1e-3, 1e3)
        _positive(self, "prior_weight", 0.0, 1e3, zero_ok=True)
        _positive(self, "memory_budget_gb", 1e-3, 1e4)
        _positive(self, "torso_accel_sigma", 0.0, 100.0, zero_ok=True)
        corr = self.torso_step_corr
        # an AR(2)'s phi may exceed 1 in size (a resonance); the stationarity check below then
        # bounds the pair
        if not (_is_number(corr)
                and (-0.99 <= corr <= 0.99 or (self.torso_step_corr2 != 0 and -1.99 <= corr <= 1.99))):
            raise ConfigError(_where(self), "torso_step_corr", f"value {corr!r} is out of range",
                              "set estimator.torso_step_corr to a number in [-0.99, 0.99] "
                              "([-1.99, 1.99] with torso_step_corr2 != 0)")
        corr2 = self.torso_step_corr2
        if not (_is_number(corr2) and -1.0 < corr2 < 1.0):
            raise ConfigError(_where(self), "torso_step_corr2", f"value {corr2!r} is out of range",
                              "set estimator.torso_step_corr2 to a number in (-1, 1) (0: the AR(1))")
        if not is_stationary(float(corr), float(corr2)):
            raise ConfigError(_where(self), "torso_step_corr2", f"torso_step_corr={corr!r} with "
                              f"torso_step_corr2={corr2!r} is not a stationary AR(2) (needs "
                              "phi + phi2 < 1 and phi2 - phi < 1)",
                              "lower estimator.torso_step_corr2 or move estimator.torso_step_corr towards 0")
        _choice(self, "torso_axes", TORSO_AXES)
        _choice(self, "torso_prior_fit", TORSO_PRIOR_FITS)
        _integer(self, "torso_iterations", 0, 100)
        _choice(self, "torso_mode", TORSO_MODES)
        if self.torso_prior_fit == "residual" and self.torso_mode == "highpass":
            raise ConfigError(_where(self), "torso_prior_fit", "'residual' fits the prior to a first "
                              "pass's residual, and torso_mode=highpass makes no pass before the "
                              "torso estimate", "set estimator.torso_mode to joint or em, or "
                              "estimator.torso_prior_fit=fixed")
        if self.torso_accel_sigma > 0 and not getattr(self, "torso_model_supported", False):
            raise ConfigError(_where(self), "torso_accel_sigma", "the torso-aware observation is "
                              "only wired into the offline viterbi and smoother",
                              "set estimator.torso_accel_sigma=0 or use one of those estimators")
        _integer(self, "frame_rotation_passes", 0, 5)
        if self.frame_rotation_passes > 0 and not getattr(self, "torso_model_supported", False):
            raise ConfigError(_where(self), "frame_rotation_passes", "the frame correction is only "
                              "wired into the offline viterbi and smoother",
                              "set estimator.frame_rotation_passes=0 or use one of those estimators")

    def frame_corrected(self, trace: Trace, rng) -> tuple[Trace, dict]:
        """The trace to estimate from, and diagnostics: with frame_rotation_passes > 0 the view
        corrected for the torso frame's rotation from this estimator's own earlier passes
        (hmm/frame_rotation.py; offline estimators only, checked), else the trace itself."""
        if not self.frame_rotation_passes:
            return trace, {}
        from armtrak_bench.hmm import frame_rotation

        plain = dataclasses.replace(self, frame_rotation_passes=0)
        return frame_rotation.frame_corrected_trace(lambda tr: plain.estimate(tr, rng), trace,
                                                    self.frame_rotation_passes, _where(self))

    def knobs(self) -> dict:
        """Every knob, except those added later at their off values (frame_rotation_passes 0,
        torso_step_corr2 0, torso_axes 'xyz', torso_prior_fit 'fixed') or, for the last three,
        with the torso model off: the knob hash, and so the stored cells, of the HMM estimators
        before those knobs existed."""
        d = super().knobs()
        for name, off in _LATER_KNOBS_OFF.items():
            if d[name] == off or (name in _INERT_WITHOUT_TORSO_MODEL and self.torso_accel_sigma == 0):
                d.pop(name)
        return d

    def torso_prior(self) -> TorsoPrior | None:
        """The torso acceleration's prior at the HMM rate, or None when the model is off (with
        torso_prior_fit='residual', the placeholder that ``torso_prior_fitter`` replaces)."""
        if self.torso_accel_sigma == 0:
            return None
        return TorsoPrior(sigma=float(self.torso_accel_sigma), phi=float(self.torso_step_corr),
                          phi2=float(self.torso_step_corr2), axes=TORSO_AXES[self.torso_axes])

    def torso_prior_fitter(self) -> PriorFit | None:
        """torso_prior_fit='residual': the per-trace fit of the prior to a first pass's residual
        (``torso_accel.fit_torso_prior`` on torso_axes); else None."""
        if self.torso_prior_fit != "residual":
            return None
        axes = TORSO_AXES[self.torso_axes]
        return lambda residual: fit_torso_prior(residual, axes)

    def torso_fit_info(self, fit: TorsoFit) -> dict:
        """The estimate's info entries of a torso fit: ``torso_accel_rms`` (over all three axes),
        and with torso_prior_fit='residual' and a fit made ``torso_prior_fitted`` [sigma, phi, phi2]."""
        info = {"torso_accel_rms": float(np.sqrt(np.mean(fit.s**2))) if fit.s.size else 0.0}
        if self.torso_prior_fit == "residual" and fit.prior is not None:
            info["torso_prior_fitted"] = [fit.prior.sigma, fit.prior.phi, fit.prior.phi2]
        return info

    def build_problem(self, trace: Trace, bytes_per_state: int = 8,
                      memory_need: Callable[[HmmProblem, int], int] | None = None,
                      ) -> tuple[HmmProblem, StepObservations, ElbowGrid]:
        """The HMM of one trace; refuses (MemoryBudgetError) a lattice over the budget.

        ``bytes_per_state`` is what the caller's decoder keeps per pair state (the reference
        decoder: one int64 backpointer). A decoder that keeps something else (the checkpointed
        fast decoder) passes ``memory_need(problem, budget_bytes) -> bytes`` instead, and
        ``bytes_per_state=0``.

        The budget is checked twice: on the raw clouds, before ``unlink_inconsistent_clouds``
        (whose pairwise distances take O(n_k n_{k+1}) memory per step: a 0.2 cm grid would ask
        numpy for tens of GB there), and on the final problem. Unlinking only turns steps into
        the whole grid, so the first count is a lower bound of the second (the need is monotone
        in the cloud sizes): the early refusal never refuses what the final check would accept.
        """
        grid = self.grid_for(trace)
        obs = self.observations(trace)
        points = grid.points(trace.arm.upper_arm)
        # Checked here, not at construction: with prior=leave_one_user_out the runner gives each
        # user's estimator its fitted prior after the config has been built.
        if self.prior_weight > 0 and self.prior is None:
            raise ConfigError(_where(self), "prior_weight", f"is {self.prior_weight} but no prior "
                              "is set", "run with prior=leave_one_user_out (the runner fits one "
                              "per user), or set prior_weight=0")
        lp = self.log_prior(grid) if self.prior_weight > 0 else None

        clouds, soft = self.soft_clouds(grid, obs)

        def pack(mask: np.ndarray) -> HmmProblem:
            lw = None if soft is None else np.where(mask, soft, 0.0)  # 0 where the grid stands in
            return make_problem(points, mask, obs.elbow_accel, self.dt_s, self.v_max, self.sigma_accel,
                                log_prior=lp, prior_weight=self.prior_weight, step_log_weight=lw)

        self._check_memory(pack(clouds), bytes_per_state, memory_need)
        problem = pack(unlink_inconsistent_clouds(clouds, points, self.v_max * self.dt_s))
        self._check_memory(problem, bytes_per_state, memory_need)
        return problem, obs, grid

    def _check_memory(self, problem: HmmProblem, bytes_per_state: int,
                      memory_need: Callable[[HmmProblem, int], int] | None) -> None:
        budget = int(self.memory_budget_gb * 1e9)
        what = getattr(self, "name", "hmm")
        if memory_need is not None:
            need = memory_need(problem, budget)
            if need > budget:
                raise MemoryBudgetError(
                    f"estimator '{what}'", "grid_spacing_cm",
                    f"the lattice needs about {format_bytes(need)} even with checkpointing, over "
                    f"the budget of {format_bytes(budget)}", "use a coarser grid, a shorter trace, "
                    "a fixed-lag or beam decoder, or raise memory_budget_gb")
        elif bytes_per_state:  # 0 and no memory_need: the caller checks its own memory
            check_memory(problem, bytes_per_state, budget, what=what)


def unlink_inconsistent_clouds(allowed: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Clear the cloud of every step that no point of the previous step's cloud can reach.

    Orientation error can make two consecutive clouds tiny and farther apart than v_max * dt
    (seen on sim_quick with 3 degrees of oracle noise and no cloud tolerance): then no pair state
    exists at all and the decoder cannot even start a new segment. Such a step is made empty,
    which ``hmm.make_problem`` turns into the whole grid and lists in ``empty_steps``, the same
    treatment as a cloud that is empty to begin with. Returns a new (T, N) mask.
    """
    allowed = np.array(allowed, dtype=bool, copy=True)
    r2 = radius**2
    every = np.ones(allowed.shape[1], dtype=bool)
    for k in range(1, allowed.shape[0]):
        prev = allowed[k - 1] if allowed[k - 1].any() else every
        if not allowed[k].any():
            continue
        if (prev & allowed[k]).any():
            # A point in both clouds reaches itself (distance 0 <= radius): linked. Consecutive
            # clouds almost always overlap, and the distance test below cost more than a 2 cm
            # decode (3.3 of 3.8 CPU s on the bench's 60-s trace, docs/hmm_performance.md).
            continue
        a, b = points[prev], points[allowed[k]]
        # In blocks of b: the (n_a, block, 3) temporary stays near 64 MB whatever the grid.
        block = max(1, int(64e6 // (24 * a.shape[0])))
        if all(((a[:, None, :] - b[None, i:i + block, :]) ** 2).sum(-1).min() > r2
               for i in range(0, b.shape[0], block)):
            allowed[k] = False
    return allowed


def path_to_estimates(path: np.ndarray, obs: StepObservations, grid: ElbowGrid, trace: Trace,
                      emitted_at: np.ndarray | float, info: dict | None = None) -> Estimates:
    """Grid path (T,) -> Estimates: elbow = grid point, wrist = elbow + F (eq. 7)."""
    path = np.asarray(path, dtype=np.int64)
    if path.shape != (obs.n_steps,):
        raise ValueError(f"path has shape {path.shape}, expected ({obs.n_steps},)")
    elbow = grid.points(trace.arm.upper_arm)[path]
    return Estimates(t=obs.t, elbow=elbow, wrist=elbow + obs.forearm, emitted_at=emitted_at,
                     info=info or {})
