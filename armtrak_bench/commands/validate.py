"""Check recording folders and report EVERY problem: ``python -m armtrak_bench.commands.validate FOLDER``.

FOLDER is one recording (it holds meta.json) or a folder of recordings. Each problem is printed
as ``ERROR|WARNING: <file>: field '<field>': <problem>. Fix: <fix>``. The exit code is 1 if any
error was found (the loader would refuse the folder), 2 for bad command-line use, 0 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armtrak_bench.datasets.recorded import Checks, Problem, skipped_folders
from armtrak_bench.datasets.validate import recording_folders, validate_folder
from armtrak_bench.errors import ArmtrakError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.validate", description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a recording folder or a folder of recordings")
    parser.add_argument("--max-gap-s", type=float, default=Checks.max_gap_s, help="longest allowed sample gap, s")
    parser.add_argument("--max-jitter", type=float, default=Checks.max_jitter,
                        help="warn above this interval std / median interval")
    parser.add_argument("--min-duration-s", type=float, default=Checks.min_duration_s, help="shortest recording, s")
    args = parser.parse_args(argv)
    from armtrak_bench.evaluation.results import check_input_dir, command_line_error

    try:
        # A missing folder, a file or a path below a file is a usage error (2), not a recording
        # that fails its checks (1): nothing was validated.
        check_input_dir(args.folder, "folder", "command line",
                        "give a recording folder (it holds meta.json) or a folder of recordings")
    except ArmtrakError as exc:
        return command_line_error(parser.prog, exc)
    checks = Checks(args.max_gap_s, args.max_jitter, args.min_duration_s)
    n_err = n_warn = 0
    folders = recording_folders(args.folder)
    if folders != [args.folder]:
        for sub in skipped_folders(args.folder):
            n_warn += 1
            print(f"skipped: {sub}")
            note = Problem(str(sub), "meta.json", "does not exist: not a recording, skipped",
                           "add meta.json if it is one (docs/recording_format.md)", "warning")
            print(f"  {note}")
    for folder in folders:
        problems = validate_folder(folder, checks)
        errors = sum(p.severity == "error" for p in problems)
        warnings = sum(p.severity == "warning" for p in problems)  # 'info' lines are neither
        n_err += errors
        n_warn += warnings
        status = "FAIL" if errors else "ok"
        print(f"{status}: {folder} ({errors} errors, {warnings} warnings)")
        for p in problems:
            print(f"  {p}")
    print(f"{len(folders)} recording(s): {n_err} errors, {n_warn} warnings")
    return 1 if n_err else 0


if __name__ == "__main__":
    sys.exit(main())
