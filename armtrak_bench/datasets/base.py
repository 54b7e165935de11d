"""The dataset contract: a named, versioned, deterministic source of traces."""

from __future__ import annotations

import abc
from typing import ClassVar, Iterator

from armtrak_bench.types import Trace


class Dataset(abc.ABC):
    """A deterministic collection of traces.

    ``name`` and ``version`` enter every result's key: bump ``version`` whenever a change would
    alter the traces (generator, loader, resampling), so that caches and results never go stale.
    """

    name: ClassVar[str] = "dataset"
    test_settings: ClassVar[dict] = {}
    """Knob values that make the dataset cheap for the conformance test (a subset), set on each
    class by its author: framework code never names a dataset's knobs."""

    @property
    @abc.abstractmethod
    def version(self) -> str:
        """Identifies the traces produced, including the knobs that shape them."""

    @abc.abstractmethod
    def trace_ids(self) -> list[str]:
        """The ids of the traces, in a fixed order."""

    @abc.abstractmethod
    def load(self, trace_id: str) -> Trace:
        """One trace by id (generated or read; may be served from the on-disk cache)."""

    def traces(self) -> Iterator[Trace]:
        for trace_id in self.trace_ids():
            yield self.load(trace_id)

    def __len__(self) -> int:
        return len(self.trace_ids())
