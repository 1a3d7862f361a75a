"""The two ways a run can fail: bad input (exit 2) and a failed simulation (exit 1)."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad input: the message is one line naming the key path, the bad value and what is allowed."""


class SimulationError(RuntimeError):
    """The simulation diverged (NaN/inf) or a particle escaped; the message names the step/frame."""

    def __init__(self, message: str, step: int | None = None):
        super().__init__(message)
        self.step = step
