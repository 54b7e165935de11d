"""dataset.crop_to_truth=false: estimators run on the whole recording (a watch that starts before
the camera), metrics score only where the truth exists."""

from __future__ import annotations

import numpy as np
import pytest

from armtrak_bench.datasets.recorded import RecordedDataset, write_recording
from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.orientation.sources import ComplementaryOrientation, OracleOrientation
from armtrak_bench.evaluation.runner import Cell, compute_cell
from armtrak_bench.estimators.averaging import Averaging

LATE_S = 3.0
"""The camera starts this many seconds after the watch."""


@pytest.fixture(scope="module")
def late_camera(tmp_path_factory):
    ds = SimulatedDataset(name="crop_test", n_users=1, sessions=("free_form",), free_form_s=12.0, cache=False)
    trace = ds.load(ds.trace_ids()[0])
    root = tmp_path_factory.mktemp("late_camera")
    folder = write_recording(root / "rec", trace)
    lines = (folder / "skeleton.csv").read_text().splitlines()
    t0 = trace.accel.t[0]
    kept = [lines[0]] + [ln for ln in lines[1:] if float(ln.split(",", 1)[0]) >= t0 + LATE_S]
    (folder / "skeleton.csv").write_text("\n".join(kept) + "\n")
    return root, trace


def _cell(root, crop, orientation):
    return Cell(estimator_name="averaging", estimator=Averaging(grid_spacing_cm=10.0),
                dataset_name="recorded", dataset=RecordedDataset(path=str(root), crop_to_truth=crop),
                orientation=orientation, seed=0)


def test_estimators_run_on_the_whole_recording_and_are_scored_where_truth_exists(late_camera):
    root, trace = late_camera
    full = RecordedDataset(path=str(root), crop_to_truth=False)
    loaded = full.load(full.trace_ids()[0])
    assert loaded.accel.t[0] == pytest.approx(trace.accel.t[0])          # the IMU is not cut
    assert loaded.truth.t[0] >= trace.accel.t[0] + LATE_S - 0.05          # the truth starts late
    doc = compute_cell(_cell(root, False, ComplementaryOrientation(use_mag=True)), progress=False)
    rec = doc["traces"][0]
    # The estimator saw the whole 12 s (about 60 steps at 5 Hz) but only the last 9 s are scored.
    assert rec["n_steps"] >= 55
    assert rec["n_scored"] == pytest.approx(rec["n_steps"] * (12 - LATE_S) / 12, abs=3)
    assert np.isfinite(rec["metrics"]["elbow_median_cm"])


def test_the_oracle_covers_only_the_truths_span(late_camera):
    root, _ = late_camera
    uncropped = compute_cell(_cell(root, False, OracleOrientation()), progress=False)["traces"][0]
    cropped = compute_cell(_cell(root, True, OracleOrientation()), progress=False)["traces"][0]
    # Without the crop the oracle has no orientation before the truth: the same steps are scored.
    assert uncropped["n_scored"] == uncropped["n_steps"]
    assert uncropped["n_steps"] == pytest.approx(cropped["n_steps"], abs=1)
    assert uncropped["metrics"]["elbow_median_cm"] == pytest.approx(cropped["metrics"]["elbow_median_cm"], abs=0.5)
