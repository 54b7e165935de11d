"""The sensor-pipeline ablation's command: ``python -m armtrak_bench.commands.ablation`` (what it
measures and its options: armtrak_bench/reporting/ablation.py, docs/sensor_pipeline.md)."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path
from typing import Sequence

from armtrak_bench import registry
from armtrak_bench.errors import ArmtrakError, ConfigError
from armtrak_bench.orientation.sources import EstimatedOrientation
from armtrak_bench.paths import CONF_DIR, RESULTS_DIR
from armtrak_bench.reporting import ablation
from armtrak_bench.reporting.ablation import (ARMS, arms, fused_sources, markdown_table, orientation_table,
                                             pf_speed, pivot_arms, run_cells, select_traces, truth_orientation_table)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.ablation", description=ablation.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default="sim_quick", help="conf/dataset/NAME.yaml")
    ap.add_argument("--orientation", default="ekf", help="the estimated source, conf/orientation/NAME.yaml")
    ap.add_argument("--compare-orientations", nargs="*", default=None,
                    help="extra estimated sources for the orientation table (default: all but oracle)")
    ap.add_argument("--estimators", nargs="+", default=["averaging", "viterbi", "particle_filter"],
                    help="conf/estimator names")
    ap.add_argument("--sessions", nargs="*", default=None, help="subset: only these sessions")
    ap.add_argument("--max-per-session", type=int, default=None,
                    help="subset: at most N traces per user and session")
    ap.add_argument("--max-repetition", type=int, default=None,
                    help="subset: only repetitions r00..r(K-1) of each (user, session, gesture)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--priors", action="store_true",
                    help="also run averaging with leave-one-user-out priors (oracle and est+fdm arms)")
    ap.add_argument("--skip-estimators", action="store_true", help="only the orientation table")
    ap.add_argument("--pf-benchmark", action="store_true",
                    help="only the particle-filter throughput benchmark on the dataset's first trace")
    ap.add_argument("--fused-kinds", nargs="*", default=None,
                    help="also run orientation=fused on the dataset generated with each fused kind "
                         "(rotation_vector, game_rotation_vector; simulated datasets)")
    ap.add_argument("--truth-table", nargs="*", default=None, metavar="TRUTH",
                    help="only compare truth-orientation constructions of a skeleton dataset "
                         "(default: skeleton gyro_anchored)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="dataset_set",
                    help="dataset knob overrides, e.g. subjects=[1] (values parsed as YAML)")
    ap.add_argument("--out", default=None, help="markdown file (default results/tables/ablation_<dataset>.md)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    command = "python -m armtrak_bench.commands.ablation " + " ".join(argv if argv is not None else sys.argv[1:])
    try:
        if args.out:  # checked before the minutes of work, not when writing the table
            from armtrak_bench.evaluation.results import check_output_file

            check_output_file(args.out, "--out", "command line", "give --out a markdown file path that you can write")
        import yaml

        sets = {}
        for item in args.dataset_set:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise ConfigError("ablation", "--set", f"{item!r} is not KEY=VALUE", "write e.g. --set subjects=[1]")
            sets[key] = yaml.safe_load(value)
        if args.truth_table is not None:
            modes = args.truth_table or ["skeleton", "gyro_anchored"]
            variants = {m: select_traces(registry.build("dataset", args.dataset, {**sets, "truth_orientation": m}),
                                         args.sessions, args.max_per_session, args.max_repetition)
                        for m in modes}
            summary, _ = truth_orientation_table(variants)
            first = next(iter(variants.values()))
            parts = [f"# Truth orientation: {args.dataset}\n",
                     f"Command: `{command}`  \nDataset version ({modes[0]}): `{first.version}`, "
                     f"{len(first.trace_ids())} traces.\n", markdown_table(summary)]
            out = Path(args.out) if args.out else RESULTS_DIR / "tables" / f"truth_orientation_{args.dataset}.md"
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("\n".join(parts))
            print("\n".join(parts))
            print(f"written: {out}")
            return 0
        dataset = select_traces(registry.build("dataset", args.dataset, sets), args.sessions,
                                args.max_per_session, args.max_repetition)
        if args.pf_benchmark:
            trace = dataset.load(dataset.trace_ids()[0])
            res = pf_speed(trace)
            print(f"trace {trace.trace_id} ({trace.duration:.0f} s):")
            print(markdown_table([res]))
            return 0
        estimated = registry.build("orientation", args.orientation)
        if not isinstance(estimated, EstimatedOrientation):
            raise ConfigError("ablation", "orientation", f"'{args.orientation}' is not an estimated source",
                              "choose e.g. ekf, madgwick, a3, complementary")
        names = args.compare_orientations
        if names is None:  # fused needs a dataset with a fused stream: only with --fused-kinds
            names = sorted(p.stem for p in (CONF_DIR / "orientation").glob("*.yaml")
                           if p.stem not in ("oracle", "fused"))
        compare = {}
        for n in names:
            src = registry.build("orientation", n)
            compare[f"{n}+oracle_facing"] = dataclasses.replace(src, facing="oracle")
            compare[f"{n}+fdm"] = dataclasses.replace(src, facing="fdm")
        kinds = args.fused_kinds or []
        fused = registry.build("orientation", "fused") if kinds else None
        by_kind = {k: select_traces(registry.build("dataset", args.dataset, {**sets, "fused.kind": k}),
                                    args.sessions, args.max_per_session, args.max_repetition) for k in kinds}
        table = orientation_table(dataset, compare)
        for k, ds_k in by_kind.items():
            table += orientation_table(ds_k, fused_sources(fused, k))
        parts = [f"# Sensor-pipeline ablation: {args.dataset}\n",
                 f"Command: `{command}`  \nDataset version: `{dataset.version}`, "
                 f"{len(dataset.trace_ids())} traces, seed {args.seed}.\n",
                 *[f"With fused stream {k}: `{ds_k.version}`.\n" for k, ds_k in by_kind.items()],
                 "## Orientation (OEM) and facing (FDM) errors per trace\n",
                 "Errors in degrees against ground truth; medians over traces of each trace's median.\n",
                 markdown_table(table)]
        if not args.skip_estimators:
            rows = run_cells(args.dataset, dataset, args.estimators, arms(estimated), args.seed)
            parts.append(f"## Estimators under the three arms (estimated source: {args.orientation})\n")
            for session in sorted({r["session"] for r in rows}):
                parts.append(f"### Elbow median error, cm, session {session}\n")
                parts.append(markdown_table(pivot_arms(rows, session, "elbow_median_cm"), ["estimator", *ARMS]))
                parts.append(f"### Wrist median error, cm, session {session}\n")
                parts.append(markdown_table(pivot_arms(rows, session, "wrist_median_cm"), ["estimator", *ARMS]))
            for k, ds_k in by_kind.items():
                rows_k = run_cells(f"{args.dataset}+fused_{k}", ds_k, args.estimators,
                                   arms(fused, oracle_facing=k == "rotation_vector"), args.seed)
                parts.append(f"## Estimators under the arms (estimated source: fused, kind {k})\n")
                for session in sorted({r["session"] for r in rows_k}):
                    parts.append(f"### Elbow median error, cm, session {session}, fused {k}\n")
                    parts.append(markdown_table(pivot_arms(rows_k, session, "elbow_median_cm"),
                                                ["estimator", *ARMS]))
            if args.priors:
                sub = {k: v for k, v in arms(estimated).items() if k in ("oracle", "est+fdm")}
                prior_rows = (run_cells(args.dataset, dataset, ["averaging"], sub, args.seed, "none")
                              + run_cells(args.dataset, dataset, ["averaging"], sub, args.seed,
                                          "leave_one_user_out"))
                parts.append("## Posture priors (leave one user out) with averaging\n")
                parts.append(markdown_table(prior_rows, ["estimator", "arm", "prior", "session", "traces",
                                                         "elbow_median_cm", "wrist_median_cm"]))
        out = Path(args.out) if args.out else RESULTS_DIR / "tables" / f"ablation_{args.dataset}.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(parts))
        print("\n".join(parts))
        print(f"written: {out}")
    except ArmtrakError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
