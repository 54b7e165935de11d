"""The sim_real knobs of the simulator (issue 14 item 5): off, today's traces bit for bit; on, each
has its measurable effect; the preset loads and runs end to end."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from scipy.signal import welch
from scipy.spatial.transform import Rotation

from armtrak_bench import paths

from armtrak_bench.simulation import motion
from armtrak_bench.arm.model import ArmLengths, forward_kinematics
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ConfigError
from armtrak_bench.simulation.imu import ImuSpec, second_difference
from armtrak_bench.datasets.skeleton import SkeletonTruthSpec, skeleton_truth
from armtrak_bench.simulation.motion import PostureSpec
from armtrak_bench.simulation.torso_motion import TorsoSpec, apply_torso, band_limited_noise, torso_track

# sha256 (first 16 hex digits) of the streams and ground truth of three sim_quick traces, made by
# the generator as it was before the sim_real knobs existed (commit 99a483a) with the digest below.
TODAY = {"u01-free_form-r00": "6d4b1da1dc1f5b4f", "u02-below_shoulder-r00": "e9478348e7d5e24a",
         "u01-gestures-circle-r00": "525a746c92ec7e7d"}
TODAY_KNOB_HASH = "503b844724b2"


def _digest(tr) -> str:
    h = hashlib.sha256()
    for a in (tr.accel.t, tr.accel.data, tr.gyro.data, tr.mag.t, tr.mag.data, tr.truth.t, tr.truth.elbow,
              tr.truth.wrist, tr.truth.quat_watch, tr.truth.yaw):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()[:16]


def _sim(**kw) -> SimulatedDataset:
    return SimulatedDataset(cache=False, n_users=1, **kw)


# --- off: today's traces --------------------------------------------------------------------

@pytest.mark.parametrize("tid", sorted(TODAY))
def test_defaults_give_todays_traces_bit_for_bit(tid):
    ds = SimulatedDataset(cache=False)
    assert _digest(ds.generate(tid)) == TODAY[tid]
    assert ds.version.split(".")[-1] == TODAY_KNOB_HASH  # result keys of sim_quick unchanged


OFF = {"torso": TorsoSpec(), "truth_skeleton": SkeletonTruthSpec(), "mounting_error_deg": 0.0,
       "start_in_motion": False, "below_shoulder_free_form_steps": False, "posture": PostureSpec()}


@pytest.mark.parametrize("knob", sorted(OFF))
def test_each_knob_given_off_explicitly_is_today(knob):
    ds = SimulatedDataset(cache=False, **{knob: OFF[knob]})
    assert ds.version == SimulatedDataset().version
    assert _digest(ds.generate("u02-below_shoulder-r00")) == TODAY["u02-below_shoulder-r00"]


def test_zero_amplitudes_switch_the_torso_off_whatever_the_shape_knobs():
    spec = TorsoSpec(step_hz=2.5, wander_accel_rms=3.0, shoulder_height_m=0.6)
    assert not spec.active
    a = _sim(torso=spec).generate("u01-gestures-circle-r00")
    assert _digest(a) == TODAY["u01-gestures-circle-r00"]


@pytest.mark.parametrize("kw, knob", [
    ({"torso": {"bounce": 0.1}}, "torso.bounce"),
    ({"torso": {"walking_fraction": 1.5}}, "walking_fraction"),
    ({"torso": {"lean_rms_deg": -1.0}}, "lean_rms_deg"),
    ({"truth_skeleton": {"rate_hz": 1.0}}, "rate_hz"),
    ({"truth_skeleton": {"noise": 1.0}}, "truth_skeleton.noise"),
    ({"mounting_error_deg": 90.0}, "mounting_error_deg"),
    ({"start_in_motion": "yes"}, "start_in_motion"),
])
def test_bad_knobs_name_the_knob(kw, knob):
    with pytest.raises(ConfigError) as err:
        SimulatedDataset(**kw)
    assert knob in str(err.value)


# --- torso motion ---------------------------------------------------------------------------

def test_walking_bounce_and_sway_peak_at_the_configured_frequencies():
    fs, f_step = 200.0, 1.9
    t = np.arange(int(60 * fs)) / fs
    spec = TorsoSpec(walking_fraction=1.0, step_hz=f_step, step_hz_spread=0.0, bounce_m=0.02, sway_m=0.03)
    tr = torso_track(t, spec, np.random.default_rng(3))
    assert tr.walking
    for k, f_expect, amp in ((2, f_step, 0.02), (1, f_step / 2, 0.03)):
        f, p = welch(tr.hip_h[:, k], fs=fs, nperseg=int(20 * fs))
        assert abs(f[np.argmax(p)] - f_expect) <= f[1] - f[0]
        # peak amplitude within the 20 % modulation of the configured one
        assert 0.8 * amp < np.sqrt(2) * np.std(tr.hip_h[:, k]) < 1.2 * amp


@settings(max_examples=25, deadline=None)
@given(rms=st.floats(0.01, 5.0), bandwidth=st.floats(0.0, 1.0), power=st.sampled_from([1, 2]),
       seed=st.integers(0, 2**16))
def test_band_limited_noise_has_the_rms_and_derivative_rms_asked_for(rms, bandwidth, power, seed):
    # ratios of the preset's range: derivative / value = (2 pi f)^power with f in 0.5-5 Hz (the
    # preset: wander 31 and lean 91 s^-2, yaw 14 s^-1), over 1000 s: at a 0.5 Hz corner 100 s
    # held too few cycles, and one draw's second-derivative rms missed by 16 % (seed 224)
    ratio = (2 * np.pi * 0.5 * 10 ** bandwidth) ** power
    fs, n = 200.0, 200000
    x = band_limited_noise(n, fs, rms, rms * ratio, power, np.random.default_rng(seed))
    assert np.std(x) == pytest.approx(rms, rel=1e-9)
    d = x
    for _ in range(power):
        d = np.gradient(d, 1.0 / fs)
    # The corner is solved for the expected spectrum; a single draw's derivative rms scatters
    # around it by a few per cent, and central differences lose a little at high corners.
    assert np.sqrt(np.mean(d[50:-50] ** 2)) == pytest.approx(rms * ratio, rel=0.12)


def test_no_torso_draw_when_off_and_lean_keeps_the_arm_rigid():
    t = np.arange(2000) / 200.0
    rng = np.random.default_rng(0)
    still = torso_track(t, TorsoSpec(), rng)
    assert np.all(still.hip_h == 0) and np.all(still.yaw_extra == 0)
    np.testing.assert_array_equal(still.r_lean, np.broadcast_to(np.eye(3), (2000, 3, 3)))
    spec = TorsoSpec(lean_rms_deg=10.0, yaw_rate_rms_dps=40.0, wander_rms_m=0.05)
    tr = torso_track(t, spec, np.random.default_rng(1))
    arm = ArmLengths(0.3, 0.25)
    post = forward_kinematics(np.tile([30.0, 10.0, 20.0, 60.0, 90.0], (2000, 1)), arm)
    out = apply_torso(tr, tr.yaw_extra, spec, post.elbow, post.wrist, post.r_watch)
    np.testing.assert_allclose(np.linalg.norm(out["elbow_tcs"], axis=1), 0.3, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out["wrist_tcs"] - out["elbow_tcs"], axis=1), 0.25, atol=1e-12)
    # the lean really tilts the truth (measured: several degrees)
    tilt = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", out["elbow_tcs"], post.elbow) / 0.09, -1, 1)))
    assert np.percentile(tilt, 90) > 5.0


def test_a_moving_torso_is_felt_by_the_imu_and_the_gyro_integrates_to_the_world_rotation():
    spec = TorsoSpec(walking_fraction=1.0, bounce_m=0.02, sway_m=0.03, lean_rms_deg=3.0, yaw_rate_rms_dps=30.0)
    ds = _sim(torso=spec, imu=ImuSpec().noiseless())
    still = _sim(imu=ImuSpec().noiseless())
    tr, tr0 = ds.generate("u01-free_form-r00"), still.generate("u01-free_form-r00")
    assert tr.meta["torso_walking"] is True
    # The motion (joint angles) is the same: the difference of the readings is the torso's.
    assert np.sqrt(np.mean((tr.accel.data - tr0.accel.data) ** 2)) > 0.5
    # gyro integrates to Rz(psi) R_tcs (the truth carries lean and yaw)
    quat = tr.truth.quat_watch
    r_world = Rotation.from_euler("z", tr.truth.yaw[:, None]) * Rotation.from_quat(quat)
    dt = np.diff(tr.gyro.t)
    rel = (r_world[:-1].inv() * r_world[1:]).as_rotvec()
    np.testing.assert_allclose(tr.gyro.data[:-1] * dt[:, None], rel, atol=1e-9)


# --- mounting error ---------------------------------------------------------------------------

def test_mounting_error_turns_the_sensor_not_the_truth():
    base = _sim(imu=ImuSpec().noiseless())
    mounted = _sim(imu=ImuSpec().noiseless(), mounting_error_deg=10.0)
    a, b = base.generate("u01-gestures-eating-r00"), mounted.generate("u01-gestures-eating-r00")
    for f in ("elbow", "wrist", "quat_watch", "yaw"):
        np.testing.assert_array_equal(getattr(a.truth, f), getattr(b.truth, f))
    # the sensor's readings are the watch's, turned by one constant rotation M: b = M^T a
    h = a.gyro.data.T @ b.gyro.data
    u, _, vt = np.linalg.svd(h)
    m_t = (u @ vt).T
    np.testing.assert_allclose(a.gyro.data @ m_t.T, b.gyro.data, atol=1e-9)
    np.testing.assert_allclose(a.accel.data @ m_t.T, b.accel.data, atol=1e-9)
    angle = np.degrees(Rotation.from_matrix(m_t).magnitude())
    assert 0.5 < angle < 60.0


# --- skeleton truth and clocks ----------------------------------------------------------------

def _static_world(n=4000, fs=200.0, moving=False):
    t = np.arange(n) / fs
    arm = ArmLengths(0.3, 0.25)
    theta = np.tile([20.0, 10.0, 10.0, 40.0, 90.0], (n, 1))
    if moving:
        theta[:, 0] += 40.0 * np.sin(2 * np.pi * 0.7 * t) + 15.0 * np.sin(2 * np.pi * 1.9 * t)
    post = forward_kinematics(theta, arm)
    joints = {"left_shoulder": np.zeros((n, 3)), "right_shoulder": np.tile([0.0, -0.36, 0.0], (n, 1)),
              "left_elbow": post.elbow, "left_wrist": post.wrist}
    return t, joints, post


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_clock_offset_is_recovered_by_cross_correlation(seed):
    t, joints, post = _static_world(n=6000, moving=True)
    spec = SkeletonTruthSpec(clock_offset_sd_s=0.05)
    sk = skeleton_truth(t, joints, post.r_watch, spec, np.random.default_rng(seed))
    offset = np.random.default_rng(seed).normal(0.0, 0.05)  # the first draw, documented order
    # the lag that best aligns the truth's elbow z with the exact one, 1-ms grid
    lags = np.arange(-0.2, 0.2, 0.001)
    z = sk["elbow"][:, 2]
    score = [np.corrcoef(z[200:-200], np.interp(t[200:-200] + lag, t, post.elbow[:, 2]))[0, 1] for lag in lags]
    found = lags[int(np.argmax(score))]
    # truth frame k holds the pose of t_k - offset
    assert found == pytest.approx(-offset, abs=0.002)


def test_truth_rate_and_jitter():
    t, joints, post = _static_world(moving=True)
    sk = skeleton_truth(t, joints, post.r_watch, SkeletonTruthSpec(rate_hz=19.0, clock_jitter_s=0.01),
                        np.random.default_rng(0))
    np.testing.assert_allclose(np.diff(sk["t"]), 1 / 19.0, atol=1e-12)
    exact = np.column_stack([np.interp(sk["t"], t, post.elbow[:, i]) for i in range(3)])
    err = np.linalg.norm(sk["elbow"] - exact, axis=1)
    assert 0.0005 < np.median(err) < 0.05  # jitter of 10 ms moves a swinging elbow by mm to cm


def test_measured_joint_noise_comes_back_from_the_simulated_skeleton():
    # The measurement of torso_measurements.measure_utd_mhad (bone-length jitter / sqrt 2) applied to
    # the simulated truth returns the knob: the round trip of the preset's number.
    t, joints, post = _static_world(n=8000)
    sigma = 0.007
    sk = skeleton_truth(t, joints, post.r_watch, SkeletonTruthSpec(joint_noise_m=sigma), np.random.default_rng(2))
    upper = np.linalg.norm(sk["elbow"], axis=1)
    fore = np.linalg.norm(sk["wrist"] - sk["elbow"], axis=1)
    for length in (upper, fore):
        assert np.std(length) / np.sqrt(2) == pytest.approx(sigma, rel=0.08)
    # the truth orientation follows the noisy forearm
    x = Rotation.from_quat(np.vstack([Rotation.from_matrix(r).as_quat() for r in sk["r_watch"]])).as_matrix()[:, :, 0]
    d = (sk["wrist"] - sk["elbow"]) / fore[:, None]
    np.testing.assert_allclose(np.einsum("ni,ni->n", x, d), 1.0, atol=1e-9)


def test_skeleton_truth_in_the_dataset_has_its_own_rate_and_the_imu_is_untouched():
    spec = SkeletonTruthSpec(joint_noise_m=0.007, rate_hz=19.0, clock_offset_sd_s=0.01)
    a, b = _sim().generate("u01-free_form-r00"), _sim(truth_skeleton=spec).generate("u01-free_form-r00")
    np.testing.assert_array_equal(a.accel.data, b.accel.data)
    np.testing.assert_array_equal(a.gyro.data, b.gyro.data)
    np.testing.assert_allclose(np.diff(b.truth.t), 1 / 19.0, atol=1e-9)
    assert b.truth.t[0] == a.truth.t[0] and b.truth.t[-1] <= a.truth.t[-1]


# --- start in motion --------------------------------------------------------------------------

@pytest.mark.parametrize("tid", ["u01-free_form-r00", "u01-gestures-boxing-r00"])
def test_start_in_motion_has_no_still_hang(tid):
    today = _sim().generate(tid)
    moving = _sim(start_in_motion=True).generate(tid)
    first = lambda tr: np.linalg.norm(tr.gyro.data[:40], axis=1).max()  # noqa: E731  (0.2 s)
    # today's traces hold the hang (only sensor noise moves the gyro); these start moving
    assert first(today) < 0.02
    assert first(moving) > 0.05
    assert moving.meta["start_cut_s"] >= 1.5
    np.testing.assert_allclose(moving.accel.t[:3], [0.0, 0.005, 0.01])


# --- the below-shoulder tempo -------------------------------------------------------------------

def _elbow_accel_rms(traj, arm):
    p = forward_kinematics(traj.theta_deg, arm)
    return float(np.sqrt(np.mean(np.sum(second_difference(traj.t, p.elbow) ** 2, axis=1))))


def test_below_shoulder_free_form_steps_bring_the_free_form_tempo():
    arm = ArmLengths(0.3, 0.25)
    free, own, steps = [], [], []
    for s in range(4):
        free.append(_elbow_accel_rms(motion.free_form(90, arm, np.random.default_rng(s)), arm))
        own.append(_elbow_accel_rms(motion.below_shoulder(90, arm, np.random.default_rng(s)), arm))
        tr = motion.below_shoulder(90, arm, np.random.default_rng(s), free_form_steps=True)
        steps.append(_elbow_accel_rms(tr, arm))
        assert np.all(forward_kinematics(tr.theta_deg, arm).elbow[:, 2] < 0)  # still below the shoulder
    # measured (4 x 90 s): own range 0.6 of free-form's elbow acceleration, free-form steps 0.9
    assert np.mean(own) / np.mean(free) < 0.7
    assert np.mean(steps) / np.mean(free) > 0.8


# --- the preset -------------------------------------------------------------------------------

def test_sim_real_preset_loads_and_runs_a_short_trace_end_to_end():
    from armtrak_bench import registry
    from armtrak_bench.evaluation.metrics import step_errors
    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.estimators.averaging import Averaging

    cfg = OmegaConf.load(paths.CONF_DIR / "dataset" / "sim_real.yaml")
    ds = registry.instantiate(cfg, "sim_real", "dataset")
    assert isinstance(ds, SimulatedDataset) and ds.name == "sim_real"
    assert ds.torso.active and ds.truth_skeleton.active and ds.start_in_motion and ds.mounting_error_deg > 0
    ds = dataclasses.replace(ds, cache=False, n_users=1, sessions=("gestures",), gestures=("eating",))
    tr = ds.load("u01-gestures-eating-r00")
    view = OracleOrientation().torso_view(tr, np.random.default_rng(0))
    est = Averaging().estimate(tr.without_truth().with_torso(view), np.random.default_rng(0))
    err = step_errors(est, tr.truth)
    assert np.all(np.isfinite(err.elbow_cm)) and 1.0 < np.median(err.elbow_cm) < 60.0


# --- rank correlation -------------------------------------------------------------------------

def test_rank_correlation_is_spearman_of_the_stored_errors():
    import pandas as pd

    from armtrak_bench.reporting.rank_correlation import METRICS, correlations

    est = ["a", "b", "c", "d", "e"]
    sim = [10.0, 12.0, 11.0, 15.0, 14.0]
    real = [20.0, 21.0, 25.0, 24.0, 23.0]
    rows = {("sim_x", "oracle", m): sim for m in METRICS}
    rows.update({("real_y", "oracle", m): real for m in METRICS})
    wide = pd.DataFrame.from_dict(rows, orient="index", columns=est)
    wide.index = pd.MultiIndex.from_tuples(wide.index, names=["dataset", "orientation", "metric"])
    out = correlations(wide, ["sim_x"], ["real_y"], ["oracle"])
    # by hand: ranks sim 1 3 2 5 4, real 1 2 5 4 3; d^2 = 0 1 9 1 1 = 12; rho = 1 - 6 * 12 / (5 * 24)
    assert len(out) == 2 and all(r["n"] == 5 for r in out)
    assert out[0]["rho"] == pytest.approx(1 - 6 * 12 / 120)
    backwards = correlations(wide.assign(**{e: -wide[e] for e in est}).loc[["sim_x"]].pipe(
        lambda w: pd.concat([w, wide.loc[["real_y"]]])), ["sim_x"], ["real_y"], ["oracle"])
    assert backwards[0]["rho"] == pytest.approx(-out[0]["rho"])


def test_rank_correlation_defaults_to_the_members_of_conf_suite_real(monkeypatch, tmp_path):
    """With no estimators named, the table's columns are conf/suite/real.yaml's members, in its
    order (read from the yaml: no hand copy to drift); a stored estimator outside it is left out."""
    import pandas as pd

    from armtrak_bench import registry
    from armtrak_bench.reporting import rank_correlation

    suite = registry.suite_members("real")
    outsider = next(n for n in registry.group_names("estimator") if n not in suite)
    stored = list(reversed(suite)) + [outsider]  # the store's order must not matter
    rows = [dict(estimator=e, dataset="mocap", orientation="oracle", cell_id=f"c{i}", dataset_version="v",
                 created_utc="2026-01-01T00:00:00", level="session", session="all", metric=m, value=float(i))
            for i, e in enumerate(stored) for m in rank_correlation.METRICS]
    monkeypatch.setattr(rank_correlation, "load_results", lambda files: pd.DataFrame(rows))
    wide, used = rank_correlation.error_table([tmp_path])
    assert list(wide.columns) == suite and outsider not in set(used["estimator"])
    wide, _ = rank_correlation.error_table([tmp_path], [outsider, suite[0]])
    assert list(wide.columns) == [outsider, suite[0]]
