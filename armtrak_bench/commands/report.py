"""``armtrak-bench-report``: tables, figures, the paper report and the leaderboard.

    armtrak-bench-report tables  RESULTS_DIR [--name NAME] [--metric M ...] [--out results/tables]
    armtrak-bench-report figures RESULTS_DIR [--name NAME] [--out results/figures] [--trace ID]
    armtrak-bench-report paper   RESULTS_DIR [--out results/paper] [--runtime-note TEXT]
    armtrak-bench-report leaderboard [--update] [--csv results/leaderboard.csv] [--markdown]
    armtrak-bench-report speedup [--repeats 3] [--out results/figures/joblib_speedup.png]

(also ``python -m armtrak_bench.commands.report ...``). RESULTS_DIR is a store (``results_dir``) or a
run/sweep directory: every result file below it is read, each cell once. See docs/experiments.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from armtrak_bench.errors import ArmtrakError, DataError
from armtrak_bench.paths import RESULTS_DIR
from armtrak_bench.reporting.speedup import SPEEDUP_SEEDS, SPEEDUP_SPACINGS, run_speedup


def _docs(path: Path, datasets: Sequence[str] | None, estimators: Sequence[str] | None):
    from armtrak_bench.reporting import paper as R

    if not Path(path).exists():
        raise DataError(str(path), "results directory", "does not exist", "give a results_dir or sweep dir")
    docs = R._select(R.load_documents(path), datasets, estimators)
    if not docs:
        raise DataError(str(path), "result files", "none found (after the filters)",
                        "run a sweep first, or check --dataset/--estimator")
    return docs


def cmd_tables(args) -> int:
    from armtrak_bench.reporting import paper as R

    docs = _docs(args.results, args.dataset, args.estimator)
    df = R.documents_frame(docs)
    spec = R.TableSpec(n_boot=args.n_boot, seed=args.seed)
    paths = R.write_tables(df, args.out, args.name, metrics=args.metric, spec=spec)
    for p in paths:
        if p.suffix == ".md":
            print(f"## {p.name}\n\n{p.read_text()}")
    lat = R.latency_table(df)
    lat_path = Path(args.out) / f"{args.name}_latency.csv"
    lat.to_csv(lat_path, index=False)
    (Path(args.out) / f"{args.name}_latency.md").write_text(R.latency_markdown(lat))
    print(R.latency_markdown(lat))
    print(f"wrote {len(paths) + 2} files under {args.out}")
    return 0


def cmd_figures(args) -> int:
    from armtrak_bench.reporting import paper as R

    docs = _docs(args.results, args.dataset, args.estimator)
    made = R.write_report_figures(docs, args.out, prefix=f"{args.name}_" if args.name else "",
                                  trace_id=args.trace, skip_trajectories=args.no_trajectories)
    for name, p in made.items():
        print(f"{name}: {p}")
    return 0


def cmd_paper(args) -> int:
    from armtrak_bench.reporting.paper import write_paper_report

    docs = _docs(args.results, None, None)
    notes = Path(args.notes).read_text() if args.notes else ""
    path = write_paper_report(docs, Path(args.out), runtime_note=args.runtime_note, notes=notes)
    print(f"wrote {path}")
    return 0


def cmd_leaderboard(args) -> int:
    from armtrak_bench.commands import leaderboard

    argv = ["--csv", str(args.csv)] + (["--update"] if args.update else []) + (["--markdown"] if args.markdown else [])
    return leaderboard.main(argv)


def cmd_speedup(args) -> int:
    run_speedup(repeats=args.repeats, out=Path(args.out), jobs=args.jobs,
                spacings=[float(x) for x in args.spacings.split(",")], seeds=[int(x) for x in args.seeds.split(",")])
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="armtrak-bench-report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    for name, fn, help_ in (("tables", cmd_tables, "ablation tables (md, csv, tex) and Table 2"),
                            ("figures", cmd_figures, "seaborn figures (PNG)")):
        s = sub.add_parser(name, help=help_)
        s.add_argument("results", type=Path, help="results directory (store or sweep dir)")
        s.add_argument("--name", default="ablation", help="file name prefix (default ablation)")
        s.add_argument("--dataset", nargs="*", help="only these dataset names")
        s.add_argument("--estimator", nargs="*", help="only these estimator names")
        s.set_defaults(func=fn)
        if name == "tables":
            s.add_argument("--metric", nargs="+", default=["wrist_median_cm", "elbow_median_cm"])
            s.add_argument("--n-boot", type=int, default=2000)
            s.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
            s.add_argument("--out", type=Path, default=RESULTS_DIR / "tables")
        else:
            s.add_argument("--out", type=Path, default=RESULTS_DIR / "figures")
            s.add_argument("--trace", default=None, help="trace id of the trajectory figure")
            s.add_argument("--no-trajectories", action="store_true",
                           help="skip Fig. 15 (it recomputes one trace per cell)")
    s = sub.add_parser("paper", help="the paper-reproduction report (markdown + figures)")
    s.add_argument("results", type=Path)
    s.add_argument("--out", type=Path, default=RESULTS_DIR / "paper")
    s.add_argument("--runtime-note", default="", help="a sentence on how long the run took")
    s.add_argument("--notes", default="", help="a markdown file of notes on the differences")
    s.set_defaults(func=cmd_paper)
    s = sub.add_parser("leaderboard", help="check or --update results/leaderboard.csv")
    s.add_argument("--update", action="store_true")
    s.add_argument("--markdown", action="store_true")
    s.add_argument("--csv", type=Path, default=RESULTS_DIR / "leaderboard.csv")
    s.set_defaults(func=cmd_leaderboard)
    s = sub.add_parser("speedup", help="measure joblib (2 workers) against the basic launcher")
    s.add_argument("--repeats", type=int, default=3)
    s.add_argument("--jobs", type=int, default=2)
    s.add_argument("--spacings", default=",".join(map(str, SPEEDUP_SPACINGS)), help="grid spacings, cm")
    s.add_argument("--seeds", default=",".join(map(str, SPEEDUP_SEEDS)))
    s.add_argument("--out", type=Path, default=RESULTS_DIR / "figures" / "joblib_speedup.png")
    s.set_defaults(func=cmd_speedup)
    return p


def check_paths(args) -> None:
    """Every path option of the command, before any work: a results folder that is missing or a
    file, an output below a file or unwritable, a notes file that is a folder."""
    from armtrak_bench.evaluation.results import check_input_dir, check_input_file, check_output_dir, check_output_file

    cmd = args.command
    if cmd in ("tables", "figures", "paper"):
        check_input_dir(args.results, "RESULTS_DIR", "command line",
                        "give a results folder: a store (results_dir) or a run/sweep folder")
        check_output_dir(args.out, "--out", "command line", "give --out a folder that you can write")
    if cmd == "paper" and args.notes:
        check_input_file(args.notes, "--notes", "command line", "give --notes a markdown file")
    if cmd == "leaderboard":
        if args.update:
            check_output_file(args.csv, "--csv", "command line", "give --csv a file path that you can write")
        else:
            check_input_file(args.csv, "--csv", "command line",
                             "give --csv the leaderboard file, or create it with --update")
    if cmd == "speedup":
        check_output_file(args.out, "--out", "command line", "give --out a PNG file path that you can write")


def main(argv: Sequence[str] | None = None) -> int:
    from armtrak_bench.evaluation.results import command_line_error

    args = parser().parse_args(argv)
    try:
        check_paths(args)
        return int(args.func(args) or 0)
    except ArmtrakError as exc:
        return command_line_error("armtrak-bench-report", exc)
    except OSError as exc:  # a write that failed after the checks (disk full, removed folder)
        return command_line_error("armtrak-bench-report", DataError(
            str(exc.filename or "output"), "file", f"cannot be written or read ({exc.strerror or exc})",
            "check the folder and run again"))


if __name__ == "__main__":
    sys.exit(main())
