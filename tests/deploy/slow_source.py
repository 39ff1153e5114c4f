"""A stream source that reports its address slowly (importable by the stream process)."""

from __future__ import annotations

import time

from bwm.deploy.sources import WebSocketSource


class SlowToReport(WebSocketSource):
    """Each read of `host` takes 0.5 s: the process's other threads are well under way first."""

    @property
    def host(self) -> str:
        time.sleep(0.5)
        return self._host

    @host.setter
    def host(self, value: str) -> None:
        self._host = value
