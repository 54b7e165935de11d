"""Beam search over the pair-state lattice: keep the best K pair states per step (width knob K).

Offline (lag_steps = null: trace back at the end, all estimates emitted at the end of the trace)
or online with a fixed lag (the fixed-lag traceback of ``fixed_lag_viterbi`` on the pruned
lattice). The paper's authors named beam search as the way to real time. With K >= the number
of pair states of every step it is exactly full Viterbi (tested). Ties at the beam's edge keep the
lowest (previous, current) grid pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from estimators.fixed_lag_viterbi import FixedLagViterbi


@dataclass(frozen=True)
class BeamSearch(FixedLagViterbi):
    """Viterbi restricted to the K best pair states of each step."""

    name: ClassVar[str] = "beam_search"

    beam_width: int = 200
    """K, pair states kept per step (a 4 cm lattice has ~1e4 per step, a 2 cm one ~2e5)."""
    lag_steps: int | None = None
    """None: offline (trace back at the end); an integer L: online, emit step k - L at step k."""

    def __post_init__(self):
        FixedLagViterbi.__post_init__(self)
        self._require("beam_width", isinstance(self.beam_width, int)
                      and not isinstance(self.beam_width, bool) and self.beam_width >= 1,
                      "an integer >= 1")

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
