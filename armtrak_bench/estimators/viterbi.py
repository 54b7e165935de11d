"""Full pair-state Viterbi, the paper's offline estimator (section 4.1; docs/conventions.md sec. 5).

The HMM is built by ``armtrak_bench.hmm.pipeline`` (grid, eq. 13 observations, point clouds,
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

from armtrak_bench.hmm import torso_accel
from armtrak_bench.errors import ConfigError
from armtrak_bench.estimator import Estimator
from armtrak_bench.hmm.problem import Decoded, HmmProblem, check_memory, viterbi_reference
from armtrak_bench.hmm.pipeline import HmmKnobs, check_threads_knob, path_to_estimates
from armtrak_bench.types import Estimates, Trace

DECODERS = ("reference", "fast")

REFERENCE_BYTES_PER_STATE = 8
"""The reference decoder keeps one int64 backpointer per pair state."""


def resolve_decoder(name: str, where: str = "estimator 'viterbi'") -> tuple[Callable[[HmmProblem], Decoded], int]:
    """(decode function, backpointer bytes per pair state) for a decoder name.

    'fast' imports ``armtrak_bench.hmm.compiled`` lazily (numba compilation is paid only when used);
    its bytes per state are ``hmm_fast.BYTES_PER_STATE`` if it declares them, else the
    reference's 8 (a conservative memory check).
    """
    if name == "reference":
        return viterbi_reference, REFERENCE_BYTES_PER_STATE
    if name == "fast":
        try:
            module = importlib.import_module("armtrak_bench.hmm.compiled")
            fn = module.viterbi_fast
        except (ImportError, AttributeError) as exc:
            raise ConfigError(where, "decoder", f"'fast' is not available ({exc})",
                              "use decoder=reference until armtrak_bench.hmm.compiled.viterbi_fast "
                              "exists") from None
        return fn, int(getattr(module, "BYTES_PER_STATE", REFERENCE_BYTES_PER_STATE))
    raise ConfigError(where, "decoder", f"{name!r} is unknown",
                      f"set estimator.decoder to one of {', '.join(DECODERS)}")


@dataclass(frozen=True)
class Viterbi(HmmKnobs, Estimator):
    """Exact MAP elbow path of the pair-state HMM over the whole trace."""

    name: ClassVar[str] = "viterbi"
    test_settings: ClassVar[dict] = {"grid_spacing_cm": 8.0, "lookup_angle_step_deg": 20.0}  # cheap: conformance test
    torso_model_supported: ClassVar[bool] = True

    decoder: str = "fast"
    """'fast' (hmm_fast.viterbi_fast: compiled, exact, same path as the reference) or
    'reference' (hmm.viterbi_reference, the plain oracle)."""
    threads: int = 1
    """decoder='fast' only: threads of the compiled step kernel (``hmm_fast.decode_threads``): 1,
    one core as before; 0, the machine's cores shared among parallel workers; n > 0, n threads
    (at most numba's pool). The path and score do not depend on it."""

    def __post_init__(self):
        HmmKnobs.__post_init__(self)
        resolve_decoder(self.decoder, f"estimator '{self.name}'")  # fail at configuration time
        check_threads_knob(self)

    def estimate(self, trace: Trace, rng: np.random.Generator) -> Estimates:
        trace, frame_info = self.frame_corrected(trace, rng)  # docs/torso_model.md
        decode, bytes_per_state = resolve_decoder(self.decoder, f"estimator '{self.name}'")
        budget = int(self.memory_budget_gb * 1e9)
        if self.decoder == "fast":
            # The fast decoder checkpoints to stay inside the budget: check what it will keep.
            from armtrak_bench.hmm import compiled as hmm_fast

            problem, obs, grid = self.build_problem(trace, bytes_per_state=0,
                                                    memory_need=hmm_fast.decode_memory_bytes)
            run = lambda p: decode(p, memory_budget_bytes=budget, threads=self.threads)  # noqa: E731
        else:
            problem, obs, grid = self.build_problem(trace, bytes_per_state)
            run = decode
        torso_info = {}
        prior = self.torso_prior()
        if prior is None:
            decoded = run(problem)
        else:
            # docs/torso_model.md: the shoulder's acceleration as a latent AR(1) process.
            if self.torso_mode in ("joint", "em"):
                if self.torso_mode == "joint":
                    fit = torso_accel.alternate_viterbi(problem, run, prior, self.torso_iterations,
                                                      fit_prior=self.torso_prior_fitter())
                else:  # the E-steps keep forward and backward messages: 16 bytes per pair state
                    check_memory(problem, 16, budget, what=self.name)
                    fit = torso_accel.em_then_viterbi(problem, run, prior, self.torso_iterations,
                                                    fit_prior=self.torso_prior_fitter())
                decoded = fit.decoded
                torso_info = {"torso_iterations": fit.iterations, "torso_objective": list(fit.objective)}
            else:
                s = torso_accel.highpass_torso(problem, prior)
                problem = torso_accel.with_torso(problem, s)
                decoded = run(problem)
                fit = torso_accel.TorsoFit(s=s, problem=problem, decoded=decoded)
            torso_info.update(self.torso_fit_info(fit))  # the rms, and the prior this trace chose if fitted
        # empty_clouds: steps whose cloud was empty or unreachable from the previous one
        # (hmm_pipeline.unlink_inconsistent_clouds), decoded over the whole grid.
        info = {"decoder": self.decoder, "n_steps": problem.n_steps, "n_points": problem.n_points,
                "lattice_resets": len(decoded.resets), "empty_clouds": len(problem.empty_steps),
                "score": float(decoded.score), **torso_info, **frame_info}
        # Offline: nothing is known before the whole trace has been seen.
        return path_to_estimates(decoded.path, obs, grid, trace,
                                 emitted_at=float(trace.torso.t[-1]), info=info)
