"""Ablation tables and paper figures from a results directory (plots and tables live here).

Everything reads the result files of the store (``results.load_results`` for the tidy frame,
``results.load_result`` for the per-trace CDFs and error-over-time curves) and never reruns a
cell, except :func:`recompute_trace`, which rebuilds one trace's per-step estimates for the
wrist-trajectory figure (the result files store metrics, not estimates).

Tables
------
:func:`ablation_table` gives, per row (a *configuration*: estimator name plus every knob,
orientation source or prior mode that differs between the cells in the frame) and column (a
session of a dataset, and ``all``), the mean of a per-trace metric over every (seed, trace) unit
with a percentile-bootstrap confidence interval that resamples traces (each trace keeps all
its seeds: the seeds of a trace are not independent draws). The bootstrap generator of each table cell is
``default_rng([seed, stable hash of (row, column)])``: the same numbers whatever the table's
order or content.

A table cell is *complete* only when the configuration has a finite value for every trace that
any configuration has in that column, for every seed it ran; otherwise it is shown as
``missing (k/n)`` and no mean is given: a mean over fewer traces is not comparable, since the
traces differ in difficulty.

Figures (seaborn, PNG): error CDFs (paper Fig. 10 and 14), per-user and per-gesture errors
(Fig. 11, 12), error over time (Fig. 13), the accuracy/latency front with compute time (Fig. 14,
Table 2), double-integration divergence (Fig. 2) and wrist trajectories against truth (Fig. 15).
The cloud-size CDF (Fig. 5) is made by ``python -m armtrak_bench.commands.clouds``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.evaluation.metrics import check_metric_names
from armtrak_bench.evaluation.results import load_result, result_files
from armtrak_bench.hashing import stable_hash

ERROR_METRICS = check_metric_names(("elbow_median_cm", "wrist_median_cm", "elbow_p90_cm", "wrist_p90_cm",
                                    "elbow_mean_cm", "wrist_mean_cm"), "paper.ERROR_METRICS")
"""The per-trace error metrics of the paper's tables (names of metrics.METRICS)."""
MISSING = "missing"


# ---------------------------------------------------------------------------------------------
# Labels


