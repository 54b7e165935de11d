"""Datasets: simulated and recorded data behind one reader interface (``Dataset.traces()``)."""

from armtrak_bench.datasets.base import Dataset

__all__ = ["Dataset"]
