"""Bad input, one case per class (issue 7): each raises its error type with a message naming the
file (or config key), the field and a fix, or is handled gracefully as documented.

The catalogue with the messages users see is docs/bad_input.md; keep the two in step.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from armtrak_bench.datasets.simulated import SimulatedDataset
from armtrak_bench.errors import ArmtrakError, MemoryBudgetError
from armtrak_bench.orientation import OracleOrientation


@pytest.fixture(scope="module")
def sim_trace():
    """5 s of simulated free-form motion at 200 Hz, with magnetometer and truth."""
    ds = SimulatedDataset(name="bad_input", n_users=1, sessions=("free_form",), free_form_s=5.0,
                          turn_rate_per_min=20.0, cache=False)
    return ds.load(ds.trace_ids()[0])


def expect(err: ArmtrakError, cls: type, where: str, field: str, fix: str) -> None:
    """The error is a ``cls`` whose message names ``where``, the field and a fix containing ``fix``."""
    assert type(err) is cls, repr(err)
    msg = str(err)
    assert where in err.where and where in msg, msg
    assert err.field == field and f"field '{field}'" in msg, msg
    assert fix in err.fix and f"Fix: {err.fix}" in msg, msg


# --- config: a grid so fine that the lattice exceeds the memory budget ---------------------------

@pytest.mark.parametrize("decoder", ["fast", "reference"])
def test_grid_too_fine_is_refused_before_allocating(sim_trace, decoder):
    """0.3 cm grid at the default 4 GB budget: the lattice would need tens of GB. Refused with the
    estimate in the message, after allocating far less than the budget (before the fix, the cloud
    unlinking first asked numpy for an (n, n, 3) array of several GB)."""
    from estimators.viterbi import Viterbi

    rng = np.random.default_rng(0)
    trace = sim_trace.without_truth().with_torso(OracleOrientation().torso_view(sim_trace, rng))
    est = Viterbi(grid_spacing_cm=0.3, decoder=decoder)
    tracemalloc.start()
    try:
        with pytest.raises(MemoryBudgetError) as info:
            est.estimate(trace, rng)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    expect(info.value, MemoryBudgetError, "estimator 'viterbi'", "grid_spacing_cm", "coarser grid")
    need_gb = float(info.value.problem.split("about ")[1].split(" GB")[0])
    assert need_gb > 4.0 and "budget of 4.0 GB" in info.value.problem
    assert peak < 0.5e9, peak  # the clouds and grids only
