"""Small fake datasets and estimators for the runner, results and CLI tests.

They obey the real contracts (Dataset, Estimator, Trace with truth) but cost nothing, so the
tests of the plumbing do not depend on the simulator or on a real estimator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from armtrak_bench.arm.model import ArmLengths, forward_kinematics
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.estimator import Estimator
from armtrak_bench.arm.frames import GRAVITY, matrix_to_quat
from armtrak_bench.types import Estimates, GroundTruth, SensorStream, Trace

SESSIONS = ("free_form", "gestures")


def make_trace(trace_id: str, user: int, session: str, duration_s: float = 4.0, rate_hz: float = 50.0,
               phase: float = 0.0) -> Trace:
    """A trace whose arm swings forward and back (theta1 = 40 sin) with consistent truth."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    theta = np.zeros((len(t), 5))
    theta[:, 0] = 40.0 + 40.0 * np.sin(2 * np.pi * 0.5 * t + phase)
    theta[:, 3] = 30.0
    theta[:, 4] = 90.0
    arm = ArmLengths(0.28 + 0.01 * user, 0.25)
    pose = forward_kinematics(theta, arm)
    # Specific force of a static arm at each pose (enough for plumbing tests).
    f = np.einsum("nji,j->ni", pose.r_watch, -GRAVITY)
    quat = matrix_to_quat(pose.r_watch)
    return Trace(
        trace_id=trace_id, arm=arm,
        accel=SensorStream("accel", t, f, "m/s^2"),
        gyro=SensorStream("gyro", t, np.zeros((len(t), 3)), "rad/s"),
        truth=GroundTruth(t=t, elbow=pose.elbow, wrist=pose.wrist, quat_watch=quat, yaw=0.0),
        meta={"user": user, "session": session, "dataset": "fake", "dataset_version": "1"},
    )


class FakeDataset(Dataset):
    """n_users x sessions traces of a few seconds."""

    name: ClassVar[str] = "fake"

    def __init__(self, n_users: int = 2, sessions=SESSIONS, duration_s: float = 4.0):
        self.n_users = n_users
        self.sessions = tuple(sessions)
        self.duration_s = duration_s

    @property
    def version(self) -> str:
        return f"fake1-u{self.n_users}-d{self.duration_s:g}"

    def trace_ids(self) -> list[str]:
        return [f"u{u}_{s}" for u in range(self.n_users) for s in self.sessions]

    def load(self, trace_id: str) -> Trace:
        user, session = trace_id.split("_", 1)
        u = int(user[1:])
        return make_trace(trace_id, u, session, self.duration_s, phase=0.3 * u)


def _steps(trace: Trace, dt: float) -> np.ndarray:
    return np.arange(trace.accel.t[0], trace.accel.t[-1] + 1e-9, dt)


@dataclass(frozen=True)
class ShoulderDown(Estimator):
    """The cloud-free guess: the arm hanging straight down at every step."""

    dt: float = 0.2
    """Output step, s."""
    lag_steps: int = 0
    """Steps between an output time and its emission."""
    name: ClassVar[str] = "shoulder_down"

    def __post_init__(self):
        self._require("dt", self.dt > 0, "a positive number of seconds")
        self._require("lag_steps", self.lag_steps >= 0, "an integer >= 0")

    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        t = _steps(trace, self.dt)
        elbow = np.tile([0.0, 0.0, -trace.arm.upper_arm], (len(t), 1))
        wrist = np.tile([0.0, 0.0, -trace.arm.total], (len(t), 1))
        return Estimates(t=t, elbow=elbow, wrist=wrist, emitted_at=t + self.lag_steps * self.dt)


@dataclass(frozen=True)
class Jittery(ShoulderDown):
    """ShoulderDown plus rng noise: for determinism tests."""

    noise_m: float = 0.05
    """Noise standard deviation, m."""
    name: ClassVar[str] = "jittery"

    def estimate(self, trace, rng):
        base = super().estimate(trace, rng)
        return Estimates(t=base.t, elbow=base.elbow + rng.normal(0, self.noise_m, base.elbow.shape),
                         wrist=base.wrist + rng.normal(0, self.noise_m, base.wrist.shape),
                         emitted_at=base.emitted_at)


@dataclass(frozen=True)
class Slow(ShoulderDown):
    """ShoulderDown that sleeps per trace: for the kill-and-resume tests."""

    sleep_s: float = 0.1
    """Seconds to sleep per trace."""
    name: ClassVar[str] = "slow"

    def estimate(self, trace, rng):
        time.sleep(self.sleep_s)
        return super().estimate(trace, rng)


@dataclass(frozen=True)
class Spy(ShoulderDown):
    """Fails if it is handed ground truth or no torso view."""

    name: ClassVar[str] = "spy"

    def estimate(self, trace, rng):
        assert trace.truth is None, "ground truth reached the estimator"
        assert trace.torso is not None, "the runner did not attach a torso view"
        return super().estimate(trace, rng)


@dataclass(frozen=True)
class WithPrior(ShoulderDown):
    """Records the prior it was given in its output info."""

    prior: object = None
    """A fitted prior (set by the runner)."""
    name: ClassVar[str] = "with_prior"

    def estimate(self, trace, rng):
        base = super().estimate(trace, rng)
        return Estimates(t=base.t, elbow=base.elbow, wrist=base.wrist, emitted_at=base.emitted_at,
                         info={"prior": repr(self.prior)})



@dataclass(frozen=True)
class ViewEcho(ShoulderDown):
    """ShoulderDown displaced by the torso view's orientation: its output depends on the view."""

    name: ClassVar[str] = "view_echo"

    def estimate(self, trace, rng):
        base = super().estimate(trace, rng)
        idx = np.searchsorted(trace.torso.t, base.t).clip(0, len(trace.torso.t) - 1)
        shift = 0.1 * trace.torso.quat_watch[idx, :3]
        return Estimates(t=base.t, elbow=base.elbow + shift, wrist=base.wrist + shift,
                         emitted_at=base.emitted_at)


@dataclass(frozen=True)
class Compiling(ShoulderDown):
    """ShoulderDown that calls a numba kernel per trace (its first call compiles)."""

    kernel: object = None
    """A fresh numba function (not yet compiled)."""
    name: ClassVar[str] = "compiling"

    def estimate(self, trace, rng):
        self.kernel(trace.accel.data[:, 0].copy())
        return super().estimate(trace, rng)
