"""The simulated dataset (the embedded default): virtual users, the paper's three sessions, a watch IMU.

Each virtual user has arm lengths drawn from plausible adult ranges and a personal style; each
trace is generated on demand from its own seed (``SeedSequence([seed, 1, user, session, gesture,
repetition])``), so loading one trace never generates the others and the same seed always gives
the same traces. The shoulder is fixed in the world; the torso faces a yaw psi (random per trace
by default), and can optionally turn during a trace (yaw steps at random times and a slow drift),
rotating about the vertical through the shoulder. The IMU is synthesised by ``armtrak_bench.simulation.imu``
from the wrist position and watch orientation in ECS. Ground truth is at the IMU rate, in TCS.

Presets are Hydra configs: conf/dataset/sim_quick.yaml (the default) and sim_paper.yaml.
See docs/simulator.md.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
from typing import Any, Mapping, Sequence

import numpy as np

from armtrak_bench.simulation import motion
from armtrak_bench.arm.model import PLAUSIBLE_FOREARM_M, PLAUSIBLE_UPPER_ARM_M, ArmLengths, forward_kinematics
from armtrak_bench.hashing import files_sha256
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import matrix_to_quat, rot_z
from armtrak_bench.simulation.imu import FusedSpec, ImuSpec, synthesize_fused, synthesize_imu
from armtrak_bench.datasets.skeleton import SkeletonTruthSpec, skeleton_truth
from armtrak_bench.simulation.torso_motion import TorsoSpec, apply_torso, torso_track
from armtrak_bench.types import GroundTruth, Trace
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.datasets.cache import cache_path, cached_trace, knob_hash

SIM_VERSION = "1"


def _generator_fingerprint() -> str:
    """Hash of the source code that shapes simulated traces.

    Part of every simulated dataset's version (hence of its cache keys and result keys), so that
    an edit of the generator can never serve traces cached by the old code, even when nobody
    remembered to bump SIM_VERSION (it happened once during development).
    """
    from pathlib import Path

    pkg = Path(__file__).resolve().parents[1]
    sources = [pkg / "datasets" / "simulated.py", pkg / "simulation" / "motion.py",
               pkg / "simulation" / "imu.py", pkg / "arm" / "model.py", pkg / "arm" / "frames.py",
               pkg / "simulation" / "torso_motion.py", pkg / "datasets" / "skeleton.py"]
    return files_sha256(sources, 8)


GENERATOR_FINGERPRINT = _generator_fingerprint()
"""Generator version: bump it whenever a change to motion.py, imu.py or this file alters traces."""

SESSIONS = ("free_form", "below_shoulder", "gestures")

_ID_RE = re.compile(r"u(\d{2})-(free_form|below_shoulder)-r(\d{2})|u(\d{2})-gestures-([a-z_]+)-r(\d{2})")


def _as_tuple(value: Any, cast) -> tuple:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) and not hasattr(value, "__iter__"):
        return (cast(value),)
    return tuple(cast(v) for v in value)


@dataclass(frozen=True)
class SimulatedDataset(Dataset):
    """Simulated smartwatch traces of virtual users (left arm) with exact ground truth.

    The defaults are the ``sim_quick`` preset; conf/dataset/sim_paper.yaml lists the paper's.
    """

    name: str = "sim_quick"
    """Preset name; enters the cache folder and the result keys together with ``version``."""
    n_users: int = 2
    """Number of virtual users (u01, u02, ...)."""
    sessions: tuple[str, ...] = SESSIONS
    """Which sessions to generate: any of free_form, below_shoulder, gestures."""
    free_form_s: float = 60.0
    """Duration of each free-form trace, seconds."""
    below_shoulder_s: float = 60.0
    """Duration of each elbow-below-the-shoulder trace, seconds."""
    session_repeats: int = 1
    """Free-form and below-shoulder traces per user (r00, r01, ...)."""
    gestures: tuple[str, ...] = ("eating", "boxing", "circle")
    """Gestures of the gesture session (each trace is one repetition); sim_paper has all nine."""
    gesture_repetitions: int = 1
    """Repetitions per gesture and user."""
    seed: int = 0
    """Master seed: users, motions, facing and sensor noise all derive from it."""
    imu: ImuSpec = field(default_factory=ImuSpec)
    """The watch's IMU (rates, noise densities, offsets, drift, earth field); a mapping of its knobs works too."""
    facing_yaw_deg: float | None = None
    """Torso facing yaw at the start of each trace, degrees; None draws it uniformly per trace."""
    turn_rate_per_min: float = 0.0
    """Mean number of turns (yaw steps) per minute, at random (Poisson) times; 0: no turning."""
    turn_step_deg: float = 60.0
    """Typical size of a turn, degrees (each is uniform in [0.5, 1.5] times this, random sign)."""
    turn_duration_s: float = 1.5
    """How long one turn takes, seconds (minimum-jerk profile)."""
    yaw_drift_deg_per_min: float = 0.0
    """Slow drift of the facing direction, degrees per minute (random sign per trace); 0: none."""
    hang_s: float = 1.5
    """Seconds of relaxed hang at the start of every trace (what the facing-direction module looks for)."""
    upper_arm_m: tuple[float, float] = (0.26, 0.34)
    """Range of the users' upper-arm lengths, m."""
    forearm_m: tuple[float, float] = (0.22, 0.29)
    """Range of the users' forearm lengths, m."""
    fused: FusedSpec = field(default_factory=FusedSpec)
    """The watch's own sensor fusion (imu.FusedSpec: kind none | rotation_vector |
    game_rotation_vector, rate, latency, tilt and heading errors); a mapping of its knobs works
    too. The default (kind none) emits no fused stream and leaves the traces, their version and
    their cache key as they were before this knob existed."""
    below_shoulder_free_form_steps: bool = False
    """Below-shoulder knots step as far as free-form's (a quarter of the full range of motion,
    reflected inside the below-shoulder bounds) instead of a quarter of the halved range: the
    free-form tempo (issue 14). Off: today's below-shoulder traces."""
    start_in_motion: bool = False
    """Start every trace in motion, as the real recordings do: the first ``hang_s`` plus a random
    0-3 s (free-form, below-shoulder) or 0-0.3 s (gestures) of the generated motion are cut
    away, so no trace begins with the still hang the facing-direction module looks for."""
    torso: TorsoSpec = field(default_factory=TorsoSpec)
    """Torso motion (walking bounce and sway, wander, lean, turning; torso_motion.TorsoSpec); a
    mapping of its knobs works too. The default moves nothing."""
    mounting_error_deg: float = 0.0
    """The watch's mounting error, degrees rms per axis: the sensor sits turned by a constant
    random rotation (per trace) from the forearm frame the ground truth reports, so the oracle
    orientation (which reads the truth) is off by it, as on UTD-MHAD, where the truth orientation
    is anchored to the skeleton's forearm. 0: the sensor is the truth's frame."""
    truth_skeleton: SkeletonTruthSpec = field(default_factory=SkeletonTruthSpec)
    """How the ground truth is measured (skeleton.SkeletonTruthSpec: Kinect-like joint noise, its
    frame rate, clock offset and jitter against the IMU); a mapping works too. Default: exact."""
    posture: motion.PostureSpec = field(default_factory=motion.PostureSpec)
    """Where the free-form and below-shoulder knots go (motion.PostureSpec: a mean-reverting walk
    in the free coordinate x whose stationary law N(mean_x, cov_x) is measured from people,
    ``python -m armtrak_bench.commands.torso_motion --posture``, with its own knot step
    ``step_x``: today's step in x by default, in sim_real the step that moves the wrist as far per
    knot as today's walk does); a mapping works too. Default (empty mean_x): today's walk, the
    traces bit for bit as before."""
    cache: bool = True
    """Cache generated traces on disk (paths.cache_dir()); does not change the traces."""

    def __post_init__(self):
        where = f"dataset '{self.name}'"
        if isinstance(self.imu, Mapping) or hasattr(self.imu, "items") and not isinstance(self.imu, ImuSpec):
            known = {f.name for f in fields(ImuSpec)}
            unknown = sorted(set(self.imu.keys()) - known)
            if unknown:
                raise ConfigError(where, f"imu.{unknown[0]}", "is not an IMU knob",
                                  f"use one of {', '.join(sorted(known))}")
            object.__setattr__(self, "imu", ImuSpec(**{str(k): v for k, v in self.imu.items()}))
        if not isinstance(self.imu, ImuSpec):
            raise ConfigError(where, "imu", f"is a {type(self.imu).__name__}", "give an ImuSpec or a mapping of its knobs")
        if not isinstance(self.fused, FusedSpec):
            if not hasattr(self.fused, "items"):
                raise ConfigError(where, "fused", f"is a {type(self.fused).__name__}",
                                  "give a FusedSpec or a mapping of its knobs (kind, latency_s, ...)")
            known = {f.name for f in fields(FusedSpec)}
            unknown = sorted(set(map(str, self.fused.keys())) - known)
            if unknown:
                raise ConfigError(where, f"fused.{unknown[0]}", "is not a fused-stream knob",
                                  f"use one of {', '.join(sorted(known))}")
            object.__setattr__(self, "fused", FusedSpec(**{str(k): v for k, v in self.fused.items()}))
        for knob, cls in (("torso", TorsoSpec), ("truth_skeleton", SkeletonTruthSpec), ("posture", motion.PostureSpec)):
            value = getattr(self, knob)
            if not isinstance(value, cls):
                if not hasattr(value, "items"):
                    raise ConfigError(where, knob, f"is a {type(value).__name__}",
                                      f"give a {cls.__name__} or a mapping of its knobs")
                known = {f.name for f in fields(cls)}
                unknown = sorted(set(map(str, value.keys())) - known)
                if unknown:
                    raise ConfigError(where, f"{knob}.{unknown[0]}", f"is not a {knob} knob",
                                      f"use one of {', '.join(sorted(known))}")
                object.__setattr__(self, knob, cls(**{str(k): v for k, v in value.items()}))
        for knob in ("below_shoulder_free_form_steps", "start_in_motion"):
            if not isinstance(getattr(self, knob), (bool, np.bool_)):
                raise ConfigError(where, knob, f"{getattr(self, knob)!r} is not a boolean",
                                  f"set dataset.{knob}=true or false")
        if not (isinstance(self.mounting_error_deg, (int, float)) and not isinstance(self.mounting_error_deg, bool)
                and 0.0 <= self.mounting_error_deg <= 45.0):
            raise ConfigError(where, "mounting_error_deg", f"{self.mounting_error_deg!r} is out of range",
                              "set dataset.mounting_error_deg in [0, 45] degrees (0: none)")
        object.__setattr__(self, "sessions", _as_tuple(self.sessions, str))
        object.__setattr__(self, "gestures", _as_tuple(self.gestures, str))
        object.__setattr__(self, "upper_arm_m", _as_tuple(self.upper_arm_m, float))
        object.__setattr__(self, "forearm_m", _as_tuple(self.forearm_m, float))
        if not re.fullmatch(r"[A-Za-z0-9_.\-]+", str(self.name)):
            raise ConfigError(where, "name", "is not a safe name", "use letters, digits, '_', '-', '.'")
        for knob, lo, hi in (("n_users", 1, 99), ("session_repeats", 1, 99), ("gesture_repetitions", 0, 99)):
            v = getattr(self, knob)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not lo <= v <= hi:
                raise ConfigError(where, knob, f"{v!r} is out of range", f"set dataset.{knob} to an integer in [{lo}, {hi}]")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(where, "seed", f"{self.seed!r} is not a non-negative integer", "set dataset.seed >= 0")
        bad = [s for s in self.sessions if s not in SESSIONS]
        if bad or len(set(self.sessions)) != len(self.sessions):
            raise ConfigError(where, "sessions", f"{list(self.sessions)!r} has unknown or repeated entries",
                              f"choose distinct sessions from {', '.join(SESSIONS)}")
        bad = [g for g in self.gestures if g not in motion.GESTURES]
        if bad or len(set(self.gestures)) != len(self.gestures):
            raise ConfigError(where, "gestures", f"{bad or list(self.gestures)!r} unknown or repeated",
                              f"choose distinct gestures from {', '.join(motion.GESTURES)}")
        for knob in ("free_form_s", "below_shoulder_s"):
            v = getattr(self, knob)
            if not (isinstance(v, (int, float)) and 5.0 <= v <= 3600.0):
                raise ConfigError(where, knob, f"{v!r} is out of range", f"set dataset.{knob} in [5, 3600] seconds")
        for knob, hi in (("turn_rate_per_min", 30.0), ("turn_step_deg", 180.0), ("yaw_drift_deg_per_min", 360.0)):
            v = getattr(self, knob)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and 0.0 <= v <= hi):
                raise ConfigError(where, knob, f"{v!r} is out of range", f"set dataset.{knob} in [0, {hi}]")
        if not (isinstance(self.turn_duration_s, (int, float)) and 0.2 <= self.turn_duration_s <= 10.0):
            raise ConfigError(where, "turn_duration_s", f"{self.turn_duration_s!r} is out of range",
                              "set dataset.turn_duration_s in [0.2, 10] seconds")
        if not (isinstance(self.hang_s, (int, float)) and 0.2 <= self.hang_s <= 10.0):
            raise ConfigError(where, "hang_s", f"{self.hang_s!r} is out of range", "set dataset.hang_s in [0.2, 10] seconds")
        if self.facing_yaw_deg is not None and not np.isfinite(self.facing_yaw_deg):
            raise ConfigError(where, "facing_yaw_deg", "is not finite", "give degrees, or null for random")
        for knob, (plo, phi) in (("upper_arm_m", PLAUSIBLE_UPPER_ARM_M), ("forearm_m", PLAUSIBLE_FOREARM_M)):
            rng_ = getattr(self, knob)
            if len(rng_) != 2 or not plo <= rng_[0] <= rng_[1] <= phi:
                raise ConfigError(where, knob, f"{list(rng_)!r} is not a plausible [min, max] in metres",
                                  f"give two lengths with {plo} <= min <= max <= {phi}")

    # -- identity ---------------------------------------------------------------------------

    def knobs(self) -> dict[str, Any]:
        """Every knob that shapes the traces (``cache`` does not)."""
        d = asdict(self)
        d.pop("cache")
        if self.fused.kind == "none":
            d.pop("fused")  # the traces do not depend on it: keep the knob hash of older versions
        # The sim_real knobs, at their defaults, keep the knob hash of the versions before them.
        defaults = {"below_shoulder_free_form_steps": False, "start_in_motion": False,
                    "mounting_error_deg": 0.0}
        for name, off in defaults.items():
            if d[name] == off:
                d.pop(name)
        if self.torso == TorsoSpec():
            d.pop("torso")
        if self.truth_skeleton == SkeletonTruthSpec():
            d.pop("truth_skeleton")
        if self.posture == motion.PostureSpec():
            d.pop("posture")
        return d

    @cached_property
    def version(self) -> str:
        """Generator version, generator source fingerprint and knob hash: changes whenever the
        traces would."""
        return f"{SIM_VERSION}.{GENERATOR_FINGERPRINT}.{knob_hash(self.knobs())}"

    @cached_property
    def _ids(self) -> tuple[str, ...]:
        ids = []
        for u in range(1, self.n_users + 1):
            for session in ("free_form", "below_shoulder"):
                if session in self.sessions:
                    ids += [f"u{u:02d}-{session}-r{r:02d}" for r in range(self.session_repeats)]
            if "gestures" in self.sessions:
                ids += [f"u{u:02d}-gestures-{g}-r{r:02d}" for g in self.gestures
                        for r in range(self.gesture_repetitions)]
        return tuple(ids)

    def trace_ids(self) -> list[str]:
        return list(self._ids)

    def total_duration_estimate_s(self) -> float:
        """Seconds of data, gestures counted at about 7 s each (for planning, no generation)."""
        per_user = 0.0
        if "free_form" in self.sessions:
            per_user += self.free_form_s * self.session_repeats
        if "below_shoulder" in self.sessions:
            per_user += self.below_shoulder_s * self.session_repeats
        if "gestures" in self.sessions:
            per_user += 7.0 * len(self.gestures) * self.gesture_repetitions
        return per_user * self.n_users

    # -- users -------------------------------------------------------------------------------

    def user_arm(self, user: int) -> ArmLengths:
        """Arm lengths of user ``user`` (1-based): both limbs follow one body size, with some spread."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0, user]))
        size = rng.random()
        lengths = []
        for lo, hi in (self.upper_arm_m, self.forearm_m):
            frac = float(np.clip(size + rng.normal(0.0, 0.15), 0.0, 1.0))
            lengths.append(lo + (hi - lo) * frac)
        return ArmLengths(upper_arm=round(lengths[0], 4), forearm=round(lengths[1], 4))

    def user_style(self, user: int) -> motion.Style:
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0, user, 1]))
        return motion.user_style(rng)

    # -- traces ------------------------------------------------------------------------------

    def load(self, trace_id: str) -> Trace:
        if trace_id not in set(self._ids):
            some = ", ".join(self._ids[:3])
            raise DataError(f"dataset '{self.name}'", "trace_id", f"{trace_id!r} is not one of its "
                            f"{len(self._ids)} traces", f"pick an id from trace_ids(), e.g. {some}")
        key = f"{self.name}/{self.version}/{trace_id}"
        return cached_trace(cache_path(self.name, self.version, trace_id), key,
                            lambda: self.generate(trace_id), enabled=self.cache)

    def _parse(self, trace_id: str) -> tuple[int, str, str | None, int]:
        m = _ID_RE.fullmatch(trace_id)
        if m is None:
            raise DataError(f"dataset '{self.name}'", "trace_id", f"{trace_id!r} is malformed",
                            "use ids like u01-free_form-r00 or u03-gestures-eating-r04")
        if m.group(1):
            return int(m.group(1)), m.group(2), None, int(m.group(3))
        return int(m.group(4)), "gestures", m.group(5), int(m.group(6))

    def yaw_track(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Facing yaw psi(t), rad, unwrapped: start yaw, slow drift, and minimum-jerk turns (C2)."""
        psi0 = (np.radians(self.facing_yaw_deg) if self.facing_yaw_deg is not None
                else rng.uniform(0.0, 2.0 * np.pi))
        drift_sign = 1.0 if rng.random() < 0.5 else -1.0
        psi = psi0 + drift_sign * np.radians(self.yaw_drift_deg_per_min) / 60.0 * t
        if self.turn_rate_per_min > 0:
            start = self.hang_s  # no turn while the trace's first relaxed hang lasts
            while True:
                start += rng.exponential(60.0 / self.turn_rate_per_min)
                if start >= t[-1]:
                    break
                step = np.radians(self.turn_step_deg) * rng.uniform(0.5, 1.5) * (1.0 if rng.random() < 0.5 else -1.0)
                psi = psi + step * motion.min_jerk((t - start) / self.turn_duration_s)
                start += self.turn_duration_s
        return psi

    @property
    def _real_effects(self) -> bool:
        """True when any sim_real knob changes the traces (they then draw from their own seeds)."""
        return bool(self.start_in_motion or self.torso.active or self.mounting_error_deg > 0
                    or self.truth_skeleton.active)

    def _lead_s(self, session: str, rng: np.random.Generator) -> float:
        """Seconds cut from the start of a trace that starts in motion (0 when it does not)."""
        if not self.start_in_motion:
            return 0.0
        extra = 0.3 if session == "gestures" else 3.0
        return float(self.hang_s + rng.uniform(0.0, extra))

    def generate(self, trace_id: str) -> Trace:
        """Generate one trace from scratch (``load`` adds the cache)."""
        user, session, gesture, rep = self._parse(trace_id)
        session_idx = SESSIONS.index(session)
        gesture_idx = motion.GESTURES.index(gesture) + 1 if gesture else 0
        ss = np.random.SeedSequence([self.seed, 1, user, session_idx, gesture_idx, rep])
        motion_rng, yaw_rng, imu_rng = (np.random.default_rng(s) for s in ss.spawn(3))
        # The sim_real effects draw from a sequence of their own, so that switching them on or off
        # never changes what the other generators draw.
        real = np.random.SeedSequence([self.seed, 2, user, session_idx, gesture_idx, rep])
        start_rng, torso_rng, mount_rng, truth_rng = (np.random.default_rng(s) for s in real.spawn(4))
        lead = self._lead_s(session, start_rng)
        arm = self.user_arm(user)
        style = self.user_style(user)
        fs = self.imu.imu_rate_hz
        if session == "free_form":
            traj = motion.free_form(self.free_form_s + lead, arm, motion_rng, rate_hz=fs, hang_s=self.hang_s,
                                    style=style, posture=self.posture)
        elif session == "below_shoulder":
            traj = motion.below_shoulder(self.below_shoulder_s + lead, arm, motion_rng, rate_hz=fs,
                                         hang_s=self.hang_s, style=style,
                                         free_form_steps=self.below_shoulder_free_form_steps,
                                         posture=self.posture)
        else:
            rep_style = motion.repetition_style(style, motion_rng)
            traj = motion.gesture(gesture, arm, motion_rng, style=rep_style, repetition=rep, rate_hz=fs,
                                  hang_s=self.hang_s)
        theta = traj.theta_deg
        if lead > 0:
            i0 = min(int(round(lead * fs)), len(traj.t) - int(2 * fs))  # keep at least 2 s
            theta = theta[max(i0, 0):]
            t = np.arange(theta.shape[0]) / fs
        else:
            t = traj.t
        post = forward_kinematics(theta, arm)
        psi = self.yaw_track(t, yaw_rng)
        elbow_tcs, wrist_tcs, r_watch_tcs = post.elbow, post.wrist, post.r_watch
        shoulder_ecs = np.zeros((len(t), 3))
        r_lean = None
        if self.torso.active:
            track = torso_track(t, self.torso, torso_rng)
            psi = psi + track.yaw_extra
            moved = apply_torso(track, psi, self.torso, post.elbow, post.wrist, post.r_watch)
            elbow_tcs, wrist_tcs, r_watch_tcs = moved["elbow_tcs"], moved["wrist_tcs"], moved["r_watch_tcs"]
            shoulder_ecs, r_lean = moved["shoulder_ecs"], track.r_lean
        r_ecs_tcs = rot_z(psi)
        wrist_ecs = np.einsum("nij,nj->ni", r_ecs_tcs, wrist_tcs)  # shoulder at the ECS origin ...
        if self.torso.active:
            wrist_ecs = shoulder_ecs + wrist_ecs  # ... unless the torso carries it
        r_watch_ecs = r_ecs_tcs @ r_watch_tcs
        r_sensor_ecs = r_watch_ecs
        if self.mounting_error_deg > 0:
            from scipy.spatial.transform import Rotation

            mount = Rotation.from_rotvec(mount_rng.normal(0.0, np.radians(self.mounting_error_deg), 3)).as_matrix()
            r_sensor_ecs = r_watch_ecs @ mount  # the sensor's axes, turned in the watch's own frame
        accel, gyro, mag = synthesize_imu(t, wrist_ecs, r_sensor_ecs, self.imu, imu_rng)
        if self.truth_skeleton.active:
            right = np.array([0.0, -self.truth_skeleton.shoulder_width_m, 0.0])
            right_tcs = np.broadcast_to(right, (len(t), 3)) if r_lean is None else r_lean @ right
            joints = {"left_shoulder": shoulder_ecs,
                      "right_shoulder": shoulder_ecs + np.einsum("nij,nj->ni", r_ecs_tcs, right_tcs),
                      "left_elbow": shoulder_ecs + np.einsum("nij,nj->ni", r_ecs_tcs, elbow_tcs),
                      "left_wrist": wrist_ecs}
            sk = skeleton_truth(t, joints, r_watch_ecs, self.truth_skeleton, truth_rng)
            truth = GroundTruth(t=sk["t"], elbow=sk["elbow"], wrist=sk["wrist"], quat_watch=matrix_to_quat(sk["r_watch"]),
                                yaw=sk["yaw"])
        else:
            truth = GroundTruth(t=t, elbow=elbow_tcs, wrist=wrist_tcs, quat_watch=matrix_to_quat(r_watch_tcs), yaw=psi)
        fused = {}
        if self.fused.kind != "none":
            # Its own child seed, spawned after the three above: the other streams stay the same.
            fused_rng = np.random.default_rng(ss.spawn(1)[0])
            fused["rotation_vector"] = synthesize_fused(t, r_sensor_ecs, self.fused, fused_rng)
        meta = {
            "user": f"u{user:02d}", "session": session, "gesture": gesture, "repetition": rep,
            "dataset": self.name, "dataset_version": self.version, "seed": int(self.seed),
            "generator": traj.label, "facing_yaw0_deg": float(np.degrees(psi[0])),
            **{k: v for k, v in traj.info.items()},
        }
        if self._real_effects:
            meta["start_cut_s"] = float(lead)
            if self.torso.active:
                meta["torso_walking"] = bool(track.walking)
        if lead > 0:
            for k in ("draw_start_s", "draw_end_s"):
                if k in meta:
                    meta[k] = float(meta[k] - lead)
        if fused:
            meta["rotation_vector_kind"] = self.fused.kind
        return Trace(trace_id=trace_id, arm=arm, accel=accel, gyro=gyro, mag=mag, truth=truth, meta=meta,
                     fused=fused)
