"""Leaderboard tables per session / action for one dataset, from stored cells (no recomputation).

    python -m armtrak_bench.commands.leaderboard_real results/runs/cells --dataset utd_mhad \\
        --group gesture --out results/tables/leaderboard_utd_mhad.md

The tables' rows, columns and cells: armtrak_bench/evaluation/leaderboard_real.py.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Sequence

from armtrak_bench.evaluation.leaderboard_real import leaderboard, markdown
from armtrak_bench.evaluation.results import load_results


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.leaderboard_real", description=__doc__.split("\n")[0])
    p.add_argument("results", type=Path, help="results directory (searched recursively)")
    p.add_argument("--dataset", required=True)
    p.add_argument("--group", default="gesture", help="trace column of the rows: gesture | trace_id | session | user")
    p.add_argument("--orientation", nargs="+", default=["oracle", "complementary"])
    p.add_argument("--estimator", nargs="*", default=None, help="columns, in this order (default: all)")
    p.add_argument("--prior", default="none", help="prior mode of the cells: none | leave_one_user_out")
    p.add_argument("--title", default="")
    p.add_argument("--command", default="", help="the runs' commands, quoted in the header")
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    from armtrak_bench.errors import ArmtrakError
    from armtrak_bench.evaluation.results import check_input_dir, check_output_file, command_line_error

    try:
        check_input_dir(a.results, "results", "command line", "give a results folder (a store or a run/sweep folder)")
        if a.out:
            check_output_file(a.out, "--out", "command line", "give --out a markdown file path that you can write")
    except ArmtrakError as exc:
        return command_line_error(p.prog, exc)
    df = load_results(a.results)
    parts = [f"# {a.title or 'Leaderboard: ' + a.dataset}", ""]
    if a.command:
        parts += ["Runs: " + a.command, ""]
    args = list(argv if argv is not None else sys.argv[1:])
    parts += ["Table: `python -m armtrak_bench.commands.leaderboard_real " + shlex.join(str(x) for x in args) + "`", "",
        "Cells: median elbow / wrist error, cm (per row: median over its traces of each trace's median; "
        "`all`: pooled over every step of every trace). Bold: lowest elbow error of the row.", ""]
    for o in a.orientation:
        ests, rows = leaderboard(df, a.dataset, a.group, o, a.estimator, a.prior)
        d = df[(df["dataset"] == a.dataset) & (df["orientation"] == o)]
        versions = sorted(d["dataset_version"].unique())
        parts += [f"## orientation={o}" + (f", prior={a.prior}" if a.prior != "none" else ""), "", f"Dataset version(s): {', '.join(f'`{v}`' for v in versions)}", "",
                  markdown(ests, rows, a.group), ""]
    text = "\n".join(parts)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
