"""The validator command on a good and a broken recording folder (run as a subprocess, as a user would)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.datasets.recorded import write_recording
from armtrak_bench.arm.frames import GRAVITY, matrix_to_quat
from armtrak_bench.types import GroundTruth, SensorStream, Trace
from armtrak_bench.commands.validate import main
from armtrak_bench.datasets.validate import validate_folder


def _trace():
    """A still watch, arm hanging: 3 s at 100 Hz (built by hand, no simulator needed)."""
    t = np.arange(300) / 100.0
    n = t.size
    r = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]).T  # columns: x down, y back, z left
    f = np.tile(r.T @ -GRAVITY, (n, 1))
    truth = GroundTruth(t=t, elbow=np.tile([0, 0, -0.3], (n, 1)), wrist=np.tile([0, 0, -0.55], (n, 1)),
                        quat_watch=np.tile(matrix_to_quat(r), (n, 1)), yaw=np.zeros(n))
    return Trace(trace_id="still", arm=ArmLengths(0.3, 0.25), accel=SensorStream("accel", t, f, "m/s^2"),
                 gyro=SensorStream("gyro", t, np.zeros((n, 3)), "rad/s"),
                 mag=SensorStream("mag", t, np.tile([0.0, 20.0, -40.0], (n, 1)), "uT"), truth=truth,
                 meta={"user": "u1"})


def _run(*args):
    return subprocess.run([sys.executable, "-m", "armtrak_bench.commands.validate", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_good_folder_passes(tmp_path):
    write_recording(tmp_path / "good", _trace())
    res = _run(tmp_path / "good")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "ok:" in res.stdout and "0 errors" in res.stdout
    assert "Traceback" not in res.stderr


def test_broken_folder_reports_every_problem(tmp_path):
    folder = write_recording(tmp_path / "rec" / "broken", _trace())
    write_recording(tmp_path / "rec" / "good", _trace())
    # three independent problems in three files
    (folder / "gyro.csv").write_text("t,x,y\n0,1,2\n")
    lines = (folder / "accel.csv").read_text().splitlines()
    lines[20] = lines[20].split(",")[0] + ",nan,0,0"
    (folder / "accel.csv").write_text("\n".join(lines) + "\n")
    meta = (folder / "meta.json").read_text().replace('"wrist": "left"', '"wrist": "both"')
    (folder / "meta.json").write_text(meta)
    res = _run(tmp_path / "rec")
    assert res.returncode == 1
    out = res.stdout
    assert "FAIL:" in out and "ok:" in out  # the broken one fails, the good one passes
    for needle in ("gyro.csv", "field 'z'", "accel.csv:21", "NaN", "field 'wrist'", "Fix:"):
        assert needle in out, (needle, out)
    assert "3 errors" in out
    assert "Traceback" not in res.stderr


def test_missing_folder_and_bad_arguments(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2  # bad command-line use: nothing was validated
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2


def test_validate_folder_adds_load_time_problems(tmp_path):
    """The checks pass but the streams and the skeleton do not overlap: still reported."""
    folder = write_recording(tmp_path / "late", _trace())
    meta = (folder / "meta.json").read_text().replace('"time_offsets_s": {}', '"time_offsets_s": {"skeleton": 100.0}')
    (folder / "meta.json").write_text(meta)
    problems = validate_folder(folder)
    assert [p.field for p in problems if p.severity == "error"] == ["time_offsets_s"]
