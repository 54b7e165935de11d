"""Motion-capture dataset: closed-form ground truth, IMU/truth consistency, mirroring, real clips."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armtrak_bench.datasets.bvh import write_bvh
from armtrak_bench.datasets.mocap import MocapDataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import GRAVITY, quat_to_matrix
from armtrak_bench.simulation.imu import ImuSpec

ROT = ("Zrotation", "Xrotation", "Yrotation")
# A small skeleton with the joint names of the CMU 3dsMax rig (mocap.RIGS['LeftShoulder']);
# y up, facing +z, so the person's left is +x. Units: cm.
JOINTS = [
    ("Hips", -1, (0.0, 0.0, 0.0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")),
    ("lowerback", 0, (0.0, 10.0, 0.0), ROT),
    ("Neck", 1, (0.0, 40.0, 0.0), ROT),
    ("Neck_end", 2, (0.0, 10.0, 0.0), ()),
    ("LeftShoulder", 1, (18.0, 35.0, 0.0), ROT),
    ("LeftElbow", 4, (0.0, -28.0, 0.0), ROT),
    ("LeftWrist", 5, (0.0, -25.0, 0.0), ROT),
    ("LeftWrist_end", 6, (0.0, -8.0, 0.0), ()),
    ("RightShoulder", 1, (-18.0, 35.0, 0.0), ROT),
    ("RightElbow", 8, (0.0, -28.0, 0.0), ROT),
    ("RightWrist", 9, (0.0, -25.0, 0.0), ROT),
    ("RightWrist_end", 10, (0.0, -8.0, 0.0), ()),
]
# motion columns: root 6, lowerback 3, Neck 3, L 3x3, R 3x3 = 30
ROOT, BACK, NECK, LEFT, RIGHT = slice(0, 6), slice(6, 9), slice(9, 12), slice(12, 21), slice(21, 30)
MAP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # BVH (x, y, z) -> z-up (z, x, y)


def _arm_angles(t, phase):
    """Smooth, bounded shoulder/elbow/wrist Euler angles (ZXY per joint), degrees."""
    s = np.sin(2 * np.pi * 0.4 * t + phase)
    c = np.cos(2 * np.pi * 0.3 * t + phase)
    return np.stack([20 + 25 * s, 30 * c, 10 * s, 0 * t, -40 - 30 * c, 0 * t, 5 * s, 0 * t, 60 * c], axis=1)


def _motion(fps, seconds, torso_moves):
    t = np.arange(int(seconds * fps)) / fps
    m = np.zeros((t.size, 30))
    m[:, 1] = 100.0
    if torso_moves:
        m[:, 0] = 30 * np.sin(0.5 * t)  # walk sideways and turn
        m[:, 2] = 50 * t
        m[:, 4] = 40 * np.sin(0.7 * t)  # root yaw (Yrotation)
        m[:, BACK] = np.stack([5 * np.sin(t), 10 * np.sin(0.8 * t), 15 * np.sin(0.6 * t)], axis=1)
    m[:, LEFT] = _arm_angles(t, 0.0)
    m[:, RIGHT] = _arm_angles(t, 1.0)
    return m


def _mirror_motion(m):
    """The same performance reflected through the body's sagittal plane (BVH x -> -x)."""
    out = m.copy()
    out[:, 0] = -m[:, 0]
    out[:, 3] = -m[:, 3]  # root Z rotation
    out[:, 4] = -m[:, 4]  # root Y rotation
    for block in (BACK, NECK):
        z, x, y = block.start, block.start + 1, block.start + 2
        out[:, z], out[:, y] = -m[:, z], -m[:, y]
    left, right = m[:, LEFT].copy(), m[:, RIGHT].copy()
    for src, dst in ((left, RIGHT), (right, LEFT)):
        mir = src.copy()
        for k in range(3):
            mir[:, 3 * k] *= -1  # Z
            mir[:, 3 * k + 2] *= -1  # Y
        out[:, dst] = mir
    return out


def _write_clip(folder, name, motion, fps, description):
    write_bvh(folder / name, JOINTS, motion, 1.0 / fps)
    manifest = folder / "manifest.csv"
    header = "file,fps,units,subject,description,upper_arm_cm,forearm_cm,left_arm_joints\n"
    rows = manifest.read_text() if manifest.exists() else header
    rows += f"{name},{fps},cm,test,{description},28,25,LeftShoulder/LeftElbow/LeftWrist\n"
    manifest.write_text(rows)


def _dataset(folder, **kw):
    spec = ImuSpec(imu_rate_hz=kw.pop("rate", 120.0), mag_rate_hz=60.0).noiseless()
    return MocapDataset(root=str(folder), lowpass_hz=0.0, imu=spec, dorsal_axis=(1.0, 0.0, 0.0), **kw)


