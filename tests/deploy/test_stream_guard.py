"""The command stream under abuse: where it listens, the token, size, rate and connection
limits, reconnects; every dropped message or refused connection is counted by reason."""

from __future__ import annotations

import json
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import bwm.deploy.guard as guard
from bwm.cli import main
from bwm.deploy.guard import RateLimiter, StreamLimits, check_bind, hello_ok, is_loopback
from bwm.deploy.sources import WebSocketSource

J = 29


def frame(seq: int) -> str:
    return json.dumps(
        {
            "type": "frame",
            "seq": seq,
            "root_pos": [0.0, 0.0, 0.79],
            "root_quat": [1.0, 0.0, 0.0, 0.0],
            "joint_pos": [0.0] * J,
        }
    )


def wait_for(predicate, timeout_s: float = 5.0) -> None:
    """Poll until the server thread has handled what was sent (no timing is asserted)."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("the server did not get there")
        time.sleep(0.01)


@pytest.fixture
def source(request):
    kw = getattr(request, "param", {})
    src = WebSocketSource(J, port=0, **kw)
    yield src
    src.close()


def test_loopback_is_recognised():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.5.0.1", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.168.1.5", "::", "example.org"))


def test_another_address_needs_a_token(monkeypatch, capsys):
    with pytest.raises(ValueError, match="without a token"):
        check_bind("0.0.0.0", None)
    check_bind("0.0.0.0", "secret")
    check_bind("127.0.0.1", None)
    with pytest.raises(ValueError, match="without a token"):
        WebSocketSource(J, host="0.0.0.0", port=0)
    monkeypatch.delenv(guard.TOKEN_ENV, raising=False)
    # Refused before the checkpoint is even opened (it does not exist).
    assert main(["serve", "missing.pt", "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--token" in err and guard.TOKEN_ENV in err


def test_token_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv(guard.TOKEN_ENV, "from-env")
    assert guard.resolve_token(None) == "from-env"
    assert guard.resolve_token("given") == "given"
    monkeypatch.setenv(guard.TOKEN_ENV, "")
    assert guard.resolve_token(None) is None


def test_hello_is_checked_exactly():
    assert hello_ok('{"type": "hello", "token": "s3"}', "s3")
    for bad in ('{"type": "hello", "token": "s4"}', '{"type": "hello"}', "s3", b"s3", None):
        assert not hello_ok(bad, "s3")
    assert not hello_ok('{"type": "hello", "token": "' + "x" * 5000 + '"}', "x" * 5000)


@pytest.mark.parametrize("source", [{"token": "s3cret"}], indirect=True)
def test_clients_without_the_token_are_closed_and_counted(source):
    for first in (frame(0), json.dumps({"type": "hello", "token": "guess"})):
        with connect(source.url) as ws:
            ws.send(first)
            with pytest.raises(ConnectionClosed):
                ws.recv(timeout=5)
    wait_for(lambda: source.stats.rejected["auth"] == 2)
    with connect(source.url) as ws:
        ws.send(json.dumps({"type": "hello", "token": "s3cret"}))
        for s in range(3):
            ws.send(frame(s))
    wait_for(lambda: source.stats.accepted == 3)
    assert len(source.poll().frames) == 3


def test_an_oversized_message_closes_only_that_connection(source):
    with connect(source.url, max_size=None) as ws:
        ws.send(frame(0))
        ws.send("x" * (StreamLimits().max_message_bytes + 1))
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=5)
    wait_for(lambda: source.stats.rejected["oversized"] == 1)
    with connect(source.url) as ws:
        ws.send(frame(0))  # a new connection numbers its own frames
    wait_for(lambda: source.stats.accepted == 2)


@pytest.mark.parametrize(
    "source", [{"limits": StreamLimits(rate_hz=50.0, burst=20)}], indirect=True
)
def test_a_flood_is_dropped_before_parsing_and_every_message_counted(source):
    sent = 400
    start = time.monotonic()
    with connect(source.url) as ws:
        for s in range(sent):
            ws.send(frame(s) if s % 2 else "{garbage")
    wait_for(lambda: source.stats.accepted + source.stats.num_rejected == sent)
    elapsed = time.monotonic() - start + 0.1
    admitted = sent - source.stats.rejected["rate_limited"]
    assert 20 <= admitted <= 20 + 50.0 * elapsed + 1
    assert source.stats.rejected["json"] + source.stats.accepted == admitted


def test_the_newest_connection_drives_and_restarts_its_seq(source):
    first = connect(source.url)
    first.send(frame(10))
    wait_for(lambda: source.stats.accepted == 1)
    with connect(source.url) as second:
        wait_for(lambda: source.stats.rejected["replaced"] == 1)
        with pytest.raises(ConnectionClosed):
            first.recv(timeout=5)
        second.send(frame(0))  # below the first client's 10: fine on its own connection
        wait_for(lambda: source.stats.accepted == 2)
    assert [f.joint_pos.shape for f in source.poll().frames] == [(J,), (J,)]


@pytest.mark.parametrize(
    "source", [{"token": "t", "limits": StreamLimits(max_connections=2)}], indirect=True
)
def test_silent_connections_over_the_limit_are_refused(source):
    a, b = connect(source.url), connect(source.url)  # neither sends its token
    try:
        wait_for(lambda: source.stats.connections == 2)
        with connect(source.url) as c, pytest.raises(ConnectionClosed):
            c.recv(timeout=5)
        wait_for(lambda: source.stats.rejected["too_many_connections"] == 1)
    finally:
        a.close()
        b.close()


def test_rate_limiter_is_a_token_bucket(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(guard.time, "monotonic", lambda: now[0])
    bucket = RateLimiter(rate_hz=10.0, burst=3)
    assert [bucket.allow() for _ in range(4)] == [True, True, True, False]
    now[0] += 0.25  # 2.5 messages' worth
    assert [bucket.allow() for _ in range(3)] == [True, True, False]
    now[0] += 100.0  # refills to the burst, not beyond
    assert sum(bucket.allow() for _ in range(10)) == 3
