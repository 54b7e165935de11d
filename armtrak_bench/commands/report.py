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
import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from armtrak_bench.errors import ArmtrakError, DataError
from armtrak_bench.paths import RESULTS_DIR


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
    (Path(args.out) / f"{args.name}_latency.md").write_text(latency_markdown(lat))
    print(latency_markdown(lat))
    print(f"wrote {len(paths) + 2} files under {args.out}")
    return 0


def latency_markdown(lat, metric: str = "wrist_median_cm") -> str:
    """Table 2 style: error, latency and compute time per configuration (* = Pareto front)."""
    lines = [f"| config | dataset | {metric} | latency_s | runtime_s | rtf | seeds | front |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    for r in lat.to_dict("records"):
        lines.append(f"| {r['config']} | {r['dataset']} | {r[metric]:.2f} | {r['latency_s']:.2f} | "
                     f"{r['runtime_s']:.2f} | {r['rtf']:.3g} | {r['n_seeds']} | {'*' if r['pareto'] else ''} |")
    return "\n".join(lines) + "\n"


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



# ---------------------------------------------------------------------------------------------
# The joblib speed-up (issue 6): 2 workers against the basic launcher on a 12-cell sweep

SPEEDUP_SPACINGS = (6, 7)
SPEEDUP_SEEDS = (0, 1, 2, 3, 4, 5)
SPEEDUP_FIXED = ("estimator=viterbi", "estimator.decoder=reference", "dataset.free_form_s=20",
                 "dataset.below_shoulder_s=20", "dataset.gestures=[circle]")
"""12 cells (2 spacings x 6 seeds) of the plain reference Viterbi on a shortened sim_quick: a few
seconds each, so that process start-up (measured in docs/experiments.md) does not
dominate. Seeds do not change a deterministic estimator's numbers, but each is its own cell."""


def speedup_sweep(spacings: Sequence[float] = SPEEDUP_SPACINGS, seeds: Sequence[int] = SPEEDUP_SEEDS) -> list[str]:
    return [*SPEEDUP_FIXED, "estimator.grid_spacing_cm=" + ",".join(str(s) for s in spacings),
            "seed=" + ",".join(str(s) for s in seeds)]


SPEEDUP_SWEEP = tuple(speedup_sweep())


_LAST_CPU: dict = {}


def _busy_cpu_s(psutil) -> float:
    """CPU seconds the whole machine has spent busy (all cores, every process) since boot."""
    t = psutil.cpu_times()
    return float(t.user + t.system + getattr(t, "nice", 0.0) + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0))


def _timed_sweep(launcher_args: Sequence[str], work: Path, sweep: Sequence[str] = SPEEDUP_SWEEP,
                 n_cells: int = 12) -> float:
    import subprocess
    import time

    cmd = [sys.executable, "-m", "armtrak_bench.commands.cli", "-m", *sweep, f"results_dir={work}/cells",
           f"hydra.sweep.dir={work}/sweep", "progress=false", *launcher_args]
    import resource

    import psutil

    busy0 = _busy_cpu_s(psutil)
    own0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    own1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    busy = _busy_cpu_s(psutil) - busy0
    own = (own1.ru_utime - own0.ru_utime) + (own1.ru_stime - own0.ru_stime)
    _LAST_CPU.update(own_cpu_s=own, other_cpu_s=max(0.0, busy - own), wall_s=elapsed)
    if proc.returncode != 0:
        raise DataError("speedup", "sweep", f"failed: {proc.stderr[-2000:]}", "run the command by hand to see why")
    n = len(list((work / "cells").glob("*.json")))
    if n != n_cells:
        raise DataError("speedup", "cells", f"{n} result files, expected {n_cells}", "check the sweep")
    return elapsed


