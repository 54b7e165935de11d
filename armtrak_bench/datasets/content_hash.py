"""Content-addressed dataset versions: a hash of the bytes of the files a dataset reads.

A version keyed on file names and sizes (or size and mtime) served the stored result of the old
data after an edit in place that kept the size, or for another folder whose files had the same
names and sizes. :func:`content_digest` hashes the bytes of every file instead (BLAKE2b), with the
file's path relative to the dataset root, so that

- any change of any byte gives another version;
- the same bytes under another root give the same version (a fresh copy of the shared data keeps
  its results: the traces are a function of the bytes and the knobs only).

Hashing every file on every ``version`` call would re-read the whole dataset, so digests are
cached in ``cache_dir()/content_hashes.json`` keyed by the file's absolute path and
trusted only while its (size, mtime_ns, ctime_ns, inode, device) are unchanged. ``os.utime`` can
put an edited file's mtime back, but any write and any ``utime`` set the ctime to the current
time, which user code cannot set back, so an edit in place with the size and mtime restored is
still seen. A file modified less than :data:`RACY_WINDOW_S` before it was hashed is not cached
(file systems keep timestamps at a coarser tick than the clock: an edit in the same tick as the
hash would look unchanged). What can still fool the cache: a system clock set backwards, or a file
system that keeps no ctime; delete the cache file (or the whole cache folder) after either.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
import time
from pathlib import Path
from typing import Iterable

from armtrak_bench.hashing import file_digest, json_lines_digest
from armtrak_bench.paths import cache_dir

CACHE_NAME = "content_hashes.json"
CACHE_FORMAT = 1
"""Layout of the digest cache file; an unknown or unreadable cache is ignored and rewritten."""
RACY_WINDOW_S = 2.0
"""Files modified less than this many seconds before hashing are hashed again next time."""


def _stamp(st: os.stat_result) -> list[int]:
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


class DigestCache:
    """The JSON cache of file digests (read once, written back atomically if it changed)."""

    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path is not None else cache_dir() / CACHE_NAME
        self.entries: dict[str, list] = {}
        self.dirty = False
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
            if isinstance(doc, dict) and doc.get("format") == CACHE_FORMAT and isinstance(doc.get("entries"), dict):
                self.entries = doc["entries"]
        except (OSError, ValueError, RecursionError):
            pass  # no cache yet, or a damaged one: every file is hashed again and the cache rewritten

    def digest(self, path: Path | str) -> str:
        """The digest of the file's bytes; 'missing:<what>' if it is not a readable regular file."""
        # The absolute path, not the resolved one: the stamp holds the inode and device of the file
        # os.stat reaches, so a re-pointed symlink or a replaced file never matches an old entry
        # (and resolving every path component costs more than hashing a small file).
        real = os.path.abspath(path)
        try:
            st = os.stat(real)
        except OSError as exc:
            return f"missing:{exc.errno}"
        if not stat.S_ISREG(st.st_mode):
            return "missing:not-a-file"
        stamp = _stamp(st)
        entry = self.entries.get(real)
        if isinstance(entry, list) and len(entry) == 6 and entry[:5] == stamp:
            return str(entry[5])
        try:
            digest = file_digest(real)
        except OSError as exc:
            return f"missing:{exc.errno}"
        newest = max(st.st_mtime_ns, st.st_ctime_ns)
        if time.time_ns() - newest > RACY_WINDOW_S * 1e9:
            self.entries[real] = stamp + [digest]
            self.dirty = True
        return digest

    def save(self) -> None:
        """Write the cache back (atomically: a parallel worker never reads half a file)."""
        if not self.dirty:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".content_hashes.", suffix=".tmp", dir=self.path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump({"format": CACHE_FORMAT, "entries": self.entries}, fh, separators=(",", ":"))
            os.replace(tmp, self.path)
        except OSError:
            # An unwritable cache only costs time: the digests are recomputed next call.
            if os.path.exists(tmp):
                os.unlink(tmp)
        self.dirty = False


def content_digest(root: Path | str, files: Iterable[Path | str], length: int = 16) -> str:
    """A hex digest of the files' paths relative to ``root`` and of their bytes.

    Absent or unreadable files enter as such (so adding or removing one changes the digest). The
    root itself does not enter: identical bytes under another root give the same digest.
    """
    root = os.path.abspath(root)
    cache = DigestCache()
    items = sorted((os.path.relpath(os.path.abspath(f), root).replace(os.sep, "/"), str(f)) for f in files)
    digest = json_lines_digest(([rel, cache.digest(path)] for rel, path in items), length)
    cache.save()
    return digest
