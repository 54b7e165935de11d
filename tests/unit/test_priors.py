"""Posture priors: normalisation, shape, leave-one-user-out splits without leakage."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.priors import fit_loo_priors, fit_prior, leave_one_user_out, vmf_log_norm
from armtrak_bench.arm.sphere_grid import fibonacci_sphere
from armtrak_bench.types import GroundTruth, SensorStream, Trace

ARM = ArmLengths(0.28, 0.25)


def trace_with_elbows(trace_id: str, user: str, directions: np.ndarray) -> Trace:
    n = len(directions)
    t = np.arange(n) * 0.05
    truth = GroundTruth(t=t, elbow=ARM.upper_arm * directions, wrist=np.zeros((n, 3)),
                        quat_watch=np.tile([0, 0, 0, 1.0], (n, 1)), yaw=0.0)
    s = SensorStream("accel", t, np.zeros((n, 3)), "m/s^2")
    return Trace(trace_id=trace_id, arm=ARM, accel=s, gyro=SensorStream("gyro", t, np.zeros((n, 3)), "rad/s"),
                 truth=truth, meta={"user": user, "session": "gestures"})


def cluster(center_deg: tuple[float, float], n: int, spread_deg: float, seed: int) -> np.ndarray:
    """n unit directions around (polar, azimuth) center, Gaussian spread."""
    rng = np.random.default_rng(seed)
    c = Rotation.from_euler("zy", [center_deg[1], center_deg[0]], degrees=True)
    local = Rotation.from_rotvec(np.c_[rng.normal(0, np.radians(spread_deg), (n, 2)), np.zeros(n)])
    return (c * local).apply([0.0, 0.0, 1.0])


def test_vmf_normaliser_matches_quadrature():
    u = fibonacci_sphere(200_000)
    for kappa in (1.0, 50.0, 600.0):
        dens = np.exp(vmf_log_norm(kappa) + kappa * u[:, 2])
        assert np.isclose(dens.mean() * 4 * np.pi, 1.0, rtol=1e-3)


def test_prior_integrates_to_one_and_peaks_at_the_data():
    d = cluster((120.0, 30.0), 400, 5.0, seed=1)
    prior = fit_prior([trace_with_elbows("a", "u1", d)], kernel_deg=6.0, floor=0.05)
    u = fibonacci_sphere(40_000)
    lp = prior.log_prior(u)
    assert np.isclose(np.exp(lp).mean() * 4 * np.pi, 1.0, rtol=2e-3)
    mean_dir = d.mean(axis=0) / np.linalg.norm(d.mean(axis=0))
    assert np.degrees(np.arccos(u[np.argmax(lp)] @ mean_dir)) < 3.0
    # The floor: far from the data the density is floor / (4 pi).
    assert np.isclose(lp.min(), np.log(0.05 / (4 * np.pi)), rtol=1e-6)


def test_prior_matches_a_brute_force_kde():
    d = cluster((60.0, -40.0), 50, 10.0, seed=2)
    prior = fit_prior([trace_with_elbows("a", "u1", d)], kernel_deg=10.0, floor=0.1, bin_deg=0.5)
    q = fibonacci_sphere(300)
    kappa = 1.0 / np.radians(10.0) ** 2
    kde = np.exp(vmf_log_norm(kappa) + kappa * (q @ d.T)).mean(axis=1)
    brute = np.log(0.9 * kde + 0.1 / (4 * np.pi))
    # Binning at 0.5 deg moves each sample by at most ~0.4 deg; against a 10 deg kernel that
    # changes log p by at most kappa * sin(angle) * 0.4 deg ~ 0.04 (at the kernel's flank).
    assert np.allclose(prior.log_prior(q), brute, atol=0.05)


def test_each_trace_weighs_the_same():
    long = trace_with_elbows("long", "u1", cluster((30.0, 0.0), 1000, 2.0, 3))
    short = trace_with_elbows("short", "u2", cluster((150.0, 90.0), 50, 2.0, 4))
    prior = fit_prior([long, short], kernel_deg=5.0)
    a = prior.log_prior(cluster((30.0, 0.0), 1, 0.0, 0))
    b = prior.log_prior(cluster((150.0, 90.0), 1, 0.0, 0))
    assert abs(a[0] - b[0]) < 0.3


def test_leave_one_user_out_never_sees_the_held_out_truth():
    """Each user moves in a region of their own: their prior, fitted on the others, gives their
    own truth only the uniform floor, while the others' regions are likely."""
    centers = {"u1": (30.0, 0.0), "u2": (90.0, 90.0), "u3": (150.0, 200.0)}
    traces = [trace_with_elbows(f"{u}-r{r}", u, cluster(c, 80, 3.0, seed=10 * i + r))
              for i, (u, c) in enumerate(centers.items()) for r in range(2)]
    splits = list(leave_one_user_out(traces))
    assert [s[0] for s in splits] == ["u1", "u2", "u3"]
    priors = fit_loo_priors(traces, kernel_deg=4.0, floor=0.05)
    for user, train, test in splits:
        prior = priors[user]
        assert user not in prior.users
        assert not set(prior.trace_ids) & {tr.trace_id for tr in test}
        assert {tr.trace_id for tr in train} == set(prior.trace_ids)
        own = np.concatenate([tr.truth.elbow for tr in test]) / ARM.upper_arm
        others = np.concatenate([tr.truth.elbow for tr in train]) / ARM.upper_arm
        floor = np.log(0.05 / (4 * np.pi))
        assert np.all(prior.log_prior(own) < floor + 1e-6)
        assert np.median(prior.log_prior(others)) > floor + 3.0


def test_errors_are_clear():
    with pytest.raises(ConfigError, match="kernel_deg"):
        fit_prior([], kernel_deg=0.0)
    with pytest.raises(DataError, match="empty"):
        fit_prior([])
    one = trace_with_elbows("a", "u1", cluster((30.0, 0.0), 5, 1.0, 0))
    with pytest.raises(DataError, match="at least two users"):
        list(leave_one_user_out([one]))
