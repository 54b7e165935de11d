"""Full pair-state Viterbi, the paper's offline estimator (section 4.1; DESIGN.md 4).

The HMM is built by ``armtrak_bench.hmm_pipeline`` (grid, eq. 13 observations, point clouds,
memory check) and decoded exactly by the selected decoder:

- 'reference': ``hmm.viterbi_reference``, plain numpy broadcasting, the oracle;
- 'fast': ``hmm_fast.viterbi_fast``, a compiled exact decoder with the same path and tie-break.

Offline: the whole trace is decoded before any estimate exists, so every estimate is emitted at
the end of the trace (latency = trace end - t).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from armtrak_bench.errors import ConfigError
from armtrak_bench.estimator import Estimator
from armtrak_bench.hmm import Decoded, HmmProblem, viterbi_reference
from armtrak_bench.hmm_pipeline import HmmKnobs, path_to_estimates
from armtrak_bench.types import Estimates, Trace

DECODERS = ("reference", "fast")

REFERENCE_BYTES_PER_STATE = 8
"""The reference decoder keeps one int64 backpointer per pair state."""


def resolve_decoder(name: str, where: str = "estimator 'viterbi'") -> tuple[Callable[[HmmProblem], Decoded], int]:
    """(decode function, backpointer bytes per pair state) for a decoder name.

    'fast' imports ``armtrak_bench.hmm_fast`` lazily (numba compilation is paid only when used);
    its bytes per state are ``hmm_fast.BYTES_PER_STATE`` if it declares them, else the
    reference's 8 (a conservative memory check).
    """
    if name == "reference":
        return viterbi_reference, REFERENCE_BYTES_PER_STATE
    if name == "fast":
        try:
            module = importlib.import_module("armtrak_bench.hmm_fast")
            fn = module.viterbi_fast
        except (ImportError, AttributeError) as exc:
            raise ConfigError(where, "decoder", f"'fast' is not available ({exc})",
                              "use decoder=reference until armtrak_bench.hmm_fast.viterbi_fast "
                              "exists") from None
        return fn, int(getattr(module, "BYTES_PER_STATE", REFERENCE_BYTES_PER_STATE))
    raise ConfigError(where, "decoder", f"{name!r} is unknown",
                      f"set estimator.decoder to one of {', '.join(DECODERS)}")


@dataclass(frozen=True)
class Viterbi(HmmKnobs, Estimator):
    """Exact MAP elbow path of the pair-state HMM over the whole trace."""

    name: ClassVar[str] = "viterbi"

    decoder: str = "fast"
    """'fast' (hmm_fast.viterbi_fast: compiled, exact, same path as the reference) or
    'reference' (hmm.viterbi_reference, the plain oracle)."""

    def __post_init__(self):
        HmmKnobs.__post_init__(self)
        resolve_decoder(self.decoder, f"estimator '{self.name}'")  # fail at configuration time

    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        decode, bytes_per_state = resolve_decoder(self.decoder, f"estimator '{self.name}'")
        budget = int(self.memory_budget_gb * 1e9)
        if self.decoder == "fast":
            # The fast decoder checkpoints to stay inside the budget: check what it will keep.
            from armtrak_bench import hmm_fast

            problem, obs, grid = self.build_problem(trace, bytes_per_state=0,
                                                    memory_need=hmm_fast.decode_memory_bytes)
            decoded = decode(problem, memory_budget_bytes=budget, threads=self.threads)
        else:
            problem, obs, grid = self.build_problem(trace, bytes_per_state)
            decoded = decode(problem)
        # empty_clouds: steps whose cloud was empty or unreachable from the previous one
        # (hmm_pipeline.unlink_inconsistent_clouds), decoded over the whole grid.
        info = {"decoder": self.decoder, "n_steps": problem.n_steps, "n_points": problem.n_points,
                "lattice_resets": len(decoded.resets), "empty_clouds": len(problem.empty_steps),
                "score": float(decoded.score)}
        # Offline: nothing is known before the whole trace has been seen.
        return path_to_estimates(decoded.path, obs, grid, trace,
                                 emitted_at=float(trace.torso.t[-1]), info=info)