def test_truth_matches_closed_form_and_imu_is_consistent(tmp_path):
    fps = 120.0
    motion = _motion(fps, 3.0, torso_moves=False)
    _write_clip(tmp_path, "static.bvh", motion, fps, "arm swings")
    trace = _dataset(tmp_path).load("static")
    assert trace.arm.upper_arm == pytest.approx(0.28) and trace.arm.forearm == pytest.approx(0.25)
    # Closed form: torso static and unrotated, so TCS = the z-up map of BVH, origin left shoulder.
    r_sh = Rotation.from_euler("ZXY", motion[:, LEFT][:, 0:3], degrees=True).as_matrix()
    r_el = r_sh @ Rotation.from_euler("ZXY", motion[:, LEFT][:, 3:6], degrees=True).as_matrix()
    elbow = (r_sh @ np.array([0.0, -0.28, 0.0])) @ MAP.T
    wrist = elbow + (r_el @ np.array([0.0, -0.25, 0.0])) @ MAP.T
    np.testing.assert_allclose(trace.truth.elbow, elbow, atol=1e-9)
    np.testing.assert_allclose(trace.truth.wrist, wrist, atol=1e-9)
    np.testing.assert_allclose(trace.truth.yaw, 0.0, atol=1e-12)
    r_w = quat_to_matrix(trace.truth.quat_watch)
    x = (wrist - elbow) / 0.25
    np.testing.assert_allclose(r_w[:, :, 0], x, atol=1e-9)  # watch x along elbow->wrist
    # Accelerometer: R f + g is the wrist's second difference (the IMU's own differentiator).
    lin = np.einsum("nij,nj->ni", r_w, trace.accel.data) + GRAVITY
    dt = 1.0 / fps
    acc = (wrist[2:] - 2 * wrist[1:-1] + wrist[:-2]) / dt**2
    np.testing.assert_allclose(lin[1:-1], acc, atol=1e-6)
    # Gyroscope: R_{k+1} = R_k exp([w_k] dt) (imu.py's convention).
    step = Rotation.from_rotvec(trace.gyro.data[:-1] * dt).as_matrix()
    np.testing.assert_allclose(r_w[:-1] @ step, r_w[1:], atol=1e-9)
    assert trace.meta["arm"] == "left" and not trace.meta["low_fps"]


def test_right_arm_clip_is_mirrored_into_the_same_left_arm(tmp_path):
    fps = 60.0
    motion = _motion(fps, 2.0, torso_moves=True)
    _write_clip(tmp_path, "left_hand.bvh", motion, fps, "wave left hand")
    _write_clip(tmp_path, "right_hand.bvh", _mirror_motion(motion), fps, "wave right hand")
    ds = _dataset(tmp_path, rate=fps)
    left, right = ds.load("left_hand"), ds.load("right_hand")
    assert right.meta["mirrored"] and not left.meta["mirrored"]
    np.testing.assert_allclose(right.truth.elbow, left.truth.elbow, atol=1e-9)
    np.testing.assert_allclose(right.truth.wrist, left.truth.wrist, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(right.truth.quat_watch), quat_to_matrix(left.truth.quat_watch),
                               atol=1e-9)
    np.testing.assert_allclose(right.accel.data, left.accel.data, atol=1e-6)
    np.testing.assert_allclose(right.gyro.data, left.gyro.data, atol=1e-9)
    # The test mirrors through the same world plane as the loader (BVH x = ECS y): the two
    # reflections cancel, so even the facing yaw and the magnetometer agree.
    np.testing.assert_allclose(right.truth.yaw, left.truth.yaw, atol=1e-9)
    np.testing.assert_allclose(right.mag.data, left.mag.data, atol=1e-9)


def test_moving_torso_stays_in_the_imu(tmp_path):
    """Walking and turning: truth is in TCS, the accelerometer feels the world motion."""
    fps = 120.0
    motion = _motion(fps, 3.0, torso_moves=True)
    _write_clip(tmp_path, "walk.bvh", motion, fps, "walk")
    trace = _dataset(tmp_path).load("walk")
    r_tcs = quat_to_matrix(trace.truth.quat_watch)
    yaw = trace.truth.yaw
    assert np.ptp(yaw) > np.radians(30)
    r_ecs = np.einsum("nij,njk->nik", Rotation.from_euler("z", yaw[:, None]).as_matrix(), r_tcs)
    dt = 1.0 / fps
    step = Rotation.from_rotvec(trace.gyro.data[:-1] * dt).as_matrix()
    np.testing.assert_allclose(r_ecs[:-1] @ step, r_ecs[1:], atol=1e-9)
    # Gravity-free acceleration in TCS differs from the second difference of the TCS wrist
    # by the torso's own motion (0.5 m/s forward walk, sideways sway, turning).
    lin_tcs = np.einsum("nij,nj->ni", r_tcs, trace.accel.data) + GRAVITY
    w = trace.truth.wrist
    acc_tcs = (w[2:] - 2 * w[1:-1] + w[:-2]) / dt**2
    assert np.median(np.linalg.norm(lin_tcs[1:-1] - acc_tcs, axis=1)) > 0.05