def _fmt_value(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def cell_labels(df) -> dict[str, str]:
    """cell_id -> configuration label: the estimator name plus what differs between cells.

    A knob is named in the label when it takes more than one value among the cells of the same
    estimator name; the orientation source and the prior mode when they vary in the frame.
    Seeds never enter the label (they are pooled).
    """
    import pandas as pd

    if df.empty:
        return {}
    knob_cols = [c for c in df.columns if c.startswith("knob.")]
    cells = df.drop_duplicates("cell_id")[["cell_id", "estimator", "orientation", "prior", *knob_cols]]
    vary_orient = cells["orientation"].nunique() > 1
    vary_prior = cells["prior"].nunique() > 1
    labels = {}
    for est, group in cells.groupby("estimator", sort=False):
        varying = [c for c in knob_cols
                   if group[c].map(lambda v: None if pd.isna(v) else repr(v)).nunique(dropna=False) > 1]
        for _, row in group.iterrows():
            parts = [f"{c[5:]}={_fmt_value(row[c])}" for c in varying if not pd.isna(row[c])]
            if vary_orient:
                parts.append(f"orientation={row['orientation']}")
            if vary_prior:
                parts.append(f"prior={row['prior']}")
            labels[row["cell_id"]] = str(est) + (f" ({', '.join(parts)})" if parts else "")
    return labels


def dataset_labels(df) -> dict[tuple[str, str], str]:
    """(dataset, dataset_version) -> label; the version is shown only where a name has several."""
    pairs = df[["dataset", "dataset_version"]].drop_duplicates()
    counts = pairs["dataset"].value_counts()
    return {(d, v): (d if counts[d] == 1 else f"{d}@{str(v)[-6:]}")
            for d, v in pairs.itertuples(index=False)}


def with_labels(df):
    """The tidy frame with ``config`` and ``dataset_label`` columns."""
    df = df.copy()
    labels = cell_labels(df)
    ds = dataset_labels(df)
    df["config"] = df["cell_id"].map(labels)
    df["dataset_label"] = [ds[(d, v)] for d, v in zip(df["dataset"], df["dataset_version"])]
    return df


# ---------------------------------------------------------------------------------------------
# Bootstrap and the ablation table


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000,
                 level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the mean of values (resampling the units)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), float(v[0])
    means = v[rng.integers(0, v.size, size=(n_boot, v.size))].mean(axis=1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """What an ablation table shows."""

    metric: str = "wrist_median_cm"
    """A per-trace metric of the result files (metrics.METRICS), e.g. elbow_median_cm."""
    n_boot: int = 2000
    """Bootstrap resamples of the (seed, trace) units."""
    level: float = 0.95
    """Confidence level of the interval."""
    seed: int = 0
    """Seed of the bootstrap generators (fixed: tables are reproducible)."""
    all_column: bool = True
    """Add a column pooling every session of each dataset."""

    def __post_init__(self):
        if not isinstance(self.n_boot, int) or self.n_boot < 10:
            raise ConfigError("TableSpec", "n_boot", f"{self.n_boot!r} is too small", "use n_boot >= 10 (e.g. 2000)")
        if not 0.0 < float(self.level) < 1.0:
            raise ConfigError("TableSpec", "level", f"{self.level!r} is not in (0, 1)", "use e.g. 0.95")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("TableSpec", "seed", f"{self.seed!r} is not an integer >= 0", "use seed=0")


def ablation_table(df, spec: TableSpec = TableSpec()):
    """Long table: config, column, mean, ci_lo, ci_hi, n, n_expected, complete.

    ``df`` is the tidy frame of ``results.load_results``. ``n`` counts (seed, trace) units. The
    mean is over traces of each trace's mean over seeds (with every seed present, the mean over
    all units); the interval resamples traces.
    """
    import pandas as pd

    cols = ["config", "column", "dataset", "session", "mean", "ci_lo", "ci_hi", "n", "n_expected", "complete"]
    if df.empty:
        return pd.DataFrame(columns=cols)
    t = df[(df["level"] == "trace") & (df["metric"] == spec.metric)]
    if t.empty:
        known = sorted(df.loc[df["level"] == "trace", "metric"].unique())
        raise ConfigError("ablation table", "metric", f"{spec.metric!r} is in no result file",
                          f"choose one of: {', '.join(known)}")
    t = with_labels(t)
    multi_ds = t["dataset_label"].nunique() > 1
    parts = [t.assign(col_session=t["session"].astype(str))]
    if spec.all_column:
        parts.append(t.assign(col_session="all"))
    t = pd.concat(parts, ignore_index=True)
    rows = []
    for (ds, sess), g in t.groupby(["dataset_label", "col_session"], sort=False):
        expected_traces = set(g["trace_id"])
        column = f"{ds} / {sess}" if multi_ds else sess
        for config, h in g.groupby("config", sort=False):
            seeds = sorted(set(h["seed"]))
            finite = h[np.isfinite(h["value"].to_numpy(dtype=float))]
            have = set(zip(finite["seed"], finite["trace_id"]))
            need = {(s, tr) for s in seeds for tr in expected_traces}
            complete = need <= have
            values = finite[[(s, tr) in need for s, tr in zip(finite["seed"], finite["trace_id"])]]
            # The bootstrap resamples traces, each with all its seeds (a cluster bootstrap): the
            # seeds of one trace are not independent draws (a deterministic estimator gives the
            # same value for every seed), so resampling (seed, trace) pairs would be too narrow.
            values = (values.drop_duplicates(["seed", "trace_id"]).groupby("trace_id")["value"]
                      .mean().to_numpy(dtype=float))
            if complete:
                rng = np.random.default_rng([spec.seed, int(stable_hash([config, column]), 16)])
                lo, hi = bootstrap_ci(values, rng, spec.n_boot, spec.level)
                mean = float(values.mean())
            else:
                mean = lo = hi = float("nan")
            rows.append({"config": config, "column": column, "dataset": ds, "session": sess,
                         "mean": mean, "ci_lo": lo, "ci_hi": hi, "n": len(have & need),
                         "n_expected": len(need), "complete": complete})
    out = pd.DataFrame(rows, columns=cols)
    # Configurations absent from a column altogether are missing there too.
    configs = list(dict.fromkeys(out["config"]))
    columns = list(dict.fromkeys(out["column"]))
    full = pd.MultiIndex.from_product([configs, columns], names=["config", "column"])
    have_idx = out.set_index(["config", "column"])
    absent = [ix for ix in full if ix not in have_idx.index]
    if absent:
        meta = out.drop_duplicates("column").set_index("column")
        fill = pd.DataFrame([{"config": c, "column": col, "dataset": meta.loc[col, "dataset"],
                              "session": meta.loc[col, "session"], "mean": float("nan"),
                              "ci_lo": float("nan"), "ci_hi": float("nan"), "n": 0,
                              "n_expected": int(out.loc[out["column"] == col, "n_expected"].max()),
                              "complete": False} for c, col in absent], columns=cols)
        out = pd.concat([out, fill], ignore_index=True)
    return out


def _order_columns(columns: Iterable[str]) -> list[str]:
    order = {"free_form": 0, "below_shoulder": 1, "gestures": 2, "all": 9}
    return sorted(dict.fromkeys(columns), key=lambda c: (c.split(" / ")[0] if " / " in c else "",
                                                         order.get(c.split(" / ")[-1], 5), c))


def _cell_text(r, digits: int, latex: bool = False) -> str:
    if r is None:
        return "--" if latex else "-"
    if not r["complete"]:
        return f"{MISSING} ({r['n']}/{r['n_expected']})"
    sep = r"\,[" if latex else " ["
    return f"{r['mean']:.{digits}f}{sep}{r['ci_lo']:.{digits}f}, {r['ci_hi']:.{digits}f}]"


def _grid(table) -> tuple[list[str], list[str], dict]:
    configs = list(dict.fromkeys(table["config"]))
    columns = _order_columns(table["column"])
    cells = {(r["config"], r["column"]): r for r in table.to_dict("records")}
    return configs, columns, cells


def table_markdown(table, metric: str, digits: int = 2, level: float = 0.95) -> str:
    """Rows: configurations; columns: sessions; 'mean [lo, hi]' or 'missing (k/n)'."""
    configs, columns, cells = _grid(table)
    head = f"| {metric}: mean [{int(round(level * 100))}% CI] | " + " | ".join(columns) + " |"
    lines = [head, "|" + "---|" * (len(columns) + 1)]
    for c in configs:
        lines.append(f"| {c} | " + " | ".join(_cell_text(cells.get((c, col)), digits) for col in columns) + " |")
    return "\n".join(lines) + "\n"


def _tex(s: str) -> str:
    """Escape LaTeX's special characters in a label (braces are kept: labels never hold them)."""
    for a, b in (("\\", r"\textbackslash{}"), ("_", r"\_"), ("%", r"\%"), ("&", r"\&"), ("#", r"\#"),
                 ("$", r"\$")):
        s = s.replace(a, b)
    return s


def table_latex(table, metric: str, digits: int = 2, level: float = 0.95) -> str:
    """A booktabs tabular of the same grid (missing cells as 'missing (k/n)')."""
    configs, columns, cells = _grid(table)
    lines = [r"\begin{tabular}{l" + "r" * len(columns) + "}", r"\toprule",
             f"{_tex(metric)} (mean [{int(round(level * 100))}\\% CI]) & "
             + " & ".join(_tex(c) for c in columns) + r" \\", r"\midrule"]
    for c in configs:
        lines.append(_tex(c) + " & " + " & ".join(_cell_text(cells.get((c, col)), digits, latex=True)
                                                  for col in columns) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_tables(df, out_dir: Path, name: str, metrics: Sequence[str] = ("wrist_median_cm", "elbow_median_cm"),
                 spec: TableSpec = TableSpec()) -> list[Path]:
    """NAME_METRIC.{md,csv,tex} under out_dir for each metric; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for metric in metrics:
        s = dataclasses.replace(spec, metric=metric)
        tab = ablation_table(df, s)
        base = out_dir / f"{name}_{metric}"
        (base.with_suffix(".md")).write_text(table_markdown(tab, metric, level=s.level))
        (base.with_suffix(".tex")).write_text(table_latex(tab, metric, level=s.level))
        tab.to_csv(base.with_suffix(".csv"), index=False)
        paths += [base.with_suffix(e) for e in (".md", ".csv", ".tex")]
    return paths


# ---------------------------------------------------------------------------------------------
# Documents for the figures


def load_documents(results_dir: Path | Iterable[Path]) -> list[dict]:
    """Every result document under results_dir (one per cell_id)."""
    files = (result_files(results_dir) if isinstance(results_dir, (str, Path))
             else [Path(p) for p in results_dir])
    docs, seen = [], set()
    for p in files:
        d = load_result(p)
        if d["cell_id"] not in seen:
            seen.add(d["cell_id"])
            docs.append(d)
    return docs


def documents_frame(docs: list[dict]):
    """The tidy frame of the documents (results.frame_from_documents) with labels."""
    from armtrak_bench.evaluation.results import frame_from_documents

    return with_labels(frame_from_documents(docs))


def _doc_labels(docs: list[dict]) -> tuple[dict[str, str], dict[str, str]]:
    df = documents_frame(docs)
    if df.empty:
        return {}, {}
    cfg = dict(zip(df["cell_id"], df["config"]))
    ds = dict(zip(df["cell_id"], df["dataset_label"]))
    return cfg, ds


def pooled_cdf(traces: list[dict], joint: str, grid: np.ndarray) -> np.ndarray:
    """CDF of the per-step errors pooled over traces, from each trace's stored quantiles.

    Each trace stores its error at 21 quantiles; its CDF is the linear interpolation of those
    (exact at the stored quantiles), and the pooled CDF is their mixture weighted by the trace's
    number of steps, as the session medians pool every step.
    """
    total = np.zeros_like(grid, dtype=float)
    weight = 0.0
    for tr in traces:
        eq = tr.get("error_quantiles") or {}
        x = np.asarray([np.nan if v is None else v for v in eq.get(f"{joint}_cm", [])], dtype=float)
        q = np.asarray(eq.get("q", []), dtype=float)
        if x.size == 0 or not np.all(np.isfinite(x)):
            continue
        w = float(tr.get("n_steps") or 1)
        total += w * np.interp(grid, x, q, left=0.0, right=1.0)
        weight += w
    return total / weight if weight > 0 else np.full_like(grid, np.nan, dtype=float)


def _select(docs: list[dict], datasets: Sequence[str] | None = None,
            estimators: Sequence[str] | None = None) -> list[dict]:
    out = []
    for d in docs:
        if datasets and d["key"]["dataset"] not in datasets:
            continue
        if estimators and d["key"]["estimator"] not in estimators:
            continue
        out.append(d)
    return out


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    return plt, sns


def fig_error_cdf(docs: list[dict], out: Path, joint: str = "wrist", sessions: Sequence[str] | None = None,
                  max_cm: float = 60.0, title: str | None = None) -> Path:
    """Paper Fig. 10/14: CDF of the per-step error, one curve per configuration, one panel per session."""
    import pandas as pd

    plt, sns = _plt()
    labels, ds_labels = _doc_labels(docs)
    grid = np.linspace(0.0, max_cm, 241)
    rows = []
    for d in docs:
        by_session: dict[str, list] = {}
        for tr in d["traces"]:
            by_session.setdefault(str(tr.get("session")), []).append(tr)
        by_session["all"] = list(d["traces"])
        for s, trs in by_session.items():
            if sessions and s not in sessions:
                continue
            cdf = pooled_cdf(trs, joint, grid)
            rows += [{"config": labels[d["cell_id"]], "session": s, "seed": d["key"]["seed"],
                      "error_cm": x, "cdf": c} for x, c in zip(grid, cdf)]
    frame = pd.DataFrame(rows)
    if frame.empty:
        raise DataError("figure", "error CDF", "no traces to plot", "run some cells first")
    # Seeds: the mean CDF over seeds (errorbar off: the bands are in the tables).
    frame = frame.groupby(["config", "session", "error_cm"], as_index=False, sort=False)["cdf"].mean()
    order = [s for s in ("free_form", "below_shoulder", "gestures", "all") if s in set(frame["session"])]
    g = sns.relplot(data=frame, x="error_cm", y="cdf", hue="config", col="session", col_order=order,
                    kind="line", errorbar=None, height=3.0, aspect=1.1, facet_kws={"sharey": True})
    g.set_axis_labels(f"{joint} error (cm)", "CDF")
    for ax in g.axes.flat:
        ax.axhline(0.5, color="0.5", lw=0.6, ls=":")
        ax.set_ylim(0, 1)
    if title:
        g.figure.suptitle(title, y=1.02)
    return _save(g.figure, out)


def _save(fig, out: Path) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return out


def fig_per_group(df, out: Path, by: str = "user", metric: str = "wrist_median_cm",
                  sessions: Sequence[str] | None = None, seed: int = 0) -> Path:
    """Paper Fig. 11 (by='user') and Fig. 12 (by='gesture'): per-trace median error per group,
    mean with a 95% bootstrap interval (seaborn's, with a fixed seed)."""
    plt, sns = _plt()
    if "config" not in df.columns:
        df = with_labels(df)
    t = df[(df["level"] == "trace") & (df["metric"] == metric)].dropna(subset=[by])
    if sessions:
        t = t[t["session"].isin(sessions)]
    if t.empty:
        raise DataError("figure", f"per-{by}", f"no trace has a {by} for {metric}",
                        "choose a session that has one (gestures for by=gesture)")
    fig, ax = plt.subplots(figsize=(max(5.0, 0.5 * t[by].nunique() * max(1, t["config"].nunique()) + 2), 3.2))
    sns.barplot(data=t, x=by, y="value", hue="config", errorbar=("ci", 95), seed=seed, ax=ax,
                order=sorted(t[by].unique()))
    ax.set_ylabel(metric.replace("_", " "))
    ax.legend(fontsize=7)
    return _save(fig, out)


def error_over_time_frame(docs: list[dict], joint: str = "wrist"):
    """config, session, trace_id, seed, t_s, error_cm: the stored per-trace 5-s bins."""
    import pandas as pd

    labels, _ = _doc_labels(docs)
    rows = []
    for d in docs:
        for tr in d["traces"]:
            eot = tr.get("error_over_time") or {}
            for t, e in zip(eot.get("t_s", []), eot.get(f"{joint}_cm", [])):
                rows.append({"config": labels[d["cell_id"]], "session": tr.get("session"),
                             "trace_id": tr["trace_id"], "seed": d["key"]["seed"], "t_s": t,
                             "error_cm": np.nan if e is None else e})
    return pd.DataFrame(rows)


def fig_error_over_time(docs: list[dict], out: Path, joint: str = "wrist",
                        sessions: Sequence[str] = ("free_form", "below_shoulder"), seed: int = 0,
                        log_y: bool = False) -> Path:
    """Paper Fig. 13: mean error per 5-s bin over time since the trace start (95% bootstrap band
    over traces and seeds)."""
    plt, sns = _plt()
    f = error_over_time_frame(docs, joint)
    f = f[f["session"].isin(sessions)] if len(f) else f
    if f.empty:
        raise DataError("figure", "error over time", f"no trace of sessions {list(sessions)}",
                        "run cells on a dataset with those sessions")
    fig, ax = plt.subplots(figsize=(6, 3.2))
    sns.lineplot(data=f, x="t_s", y="error_cm", hue="config", errorbar=("ci", 95), seed=seed, ax=ax,
                 marker="o", markersize=3)
    ax.set_xlabel("time since trace start (s)")
    ax.set_ylabel(f"{joint} error (cm), 5-s bins")
    if log_y:
        ax.set_yscale("log")
    ax.legend(fontsize=7)
    return _save(fig, out)


def fig_double_integration(docs: list[dict], out: Path) -> Path:
    """Paper Fig. 2: double integration's wrist error over time (log scale), 1 m and 100 m marked,
    beside the other estimators for scale."""
    plt, sns = _plt()
    f = error_over_time_frame(docs, "wrist")
    if f.empty or not any(d["key"]["estimator"] == "double_integration" for d in docs):
        raise DataError("figure", "double integration", "no double_integration cell",
                        "run estimator=double_integration first")
    f = f[f["session"].isin(["free_form", "below_shoulder"])]
    f = f.assign(error_m=f["error_cm"] / 100.0)
    fig, ax = plt.subplots(figsize=(6, 3.2))
    sns.lineplot(data=f, x="t_s", y="error_m", hue="config", units="trace_id", estimator=None, ax=ax, lw=0.8)
    for y, txt in ((1.0, "1 m"), (100.0, "100 m")):
        ax.axhline(y, color="0.4", ls=":", lw=0.8)
        ax.text(ax.get_xlim()[0], y * 1.1, txt, fontsize=7, color="0.3")
    ax.set_yscale("log")
    ax.set_xlabel("time since trace start (s)")
    ax.set_ylabel("wrist error (m), per trace")
    ax.legend(fontsize=7)
    return _save(fig, out)


# ---------------------------------------------------------------------------------------------
# Accuracy / latency front (Fig. 14, Table 2)


def latency_table(df, metric: str = "wrist_median_cm", session: str = "all"):
    """Per configuration: the pooled session metric, latency, runtime, rtf (means over seeds)."""
    import pandas as pd

    if "config" not in df.columns:
        df = with_labels(df)
    s = df[(df["level"] == "session") & (df["session"] == session)]
    want = [metric, "latency_s", "runtime_s", "rtf"]
    s = s[s["metric"].isin(want)]
    if s.empty:
        return pd.DataFrame(columns=["config", "dataset", *want, "n_seeds", "pareto"])
    wide = (s.groupby(["config", "dataset_label", "metric"])["value"].mean().unstack("metric")
            .reindex(columns=want).reset_index().rename(columns={"dataset_label": "dataset"}))
    seeds = s.groupby(["config", "dataset_label"])["seed"].nunique().to_numpy()
    wide["n_seeds"] = seeds
    wide["pareto"] = False
    for ds, g in wide.groupby("dataset"):
        wide.loc[g.index, "pareto"] = pareto_mask(g["latency_s"].to_numpy(), g[metric].to_numpy())
    return wide.sort_values(["dataset", "latency_s", metric]).reset_index(drop=True)


def pareto_mask(latency: np.ndarray, error: np.ndarray) -> np.ndarray:
    """True for points no other point beats in both latency and error (lower is better in both)."""
    lat, err = np.asarray(latency, float), np.asarray(error, float)
    out = np.zeros(lat.size, dtype=bool)
    for i in range(lat.size):
        if not (np.isfinite(lat[i]) and np.isfinite(err[i])):
            continue
        dominated = ((lat <= lat[i]) & (err <= err[i]) & ((lat < lat[i]) | (err < err[i])))
        out[i] = not dominated.any()
    return out


def fig_pareto(df, out: Path, metric: str = "wrist_median_cm", session: str = "all") -> Path:
    """Paper Fig. 14 / Table 2: error against algorithmic latency; marker size is compute time
    (real-time factor); the Pareto front is the line."""
    plt, sns = _plt()
    tab = latency_table(df, metric, session)
    if tab.empty:
        raise DataError("figure", "pareto", f"no session-level {metric}", "run some cells first")
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    # A symlog-like offset: latency 0 (online) must show on a log axis.
    tab = tab.assign(latency_plot=tab["latency_s"].clip(lower=0.05))
    sns.scatterplot(data=tab, x="latency_plot", y=metric, hue="config", size="rtf", sizes=(30, 300), ax=ax,
                    legend="brief")
    front = tab[tab["pareto"]].sort_values("latency_plot")
    ax.plot(front["latency_plot"], front[metric], color="0.3", lw=1, ls="--", zorder=0)
    ax.set_xscale("log")
    ax.set_xlabel("algorithmic latency (s; 0 shown at 0.05)")
    ax.set_ylabel(f"{metric.replace('_', ' ')} ({session})")
    ax.legend(fontsize=6, bbox_to_anchor=(1.02, 1), loc="upper left")
    return _save(fig, out)


# ---------------------------------------------------------------------------------------------
# Wrist trajectories (Fig. 15): per-step estimates recomputed for one trace


def recompute_trace(doc: dict, trace_id: str):
    """The TraceRun of one trace of a stored cell, recomputed exactly as the runner did it
    (runner.run_trace with the same config and seed). Result files hold metrics, not per-step
    estimates, so the trajectory figure reruns the one trace it plots."""
    from armtrak_bench import registry
    from armtrak_bench.evaluation.runner import run_trace

    cfg = doc.get("config") or {}
    if (cfg.get("faults") or "none") != "none" or doc["key"].get("prior", "none") != "none":
        raise ConfigError("trajectory figure", "cell", "recomputing a cell with faults or priors is not "
                          "supported", "plot a clean cell with prior=none")
    for k in ("estimator", "dataset", "orientation"):
        if not isinstance(cfg.get(k), dict):
            raise DataError("result file", f"config.{k}", "is missing", "plot a cell written by the runner")
    est = registry.instantiate(cfg["estimator"], "trajectory: estimator", "estimator")
    ds = registry.instantiate(cfg["dataset"], "trajectory: dataset", "dataset")
    orient = registry.instantiate(cfg["orientation"], "trajectory: orientation", "orientation")
    if str(ds.version) != doc["key"]["dataset_version"]:
        raise DataError("result file", "key.dataset_version", f"is {doc['key']['dataset_version']}, but the "
                        f"dataset now has version {ds.version}", "rerun the cell with this code")
    return run_trace(est, ds.load(trace_id), orient, int(doc["key"]["seed"]))


def fig_trajectories(docs: list[dict], out: Path, trace_id: str | None = None,
                     window_s: float | None = 20.0) -> tuple[Path, list[dict]]:
    """Paper Fig. 15: the wrist's x, y, z (TCS) against truth for one trace, one line per cell.
    Returns the figure and, per cell, the recomputed median wrist error (checked against the
    stored metric by the caller or tests)."""
    import pandas as pd


    plt, sns = _plt()
    if not docs:
        raise DataError("figure", "trajectories", "no cells", "run some cells first")
    if trace_id is None:
        trace_id = docs[0]["traces"][0]["trace_id"]
    labels, _ = _doc_labels(docs)
    rows, checks, truth_rows = [], [], []
    for d in docs:
        if not any(tr["trace_id"] == trace_id for tr in d["traces"]):
            continue
        run = recompute_trace(d, trace_id)
        trace, est, err = run.trace, run.estimates, run.errors
        stored = next(tr for tr in d["traces"] if tr["trace_id"] == trace_id)["metrics"]["wrist_median_cm"]
        checks.append({"config": labels[d["cell_id"]], "recomputed_wrist_median_cm": float(np.median(err.wrist_cm)),
                       "stored_wrist_median_cm": stored})
        t_rel = est.t - trace.t0
        for axis, name in enumerate("xyz"):
            rows += [{"config": labels[d["cell_id"]], "t_s": t, "axis": name, "m": v}
                     for t, v in zip(t_rel, est.wrist[:, axis])]
        if not truth_rows:
            tt = trace.truth.t - trace.t0
            for axis, name in enumerate("xyz"):
                truth_rows += [{"config": "truth", "t_s": t, "axis": name, "m": v}
                               for t, v in zip(tt, trace.truth.wrist[:, axis])]
    if not rows:
        raise DataError("figure", "trace_id", f"{trace_id!r} is in no cell", "pick a trace id of the cells")
    f = pd.concat([pd.DataFrame(truth_rows), pd.DataFrame(rows)], ignore_index=True)
    if window_s:
        f = f[f["t_s"] <= window_s]
    g = sns.relplot(data=f, x="t_s", y="m", hue="config", row="axis", kind="line", height=1.8, aspect=3.5,
                    facet_kws={"sharey": False})
    for line in g.axes.flat[0].get_lines()[:1]:
        line.set_linewidth(2.0)
    g.set_axis_labels("time since trace start (s)", "wrist (m, TCS)")
    g.figure.suptitle(f"wrist trajectory, {trace_id}", y=1.01)
    return _save(g.figure, out), checks


# ---------------------------------------------------------------------------------------------
# Everything at once


def write_report_figures(docs: list[dict], out_dir: Path, prefix: str = "", trace_id: str | None = None,
                         skip_trajectories: bool = False,
                         trajectory_estimators: Sequence[str] | None = None) -> dict[str, Path]:
    """Every figure the documents support; figures without data are skipped (not faked)."""
    out_dir = Path(out_dir)
    df = documents_frame(docs)
    made: dict[str, Path] = {}
    jobs = {
        "error_cdf_wrist": lambda p: fig_error_cdf(docs, p, "wrist"),
        "error_cdf_elbow": lambda p: fig_error_cdf(docs, p, "elbow"),
        "per_user": lambda p: fig_per_group(df, p, by="user"),
        "per_gesture": lambda p: fig_per_group(df, p, by="gesture", sessions=["gestures"]),
        "error_over_time": lambda p: fig_error_over_time(
            [d for d in docs if d["key"]["estimator"] != "double_integration"], p),
        # Double integration (metres of error) would flatten every other point; it is in the tables.
        "pareto": lambda p: fig_pareto(df[df["estimator"] != "double_integration"], p),
        "double_integration": lambda p: fig_double_integration(docs, p),
    }
    if not skip_trajectories:
        # One seed, at most four cells: each is recomputed for the plotted trace.
        first_seed = min(d["key"]["seed"] for d in docs)
        pick = [d for d in docs if d["key"]["estimator"] != "double_integration"
                and d["key"].get("prior", "none") == "none" and d["key"]["seed"] == first_seed
                and (trajectory_estimators is None or d["key"]["estimator"] in trajectory_estimators)]
        jobs["trajectories"] = lambda p: fig_trajectories(pick[:4], p, trace_id)[0]
    for name, fn in jobs.items():
        path = out_dir / f"{prefix}{name}.png"
        try:
            made[name] = fn(path)
        except DataError:
            continue
    return made



# ---------------------------------------------------------------------------------------------
# The paper-reproduction report (experiment=paper and paper_priors)

PAPER = {
    "free_form_hmm": (7.9, 9.2), "below_shoulder_hmm": (6.6, 8.3), "gestures_prior_hmm": (4.5, 5.7),
    "averaging": (12.0, 13.3), "viterbi_10s_s": 98.2, "viterbi_3min_s": 26.9 * 60,
}
"""ArmTrak (MobiSys 2016): median elbow / wrist errors, cm, and offline Viterbi runtimes, s."""


def _session_metric(docs: list[dict], estimator: str, session: str, metric: str, prior: str = "none") -> float:
    """Mean over seeds of a session aggregate (pooled over the session's steps) of one estimator."""
    vals = [agg["metrics"].get(metric) for d in docs
            if d["key"]["estimator"] == estimator and d["key"].get("prior", "none") == prior
            for agg in d["aggregates"] if agg["session"] == session]
    vals = [float(v) for v in vals if v is not None]
    return float(np.mean(vals)) if vals else float("nan")


def _runtime_per_s(docs: list[dict], estimator: str, session: str = "free_form") -> tuple[float, float]:
    """(runtime per second of trace, longest trace's duration) from the per-trace records."""
    rt, dur = [], []
    for d in docs:
        if d["key"]["estimator"] != estimator or d["key"].get("prior", "none") != "none":
            continue
        for tr in d["traces"]:
            if tr.get("session") == session and tr["metrics"].get("runtime_s") is not None:
                rt.append(float(tr["metrics"]["runtime_s"]))
                dur.append(float(tr["duration_s"]))
    if not rt:
        return float("nan"), float("nan")
    return float(np.sum(rt) / np.sum(dur)), float(np.max(dur))


def _di_error_at(docs: list[dict], t_max: float = 60.0) -> tuple[float, float]:
    """Double integration: median and max over traces of the wrist error in the last 5-s bin
    ending by t_max, m."""
    vals = []
    for d in docs:
        if d["key"]["estimator"] != "double_integration":
            continue
        for tr in d["traces"]:
            eot = tr.get("error_over_time") or {}
            pts = [(t, e) for t, e in zip(eot.get("t_s", []), eot.get("wrist_cm", [])) if e is not None and t <= t_max]
            if pts and tr.get("session") in ("free_form", "below_shoulder"):
                vals.append(pts[-1][1] / 100.0)
    return (float(np.median(vals)), float(np.max(vals))) if vals else (float("nan"), float("nan"))


def _pair(a: float, b: float) -> str:
    return "-" if (math.isnan(a) or math.isnan(b)) else f"{a:.1f} / {b:.1f}"


def paper_comparison(docs: list[dict]) -> list[dict]:
    """Rows: quantity, paper, project, note."""
    ds = [d for d in docs]
    rows = []

    def pair(est, session, prior="none"):
        return (_session_metric(ds, est, session, "elbow_median_cm", prior),
                _session_metric(ds, est, session, "wrist_median_cm", prior))

    v_ff, v_bs, v_g = pair("viterbi", "free_form"), pair("viterbi", "below_shoulder"), pair("viterbi", "gestures")
    a_ff, a_g = pair("averaging", "free_form"), pair("averaging", "gestures")
    a_gp = pair("averaging", "gestures", "leave_one_user_out")
    v_gp = pair("viterbi", "gestures", "leave_one_user_out")
    rows.append({"quantity": "free-form, offline HMM: median elbow / wrist (cm)",
                 "paper": _pair(*PAPER["free_form_hmm"]), "project": _pair(*v_ff), "estimator": "viterbi, free_form"})
    rows.append({"quantity": "elbow below the shoulder, offline HMM (cm)",
                 "paper": _pair(*PAPER["below_shoulder_hmm"]), "project": _pair(*v_bs),
                 "estimator": "viterbi, below_shoulder"})
    rows.append({"quantity": "gestures, priors from the other users (cm)", "paper": _pair(*PAPER["gestures_prior_hmm"]),
                 "project": _pair(*v_gp), "estimator": "viterbi + leave-one-user-out prior (experiment "
                 f"paper_priors); averaging + the same prior {_pair(*a_gp)}; without prior: viterbi "
                 f"{_pair(*v_g)}, averaging {_pair(*a_g)}"})
    rows.append({"quantity": "real-time averaging (cm)", "paper": _pair(*PAPER["averaging"]),
                 "project": _pair(*a_ff), "estimator": "averaging, free_form"})
    med, mx = _di_error_at(ds, 60.0)
    rows.append({"quantity": "double integration, wrist error within a minute", "paper": "> 100 m",
                 "project": "-" if math.isnan(med) else f"median {med:.0f} m, max {mx:.0f} m at 55-60 s",
                 "estimator": "double_integration, free_form + below_shoulder"})
    per_s, longest = _runtime_per_s(ds, "viterbi")
    rows.append({"quantity": "offline Viterbi runtime, 10-s trace", "paper": f"{PAPER['viterbi_10s_s']:.1f} s",
                 "project": "-" if math.isnan(per_s) else f"{10 * per_s:.3f} s",
                 "estimator": f"viterbi (fast exact decoder), runtime per trace second on free_form x 10 s "
                              f"(traces of {longest:.0f} s; cost is linear in length)"})
    rows.append({"quantity": "offline Viterbi runtime, 3-min trace", "paper": f"{PAPER['viterbi_3min_s'] / 60:.1f} min",
                 "project": "-" if math.isnan(per_s) else f"{180 * per_s:.2f} s",
                 "estimator": "the same rate x 180 s"})
    return rows


def write_paper_report(docs: list[dict], out_dir: Path, runtime_note: str = "", notes: str = "") -> Path:
    """results/paper/report.md with every figure, the ablation tables, Table 2 and the paper's
    numbers beside the project's."""
    import pandas as pd

    out_dir = Path(out_dir)
    fig_dir, tab_dir = out_dir / "figures", out_dir / "tables"
    main = [d for d in docs if d["key"].get("prior", "none") == "none"]
    if not main:
        raise DataError("paper report", "cells", "no cell without priors", "run experiment=paper first")
    made = write_report_figures(main, fig_dir, trajectory_estimators=("averaging", "viterbi", "fixed_lag_L0"))
    df = documents_frame(docs)
    write_tables(df, tab_dir, "paper", metrics=("wrist_median_cm", "elbow_median_cm"))
    tab = ablation_table(df, TableSpec(metric="wrist_median_cm"))
    lat = latency_table(df[df["estimator"] != "double_integration"])
    lat.to_csv(tab_dir / "paper_latency.csv", index=False)
    ds_cfg = (main[0].get("config") or {}).get("dataset") or {}
    knobs = ", ".join(f"{k}={ds_cfg[k]}" for k in ("n_users", "free_form_s", "below_shoulder_s",
                                                      "gesture_repetitions", "seed") if k in ds_cfg)
    n_traces = len({tr["trace_id"] for d in main for tr in d["traces"]})
    seeds = sorted({d["key"]["seed"] for d in docs})
    lines = ["# Paper reproduction: ArmTrak (MobiSys 2016) on sim_paper", "",
             "Written by `armtrak-bench-report paper` from the cells of `experiment=paper` and "
             "`experiment=paper_priors` (commands in docs/experiments.md).", "",
             f"Dataset: `{main[0]['key']['dataset']}` version `{main[0]['key']['dataset_version']}` ({knobs}); "
             f"{n_traces} traces; seeds {seeds}; oracle orientation.", ""]
    if runtime_note:
        lines += [runtime_note, ""]
    lines += ["## The paper's numbers beside the project's", "",
              "| quantity | paper | project | project cell |", "|---|---|---|---|"]
    lines += [f"| {r['quantity']} | {r['paper']} | {r['project']} | {r['estimator']} |" for r in paper_comparison(docs)]
    lines += [""]
    if notes:
        lines += ["### Where they differ, and why", "", notes.strip(), ""]
    captions = {
        "double_integration": "Fig. 2: double integration's wrist error over time, per trace (log scale).",
        "error_cdf_wrist": "Fig. 10 / 14: CDF of the per-step wrist error, per session.",
        "error_cdf_elbow": "Fig. 10: CDF of the per-step elbow error, per session.",
        "per_user": "Fig. 11: per-trace median wrist error per user (mean, 95% bootstrap interval).",
        "per_gesture": "Fig. 12: per-trace median wrist error per gesture.",
        "error_over_time": "Fig. 13: error over time (5-s bins), instantaneous traceback against "
                           "fixed lags and the offline decoder.",
        "pareto": "Fig. 14 / Table 2: wrist median against algorithmic latency; marker size is the "
                  "real-time factor (compute time / trace time); dashed: the Pareto front.",
        "trajectories": "Fig. 15: wrist trajectory (TCS x, y, z) against truth for one free-form "
                        "trace (recomputed from the stored configuration; first 20 s).",
    }
    lines += ["## Figures", "",
              "Fig. 5 (cloud-size CDF) is made by `python -m armtrak_bench.commands.clouds`: "
              "[../figures/cloud_size_cdf.png](../figures/cloud_size_cdf.png), discussed in "
              "docs/point_clouds.md.", ""]
    for name in ("double_integration", "error_cdf_wrist", "error_cdf_elbow", "per_user", "per_gesture",
                 "error_over_time", "pareto", "trajectories"):
        if name in made:
            lines += [f"**{captions[name]}**", "", f"![{name}](figures/{made[name].name})", ""]
        else:
            lines += [f"**{captions[name]}** Not made: no cell has the data it needs.", ""]
    lines += ["## Table 2: accuracy, latency and compute", "", latency_markdown(lat), "",
              "## Ablation: per-trace median wrist error, cm (mean over traces [95% bootstrap CI])", "",
              table_markdown(tab, "wrist_median_cm"), "",
              "CSV and LaTeX versions: `tables/paper_*.{csv,tex}`.", ""]
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def latency_markdown(lat, metric: str = "wrist_median_cm") -> str:
    """Table 2 style: error, latency and compute time per configuration (* = Pareto front)."""
    lines = [f"| config | dataset | {metric} | latency_s | runtime_s | rtf | seeds | front |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    for r in lat.to_dict("records"):
        lines.append(f"| {r['config']} | {r['dataset']} | {r[metric]:.2f} | {r['latency_s']:.2f} | "
                     f"{r['runtime_s']:.2f} | {r['rtf']:.3g} | {r['n_seeds']} | {'*' if r['pareto'] else ''} |")
    return "\n".join(lines) + "\n"
