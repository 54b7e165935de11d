"""The command line of ``armtrak_bench.reporting.soft_sweep`` (whose docstring is the help).

    python -m armtrak_bench.commands.soft_sweep --help
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Sequence

from armtrak_bench.reporting.soft_sweep import markdown, paired_bootstrap, run, summary_table
import armtrak_bench.reporting.soft_sweep as _lib


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.soft_sweep", description=_lib.__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True,
                   help="a dataset config name, or stored sweeps (.json, more as positional "
                        "arguments) to summarise")
    p.add_argument("more", nargs="*", help="further stored sweeps to summarise")
    p.add_argument("--orientation", default="oracle")
    p.add_argument("--estimators", nargs="+", default=["averaging", "viterbi", "smoother"])
    p.add_argument("--settings", nargs="+", default=["hard", "t15", "t25", "w3", "w6", "w10", "w15"])
    p.add_argument("--train", nargs="+", default=[], help="training users (the rest are held out)")
    p.add_argument("--max-per-user", type=int, default=None)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="markdown table (and a .json beside it)")
    p.add_argument("--compare", nargs=3, metavar=("ESTIMATOR", "A", "B"), default=None,
                   help="with a stored sweep (.json): held-out median of B minus A, paired "
                        "bootstrap over the held-out traces")
    a = p.parse_args(argv)
    if a.dataset.endswith(".json") and a.compare:  # --compare ESTIMATOR A B on a stored sweep
        rows = json.loads(Path(a.dataset).read_text())
        for joint in ("elbow", "wrist"):
            print(json.dumps(paired_bootstrap(rows, *a.compare, joint=joint)))
        return 0
    if a.dataset.endswith(".json"):  # summarise stored sweeps: --dataset A.json B.json ...
        print(summary_table({Path(f).stem.removeprefix("soft_clouds_"): json.loads(Path(f).read_text())
                             for f in [a.dataset, *a.more]}))
        return 0
    overrides = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        overrides[k] = json.loads(v)
    rows = run(a.dataset, a.orientation, a.estimators, a.settings, a.train, a.max_per_user, overrides)
    table = markdown(rows)
    print(table)
    if a.out:
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(table)
        out.with_suffix(".json").write_text(json.dumps(rows, separators=(",", ":")) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
