"""Stable digests and canonical JSON: the one place where values become cache and result keys.

Every digest the project stores (result cell keys, knob hashes, dataset versions, trace-cache
names, per-trace random streams) is made here, so that the same value gives the same key on every
machine and Python run, and a change of scheme is one edit. The functions are deliberately plain:
SHA-256 of UTF-8 text for names and keys, BLAKE2b of file bytes for content addressing (faster on
large files; see datasets/content_hash.py for its cache).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

_CHUNK = 1 << 20


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types for numpy values, dataclasses, mappings and paths; NaN/inf become None."""
    if isinstance(obj, float) or isinstance(obj, np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"_type": type(obj).__qualname__,
                **{f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if hasattr(obj, "items"):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        return [to_jsonable(v) for v in items]
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def canonical_json(obj: Any) -> str:
    """Sorted keys, no spaces, no NaN: equal values give equal text."""
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def stable_hash(obj: Any, n: int = 16) -> str:
    """A short hex digest of the canonical JSON of obj (stable across runs and machines)."""
    return text_digest(canonical_json(obj), n)


def text_digest(text: str, n: int = 16) -> str:
    """The first n hex digits of SHA-256 of the text (UTF-8)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


def text_int64(text: str) -> int:
    """A 64-bit integer from SHA-256 of the text (first 8 bytes, little-endian): a seed."""
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


def file_digest(path: str | Path) -> str:
    """BLAKE2b (16 bytes) of a file's bytes, read in 1 MB blocks, as hex."""
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        while block := fh.read(_CHUNK):
            h.update(block)
    return h.hexdigest()


def json_lines_digest(items: Iterable[Any], n: int = 16) -> str:
    """BLAKE2b (16 bytes) over the ``json.dumps`` of each item in turn, as hex: the digest of a
    sequence (e.g. [relative path, file digest] pairs) that changes when any item or the order does."""
    h = hashlib.blake2b(digest_size=16)
    for item in items:
        h.update(json.dumps(item).encode())
    return h.hexdigest()[:n]


def files_sha256(paths: Iterable[str | Path], n: int = 16) -> str:
    """SHA-256 over the bytes of the files in turn (a code version from source files)."""
    h = hashlib.sha256()
    for path in paths:
        h.update(Path(path).read_bytes())
    return h.hexdigest()[:n]
