"""Every registered dataset (conf/dataset/*.yaml) obeys the dataset contract (docs/conventions.md sec. 6.4).

For each config that can run here (the simulated ones always; ``recorded`` on recordings written
into a temporary folder; the real ones when ``$ARMTRAK_DATA`` holds them, else skipped with the
reason): it instantiates through the safe registry, with the cheap knob values its class declares
in ``test_settings``; it lists unique trace ids; the first and last trace are valid traces:

- sensor streams of shape (N, 3), finite, in the documented units (m/s^2, rad/s, uT), with
  strictly increasing times and plausible magnitudes (the accelerometer reads about 1 g on
  average, the gyroscope stays under 2000 deg/s: a g / m/s^2 or deg/s / rad/s mix-up shows);
- metadata naming the user (a non-empty id), the session, the dataset and its version;
- ground truth in TCS, metres, about the left shoulder: the elbow at the upper arm's length from
  the origin and the wrist at the forearm's length from the elbow (within 5% in the median, every
  frame within a factor of 2, since a camera skeleton's bones stretch: UTD-MHAD's Kinect forearm
  spans 0.55-1.3 of its median; exactly for a rigid truth such as the simulator's, whose watch x
  axis then also points along the forearm, docs/conventions.md sec. 3), unit quaternions;
- deterministic: a second instance, generating into an empty cache, gives identical arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from armtrak_bench import registry
from armtrak_bench.datasets.base import Dataset
from armtrak_bench.paths import CONF_DIR, DATA_ENV, shared_data_dir
from armtrak_bench.types import Trace

NAMES = registry.group_names("dataset")
SESSIONS = ("free_form", "below_shoulder", "gestures")
UNITS = {"accel": "m/s^2", "gyro": "rad/s", "mag": "uT"}
MAX_GYRO_RAD_S = np.radians(2000.0)
"""The largest rate a smartwatch gyroscope reports (+-2000 deg/s)."""


def _config(name: str) -> dict:
    return OmegaConf.to_container(OmegaConf.load(CONF_DIR / "dataset" / f"{name}.yaml"), resolve=True)


def build_cheap(cfg: dict, where: str) -> Dataset:
    """The dataset of a config, with its class's ``test_settings`` laid over it."""
    cls = registry.resolve_target(cfg["_target_"], where, "dataset")
    unknown = sorted(set(cls.test_settings) - set(registry.knob_names(cls)))
    assert not unknown, f"{cls.__name__}.test_settings names {unknown}, which are not knobs"
    return registry.instantiate({**cfg, **cls.test_settings}, where, "dataset")


def _recordings(tmp_path) -> dict:
    """``recorded`` reads a folder of recordings: write two simulated traces into one."""
    from armtrak_bench.datasets.recorded import write_recording
    from armtrak_bench.datasets.simulated import SimulatedDataset

    sim = SimulatedDataset(n_users=2, sessions=("free_form",), free_form_s=5.0, cache=False, seed=4)
    for trace_id in sim.trace_ids():
        write_recording(tmp_path / "recordings" / trace_id, sim.load(trace_id))
    return {"path": str(tmp_path / "recordings")}


INPUTS = {"recorded": _recordings}
"""Configs that need input files the test makes itself: name -> (tmp_path -> extra knobs)."""
REAL = {"mocap": "mocap", "utd_mhad": "utd_mhad"}
"""Configs that read the real data: name -> its folder under $ARMTRAK_DATA."""


def _dataset(name: str, tmp_path) -> Dataset:
    cfg = _config(name)
    if name in REAL and not (shared_data_dir() / REAL[name]).is_dir():
        pytest.skip(f"dataset '{name}' needs {shared_data_dir() / REAL[name]}: set {DATA_ENV} to the "
                    f"folder holding {REAL[name]}/")
    if name in INPUTS:
        cfg.update(INPUTS[name](tmp_path))
    return build_cheap(cfg, f"dataset '{name}'")


def test_every_dataset_config_is_covered():
    assert {"sim_quick", "sim_paper", "recorded", "mocap", "utd_mhad"} <= set(NAMES)
    assert set(REAL) | set(INPUTS) <= set(NAMES)


def check_stream(trace: Trace, kind: str) -> None:
    stream = getattr(trace, kind)
    where = f"{trace.trace_id}.{kind}"
    assert stream.data.ndim == 2 and stream.data.shape == (len(stream.t), 3), where
    assert len(stream.t) >= 2, where
    assert stream.unit == UNITS[kind], f"{where}: unit {stream.unit!r}"
    assert np.all(np.isfinite(stream.t)) and np.all(np.isfinite(stream.data)), where
    assert np.all(np.diff(stream.t) > 0), f"{where}: times do not increase"


