"""The benchmark command runs end to end on a tiny configuration and writes its files.

It checks what the benchmark reports, not how fast anything is (speed is never asserted in
tests): the fast and reference decoders agree on the benchmark's own problem, and every table
has its columns."""

from __future__ import annotations

import json
from dataclasses import replace

from armtrak_bench.reporting.bench import QUICK, run


def test_quick_bench_sections_run_and_write_results(tmp_path):
    cfg = replace(QUICK, duration_s=6.0, spacings=(8.0,), ratio_duration_s=6.0, ratio_spacing=8.0,
                  lag_spacings=(8.0,), lag_duration_s=6.0, beam_spacing=8.0, beam_widths=(5, 50), repeats=2)
    report = run(cfg, ["viterbi", "ratio", "fixed_lag", "beam"], tmp_path)
    assert report["sections"]["ratio"][0]["same_path"] and report["sections"]["ratio"][0]["same_score"]
    for name in ("viterbi", "ratio", "fixed_lag", "beam"):
        assert (tmp_path / f"{name}.csv").read_text().count("\n") >= 2
    row = report["sections"]["viterbi"][0]
    assert row["transitions"] > 0 and row["median_wrist_cm"] > 0
    # the unpruned baseline and the 2-thread decode ran on the same problem, same answer
    assert row["same_path_and_score_unpruned_2_threads"] is True
    assert row["unpruned_cpu_s"] > 0 and row["wall_s_2_threads"] > 0
    lag = report["sections"]["fixed_lag"][0]
    assert lag["same_path_2_threads"] is True and lag["wall_ms_p99_2_threads"] > 0
    assert json.loads((tmp_path / "bench.json").read_text())["sections"].keys() >= {"viterbi", "beam"}


def test_the_targets_table_compares_each_figure_with_its_target_the_way_the_issue_states_it():
    from armtrak_bench.reporting.bench import targets, targets_markdown

    report = {"sections": {
        "viterbi": [dict(spacing_cm=2.0, cpu_s=5.0, unpruned_over_pruned=2.9, speedup_2_threads=1.8),
                    dict(spacing_cm=4.0, cpu_s=0.3, unpruned_over_pruned=2.0, speedup_2_threads=1.0)],
        "cold": [dict(estimator="default suite", parallel_wall_s=19.0, cold_wall_s=30.0)]}}
    rows = {(r["target"].split(",")[0].split(" (")[0], r["spacing_cm"]): r for r in targets(report)}
    assert rows[("exact Viterbi", 2.0)]["met"] is True      # 5 s <= 6 s
    assert rows[("exact Viterbi", 4.0)]["met"] is False     # 0.3 s > 0.25 s
    assert rows[("exact Viterbi over the unpruned kernel", 2.0)]["met"] is False  # 2.9 < 3
    assert rows[("exact Viterbi over the unpruned kernel", 4.0)]["met"] is True   # 2.0 >= 2
    assert rows[("Viterbi on 2 threads over 1", 2.0)]["met"] is True
    cold = {r["target"]: r["met"] for r in targets(report) if r["target"].startswith("cold")}
    assert cold == {"cold start of the default suite, parallel warm-up (wall s)": True,  # 19 s
                    "cold start of the default suite, serial (wall s)": False}            # 30 s
    fixed = [r for r in targets(report) if r["target"].startswith("fixed-lag")]
    assert fixed and all(r["measured"] is None and r["met"] is None for r in fixed)  # not run
    text = targets_markdown(targets(report))
    assert "| 5 s | <= 6 s | **met** |" in text and "not run" in text and ">= 1.7 x" in text
