"""Fixed-lag pair-state Viterbi: the paper's accuracy/latency knob (section 4.1, Fig. 13).

At step k the decoder extends the pair-state lattice by one step (the same exact compiled step
as full Viterbi, ``hmm_fast``), traces back from the best current pair and emits the elbow of
step k - L. The last L steps are emitted at the end of the trace from the final traceback.
Latency is L * dt_s; L = 0 is the paper's "instantaneous" traceback (the current end of the best
path); L >= the number of steps is exactly full Viterbi. Decoding logic: ``hmm_family.OnlineViterbi``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.estimator import OnlineEstimator, OnlineState
from armtrak_bench.hmm.family import OnlineViterbi
from armtrak_bench.hmm.pipeline import HmmKnobs, check_threads_knob
from armtrak_bench.hmm.observation import step_times
from armtrak_bench.types import Trace

BYTES_PER_STATE = 2
"""hmm_fast keeps uint16 backpointers (only of the last L steps; the bound is conservative)."""


class LatticeState(OnlineState):
    """Runs an OnlineViterbi over one trace and turns grid indices into elbow/wrist estimates."""

    def __init__(self, problem, obs, points, lag: int, beam_width: int | None, threads: int = 1):
        self.dec = OnlineViterbi(problem, lag, beam_width, threads)
        self.points = points
        self.forearm = obs.forearm
        self.info = {"lag_steps": lag, "latency_s": lag * float(problem.dt),
                     "beam_width": beam_width, "n_steps": problem.n_steps,
                     "n_points": problem.n_points, "empty_clouds": len(problem.empty_steps)}

    def _out(self, items):
        out = [(s, self.points[g], self.points[g] + self.forearm[s]) for s, g in items]
        self.info["lattice_resets"] = len(self.dec.resets)
        return out

    def step(self, k):
        return self._out(self.dec.step(k))

    def flush(self):
        return self._out(self.dec.flush())


@dataclass(frozen=True)
class FixedLagViterbi(HmmKnobs, OnlineEstimator):
    """Online Viterbi that emits step k - L at step k (latency L * dt_s)."""

    name: ClassVar[str] = "fixed_lag_viterbi"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test

    lag_steps: int = 10
    """L, steps of look-ahead before a step's elbow is emitted (0: instantaneous traceback)."""
    lag_s: float | None = None
    """If set, the lag in seconds (overrides lag_steps; rounded to whole steps of dt_s)."""
    threads: int = 1
    """Threads of the compiled step kernel (``hmm.compiled.decode_threads``): 1, one core; 0,
    the usable cores shared among the launcher's parallel workers; n > 0, n threads (at most
    numba's pool). The path does not depend on it; a large step's latency does."""

    def __post_init__(self):
        HmmKnobs.__post_init__(self)
        self._check_lag()
        check_threads_knob(self)

    def knobs(self) -> dict:
        """Every knob, except ``threads`` at 1 (it changes no emitted path): the knob hash, and so
        the stored cells and the leaderboard's key, of the decoder before the knob existed."""
        d = super().knobs()
        if self.threads == 1:
            d.pop("threads")
        return d

    def _check_lag(self) -> None:
        self._require("lag_steps", isinstance(self.lag_steps, int) and not isinstance(self.lag_steps, bool)
                      and self.lag_steps >= 0, "an integer >= 0")
        if self.lag_s is not None:
            self._require("lag_s", isinstance(self.lag_s, (int, float)) and np.isfinite(self.lag_s)
                          and self.lag_s >= 0, "a number of seconds >= 0, or null")

    def lag(self) -> int:
        """The lag in steps."""
        if self.lag_s is not None:
            return int(round(self.lag_s / self.dt_s))
        return int(self.lag_steps)

    def beam(self) -> int | None:
        return None

    def output_times(self, trace: Trace) -> np.ndarray:
        t = trace.torso.t if trace.torso is not None else trace.accel.t
        return np.minimum(step_times(float(t[0]), float(t[-1]), self.dt_s), t[-1])

    def start(self, trace: Trace, rng: np.random.Generator) -> LatticeState:
        # The problem holds every step's cloud and acceleration, but the decoder reads step k's
        # data only inside step(k) (the causality test changes later data and checks this).
        problem, obs, grid = self.build_problem(trace, BYTES_PER_STATE)
        return LatticeState(problem, obs, grid.points(trace.arm.upper_arm), self.lag(), self.beam(),
                            self.threads)
