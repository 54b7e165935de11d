"""Check (default) or ``--update`` results/leaderboard.csv (the suite and its tolerances:
armtrak_bench/evaluation/leaderboard.py):

    python -m armtrak_bench.commands.leaderboard            # check (exit code 1 on any finding)
    python -m armtrak_bench.commands.leaderboard --update   # rewrite results/leaderboard.csv
    armtrak-bench-report leaderboard [--update]             # the same
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from armtrak_bench.errors import ArmtrakError
from armtrak_bench.evaluation.leaderboard import (LEADERBOARD_CSV, compare, compute, current_env, env_differences, load,
                                                  markdown, stored_env, update)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.leaderboard",
                                description="Check (default) or --update results/leaderboard.csv.")
    p.add_argument("--update", action="store_true", help="rewrite the csv with the recomputed scores")
    p.add_argument("--csv", type=Path, default=LEADERBOARD_CSV, help="leaderboard file (default results/leaderboard.csv)")
    p.add_argument("--markdown", action="store_true", help="print the stored leaderboard as markdown and exit")
    args = p.parse_args(argv)
    try:
        from armtrak_bench.evaluation.results import check_input_file, check_output_file

        # Before compute() (minutes): a --csv that cannot be read or written is a usage error.
        if args.update:
            check_output_file(args.csv, "--csv", "command line", "give --csv a file path that you can write")
        else:
            check_input_file(args.csv, "--csv", "command line",
                             "give --csv the leaderboard file, or create it with --update")
        if args.markdown:
            print(markdown(load(args.csv)), end="")
            return 0
        current = compute()
        if args.update:
            findings = compare(current, load(args.csv)) if args.csv.is_file() else []
            update(args.csv, current)
            for f in findings:
                print(f"updated {f}")
            print(f"wrote {args.csv} ({len(current)} entries, {len(findings)} changed)")
            return 0
        findings = compare(current, load(args.csv))
    except ArmtrakError as exc:
        print(f"leaderboard: error: {exc}", file=sys.stderr)
        return 2
    for f in findings:
        print(f)
    if findings:
        diffs = env_differences(stored_env(args.csv), current_env())
        print("environment, stored -> now: " + ("; ".join(diffs) if diffs else "the same"), file=sys.stderr)
        print(f"{len(findings)} difference(s) from {args.csv}; if intended, run "
              "python -m armtrak_bench.commands.leaderboard --update and commit the csv", file=sys.stderr)
        return 1
    print(f"leaderboard matches {args.csv} ({len(current)} entries)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
