"""R_safe from the command line while the loop runs: type `2.5`, `r_safe 2.5` or `inf` + Enter."""

from __future__ import annotations

import math
import threading
from typing import TextIO

from bwm.deploy.loop import LiveLoop


def parse_console_line(line: str) -> float | None:
    """The radius a console line asks for, or None when the line is not a valid request."""
    words = line.strip().lower().split()
    if words[:1] in (["r_safe"], ["r"]):
        words = words[1:]
    if len(words) != 1:
        return None
    try:
        value = float(words[0])
    except ValueError:
        return None
    return None if math.isnan(value) or value < 0 else value


class ConsoleControl:
    """A daemon thread reading lines from `stream` and requesting R_safe on `loop`."""

    def __init__(self, loop: LiveLoop, stream: TextIO, echo: TextIO | None = None) -> None:
        """Remember where to read from; `start` begins reading."""
        self.loop, self.stream, self.echo = loop, stream, echo
        self.applied: list[float] = []
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> ConsoleControl:
        """Start reading (ends by itself at end of input)."""
        self._thread.start()
        return self

    def join(self, timeout_s: float = 5.0) -> None:
        """Wait for the end of input."""
        self._thread.join(timeout_s)

    def _run(self) -> None:
        for line in self.stream:
            value = parse_console_line(line)
            if value is None:
                if line.strip() and self.echo is not None:
                    self.echo.write(f"ignored {line.strip()!r}: type a radius like 2.5 or inf\n")
                continue
            self.loop.request_r_safe(value)
            self.applied.append(value)
            if self.echo is not None:
                self.echo.write(f"R_safe -> {value:g} from the next step\n")
