"""Where the project finds its configs, its cache and the optional real data.

Nothing here names a machine: the shared data default is ``../shared/data`` beside the project
checkout, overridable with the ARMTRAK_DATA environment variable; the trace cache defaults to
``results/cache`` in the checkout, overridable with ARMTRAK_CACHE.
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
CONF_DIR = PROJECT_ROOT / "conf"
RESULTS_DIR = PROJECT_ROOT / "results"

DATA_ENV = "ARMTRAK_DATA"
CACHE_ENV = "ARMTRAK_CACHE"


def shared_data_dir() -> Path:
    """The real-data folder (mocap/, utd_mhad/); may not exist on a fresh clone."""
    value = os.environ.get(DATA_ENV)
    if value:
        return Path(value).expanduser().resolve()
    return (PROJECT_ROOT / ".." / "shared" / "data").resolve()


def cache_dir() -> Path:
    """Where generated traces are cached (created on first use)."""
    value = os.environ.get(CACHE_ENV)
    path = Path(value).expanduser() if value else RESULTS_DIR / "cache"
    path.mkdir(parents=True, exist_ok=True)
    return path
