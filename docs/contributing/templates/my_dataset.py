"""My dataset: a few virtual users swinging the arm smoothly, with a simulated watch IMU.

A template (docs/contributing/dataset.md): copy it to armtrak_bench/datasets/my_dataset.py and
my_dataset.yaml to conf/dataset/my_dataset.yaml, rename, and replace ``load`` with your reader.
It shows what a trace must hold (docs/conventions.md sec. 6.1): sensor streams in the watch frame
(m/s^2, rad/s, uT), the user's arm lengths, metadata, and ground truth in the torso frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import ArmLengths, forward_kinematics
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.cache import knob_hash
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.simulation.imu import ImuSpec, synthesize_imu
from armtrak_bench.types import GroundTruth, Trace

MEAN_DEG = np.array([40.0, 20.0, 30.0, 60.0, 90.0])
SWING_DEG = np.array([35.0, 15.0, 20.0, 40.0, 30.0])
"""Each joint angle swings as MEAN + SWING sin(...): inside the range of motion (sec. 3)."""


@dataclass(frozen=True)
class MyDataset(Dataset):
    """Smooth sinusoidal arm swings of ``n_users`` virtual users, one trace each."""

    name: ClassVar[str] = "my_dataset"
    test_settings: ClassVar[dict] = {}  # knob values that make the conformance test cheap, if any

    n_users: int = 2
    """Virtual users, one trace each."""
    duration_s: float = 10.0
    """Seconds per trace."""
    seed: int = 0
    """Seeds the users' arms, their motion and the sensor noise: same seed, same traces."""
    imu: ImuSpec = ImuSpec()
    """The simulated watch's sensors (dataset.imu.KNOB sets one of them)."""

    def __post_init__(self):
        where = f"dataset '{self.name}'"
        if not (isinstance(self.n_users, int) and 1 <= self.n_users <= 100):
            raise ConfigError(where, "n_users", f"{self.n_users!r} is out of range",
                              "set dataset.n_users to an integer in [1, 100]")
        if not (np.isfinite(self.duration_s) and 2.0 <= self.duration_s <= 3600.0):
            raise ConfigError(where, "duration_s", f"{self.duration_s!r} is out of range",
                              "set dataset.duration_s in [2, 3600] seconds")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(where, "seed", f"{self.seed!r} is not a non-negative integer",
                              "set dataset.seed >= 0")

    @property
    def version(self) -> str:
        # Every knob that shapes the traces, hashed stably; bump "v1" when the generator changes.
        return f"v1.{knob_hash(asdict(self))}"

    def trace_ids(self) -> list[str]:
        return [f"u{u + 1:02d}-free_form-r00" for u in range(self.n_users)]

    def load(self, trace_id: str) -> Trace:
        if trace_id not in self.trace_ids():
            raise DataError(f"dataset '{self.name}'", "trace_id", f"{trace_id!r} is not one of its traces",
                            f"use one of {self.trace_ids()}")
        user = self.trace_ids().index(trace_id)
        rng = np.random.default_rng([self.seed, user])  # per trace: loading order does not matter
        arm = ArmLengths(upper_arm=float(rng.uniform(0.27, 0.32)), forearm=float(rng.uniform(0.23, 0.27)))
        freq_hz, phase = rng.uniform(0.1, 0.4, 5), rng.uniform(0, 2 * np.pi, 5)
        t = np.arange(0.0, self.duration_s, 1.0 / self.imu.imu_rate_hz)
        theta = MEAN_DEG + SWING_DEG * np.sin(2 * np.pi * freq_hz * t[:, None] + phase)
        posture = forward_kinematics(theta, arm)
        # The torso faces east and does not move: the world frame is the torso frame (yaw 0).
        accel, gyro, mag = synthesize_imu(t, posture.wrist, posture.r_watch, self.imu, rng)
        truth = GroundTruth(t=t, elbow=posture.elbow, wrist=posture.wrist,
                            quat_watch=Rotation.from_matrix(posture.r_watch).as_quat(), yaw=np.zeros(len(t)))
        meta = {"user": f"u{user + 1:02d}", "session": "free_form", "gesture": None, "repetition": 0,
                "dataset": self.name, "dataset_version": self.version, "seed": self.seed}
        return Trace(trace_id=trace_id, arm=arm, accel=accel, gyro=gyro, mag=mag, truth=truth, meta=meta)
