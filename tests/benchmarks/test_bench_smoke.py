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
