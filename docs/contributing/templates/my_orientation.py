"""My orientation source: gyro integration with the gyro bias of the first still seconds removed.

A template (docs/contributing/orientation.md): copy it to armtrak_bench/orientation/my_orientation.py and
my_orientation.yaml to conf/orientation/my_orientation.yaml, rename, and replace
``earth_orientation``. An estimated source computes the watch orientation in an earth frame (the
OEM); the base class then runs the facing-direction module and builds the TorsoView: the watch in
the torso frame and the linear acceleration R f + g there (docs/conventions.md sec. 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.errors import ConfigError
from armtrak_bench.orientation.sources import EarthOrientation, EstimatedOrientation, fuse_kernel
from armtrak_bench.types import Trace


@dataclass(frozen=True)
class MyOrientation(EstimatedOrientation):
    """Gyro integration from a TRIAD start, minus the mean gyro reading of the first seconds."""

    causal: ClassVar[bool] = True  # the view at a sample uses no later sample (checked by the test)

    bias_window_s: float = 0.5
    """Seconds at the trace start, the watch assumed still, whose mean gyro reading is taken as the
    gyro's bias and removed (0: no correction)."""
    name: str = "my_orientation"

    def __post_init__(self):
        self._check_common()  # the knobs every estimated source shares (facing, init_s, ...)
        if not (np.isfinite(self.bias_window_s) and 0.0 <= self.bias_window_s <= 10.0):
            raise ConfigError(f"orientation '{self.name}'", "bias_window_s", f"{self.bias_window_s!r} is out of range",
                              "set orientation.bias_window_s in [0, 10] seconds")

    def earth_orientation(self, trace: Trace) -> EarthOrientation:
        t, rates, acc, mag = self._streams(trace, need_mag=False)
        still = t < t[0] + self.bias_window_s
        if self.bias_window_s > 0 and still.any():
            rates = rates - rates[still].mean(axis=0)
        zeros = np.zeros(len(t))
        # fuse_kernel with zero correction gains is plain integration of the body rates.
        r_ecs = fuse_kernel(t, rates, acc, np.zeros_like(acc), self._initial(t, rates, acc, mag), zeros, zeros)
        return EarthOrientation(t=t, r_ecs=r_ecs, heading_known=mag is not None)
