"""The contributor templates (docs/contributing/templates/) pass the conformance checks as they are.

Each template is copied the way its guide says (the estimator into armtrak_bench/estimators/, the
dataset into armtrak_bench/datasets/, the orientation source into armtrak_bench/orientation/, each yaml into its config
group), here into a temporary folder that the package's import path is extended with, so that
nothing is written into the checkout. The copies are then loaded through the safe registry from
their yaml and run through the same checks as every registered component: the yaml against the
class (test_knobs), and the estimator, dataset and orientation-source contracts. The metric
template is checked against an independent computation, per trace and pooled, and with every
metric of ``metrics.METRICS``.
"""

from __future__ import annotations

import importlib
import importlib.util
import shutil
import sys

import numpy as np
import pytest
from omegaconf import OmegaConf

import armtrak_bench
import armtrak_bench.datasets
import armtrak_bench.estimators
import armtrak_bench.orientation
from armtrak_bench import registry
from armtrak_bench.commands.cli import summary_columns
from armtrak_bench.evaluation.metrics import (METRIC_BY_NAME, METRICS, Metric, TraceRun, compute_metrics,
                                              pooled_aggregates)
from armtrak_bench.paths import PROJECT_ROOT
from test_dataset_conformance import build_cheap as build_cheap_dataset
from test_dataset_conformance import check_dataset_contract
from test_estimator_conformance import build_cheap as build_cheap_estimator
from test_estimator_conformance import check_estimator_contract, tiny  # noqa: F401 - tiny is a fixture
from test_knobs import yaml_problems
from test_orientation_conformance import check_causal, check_source_contract, trace  # noqa: F401

TEMPLATES = PROJECT_ROOT / "docs" / "contributing" / "templates"


def install(tmp_path, monkeypatch, package, template: str, group: str) -> dict:
    """Copy TEMPLATE.py into ``package`` (through a temporary folder on its import path) and
    TEMPLATE.yaml into conf/GROUP/; return the yaml's config, checked against the class."""
    folder = tmp_path / package.__name__.replace(".", "_")
    folder.mkdir()
    shutil.copy(TEMPLATES / f"{template}.py", folder / f"{template}.py")
    monkeypatch.setattr(package, "__path__", [*package.__path__, str(folder)])
    module = f"{package.__name__}.{template}"
    monkeypatch.delitem(sys.modules, module, raising=False)  # removed again at teardown
    importlib.import_module(module)
    conf = tmp_path / "conf" / group
    conf.mkdir(parents=True)
    text = (TEMPLATES / f"{template}.yaml").read_text(encoding="utf-8")
    (conf / f"{template}.yaml").write_text(text, encoding="utf-8")
    assert registry.group_names(group, tmp_path / "conf") == [template]
    assert yaml_problems(text, f"{template}.yaml", group) == []
    return OmegaConf.to_container(OmegaConf.load(conf / f"{template}.yaml"), resolve=True)


@pytest.fixture
def installed(monkeypatch):
    yield
    for name in ("armtrak_bench.estimators.my_estimator", "armtrak_bench.datasets.my_dataset",
                 "armtrak_bench.orientation.my_orientation"):
        sys.modules.pop(name, None)


def test_the_estimator_template(tmp_path, monkeypatch, tiny, installed):  # noqa: F811
    cfg = install(tmp_path, monkeypatch, armtrak_bench.estimators, "my_estimator", "estimator")
    assert cfg["_target_"] == "armtrak_bench.estimators.my_estimator.MyEstimator"
    est = build_cheap_estimator(cfg, "estimator 'my_estimator'")
    check_estimator_contract(est, build_cheap_estimator(cfg, "again"), tiny)
    # As documented: the wrist is exact where the elbow happens to hang (the forearm is exact).
    trace, blind = tiny
    out = est.estimate(blind, np.random.default_rng(0))
    np.testing.assert_allclose(out.elbow, np.tile([0, 0, -trace.arm.upper_arm], (len(out.t), 1)))
    assert np.all(out.emitted_at == out.t)


