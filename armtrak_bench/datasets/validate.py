"""Every problem of recording folders (the checks of ``python -m armtrak_bench.commands.validate``)."""

from __future__ import annotations

import warnings
from pathlib import Path

from armtrak_bench.datasets.recorded import (Checks, Problem, RecordingWarning, inspect_recording,
                                trace_from_recording)
from armtrak_bench.errors import ArmtrakError
from armtrak_bench.datasets.sync import check_recording


def validate_folder(folder: str | Path, checks: Checks = Checks()) -> list[Problem]:
    """Every problem of one recording folder; if the checks pass, also try building the trace."""
    rec = inspect_recording(folder, checks)
    problems = list(rec.problems)
    if not any(p.severity == "error" for p in problems):
        try:
            with warnings.catch_warnings():  # the loader's warnings are in the list already
                warnings.simplefilter("ignore", RecordingWarning)
                trace_from_recording(rec)
        except ArmtrakError as exc:
            problems.append(Problem(exc.where, exc.field, exc.problem, exc.fix))
        else:
            problems.extend(check_recording(rec))  # the estimated clock mapping (info) and its warnings
    return problems


def recording_folders(path: Path) -> list[Path]:
    """The folder itself if it is a recording, else its subfolders that are."""
    if (path / "meta.json").is_file() or not path.is_dir():
        return [path]
    subs = [p for p in sorted(path.iterdir()) if p.is_dir()]
    found = [p for p in subs if (p / "meta.json").is_file()]
    return found or [path]