def run_speedup(repeats: int = 3, out: Path = RESULTS_DIR / "figures" / "joblib_speedup.png", jobs: int = 2,
                spacings: Sequence[float] = SPEEDUP_SPACINGS, seeds: Sequence[int] = SPEEDUP_SEEDS) -> dict:
    """Wall time of the same 12-cell sweep under the basic launcher and joblib with ``jobs``
    workers, each in a fresh results store (nothing reused), interleaved (the order alternates
    between repeats) so that the machine's changing load hits both alike. One untimed warm-up
    run first fills the trace cache and the compiled-code caches. Writes the figure and a JSON."""
    import json
    import os
    import tempfile

    sweep, n_cells = speedup_sweep(spacings, seeds), len(spacings) * len(seeds)
    if n_cells < 12:
        raise DataError("speedup", "cells", f"{n_cells} cells", "use at least 12 cells (spacings x seeds)")
    launchers = {"basic": [], f"joblib x{jobs}": ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}"]}
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        _timed_sweep([], Path(tmp) / "warmup", sweep, n_cells)
        for r in range(repeats):
            order = list(launchers) if r % 2 == 0 else list(reversed(list(launchers)))
            for name in order:
                load = os.getloadavg()[0]
                wall = _timed_sweep(launchers[name], Path(tmp) / f"{name.replace(' ', '_')}-{r}", sweep, n_cells)
                cpu = dict(_LAST_CPU)
                # Cores left to this sweep: the machine's cores minus what other processes used.
                free = (os.cpu_count() or 1) - cpu["other_cpu_s"] / wall
                runs.append({"repeat": r, "launcher": name, "wall_s": wall, "loadavg_1min_before": load,
                             "own_cpu_s": cpu["own_cpu_s"], "other_cpu_s": cpu["other_cpu_s"],
                             "free_cores": free})
                print(f"repeat {r}: {name}: {wall:.1f} s wall, {cpu['own_cpu_s']:.1f} s own CPU, other "
                      f"processes {cpu['other_cpu_s'] / wall:.2f} cores (load {load:.1f})", flush=True)
    by = {(x["repeat"], x["launcher"]): x["wall_s"] for x in runs}
    ratios = [by[(r, "basic")] / by[(r, f"joblib x{jobs}")] for r in range(repeats)]
    summary = {"sweep": list(sweep), "cells": n_cells, "jobs": jobs, "cpu_count": os.cpu_count(),
               "runs": runs, "speedup_per_repeat": ratios, "speedup_median": float(np.median(ratios)),
               "speedup_min": float(min(ratios)), "speedup_max": float(max(ratios))}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1) + "\n")
    _speedup_figure(runs, ratios, out, jobs)
    print(f"speed-up of joblib x{jobs} over basic: median {summary['speedup_median']:.2f} "
          f"(range {summary['speedup_min']:.2f}-{summary['speedup_max']:.2f}) over {repeats} paired repeats; "
          f"wrote {out} and {out.with_suffix('.json')}")
    return summary


def _speedup_figure(runs: list[dict], ratios: list[float], out: Path, jobs: int) -> None:
    """Wall time per launcher and repeat; speed-up per paired repeat; cores the sweep used (own
    CPU / wall) beside the cores other processes took meanwhile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    f = pd.DataFrame(runs)
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(10, 3.0), gridspec_kw={"width_ratios": [1.4, 1, 1.4]})
    sns.stripplot(data=f, x="launcher", y="wall_s", hue="repeat", size=7, ax=a, jitter=False, palette="deep")
    a.set_ylabel("wall time of the 12-cell sweep (s)")
    a.set_ylim(bottom=0)
    a.legend(title="repeat", fontsize=7)
    b.bar(range(len(ratios)), ratios, color="C2")
    b.axhline(1.0, color="0.4", lw=0.8)
    b.axhline(float(jobs), color="0.4", lw=0.8, ls=":")
    b.set_xticks(range(len(ratios)))
    b.set_xlabel("repeat")
    b.set_ylabel(f"speed-up (basic / joblib x{jobs})")
    if "own_cpu_s" in f:
        g = f.assign(own_cores=f["own_cpu_s"] / f["wall_s"], other_cores=f["other_cpu_s"] / f["wall_s"])
        g = g.melt(id_vars=["launcher", "repeat"], value_vars=["own_cores", "other_cores"],
                   var_name="who", value_name="cores")
        sns.barplot(data=g, x="launcher", y="cores", hue="who", errorbar=("pi", 100), ax=c)
        c.axhline(float(os.cpu_count() or 2), color="0.4", lw=0.8, ls=":")
        c.set_ylabel("cores busy during the sweep")
        c.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)

if __name__ == "__main__":
    sys.exit(main())
