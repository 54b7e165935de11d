"""Posture priors (PPM, the paper's Fig. 6): a density over elbow directions learned from training
traces' ground truth, with leave-one-user-out splits as in the paper's gesture session.

The prior is a kernel density estimate on the unit sphere with a von Mises-Fisher kernel,
mixed with a uniform floor so that no direction has zero probability (an HMM path through a
direction no training user visited stays possible, only less likely):

    p(u) = (1 - floor) * sum_i w_i vMF(u; b_i, kappa) + floor / (4 pi)        [1/sr]

where the b_i are the training elbow directions binned on a fine Fibonacci lattice (a lossless
compression up to the bin size, which keeps evaluation cheap) with weights w_i summing to one,
and kappa = 1 / sigma^2 for the kernel width sigma. ``log_prior(directions)`` evaluates log p at
any unit directions, so it is independent of the estimator's grid spacing.

Only ground truth of the TRAINING traces enters; ``leave_one_user_out`` builds the splits and
the prior records which traces and users it was fitted on, so that tests (and the runner) can
check that no trace's own truth is in its prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Sequence

import numpy as np

from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.arm.sphere_grid import fibonacci_sphere

if TYPE_CHECKING:  # only annotations: the arm model sits below the trace types (pyproject.toml [tool.importlinter])
    from armtrak_bench.types import Trace


def vmf_log_norm(kappa: float) -> float:
    """log of the von Mises-Fisher normaliser on S^2, kappa / (4 pi sinh kappa), stably."""
    # sinh k = e^k (1 - e^{-2k}) / 2
    return float(np.log(kappa) - np.log(2 * np.pi) - kappa - np.log1p(-np.exp(-2 * kappa)))


@dataclass(frozen=True)
class PosturePrior:
    """A smoothed density over elbow directions; ``log_prior(directions) -> (N,)`` in log(1/sr)."""

    centers: np.ndarray
    """(M, 3) unit bin directions holding training mass."""
    weights: np.ndarray
    """(M,) their weights, summing to 1."""
    kernel_deg: float
    """Kernel width sigma, degrees."""
    floor: float
    """Mass of the uniform component, in (0, 1)."""
    trace_ids: tuple[str, ...] = ()
    """The training traces (for leakage checks)."""
    users: tuple[Any, ...] = ()
    """The training users."""

    def log_prior(self, directions: np.ndarray) -> np.ndarray:
        u = np.asarray(directions, dtype=float)
        if u.ndim != 2 or u.shape[1] != 3:
            raise DataError("posture prior", "directions", f"has shape {u.shape}",
                            "pass unit vectors (N, 3)")
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        kappa = 1.0 / np.radians(self.kernel_deg) ** 2
        out = np.empty(u.shape[0])
        for s in range(0, u.shape[0], 2048):  # bounded memory: (2048, M) at a time
            cos = u[s:s + 2048] @ self.centers.T
            expo = kappa * (cos - 1.0)  # <= 0, so no overflow
            top = expo.max(axis=1, keepdims=True)
            lse = top[:, 0] + np.log(np.exp(expo - top) @ self.weights)
            log_kde = vmf_log_norm(kappa) + kappa + lse  # vMF = C e^kappa exp(kappa (cos - 1))
            out[s:s + 2048] = np.logaddexp(np.log1p(-self.floor) + log_kde,
                                           np.log(self.floor / (4 * np.pi)))
        return out


def _elbow_directions(trace: Trace, every_s: float) -> np.ndarray:
    if trace.truth is None:
        raise DataError(f"trace '{trace.trace_id}'", "truth", "has no ground truth to learn a prior from",
                        "fit priors on simulated or motion-capture traces")
    t, e = trace.truth.t, trace.truth.elbow
    keep = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-12, every_s)).clip(0, len(t) - 1))
    e = e[keep]
    n = np.linalg.norm(e, axis=1)
    return e[n > 0] / n[n > 0, None]


def fit_prior(train_traces: Iterable[Trace], kernel_deg: float = 8.0, floor: float = 0.05,
              bin_deg: float = 1.5, every_s: float = 0.05) -> PosturePrior:
    """Learn a posture prior from the ground-truth elbows of ``train_traces``.

    Each trace contributes equally (so long traces do not dominate): its elbow directions,
    sampled every ``every_s`` seconds, are binned on a Fibonacci lattice of about ``bin_deg``
    spacing, and the bins are smoothed by a vMF kernel of width ``kernel_deg``.
    """
    if not (np.isfinite(kernel_deg) and 0.5 <= kernel_deg <= 90):
        raise ConfigError("fit_prior", "kernel_deg", f"{kernel_deg!r} is out of range",
                          "use a kernel width in [0.5, 90] degrees")
    if not (np.isfinite(floor) and 0 < floor < 1):
        raise ConfigError("fit_prior", "floor", f"{floor!r} is not in (0, 1)",
                          "use a small uniform mass such as 0.05")
    if not (np.isfinite(bin_deg) and 0.2 <= bin_deg <= kernel_deg):
        raise ConfigError("fit_prior", "bin_deg", f"{bin_deg!r} is out of range",
                          "use a bin spacing in [0.2, kernel_deg] degrees")
    if not (np.isfinite(every_s) and every_s > 0):
        raise ConfigError("fit_prior", "every_s", f"{every_s!r} is not positive", "use e.g. 0.05 s")
    traces = list(train_traces)
    if not traces:
        raise DataError("fit_prior", "train_traces", "is empty", "give at least one training trace")
    # Lattice size for the spacing: each point covers 4 pi / n sr ~ spacing^2.
    n_lat = int(np.ceil(4 * np.pi / np.radians(bin_deg) ** 2))
    lattice = fibonacci_sphere(n_lat)
    from scipy.spatial import cKDTree

    tree = cKDTree(lattice)
    mass = np.zeros(n_lat)
    for tr in traces:
        u = _elbow_directions(tr, every_s)
        if len(u) == 0:
            continue
        _, idx = tree.query(u)
        np.add.at(mass, idx, 1.0 / len(u))
    if mass.sum() <= 0:
        raise DataError("fit_prior", "train_traces", "hold no usable elbow positions",
                        "check the traces' ground truth")
    nz = np.flatnonzero(mass)
    users = tuple(sorted({tr.meta.get("user") for tr in traces}, key=str))
    return PosturePrior(centers=lattice[nz], weights=mass[nz] / mass.sum(), kernel_deg=float(kernel_deg),
                        floor=float(floor), trace_ids=tuple(tr.trace_id for tr in traces), users=users)


def leave_one_user_out(traces: Sequence[Trace]) -> Iterator[tuple[Any, list[Trace], list[Trace]]]:
    """(user, training traces of every other user, that user's traces), users in sorted order."""
    by_user: dict[Any, list[Trace]] = {}
    for tr in traces:
        if "user" not in tr.meta:
            raise DataError(f"trace '{tr.trace_id}'", "meta.user", "is missing",
                            "leave-one-user-out splits need the user of every trace")
        by_user.setdefault(tr.meta["user"], []).append(tr)
    if len(by_user) < 2:
        raise DataError("leave_one_user_out", "traces", f"hold {len(by_user)} user(s)",
                        "use a dataset with at least two users")
    for user in sorted(by_user, key=str):
        train = [tr for u, trs in by_user.items() if u != user for tr in trs]
        yield user, train, by_user[user]


def fit_loo_priors(traces: Sequence[Trace], **knobs) -> dict[Any, PosturePrior]:
    """One prior per held-out user, fitted on the other users' traces."""
    return {user: fit_prior(train, **knobs) for user, train, _ in leave_one_user_out(traces)}
