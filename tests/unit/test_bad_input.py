"""Bad input, one case per class (issue 7): each raises its error type with a message naming the
file (or config key), the field and a fix, or is handled gracefully as documented.

The catalogue with the messages users see is docs/bad_input.md; keep the two in step.
"""

from __future__ import annotations

import shutil
import tracemalloc

import numpy as np
import pytest

from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ArmtrakError, DataError, MemoryBudgetError
from armtrak_bench.orientation.sources import OracleOrientation


@pytest.fixture(scope="module")
def sim_trace():
    """5 s of simulated free-form motion at 200 Hz, with magnetometer and truth."""
    ds = SimulatedDataset(name="bad_input", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    return ds.load(ds.trace_ids()[0])


def expect(err: ArmtrakError, cls: type, where: str, field: str, fix: str) -> None:
    """The error is a ``cls`` whose message names ``where``, the field and a fix containing ``fix``."""
    assert type(err) is cls, repr(err)
    msg = str(err)
    assert where in err.where and where in msg, msg
    assert err.field == field and f"field '{field}'" in msg, msg
    assert fix in err.fix and f"Fix: {err.fix}" in msg, msg


# --- config: a grid so fine that the lattice exceeds the memory budget ---------------------------

@pytest.mark.parametrize("decoder", ["fast", "reference"])
def test_grid_too_fine_is_refused_before_allocating(sim_trace, decoder):
    """0.3 cm grid at the default 4 GB budget: the lattice would need tens of GB. Refused with the
    estimate in the message, after allocating far less than the budget (before the fix, the cloud
    unlinking first asked numpy for an (n, n, 3) array of several GB)."""
    from armtrak_bench.estimators.viterbi import Viterbi

    rng = np.random.default_rng(0)
    trace = sim_trace.without_truth().with_torso(OracleOrientation().torso_view(sim_trace, rng))
    est = Viterbi(grid_spacing_cm=0.3, decoder=decoder)
    tracemalloc.start()
    try:
        with pytest.raises(MemoryBudgetError) as info:
            est.estimate(trace, rng)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    expect(info.value, MemoryBudgetError, "estimator 'viterbi'", "grid_spacing_cm", "coarser grid")
    need_gb = float(info.value.problem.split("about ")[1].split(" GB")[0])
    assert need_gb > 4.0 and "budget of 4.0 GB" in info.value.problem
    assert peak < 0.5e9, peak  # the clouds and grids only


# --- recording folders (datasets/recorded.py) ----------------------------------------------------

def _recording(tmp_path, trace, name="rec"):
    from armtrak_bench.datasets.recorded import write_recording

    return write_recording(tmp_path / name, trace)


def _edit_rows(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


def _scale(path, factor):
    def fn(lines):
        rows = [[float(x) for x in line.split(",")] for line in lines[1:]]
        return [lines[0]] + [",".join(repr(v) for v in [r[0]] + [x * factor for x in r[1:]]) for r in rows]
    _edit_rows(path, fn)


def _scale_time(path, factor):
    def fn(lines):
        return [lines[0]] + [repr(float(line.split(",", 1)[0]) * factor) + "," + line.split(",", 1)[1]
                             for line in lines[1:]]
    _edit_rows(path, fn)


from test_recorded import _edit_meta  # noqa: E402  (the recording tests' meta.json editor)


def _load_error(folder, **checks):
    from armtrak_bench.datasets.recorded import Checks, load_recording

    with pytest.raises(ArmtrakError) as info:
        load_recording(folder, Checks(**checks))
    return info.value


STREAMS = ("accel", "gyro", "mag")


def _drop_last_column(lines):
    return ["t,x,y"] + [r.rsplit(",", 1)[0] for r in lines[1:]]


def _rename_spine_low(lines):
    return [lines[0].replace("spine_low_", "hip_")] + lines[1:]


def _drop_arm_and_skeleton(folder):
    (folder / "skeleton.csv").unlink()
    _edit_meta(folder, arm=None, skeleton=None)


# (class, break the folder, file named in the message, field, a word of the fix)
RECORDING_CASES = {
    "missing_folder": (shutil.rmtree, "rec", "folder", "recording folder"),
    "missing_meta_file": (lambda f: (f / "meta.json").unlink(), "meta.json", "file", "write meta.json"),
    "missing_stream_file": (lambda f: (f / "gyro.csv").unlink(), "rec", "streams", "add the missing stream"),
    "empty_file": (lambda f: (f / "accel.csv").write_text(""), "accel.csv", "file", "header line"),
    "header_only_file": (lambda f: _edit_rows(f / "accel.csv", lambda l: l[:1]), "accel.csv", "file",
                         "at least a few seconds"),
    "truncated_last_row": (lambda f: _edit_rows(f / "gyro.csv", lambda l: l[:-1] + [l[-1].rsplit(",", 1)[0]]),
                           "gyro.csv:", "row", "truncated"),
    "truncated_meta_json": (lambda f: (f / "meta.json").write_text((f / "meta.json").read_text()[:40]),
                            "meta.json", "file", "JSON syntax"),
    "missing_column": (lambda f: _edit_rows(f / "accel.csv", _drop_last_column),
                       "accel.csv", "z", "t,x,y,z"),
    "misnamed_column": (lambda f: _edit_rows(f / "accel.csv", lambda l: ["t,ax,ay,az"] + l[1:]),
                        "accel.csv", "x", "t,x,y,z"),
    "non_numeric_sample": (lambda f: _edit_rows(f / "accel.csv", lambda l: l[:5] + ["0.021,abc,0,0"] + l[6:]),
                           "accel.csv:6", "x", "decimal numbers"),
    "nan_sample": (lambda f: _edit_rows(f / "accel.csv", lambda l: l[:5] + ["0.021,nan,0,0"] + l[6:]),
                   "accel.csv:6", "x", "interpolate"),
    "inf_sample": (lambda f: _edit_rows(f / "gyro.csv", lambda l: l[:7] + ["0.031,0,-inf,0"] + l[8:]),
                   "gyro.csv:8", "y", "interpolate"),
    "non_monotonic_timestamps": (lambda f: _edit_rows(f / "gyro.csv", lambda l: l[:10] + [l[11], l[10]] + l[12:]),
                                 "gyro.csv:12", "t", "sort the samples"),
    "duplicated_timestamps": (lambda f: _edit_rows(f / "gyro.csv", lambda l: l[:10] + [l[10], l[10]] + l[11:]),
                              "gyro.csv:12", "t", "drop the repeated samples"),
    "gap_over_threshold": (lambda f: _edit_rows(f / "accel.csv", lambda l: l[:100] + l[200:]),
                           "accel.csv:101", "t", "split the recording"),
    "accel_in_g_declared_m_s2": (lambda f: _scale(f / "accel.csv", 1 / 9.80665), "accel.csv", "unit",
                                 "declare the unit 'g'"),
    "accel_in_m_s2_declared_g": (lambda f: _edit_meta(f, units={"accel": "g", "gyro": "rad/s", "mag": "uT"}),
                                 "accel.csv", "unit", "declare the unit 'm/s^2'"),
    "gyro_in_deg_s_declared_rad_s": (lambda f: _scale(f / "gyro.csv", 180 / np.pi), "gyro.csv", "unit",
                                     "declare the unit 'deg/s'"),
    "mag_in_nT_declared_uT": (lambda f: _scale(f / "mag.csv", 1000.0), "mag.csv", "unit", "real unit"),
    "unknown_unit": (lambda f: _edit_meta(f, units={"accel": "furlong/s^2", "gyro": "rad/s", "mag": "uT"}),
                     "meta.json", "units.accel", "m/s^2"),
    "too_short_for_the_hmm": (lambda f: [_edit_rows(f / f"{n}.csv", lambda l: l[:60]) for n in STREAMS],
                              "rec", "duration", "HMM"),
    "missing_arm_lengths_and_skeleton": (_drop_arm_and_skeleton,
                                         "meta.json", "arm", "upper_arm_m"),
    "implausible_arm_length_cm": (lambda f: _edit_meta(f, arm={"upper_arm_m": 30.0, "forearm_m": 25.0}),
                                  "meta.json", "arm.upper_arm_m", "metres"),
    "skeleton_without_needed_joint": (lambda f: _edit_rows(f / "skeleton.csv", _rename_spine_low),
                                      "skeleton.csv", "spine_low_x", "name the columns"),
    "skeleton_role_not_mapped": (lambda f: _edit_meta(f, skeleton={"frame": "world", "up_axis": "z", "unit": "m",
                                                                   "joints": {"left_shoulder": "left_shoulder"}}),
                                 "meta.json", "skeleton.joints", "map every role"),
    "unknown_wrist": (lambda f: _edit_meta(f, wrist="ankle"), "meta.json", "wrist", "left"),
    # ms timestamps declared as s: a 5 s, 200 Hz recording would load as 5000 s at 0.2 Hz
    "time_in_ms_declared_s": (lambda f: [_scale_time(f / f"{n}.csv", 1000.0) for n in STREAMS + ("skeleton",)],
                              "accel.csv", "time_unit", '"time_unit": one of s, ms'),
}


@pytest.mark.parametrize("case", sorted(RECORDING_CASES))
def test_bad_recording(tmp_path, sim_trace, case):
    breaker, where, field, fix = RECORDING_CASES[case]
    folder = _recording(tmp_path, sim_trace)
    breaker(folder)
    expect(_load_error(folder), DataError, where, field, fix)


def test_gap_threshold_is_a_knob(tmp_path, sim_trace):
    """The 0.5 s gap refused above loads with max_gap_s=1 (the validator and dataset take the knob)."""
    from armtrak_bench.datasets.recorded import Checks, load_recording

    folder = _recording(tmp_path, sim_trace)
    _edit_rows(folder / "accel.csv", lambda l: l[:100] + l[200:])
    trace = load_recording(folder, Checks(max_gap_s=1.0))
    assert np.max(np.diff(trace.accel.t)) == pytest.approx(101 * 0.005, abs=1e-9)  # rows 100-199 gone


def test_irregular_sampling_is_a_warning_and_loads(tmp_path, sim_trace):
    from armtrak_bench.datasets.recorded import inspect_recording, load_recording

    folder = _recording(tmp_path, sim_trace)
    rng = np.random.default_rng(7)

    def jitter(lines):
        t = np.array([float(line.split(",", 1)[0]) for line in lines[1:]])
        t += rng.uniform(-0.4, 0.4, t.size) * np.median(np.diff(t))  # still increasing
        return [lines[0]] + [repr(float(ti)) + "," + line.split(",", 1)[1] for ti, line in zip(t, lines[1:])]

    _edit_rows(folder / "gyro.csv", jitter)
    (warning,) = [p for p in inspect_recording(folder).problems if p.field == "t"]
    assert warning.severity == "warning" and "gyro.csv" in warning.where and "irregular" in warning.problem
    assert warning.fix
    gyro = load_recording(folder, crop_to_truth=False).gyro
    np.testing.assert_allclose(gyro.t, [float(line.split(",")[0]) for line in
                                        (folder / "gyro.csv").read_text().splitlines()[1:]], atol=1e-12)


def test_missing_magnetometer_warns_then_the_source_that_needs_it_refuses(tmp_path, sim_trace):
    """No mag.csv: a warning at load; orientation 'ekf' (needs a field reference) refuses the
    trace; the mag-optional filters run gyro + accel only (their use_mag is a preference)."""
    from armtrak_bench.orientation.ahrs_adapter import EkfOrientation, MadgwickOrientation
    from armtrak_bench.datasets.recorded import inspect_recording, load_recording
    from armtrak_bench.errors import DataError

    folder = _recording(tmp_path, sim_trace)
    (folder / "mag.csv").unlink()
    (warning,) = [p for p in inspect_recording(folder).problems if p.field == "mag.csv"]
    assert warning.severity == "warning"
    trace = load_recording(folder).without_truth()
    rng = np.random.default_rng(0)
    with pytest.raises(DataError) as info:
        EkfOrientation().torso_view(trace, rng)
    expect(info.value, DataError, f"trace '{trace.trace_id}'", "mag", "orientation=madgwick")
    view = MadgwickOrientation(use_mag=True).torso_view(trace, rng)
    assert np.all(np.isfinite(view.quat_watch)) and view.t.size == trace.accel.t.size


def test_arm_lengths_from_the_skeleton_when_meta_has_none(tmp_path, sim_trace):
    from armtrak_bench.datasets.recorded import load_recording

    folder = _recording(tmp_path, sim_trace)
    _edit_meta(folder, arm=None)
    trace = load_recording(folder)
    assert trace.meta["arm_source"] == "skeleton_median"
    assert trace.arm.upper_arm == pytest.approx(sim_trace.arm.upper_arm, abs=1e-9)


def test_implausible_arm_lengths_in_code():
    from armtrak_bench.arm.model import ArmLengths
    from armtrak_bench.errors import DataError

    with pytest.raises(DataError) as info:
        ArmLengths(0.30, float("nan"))
    expect(info.value, DataError, "arm lengths", "forearm", "metres")


def test_missing_dataset_folder():
    from armtrak_bench.datasets.recorded import RecordedDataset
    from armtrak_bench.errors import DataError

    with pytest.raises(DataError) as info:
        RecordedDataset(path="no/such/recordings").trace_ids()
    expect(info.value, DataError, "recordings", "path", "dataset.path")


# --- trace too short for the HMM rate (estimators) --------------------------------------------

def test_trace_too_short_for_the_hmm_rate(sim_trace):
    """A 0.3 s trace cannot hold two 0.2 s HMM steps: refused naming the knob dt_s."""
    from dataclasses import replace

    from armtrak_bench.errors import DataError
    from armtrak_bench.types import SensorStream
    from armtrak_bench.estimators.viterbi import Viterbi

    def cut(s):
        keep = s.t <= 0.3
        return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)

    short = replace(sim_trace.without_truth(), accel=cut(sim_trace.accel), gyro=cut(sim_trace.gyro),
                    mag=cut(sim_trace.mag))
    rng = np.random.default_rng(0)
    view = OracleOrientation().torso_view(sim_trace, rng)
    from armtrak_bench.types import TorsoView

    keep = view.t <= 0.3
    short_view = TorsoView(t=view.t[keep], quat_watch=view.quat_watch[keep], accel=view.accel[keep],
                           source=view.source)
    with pytest.raises(DataError) as info:
        Viterbi().estimate(short.with_torso(short_view), rng)
    expect(info.value, DataError, "torso view", "t", "smaller dt_s")


# --- BVH, motion capture, UTD-MHAD ------------------------------------------------------------

BVH_SKELETON = [
    ("hips", -1, (0.0, 90.0, 0.0), ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")),
    ("arm", 0, (15.0, 5.0, 0.0), ("Zrotation", "Xrotation", "Yrotation")),
    ("arm_end", 1, (25.0, 0.0, 0.0), ()),
]


@pytest.fixture
def bvh_lines(tmp_path):
    from armtrak_bench.datasets.bvh import write_bvh

    path = tmp_path / "clip.bvh"
    write_bvh(path, BVH_SKELETON, np.zeros((3, 9)), 0.01)
    return path, path.read_text().splitlines()


def _bvh_error(path, lines):
    from armtrak_bench.datasets.bvh import read_bvh

    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ArmtrakError) as info:
        read_bvh(path)
    return info.value


def test_bvh_unknown_channel(bvh_lines):
    from armtrak_bench.errors import DataError

    path, lines = bvh_lines
    k = next(i for i, line in enumerate(lines) if "CHANNELS 3" in line)
    lines[k] = lines[k].replace("Xrotation", "Wrotation")
    err = _bvh_error(path, lines)
    expect(err, DataError, f"clip.bvh:{k + 1}", "CHANNELS", "Xposition")
    assert "Wrotation" in err.problem


def test_bvh_missing_empty_and_truncated(bvh_lines, tmp_path):
    from armtrak_bench.datasets.bvh import read_bvh
    from armtrak_bench.errors import DataError

    with pytest.raises(DataError) as info:
        read_bvh(tmp_path / "none.bvh")
    expect(info.value, DataError, "none.bvh", "file", "check the path")
    path, lines = bvh_lines
    expect(_bvh_error(path, [""]), DataError, "clip.bvh:1", "HIERARCHY", "BVH file")
    expect(_bvh_error(path, lines[:-1]), DataError, "clip.bvh", "MOTION", "re-export")


def test_bvh_skeleton_without_the_needed_joint(bvh_lines):
    from armtrak_bench.datasets.bvh import read_bvh, world_poses
    from armtrak_bench.errors import DataError

    path, _ = bvh_lines
    with pytest.raises(DataError) as info:
        world_poses(read_bvh(path), joints=["LeftForeArm"])
    expect(info.value, DataError, "clip.bvh", "joint", "name a joint")
    assert "hips, arm" in info.value.problem  # the joints it has are listed


def test_mocap_skeleton_with_no_known_arm_rig(tmp_path):
    """A BVH whose joint names match no rig of mocap.RIGS: refused naming the joints field."""
    from armtrak_bench.datasets.bvh import write_bvh
    from armtrak_bench.datasets.mocap import MocapDataset
    from armtrak_bench.errors import DataError

    write_bvh(tmp_path / "clip.bvh", BVH_SKELETON, np.zeros((50, 9)), 0.01)
    (tmp_path / "manifest.csv").write_text(
        "file,fps,units,frames,left_arm_joints,upper_arm_cm,forearm_cm\nclip.bvh,100,cm,50,,,\n")
    ds = MocapDataset(root=str(tmp_path))
    with pytest.raises(DataError) as info:
        ds.load(ds.trace_ids()[0])
    expect(info.value, DataError, "clip.bvh", "joints", "mocap.RIGS")


def test_utd_mhad_file_not_a_mat_file(tmp_path):
    from armtrak_bench.datasets.utd_mhad import convert
    from armtrak_bench.errors import DataError

    (tmp_path / "a1_s1_t1_inertial.mat").write_bytes(b"\x00garbage")
    with pytest.raises(DataError) as info:
        convert(tmp_path / "a1_s1_t1_inertial.mat", tmp_path / "a1_s1_t1_skeleton.mat", tmp_path / "out", 1, 1, 1)
    expect(info.value, DataError, "a1_s1_t1_inertial.mat", "file", "restore the original")


# --- configuration on the command line (cli.py, registry.py) ----------------------------------

# (class, overrides, config key named, field, a word of the fix)
CLI_CASES = {
    "unknown_estimator": (["estimator=nope"], "config group 'estimator'", "estimator", "viterbi"),
    "unknown_dataset": (["dataset=nope"], "config group 'dataset'", "dataset", "sim_quick"),
    "unknown_orientation": (["orientation=nope"], "config group 'orientation'", "orientation", "oracle"),
    "unknown_knob": (["estimator=viterbi", "estimator.sigma=1"], "estimator 'viterbi'", "sigma", "sigma_accel"),
    "negative_sigma": (["estimator=viterbi", "estimator.sigma_accel=-0.5"], "estimator 'viterbi'",
                       "sigma_accel", "estimator.sigma_accel to a number > 0"),
    "negative_orientation_noise": (["orientation=oracle", "orientation.noise_deg=-1"], "orientation 'oracle'",
                                   "noise_deg", "noise_deg"),
    "lag_below_zero": (["estimator=fixed_lag_viterbi", "estimator.lag_steps=-1"], "estimator 'fixed_lag_viterbi'",
                       "lag_steps", "an integer >= 0"),
    "beam_width_zero": (["estimator=beam_search", "estimator.beam_width=0"], "estimator 'beam_search'",
                        "beam_width", "estimator.beam_width"),
    "grid_below_the_finest": (["estimator=viterbi", "estimator.grid_spacing_cm=0.01"], "estimator 'viterbi'",
                              "grid_spacing_cm", "in [0.2, 30.0]"),
    "zero_memory_budget": (["estimator=viterbi", "estimator.memory_budget_gb=0"], "estimator 'viterbi'",
                           "memory_budget_gb", "> 0"),
    "one_bad_sweep_value": (["-m", "estimator=viterbi", "estimator.sigma_accel=0.7,-1"], "estimator 'viterbi'",
                            "sigma_accel", "> 0"),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_bad_command_line(case, monkeypatch, capsys, tmp_path):
    """cli.main as the console script calls it: exit code 2, one paragraph, no traceback, nothing run."""
    from armtrak_bench.commands import cli

    overrides, where, field, fix = CLI_CASES[case]
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr("sys.argv", ["armtrak-bench"])
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*overrides, f"results_dir={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'run'}"])
    assert exit_info.value.code == 2
    out, err = capsys.readouterr()
    text = " ".join(err.split())  # the message is wrapped at 100 columns
    assert out == "" and "Traceback" not in err
    assert text.startswith(f"armtrak-bench: error: {where}: field '{field}':"), text
    assert "Fix:" in text and fix in text.split("Fix:", 1)[1], text
    assert not (tmp_path / "store").exists() and not (tmp_path / "run").exists()


