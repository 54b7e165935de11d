"""The command line of ``armtrak_bench.reporting.tail_diagnosis`` (whose docstring is the help).

    python -m armtrak_bench.commands.tail_diagnosis --help
"""

from __future__ import annotations

import argparse
from pathlib import Path

import armtrak_bench.reporting.tail_diagnosis as _lib


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.tail_diagnosis", description=_lib.__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--dataset", default="mocap")
    r.add_argument("--orientation", default="oracle")
    r.add_argument("--smoother", action="append", default=[], metavar="KNOB=V,KNOB=V",
                   help="one smoother setting (repeatable); '' for the defaults")
    r.add_argument("--averaging", default="", metavar="KNOB=V,...")
    r.add_argument("--out", required=True)
    r.add_argument("--limit", type=int, default=None, help="the first N traces only")
    s = sub.add_parser("summary")
    s.add_argument("csv", nargs="+")
    s.add_argument("--group", default="all", choices=("all", "moving", "still"))
    s.add_argument("--quantile", type=float, default=0.9)
    t = sub.add_parser("per-trace")
    t.add_argument("csv", nargs="+")
    t.add_argument("--estimators", nargs="+", required=True)
    m = sub.add_parser("ml-sigma", help="the smoother at each sigma_accel and at the per-trace ML sigma")
    m.add_argument("--dataset", default="mocap")
    m.add_argument("--orientation", default="oracle")
    args = p.parse_args(argv)
    if args.cmd == "run":
        _lib.run(args.dataset, args.orientation, [_lib._parse_knobs(x) for x in (args.smoother or [""])], Path(args.out),
                 averaging=_lib._parse_knobs(args.averaging), limit=args.limit)
    elif args.cmd == "ml-sigma":
        print(_lib.ml_sigma(args.dataset, args.orientation))
    elif args.cmd == "summary":
        print(_lib.summary(args.csv, args.quantile, args.group))
    else:
        print(_lib.per_trace(args.csv, args.estimators))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
