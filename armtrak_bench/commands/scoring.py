"""Probabilistic scores of estimators' posteriors on a dataset (docs/scoring.md).

Draws the calibration and spread-vs-error figures; ``--fit-temperature`` fits the smoother's
posterior_temperature on training users and checks it on held-out users; ``--overhead`` times the
cells with and without posteriors. The scores themselves: armtrak_bench/evaluation/scoring.py; the
runs and figures: armtrak_bench/reporting/scoring_report.py.
"""

from __future__ import annotations

from armtrak_bench.evaluation.scoring import fit_temperature
from armtrak_bench.reporting.scoring_report import cells_runs, figures, overhead


def main(argv=None) -> int:
    import argparse
    import json
    import time
    from pathlib import Path

    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.scoring", description=__doc__.split("\n")[0])
    p.add_argument("--dataset", required=True, help="conf/dataset/NAME.yaml")
    p.add_argument("--estimators", nargs="+",
                   default=["averaging", "particle_filter", "particle_filter_joint", "beam_search", "smoother"])
    p.add_argument("--orientation", default="oracle")
    p.add_argument("--knob", action="append", default=[], help="KEY=VALUE for every estimator, e.g. grid_spacing_cm=6")
    p.add_argument("--max-traces", type=int, default=None, help="an evenly spread subset of the traces")
    p.add_argument("--out", default="results/figures")
    p.add_argument("--fit-temperature", nargs="*", type=float, default=None,
                   help="smoother temperatures to try; train on the first half of the users, test on the rest")
    p.add_argument("--tag", default="", help="appended to the output file names")
    p.add_argument("--overhead", action="store_true",
                   help="time the default suite's cells with and without posteriors instead")
    a = p.parse_args(argv)
    if a.overhead:
        suite = ["double_integration", "averaging", "viterbi", "fixed_lag_viterbi", "beam_search",
                 "smoother", "particle_filter"]
        print(json.dumps(overhead(a.dataset, suite), indent=1))
        return 0
    knobs = {}
    for kv in a.knob:
        k, _, v = kv.partition("=")
        knobs[k] = json.loads(v)
    t0 = time.perf_counter()
    stem = f"{a.dataset}_{a.orientation}" + (f"_{a.tag}" if a.tag else "")
    if a.fit_temperature is not None:
        runs_by_t = {}
        for temp in a.fit_temperature:
            r = cells_runs(a.dataset, ["smoother"], {**knobs, "posterior_temperature": temp},
                            a.orientation, a.max_traces)
            runs_by_t[temp] = r["smoother"]
        users = [r.trace.meta.get("user") for r in next(iter(runs_by_t.values()))]
        uniq = sorted(set(users), key=str)
        train = set(uniq[: max(1, len(uniq) // 2)])
        result = fit_temperature(runs_by_t, users, train)
        best = result["best_temperature"]
        figures({f"smoother T=1": runs_by_t.get(1.0, runs_by_t[min(runs_by_t)]),
                 f"smoother T={best:g}": runs_by_t[best]}, f"{stem} (tempered)", a.out, stem + "_tempered")
        result["seconds"] = time.perf_counter() - t0
        (Path(a.out) / f"temperature_{stem}.json").write_text(json.dumps(result, indent=1, default=str))
        print(json.dumps(result, indent=1, default=str))
        return 0
    runs = cells_runs(a.dataset, a.estimators, knobs, a.orientation, a.max_traces)
    numbers = figures(runs, stem + (f", {a.max_traces} traces" if a.max_traces else ""), a.out, stem)
    numbers["_seconds"] = time.perf_counter() - t0
    numbers["_n_traces"] = len(next(iter(runs.values())))
    (Path(a.out) / f"scores_{stem}.json").write_text(json.dumps(numbers, indent=1))
    print(json.dumps(numbers, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
