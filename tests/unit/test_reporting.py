"""Reporting: ablation tables (mean, bootstrap CI, missing cells), CDF pooling, the Pareto front,
and figures from a real tiny run (the recomputed trajectory must reproduce the stored metric)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from armtrak_bench.reporting import paper as R
from armtrak_bench.evaluation.metrics import error_quantiles
from armtrak_bench.evaluation.results import CellKey, frame_from_documents, make_document, write_json_atomic

SESSIONS = {"u01-free_form-r00": ("u01", "free_form", None), "u02-free_form-r00": ("u02", "free_form", None),
            "u01-gestures-circle-00": ("u01", "gestures", "circle"),
            "u02-gestures-circle-00": ("u02", "gestures", "circle")}


def fake_doc(estimator: str, values: dict[str, float], seed: int = 0, knobs: dict | None = None,
             dataset_version: str = "1.abc"):
    key = CellKey(estimator=estimator, knob_hash=str(hash(str(knobs))), dataset="sim_x",
                  dataset_version=dataset_version, orientation="oracle", orientation_hash="o", seed=seed)
    traces = []
    for tid, v in values.items():
        user, session, gesture = SESSIONS[tid]
        err = np.full(11, v if v == v else 0.0)
        traces.append({"trace_id": tid, "user": user, "session": session, "gesture": gesture, "n_steps": 11,
                       "metrics": {"wrist_median_cm": v, "elbow_median_cm": v},
                       "error_quantiles": {"q": [i / 20 for i in range(21)], "wrist_cm": error_quantiles(err),
                                           "elbow_cm": error_quantiles(err)},
                       "error_over_time": {"t_s": [2.5], "elbow_cm": [v], "wrist_cm": [v]}})
    aggs = [{"session": "all", "n_traces": len(traces), "metrics": {"wrist_median_cm": float(np.nanmedian(list(values.values()))),
                                                                   "latency_s": 0.0, "runtime_s": 1.0, "rtf": 0.1}}]
    return make_document(key, {}, traces, aggs, knobs=knobs or {}, env={})


VALUES_A = {"u01-free_form-r00": 10.0, "u02-free_form-r00": 14.0,
            "u01-gestures-circle-00": 6.0, "u02-gestures-circle-00": 8.0}
VALUES_B = {"u01-free_form-r00": 20.0, "u02-free_form-r00": 22.0,
            "u01-gestures-circle-00": 16.0, "u02-gestures-circle-00": 12.0}


def table(docs, **kw):
    return R.ablation_table(frame_from_documents(docs), R.TableSpec(**kw))


def row(tab, config, column):
    r = tab[(tab["config"] == config) & (tab["column"] == column)]
    assert len(r) == 1
    return r.iloc[0]


def test_mean_is_the_mean_over_traces_and_seeds():
    docs = [fake_doc("a", VALUES_A), fake_doc("a", {k: v + 2 for k, v in VALUES_A.items()}, seed=1),
            fake_doc("b", VALUES_B)]
    tab = table(docs)
    assert row(tab, "a", "free_form")["mean"] == pytest.approx(np.mean([10, 14, 12, 16]))
    assert row(tab, "a", "all")["mean"] == pytest.approx(np.mean(list(VALUES_A.values())) + 1)
    assert row(tab, "a", "all")["n"] == 8 and row(tab, "a", "all")["n_expected"] == 8
    assert row(tab, "b", "gestures")["mean"] == pytest.approx(14.0)
    assert bool(row(tab, "b", "gestures")["complete"])


def test_bootstrap_interval_matches_the_exact_bootstrap_distribution():
    # Three traces: the bootstrap distribution of the mean has 27 equally likely resamples, so
    # its 10% and 90% quantiles are known exactly (the atoms where the CDF crosses them).
    vals = np.array([3.0, 7.0, 20.0])
    exact = np.sort([np.mean(c) for c in itertools.product(vals, repeat=3)])
    cdf = np.arange(1, 28) / 27
    q10, q90 = exact[np.argmax(cdf >= 0.1)], exact[np.argmax(cdf >= 0.9)]
    assert not np.any(np.isclose(cdf, 0.1)) and not np.any(np.isclose(cdf, 0.9))  # no tie at the level
    lo, hi = R.bootstrap_ci(vals, np.random.default_rng(1), n_boot=40000, level=0.8)
    assert lo == pytest.approx(q10) and hi == pytest.approx(q90)


def test_bootstrap_is_reproducible_and_independent_of_table_content():
    docs = [fake_doc("a", VALUES_A), fake_doc("b", VALUES_B)]
    t1, t2 = table(docs), table(docs[:1])
    for col in ("free_form", "all"):
        assert row(t1, "a", col)["ci_lo"] == row(t2, "a", col)["ci_lo"]
        assert row(t1, "a", col)["ci_hi"] == row(t2, "a", col)["ci_hi"]
    assert table(docs).equals(t1)


def test_identical_seeds_do_not_narrow_the_interval():
    one = table([fake_doc("a", VALUES_A)])
    two = table([fake_doc("a", VALUES_A), fake_doc("a", VALUES_A, seed=1)])
    assert row(one, "a", "all")["ci_lo"] == row(two, "a", "all")["ci_lo"]
    assert row(one, "a", "all")["ci_hi"] == row(two, "a", "all")["ci_hi"]


def test_missing_trace_or_nan_is_shown_missing_never_averaged():
    partial = {k: v for k, v in VALUES_B.items() if k != "u02-free_form-r00"}
    with_nan = dict(VALUES_B, **{"u01-gestures-circle-00": float("nan")})
    tab = table([fake_doc("a", VALUES_A), fake_doc("b", partial), fake_doc("c", with_nan)])
    r = row(tab, "b", "free_form")
    assert not r["complete"] and np.isnan(r["mean"]) and (r["n"], r["n_expected"]) == (1, 2)
    assert not row(tab, "b", "all")["complete"]
    assert bool(row(tab, "b", "gestures")["complete"])
    assert not row(tab, "c", "gestures")["complete"] and bool(row(tab, "c", "free_form")["complete"])
    md = R.table_markdown(tab, "wrist_median_cm")
    assert "missing (1/2)" in md
    # A seed that lacks a trace another seed has makes the row incomplete too.
    tab2 = table([fake_doc("a", VALUES_A), fake_doc("a", partial, seed=1)])
    assert not row(tab2, "a", "free_form")["complete"] and row(tab2, "a", "free_form")["n"] == 3


def test_config_absent_from_a_dataset_is_missing():
    other = fake_doc("b", VALUES_B, dataset_version="1.other")
    tab = table([fake_doc("a", VALUES_A), other])
    cols = set(tab["column"])
    assert any(c.startswith("sim_x@") for c in cols)
    absent = tab[(tab["config"] == "a") & (tab["column"].str.contains("1.other"[-6:]))]
    assert len(absent) and not absent["complete"].any() and (absent["n"] == 0).all()


def test_labels_name_the_knobs_that_vary():
    docs = [fake_doc("viterbi", VALUES_A, knobs={"grid_spacing_cm": 4.0, "dt_s": 0.2}),
            fake_doc("viterbi", VALUES_B, knobs={"grid_spacing_cm": 6.0, "dt_s": 0.2}),
            fake_doc("averaging", VALUES_B, knobs={"grid_spacing_cm": 4.0})]
    tab = table(docs)
    assert set(tab["config"]) == {"viterbi (grid_spacing_cm=4)", "viterbi (grid_spacing_cm=6)", "averaging"}


def test_outputs_markdown_latex_csv(tmp_path):
    df = frame_from_documents([fake_doc("a_1", VALUES_A), fake_doc("b", VALUES_B)])
    paths = R.write_tables(df, tmp_path, "t", metrics=["wrist_median_cm"])
    md, csv, tex = (tmp_path / "t_wrist_median_cm.md").read_text(), (tmp_path / "t_wrist_median_cm.csv"), \
        (tmp_path / "t_wrist_median_cm.tex").read_text()
    assert len(paths) == 3 and "| a_1 | 12.00 [" in md
    assert r"a\_1 & 12.00\,[" in tex and r"\begin{tabular}" in tex and tex.count(r"\\") >= 3
    import pandas as pd

    back = pd.read_csv(csv)
    assert {"config", "column", "mean", "ci_lo", "ci_hi", "n", "n_expected", "complete"} <= set(back.columns)
    assert md.index("free_form") < md.index("gestures") < md.index("| all |") if "| all |" in md else True


def test_pooled_cdf_is_exact_at_stored_quantiles_and_weights_by_steps():
    rng = np.random.default_rng(0)
    e1, e2 = rng.gamma(2.0, 5.0, 400), rng.gamma(2.0, 10.0, 100)
    tr = lambda e: {"n_steps": len(e), "error_quantiles": {"q": [i / 20 for i in range(21)],
                                                            "wrist_cm": error_quantiles(e)}}
    q = np.quantile(e1, np.linspace(0, 1, 21))
    assert np.allclose(R.pooled_cdf([tr(e1)], "wrist", q[1:-1]), np.linspace(0, 1, 21)[1:-1])
    grid = np.linspace(0, 80, 81)
    pooled = R.pooled_cdf([tr(e1), tr(e2)], "wrist", grid)
    empirical = np.searchsorted(np.sort(np.concatenate([e1, e2])), grid, side="right") / 500
    assert np.max(np.abs(pooled - empirical)) < 0.05 + 1e-9  # quantile grid of 1/20
    assert np.all(np.diff(pooled) >= -1e-12)


def test_pareto_mask_against_brute_force():
    rng = np.random.default_rng(3)
    lat, err = rng.integers(0, 6, 40).astype(float), rng.integers(0, 6, 40).astype(float)
    mask = R.pareto_mask(lat, err)
    for i in range(40):
        dominated = any(lat[j] <= lat[i] and err[j] <= err[i] and (lat[j], err[j]) != (lat[i], err[i])
                        for j in range(40))
        assert mask[i] == (not dominated)


# ---------------------------------------------------------------------------------------------
# Figures from a real tiny run


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from armtrak_bench.evaluation.leaderboard import build_estimator, Entry
    from armtrak_bench.datasets.simulated import SimulatedDataset
    from armtrak_bench.orientation.sources import OracleOrientation
    from armtrak_bench.evaluation.runner import Cell, run_cells

    store = tmp_path_factory.mktemp("store")
    ds_cfg = {"_target_": "armtrak_bench.datasets.simulated.SimulatedDataset", "name": "sim_rep", "n_users": 2,
              "sessions": ["free_form", "gestures"], "free_form_s": 8.0, "gestures": ["circle", "eating"], "seed": 1}
    ds = SimulatedDataset(**{k: v for k, v in ds_cfg.items() if k != "_target_"})
    cells = []
    for name, knobs in (("averaging", {"grid_spacing_cm": 12.0}), ("double_integration", {}),
                        ("fixed_lag_viterbi", {"grid_spacing_cm": 12.0, "lag_steps": 2})):
        est = build_estimator(Entry(name, name, knobs))
        cfg = {"estimator": {"_target_": f"{type(est).__module__}.{type(est).__qualname__}", **est.knobs()},
               "dataset": ds_cfg, "orientation": {"_target_": "armtrak_bench.orientation.sources.OracleOrientation"},
               "faults": "none"}
        for seed in (0, 1):
            cells.append(Cell(name, est, "sim_rep", ds, OracleOrientation(), seed=seed, config=cfg))
    run_cells(cells, store_dir=store, progress=False, memory="none")
    return store


def test_figures_are_written(tiny_run, tmp_path):
    docs = R.load_documents(tiny_run)
    # Trajectories (Fig. 15) are checked on their own below: they recompute traces.
    made = R.write_report_figures(docs, tmp_path, prefix="x_", skip_trajectories=True)
    assert set(made) == {"error_cdf_wrist", "error_cdf_elbow", "per_user", "per_gesture", "error_over_time",
                         "pareto", "double_integration"}
    for p in made.values():
        assert p.stat().st_size > 5000 and p.read_bytes()[:4] == b"\x89PNG"


def test_recomputed_trajectory_reproduces_the_stored_metric(tiny_run, tmp_path):
    docs = [d for d in R.load_documents(tiny_run) if d["key"]["estimator"] != "double_integration"
            and d["key"]["seed"] == 1]
    _, checks = R.fig_trajectories(docs, tmp_path / "t.png", trace_id="u02-free_form-r00")
    assert len(checks) == 2
    for c in checks:
        assert c["recomputed_wrist_median_cm"] == pytest.approx(c["stored_wrist_median_cm"], rel=1e-12, abs=1e-12)


def test_report_cli_tables(tiny_run, tmp_path, capsys):
    from armtrak_bench.commands.report import main

    assert main(["tables", str(tiny_run), "--out", str(tmp_path), "--name", "tiny", "--n-boot", "200"]) == 0
    out = capsys.readouterr().out
    assert "fixed_lag_viterbi" in out and "missing" not in out
    assert (tmp_path / "tiny_wrist_median_cm.tex").is_file() and (tmp_path / "tiny_latency.md").is_file()
    assert main(["tables", str(tmp_path / "nope")]) == 2
