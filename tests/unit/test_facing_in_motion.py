"""Facing direction without a still hang (fdm.mode motion / hang_then_motion)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from armtrak_bench.arm.model import ArmLengths, RELAXED_HANG_DEG, forward_kinematics
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError
from armtrak_bench.orientation.facing import FacingDetector, cut_start, filter_frame_yaw, wrap_angle
from armtrak_bench.arm.frames import rot_z
from armtrak_bench.orientation.sources import ComplementaryOrientation

ARM = ArmLengths(0.28, 0.25)
FS = 100.0
# Arm raised forward with the forearm straight ahead, and bent in front of the chest.
FORWARD = forward_kinematics(np.array([90.0, 0.0, 0.0, 0.0, 90.0]), ARM).r_watch
HANG = forward_kinematics(np.asarray(RELAXED_HANG_DEG, float), ARM).r_watch


def _sim(yaw_deg: float, sessions=("free_form", "below_shoulder")) -> SimulatedDataset:
    return SimulatedDataset(name="facing_in_motion", n_users=1, sessions=sessions, free_form_s=20.0,
                            below_shoulder_s=20.0, facing_yaw_deg=yaw_deg, cache=False)


def _source(mode: str, **knobs) -> ComplementaryOrientation:
    # With the magnetometer the filter's earth frame is ENU, so the known yaw is the target.
    return ComplementaryOrientation(use_mag=True, fdm=FacingDetector(mode=mode, **knobs))


@pytest.mark.parametrize("yaw_deg", [40.0, -120.0])
def test_motion_mode_finds_a_known_yaw_on_simulated_traces_started_in_motion(yaw_deg):
    # The first 3 s (the start-of-trace hang lasts 1.5 s) are cut. Measured errors of the motion
    # estimate on these traces: 27-36 deg (the forearm points toward the midline or out to the
    # side, depending on the session: docs/sensor_pipeline.md); stated bound 40 deg. A constant
    # yaw cannot pass for both parametrised yaws, 160 deg apart.
    ds = _sim(yaw_deg)
    for tid in ds.trace_ids():
        trace = cut_start(ds.load(tid), 3.0)
        assert trace.truth.t[0] >= trace.t0 and trace.duration == pytest.approx(17.0, abs=0.1)
        res = _source("motion").run(trace.without_truth())
        assert res.facing.mode == "motion" and res.facing.ok.all()
        err = np.degrees(np.abs(wrap_angle(res.facing.yaw - np.radians(yaw_deg))))
        assert np.ptp(res.facing.yaw) == 0.0  # one yaw for the trace
        assert err.max() < 40.0, (tid, err.max())
        # The scoring helper agrees with the known yaw in this ENU frame (filter error only).
        ref = filter_frame_yaw(trace, res.earth.r_ecs, res.earth.t)
        assert np.median(np.degrees(np.abs(wrap_angle(ref - np.radians(yaw_deg))))) < 5.0


def test_hang_then_motion_is_the_hang_detector_bit_for_bit_where_a_hang_exists():
    ds = _sim(25.0, sessions=("free_form",))
    trace = ds.load(ds.trace_ids()[0]).without_truth()
    old = _source("hang").run(trace)
    new = _source("hang_then_motion").run(trace)
    assert old.facing.fixes.size > 0 and new.facing.mode == "hang"
    for a, b in ((old.facing.yaw, new.facing.yaw), (old.facing.ok, new.facing.ok),
                 (old.facing.fixes, new.facing.fixes), (old.view.quat_watch, new.view.quat_watch),
                 (old.view.accel, new.view.accel)):
        assert np.array_equal(a, b)


def _constructed(yaw: float, r_tcs: np.ndarray, seconds: float = 3.0, wnorm: float = 2.0):
    n = int(seconds * FS)
    t = np.arange(n) / FS
    return t, np.broadcast_to(rot_z(yaw) @ r_tcs, (n, 3, 3)).copy(), np.tile([wnorm, 0.0, 0.0], (n, 1))


def test_without_a_hang_hang_then_motion_is_the_motion_estimate():
    yaw = np.radians(-65.0)
    t, r, gyro = _constructed(yaw, FORWARD)
    hang = FacingDetector(mode="hang").track(t, r, gyro)
    both = FacingDetector(mode="hang_then_motion").track(t, r, gyro)
    motion = FacingDetector(mode="motion").track(t, r, gyro)
    assert hang.fixes.size == 0 and not hang.ok.any()
    assert both.mode == "motion" and np.array_equal(both.yaw, motion.yaw) and both.ok.all()
    # The forearm points straight ahead: its heading is the torso yaw.
    assert np.allclose(wrap_angle(motion.yaw - yaw), 0.0, atol=1e-9)
    # A still hang is read by the detector, not the motion estimate, in hang_then_motion.
    t2, r2, g2 = _constructed(yaw, HANG, wnorm=0.1)
    assert FacingDetector(mode="hang_then_motion").track(t2, r2, g2).mode == "hang"


def test_offset_turns_the_estimate_and_feasibility_pulls_back_an_impossible_yaw():
    yaw = np.radians(30.0)
    t, r, gyro = _constructed(yaw, FORWARD)
    free = FacingDetector(mode="motion", motion_feasibility=False, motion_offset_deg=-20.0)
    assert np.allclose(free.track(t, r, gyro).yaw, yaw + np.radians(20.0))
    # A raised arm turned in at the shoulder with the elbow bent, seen 140 deg off its true yaw,
    # is an orientation no posture of the range of motion has (the only infeasible 20-deg offset
    # of this posture): an offset that puts the estimate there is pulled to a feasible yaw.
    twisted = forward_kinematics(np.array([90.0, 0.0, 90.0, 90.0, 90.0]), ARM).r_watch
    t, r, gyro = _constructed(0.0, twisted)
    heading = np.degrees(np.arctan2(twisted[1, 0], twisted[0, 0]))
    offset = float(np.degrees(wrap_angle(np.radians(heading - 140.0))))
    back = FacingDetector(mode="motion", motion_feasibility=False, motion_offset_deg=offset)
    kept = FacingDetector(mode="motion", motion_feasibility=True, motion_offset_deg=offset)
    y_back = back.track(t, r, gyro).yaw[0]
    y_kept = kept.track(t, r, gyro).yaw[0]
    assert abs(wrap_angle(y_back - np.radians(140.0))) < 1e-9
    from armtrak_bench.arm.point_cloud import exact_cloud
    from armtrak_bench.arm.sphere_grid import make_elbow_grid

    grid = make_elbow_grid(spacing_deg=10.0)
    assert not exact_cloud(grid, rot_z(-y_back) @ r[:1]).any()
    assert exact_cloud(grid, rot_z(-y_kept) @ r[:1]).any()
    # The nearest feasible yaw of the 10-deg grid: within one step of the impossible one.
    assert 0 < abs(wrap_angle(y_kept - y_back)) <= np.radians(10.0) + 1e-9


def test_the_motion_estimate_never_reads_truth():
    ds = _sim(-80.0, sessions=("below_shoulder",))
    trace = cut_start(ds.load(ds.trace_ids()[0]), 3.0)
    blind = _source("motion").run(trace.without_truth())
    # Truth turned by 90 deg and moved: if the source read any of it the view would change.
    bogus = replace(trace.truth, yaw=trace.truth.yaw + np.pi / 2, elbow=trace.truth.elbow * 0.0)
    seen = _source("motion").run(replace(trace, truth=bogus))
    assert np.array_equal(blind.view.quat_watch, seen.view.quat_watch)
    assert np.array_equal(blind.facing.yaw, seen.facing.yaw)


@pytest.mark.parametrize("knob, value", [("mode", "still"), ("motion_offset_deg", 200.0),
                                         ("motion_feasibility", "yes"), ("motion_rate_hz", 0.0),
                                         ("motion_yaw_step_deg", 0.0), ("motion_grid_deg", 90.0)])
def test_bad_motion_knobs_are_refused(knob, value):
    with pytest.raises(ConfigError, match=knob):
        FacingDetector(**{knob: value})
