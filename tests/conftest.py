"""Shared test fixtures. Tests that need the real data skip with a reason where it is absent."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from armtrak_bench.paths import DATA_ENV, shared_data_dir

os.environ.setdefault("MPLBACKEND", "Agg")

# In CI, property tests draw the same examples every run (a red CI is then reproducible and never
# flaky); locally they explore new examples each run. HYPOTHESIS_PROFILE=ci gives the CI draw.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI") or os.environ.get("HYPOTHESIS_PROFILE") == "ci":
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def shared_data():
    """Path of the real-data folder; skips the test when it is missing."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path}: set {DATA_ENV} to the folder holding mocap/ "
                    "and utd_mhad/")
    return path


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Every test writes generated traces to a temporary cache, never the project's."""
    monkeypatch.setenv("ARMTRAK_CACHE", str(tmp_path_factory.getbasetemp() / "trace-cache"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
