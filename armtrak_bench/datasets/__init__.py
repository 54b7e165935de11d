"""Datasets: simulated and recorded data behind one reader interface (``Dataset.traces()``)."""

from .base import Dataset

__all__ = ["Dataset"]
