"""Clock synchronisation (armtrak_bench/datasets/sync.py): known mappings recovered from synthetic streams,
streams without shared motion refused, meta.json "sync", the armtrak-sync command, the validator."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from armtrak_bench.commands import sync as sync_command
from armtrak_bench.datasets import sync
from armtrak_bench.datasets.recorded import inspect_recording, load_recording, write_recording
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.frames import rot_z


@pytest.fixture(scope="module")
def sim():
    ds = SimulatedDataset(name="sync_test", n_users=2, sessions=("free_form",), free_form_s=16.0,
                          turn_rate_per_min=20.0, cache=False)
    return [ds.load(i) for i in ds.trace_ids()]


def _world(trace):
    """Elbow and wrist in a z-up world frame (TCS turned by the facing yaw)."""
    r = rot_z(trace.truth.yaw)
    return (np.einsum("mij,mj->mi", r, trace.truth.elbow), np.einsum("mij,mj->mi", r, trace.truth.wrist))


def _skeleton(trace, t_watch, offset_clock, rate, noise_m=0.0, seed=0):
    """Skeleton frames taken at watch times t_watch (s from the first accel sample), stamped on a
    skeleton clock t_skel = 50 + (t_watch - offset_clock) / rate (so the true mapping's offset, the
    watch time of the first frame, is t_watch[0], and its rate is ``rate``)."""
    el, wr = _world(trace)
    t = trace.truth.t
    e = np.stack([np.interp(t_watch + trace.accel.t[0], t, el[:, k]) for k in range(3)], 1)
    w = np.stack([np.interp(t_watch + trace.accel.t[0], t, wr[:, k]) for k in range(3)], 1)
    rng = np.random.default_rng(seed)
    e, w = e + rng.normal(0, noise_m, e.shape), w + rng.normal(0, noise_m, w.shape)
    t_skel = 50.0 + (t_watch - offset_clock) / rate
    return t_skel, e, w


def _mapping_error(result, t_skel, t_watch):
    """Largest error of the mapped skeleton times over the frames, s."""
    return float(np.max(np.abs(result.to_watch(t_skel - t_skel[0]) - t_watch)))


def test_known_offset_rate_and_dropped_frames_are_recovered_within_one_sample(sim):
    """30 fps skeleton on a clock 0.4 % fast, starting 1.7 s after the watch, 15 % of the frames
    dropped: every frame is mapped within one IMU sample period (5 ms at 200 Hz)."""
    tr = sim[0]
    rng = np.random.default_rng(3)
    t_watch = np.arange(1.7, tr.duration - 0.5, 1 / 30)
    t_watch = t_watch[rng.random(t_watch.size) > 0.15]
    ts, e, w = _skeleton(tr, t_watch, offset_clock=1.2, rate=1.004)
    res = sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts, e, w,
                             sync.SyncOptions(rate_tolerance=0.01))
    period = 1 / tr.accel.rate_hz
    assert _mapping_error(res, ts, t_watch) < period
    assert res.rate == pytest.approx(1.004, abs=2e-4)
    assert res.offset_s == pytest.approx(t_watch[0], abs=period)
    assert res.correlation > 0.95 and 0 < res.offset_sd_s < period
    assert res.source == "estimated" and res.overlap_s > 10


def test_irregular_kinect_starting_late_is_mapped_within_one_frame(sim):
    """A Kinect-like skeleton: 17-19 fps irregular frames, 5 mm joint noise, starting 4 s after
    the watch: every frame within one skeleton frame period (1/19 s) of its true watch time."""
    tr = sim[1]
    rng = np.random.default_rng(5)
    t_watch = 4.0 + np.cumsum(rng.uniform(1 / 19, 1 / 17, 300))
    t_watch = t_watch[t_watch < tr.duration - 0.3]
    ts, e, w = _skeleton(tr, t_watch, offset_clock=0.0, rate=1.0, noise_m=0.005, seed=1)
    res = sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts, e, w)
    assert _mapping_error(res, ts, t_watch) < 1 / 19
    assert res.offset_s == pytest.approx(t_watch[0], abs=1 / 19)
    assert res.correlation > 0.8 and res.offset_sd_s < 0.03
    assert dict(res.channel_correlations).keys() == {"forearm_force", "turn_rate"}


def test_piecewise_warp_follows_a_clock_that_changes_speed(sim):
    """The skeleton clock runs 2 % slow for the first half and 2 % fast for the second: the warp
    maps the frames better than the best line does."""
    tr = sim[0]
    t_watch = np.arange(0.5, tr.duration - 0.5, 1 / 30)
    mid = t_watch[len(t_watch) // 2]
    rate = np.where(t_watch < mid, 0.98, 1.02)
    ts = 50.0 + np.concatenate([[0.0], np.cumsum(np.diff(t_watch) / rate[1:])])
    _, e, w = _skeleton(tr, t_watch, 0.0, 1.0)
    lin = sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts, e, w,
                             sync.SyncOptions(rate_tolerance=0.03, bootstrap=0))
    warp = sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts, e, w,
                              sync.SyncOptions(rate_tolerance=0.03, bootstrap=0, warp_knot_s=2.0))
    assert len(warp.knots_skeleton_s) >= 3 and np.all(np.diff(warp.knots_watch_s) > 0)
    err_lin, err_warp = _mapping_error(lin, ts, t_watch), _mapping_error(warp, ts, t_watch)
    assert err_warp < 0.5 * err_lin and err_warp < 0.03, (err_lin, err_warp)
    assert warp.correlation > lin.correlation


def test_streams_without_shared_motion_are_refused(sim):
    tr, other = sim
    t_watch = np.arange(0.5, tr.duration - 0.5, 1 / 30)
    ts, e, w = _skeleton(tr, t_watch, 0.0, 1.0)
    # a skeleton that stands still
    with pytest.raises(DataError, match="share no motion.*flat") as info:
        sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts,
                           np.broadcast_to(e[0], e.shape), np.broadcast_to(w[0], w.shape), where="x/skeleton.csv")
    assert info.value.where == "x/skeleton.csv" and info.value.field == "sync" and "meta.json" in info.value.fix
    # a skeleton of another session (another user's motion)
    ts2, e2, w2 = _skeleton(other, t_watch, 0.0, 1.0)
    with pytest.raises(DataError, match="share no motion: the best mean correlation"):
        sync.estimate_sync(tr.accel.t, tr.accel.data, tr.gyro.t, tr.gyro.data, ts2, e2, w2,
                           sync.SyncOptions(min_correlation=0.6))


def test_knobs_are_validated():
    with pytest.raises(ConfigError, match="channels"):
        sync.SyncOptions(channels=("elevation",))
    with pytest.raises(ConfigError, match="lowpass_hz"):
        sync.SyncOptions(lowpass_hz=30.0)
    with pytest.raises(ConfigError, match="sync.auto.bogus"):
        sync.SyncOptions.from_meta({"bogus": 1}, "meta.json")
    with pytest.raises(ConfigError, match="sync.auto.min_correlation"):
        sync.SyncOptions.from_meta({"min_correlation": 2}, "meta.json")


def _late_recording(tmp_path, trace, late_s=0.37, name="rec"):
    """A recording whose skeleton clock reads late_s late (time_offsets_s would be -late_s)."""
    folder = write_recording(tmp_path / name, trace)
    path = folder / "skeleton.csv"
    lines = path.read_text().splitlines()
    out = [lines[0]]
    for k, line in enumerate(lines[1:]):
        if k % 7:  # keep every 7th frame: about 29 fps
            continue
        v = line.split(",")
        out.append(",".join([repr(float(v[0]) + late_s)] + v[1:]))
    path.write_text("\n".join(out) + "\n")
    return folder


def _edit_meta(folder, **kw):
    meta = json.loads((folder / "meta.json").read_text())
    meta.update(kw)
    (folder / "meta.json").write_text(json.dumps(meta))
    return meta


def test_meta_sync_auto_and_given_align_the_skeleton(tmp_path, sim):
    tr = sim[0]
    folder = _late_recording(tmp_path, tr)
    plain = load_recording(folder)
    _edit_meta(folder, sync="auto")
    auto = load_recording(folder)
    assert auto.meta["sync_source"] == "estimated" and auto.meta["sync_correlation"] > 0.9
    # the skeleton's first kept frame is the IMU's first sample: offset 0 on the watch clock
    assert abs(auto.meta["sync_offset_s"]) < 0.005 and abs(auto.meta["sync_rate"] - 1) < 1e-3
    truth_t = tr.truth.t - tr.accel.t[0]

    def err(trace):
        e = np.stack([np.interp(truth_t, trace.truth.t, trace.truth.elbow[:, k]) for k in range(3)], 1)
        inside = (truth_t > trace.truth.t[0] + 0.4) & (truth_t < trace.truth.t[-1] - 0.4)
        return float(np.median(np.linalg.norm(e - tr.truth.elbow, axis=1)[inside]))

    assert err(auto) < 0.003 < err(plain)  # 0.37 s of misalignment, undone
    _edit_meta(folder, sync={"offset_s": 0.0, "rate": 1.0})
    given = load_recording(folder)
    assert given.meta["sync_source"] == "given" and err(given) < 1e-3
    _edit_meta(folder, sync={"rate": 1.0})
    with pytest.raises(DataError, match="sync"):
        load_recording(folder)
    _edit_meta(folder, sync={"auto": {"max_offset_s": -1}})
    with pytest.raises(DataError, match="sync.auto.max_offset_s|max_offset_s"):
        load_recording(folder)


def test_armtrak_sync_prints_and_writes_the_mapping(tmp_path, sim, capsys):
    tr = sim[0]
    folder = _late_recording(tmp_path / "all", tr)
    _edit_meta(folder, user="alice")
    assert sync_command.main([str(tmp_path / "all")]) == 0
    out = capsys.readouterr().out
    assert "ok:" in out and re.search(r"offset [+-]0\.00", out) and "1 recording(s): 1 synchronised" in out
    assert "sync" not in json.loads((folder / "meta.json").read_text())
    assert sync_command.main([str(folder), "--write"]) == 0
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["user"] == "alice" and meta["sync"]["source"] == "armtrak-sync"
    assert abs(meta["sync"]["offset_s"]) < 0.005
    assert load_recording(folder).meta["sync_source"] == "armtrak-sync"
    assert sync_command.main([str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert sync_command.main([str(tmp_path / "empty")]) == 2
    assert "holds no recording" in capsys.readouterr().err


def test_validator_reports_the_mapping_and_warns_on_a_wrong_offset(tmp_path, sim):
    from armtrak_bench.datasets.validate import validate_folder

    folder = _late_recording(tmp_path, sim[0])
    problems = validate_folder(folder)
    info = [p for p in problems if p.field == "sync" and p.severity == "info"]
    assert len(info) == 1 and re.search(r"offset [+-]0\.00", info[0].problem)
    warn = [p for p in problems if p.field == "sync" and p.severity == "warning"]
    assert len(warn) == 1 and "declared alignment" in warn[0].problem  # 0.37 s off
    _edit_meta(folder, time_offsets_s={"skeleton": -0.37})
    assert not [p for p in validate_folder(folder) if p.field == "sync" and p.severity == "warning"]


def test_sync_result_round_trips_through_meta():
    r = sync.SyncResult(offset_s=1.5, rate=1.01, knots_skeleton_s=(0.0, 2.0, 4.0), knots_watch_s=(1.5, 3.5, 5.6),
                        correlation=0.9, residual=0.3, offset_sd_s=0.01, overlap_s=4.0)
    back = sync.SyncResult.from_meta(r.as_meta(), "meta.json")
    t = np.array([-1.0, 0.0, 1.0, 3.0, 5.0])
    np.testing.assert_allclose(back.to_watch(t), r.to_watch(t))
    np.testing.assert_allclose(r.to_watch(t), [0.5, 1.5, 2.5, 4.55, 6.65])
    with pytest.raises(DataError, match="knots"):
        sync.SyncResult.from_meta({"offset_s": 0, "knots": [[0, 1], [1, 0.5]]}, "meta.json")


def test_utd_mhad_auto_sync_is_estimated_once_and_kept_beside_the_conversion(tmp_path, sim):
    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset
    from tests.unit.test_utd_mhad import _write_trial

    tr = sim[0]
    _write_trial(tmp_path, tr)  # skeleton at every other IMU sample, over the same span
    ds = UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0, sync="auto")
    assert UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0).sync == "auto"  # the default (measured)
    assert ds.version != UtdMhadDataset(root=str(tmp_path), imu_rate_hz=200.0, sync="stretch").version
    trace = ds.load("a03_s2_t1")
    assert trace.meta["sync_source"] == "estimated" and trace.meta["sync_correlation"] > 0.95
    # the stretch is exact here; the estimate must agree with it to well within one IMU sample
    assert abs(trace.meta["sync_offset_s"]) < 0.003
    np.testing.assert_allclose(trace.truth.elbow, tr.truth.elbow[: len(trace.truth.t)], atol=0.005)
    cached = list(ds.recording_folder("a03_s2_t1").glob("sync-*.json"))
    assert len(cached) == 1
    assert ds.load("a03_s2_t1").meta["sync_offset_s"] == trace.meta["sync_offset_s"]
    with pytest.raises(ConfigError, match="sync"):
        UtdMhadDataset(root=str(tmp_path), sync="warp")


def test_correlation_at_scores_a_given_mapping(tmp_path, sim):
    """The report's 'correlation at the stretch' row: the true mapping scores near 1, one 0.37 s
    off scores lower, on the same signals."""
    from armtrak_bench.datasets.recorded import _align

    rec = inspect_recording(_late_recording(tmp_path, sim[0]))
    streams, _, _ = _align(rec)
    good = sync.correlation_at(rec, streams, sync.SyncResult(0.0, 1.0))
    off = sync.correlation_at(rec, streams, sync.SyncResult(0.37, 1.0))
    assert good > 0.99 and off < good - 0.1
