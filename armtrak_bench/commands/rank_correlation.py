"""The command line of ``armtrak_bench.reporting.rank_correlation`` (whose docstring is the help).

    python -m armtrak_bench.commands.rank_correlation --help
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from armtrak_bench.errors import ArmtrakError, DataError
from armtrak_bench.evaluation.results import command_line_error, load_results

from armtrak_bench.reporting.rank_correlation import correlations, error_table, knob_ablation, markdown
import armtrak_bench.reporting.rank_correlation as _lib


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.rank_correlation", description=_lib.__doc__.split("\n")[0])
    p.add_argument("stores", nargs="*", help="result store folders (searched recursively for cells)")
    p.add_argument("--knob-ablation", action="store_true",
                   help="instead: run averaging, viterbi and the particle filter on four sim_real traces with "
                        "each of the preset's effects switched off in turn (oracle; a few minutes)")
    p.add_argument("--simulated", nargs="+", default=["sim_real", "sim_quick"])
    p.add_argument("--real", nargs="+", default=["mocap", "utd_mhad"])
    p.add_argument("--orientation", nargs="+", default=["oracle", "complementary"])
    p.add_argument("--estimator", nargs="+", default=None,
                   help="conf/estimator names (default: the members of conf/suite/real.yaml)")
    p.add_argument("--out", help="write the markdown table here")
    p.add_argument("--append", action="store_true", help="append to --out instead of replacing it")
    p.add_argument("--heading", default="# Rank correlation of the estimators: simulated presets against real data",
                   help="the markdown section's heading line")
    args = p.parse_args(argv)
    if args.knob_ablation:
        res = knob_ablation()
        names = list(next(iter(res.values())))
        print(f"{'sim_real variant':22s} " + " ".join(f"{n:>16s}" for n in names) + "   (median elbow error, cm)")
        for v, row in res.items():
            print(f"{v:22s} " + " ".join(f"{row[n]:16.2f}" for n in names))
        return 0
    if not args.stores:
        p.error("give at least one result store folder")
    try:
        wide, used = error_table([Path(s) for s in args.stores], args.estimator)
        rows = correlations(wide, args.simulated, args.real, args.orientation)
    except ArmtrakError as exc:
        return command_line_error(p.prog, exc)
    print(f"{'simulated':10s} {'real':9s} {'orientation':13s} {'rho elbow':>9s} {'rho wrist':>9s} {'n':>2s}")
    by = {}
    for r in rows:
        by.setdefault((r["simulated"], r["real"], r["orientation"]), {})[r["metric"]] = r
    for k, v in by.items():
        e, w = v.get("elbow_median_cm"), v.get("wrist_median_cm")
        print(f"{k[0]:10s} {k[1]:9s} {k[2]:13s} {e['rho'] if e else float('nan'):+9.2f} "
              f"{w['rho'] if w else float('nan'):+9.2f} {(e or w)['n']:2d}")
    if args.out:
        import shlex

        cmd = "python -m armtrak_bench.commands.rank_correlation " + shlex.join(argv if argv is not None else sys.argv[1:])
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        text = markdown(wide, rows, used, cmd, args.heading)
        if args.append and out.is_file():
            text = out.read_text(encoding="utf-8") + "\n" + text
        out.write_text(text, encoding="utf-8")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
