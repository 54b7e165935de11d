"""Orientation sources: frame conventions, known rotations, the ahrs adapters and the metrics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.orientation.ahrs_adapter import (EkfOrientation, MadgwickOrientation, MahonyOrientation,
                                        wxyz_to_xyzw, xyzw_to_wxyz)
from armtrak_bench.arm.model import ArmLengths, RELAXED_HANG_DEG, forward_kinematics
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G, GRAVITY, rot_z
from armtrak_bench.orientation.sources import (A3Orientation, ComplementaryOrientation, GyroOrientation,
                                       OracleOrientation, estimate_field_reference, fuse_kernel,
                                       orientation_metrics, triad_ecs)
from armtrak_bench.types import GroundTruth, SensorStream, Trace

DIP = np.radians(60.0)
FIELD_ENU = 48.0 * np.array([0.0, np.cos(DIP), -np.sin(DIP)])  # north and down, uT
ARM = ArmLengths(0.28, 0.25)


def make_trace(r_ecs: np.ndarray, t: np.ndarray, gyro: np.ndarray, yaw: np.ndarray | float = 0.0,
               lin_acc_ecs: np.ndarray | None = None, with_mag: bool = True) -> Trace:
    """A noiseless trace from earth-frame watch rotations and the matching body rates."""
    n = len(t)
    yaw = np.broadcast_to(np.asarray(yaw, float), (n,))
    a = np.zeros((n, 3)) if lin_acc_ecs is None else lin_acc_ecs
    rt = np.swapaxes(r_ecs, 1, 2)
    f = np.einsum("nij,nj->ni", rt, a - GRAVITY)
    m = np.einsum("nij,j->ni", rt, FIELD_ENU)
    r_tcs = rot_z(-yaw) @ r_ecs
    truth = GroundTruth(t=t, elbow=np.zeros((n, 3)), wrist=np.zeros((n, 3)),
                        quat_watch=Rotation.from_matrix(r_tcs).as_quat(), yaw=yaw)
    return Trace(trace_id="synthetic", arm=ARM,
                 accel=SensorStream("accel", t, f, "m/s^2"),
                 gyro=SensorStream("gyro", t, gyro, "rad/s"),
                 mag=SensorStream("mag", t, m, "uT") if with_mag else None, truth=truth)


def smooth_motion(seconds: float = 20.0, fs: float = 200.0, seed: int = 3, sub: int = 20,
                  rate_scale: float = 1.0):
    """Earth-frame rotations driven by a smooth random body rate (integrated on a finer grid),
    and the gyro samples of that motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * fs)) / fs
    freqs = rng.uniform(0.1, 0.8, size=(3, 3))
    amps = rate_scale * rng.uniform(0.3, 1.2, size=(3, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(3, 3))

    def rate(tt):
        return np.stack([(amps[j] * np.sin(2 * np.pi * freqs[j] * tt[:, None] + phases[j])).sum(1)
                         for j in range(3)], axis=1)

    r0 = Rotation.from_euler("zyx", [30, -70, 10], degrees=True).as_matrix()
    fine = np.arange(len(t) * sub) / (fs * sub)
    w_fine = rate(fine + 0.5 / (fs * sub))  # midpoint rule on the fine grid
    incr = Rotation.from_rotvec(w_fine / (fs * sub)).as_matrix()
    rs = np.empty((len(t), 3, 3))
    r = r0.copy()
    for i in range(len(fine)):
        if i % sub == 0:
            rs[i // sub] = r
        r = r @ incr[i]
    # The simulator's gyro convention (imu.py): sample k is the constant rate over [t_k, t_k+1].
    rel = Rotation.from_matrix(np.swapaxes(rs[:-1], 1, 2) @ rs[1:]).as_rotvec() * fs
    return t, rs, np.concatenate([rel, rel[-1:]])


def test_quaternion_order_roundtrip():
    q = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_quat()
    assert np.allclose(wxyz_to_xyzw(xyzw_to_wxyz(q)), q)
    assert xyzw_to_wxyz(q)[0] == q[3]


def test_watch_at_rest_reads_up_and_triad_recovers_it():
    r = Rotation.from_euler("zyx", [40, 20, -30], degrees=True).as_matrix()
    f = r.T @ -GRAVITY
    assert np.isclose(f @ r.T[:, 2], G)  # +1 g along the watch-frame image of "up"
    assert np.allclose(triad_ecs(f, r.T @ FIELD_ENU), r, atol=1e-12)
    # Without a magnetometer only the tilt is determined: up in the watch frame still matches.
    assert np.allclose(triad_ecs(f, None)[2], r[2], atol=1e-12)


def test_field_reference_estimate():
    t, rs, w = smooth_motion(seconds=2.0)
    tr = make_trace(rs, t, w)
    strength, dip = estimate_field_reference(tr.accel.data, tr.mag.data)
    assert np.isclose(strength, 48.0) and np.isclose(dip, DIP)


def test_constant_rate_integrates_back_exactly():
    fs, n = 200.0, 2000
    t = np.arange(n) / fs
    w = np.array([0.4, -1.1, 0.7])
    r0 = Rotation.from_euler("zyx", [10, 50, -20], degrees=True)
    r_true = (r0 * Rotation.from_rotvec(t[:, None] * w)).as_matrix()
    zeros = np.zeros(n)
    r = fuse_kernel(t, np.tile(w, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), r0.as_matrix(),
                    zeros, zeros)
    assert np.abs(r - r_true).max() < 1e-9


# Our kernel integrates the simulator's gyro convention exactly; the ahrs filters integrate the
# quaternion to first order (q += q_dot dt), which leaves a few tenths of a degree.
@pytest.mark.parametrize("source,tol_deg", [(GyroOrientation(facing="oracle"), 1e-4),
                                            (ComplementaryOrientation(facing="oracle"), 1e-4),
                                            (A3Orientation(facing="oracle"), 1e-4),
                                            (MadgwickOrientation(facing="oracle"), 1.0),
                                            (MahonyOrientation(facing="oracle"), 1.0),
                                            (EkfOrientation(facing="oracle"), 0.1)],
                         ids=lambda s: getattr(s, "name", ""))
def test_filters_track_a_known_rotation_in_enu(source, tol_deg):
    """Noiseless rotating watch, torso turned by 35 deg: every filter recovers R_tcs closely.

    A frame mix-up (NED vs ENU, scalar order, inverse) gives errors of tens of degrees.
    """
    t, rs, w = smooth_motion(seconds=6.0)
    yaw = np.radians(35.0)
    tr = make_trace(rs, t, w, yaw=yaw)
    res = source.run(tr)
    m = orientation_metrics(tr, res)
    assert m["orient_err_deg_median"] < tol_deg, m
    assert m["earth_orient_err_deg_median"] < tol_deg, m
    lin = res.view.accel
    assert np.abs(lin).max() < 0.5  # R f + g vanishes for a wrist that does not accelerate


@pytest.mark.parametrize("source", [ComplementaryOrientation(facing="oracle"),
                                    A3Orientation(facing="oracle"),
                                    MadgwickOrientation(facing="oracle"),
                                    MahonyOrientation(facing="oracle"),
                                    EkfOrientation(facing="oracle")], ids=lambda s: s.name)
def test_filters_stay_locked_when_the_wrist_accelerates(source):
    """1 m/s^2 of linear acceleration: a sign error in a filter's accelerometer model turns its
    corrections into positive feedback (ahrs's EKF fed +f diverged to 160 deg here). The wrist
    is still (rotating only) for the first second, as in the simulator's start hang, so that
    the initial orientation is right and A3 has one trustworthy stretch."""
    t, rs, w = smooth_motion(seconds=8.0)
    acc = np.sin(2 * np.pi * np.outer(t, [0.7, 1.1, 0.4])) * (t > 1.0)[:, None]
    tr = make_trace(rs, t, w, lin_acc_ecs=acc)
    m = orientation_metrics(tr, source.run(tr))
    assert m["orient_err_deg_median"] < 2.0, m
    assert m["forearm_err_deg_p90"] < 4.0, m


def test_gyro_only_without_mag_needs_fdm_for_heading():
    t, rs, w = smooth_motion(seconds=2.0)
    tr = make_trace(rs, t, w, with_mag=False)
    with pytest.raises(ConfigError, match="oracle facing"):
        GyroOrientation(facing="oracle").run(tr)
    with pytest.raises(DataError, match="magnetometer"):
        EkfOrientation().run(tr)


def test_fdm_pipeline_without_mag_gets_torso_frame_right():
    """Hang still for 1 s (torso yaw 70 deg, arbitrary filter heading), then move: TCS is right."""
    fs = 200.0
    hang_tcs = forward_kinematics(RELAXED_HANG_DEG, ARM).r_watch
    yaw = np.radians(70.0)
    n_hang = int(1.5 * fs)
    t_m, rs_m, w_m = smooth_motion(seconds=5.0)
    # Start the motion from the hang: left-multiply the motion so that its first sample is the hang.
    hang_ecs = rot_z(yaw) @ hang_tcs
    rs_m = hang_ecs @ np.swapaxes(rs_m[0], 0, 1) @ rs_m
    rs = np.concatenate([np.repeat(hang_ecs[None], n_hang, 0), rs_m])
    w = np.concatenate([np.zeros((n_hang, 3)), w_m])
    t = np.arange(len(rs)) / fs
    tr = make_trace(rs, t, w, yaw=yaw, with_mag=False)
    res = MadgwickOrientation(use_mag=False).run(tr)
    m = orientation_metrics(tr, res)
    assert not res.earth.heading_known
    assert m["orient_err_deg_median"] < 1.0, m
    assert np.isnan(m["earth_orient_err_deg_median"])
    assert res.view.facing_ok[-1] and not res.view.facing_ok[0]
    assert 0.45 < m["facing_no_fix_s"] < 0.55  # the FDM window (0.5 s) had to pass first


def test_complementary_rejects_bad_knobs():
    with pytest.raises(ConfigError, match="tau_acc_s"):
        ComplementaryOrientation(tau_acc_s=0.0)
    with pytest.raises(ConfigError, match="facing"):
        GyroOrientation(facing="compass")


def test_a3_gating_beats_ungated_under_linear_acceleration():
    """Strong wrist accelerations bias an always-on tilt correction; A3 skips those samples.

    A slowly turning watch (A3 trusts the accelerometer only below gyro_tol_rad_s), with bursts
    of 6 m/s^2 horizontal acceleration about 30% of the time after a still first second."""
    t, rs, w = smooth_motion(seconds=10.0, rate_scale=0.25)
    burst = ((np.sin(2 * np.pi * 0.3 * (t - 1.0)) > 0.4) & (t > 1.0))[:, None]
    acc = burst * np.array([6.0, 0.0, 0.0])
    tr = make_trace(rs, t, w, lin_acc_ecs=acc)
    a3 = orientation_metrics(tr, A3Orientation(facing="oracle", tau_acc_s=0.5).run(tr))
    comp = orientation_metrics(tr, ComplementaryOrientation(facing="oracle", tau_acc_s=0.5).run(tr))
    assert a3["tilt_err_deg_median"] < 0.5 * comp["tilt_err_deg_median"], (a3, comp)


def test_oracle_is_unchanged():
    t, rs, w = smooth_motion(seconds=1.0)
    tr = make_trace(rs, t, w, yaw=0.3)
    view = OracleOrientation().torso_view(tr, np.random.default_rng(0))
    assert np.allclose(Rotation.from_quat(view.quat_watch).as_matrix(),
                       rot_z(-0.3) @ rs, atol=1e-9)
