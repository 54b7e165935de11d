"""The command line of ``armtrak_bench.reporting.torso_experiment`` (whose docstring is the help).

    python -m armtrak_bench.commands.torso_experiment --help
"""

from __future__ import annotations

import argparse
from pathlib import Path

from armtrak_bench.reporting.torso_experiment import (VARIANTS, residual_stats, run, shoulder_stats,
                                                      summarise)
import armtrak_bench.reporting.torso_experiment as _lib
from armtrak_bench.errors import ArmtrakError


def main(argv=None):
    ap = argparse.ArgumentParser(description=_lib.__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--dataset", choices=("mocap", "utd_mhad"), required=True)
    r.add_argument("--orientation", choices=("oracle", "complementary"), default="oracle")
    r.add_argument("--variants", required=True, help="comma-separated names of VARIANTS")
    r.add_argument("--users", default=None, help="UTD-MHAD subjects, e.g. s1,s2")
    r.add_argument("--limit", type=int, default=None, help="first N traces only")
    r.add_argument("--start", type=int, default=0, help="skip the first N traces")
    r.add_argument("--stride", type=int, default=1, help="then every Nth trace (split a run)")
    r.add_argument("--only-moving", action="store_true", help="mocap: the moving clips only")
    r.add_argument("--out", type=Path, required=True)
    s = sub.add_parser("summary")
    s.add_argument("csv", nargs="+", type=Path)
    s.add_argument("--group", choices=("all", "moving", "still"), default="all")
    s.add_argument("--users", default=None, help="e.g. s3,s4")
    s.add_argument("--variants", default=None, help="comma-separated: only these (and the traces they share)")
    sub.add_parser("shoulder-stats")
    sub.add_parser("residuals", help="mocap: the observation's residual per part removed")
    a = ap.parse_args(argv)
    if a.cmd == "shoulder-stats":
        shoulder_stats()
        return
    if a.cmd == "residuals":
        residual_stats()
        return
    users = None if a.users is None else set(a.users.split(","))
    if a.cmd == "run":
        names = a.variants.split(",")
        unknown = [n for n in names if n not in VARIANTS]
        if unknown:
            ap.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")
        try:
            run(a.dataset, a.orientation, names, a.out, users, limit=a.limit, start=a.start,
                stride=a.stride, only_moving=a.only_moving)
        except ArmtrakError as exc:
            ap.error(str(exc))
    else:
        print(f"{'variant':28s} {'n':>4s} {'trace-med el/wr':>16s} {'pooled med el/wr':>17s} "
              f"{'p90 el/wr':>12s} {'time s':>7s}")
        for row in summarise(a.csv, a.group, users, None if a.variants is None else a.variants.split(",")):
            print(f"{row['variant']:28s} {row['n']:4d} {row['trace_median_elbow']:7.1f} "
                  f"{row['trace_median_wrist']:7.1f}  {row['elbow_median']:7.1f} {row['wrist_median']:7.1f}  "
                  f"{row['elbow_p90']:5.1f} {row['wrist_p90']:5.1f} {row['runtime_s']:7.0f}")


if __name__ == "__main__":
    main()
