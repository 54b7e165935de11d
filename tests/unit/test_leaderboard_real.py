"""leaderboard_real: per-group medians of per-trace medians, the pooled 'all' row, missing cells."""

import numpy as np
import pandas as pd
import pytest

from armtrak_bench.errors import DataError
from armtrak_bench.evaluation.leaderboard_real import leaderboard, markdown


def _frame(rng, skip=()):
    rows, truth = [], {}
    for est in ("averaging", "viterbi"):
        for g in ("wave", "clap"):
            for k in range(5):
                tid = f"{g}_{k}"
                if (est, tid) in skip:
                    continue
                e, w = rng.uniform(1, 30, 2)
                truth.setdefault((est, g), []).append((e, w))
                for m, v in (("elbow_median_cm", e), ("wrist_median_cm", w), ("runtime_s", 1.0)):
                    rows.append(dict(dataset="d", orientation="oracle", prior="none", level="trace",
                                     estimator=est, trace_id=tid, gesture=g, session="gestures", metric=m, value=v))
        for m, v in (("elbow_median_cm", 7.0 if est == "averaging" else 9.0), ("wrist_median_cm", 8.0)):
            rows.append(dict(dataset="d", orientation="oracle", prior="none", level="session", estimator=est,
                             trace_id=None, gesture=None, session="all", metric=m, value=v))
    return pd.DataFrame(rows), truth


def test_group_medians_and_pooled_row():
    df, truth = _frame(np.random.default_rng(0))
    ests, rows = leaderboard(df, "d", "gesture", "oracle")
    assert ests == ["averaging", "viterbi"]
    by = {g: (n, c) for g, n, c in rows}
    for (est, g), vals in truth.items():
        n, cells = by[g]
        assert n == 5
        assert cells[est] == pytest.approx((np.median([v[0] for v in vals]), np.median([v[1] for v in vals])))
    n, cells = by["all (pooled steps)"]
    assert n == 10 and cells["averaging"] == (7.0, 8.0) and cells["viterbi"] == (9.0, 8.0)
    assert "| all (pooled steps) | 10 | **7.0 / 8.0** | 9.0 / 8.0 |" in markdown(ests, rows, "gesture")


def test_a_cell_on_fewer_traces_is_missing_not_a_median():
    df, _ = _frame(np.random.default_rng(1), skip={("viterbi", "wave_3")})
    _, rows = leaderboard(df, "d", "gesture", "oracle")
    by = {g: c for g, _, c in rows}
    assert by["wave"]["viterbi"] == "missing (4/5)"
    assert by["all (pooled steps)"]["viterbi"] == "missing (9/10)"
    assert isinstance(by["clap"]["viterbi"], tuple)


def test_no_cells_is_a_data_error():
    df, _ = _frame(np.random.default_rng(2))
    with pytest.raises(DataError, match="complementary"):
        leaderboard(df, "d", "gesture", "complementary")