def test_resampling_a_30fps_clip_keeps_slow_accelerations(tmp_path):
    """30 fps -> 200 Hz by cubic splines: a 0.4 Hz swing keeps its acceleration within 1%."""
    fps = 30.0
    motion = _motion(fps, 6.0, torso_moves=False)
    _write_clip(tmp_path, "slow.bvh", motion, fps, "slow")
    _write_clip(tmp_path, "fast.bvh", _motion(600.0, 6.0, torso_moves=False), 600.0, "fine")
    ds = _dataset(tmp_path, rate=200.0)
    slow, fine = ds.load("slow"), ds.load("fast")
    assert slow.meta["low_fps"] and not fine.meta["low_fps"]
    n = min(len(slow.accel.t), len(fine.accel.t))
    np.testing.assert_allclose(slow.accel.t[:n], fine.accel.t[:n], atol=1e-12)
    mid = slice(20, n - 20)
    err = np.linalg.norm(slow.accel.data[mid] - fine.accel.data[:n][mid], axis=1)
    lin = np.linalg.norm(np.einsum("nij,nj->ni", quat_to_matrix(fine.truth.quat_watch[:n][mid]),
                                   fine.accel.data[:n][mid]) + GRAVITY, axis=1)
    assert np.median(err) < 0.01 * np.median(lin) + 1e-3


def test_bad_inputs_give_clear_errors(tmp_path):
    fps = 60.0
    _write_clip(tmp_path, "ok.bvh", _motion(fps, 1.0, False), fps, "x")
    (tmp_path / "extra.bvh").write_text((tmp_path / "ok.bvh").read_text())
    with pytest.raises(DataError, match="units"):
        _dataset(tmp_path).load("extra")
    assert _dataset(tmp_path, units="cm").load("extra").arm.upper_arm == pytest.approx(0.28)
    with pytest.raises(DataError, match="trace_id"):
        _dataset(tmp_path).load("nope")
    with pytest.raises(DataError, match="root"):
        MocapDataset(root=str(tmp_path / "missing")).trace_ids()
    with pytest.raises(ConfigError, match="units"):
        MocapDataset(units="furlong")
    with pytest.raises(ConfigError, match="lowpass_hz"):
        MocapDataset(lowpass_hz=-1)
    # manifest arm length disagreeing with the skeleton (wrong units) is refused
    text = (tmp_path / "manifest.csv").read_text().replace(",28,25,", ",11.02,9.84,")
    (tmp_path / "manifest.csv").write_text(text)
    with pytest.raises(DataError, match="upper_arm"):
        _dataset(tmp_path).load("ok")


def test_shared_clips_load_with_manifest_arms(shared_data):
    ds = MocapDataset(imu=ImuSpec().noiseless())
    ids = ds.trace_ids()
    assert len(ids) == 27
    for tid in ("bn2_wave-right-hand_normal_001", "cmu_daz_02_01", "cmu_max_131_01"):
        trace = ds.load(tid)
        assert trace.truth is not None and trace.accel.rate_hz == pytest.approx(200.0)
        lu = np.linalg.norm(trace.truth.elbow, axis=1)
        assert np.percentile(np.abs(lu - trace.arm.upper_arm), 99) < 0.005
        # at rest-like moments the accelerometer reads about 1 g
        assert 8.5 < np.median(np.linalg.norm(trace.accel.data, axis=1)) < 14.0
    assert ds.load("bn2_wave-right-hand_normal_001").meta["mirrored"]
    assert ds.load("cmu_daz_02_01").meta["trimmed_frames"] > 0


@pytest.mark.parametrize("with_lengths", [True, False])
def test_wrong_units_in_the_manifest_name_the_clip_and_the_fitting_unit(shared_data, tmp_path, with_lengths):
    """A clip in cm declared as mm: refused naming the clip file, the manifest's 'units' field and
    the unit that fits, whether or not the manifest lists the arm lengths."""
    import csv
    import shutil

    from armtrak_bench.datasets.mocap import MocapDataset
    from armtrak_bench.errors import DataError

    clip = "bn2_run_normal_001.bvh"
    shutil.copy(shared_data / "mocap" / clip, tmp_path / clip)
    with open(shared_data / "mocap" / "manifest.csv", newline="", encoding="utf-8-sig") as fh:
        rows = [r for r in csv.DictReader(fh) if r["file"] == clip]
    assert rows[0]["units"] == "cm"
    rows[0]["units"] = "mm"
    if not with_lengths:
        rows[0]["upper_arm_cm"] = rows[0]["forearm_cm"] = ""
    with open(tmp_path / "manifest.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    ds = MocapDataset(root=str(tmp_path))
    with pytest.raises(DataError, match=r"field 'units'.*with units 'mm'.*with units 'cm' it would be 24\.3 cm") as err:
        ds.load(ds.trace_ids()[0])
    assert clip in str(err.value) and "manifest.csv 'units' column" in str(err.value)
