"""Ground-truth orientation of skeleton datasets: no noisier than the gyroscope (issue 13 item 3).

A simulated trace is written in the recording format with a Kinect-like skeleton (elbow and
wrist only, 30 fps, white jitter on every joint, no watch quaternion) and loaded with each truth
construction; the simulator's exact orientation is the reference.
"""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.datasets.recorded import RecordedDataset, load_recording, write_recording
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError
from armtrak_bench.arm.frames import angle_between_rotations_deg
from armtrak_bench.orientation.sources import anchored_rotations, integrate_gyro, rotation_rate_rms_deg

JITTER_M = 0.015
"""Per-joint, per-axis jitter std, m (Kinect v1 joints jitter by of the order of 1-2 cm)."""


@pytest.fixture(scope="module")
def trace():
    ds = SimulatedDataset(n_users=1, sessions=("free_form",), free_form_s=15.0, cache=False)
    return ds.load(ds.trace_ids()[0])


@pytest.fixture(scope="module")
def kinect_folder(trace, tmp_path_factory):
    return write_kinect(tmp_path_factory.mktemp("kinect") / "rec", trace)


def write_kinect(folder, trace):
    """The trace as a recording whose skeleton is Kinect-like: 30 fps, jittery, no watch quaternion."""
    folder = write_recording(folder, trace)
    path = folder / "skeleton.csv"
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    data = data[:: int(round(trace.accel.rate_hz / 30.0))]
    rng = np.random.default_rng(7)
    keep = [i for i, h in enumerate(header) if not h.startswith("watch_q")]
    for i, h in enumerate(header):
        if h.startswith(("left_elbow_", "left_wrist_")):
            data[:, i] += rng.normal(0.0, JITTER_M, size=len(data))
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([header[i] for i in keep])
        w.writerows(data[:, keep].tolist())
    return folder


def errors_to_truth(trace, loaded):
    """Per-sample angle (deg) between a loaded truth orientation and the simulator's exact one."""
    ref = Slerp(trace.truth.t, Rotation.from_quat(trace.truth.quat_watch))(loaded.truth.t).as_matrix()
    return angle_between_rotations_deg(Rotation.from_quat(loaded.truth.quat_watch).as_matrix(), ref)


def test_gyro_anchored_truth_is_closer_and_as_smooth_as_the_gyro(trace, kinect_folder):
    old = load_recording(kinect_folder, truth_orientation="skeleton")
    new = load_recording(kinect_folder, truth_orientation="gyro_anchored")
    assert old.meta["truth_orientation"].startswith("triad")
    assert new.meta["truth_orientation"].startswith("gyro_anchored")
    # Elbow and wrist truth are the skeleton's either way.
    assert np.array_equal(old.truth.elbow, new.truth.elbow)
    e_old, e_new = errors_to_truth(trace, old), errors_to_truth(trace, new)
    assert np.median(e_new) < 0.5 * np.median(e_old)
    assert np.percentile(e_new, 90) < np.percentile(e_old, 90)
    gyro_rms = float(np.degrees(np.sqrt(np.mean(np.sum(np.asarray(new.gyro.data) ** 2, axis=1)))))
    exact_rms = rotation_rate_rms_deg(trace.truth.t, trace.truth.quat_watch)
    new_rms = rotation_rate_rms_deg(new.truth.t, new.truth.quat_watch)
    old_rms = rotation_rate_rms_deg(old.truth.t, old.truth.quat_watch)
    assert abs(new_rms / gyro_rms - 1.0) < 0.05
    assert abs(exact_rms / gyro_rms - 1.0) < 0.05  # the reference itself: the gyro is right here
    assert old_rms > 1.3 * gyro_rms  # the jittery construction this replaces


def test_anchoring_recovers_a_constant_offset_and_a_gyro_bias(trace):
    """The fit on clean anchors: the gyro integrated from a wrong start and with a bias of
    1 deg/s ends within a fraction of a degree of the truth (the window follows the drift)."""
    t = np.asarray(trace.accel.t)
    r_true = Rotation.from_quat(trace.truth.quat_watch).as_matrix()  # yaw-free world = TCS here
    yaw = np.unwrap(trace.truth.yaw)
    assert np.ptp(yaw) < 1e-12  # no turning: TCS is an inertial frame up to a constant yaw
    from armtrak_bench.arm.frames import rot_z

    r_world = rot_z(yaw[0]) @ r_true
    gyro = np.asarray(trace.gyro.data) + np.radians(1.0) * np.array([0.6, -0.8, 0.0])
    base = Rotation.from_euler("xyz", [40, -20, 70], degrees=True).as_matrix() @ integrate_gyro(t, gyro, "forward")
    forearm = r_world[:, :, 0]
    got = anchored_rotations(t, base, forearm, np.asarray(trace.accel.data), window_s=1.0)
    err = angle_between_rotations_deg(got, r_world)
    assert np.median(err) < 1.0
    # Without anchors the start offset stays: tens of degrees.
    assert np.median(angle_between_rotations_deg(base, r_world)) > 20.0


def test_truth_orientation_is_a_validated_knob_that_enters_the_version(kinect_folder):
    with pytest.raises(ConfigError, match="truth_orientation"):
        RecordedDataset(path=str(kinect_folder), truth_orientation="kinect")
    a = RecordedDataset(path=str(kinect_folder), truth_orientation="skeleton")
    b = RecordedDataset(path=str(kinect_folder))
    assert b.truth_orientation == "gyro_anchored" and a.version != b.version
    assert b.load(b.trace_ids()[0]).meta["truth_orientation"].startswith("gyro_anchored")
    with pytest.raises(Exception, match="rotation_vector"):
        RecordedDataset(path=str(kinect_folder), truth_orientation="fused").load(b.trace_ids()[0])


def test_fused_truth_is_the_rotation_vector_turned_onto_the_skeleton(tmp_path):
    """A game rotation vector (arbitrary heading) without other errors: one alignment for the
    whole trace, whose own error is the skeleton jitter averaged over every frame (about 5 deg
    per frame at 1.5 cm over 430 frames: measured 0.04, 0.22, 0.63 deg at 0, 0.5, 1.5 cm), so
    a constant offset below 1 deg against the jittery TRIAD's 8.6 deg median."""
    from armtrak_bench.simulation.imu import FusedSpec

    ds = SimulatedDataset(n_users=1, sessions=("free_form",), free_form_s=15.0, cache=False,
                          fused=replace(FusedSpec("game_rotation_vector", rate_hz=200.0).errorless(),
                                        latency_s=0.04))  # the delay is estimated and removed
    trace = ds.load(ds.trace_ids()[0])
    folder = write_kinect(tmp_path / "rec", trace)
    fused = load_recording(folder, truth_orientation="fused")
    assert fused.meta["truth_orientation"].startswith("fused")
    assert np.median(errors_to_truth(trace, fused)) < 1.0
    assert np.median(errors_to_truth(trace, load_recording(folder, truth_orientation="skeleton"))) > 2.0
