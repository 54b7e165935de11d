"""Joint-angle trajectory generators: free-form, elbow below the shoulder, and nine gestures.

Every trajectory is twice continuously differentiable in time (the IMU differentiates positions
twice), stays strictly inside the range of motion, and keeps human speeds (elbow <= 2 m/s, wrist
<= 4 m/s, checked on the forward kinematics of the user's arm). Two constructions:

- **free-form / below-shoulder**: a cubic spline (zero velocity at both ends) through random
  postures at irregular knots, in an unbounded coordinate x with theta = lo + (hi - lo)(1 + tanh x)/2,
  so that the spline can never leave the range. Knot intervals where the arm would be too fast are
  stretched (a few passes), and a final uniform time scaling (exact for a spline with zero-velocity
  ends) guarantees the limits.
- **gestures**: a sequence of segments, each a function of a phase u in [0, 1] traversed with the
  minimum-jerk time law u = 10 s^3 - 15 s^4 + 6 s^5 (Flash and Hogan 1985: human point-to-point
  movements follow it). Velocity and acceleration vanish at every segment end, so the concatenation
  is C2. Joint segments interpolate two postures; path segments (drawn shapes, digits) follow a wrist
  path in TCS through numerical inverse kinematics (scipy least_squares, warm-started) at a
  keyframe rate, splined in x. Since positions depend on the phase only, a segment's peak speed is
  exactly inversely proportional to its duration: each segment is lengthened just enough.

Variation: a ``Style`` per user (posture offsets, amplitude, tempo, where in front of the body the
shapes are drawn) combined with a smaller per-repetition jitter, plus random cycle counts.
All randomness comes from the np.random.Generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares

from armtrak_bench.arm.model import RANGE_OF_MOTION_DEG, ArmLengths, forward_kinematics
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import rot_x, rot_y, rot_z

MAX_ELBOW_SPEED_MPS = 2.0
"""Human elbow speed limit, m/s."""
MAX_WRIST_SPEED_MPS = 4.0
"""Human wrist speed limit, m/s."""
SPEED_SAFETY = 0.97
"""Generators aim at this fraction of the limits, so that sampling never lands above them."""

FULL_BOUNDS_DEG = RANGE_OF_MOTION_DEG.copy()
"""Bounds of the free-form session: the whole range of motion."""
BELOW_SHOULDER_BOUNDS_DEG = RANGE_OF_MOTION_DEG.copy()
# Elbow z = -l_u cos(theta1) cos(theta2) < 0 exactly when |theta1| < 90 and |theta2| < 90; 80
# keeps the elbow clearly below the shoulder (at least l_u * sin(10 deg)^2 ~ 1 cm).
BELOW_SHOULDER_BOUNDS_DEG[0, 1] = 80.0
BELOW_SHOULDER_BOUNDS_DEG[1, 1] = 80.0

_MARGIN_FRACTION = 0.005  # knots stay this fraction of each range away from its ends

HANG_DEG = np.array([0.0, 5.0, 0.0, 5.0, 90.0])
"""The relaxed hang every trace starts in (arm down, palm toward the thigh; docs/conventions.md sec. 3)."""

GESTURES = ("eating", "drinking", "boxing", "basketball", "weight_lifting", "circle", "triangle",
            "square", "digits")
"""The nine predefined gestures of the paper's third session."""


@dataclass(frozen=True)
class JointTrajectory:
    """Joint angles sampled at a fixed rate from t = 0."""

    t: np.ndarray
    """(N,) seconds."""
    theta_deg: np.ndarray
    """(N, 5) degrees, inside the range of motion."""
    label: str
    """Generator name, e.g. 'free_form' or 'gestures/eating'."""
    info: dict = field(default_factory=dict)
    """JSON-able extras, e.g. {'digit': 3, 'cycles': 4}."""


@dataclass(frozen=True)
class Style:
    """How one user (and one repetition) performs the gestures."""

    offset_deg: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    """Added to every posture of a joint-space gesture, degrees."""
    amplitude: float = 1.0
    """Scales excursions around the gesture's base posture and the size of drawn shapes."""
    tempo: float = 1.0
    """Multiplies every nominal duration (> 1: slower)."""
    center_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Shift of the drawing plane's centre in TCS, m."""
    clockwise: bool = False
    """Direction in which circles are drawn."""

    def __post_init__(self):
        if not (0.3 <= self.amplitude <= 3.0 and 0.2 <= self.tempo <= 5.0):
            raise ConfigError("motion style", "amplitude/tempo",
                              f"amplitude {self.amplitude!r} or tempo {self.tempo!r} is out of range",
                              "keep amplitude in [0.3, 3] and tempo in [0.2, 5]")


def user_style(rng: np.random.Generator) -> Style:
    """A user's own way of moving: posture offsets ~6 deg, amplitude and tempo ~10-15 %."""
    return Style(offset_deg=tuple(rng.normal(0.0, 6.0, 5)), amplitude=float(np.exp(rng.normal(0, 0.10))),
                 tempo=float(np.exp(rng.normal(0.0, 0.15))), center_offset_m=tuple(rng.normal(0, 0.03, 3)),
                 clockwise=bool(rng.random() < 0.5))


def repetition_style(user: Style, rng: np.random.Generator) -> Style:
    """One repetition by that user: half the user-level spread again, around the user's style."""
    return Style(offset_deg=tuple(np.asarray(user.offset_deg) + rng.normal(0.0, 3.0, 5)),
                 amplitude=float(user.amplitude * np.exp(rng.normal(0.0, 0.06))),
                 tempo=float(user.tempo * np.exp(rng.normal(0.0, 0.08))),
                 center_offset_m=tuple(np.asarray(user.center_offset_m) + rng.normal(0, 0.015, 3)),
                 clockwise=user.clockwise)


