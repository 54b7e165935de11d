"""What sits at a path the loaders expect to be a file (or a folder), said plainly.

``Path.is_file()`` is False for a missing file, a directory, a broken symlink, a symlink loop and
a FIFO alike, and the loaders used to call all of them "does not exist", which sends the user
looking for a file that is there. :func:`file_problem` and :func:`folder_problem` name what is
there instead, with the fix to go with it. And what text the CSV readers take for a number.
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path


def _kind(path: Path) -> str:
    """'file', 'dir', 'missing', 'broken_link', 'loop', 'denied' or 'special' (FIFO, socket, device)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "loop"
        if exc.errno in (errno.EACCES, errno.EPERM):
            return "denied"
        if os.path.islink(path):
            return "broken_link"
        return "missing"
    if stat.S_ISREG(st.st_mode):
        return "file"
    if stat.S_ISDIR(st.st_mode):
        return "dir"
    return "special"


def file_problem(path: Path | str, fix_missing: str) -> tuple[str, str] | None:
    """None if ``path`` is a regular file (or a symlink to one), else (problem, fix).

    ``fix_missing`` is the loader's own advice for a file that is simply absent.
    """
    path = Path(path)
    kind = _kind(path)
    if kind == "file":
        return None
    if kind == "dir":
        return "is a directory, not a file", f"remove or rename the directory; {fix_missing}"
    if kind == "loop":
        return "is a symbolic link loop", f"point the link at a real file (or remove it); {fix_missing}"
    if kind == "broken_link":
        target = os.readlink(path)
        return f"is a symbolic link to '{target}', which does not exist", \
            f"restore the link's target or point it at the real file; {fix_missing}"
    if kind == "denied":
        return "cannot be opened (permission denied on it or a folder above it)", \
            "make it readable (chmod u+r, and u+x on the folders above)"
    if kind == "special":
        return "is not a regular file (a FIFO, socket or device)", f"replace it with a regular file; {fix_missing}"
    return "does not exist", fix_missing


def folder_problem(path: Path | str, fix_missing: str) -> tuple[str, str] | None:
    """None if ``path`` is a directory (or a symlink to one), else (problem, fix)."""
    path = Path(path)
    kind = _kind(path)
    if kind == "dir":
        return None
    if kind == "file":
        return "is a file, not a folder", fix_missing
    if kind == "loop":
        return "is a symbolic link loop", f"point the link at a real folder (or remove it); {fix_missing}"
    if kind == "broken_link":
        return f"is a symbolic link to '{os.readlink(path)}', which does not exist", \
            f"restore the link's target; {fix_missing}"
    if kind == "denied":
        return "cannot be opened (permission denied)", "make it readable (chmod u+rx)"
    if kind == "special":
        return "is not a folder (a FIFO, socket or device)", fix_missing
    return "does not exist", fix_missing


def exists_somehow(path: Path | str) -> bool:
    """True if anything at all sits at ``path`` (a file, a folder, even a dangling or looping link)."""
    return os.path.lexists(path)


_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)"
NUMBER = re.compile(_NUM, re.IGNORECASE | re.ASCII)
"""A decimal number as a CSV cell may hold it ('nan'/'inf' parse, then fail the finite checks).
Stricter than float(), which also takes '1_000', non-ASCII digits and surrounding whitespace."""
NUMBERS = re.compile(rf"[ \t]*(?:{_NUM})[ \t]*(?:\x00[ \t]*(?:{_NUM})[ \t]*)*", re.IGNORECASE | re.ASCII)
"""Cells joined by NUL, each a number with optional blanks around it: one match checks a whole file."""
