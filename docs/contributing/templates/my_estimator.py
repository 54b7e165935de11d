"""My estimator: the elbow held in the relaxed hang, the wrist placed by the watch orientation.

A template (docs/contributing/estimator.md): copy it to armtrak_bench/estimators/my_estimator.py and
my_estimator.yaml to conf/estimator/my_estimator.yaml, rename, and replace ``estimate``. As it
is, it is a real if weak baseline: the elbow never moves from (0, 0, -l_u), and the wrist is
elbow + R_watch (l_f, 0, 0) (paper eq. 7, docs/conventions.md sec. 3), so its wrist error is
what the watch orientation alone explains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from armtrak_bench.estimator import Estimator
from armtrak_bench.types import Estimates, Trace


@dataclass(frozen=True)
class MyEstimator(Estimator):
    """Elbow in the relaxed hang; wrist from the latest watch orientation (causal, no latency)."""

    name: ClassVar[str] = "my_estimator"
    test_settings: ClassVar[dict] = {}  # knob values that make the conformance test cheap, if any

    rate_hz: float = 5.0
    """Output steps per second (the HMM family runs at 5 Hz)."""

    def __post_init__(self):
        # Errors name the knob, the problem and the fix (armtrak_bench.errors.ConfigError).
        self._require("rate_hz", isinstance(self.rate_hz, (int, float)) and np.isfinite(self.rate_hz)
                      and 0.1 <= self.rate_hz <= 200, "a number of steps per second in [0.1, 200]")

    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        view = trace.torso  # watch orientation and linear acceleration in TCS; never trace.truth
        t = np.arange(view.t[0], view.t[-1], 1.0 / self.rate_hz)
        # The latest orientation sample at or before each output time: nothing from the future.
        latest = np.searchsorted(view.t, t, side="right") - 1
        forearm = Rotation.from_quat(view.quat_watch[latest]).apply([trace.arm.forearm, 0.0, 0.0])
        elbow = np.tile([0.0, 0.0, -trace.arm.upper_arm], (len(t), 1))
        return Estimates(t=t, elbow=elbow, wrist=elbow + forearm, emitted_at=t, info={"steps": len(t)})
