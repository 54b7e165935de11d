"""Facing error (deg) of each FDM mode on a dataset, through an orientation filter
(docs/sensor_pipeline.md): ``python -m armtrak_bench.commands.facing``."""

from __future__ import annotations

import argparse

import yaml

from armtrak_bench.errors import ArmtrakError
from armtrak_bench.orientation.facing import FDM_MODES
from armtrak_bench.reporting.facing_report import facing_table


def main(argv=None) -> int:
    """Facing error (deg) of each FDM mode on a dataset, through an orientation filter."""
    ap = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.facing", description=main.__doc__)
    ap.add_argument("--dataset", default="sim_quick")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="dataset overrides")
    ap.add_argument("--orientations", nargs="+", default=["complementary"])
    ap.add_argument("--modes", nargs="+", default=list(FDM_MODES))
    ap.add_argument("--cut-s", type=float, default=0.0, help="drop each trace's first seconds")
    ap.add_argument("--every", type=int, default=1, help="every n-th trace only")
    args = ap.parse_args(argv)
    try:
        overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.set)}
        facing_table(args.dataset, overrides, args.orientations, args.modes, args.cut_s, args.every)
    except ArmtrakError as e:
        print(e)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
