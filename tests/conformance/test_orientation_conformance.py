"""Every registered orientation source (conf/orientation/*.yaml) obeys its contract (docs/conventions.md sec. 6.3).

For each config, on one simulated trace with a magnetometer and the watch's fused rotation vector
(so that every source can run): ``torso_view(trace, rng)`` returns a TorsoView with one sample per
accelerometer sample, at the accelerometer's times; unit quaternions (scalar-last) whose rotation
matrices are proper rotations; finite values; the linear acceleration equal to ``R f + g`` in TCS
(computed here independently); the forearm direction within a few degrees of the truth's (a frame
or quaternion-order mix-up shows at once); the same view for the same rng; and, where the class
claims ``causal``, the same view on a truncated trace up to its end (from the first facing fix
on). The oracle is exact: its view is the truth's orientation, and its optional error has the
requested size and depends on the rng only.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial.transform import Rotation

from armtrak_bench import registry
from armtrak_bench.arm.frames import GRAVITY
from armtrak_bench.orientation.sources import OracleOrientation, OrientationSource
from armtrak_bench.paths import CONF_DIR
from armtrak_bench.types import TorsoView, Trace

NAMES = registry.group_names("orientation")
CUT_S = 6.0
"""Where the causality check truncates the 12-s trace."""
MAX_FOREARM_ERR_DEG = 15.0
"""Median angle between a source's watch x axis (the forearm) in TCS and the truth's, on a clean
start with a hang (measured on this trace: 0 for the oracle, 3.8-5.8 degrees for the estimated
sources; a frame or quaternion-order mix-up gives tens of degrees)."""


def build(name: str) -> OrientationSource:
    cfg = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "orientation" / f"{name}.yaml"), resolve=True)
    return registry.instantiate(cfg, f"orientation '{name}'", "orientation")


@pytest.fixture(scope="module")
def trace() -> Trace:
    from armtrak_bench.datasets.simulated import SimulatedDataset

    ds = SimulatedDataset(n_users=1, sessions=("free_form",), free_form_s=12.0, cache=False, seed=3,
                          fused={"kind": "rotation_vector"})
    return ds.load(ds.trace_ids()[0])


def truncated(trace: Trace, t_end: float) -> Trace:
    """The trace as it was known at t_end: every stream and the truth cut there."""
    def cut(stream):
        keep = stream.t <= t_end
        return replace(stream, t=stream.t[keep], data=stream.data[keep])

    truth = trace.truth
    keep = truth.t <= t_end
    short = replace(truth, t=truth.t[keep], elbow=truth.elbow[keep], wrist=truth.wrist[keep],
                    quat_watch=truth.quat_watch[keep], yaw=truth.yaw[keep])
    return replace(trace, accel=cut(trace.accel), gyro=cut(trace.gyro),
                   mag=None if trace.mag is None else cut(trace.mag), truth=short,
                   fused={k: cut(v) for k, v in trace.fused.items()})


def _same_rotations(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Per-sample angle between two quaternion arrays, degrees (q and -q are the same rotation)."""
    return (Rotation.from_quat(qa).inv() * Rotation.from_quat(qb)).magnitude() * 180 / np.pi


