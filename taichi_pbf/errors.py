"""The two ways a run can fail: bad input (exit 2) and a failed simulation (exit 1)."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad input: one line naming the key path, the bad value and what is allowed.

    `ConfigError(detail, path="sim.h")` reads "sim.h: <detail>"; `.path` is the key path the
    error is about (as the message writes it, e.g. `scene.blocks[0].count`) and `.detail` the
    rest, so a caller that re-words an error (the sweep spec adds its file and line) needs no
    message parsing. Errors about no single key (a missing file) have `path` None.
    """

    def __init__(self, detail: str, path: str | None = None):
        super().__init__(f"{path}: {detail}" if path else detail)
        self.path, self.detail = path, detail

    def __reduce__(self):  # keep the path when a worker process sends the error back
        return type(self), (self.detail, self.path)


class SimulationError(RuntimeError):
    """The simulation diverged (NaN/inf) or a particle escaped; the message names the step/frame."""

    def __init__(self, message: str, step: int | None = None):
        super().__init__(message)
        self.step = step
