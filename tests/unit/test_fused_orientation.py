"""orientation=fused: the watch's own rotation vector, and the simulator's fused stream."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from armtrak_bench.datasets.recorded import inspect_recording, load_recording, write_recording
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.orientation.facing import FacingDetector, facing_metrics
from armtrak_bench.arm.frames import angle_between_rotations_deg, rot_z
from armtrak_bench.simulation.imu import FusedSpec
from armtrak_bench.orientation.sources import FusedOrientation, OracleOrientation, orientation_metrics
from armtrak_bench.types import SensorStream

RNG = np.random.default_rng(0)


def sim(fused, gestures=("circle",)):
    return SimulatedDataset(n_users=1, sessions=("gestures",), gestures=gestures, fused=fused, cache=False)


def first(ds):
    return ds.load(ds.trace_ids()[0])


def true_ecs(trace, t):
    """True R_ecs_from_watch at times t (slerp of the truth, held at the ends)."""
    tr = trace.truth
    tq = np.clip(t, tr.t[0], tr.t[-1])
    r_tcs = Slerp(tr.t, Rotation.from_quat(tr.quat_watch))(tq).as_matrix()
    return rot_z(np.interp(tq, tr.t, np.unwrap(tr.yaw))) @ r_tcs


def canon(q):
    return q * np.where(q[:, 3:] < 0, -1.0, 1.0)


def test_zero_error_fused_with_oracle_facing_is_the_oracle():
    # The fused stream at the IMU rate so that no slerp between samples is involved.
    trace = first(sim(FusedSpec("rotation_vector", rate_hz=200.0).errorless()))
    src = FusedOrientation(facing="oracle")
    assert src.delay(trace) == 0.0
    view = src.torso_view(trace, RNG)
    oracle = OracleOrientation().torso_view(trace, RNG)
    assert np.allclose(canon(view.quat_watch), canon(oracle.quat_watch), atol=1e-12)
    assert np.allclose(view.accel, oracle.accel, atol=1e-9)


def test_rotation_vector_recovers_the_truth_within_the_injected_error():
    spec = FusedSpec("rotation_vector", latency_s=0.04, tilt_error_deg=2.0, heading_error_deg=4.0)
    trace = first(sim(spec))
    rv = trace.fused["rotation_vector"]
    # The error injected, sample by sample: the stream against the truth 40 ms earlier.
    injected = angle_between_rotations_deg(Rotation.from_quat(rv.data).as_matrix(),
                                           true_ecs(trace, rv.t - spec.latency_s))
    src = FusedOrientation(facing="oracle")
    assert abs(src.delay(trace) - spec.latency_s) < 0.005
    res = src.run(trace)
    got = angle_between_rotations_deg(res.earth.r_ecs, true_ecs(trace, res.earth.t))
    # Within the injected error (up to the slerp between 100 Hz samples and the delay estimate).
    assert np.median(got) <= np.median(injected) + 0.2
    assert np.percentile(got, 90) <= np.percentile(injected, 90) + 0.3
    m = orientation_metrics(trace, res)
    assert m["tilt_err_deg_median"] <= spec.tilt_error_deg
    # Reading the stream without the delay is measurably worse on the same trace.
    late = dataclasses.replace(src, latency_s=0.0).run(trace)
    assert np.median(angle_between_rotations_deg(late.earth.r_ecs, true_ecs(trace, late.earth.t))) \
        > np.median(got) + 0.2


def test_game_rotation_vector_heading_is_fixed_by_the_fdm():
    spec = FusedSpec("game_rotation_vector")
    trace = first(sim(spec))
    assert trace.meta["rotation_vector_kind"] == "game_rotation_vector"
    src = FusedOrientation()
    with pytest.raises(ConfigError, match="facing"):
        dataclasses.replace(src, facing="oracle").run(trace)
    res = src.run(trace)
    assert not res.earth.heading_known
    # The heading reference is arbitrary: turning the whole stream about up changes nothing in TCS.
    rv = trace.fused["rotation_vector"]
    turned = Rotation.from_matrix(rot_z(1.234)) * Rotation.from_quat(rv.data)
    other = dataclasses.replace(trace, fused={"rotation_vector": SensorStream(
        "rotation_vector", rv.t, turned.as_quat(), "quat_xyzw")})
    assert np.allclose(canon(src.torso_view(other, RNG).quat_watch), canon(res.view.quat_watch), atol=1e-9)
    # Against the truth: within the injected tilt error, the heading walk over the trace and the
    # FDM's own floor (the same detector run on the TRUE earth-frame orientation).
    t = res.earth.t
    floor = facing_metrics(FacingDetector().track(t, true_ecs(trace, t), np.array(trace.gyro.data),
                                                  np.array(trace.accel.data)),
                           np.interp(t, trace.truth.t, np.unwrap(trace.truth.yaw)), t)
    bound = spec.tilt_error_deg + spec.heading_walk_deg_per_sqrt_s * np.sqrt(trace.duration) \
        + floor["facing_err_deg_median"]
    m = orientation_metrics(trace, res)
    assert m["orient_err_deg_median"] <= bound
    # Without the FDM (the game frame's arbitrary heading taken as the torso's) it is far off.
    raw = Rotation.from_matrix(res.earth.r_ecs).as_quat()
    no_fdm = dataclasses.replace(res, view=dataclasses.replace(res.view, quat_watch=raw))
    assert orientation_metrics(trace, no_fdm)["orient_err_deg_median"] > bound


def test_a_trace_without_a_fused_stream_is_refused():
    trace = first(sim(FusedSpec()))
    assert not trace.fused
    with pytest.raises(DataError) as exc:
        FusedOrientation().torso_view(trace, RNG)
    msg = str(exc.value)
    assert "fused.rotation_vector" in msg and "choose another orientation source" in msg


def test_an_unknown_kind_is_refused_by_the_source_and_the_validator(tmp_path):
    trace = first(sim(FusedSpec("rotation_vector")))
    bad = dataclasses.replace(trace, meta={**trace.meta, "rotation_vector_kind": "magnetic"})
    with pytest.raises(DataError, match="rotation_vector_kind"):
        FusedOrientation().torso_view(bad, RNG)
    folder = write_recording(tmp_path / "rec", trace)
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["rotation_vector_kind"] == "rotation_vector"
    meta["rotation_vector_kind"] = "magnetic"
    (folder / "meta.json").write_text(json.dumps(meta))
    problems = [p for p in inspect_recording(folder).problems if p.field == "rotation_vector_kind"]
    assert problems and problems[0].severity == "error" and "game_rotation_vector" in problems[0].fix


def test_kind_and_stream_round_trip_through_the_recording_format(tmp_path):
    trace = first(sim(FusedSpec("game_rotation_vector")))
    back = load_recording(write_recording(tmp_path / "rec", trace))
    assert back.meta["rotation_vector_kind"] == "game_rotation_vector"
    a = FusedOrientation(latency_s=0.04).torso_view(trace, RNG)
    b = FusedOrientation(latency_s=0.04).torso_view(back, RNG)
    assert np.allclose(canon(a.quat_watch), canon(b.quat_watch), atol=1e-9)


def test_default_fused_none_leaves_the_simulated_traces_and_key_alone():
    plain = sim(FusedSpec())
    assert "fused" not in plain.knobs()  # the knob hash of datasets that predate the knob
    with_fused = sim({"kind": "rotation_vector"})
    assert with_fused.version != plain.version
    a, b = first(plain), first(with_fused)
    # The fused stream draws from its own seed: every other stream is the same.
    for name in ("accel", "gyro", "mag"):
        assert np.array_equal(getattr(a, name).data, getattr(b, name).data)
    assert np.array_equal(a.truth.quat_watch, b.truth.quat_watch)
    assert "rotation_vector_kind" not in a.meta


def test_bad_fused_knobs_are_config_errors():
    with pytest.raises(ConfigError, match="kind"):
        FusedSpec("magnetometer")
    with pytest.raises(ConfigError, match="latency_s"):
        FusedSpec("rotation_vector", latency_s=-0.01)
    with pytest.raises(ConfigError, match="fused.delay"):
        SimulatedDataset(fused={"kind": "rotation_vector", "delay": 0.1})
    with pytest.raises(ConfigError, match="latency_s"):
        FusedOrientation(latency_s=5.0)