def check_trace(trace: Trace, ds: Dataset) -> None:
    for kind in ("accel", "gyro") + (("mag",) if trace.mag is not None else ()):
        check_stream(trace, kind)
    g = np.median(np.linalg.norm(trace.accel.data, axis=1))
    assert 5.0 < g < 15.0, f"{trace.trace_id}: median |accel| {g:.3g} is not about 9.81 m/s^2"
    assert np.abs(trace.gyro.data).max() < MAX_GYRO_RAD_S, f"{trace.trace_id}: gyro beyond 2000 deg/s"
    meta = trace.meta
    assert isinstance(meta.get("user"), str) and meta["user"], f"{trace.trace_id}: no user id"
    assert meta.get("session") in SESSIONS, f"{trace.trace_id}: session {meta.get('session')!r}"
    assert meta.get("dataset") == ds.name and meta.get("dataset_version") == ds.version

    truth = trace.truth
    assert truth is not None, f"{trace.trace_id}: no ground truth"
    n = len(truth.t)
    for arr, width in ((truth.elbow, 3), (truth.wrist, 3), (truth.quat_watch, 4)):
        assert arr.shape == (n, width) and np.all(np.isfinite(arr))
    assert truth.yaw.shape == (n,) and np.all(np.isfinite(truth.yaw))
    assert np.all(np.diff(truth.t) > 0), f"{trace.trace_id}: truth times do not increase"
    np.testing.assert_allclose(np.linalg.norm(truth.quat_watch, axis=1), 1.0, atol=1e-6)
    # Truth in TCS, metres, about the shoulder: limb lengths as declared (a cm/m mix-up, a
    # shoulder not at the origin or a frame other than TCS shows here).
    upper = np.linalg.norm(truth.elbow, axis=1) / trace.arm.upper_arm
    fore_vec = truth.wrist - truth.elbow
    fore = np.linalg.norm(fore_vec, axis=1) / trace.arm.forearm
    for what, ratio in (("elbow-shoulder", upper), ("wrist-elbow", fore)):
        assert abs(np.median(ratio) - 1) < 0.05, f"{trace.trace_id}: {what} median {np.median(ratio):.3f} x arm"
        assert 0.5 < ratio.min() and ratio.max() < 2.0, f"{trace.trace_id}: {what} off by > 2x"
    if np.ptp(upper) * trace.arm.upper_arm < 1e-3 and np.ptp(fore) * trace.arm.forearm < 1e-3:
        # A rigid truth: the watch's x axis is the forearm (eq. 7) to well under a degree.
        watch_x = Rotation.from_quat(truth.quat_watch).apply([1.0, 0.0, 0.0])
        cos = np.sum(watch_x * fore_vec, axis=1) / np.linalg.norm(fore_vec, axis=1)
        assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 1.0, f"{trace.trace_id}: watch x off the forearm"


def _same(a: Trace, b: Trace) -> None:
    assert a.trace_id == b.trace_id and a.arm == b.arm
    for kind in ("accel", "gyro", "mag"):
        sa, sb = getattr(a, kind), getattr(b, kind)
        assert (sa is None) == (sb is None)
        if sa is not None:
            np.testing.assert_array_equal(sa.t, sb.t)
            np.testing.assert_array_equal(sa.data, sb.data)
    for field in ("t", "elbow", "wrist", "quat_watch", "yaw"):
        np.testing.assert_array_equal(getattr(a.truth, field), getattr(b.truth, field))


@pytest.mark.parametrize("name", NAMES)
def test_dataset_contract(name, tmp_path, monkeypatch):
    check_dataset_contract(lambda: _dataset(name, tmp_path), tmp_path, monkeypatch)


def check_dataset_contract(make, tmp_path, monkeypatch) -> None:
    """The contract checks on the dataset ``make()`` builds (called twice: determinism)."""
    ds = make()
    assert isinstance(ds, Dataset)
    assert isinstance(ds.version, str) and ds.version
    ids = ds.trace_ids()
    assert ids and len(set(ids)) == len(ids), "trace ids are missing or repeated"
    assert ds.trace_ids() == ids, "trace ids are not in a fixed order"
    picked = sorted({ids[0], ids[-1]}, key=ids.index)
    loaded = [ds.load(trace_id) for trace_id in picked]
    for trace_id, trace in zip(picked, loaded):
        assert trace.trace_id == trace_id
        check_trace(trace, ds)

    # Deterministic: another instance, generating (or converting) into an empty cache.
    monkeypatch.setenv("ARMTRAK_CACHE", str(tmp_path / "fresh-cache"))
    again = make()
    assert again.version == ds.version and again.trace_ids() == ids
    for trace in loaded:
        _same(trace, again.load(trace.trace_id))


def test_a_changed_seed_changes_a_simulated_dataset(tmp_path):
    """The determinism check above could pass on a generator that ignores its seed."""
    cfg = _config("sim_quick")
    a = build_cheap(cfg, "sim_quick")
    b = build_cheap({**cfg, "seed": 1}, "sim_quick seed 1")
    assert a.version != b.version
    tid = a.trace_ids()[-1]
    assert not np.array_equal(a.load(tid).accel.data, b.load(tid).accel.data)
