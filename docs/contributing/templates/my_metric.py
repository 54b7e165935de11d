"""My metric: the 95th percentile of the per-step wrist error, cm.

A template (docs/contributing/metric.md): define the Metric here, then add it to the tuple
``armtrak_bench.evaluation.metrics.METRICS`` (the metrics every run computes, in table order). A metric
is one number per trace run: ``compute(run)`` sees the estimator's output, the trace WITH its
truth (``run.errors`` holds the per-step errors against it, in cm) and the run's cost.
"""

from __future__ import annotations

import numpy as np

from armtrak_bench.evaluation.metrics import Metric, TraceRun


def wrist_p95_cm(run: TraceRun) -> float:
    """95th percentile of the per-step wrist error, cm."""
    return float(np.quantile(run.errors.wrist_cm, 0.95))


MY_METRIC = Metric(name="wrist_p95_cm", unit="cm", higher_is_better=False, compute=wrist_p95_cm,
                   doc="95th percentile of the per-step wrist error")
