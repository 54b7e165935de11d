"""reporting/tail_diagnosis.py: the marginal likelihood of sigma_accel against brute force."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import logsumexp

from armtrak_bench.reporting.tail_diagnosis import log_marginal_likelihood
from tests.unit.tiny_hmm import scored_paths, tiny_problem


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_log_marginal_likelihood_is_the_log_sum_over_every_path(seed):
    p = tiny_problem(seed, n_points=8, n_steps=5)
    for sigma in (0.3, 1.0, 3.0):
        q = dataclasses.replace(p, sigma_accel=sigma)
        brute = logsumexp([s for _, s in scored_paths(q)])
        ll, n_terms = log_marginal_likelihood(q)
        assert n_terms == q.n_steps - 2  # one acceleration term per interior step
        assert ll == pytest.approx(brute - 3 * n_terms * np.log(sigma), abs=1e-9)