def test_the_dataset_template(tmp_path, monkeypatch, installed):
    cfg = install(tmp_path, monkeypatch, armtrak_bench.datasets, "my_dataset", "dataset")
    check_dataset_contract(lambda: build_cheap_dataset(cfg, "dataset 'my_dataset'"), tmp_path, monkeypatch)
    a = build_cheap_dataset(cfg, "seed 0")
    b = build_cheap_dataset({**cfg, "seed": 1}, "seed 1")
    assert a.version != b.version
    assert not np.array_equal(a.load(a.trace_ids()[0]).accel.data, b.load(b.trace_ids()[0]).accel.data)


def test_the_orientation_template(tmp_path, monkeypatch, trace, installed):  # noqa: F811
    cfg = install(tmp_path, monkeypatch, armtrak_bench.orientation, "my_orientation", "orientation")
    make = lambda: registry.instantiate(cfg, "orientation 'my_orientation'", "orientation")  # noqa: E731
    src = make()
    view = src.torso_view(trace, np.random.default_rng(0))
    check_source_contract(view, make, trace)
    assert type(src).causal
    check_causal(src, view, trace)


def _load_metric_template():
    spec = importlib.util.spec_from_file_location("my_metric", TEMPLATES / "my_metric.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.MY_METRIC


@pytest.fixture(scope="module")
def run(tiny):  # noqa: F811
    """One real TraceRun: the averaging estimator on the tiny trace, scored against its truth."""
    from armtrak_bench.estimators.averaging import Averaging

    trace, blind = tiny
    est = Averaging(**Averaging.test_settings)
    return TraceRun(trace=trace, estimates=est.estimate(blind, np.random.default_rng(0)), runtime_s=0.5,
                    peak_mem_mb=12.0, rss_delta_mb=0.0)


def check_metric(metric: Metric, run: TraceRun) -> float:
    assert isinstance(metric, Metric)
    assert isinstance(metric.name, str) and metric.name.isidentifier(), metric.name
    assert isinstance(metric.unit, str) and metric.unit
    assert isinstance(metric.higher_is_better, bool)
    value = metric.compute(run)
    assert isinstance(value, float) and np.isfinite(value), (metric.name, value)
    assert metric.compute(run) == value  # deterministic
    return value


def test_the_metric_template(run):
    metric = _load_metric_template()
    assert metric.name not in METRIC_BY_NAME, "the template's name must not shadow a shipped metric"
    value = check_metric(metric, run)
    # An independent computation: the truth interpolated axis by axis at the output times.
    truth, est = run.trace.truth, run.estimates
    keep = (est.t >= truth.t[0]) & (est.t <= truth.t[-1])
    wrist = np.stack([np.interp(est.t[keep], truth.t, truth.wrist[:, i]) for i in range(3)], axis=1)
    expected = np.quantile(100 * np.linalg.norm(est.wrist[keep] - wrist, axis=1), 0.95)
    assert value == pytest.approx(expected, rel=1e-9)
    # Registered as the guide says (added to the tuple of metrics): computed with the others,
    # pooled over every step of the group's traces, and a summary.csv column; no other edit.
    extended = METRICS + (metric,)
    out = compute_metrics(run, extended)
    assert out[metric.name] == value
    twice = pooled_aggregates([run, run], extended)[metric.name]
    assert twice == pytest.approx(np.quantile(np.concatenate([run.errors.wrist_cm] * 2), 0.95), rel=1e-12)
    assert summary_columns(extended) == summary_columns()[:-7] + [metric.name] + summary_columns()[-7:]


def test_every_shipped_metric_pools_to_a_finite_float(run):
    agg = pooled_aggregates([run, run])
    for metric in METRICS:
        if metric.needs_posterior and run.estimates.posterior is None:
            assert metric.name not in agg
            continue
        assert isinstance(agg[metric.name], float) and np.isfinite(agg[metric.name]), metric.name


def test_every_shipped_metric_follows_the_metric_contract(run):
    names = [m.name for m in METRICS]
    assert len(set(names)) == len(names)
    for metric in METRICS:
        if metric.needs_posterior and run.estimates.posterior is None:
            continue
        check_metric(metric, run)
