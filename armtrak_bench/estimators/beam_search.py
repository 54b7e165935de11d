"""Beam search over the pair-state lattice: keep the best K pair states per step (width knob K).

Offline (lag_steps = null: trace back at the end, all estimates emitted at the end of the trace)
or online with a fixed lag (the fixed-lag traceback of ``fixed_lag_viterbi`` on the pruned
lattice). The paper's authors named beam search as the way to real time. With K >= the number
of pair states of every step it is exactly full Viterbi (tested). Ties at the beam's edge keep the
lowest (previous, current) grid pair.

Posterior (docs/scoring.md, kind 'beam'): at step k the surviving beam's scores, exp(delta)
summed over the previous point and normalised over the current one -- a filtering distribution
(step k given the data up to k, restricted to the beam), not the smoothed marginal, and it is not
centred on the traced-back path that gives the point estimate. The ``posterior_support`` heaviest
points per step are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.types import PosteriorBuilder, Trace, check_support_knob
from armtrak_bench.estimators.fixed_lag_viterbi import BYTES_PER_STATE, FixedLagViterbi, LatticeState


def _normalised(logits: np.ndarray) -> np.ndarray:
    m = np.max(logits)
    w = np.exp(logits - m)
    return w / w.sum()


def beam_masses(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normalised mass exp(delta) of the beam's states ``delta[cur, prev]`` (-inf outside the
    beam) summed by current point and by previous point. From the finite states only: a
    logsumexp over every row of the dense matrix cost as much as the 2 cm beam decode itself."""
    cur_i, prev_i = np.nonzero(delta > -np.inf)
    v = delta[cur_i, prev_i]
    w = np.exp(v - v.max())
    cur = np.bincount(cur_i, weights=w, minlength=delta.shape[0])
    prev = np.bincount(prev_i, weights=w, minlength=delta.shape[1])
    return cur / cur.sum(), prev / prev.sum()


class _BeamState(LatticeState):
    """LatticeState that also records the beam of each step as a posterior."""

    def __init__(self, problem, obs, points, lag, beam_width, support, bandwidth_m, threads=1):
        super().__init__(problem, obs, points, lag, beam_width, threads)
        self.post = PosteriorBuilder(problem.n_steps, support, "top")
        self.bandwidth_m = bandwidth_m

    def _record(self, k: int) -> None:
        dec = self.dec
        idx = dec.lat.idx
        cur, prev = beam_masses(dec.delta)
        if k == 1:
            self.post.set(0, self.points[idx[0]], prev)
        self.post.set(k, self.points[idx[k]], cur)

    def step(self, k):
        out = super().step(k)
        if k >= 1:
            self._record(k)
        return out

    def posterior(self):
        if self.post.weight.shape[0] == 1:  # one step: its prior over the first cloud
            self.post.set(0, self.points[self.dec.lat.idx[0]], _normalised(self.dec.lat.lps[0]))
        return self.post.build("beam", self.bandwidth_m, forearm=self.forearm)


@dataclass(frozen=True)
class BeamSearch(FixedLagViterbi):
    """Viterbi restricted to the K best pair states of each step."""

    name: ClassVar[str] = "beam_search"

    beam_width: int = 200
    """K, pair states kept per step (a 4 cm lattice has ~1e4 per step, a 2 cm one ~2e5)."""
    lag_steps: int | None = None
    """None: offline (trace back at the end); an integer L: online, emit step k - L at step k."""
    posterior_support: int = 256
    """Beam points kept per step in the posterior (the heaviest); 0: none."""

    def __post_init__(self):
        FixedLagViterbi.__post_init__(self)
        self._require("beam_width", isinstance(self.beam_width, int)
                      and not isinstance(self.beam_width, bool) and self.beam_width >= 1,
                      "an integer >= 1")
        check_support_knob(self)

    def _check_lag(self) -> None:
        if self.lag_steps is not None:
            self._require("lag_steps", isinstance(self.lag_steps, int)
                          and not isinstance(self.lag_steps, bool) and self.lag_steps >= 0,
                          "an integer >= 0, or null (offline)")
        if self.lag_s is not None:
            self._require("lag_s", isinstance(self.lag_s, (int, float)) and self.lag_s >= 0,
                          "a number of seconds >= 0, or null")

    def lag(self) -> int:
        if self.lag_steps is None and self.lag_s is None:
            return 10**9  # offline: nothing is emitted before the end
        return super().lag()

    def beam(self) -> int | None:
        return int(self.beam_width)

    def start(self, trace: Trace, rng: np.random.Generator) -> LatticeState:
        if not self.posterior_support:
            return super().start(trace, rng)
        problem, obs, grid = self.build_problem(trace, BYTES_PER_STATE)
        return _BeamState(problem, obs, grid.points(trace.arm.upper_arm), self.lag(), self.beam(),
                          self.posterior_support, self.grid_spacing_cm / 100.0, self.threads)
