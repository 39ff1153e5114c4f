"""One error type for bad user input, so the CLI can print it without a traceback."""

from __future__ import annotations

from pathlib import Path


class BwmInputError(ValueError):
    """A file or argument the user supplied cannot be used; the message says how to fix it."""

    def __init__(self, source: str | Path | None, problem: str, fix: str) -> None:
        self.source = None if source is None else str(source)
        self.problem = problem
        self.fix = fix
        where = f"{self.source}: " if self.source else ""
        super().__init__(f"{where}{problem}. Fix: {fix}")

    def __reduce__(self):
        """Rebuilt from its three parts (it crosses process pools, e.g. evaluation workers)."""
        return type(self), (self.source, self.problem, self.fix)
