"""The emergency stop over a WebSocket: `{"type": "estop"}` puts the robot in damping.

`bwm deploy --estop-port PORT` listens (loopback by default; beyond it only with a token, which
a client sends first as `{"type": "hello", "token": ...}`, as for `bwm serve`). Every client
that sends `{"type": "estop"}` gets `{"type": "estop", "ok": true}` back once the stop is
requested; anything else is ignored. A stop is only ever a stop: no message here can move the
robot.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable

from bwm.deploy.guard import check_bind, hello_ok

MAX_MESSAGE_BYTES = 4096
"""Longer messages close the connection."""


def is_estop(message: object) -> bool:
    """True for the text `{"type": "estop"}` (extra fields allowed)."""
    if not isinstance(message, str) or len(message) > MAX_MESSAGE_BYTES:
        return False
    try:
        msg = json.loads(message)
    except (ValueError, RecursionError):
        return False
    return isinstance(msg, dict) and msg.get("type") == "estop"


class EstopServer:
    """A WebSocket server in a daemon thread calling `on_estop("WebSocket")` per stop message."""

    def __init__(
        self, on_estop: Callable[[str], None], host: str, port: int, token: str | None
    ) -> None:
        """Bind now (OSError: the port is taken; ValueError: no token beyond loopback)."""
        from websockets.sync.server import serve

        check_bind(host, token)
        self.on_estop, self.token = on_estop, token
        self.stops = 0
        self._server = serve(self._handle, host, port, max_size=MAX_MESSAGE_BYTES)
        self.port = self._server.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def _handle(self, conn) -> None:
        try:
            if self.token is not None and not hello_ok(conn.recv(timeout=5.0), self.token):
                return
            for message in conn:
                if is_estop(message):
                    self.stops += 1
                    self.on_estop("WebSocket")
                    conn.send(json.dumps({"type": "estop", "ok": True}))
        except Exception:  # a client's failure never reaches the robot's loop
            return

    def close(self) -> None:
        """Stop listening."""
        self._server.shutdown()
        self._thread.join(2.0)
