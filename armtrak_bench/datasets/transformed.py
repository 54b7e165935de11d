"""A dataset seen through a chain of transforms (fault injection, issue 7).

``TransformedDataset(base, transforms, seed)`` serves the base dataset's traces with each
transform applied in order. Its ``version`` extends the base version with a hash of the
transforms' classes and knobs and of the seed, so caches and result keys of a faulty run never
collide with the clean run (an empty chain keeps the base version: the data are the same).

Each trace gets its own generator, seeded from (seed, trace id) through a stable hash, so a
trace's faults do not depend on which other traces were loaded, or in which order.
"""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Sequence

import numpy as np

from armtrak_bench.errors import ConfigError
from armtrak_bench.hashing import text_digest, text_int64
from armtrak_bench.datasets.faults import Fault, apply_chain
from armtrak_bench.types import Trace
from armtrak_bench.datasets.base import Dataset


def _stable_int(text: str) -> int:
    return text_int64(text)


def chain_key(transforms: Sequence[Fault], seed: int) -> str:
    """A short hash naming the chain (classes, knobs, order) and its seed."""
    # The class name, not its module path: moving code must not rename the data (issue 16).
    desc = [{"class": type(t).__qualname__, "params": t.params()} for t in transforms]
    return text_digest(json.dumps({"seed": seed, "transforms": desc}, sort_keys=True), 12)


class TransformedDataset(Dataset):
    """``base`` with ``transforms`` (objects with ``apply(trace, rng) -> Trace`` and ``params()``)
    applied to every trace, in order."""

    def __init__(self, base: Dataset, transforms: Sequence[Fault], seed: int = 0,
                 label: str = "faults"):
        """``seed`` seeds the transforms' randomness; ``label`` names the chain in the version
        (e.g. the config name 'dropout'); it must be a safe identifier."""
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError("faults", "seed", f"{seed!r} is not an integer >= 0",
                              "set faults.seed to a non-negative integer")
        if not label.replace("_", "").replace("-", "").isalnum():
            raise ConfigError("faults", "name", f"{label!r} is not a safe identifier",
                              "use letters, digits, '-' and '_'")
        for t in transforms:
            if not (callable(getattr(t, "apply", None)) and callable(getattr(t, "params", None))):
                raise ConfigError("faults", "transforms", f"{t!r} is not a transform",
                                  "give objects with apply(trace, rng) and params()")
        self.base = base
        self.transforms = tuple(transforms)
        self.seed = int(seed)
        self.label = label
        self.name = base.name

    @property
    def version(self) -> str:
        if not self.transforms:
            return self.base.version
        return f"{self.base.version}+{self.label}-{chain_key(self.transforms, self.seed)}"

    def trace_ids(self) -> list[str]:
        return self.base.trace_ids()

    def rng_for(self, trace_id: str) -> np.random.Generator:
        """The generator that drives the transforms of one trace."""
        return np.random.default_rng([self.seed, _stable_int(trace_id)])

    def load(self, trace_id: str) -> Trace:
        trace = self.base.load(trace_id)
        if not self.transforms:
            return trace
        out = apply_chain(trace, self.transforms, self.rng_for(trace_id))
        meta = dict(out.meta)
        meta["dataset_version"] = self.version
        return replace(out, meta=meta)

    def __repr__(self) -> str:
        return f"TransformedDataset({self.base!r}, {list(self.transforms)!r}, seed={self.seed})"


def from_config(base: Dataset, cfg) -> Dataset:
    """``base`` with the fault chain of a ``faults`` config entry ({name, seed, transforms}).

    Returns ``base`` itself for an empty chain, so that the clean run keeps its keys.
    """
    from armtrak_bench.datasets.faults import chain_from_config

    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    chain = chain_from_config(cfg.get("transforms"))
    if not chain:
        return base
    return TransformedDataset(base, chain, seed=cfg.get("seed", 0), label=cfg.get("name", "faults"))
