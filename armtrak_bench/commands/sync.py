"""The ``armtrak-sync`` command (``python -m armtrak_bench.commands.sync``): estimate the skeleton
-> watch clock mapping of recording folders, or with ``--report utd_mhad`` compare it with the
stretch on UTD-MHAD (docs/sync_and_calibration.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from armtrak_bench.datasets.sync import sync_folder
from armtrak_bench.errors import ArmtrakError
from armtrak_bench.reporting.sync_report import report_utd_mhad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="armtrak-sync", description="Estimate the skeleton -> watch clock mapping of recording folders "
        "(docs/sync_and_calibration.md); or, with --report utd_mhad, compare it with the stretch on UTD-MHAD.")
    parser.add_argument("folder", nargs="?", type=Path, help="a recording folder or a folder of recordings")
    parser.add_argument("--write", action="store_true", help="store the mapping as \"sync\" in each meta.json")
    parser.add_argument("--warp-knot-s", type=float, default=None, help="fit a piecewise-linear warp, knots this far apart (s)")
    parser.add_argument("--max-offset-s", type=float, default=None, help="search offsets within this of the guess (s)")
    parser.add_argument("--rate-tolerance", type=float, default=None, help="search rates within guess * (1 +- this)")
    parser.add_argument("--report", choices=["utd_mhad"], help="the UTD-MHAD comparison of docs/sync_and_calibration.md")
    parser.add_argument("--every", type=int, default=1, help="report: every n-th trial for the mapping statistics")
    parser.add_argument("--eval-every", type=int, default=4, help="report: every n-th trial for the estimator runs")
    parser.add_argument("--estimators", nargs="+", default=["averaging", "viterbi", "smoother"])
    parser.add_argument("--orientation", default="oracle")
    parser.add_argument("--variants", nargs="+", default=["stretch", "auto"])
    args = parser.parse_args(argv)
    try:
        if args.report:
            report_utd_mhad(args.every, args.eval_every, tuple(args.estimators), args.orientation, tuple(args.variants))
            return 0
        if args.folder is None:
            parser.print_usage(sys.stderr)
            print("armtrak-sync: give a recording folder (or --report utd_mhad)", file=sys.stderr)
            return 2
        if not args.folder.is_dir():
            print(f"armtrak-sync: {args.folder}: field 'folder': does not exist or is not a folder. Fix: give a "
                  "recording folder (it holds meta.json) or a folder of them", file=sys.stderr)
            return 2
        from armtrak_bench.datasets.validate import recording_folders

        folders = recording_folders(args.folder)
        if folders == [args.folder] and not (args.folder / "meta.json").is_file():
            print(f"armtrak-sync: {args.folder}: field 'folder': holds no recording (no meta.json in it or its "
                  "subfolders). Fix: point at recording folders (docs/recording_format.md)", file=sys.stderr)
            return 2
        options = {k: v for k, v in (("warp_knot_s", args.warp_knot_s), ("max_offset_s", args.max_offset_s),
                                     ("rate_tolerance", args.rate_tolerance)) if v is not None}
        failed = 0
        for folder in folders:
            ok, line = sync_folder(folder, options, args.write)
            failed += not ok
            print(line)
        print(f"{len(folders)} recording(s): {len(folders) - failed} synchronised, {failed} failed")
        return 1 if failed else 0
    except ArmtrakError as exc:
        print(f"armtrak-sync: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