# ---------------------------------------------------------------------------------------------
# Helpers: bounded coordinates, speeds, minimum jerk
# ---------------------------------------------------------------------------------------------

def _clip_inside(theta: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    lo, hi = bounds[:, 0], bounds[:, 1]
    m = _MARGIN_FRACTION * (hi - lo)
    return np.clip(theta, lo + m, hi - m)


def to_free(theta_deg: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Joint angles -> unbounded x with theta = lo + (hi - lo)(1 + tanh x) / 2 (clipped inside first)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    u = (_clip_inside(np.asarray(theta_deg, float), bounds) - lo) / (hi - lo)
    return np.arctanh(2.0 * u - 1.0)


def from_free(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Inverse of ``to_free``: any x maps strictly inside the bounds (a smooth, C-infinity map)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return lo + (hi - lo) * 0.5 * (1.0 + np.tanh(x))


def joint_speeds(t: np.ndarray, theta_deg: np.ndarray, arm: ArmLengths) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist speeds (N,), m/s, by central differences of the forward kinematics."""
    post = forward_kinematics(theta_deg, arm)
    v_e = np.linalg.norm(np.gradient(post.elbow, t, axis=0), axis=1)
    v_w = np.linalg.norm(np.gradient(post.wrist, t, axis=0), axis=1)
    return v_e, v_w


def _speed_ratio(v_e: np.ndarray, v_w: np.ndarray) -> np.ndarray:
    """Per sample, how far above the (safety-scaled) limits the arm moves (<= 1: fine)."""
    return np.maximum(v_e / (SPEED_SAFETY * MAX_ELBOW_SPEED_MPS), v_w / (SPEED_SAFETY * MAX_WRIST_SPEED_MPS))


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk phase 10 s^3 - 15 s^4 + 6 s^5 on [0, 1]: zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _reflect(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Fold values back into [lo, hi] like a ball bouncing between walls."""
    span = hi - lo
    y = np.mod(v - lo, 2.0 * span)
    return lo + np.where(y > span, 2.0 * span - y, y)


def _grid(duration: float, rate_hz: float) -> np.ndarray:
    n = int(np.floor(duration * rate_hz + 1e-9)) + 1
    return np.arange(n) / rate_hz


def _hang_posture(rng: np.random.Generator, bounds: np.ndarray) -> np.ndarray:
    """A relaxed hang with a little personal variation (arm a few degrees off the body, slightly bent)."""
    jitter = np.array([rng.normal(0, 3.0), rng.normal(0, 2.0), rng.normal(0, 5.0), rng.uniform(-3, 5),
                       rng.normal(0, 5.0)])
    return _clip_inside(HANG_DEG + jitter, bounds)


# ---------------------------------------------------------------------------------------------
# Free-form sessions
# ---------------------------------------------------------------------------------------------

TODAY_STEP_X = 0.755
"""Today's free-form knot step in the free coordinate x, in effect: the rms knot-to-knot step of
today's walk (a normal step of a quarter of each joint's range, reflected at the bounds, without
its returns to the hang) over a long walk, the same on every joint (0.75-0.76), measured by
``today_rms_knot_step_x`` (tests/unit/test_posture_knob.py holds the two together). It is 0.5
only at the centre of the range (d theta / d x = (hi - lo) / 2 there); nearer the bounds a step
of a quarter of the range is a larger step in x."""


@dataclass(frozen=True)
class PostureSpec:
    """Where free-form knots go: a mean-reverting walk in the free coordinate x of ``to_free`` (the
    full range of motion) whose stationary law is N(mean_x, cov_x), measured from people
    (``python -m armtrak_bench.commands.torso_motion --posture``). Empty mean_x: off, today's
    walk (a normal step of a quarter of each joint's range, reflected at the bounds)."""

    mean_x: tuple[float, ...] = ()
    """Mean of the knots' free coordinate x (5 values, theta1..theta5); empty: off."""
    cov_x: tuple[tuple[float, ...], ...] = ()
    """Covariance of x (5 x 5, symmetric positive definite); empty exactly when mean_x is."""
    step_x: float = TODAY_STEP_X
    """RMS knot-to-knot step in x, per joint, averaged over the joints, in the walk's stationary
    state. Default: today's rms step in x (``TODAY_STEP_X``, 0.755). The same x step moves the arm
    farther where the law sits mid-range (there d theta / d x is largest): sim_real sets the step
    whose rms WRIST step per knot is today's (``wrist_matched_step_x``, printed by ``--posture``).
    It fixes the walk's reversion: x' = m + a (x - m) + sqrt(1 - a^2) L e, L L^T = cov_x,
    a = 1 - 5 step_x^2 / (2 trace(cov_x)), since E|x'_j - x_j|^2 = 2 (1 - a) cov_jj in the stationary
    state, whose mean over the 5 joints is then step_x^2; where the law is too narrow for that
    step, a = 0 (independent draws, smaller steps)."""

    def __post_init__(self):
        where = "posture spec"
        for name, fix in (("mean_x", "give dataset.posture.mean_x as 5 numbers (theta1..theta5), or leave it "
                                     "and dataset.posture.cov_x empty"),
                          ("cov_x", "give dataset.posture.cov_x as 5 rows of 5 numbers, or leave it and "
                                    "dataset.posture.mean_x empty")):
            value = getattr(self, name)
            try:
                conv = (tuple(float(v) for v in value) if name == "mean_x"
                        else tuple(tuple(float(v) for v in row) for row in value))
            except (TypeError, ValueError) as exc:
                raise ConfigError(where, name, f"{value!r} is not {'a list' if name == 'mean_x' else 'rows'} "
                                  f"of numbers ({exc})", fix) from None
            object.__setattr__(self, name, conv)
        mean, cov = self.mean_x, self.cov_x
        if not (isinstance(self.step_x, (int, float)) and not isinstance(self.step_x, bool)
                and np.isfinite(self.step_x) and 0.0 < self.step_x <= 3.0):
            raise ConfigError(where, "step_x", f"{self.step_x!r} is out of range",
                              f"set dataset.posture.step_x in (0, 3] ({TODAY_STEP_X}: today's step in x)")
        if not mean and not cov:
            return
        if len(mean) != 5 or not np.all(np.isfinite(mean)) or np.any(np.abs(mean) > 5.0):
            raise ConfigError(where, "mean_x", f"{list(mean)!r} is not 5 finite values in [-5, 5]",
                              "give dataset.posture.mean_x as the mean of x for theta1..theta5 (or leave "
                              "both dataset.posture.mean_x and dataset.posture.cov_x empty)")
        c = np.asarray(cov, float) if cov and all(len(r) == 5 for r in cov) else None
        if c is None or c.shape != (5, 5) or not np.all(np.isfinite(c)) or not np.allclose(c, c.T, atol=1e-9):
            raise ConfigError(where, "cov_x", "is not a symmetric 5 x 5 matrix of finite numbers",
                              "give dataset.posture.cov_x as 5 rows of 5 values (or leave both "
                              "dataset.posture.mean_x and dataset.posture.cov_x empty)")
        if np.linalg.eigvalsh(c).min() <= 1e-9:
            raise ConfigError(where, "cov_x", "is not positive definite",
                              "give dataset.posture.cov_x with positive eigenvalues (measured over enough frames)")

    @property
    def active(self) -> bool:
        return bool(self.mean_x)

    @property
    def reversion(self) -> float:
        """The walk's coefficient a in [0, 1) (see ``step_x``)."""
        tr = float(np.trace(np.asarray(self.cov_x)))
        return float(np.clip(1.0 - 5.0 * self.step_x ** 2 / (2.0 * tr), 0.0, 1.0 - 1e-9))


def posture_step(x_prev: np.ndarray, spec: PostureSpec, rng: np.random.Generator) -> np.ndarray:
    """One knot of the mean-reverting walk in x (5,): stationary law N(mean_x, cov_x), which it
    keeps exactly (a^2 cov + (1 - a^2) cov = cov). Draws 5 standard normals, as today's step does."""
    mean = np.asarray(spec.mean_x)
    a = spec.reversion
    chol = np.linalg.cholesky(np.asarray(spec.cov_x))
    return mean + a * (np.asarray(x_prev, float) - mean) + np.sqrt(1.0 - a * a) * (chol @ rng.normal(0.0, 1.0, 5))


def _today_step(prev: np.ndarray, step_std: np.ndarray, bounds: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Today's free-form knot step: a normal step of ``step_std`` per joint, reflected at the bounds."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return _clip_inside(_reflect(prev + rng.normal(0.0, 1.0, 5) * step_std, lo, hi), bounds)


def _fold_knot(x: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """The knot placed for the walk's state x (full-range free coordinate): folded inside ``bounds``
    (below-shoulder) as today's walk folds its steps, then kept off the bounds' ends."""
    return _clip_inside(_reflect(from_free(x, FULL_BOUNDS_DEG), bounds[:, 0], bounds[:, 1]), bounds)


def today_knot_walk(n_knots: int, rng: np.random.Generator, bounds: np.ndarray = FULL_BOUNDS_DEG) -> np.ndarray:
    """(n_knots, 5) knots of today's free-form walk (``_today_step``, steps of a quarter of each
    range) from the hang, without the returns to the hang: the walk the posture knob replaces."""
    step_std = 0.25 * (bounds[:, 1] - bounds[:, 0])
    knots = np.empty((n_knots, 5))
    knots[0] = _clip_inside(HANG_DEG, bounds)
    for i in range(1, n_knots):
        knots[i] = _today_step(knots[i - 1], step_std, bounds, rng)
    return knots


def posture_knot_walk(spec: PostureSpec, n_knots: int, rng: np.random.Generator,
                      bounds: np.ndarray = FULL_BOUNDS_DEG) -> np.ndarray:
    """(n_knots, 5) knots of the posture walk (``posture_step`` on the state x, ``_fold_knot`` for
    the knot placed), started at the mean: what ``free_form`` places, without its first hang."""
    mean, a = np.asarray(spec.mean_x, float), spec.reversion
    chol = np.linalg.cholesky(np.asarray(spec.cov_x))
    drive = np.sqrt(1.0 - a * a) * (rng.normal(0.0, 1.0, (max(n_knots - 1, 0), 5)) @ chol.T)  # posture_step's draws
    x = np.empty((n_knots, 5))
    x[0] = mean
    for i in range(1, n_knots):
        x[i] = mean + a * (x[i - 1] - mean) + drive[i - 1]
    return _fold_knot(x, bounds)


def rms_knot_step_x(knots_deg: np.ndarray, bounds: np.ndarray = FULL_BOUNDS_DEG) -> float:
    """RMS knot-to-knot step of knots (K, 5) in the free coordinate x of ``bounds``, over the
    steps and the 5 joints (the quantity ``PostureSpec.step_x`` sets)."""
    return float(np.sqrt(np.mean(np.diff(to_free(knots_deg, bounds), axis=0) ** 2)))


def rms_knot_step_wrist_m(knots_deg: np.ndarray, arm: ArmLengths) -> float:
    """RMS knot-to-knot displacement of the wrist (m) of knots (K, 5) on ``arm``."""
    w = forward_kinematics(np.asarray(knots_deg, float), arm).wrist
    return float(np.sqrt(np.mean(np.sum(np.diff(w, axis=0) ** 2, axis=1))))


def today_rms_knot_step_x(n_knots: int = 50000, seed: int = 0) -> float:
    """Today's rms knot step in x (``TODAY_STEP_X``), measured on a long walk of today's steps."""
    return rms_knot_step_x(today_knot_walk(n_knots, np.random.default_rng(seed)))


def wrist_matched_step_x(spec: PostureSpec, arm: ArmLengths, n_knots: int = 20000, seed: int = 0) -> float:
    """The ``step_x`` at which the posture walk of ``spec`` (full range) moves the wrist of ``arm``
    as far per knot, rms, as today's walk does: bisection on step_x (the wrist step grows with it;
    both walks on their own fixed draws, seeded by ``seed``), to 0.001."""
    from dataclasses import replace

    target = rms_knot_step_wrist_m(today_knot_walk(n_knots, np.random.default_rng(seed)), arm)

    def wrist(step):
        return rms_knot_step_wrist_m(posture_knot_walk(replace(spec, step_x=step), n_knots,
                                                       np.random.default_rng(seed)), arm)

    lo, hi = 0.01, 3.0
    if wrist(hi) < target:
        return hi
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if wrist(mid) < target else (lo, mid)
    return round(0.5 * (lo + hi), 3)


def _spline_trajectory(knot_t: np.ndarray, knot_theta: np.ndarray, bounds: np.ndarray, arm: ArmLengths,
                       rate_hz: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample a bounded C2 spline through the knots on [0, duration], with human speeds enforced.

    Knots 0 and 1 must hold the same posture (the starting hang), which is then held exactly for
    the first 60 % of that interval.
    """
    x = to_free(knot_theta, bounds)
    times = np.asarray(knot_t, float) - knot_t[0]
    t = _grid(duration, rate_hz)

    def sample(times_):
        spl = CubicSpline(times_, x, axis=0, bc_type="clamped")
        # The first two knots are the starting hang: blend from the exact posture (at rest) into
        # the spline with a minimum-jerk weight, which keeps the result C2. The blend window is
        # tied to the knot times so that the uniform time scaling below stays exact.
        w = min_jerk((t - 0.6 * times_[1]) / (0.4 * times_[1]))[:, None]
        theta_ = from_free(x[0] + w * (spl(t) - x[0]), bounds)
        return theta_, _speed_ratio(*joint_speeds(t, theta_, arm))

    theta, ratio = sample(times)
    for _ in range(6):  # local stretching: the knot intervals where the arm is too fast
        if ratio.max() <= 1.0:
            break
        seg = np.ones(len(times) - 1)
        idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(seg) - 1)
        np.maximum.at(seg, idx, ratio)
        # neighbours share some of the stretch, so that the spline does not ring at the change
        neighbours = np.maximum(np.r_[1.0, seg[:-1]], np.r_[seg[1:], 1.0])
        seg = np.maximum(seg, np.sqrt(neighbours))
        times = np.r_[0.0, np.cumsum(np.diff(times) * seg)]
        theta, ratio = sample(times)
    if ratio.max() > 1.0:
        # Exact guarantee: scaling every knot time by c scales all velocities by 1/c (a clamped
        # spline commutes with a linear change of time), and [0, duration] then covers only the
        # first 1/c of the old span, so the maximum can only drop.
        theta, ratio = sample(times * ratio.max())
    return t, theta


def free_form(duration_s: float, arm: ArmLengths, rng: np.random.Generator, *, rate_hz: float = 200.0,
              below_shoulder: bool = False, hang_s: float = 1.5, style: Style | None = None,
              free_form_steps: bool = False, posture: PostureSpec | None = None) -> JointTrajectory:
    """Smooth random arm movement for duration_s seconds, starting from a relaxed hang.

    Knots every 0.5-1.4 s (times the style's tempo) step from the previous posture by a normal
    step of a quarter of each joint's range (reflected at the bounds); with probability 0.08 a knot
    returns to the relaxed hang and holds it, as people let the arm drop now and then (which is
    also what the facing-direction module waits for). ``below_shoulder`` restricts theta1 and
    theta2 to <= 80 deg, which keeps the elbow below the shoulder.

    ``free_form_steps`` (below-shoulder only) draws the knot steps from a quarter of the FULL
    range of motion, as free-form does, instead of a quarter of the halved below-shoulder range
    of theta1 and theta2: the knots then move as far (and the arm as fast) as in free-form,
    reflected inside the below-shoulder bounds (issue 14: 0.52 against 0.87 m/s^2 of elbow
    acceleration otherwise). Off, the draws are those of before, bit for bit.

    ``posture`` (a ``PostureSpec`` with a mean): the non-hang knots follow its mean-reverting
    walk in the free coordinate x of the FULL range (``posture_step``), the people's posture
    distribution, instead of today's uniform-ish walk. The walk's state is the unfolded x (its
    law N(mean_x, cov_x)); the knot placed is its angle, below-shoulder folding theta1 and theta2
    back inside its bounds (``_reflect``) as today's walk does: there the knots' law is that fold
    of the full-range law, not N(mean_x, cov_x) itself. The knot times are today's; the
    returns to the hang are left out (whatever rests the people took are in the measured law:
    kept, they put 11 % of the time at a straight elbow, against 0-1 % in the clips and UTD-MHAD).
    None or off: today's draws, bit for bit.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ConfigError("motion free_form", "duration_s", f"{duration_s!r} is not positive",
                          "give a positive duration in seconds")
    times, postures, bounds = _free_form_knots(duration_s, rng, below_shoulder=below_shoulder, hang_s=hang_s,
                                               style=style, free_form_steps=free_form_steps, posture=posture)
    t, theta = _spline_trajectory(times, postures, bounds, arm, rate_hz, duration_s)
    return JointTrajectory(t=t, theta_deg=theta, label="below_shoulder" if below_shoulder else "free_form")


def _free_form_knots(duration_s: float, rng: np.random.Generator, *, below_shoulder: bool = False,
                     hang_s: float = 1.5, style: Style | None = None, free_form_steps: bool = False,
                     posture: PostureSpec | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The knots ``free_form`` splines through: times (K,), postures (K, 5) and the session's bounds."""
    style = style or Style()
    bounds = BELOW_SHOULDER_BOUNDS_DEG if below_shoulder else FULL_BOUNDS_DEG
    step_bounds = FULL_BOUNDS_DEG if (below_shoulder and free_form_steps) else bounds
    step_std = 0.25 * (step_bounds[:, 1] - step_bounds[:, 0])
    walk = posture is not None and posture.active
    hang = _hang_posture(rng, bounds)
    times, postures = [0.0, max(hang_s, 0.2)], [hang, hang]
    # the posture walk's state: x unfolded (its law N(m, S)); only the knot placed is folded
    x_state = to_free(hang, FULL_BOUNDS_DEG)
    while times[-1] < duration_s + 2.0:
        dt = style.tempo * rng.uniform(0.5, 1.4)
        if not walk and rng.random() < 0.08:
            p = _clip_inside(hang + rng.normal(0.0, 2.0, 5), bounds)
            times += [times[-1] + 1.5 * dt, times[-1] + 1.5 * dt + rng.uniform(0.8, 2.0)]
            postures += [p, p]
        elif walk:
            x_state = posture_step(x_state, posture, rng)
            times.append(times[-1] + dt)
            postures.append(_fold_knot(x_state, bounds))
        else:
            times.append(times[-1] + dt)
            postures.append(_today_step(postures[-1], step_std, bounds, rng))
    return np.array(times), np.array(postures), bounds


def below_shoulder(duration_s: float, arm: ArmLengths, rng: np.random.Generator, *, rate_hz: float = 200.0,
                   hang_s: float = 1.5, style: Style | None = None, free_form_steps: bool = False,
                   posture: PostureSpec | None = None) -> JointTrajectory:
    """Free-form movement with the elbow kept below the shoulder (elbow z < 0 throughout).

    ``free_form_steps``: knot steps as large as free-form's; ``posture``: the knots' walk (see ``free_form``)."""
    return free_form(duration_s, arm, rng, rate_hz=rate_hz, below_shoulder=True, hang_s=hang_s, style=style,
                     free_form_steps=free_form_steps, posture=posture)


# ---------------------------------------------------------------------------------------------
# Gestures: segments with the minimum-jerk time law
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Segment:
    """theta(u) for the phase u in [0, 1]; traversed in time with u = min_jerk(s), s = t / duration."""

    at: Callable[[np.ndarray], np.ndarray]
    duration: float
    drawing: bool = False
    """True for a wrist-path segment of a drawn shape or digit."""


def _move(a: np.ndarray, b: np.ndarray, duration: float) -> _Segment:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return _Segment(lambda u: a + (b - a) * u[:, None], duration)


def _hold(a: np.ndarray, duration: float) -> _Segment:
    return _move(a, a, duration)


def _render(segments: Sequence[_Segment], arm: ArmLengths, rate_hz: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Lengthen each segment to human speeds, concatenate, sample at rate_hz.

    Returns t, theta and the segments' start and end times.
    """
    durations = []
    for seg in segments:
        s = np.linspace(0.0, 1.0, 401)
        theta = seg.at(min_jerk(s))
        # speed with duration 1; at duration T every speed is divided by T exactly
        peak = _speed_ratio(*joint_speeds(s, theta, arm)).max()
        durations.append(max(seg.duration, peak * 1.01))  # 1 % covers the 401-point sampling
    ends = np.cumsum(durations)
    starts = ends - np.asarray(durations)
    t = _grid(ends[-1], rate_hz)
    theta = np.empty((len(t), 5))
    which = np.clip(np.searchsorted(ends, t, side="left"), 0, len(segments) - 1)
    for i, seg in enumerate(segments):
        sel = which == i
        if np.any(sel):
            theta[sel] = seg.at(min_jerk((t[sel] - starts[i]) / durations[i]))
    return t, theta, starts, ends


def _styled(posture: Sequence[float], base: np.ndarray, style: Style, rng: np.random.Generator) -> np.ndarray:
    """A scripted posture as this user performs it: scaled about the base posture, offset, jittered."""
    p = np.asarray(posture, float)
    out = base + style.amplitude * (p - base) + np.asarray(style.offset_deg) + rng.normal(0.0, 1.5, 5)
    return _clip_inside(out, FULL_BOUNDS_DEG)


def _script(keys: Sequence[tuple[Sequence[float] | str, float]], base: Sequence[float], hang: np.ndarray,
            style: Style, rng: np.random.Generator) -> list[_Segment]:
    """Keys (posture or 'hold', duration): move to each posture in turn from the hang and back."""
    base_arr = np.asarray(base, float)
    segs, cur = [], hang
    for posture, dur in keys:
        d = dur * style.tempo * float(np.exp(rng.normal(0.0, 0.05)))
        if isinstance(posture, str):
            segs.append(_hold(cur, d))
        else:
            nxt = _styled(posture, base_arr, style, rng)
            segs.append(_move(cur, nxt, d))
            cur = nxt
    segs.append(_move(cur, hang, 0.9 * style.tempo))
    return segs


def _gesture_eating(hang, style, rng, arm):
    table, scoop, mouth = (25, 10, 25, 80, 140), (20, 10, 30, 70, 120), (40, 20, 40, 140, 100)
    keys = [(table, 1.0), ("hold", 0.3), (scoop, 0.5), (mouth, 0.9), ("hold", 0.5), (table, 0.8),
            ("hold", 0.3)]
    return _script(keys, table, hang, style, rng), {}


def _gesture_drinking(hang, style, rng, arm):
    table, mouth, tilt = (25, 8, 15, 80, 90), (45, 20, 30, 135, 80), (65, 25, 30, 130, 70)
    keys = [(table, 1.0), ("hold", 0.4), (mouth, 1.0), (tilt, 0.6), ("hold", 1.0), (mouth, 0.5),
            (table, 0.9), ("hold", 0.3)]
    return _script(keys, table, hang, style, rng), {}


def _gesture_boxing(hang, style, rng, arm):
    guard, jab = (40, 15, 50, 130, 100), (85, 5, 10, 5, 170)
    n = int(rng.integers(2, 5))
    keys = [(guard, 0.8), ("hold", 0.3)]
    for _ in range(n):
        keys += [(jab, 0.25), (guard, 0.35), ("hold", float(rng.uniform(0.1, 0.4)))]
    return _script(keys, guard, hang, style, rng), {"cycles": n}


def _gesture_basketball(hang, style, rng, arm):
    up, down = (30, 15, 5, 60, 170), (25, 15, 5, 25, 170)
    n = int(rng.integers(4, 7))
    keys = [(up, 0.8)]
    for _ in range(n):
        keys += [(down, 0.25), (up, 0.3)]
    return _script(keys, up, hang, style, rng), {"cycles": n}


def _gesture_weight_lifting(hang, style, rng, arm):
    bottom, top = (5, 8, 5, 10, 10), (15, 8, 10, 140, 20)
    n = int(rng.integers(2, 4))
    keys = [(bottom, 0.8)]
    for _ in range(n):
        keys += [(top, 1.2), ("hold", 0.3), (bottom, 1.5), ("hold", 0.2)]
    return _script(keys, bottom, hang, style, rng), {"cycles": n}


# Drawn shapes and digits: strokes of 2-D points (u to the user's right, v up, in a unit box).
_DIGIT_STROKES: dict[int, list[list[tuple[float, float]]]] = {
    0: [[(0.5 + 0.45 * np.cos(a), 0.5 + 0.5 * np.sin(a)) for a in np.linspace(np.pi / 2, 2.5 * np.pi, 13)]],
    1: [[(0.3, 0.8), (0.5, 1.0)], [(0.5, 1.0), (0.5, 0.0)]],
    2: [[(0.1, 0.75), (0.3, 0.97), (0.7, 0.97), (0.9, 0.7), (0.6, 0.4), (0.1, 0.0)], [(0.1, 0.0), (0.9, 0.0)]],
    3: [[(0.1, 0.9), (0.5, 1.0), (0.85, 0.8), (0.5, 0.55)], [(0.5, 0.55), (0.9, 0.3), (0.6, 0.0), (0.1, 0.1)]],
    4: [[(0.7, 0.0), (0.7, 1.0)], [(0.7, 1.0), (0.05, 0.35)], [(0.05, 0.35), (0.95, 0.35)]],
    5: [[(0.85, 1.0), (0.2, 1.0)], [(0.2, 1.0), (0.15, 0.55)],
        [(0.15, 0.55), (0.6, 0.65), (0.9, 0.35), (0.6, 0.0), (0.1, 0.1)]],
    6: [[(0.8, 0.95), (0.4, 0.85), (0.1, 0.4), (0.3, 0.02), (0.7, 0.05), (0.85, 0.3), (0.6, 0.5), (0.2, 0.35)]],
    7: [[(0.1, 1.0), (0.9, 1.0)], [(0.9, 1.0), (0.4, 0.0)]],
    8: [[(0.5, 0.55), (0.8, 0.8), (0.5, 1.0), (0.2, 0.8), (0.5, 0.55), (0.85, 0.25), (0.5, 0.0),
         (0.15, 0.25), (0.5, 0.55)]],
    9: [[(0.85, 0.75), (0.5, 1.0), (0.15, 0.75), (0.5, 0.5), (0.85, 0.75)], [(0.85, 0.75), (0.8, 0.0)]],
}

DRAW_PREFERRED_DEG = np.array([55.0, 15.0, 25.0, 70.0, 150.0])
"""Posture the inverse kinematics leans towards when drawing in front of the body (palm forward-down)."""


def _stroke_curve(points: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """A smooth curve through 2-D points, parametrised on [0, 1] by chord length (a line for 2 points)."""
    pts = np.asarray(points, float)
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    s = chord / chord[-1]
    if len(pts) == 2:
        return lambda u: pts[0] + (pts[1] - pts[0]) * np.asarray(u)[:, None]
    closed = np.allclose(pts[0], pts[-1])
    spl = CubicSpline(s, pts, axis=0, bc_type="periodic" if closed else "not-a-knot")
    return spl


def _wrist_ik_one(target: np.ndarray, arm: ArmLengths, preferred: np.ndarray) -> np.ndarray:
    """Joint angles (5,) reaching one wrist target (3,) in TCS, as close to ``preferred`` as possible."""
    lo, hi = FULL_BOUNDS_DEG[:, 0] + 1.0, FULL_BOUNDS_DEG[:, 1] - 1.0

    def resid(th):
        return np.concatenate([(forward_kinematics(th, arm).wrist - target) * 100.0, 0.03 * (th - preferred)])

    return least_squares(resid, np.clip(preferred, lo, hi), bounds=(lo, hi), x_scale=10.0).x


def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


_EX, _EY, _EZ = _skew(np.array([1.0, 0, 0])), _skew(np.array([0, 1.0, 0])), _skew(np.array([0, 0, 1.0]))


def wrist_jacobian(theta_deg: np.ndarray, arm: ArmLengths) -> np.ndarray:
    """d wrist / d theta (K, 3, 5), m per degree, in closed form (docs/conventions.md sec. 3 chain).

    wrist = R_upper (v), v = (0, 0, -l_u) + Ry(-t4) (0, 0, -l_f); pronation (t5) does not move the
    wrist. d Ra(a)/da = Ra(a) [e_a]x gives each column.
    """
    t = np.radians(np.atleast_2d(np.asarray(theta_deg, float)))
    ry1, rx2, rz3 = rot_y(-t[:, 0]), rot_x(t[:, 1]), rot_z(-t[:, 2])
    lf = np.array([0.0, 0.0, -arm.forearm])
    fore = rot_y(-t[:, 3]) @ lf
    v = fore + [0.0, 0.0, -arm.upper_arm]
    r_up = ry1 @ rx2 @ rz3
    cols = [
        -np.einsum("kij,jl,klm,kmn,kn->ki", ry1, _EY, rx2, rz3, v),
        np.einsum("kij,kjl,lm,kmn,kn->ki", ry1, rx2, _EX, rz3, v),
        -np.einsum("kij,jl,kl->ki", r_up, _EZ, v),
        -np.einsum("kij,kjl,lm,m->ki", r_up, rot_y(-t[:, 3]), _EY, lf),
        np.zeros((len(t), 3)),
    ]
    return np.stack(cols, axis=2) * (np.pi / 180.0)


def _wrist_ik_path(targets: np.ndarray, arm: ArmLengths, start: np.ndarray, preferred: np.ndarray) -> np.ndarray:
    """Joint angles (K, 5) along wrist targets (K, 3) in TCS; row 0 is ``start`` (already on target 0).

    One sparse least-squares problem over all keyframes: wrist error in cm, plus 0.03 per degree
    away from ``preferred`` (resolves the two spare degrees of freedom) and 0.3 per degree of
    second difference between keyframes (a smooth joint path, no branch jumps). Starting from
    ``start`` for every keyframe warm-starts it; pinning row 0 joins the path to what came before.
    The Jacobian is analytic (``wrist_jacobian``) and sparse.
    """
    from scipy import sparse

    k = len(targets) - 1
    lo = np.tile(FULL_BOUNDS_DEG[:, 0] + 1.0, k)
    hi = np.tile(FULL_BOUNDS_DEG[:, 1] - 1.0, k)
    start = np.asarray(start, float)
    w_pref, w_smooth = 0.03, 0.3
    # second differences of [start, x_1..x_k, x_k] (the last one is a first difference)
    d2 = sparse.lil_matrix((k, k))
    for i in range(k):
        d2[i, i] = -2.0 if i < k - 1 else -1.0
        if i > 0:
            d2[i, i - 1] = 1.0
        if i < k - 1:
            d2[i, i + 1] = 1.0
    smooth_jac = w_smooth * sparse.kron(d2.tocsr(), sparse.identity(5))
    pref_jac = w_pref * sparse.identity(5 * k)

    def resid(flat):
        th = np.vstack([start, flat.reshape(k, 5)])
        pos = (forward_kinematics(th[1:], arm).wrist - targets[1:]) * 100.0
        padded = np.vstack([th, th[-1:]])
        smooth = w_smooth * (padded[2:] - 2.0 * padded[1:-1] + padded[:-2])
        return np.concatenate([pos.ravel(), (w_pref * (th[1:] - preferred)).ravel(), smooth.ravel()])

    def jac(flat):
        blocks = wrist_jacobian(flat.reshape(k, 5), arm) * 100.0
        return sparse.vstack([sparse.block_diag(list(blocks)), pref_jac, smooth_jac], format="csr")

    x0 = np.clip(np.tile(start, k), lo + 1e-9, hi - 1e-9)
    sol = least_squares(resid, x0, jac=jac, bounds=(lo, hi), x_scale=10.0, method="trf")
    return np.vstack([start, sol.x.reshape(k, 5)])


def _path_segment(curve2d: Callable[[np.ndarray], np.ndarray], to_tcs: Callable[[np.ndarray], np.ndarray],
                  arm: ArmLengths, start: np.ndarray, preferred: np.ndarray, duration: float,
                  length_m: float) -> tuple[_Segment, np.ndarray, float]:
    """A wrist path (curve in the drawing plane) as a joint-space segment.

    Returns the segment, its end posture and the largest wrist error of the IK keyframes (m).
    """
    n_keys = int(np.clip(np.ceil(length_m / 0.02), 8, 100)) + 1  # a keyframe about every 2 cm of path
    u = np.linspace(0.0, 1.0, n_keys)
    targets = to_tcs(curve2d(u))
    theta_keys = _wrist_ik_path(targets, arm, start, preferred)
    err = float(np.max(np.linalg.norm(forward_kinematics(theta_keys, arm).wrist - targets, axis=1)))
    x_spline = CubicSpline(u, to_free(theta_keys, FULL_BOUNDS_DEG), axis=0)
    return _Segment(lambda v: from_free(x_spline(v), FULL_BOUNDS_DEG), duration, drawing=True), theta_keys[-1], err


def _drawing(strokes: list[np.ndarray], width_m: float, height_m: float, hang, style: Style,
             rng: np.random.Generator, arm: ArmLengths, speed_mps: float) -> tuple[list[_Segment], dict]:
    """Draw 2-D strokes (unit box) in a vertical plane in front of the shoulder."""
    reach = arm.upper_arm + arm.forearm
    center = np.array([0.62 * reach, -0.05, -0.05]) + np.asarray(style.center_offset_m)
    w, h = width_m * style.amplitude, height_m * style.amplitude

    def to_tcs(uv):
        uv = np.asarray(uv, float)
        # u to the user's right is -y in TCS; v up is +z
        return center + np.stack([np.zeros(len(uv)), -(uv[:, 0] - 0.5) * w, (uv[:, 1] - 0.5) * h], axis=1)

    preferred = DRAW_PREFERRED_DEG + np.asarray(style.offset_deg)
    curves = [_stroke_curve(s) for s in strokes]
    start_target = to_tcs(curves[0](np.array([0.0])))
    ready = _wrist_ik_one(start_target[0], arm, preferred)
    segs = [_move(hang, ready, 1.0 * style.tempo), _hold(ready, 0.3 * style.tempo)]
    cur, ik_err = ready, 0.0
    for curve in curves:
        fine = to_tcs(curve(np.linspace(0.0, 1.0, 200)))
        length = float(np.sum(np.linalg.norm(np.diff(fine, axis=0), axis=1)))
        dur = style.tempo * float(np.exp(rng.normal(0.0, 0.05))) * (0.3 + length / speed_mps)
        seg, cur, err = _path_segment(curve, to_tcs, arm, cur, preferred, dur, length)
        segs.append(seg)
        ik_err = max(ik_err, err)
    segs += [_hold(cur, 0.3 * style.tempo), _move(cur, hang, 1.0 * style.tempo)]
    return segs, {"ik_max_error_m": round(ik_err, 5)}


def _gesture_circle(hang, style, rng, arm):
    a0 = rng.uniform(0, 2 * np.pi)
    sign = -1.0 if style.clockwise else 1.0
    ang = a0 + sign * np.linspace(0.0, 2 * np.pi, 25)
    pts = np.stack([0.5 + 0.5 * np.cos(ang), 0.5 + 0.5 * np.sin(ang)], axis=1)
    return _drawing([pts], 0.30, 0.30, hang, style, rng, arm, speed_mps=0.45)


def _polygon(corners: np.ndarray) -> list[np.ndarray]:
    return [np.stack([corners[i], corners[(i + 1) % len(corners)]]) for i in range(len(corners))]


def _gesture_triangle(hang, style, rng, arm):
    corners = np.array([(0.5, 1.0), (0.0, 0.0), (1.0, 0.0)])
    return _drawing(_polygon(corners), 0.32, 0.28, hang, style, rng, arm, speed_mps=0.40)


def _gesture_square(hang, style, rng, arm):
    corners = np.array([(0.0, 1.0), (0.0, 0.0), (1.0, 0.0), (1.0, 1.0)])
    return _drawing(_polygon(corners), 0.28, 0.28, hang, style, rng, arm, speed_mps=0.40)


def _gesture_digits(hang, style, rng, arm, digit: int):
    strokes = [np.asarray(s, float) for s in _DIGIT_STROKES[digit]]
    segs, info = _drawing(strokes, 0.20, 0.30, hang, style, rng, arm, speed_mps=0.35)
    return segs, {**info, "digit": digit}


_GESTURE_FUNCS = {
    "eating": _gesture_eating, "drinking": _gesture_drinking, "boxing": _gesture_boxing,
    "basketball": _gesture_basketball, "weight_lifting": _gesture_weight_lifting,
    "circle": _gesture_circle, "triangle": _gesture_triangle, "square": _gesture_square,
}


def gesture(name: str, arm: ArmLengths, rng: np.random.Generator, *, style: Style | None = None,
            repetition: int = 0, rate_hz: float = 200.0, hang_s: float = 1.0) -> JointTrajectory:
    """One repetition of a predefined gesture, from a relaxed hang back to it.

    ``style`` is the user's style for this repetition (``repetition_style(user_style(...), rng)``);
    ``repetition`` picks the digit written (repetition mod 10) for 'digits'.
    """
    if name not in GESTURES:
        raise ConfigError("motion gesture", "name", f"unknown gesture {name!r}",
                          f"choose one of {', '.join(GESTURES)}")
    style = style or Style()
    hang = _hang_posture(rng, FULL_BOUNDS_DEG)
    if name == "digits":
        segs, info = _gesture_digits(hang, style, rng, arm, int(repetition) % 10)
    else:
        segs, info = _GESTURE_FUNCS[name](hang, style, rng, arm)
    segs = [_hold(hang, max(hang_s, 0.2))] + segs + [_hold(hang, 0.5)]
    t, theta, starts, ends = _render(segs, arm, rate_hz)
    drawn = [i for i, seg in enumerate(segs) if seg.drawing]
    if drawn:  # when the wrist follows the drawn path (for tests and plots)
        info = {**info, "draw_start_s": float(starts[drawn[0]]), "draw_end_s": float(ends[drawn[-1]])}
    return JointTrajectory(t=t, theta_deg=theta, label=f"gestures/{name}", info=info)
