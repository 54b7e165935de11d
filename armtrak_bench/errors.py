"""One error type for bad input, so that users see what is wrong, where, and how to fix it."""

from __future__ import annotations


class ArmtrakError(Exception):
    """Bad input or configuration.

    The message always names where the problem is (a file, a config key), which field, and a fix,
    so that the CLI can print it without a traceback.
    """

    def __init__(self, where: str, field: str, problem: str, fix: str):
        self.where = where
        self.field = field
        self.problem = problem
        self.fix = fix
        super().__init__(f"{where}: field '{field}': {problem}. Fix: {fix}")


class ConfigError(ArmtrakError):
    """A knob, estimator or dataset that is unknown or out of range."""


class DataError(ArmtrakError):
    """A recording, file or trace that cannot be used as it is."""


class MemoryBudgetError(ArmtrakError):
    """A computation refused before allocating because its estimated memory exceeds the budget."""
