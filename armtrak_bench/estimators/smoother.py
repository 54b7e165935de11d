"""Forward-backward smoothing over the pair-state lattice (beyond the paper).

The posterior of the Gibbs distribution exp(score(path)) of the Viterbi objective (the HMM's
path posterior when sigma_accel is the true residual noise), marginalised to the elbow point of
each step, in log space (``hmm_family.OnlineSmoother``). The estimate is the posterior mean elbow
(optionally scaled back onto the upper-arm sphere) or the marginal MAP point. Offline
(lag_steps = null) or fixed-lag: at step k the marginal of step k - L given the data up to k.
Unlike Viterbi, the answer depends on sigma_accel even with a flat prior (it sets how peaked
the posterior is). Cost: each forward or backward step is one dense matrix product
(``hmm_family._lse_forward``, BLAS on one thread; offline, 1.5-2.6x the full Viterbi's time,
docs/hmm_performance.md); a fixed lag L repeats L backward steps at every step. With the
heavy-tailed residual (``accel_outlier_weight`` > 0, a two-Gaussian scale mixture) each message
step is one such product per component, twice the cost.

Posterior (docs/scoring.md): the marginals themselves, over the step's cloud points, offline or
fixed-lag (kind 'marginal' / 'fixed_lag_marginal'), the ``posterior_support`` heaviest points per
step kept. ``posterior_temperature`` T > 1 flattens each reported marginal to m^(1/T) (a
calibration knob fitted on training users; the point estimate always uses the untempered m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.hmm import torso_accel
from armtrak_bench.errors import ConfigError
from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.hmm.family import OnlineSmoother
from armtrak_bench.hmm.pipeline import HmmKnobs
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.types import PosteriorBuilder, Trace, check_support_knob

OUTPUTS = ("mean", "map")
BYTES_PER_STATE = 16
"""float64 forward and backward messages per pair state."""


def _temper(marg: np.ndarray, temperature: float) -> np.ndarray:
    """marg^(1/T), normalised, computed in log space (tiny marginals would underflow)."""
    with np.errstate(divide="ignore"):
        lg = np.log(marg) / temperature
    m = np.exp(lg - lg.max())
    return m / m.sum()


class _SmootherState(OnlineState):
    def __init__(self, problem, obs, points, lag, output, project, radius, support=0,
                 temperature=1.0, bandwidth_m=0.04, outlier_weight=0.0, outlier_scale=4.0):
        self.sm = OnlineSmoother(problem, lag, outlier_weight=outlier_weight,
                                 outlier_scale=outlier_scale)
        self.post = PosteriorBuilder(problem.n_steps, support, "top") if support else None
        self.temperature, self.bandwidth_m = float(temperature), float(bandwidth_m)
        self.kind = "marginal" if lag >= problem.n_steps else "fixed_lag_marginal"
        self.points, self.forearm = points, obs.forearm
        self.output, self.project, self.radius = output, project, radius
        self.info = {"lag_steps": lag, "latency_s": lag * float(problem.dt), "output": output,
                     "n_steps": problem.n_steps, "n_points": problem.n_points}

    def _out(self, items):
        out = []
        for s, marg in items:
            pts = self.points[self.sm.lat.idx[s]]
            if self.output == "map":
                e = pts[int(np.argmax(marg))]
            else:
                e = marg @ pts
                if self.project:
                    e = e * (self.radius / max(np.linalg.norm(e), 1e-12))
            out.append((s, e, e + self.forearm[s]))
            if self.post is not None:
                m = marg if self.temperature == 1.0 else _temper(marg, self.temperature)
                self.post.set(s, pts, m)
        self.info["segments"] = len(self.sm.starts)
        return out

    def posterior(self):
        if self.post is None:
            return None
        return self.post.build(self.kind, self.bandwidth_m, forearm=self.forearm)

    def step(self, k):
        return self._out(self.sm.step(k))

    def flush(self):
        return self._out(self.sm.flush())


@dataclass(frozen=True)
class Smoother(HmmKnobs, OnlineEstimator):
    """Posterior-mean (or marginal-MAP) elbow of the pair-state HMM, offline or fixed-lag."""

    name: ClassVar[str] = "smoother"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test
    torso_model_supported: ClassVar[bool] = True

    lag_steps: int | None = None
    """None: offline smoothing over the whole trace; L: emit step k - L at step k."""
    output: str = "mean"
    """'mean' (posterior mean elbow) or 'map' (the most probable grid point of each step)."""
    project_to_sphere: bool = True
    """output='mean' only: scale the mean back onto the upper-arm sphere (the mean of points on
    a sphere lies inside it)."""
    posterior_support: int = 256
    """Support points kept per step in the posterior (the heaviest of the marginal); 0: none.
    256 float32 points cost 4 kB per step, under 4 MB for a 3-minute trace at 5 Hz."""
    posterior_temperature: float = 1.0
    """T: the reported posterior is the marginal^(1/T), renormalised (1: the marginal itself;
    > 1 inflates an over-confident posterior). Never changes the point estimate."""
    accel_outlier_weight: float = 0.0
    """w in [0, 1): the acceleration residual is the Gaussian scale mixture
    (1 - w) N(0, sigma_accel^2 I) + w N(0, (accel_outlier_scale sigma_accel)^2 I), a heavy tail
    for the steps whose acceleration the arm does not explain (the torso's; docs/tuning.md, "A
    heavy-tailed acceleration residual"). The posterior is exact for the mixture; each message
    step costs one matrix product per component. 0: the Gaussian, today's smoother exactly."""
    accel_outlier_scale: float = 4.0
    """k > 1: the wide component's standard deviation in units of sigma_accel (only used when
    accel_outlier_weight > 0)."""

    def __post_init__(self):
        HmmKnobs.__post_init__(self)
        if self.lag_steps is not None:
            self._require("lag_steps", isinstance(self.lag_steps, int)
                          and not isinstance(self.lag_steps, bool) and self.lag_steps >= 0,
                          "an integer >= 0, or null (offline)")
        self._require("output", self.output in OUTPUTS, f"one of {', '.join(OUTPUTS)}")
        self._require("project_to_sphere", isinstance(self.project_to_sphere, bool), "true or false")
        check_support_knob(self)
        self._require("posterior_temperature", isinstance(self.posterior_temperature, (int, float))
                      and np.isfinite(self.posterior_temperature)
                      and 0.05 <= self.posterior_temperature <= 1000, "a number in [0.05, 1000]")
        self._require("accel_outlier_weight", isinstance(self.accel_outlier_weight, (int, float))
                      and not isinstance(self.accel_outlier_weight, bool)
                      and 0.0 <= self.accel_outlier_weight < 1.0, "a number in [0, 1)")
        self._require("accel_outlier_scale", isinstance(self.accel_outlier_scale, (int, float))
                      and not isinstance(self.accel_outlier_scale, bool)
                      and 1.0 < self.accel_outlier_scale <= 1000.0, "a number in (1, 1000]")
        if self.torso_accel_sigma > 0 and self.accel_outlier_weight > 0:
            raise ConfigError(f"estimator '{self.name}'", "accel_outlier_weight", "the torso "
                              "model's EM has a Gaussian M-step; it is not derived for the "
                              "mixture residual", "set estimator.accel_outlier_weight=0 or "
                              "estimator.torso_accel_sigma=0")
        if self.torso_accel_sigma > 0 and self.lag_steps is not None:
            raise ConfigError(f"estimator '{self.name}'", "torso_accel_sigma", "the torso model's "
                              "EM needs the whole trace (offline smoothing)",
                              "set estimator.lag_steps=null or estimator.torso_accel_sigma=0")
        if self.frame_rotation_passes > 0 and self.lag_steps is not None:
            raise ConfigError(f"estimator '{self.name}'", "frame_rotation_passes", "the frame "
                              "correction needs a whole first pass (offline smoothing)",
                              "set estimator.lag_steps=null or estimator.frame_rotation_passes=0")

    def knobs(self) -> dict:
        """Every knob, except the mixture's two at w = 0 (the Gaussian, where the scale is
        unused): the knob hash, and so the stored cells, of the smoother before the mixture."""
        d = super().knobs()
        if self.accel_outlier_weight == 0:
            d.pop("accel_outlier_weight")
            d.pop("accel_outlier_scale")
        return d

    def output_times(self, trace: Trace) -> np.ndarray:
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> _SmootherState:
        # docs/torso_model.md: the torso frame's rotation from earlier passes; offline only
        # (checked), so the whole trace may be read here.
        trace, frame_info = self.frame_corrected(trace, rng)
        problem, obs, grid = self.build_problem(trace, BYTES_PER_STATE)
        lag = 10**9 if self.lag_steps is None else int(self.lag_steps)
        prior = self.torso_prior()
        torso_info = {}
        if prior is not None:
            # docs/torso_model.md: EM on the shoulder's acceleration, then smooth given it. The
            # EM runs before the first step: allowed because the torso model is offline only.
            if self.torso_mode in ("joint", "em"):  # for the posterior mean both are EM
                fit = torso_accel.em_smoother(problem, torso_accel.smoother_posterior_means, prior,
                                              self.torso_iterations, fit_prior=self.torso_prior_fitter())
                torso_info = {"torso_iterations": fit.iterations, "torso_objective": list(fit.objective)}
                problem = fit.problem
            else:
                s = torso_accel.highpass_torso(problem, prior)
                problem = torso_accel.with_torso(problem, s)
                fit = torso_accel.TorsoFit(s=s, problem=problem)
            torso_info.update(self.torso_fit_info(fit))  # the rms, and the prior this trace chose if fitted
        state = _SmootherState(problem, obs, grid.points(trace.arm.upper_arm), lag, self.output,
                               self.project_to_sphere, trace.arm.upper_arm, self.posterior_support,
                               self.posterior_temperature, self.grid_spacing_cm / 100.0,
                               float(self.accel_outlier_weight), float(self.accel_outlier_scale))
        state.info.update(torso_info)
        state.info.update(frame_info)
        return state