def check_view(view: TorsoView, trace: Trace) -> None:
    n = len(trace.accel.t)
    assert isinstance(view, TorsoView)
    np.testing.assert_array_equal(view.t, trace.accel.t)
    assert view.quat_watch.shape == (n, 4) and view.accel.shape == (n, 3)
    assert np.all(np.isfinite(view.quat_watch)) and np.all(np.isfinite(view.accel))
    np.testing.assert_allclose(np.linalg.norm(view.quat_watch, axis=1), 1.0, atol=1e-9)
    r = Rotation.from_quat(view.quat_watch).as_matrix()
    np.testing.assert_allclose(np.einsum("nji,njk->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    # The linear acceleration of the wrist in TCS: R f + g (docs/conventions.md sec. 2).
    np.testing.assert_allclose(view.accel, np.einsum("nij,nj->ni", r, trace.accel.data) + GRAVITY, atol=1e-9)
    if view.facing_ok is not None:
        assert view.facing_ok.shape == (n,) and view.facing_ok.dtype == bool
    assert isinstance(view.source, str) and view.source


@pytest.fixture(scope="module")
def views(trace):
    """name -> the view of each config with rng seed 0, computed once."""
    return {name: build(name).torso_view(trace, np.random.default_rng(0)) for name in NAMES}


def test_every_orientation_config_is_covered():
    assert {"oracle", "gyro", "complementary", "madgwick", "ekf", "fused"} <= set(NAMES)
    assert any(type(build(name)).causal for name in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_orientation_contract(name, trace, views):
    check_source_contract(views[name], lambda: build(name), trace)


def check_source_contract(view: TorsoView, make, trace: Trace) -> None:
    """The contract checks on ``view``, the seed-0 view of the source ``make()`` builds."""
    check_view(view, trace)
    watch_x = Rotation.from_quat(view.quat_watch).apply([1.0, 0.0, 0.0])
    truth_x = Rotation.from_quat(trace.truth.quat_watch).apply([1.0, 0.0, 0.0])
    err = np.degrees(np.arccos(np.clip(np.sum(watch_x * truth_x, axis=1), -1, 1)))
    assert np.median(err) < MAX_FOREARM_ERR_DEG, f"forearm {np.median(err):.1f} deg off the truth"

    again = make().torso_view(trace, np.random.default_rng(0))
    np.testing.assert_array_equal(again.t, view.t)
    np.testing.assert_array_equal(again.quat_watch, view.quat_watch)
    np.testing.assert_array_equal(again.accel, view.accel)


@pytest.mark.parametrize("name", NAMES)
def test_causal_where_claimed(name, trace, views):
    src = build(name)
    if not type(src).causal:
        pytest.skip(f"{type(src).__name__} does not claim to be causal")
    check_causal(src, views[name], trace)


def check_causal(src: OrientationSource, full: TorsoView, trace: Trace) -> None:
    """A causal source's view of a truncated trace is the full view's prefix (from its first fix)."""
    short = src.torso_view(truncated(trace, CUT_S), np.random.default_rng(0))
    n = len(short.t)
    assert 0 < n < len(full.t)
    np.testing.assert_array_equal(short.t, full.t[:n])
    claimed = np.ones(n, bool) if short.facing_ok is None else short.facing_ok
    assert claimed[-1], "no facing fix before the cut: the check would be empty"
    np.testing.assert_allclose(short.quat_watch[claimed] * np.sign(
        np.sum(short.quat_watch[claimed] * full.quat_watch[:n][claimed], axis=1))[:, None],
        full.quat_watch[:n][claimed], rtol=0, atol=1e-12)


def test_the_oracle_is_exact(trace):
    view = OracleOrientation().torso_view(trace, np.random.default_rng(0))
    assert np.array_equal(trace.truth.t, trace.accel.t)  # the simulator's truth is on the IMU's clock
    assert _same_rotations(view.quat_watch, trace.truth.quat_watch).max() < 1e-6
    assert view.source == "oracle"


def test_the_oracle_error_has_its_size_and_follows_the_rng(trace):
    noisy = OracleOrientation(noise_deg=3.0)
    a = noisy.torso_view(trace, np.random.default_rng(1))
    b = noisy.torso_view(trace, np.random.default_rng(1))
    c = noisy.torso_view(trace, np.random.default_rng(2))
    np.testing.assert_array_equal(a.quat_watch, b.quat_watch)
    assert not np.array_equal(a.quat_watch, c.quat_watch)
    rms = np.sqrt(np.mean(_same_rotations(a.quat_watch, trace.truth.quat_watch) ** 2))
    # a 12-s trace holds only a few 2-s correlation times: the rms scatters around 3 degrees
    assert 1.5 < rms < 4.5, rms
