"""My metric: the 95th percentile of the per-step wrist error, cm.

A template (docs/contributing/metric.md): define the Metric here, then add it to the tuple
``armtrak_bench.evaluation.metrics.METRICS`` (the metrics every run computes, in table order). That
is the one edit: the Metric says how it is computed per trace (``compute``), how it is pooled over
the traces of a session (``pool``) and whether it is a column of summary.csv (``summary``) and of
the table printed after a run (``in_table``). ``compute(run)`` sees the estimator's output, the
trace WITH its truth (``run.errors`` holds the per-step errors against it, in cm) and the run's
cost; ``pool(group)`` sees the group's runs (``group.errors``: every step of every trace).
"""

from __future__ import annotations

import numpy as np

from armtrak_bench.evaluation.metrics import Metric, StepErrors, TraceRun, pooled_steps


def wrist_p95(errors: StepErrors) -> float:
    """95th percentile of per-step wrist errors, cm."""
    return float(np.quantile(errors.wrist_cm, 0.95))


def wrist_p95_cm(run: TraceRun) -> float:
    """95th percentile of one trace's per-step wrist error, cm."""
    return wrist_p95(run.errors)


MY_METRIC = Metric(name="wrist_p95_cm", unit="cm", higher_is_better=False, compute=wrist_p95_cm,
                   pool=pooled_steps(wrist_p95), doc="95th percentile of the per-step wrist error "
                   "(pooled: over every step of every trace)", summary=True, in_table=False)
