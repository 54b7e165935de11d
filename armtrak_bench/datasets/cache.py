"""On-disk trace cache: one ``.npz`` per trace, no pickle, atomic writes, corrupt files regenerated.

Layout: ``cache_dir()/<dataset name>/<version>[-<knob hash>]/<trace id>.npz``. The dataset's
version must change whenever its generator changes (and, for generated data, with its knobs),
so that a stale trace is never served: the key is also stored inside each file and checked on
load. ``save_trace`` / ``load_trace`` are generic and can be reused by any dataset.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from armtrak_bench.arm.model import ArmLengths
from armtrak_bench.hashing import text_digest
from armtrak_bench.errors import DataError
from armtrak_bench.paths import cache_dir
from armtrak_bench.types import GroundTruth, SensorStream, Trace

CACHE_FORMAT = 1
"""Layout of the .npz files written by ``save_trace``; bump it if the layout changes."""

_STREAMS = ("accel", "gyro", "mag")


def knob_hash(knobs: Mapping[str, Any], length: int = 12) -> str:
    """A stable short hash of JSON-able knobs (sorted keys; tuples and lists alike)."""
    text = json.dumps(knobs, sort_keys=True, separators=(",", ":"), default=_json_default)
    return text_digest(text, length)


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


def _safe(part: str) -> str:
    """One plain path component: other characters become '_', and '', '.', '..' become underscores."""
    out = re.sub(r"[^A-Za-z0-9_.\-+]", "_", str(part))
    return out if out.strip(".") else "_" * max(1, len(out))


def cache_path(dataset_name: str, version: str, trace_id: str, knobs: Mapping[str, Any] | None = None) -> Path:
    """Where a trace lives in the cache; ``knobs`` (optional) add their hash to the version folder."""
    folder = _safe(version) if knobs is None else f"{_safe(version)}-{knob_hash(knobs)}"
    return cache_dir() / _safe(dataset_name) / folder / f"{_safe(trace_id)}.npz"


def _put_stream(arrays: dict, key: str, stream: SensorStream) -> None:
    arrays[f"{key}__t"] = stream.t
    arrays[f"{key}__data"] = stream.data
    arrays[f"{key}__name"] = np.array(stream.name)
    arrays[f"{key}__unit"] = np.array(stream.unit)


def _get_stream(z, key: str) -> SensorStream:
    return SensorStream(name=str(z[f"{key}__name"]), t=z[f"{key}__t"], data=z[f"{key}__data"],
                        unit=str(z[f"{key}__unit"]))


def save_trace(path: Path | str, trace: Trace, key: str = "") -> None:
    """Write a trace (without its torso view, which the runner recomputes) atomically as .npz.

    The file is written to a temporary name beside ``path`` and moved into place with os.replace,
    so that a reader (or a parallel worker writing the same trace) never sees half a file.
    ``key`` is stored and checked by ``load_trace`` (e.g. dataset/version/trace id).
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "format": np.array(CACHE_FORMAT),
        "key": np.array(key),
        "trace_id": np.array(trace.trace_id),
        "arm": np.array([trace.arm.upper_arm, trace.arm.forearm]),
        "meta": np.array(json.dumps(dict(trace.meta), sort_keys=True, default=_json_default)),
        "fused_names": np.array(sorted(trace.fused), dtype=str),
    }
    _put_stream(arrays, "accel", trace.accel)
    _put_stream(arrays, "gyro", trace.gyro)
    if trace.mag is not None:
        _put_stream(arrays, "mag", trace.mag)
    for name, stream in trace.fused.items():
        _put_stream(arrays, f"fused_{name}", stream)
    if trace.truth is not None:
        for f in ("t", "elbow", "wrist", "quat_watch", "yaw"):
            arrays[f"truth__{f}"] = getattr(trace.truth, f)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_trace(path: Path | str, key: str | None = None) -> Trace:
    """Read a trace written by ``save_trace`` (allow_pickle=False).

    Raises DataError if the file is unreadable, truncated, of another format, or (when ``key``
    is given) was written under another key.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if int(z["format"]) != CACHE_FORMAT:
                raise DataError(str(path), "format", f"is {int(z['format'])}, expected {CACHE_FORMAT}",
                                "delete the file; it is regenerated")
            if key is not None and str(z["key"]) != key:
                raise DataError(str(path), "key", f"is {str(z['key'])!r}, expected {key!r}",
                                "delete the file; it is regenerated")
            arm = z["arm"]
            truth = None
            if "truth__t" in z.files:
                truth = GroundTruth(**{f: z[f"truth__{f}"] for f in ("t", "elbow", "wrist", "quat_watch", "yaw")})
            fused = {str(n): _get_stream(z, f"fused_{n}") for n in z["fused_names"]}
            return Trace(
                trace_id=str(z["trace_id"]),
                arm=ArmLengths(float(arm[0]), float(arm[1])),
                accel=_get_stream(z, "accel"),
                gyro=_get_stream(z, "gyro"),
                mag=_get_stream(z, "mag") if "mag__t" in z.files else None,
                truth=truth,
                meta=json.loads(str(z["meta"])),
                fused=fused,
            )
    except DataError:
        raise
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise DataError(str(path), "file", f"cannot be read as a cached trace ({type(exc).__name__}: {exc})",
                        "delete the file; it is regenerated") from exc


def cached_trace(path: Path, key: str, make: Callable[[], Trace], enabled: bool = True) -> Trace:
    """The trace at ``path`` if it is readable and was stored under ``key``; else ``make()`` it and store it.

    A corrupt or stale file is not fatal: it is reported as a warning and regenerated.
    """
    if not enabled:
        return make()
    if os.path.lexists(path) and not path.is_file():
        # A directory, link loop or FIFO where the file belongs: os.replace cannot put the file
        # there, so the trace is made and used, but not stored.
        warnings.warn(f"not caching the trace: {path} is not a regular file; delete it to cache again",
                      RuntimeWarning, stacklevel=2)
        return make()
    if path.exists():
        try:
            return load_trace(path, key=key)
        except DataError as exc:
            warnings.warn(f"regenerating cached trace: {exc}", RuntimeWarning, stacklevel=2)
    trace = make()
    try:
        save_trace(path, trace, key=key)
    except OSError as exc:  # a full disk or a read-only cache costs time, not the run
        warnings.warn(f"could not cache the trace at {path} ({exc}); it is regenerated next time",
                      RuntimeWarning, stacklevel=2)
    return trace
