"""UTD-MHAD loader: a synthetic right-wrist trial written as .mat files loads back as the left-arm trace."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.datasets.utd_mhad import ACTIONS, KINECT_JOINTS, UtdMhadDataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import G, GRAVITY, mirror_angular_rate, mirror_specific_force, quat_to_matrix, rot_z

S = np.diag([1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def left_trace():
    ds = SimulatedDataset(name="utd_test", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    trace = ds.load(ds.trace_ids()[0])
    assert len(trace.accel.t) % 2 == 1 and np.allclose(trace.truth.t, trace.accel.t)
    return trace


def _write_trial(root, trace, action=3, subject=2, trial=1):
    """The mirror image of a left-wrist trace as UTD-MHAD files: right wrist, g and deg/s, Kinect camera frame."""
    (root / "Inertial").mkdir(parents=True, exist_ok=True)
    (root / "Skeleton").mkdir(parents=True, exist_ok=True)
    # right-wrist watch frame -> UTD-MHAD's sensor axes (y and z reversed; the loader turns them back)
    flip = np.array([1.0, -1.0, -1.0])
    accel = mirror_specific_force(trace.accel.data) / G * flip
    gyro = np.degrees(mirror_angular_rate(trace.gyro.data)) * flip
    scipy.io.savemat(root / "Inertial" / f"a{action}_s{subject}_t{trial}_inertial.mat",
                     {"d_iner": np.hstack([accel, gyro])})
    tr = trace.truth
    r = rot_z(tr.yaw)
    tcs = {"left_shoulder": np.zeros(3), "right_shoulder": np.array([0.0, -0.36, 0.0]),
           "hip_center": np.array([0.0, -0.18, -0.5]), "shoulder_center": np.array([0.0, -0.18, 0.05])}
    world = {k: np.einsum("mij,j->mi", r, v) for k, v in tcs.items()}
    world["left_elbow"] = np.einsum("mij,mj->mi", r, tr.elbow)
    world["left_wrist"] = np.einsum("mij,mj->mi", r, tr.wrist)
    # reflect the whole body (z-up world) through its x-z plane: the left arm becomes a right arm
    swap = {"left_shoulder": "right_shoulder", "right_shoulder": "left_shoulder",
            "left_elbow": "right_elbow", "left_wrist": "right_wrist"}
    mirrored = {swap.get(k, k): v @ S for k, v in world.items()}
    frames = np.zeros((len(tr.t), 20, 3))
    for j, name in enumerate(KINECT_JOINTS):
        p = mirrored.get(name, mirrored["hip_center"] + 0.01 * (j + 1))
        frames[:, j] = np.stack([p[:, 1], p[:, 2], p[:, 0] + 2.5], axis=1)  # z-up world -> camera (y up)
    skel = np.transpose(frames[::2], (1, 2, 0))  # every other IMU sample, same first and last instants
    scipy.io.savemat(root / "Skeleton" / f"a{action}_s{subject}_t{trial}_skeleton.mat", {"d_skel": skel})


def test_synthetic_trial_loads_back_as_the_left_arm(tmp_path, left_trace):
    _write_trial(tmp_path, left_trace)
    # The TRIAD truth (truth_orientation=skeleton) reproduces the skeleton forearm exactly.
    ds = UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0, truth_orientation="skeleton",
                        sync="stretch")
    assert ds.trace_ids() == ["a03_s2_t1"]
    trace = ds.load("a03_s2_t1")
    assert trace.meta["gesture"] == ACTIONS[3] == "right_hand_wave"
    assert trace.meta["user"] == "s2" and trace.meta["repetition"] == 1 and trace.meta["mirrored"]
    assert trace.mag is None
    np.testing.assert_allclose(trace.accel.data, left_trace.accel.data, atol=1e-9)
    np.testing.assert_allclose(trace.gyro.data, left_trace.gyro.data, atol=1e-9)
    np.testing.assert_allclose(trace.accel.t, left_trace.accel.t, atol=1e-9)
    # stretch alignment puts skeleton frame k on IMU sample 2k: exact truth there
    np.testing.assert_allclose(trace.truth.elbow[::2], left_trace.truth.elbow[::2], atol=1e-9)
    np.testing.assert_allclose(trace.truth.wrist[::2], left_trace.truth.wrist[::2], atol=1e-9)
    np.testing.assert_allclose(np.cos(trace.truth.yaw[::2] - left_trace.truth.yaw[::2]), 1.0, atol=1e-9)
    # arm lengths are the skeleton's median bone lengths
    assert trace.arm.upper_arm == pytest.approx(left_trace.arm.upper_arm, abs=1e-9)
    assert trace.arm.forearm == pytest.approx(left_trace.arm.forearm, abs=1e-9)
    # the watch x axis (forearm) is the skeleton's; the twist comes from the accelerometer (TRIAD)
    r_got = quat_to_matrix(trace.truth.quat_watch[::2])
    r_ref = quat_to_matrix(left_trace.truth.quat_watch[::2])
    np.testing.assert_allclose(r_got[:, :, 0], r_ref[:, :, 0], atol=1e-9)
    assert trace.meta["truth_orientation"].startswith("triad")


def test_triad_truth_is_good_where_defined_and_poor_with_the_forearm_vertical(tmp_path, left_trace):
    """The TRIAD twist comes from the low-passed accelerometer: a few degrees off when the forearm
    is away from vertical and moving slowly; about the vertical, gravity cannot fix the twist."""
    _write_trial(tmp_path, left_trace)
    trace = UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0, truth_orientation="skeleton",
                           sync="stretch").load("a03_s2_t1")
    r_got = quat_to_matrix(trace.truth.quat_watch)
    r_ref = quat_to_matrix(left_trace.truth.quat_watch)
    rel = np.einsum("nji,njk->nik", r_got, r_ref)
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    vertical = np.abs(r_ref[:, 2, 0])  # |cos| of the forearm's angle to the vertical
    lin = np.linalg.norm(np.einsum("nij,nj->ni", r_ref, left_trace.accel.data) + GRAVITY, axis=1)
    defined = (vertical < 0.7) & (lin < 1.0)
    assert defined.sum() > 50
    assert np.median(angle[defined]) < 3.0
    assert np.median(angle[vertical > 0.9]) > 2 * np.median(angle[defined])


def test_bad_files_and_knobs(tmp_path, left_trace):
    _write_trial(tmp_path, left_trace)
    (tmp_path / "Skeleton" / "a3_s2_t1_skeleton.mat").write_bytes(b"not a mat file")
    ds = UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0)
    with pytest.raises(DataError, match="MATLAB"):
        ds.load("a03_s2_t1")
    scipy.io.savemat(tmp_path / "Skeleton" / "a3_s2_t1_skeleton.mat", {"d_skel": np.zeros((19, 3, 10))})
    with pytest.raises(DataError, match=r"\(20, 3, F\)"):
        ds.load("a03_s2_t1")
    (tmp_path / "Skeleton" / "a3_s2_t1_skeleton.mat").unlink()
    with pytest.raises(DataError, match="does not exist"):
        ds.load("a03_s2_t1")
    with pytest.raises(DataError, match="trace_id"):
        ds.load("a99_s1_t1")
    with pytest.raises(DataError, match="Inertial"):
        UtdMhadDataset(root=str(tmp_path / "nope")).trace_ids()
    with pytest.raises(ConfigError, match="actions"):
        UtdMhadDataset(actions=(22,))


def test_shared_utd_mhad(shared_data):
    ds = UtdMhadDataset()
    ids = ds.trace_ids()
    assert len(ids) == 335  # 21 actions x 4 subjects x 4 trials, a8_s1_t4 is absent from the release
    assert len(UtdMhadDataset(actions=(3,), subjects=(1, 2)).trace_ids()) == 8
    correlations = []
    for tid in ("a01_s1_t1", "a03_s2_t2", "a09_s3_t1", "a15_s4_t3"):
        trace = ds.load(tid)
        assert 0.20 < trace.arm.upper_arm < 0.32 and 0.18 < trace.arm.forearm < 0.28
        assert 8.0 < np.median(np.linalg.norm(trace.accel.data, axis=1)) < 12.0  # g converted to m/s^2
        # The gyro, turned into TCS with the truth orientation, must agree in sign and rough size
        # with the forearm's rate of turn seen by the skeleton: a wrong mirror flips the sign.
        t = trace.truth
        r = quat_to_matrix(t.quat_watch)
        x = (t.wrist - t.elbow) / np.linalg.norm(t.wrist - t.elbow, axis=1, keepdims=True)
        w_skel = np.cross(x, np.gradient(x, t.t, axis=0))
        g = np.einsum("nij,nj->ni", r, trace.gyro.data)
        g -= np.einsum("ni,ni->n", g, x)[:, None] * x
        k = np.ones(9) / 9
        a = np.stack([np.convolve(g[:, j], k, "valid") for j in range(3)], 1)
        b = np.stack([np.convolve(w_skel[:, j], k, "valid") for j in range(3)], 1)
        correlations.append(np.sum(a * b) / np.sqrt(np.sum(a * a) * np.sum(b * b)))
    assert np.median(correlations) > 0.4, correlations


def test_shared_utd_mhad_sensor_mounting(shared_data):
    """The measured mounting: the skeleton's elbow is feasible for the truth orientation only with
    the sensor's y and z reversed (docs/real_data.md)."""
    from armtrak_bench.arm.point_cloud import exact_cloud

    def inside(ds, tid):
        t = ds.load(tid).truth
        u = t.elbow[::4] / np.linalg.norm(t.elbow[::4], axis=1, keepdims=True)
        r = quat_to_matrix(t.quat_watch[::4])
        return np.mean([exact_cloud(u[i:i + 1], r[i])[0] for i in range(len(u))])

    for tid in ("a09_s1_t1", "a13_s1_t1"):
        assert inside(UtdMhadDataset(), tid) > 0.6
        assert inside(UtdMhadDataset(flip_sensor_yz=False), tid) < 0.3
