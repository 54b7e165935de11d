"""The joblib speed-up (issue 6): 2 workers against the basic launcher on a 12-cell sweep, each
sweep run as ``python -m armtrak_bench.commands.cli -m ...`` (``armtrak-bench-report speedup``;
docs/experiments.md)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from armtrak_bench.errors import DataError
from armtrak_bench.paths import RESULTS_DIR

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