def test_bad_command_line_through_the_console_script(tmp_path):
    """The installed `armtrak-bench` script in a subprocess: exit 2, message, no traceback."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    beside = Path(sys.executable).with_name("armtrak-bench")  # this environment's script first
    exe = str(beside) if beside.is_file() else shutil.which("armtrak-bench")
    assert exe, "armtrak-bench is not installed (pip install -e .)"
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    r = subprocess.run([exe, "estimator=beam_search", "estimator.beam_width=0", f"results_dir={tmp_path}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    text = " ".join(r.stderr.split())
    assert ("estimator 'beam_search': field 'beam_width': value 0 is out of range. "
            "Fix: set estimator.beam_width") in text


# --- fuzzing the loaders not fuzzed elsewhere (test_recorded fuzzes whole files with random
# bytes, test_bvh the BVH tokens): UTD-MHAD .mat files and garbage rows in a CSV stream ---------

from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

_FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
_ODD_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.sampled_from([0.0, 1.0, -1e30, 1e30])


@st.composite
def _mat_arrays(draw, like: str):
    """d_iner (like='inertial') or d_skel (like='skeleton') candidates: mostly the right shape
    and smooth values (so that some get past the shape checks), else wrong shapes, dtypes, values."""
    kind = draw(st.sampled_from([like] * 3 + ["any"]))
    if kind == "inertial":
        shape = (draw(st.integers(0, 120)), draw(st.sampled_from([6, 6, 6, 5, 7])))
    elif kind == "skeleton":
        shape = (draw(st.sampled_from([20, 20, 20, 19])), 3, draw(st.integers(0, 40)))
    else:
        shape = draw(hnp.array_shapes(min_dims=1, max_dims=3, max_side=8))
    dtype = draw(st.sampled_from([np.float64] * 4 + [np.int16, np.uint8, np.bool_]))
    if dtype is np.float64:
        if draw(st.booleans()):
            return np.random.default_rng(draw(st.integers(0, 2**16))).normal(0.0, 1.0, shape)
        return draw(hnp.arrays(np.float64, shape, elements=_ODD_FLOATS))
    return draw(hnp.arrays(dtype, shape))


@_FUZZ
@given(d_iner=_mat_arrays("inertial"), d_skel=_mat_arrays("skeleton"),
       key=st.sampled_from(["d_iner"] * 4 + ["x"]), garbage=st.none() | st.binary(max_size=200))
def test_fuzzed_utd_mhad_files_load_or_raise_data_error(tmp_path_factory, d_iner, d_skel, key, garbage):
    """Synthetic .mat files (scipy.io.savemat) of any shape, dtype and values, or random bytes:
    the UTD-MHAD loader converts and loads them or raises DataError, never anything else."""
    import scipy.io

    from armtrak_bench.datasets.utd_mhad import UtdMhadDataset

    root = tmp_path_factory.mktemp("utd")
    (root / "Inertial").mkdir()
    (root / "Skeleton").mkdir()
    inertial = root / "Inertial" / "a1_s1_t1_inertial.mat"
    if garbage is not None:
        inertial.write_bytes(garbage)
    else:
        scipy.io.savemat(inertial, {key: d_iner})
    scipy.io.savemat(root / "Skeleton" / "a1_s1_t1_skeleton.mat", {"d_skel": d_skel})
    ds = UtdMhadDataset(root=str(root), min_duration_s=0.1)
    try:
        trace = ds.load("a01_s1_t1")
    except DataError as exc:
        event(f"DataError: {exc.field}")
        assert exc.field and exc.fix and "Fix:" in str(exc)
    else:
        event("loaded")
        assert np.all(np.isfinite(trace.accel.data)) and np.all(np.isfinite(trace.truth.elbow))


_CSV_JUNK = st.text(alphabet=st.sampled_from(list("0123456789.,-+eEnaifNI \t;\"x")), max_size=40)


@_FUZZ
@given(rows=st.lists(st.tuples(st.integers(0, 499), _CSV_JUNK), min_size=1, max_size=4),
       stream=st.sampled_from(["accel", "gyro", "mag", "skeleton"]))
def test_fuzzed_csv_rows_load_or_raise_data_error(tmp_path_factory, fuzz_base, rows, stream):
    """A valid recording with garbage rows spliced into one CSV: loads or DataError, nothing else."""
    from armtrak_bench.datasets.recorded import load_recording

    folder = tmp_path_factory.mktemp("csv")
    shutil.copytree(fuzz_base, folder, dirs_exist_ok=True)
    path = folder / f"{stream}.csv"
    lines = path.read_text().splitlines()
    for k, text in rows:
        lines.insert(1 + k % (len(lines) - 1), text)
    path.write_text("\n".join(lines) + "\n")
    try:
        trace = load_recording(folder)
    except DataError as exc:
        event(f"DataError: {exc.field}")
        assert exc.field and exc.fix and "Fix:" in str(exc)
    else:
        event("loaded")
        assert np.all(np.isfinite(trace.accel.data)) and np.all(np.diff(trace.accel.t) > 0)


@pytest.fixture(scope="module")
def fuzz_base(tmp_path_factory, sim_trace):
    """A 2.5 s recording written once, copied per example: fuzzing writes small files fast."""
    from dataclasses import replace

    from armtrak_bench.datasets.recorded import write_recording
    from armtrak_bench.types import GroundTruth, SensorStream

    def cut(s):
        keep = s.t <= 2.5
        return SensorStream(s.name, s.t[keep], s.data[keep], s.unit)

    tr = sim_trace.truth
    keep = tr.t <= 2.5
    short = replace(sim_trace, accel=cut(sim_trace.accel), gyro=cut(sim_trace.gyro), mag=cut(sim_trace.mag),
                    truth=GroundTruth(tr.t[keep], tr.elbow[keep], tr.wrist[keep], tr.quat_watch[keep],
                                      tr.yaw[keep]))
    return write_recording(tmp_path_factory.mktemp("fuzz_base") / "rec", short)


def test_grid_too_fine_through_the_cli(monkeypatch, capsys, tmp_path):
    """An allowed grid that is too fine for the budget stops the run at its first cell: exit 2,
    the estimate in the message, no traceback, no result written (fake dataset of test_cli)."""
    from armtrak_bench.commands import cli
    from test_cli import FAKES_DIR, _base

    conf = tmp_path / "conf"
    (conf / "dataset").mkdir(parents=True)
    (conf / "dataset" / "fake.yaml").write_text("_target_: runner_fakes.FakeDataset\nn_users: 1\n"
                                                "duration_s: 4.0\n")
    monkeypatch.setenv("ARMTRAK_EXTRA_TARGETS", "runner_fakes")
    monkeypatch.syspath_prepend(str(FAKES_DIR))
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr("sys.argv", ["armtrak-bench"])
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*_base(conf, tmp_path), "estimator=viterbi", "estimator.grid_spacing_cm=1",
                  "estimator.memory_budget_gb=0.001", f"hydra.run.dir={tmp_path / 'run'}"])
    assert exit_info.value.code == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "Traceback" not in err
    assert err.startswith("armtrak-bench: error: estimator 'viterbi': field 'grid_spacing_cm': the lattice "
                          "needs about "), err
    assert "over the budget of 1 MB. Fix: use a coarser grid" in err
    assert not list(tmp_path.glob("store/*.json"))
