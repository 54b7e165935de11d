"""The HMM family's performance benchmark and the accuracy/latency figures:
``python -m armtrak_bench.commands.bench [figures | targets]`` (what it measures and how: the help, from
armtrak_bench/reporting/bench.py; docs/hmm_performance.md)."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from armtrak_bench.paths import RESULTS_DIR
from armtrak_bench.reporting import bench
from armtrak_bench.reporting.bench import (Config, DEFAULT_SECTIONS, QUICK, QUICK_SECTIONS, SECTIONS,
                                           figures, run)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.bench", description=bench.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", nargs="?", default="bench", choices=("bench", "figures", "targets"),
                    help="bench: run the sections; figures: the accuracy/latency figures; "
                    "targets: issue 18's targets beside the last run's bench.json (no run)")
    ap.add_argument("--quick", action="store_true", help="CI-sized problems (about a minute)")
    ap.add_argument("--sections", default=None,
                    help=f"comma-separated subset of {','.join(SECTIONS)} (default: all but long; "
                    "with --quick also not cold)")
    ap.add_argument("--out", default=None, help="output folder (default results/bench or "
                    "results/figures)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.command == "targets":
        path = (Path(args.out) if args.out else RESULTS_DIR / "bench") / "bench.json"
        if not path.exists():
            raise SystemExit(f"{ap.prog}: {path} does not exist: run the benchmark first")
        print(bench.targets_markdown(bench.targets(json.loads(path.read_text()))))
        return
    if args.out:  # checked before the benchmarks run, not when their results are written
        from armtrak_bench.errors import ArmtrakError
        from armtrak_bench.evaluation.results import check_output_dir, command_line_error

        try:
            check_output_dir(args.out, "--out", "command line", "give --out a folder that you can write")
        except ArmtrakError as exc:
            raise SystemExit(command_line_error(ap.prog, exc)) from None
    if args.command == "figures":
        out = Path(args.out) if args.out else RESULTS_DIR / "figures"
        kw = dict(duration_s=20.0, n_traces=1, spacing_cm=6.0, lags=(0, 2, 5, 10),
                  widths=(3, 30, 300)) if args.quick else {}
        print(json.dumps(figures(out, **kw), indent=1))
        return
    cfg = replace(QUICK if args.quick else Config(), seed=args.seed)
    sections = (args.sections.split(",") if args.sections
                else list(QUICK_SECTIONS if args.quick else DEFAULT_SECTIONS))
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        ap.error(f"unknown sections {bad}; choose from {', '.join(SECTIONS)}")
    out = Path(args.out) if args.out else RESULTS_DIR / "bench" / ("quick" if args.quick else "")
    run(cfg, sections, out)


if __name__ == "__main__":
    main()
