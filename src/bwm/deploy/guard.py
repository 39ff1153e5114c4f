"""What guards the command stream server: where it may listen, who may talk, how much.

- It listens on loopback unless told otherwise; another address needs a shared token
  (`--token` or `BWM_SERVE_TOKEN`), which each client sends first as
  `{"type": "hello", "token": "..."}`; a client without it is closed (code 1008).
- Each connection may send `rate_hz` messages a second on average, in bursts of `burst`; the
  excess is dropped before it is parsed, so a flood costs the server thread little and the
  control loop nothing. Messages over `max_message_bytes` close that connection (code 1009).
- At most `max_connections` clients at once; the newest one drives the robot.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import os
import time
from dataclasses import dataclass

TOKEN_ENV = "BWM_SERVE_TOKEN"
"""Environment variable holding the stream token (so it stays out of the process list)."""


@dataclass(frozen=True, kw_only=True)
class StreamLimits:
    """Limits of the WebSocket command stream."""

    max_message_bytes: int = 65536
    """Largest message accepted (a frame is about 1 KB of JSON); bigger closes the connection."""
    max_queued_messages: int = 1024
    """Valid messages kept between two polls; older ones are dropped (counted as overflow)."""
    rate_hz: float = 200.0
    """Average messages per second a connection may send (the stream is 50 Hz: 4x headroom)."""
    burst: int = 100
    """Messages a connection may send at once above the average (a reconnect's catch-up)."""
    max_connections: int = 4
    """Clients connected at once; more are closed at once (code 1013)."""
    hello_timeout_s: float = 2.0
    """Time a client has to send its token when one is required."""

    def __post_init__(self) -> None:
        if min(self.max_message_bytes, self.max_queued_messages, self.burst) < 1:
            raise ValueError("message size, queue and burst limits must be >= 1")
        if self.rate_hz <= 0 or self.max_connections < 1 or self.hello_timeout_s <= 0:
            raise ValueError("rate, connection count and hello timeout must be positive")


def is_loopback(host: str) -> bool:
    """True for `localhost` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve_token(token: str | None) -> str | None:
    """The token given, else `BWM_SERVE_TOKEN`, else None (an empty string counts as none)."""
    token = token if token is not None else os.environ.get(TOKEN_ENV)
    return token or None


BIND_FIX = (
    f"set a shared token with --token or {TOKEN_ENV} (clients send it first), or stay on 127.0.0.1"
)
"""What to do when `check_bind` refuses."""


def check_bind(host: str, token: str | None) -> None:
    """Refuse to listen beyond loopback without a token (ValueError: the problem)."""
    if token is None and not is_loopback(host):
        raise ValueError(
            f"listening on {host} without a token lets anyone who reaches it drive the robot"
        )


def hello_ok(message: object, token: str) -> bool:
    """True when `message` is `{"type": "hello", "token": token}` (compared in constant time)."""
    if not isinstance(message, str) or len(message) > 4096:
        return False
    try:
        msg = json.loads(message)
    except (ValueError, RecursionError):
        return False
    if not isinstance(msg, dict) or msg.get("type") != "hello":
        return False
    sent = msg.get("token")
    return isinstance(sent, str) and hmac.compare_digest(sent.encode(), token.encode())


class RateLimiter:
    """A token bucket: `allow()` is True for at most `burst` + `rate_hz` x elapsed calls."""

    def __init__(self, rate_hz: float, burst: int) -> None:
        """Start full."""
        self.rate_hz, self.burst = rate_hz, float(burst)
        self._level = float(burst)
        self._t = time.monotonic()

    def allow(self) -> bool:
        """Take one message's worth; False when the bucket is empty."""
        now = time.monotonic()
        self._level = min(self.burst, self._level + (now - self._t) * self.rate_hz)
        self._t = now
        if self._level < 1.0:
            return False
        self._level -= 1.0
        return True
