"""A spawned worker process talking to its parent through two channels, with a start handshake.

The live loop keeps work that can arrive at any rate (a network stream, its parsing, IK) out of
its own interpreter, whose lock it needs every 20 ms: such work runs in a worker process. The
parent writes to the worker's bounded `inbox` and reads its `outbox` without blocking
(`get_nowait`), or waiting with a timeout (`get`: the loop's arrival ticks wait for the next
frame this way), so the loop's side of the exchange costs one pipe read, whatever the worker
does. The outbox is a `Channel`: the worker's thread that puts a message writes it to the pipe
itself, where a `multiprocessing.Queue` hands it to a feeder thread first (one more thread to
wake on the way of every frame to the loop).

Protocol: the worker's `main(*args, inbox, outbox, ready)` builds what it needs and calls
`ready(info)` once (the parent's constructor waits for it and returns `info`); the parent's
`close()` puts None in the inbox, and `main` returns; the worker then puts None in the outbox.
An exception before `ready` reaches the parent as the same kind of exception (OSError for a
port in use, ValueError, else RuntimeError), with the worker's message.
"""

from __future__ import annotations

import multiprocessing
import queue
import time
from collections.abc import Callable
from typing import Any

_READY, _FAILED = "ready", "failed"


class Channel:
    """A one-way pipe of at most `maxsize` messages in flight; `put` writes in the caller's thread.

    The `multiprocessing.Queue` interface the worker uses (`put`, `get`, `get_nowait`, raising
    `queue.Empty`), without the feeder thread: a full channel makes `put` wait until the reader
    takes a message. Any number of threads of one process may put; one process reads.
    """

    def __init__(self, ctx, maxsize: int = 0) -> None:
        """A channel in multiprocessing context `ctx`.

        Args:
            ctx: A `multiprocessing` context (the worker's: spawn).
            maxsize: Messages in flight at most (0: no count; the pipe's buffer still bounds the
                bytes, so a writer waits when the reader takes nothing for long).
        """
        self._reader, self._writer = ctx.Pipe(duplex=False)
        self._slots = ctx.BoundedSemaphore(maxsize) if maxsize > 0 else None
        self._write_lock = ctx.Lock()

    def put(self, message: Any) -> None:
        """Send `message` (picklable), waiting while `maxsize` messages are unread."""
        if self._slots is not None:
            self._slots.acquire()
        self._send(message)

    def offer(self, make: Callable[[], Any]) -> bool:
        """Send `make()`'s message if a slot is free now (never waits); False if none was.

        The message is made only once the slot is held, so a caller can drain what it sends
        (a `make` returning None sends nothing and frees the slot).
        """
        if self._slots is not None and not self._slots.acquire(block=False):
            return False
        message = make()
        if message is None:
            if self._slots is not None:
                self._slots.release()
            return True
        self._send(message)
        return True

    def _send(self, message: Any) -> None:
        with self._write_lock:  # one whole message at a time, whichever thread sends
            self._writer.send(message)

    def get(self, timeout: float | None = None) -> Any:
        """The next message, waiting up to `timeout` seconds (None: for ever).

        Raises:
            queue.Empty: Nothing came in time.
        """
        try:
            if not self._reader.poll(timeout):
                raise queue.Empty
            message = self._reader.recv()
        except (EOFError, OSError):  # the writer is gone: nothing more will come
            raise queue.Empty from None
        if self._slots is not None:
            self._slots.release()
        return message

    def get_nowait(self) -> Any:
        """The next message if one is there; raises `queue.Empty` at once otherwise."""
        return self.get(0.0)


class Worker:
    """A daemon process running `main` (a module-level function) until `close()`."""

    def __init__(
        self,
        main: Callable[..., None],
        args: tuple = (),
        *,
        inbox_size: int = 0,
        outbox_size: int = 0,
        start_timeout_s: float = 120.0,
    ) -> None:
        """Spawn the process and wait until `main` calls `ready`.

        Args:
            main: Called in the worker as `main(*args, inbox=, outbox=, ready=)`.
            args: Its positional arguments (picklable).
            inbox_size: Bound of the parent-to-worker queue (0: unbounded).
            outbox_size: Bound of the worker-to-parent queue (0: unbounded); a full one makes
                the worker wait, not the parent.
            start_timeout_s: How long `main` may take to call `ready`.

        Raises:
            OSError, ValueError, RuntimeError: `main` failed before `ready` (its message).
        """
        ctx = multiprocessing.get_context("spawn")  # no fork of a process running threads
        self.inbox = ctx.Queue(maxsize=inbox_size)
        self.outbox = Channel(ctx, outbox_size)
        self.process = ctx.Process(
            target=_run, args=(main, args, self.inbox, self.outbox), daemon=True
        )
        self.process.start()
        try:
            first = self.outbox.get(timeout=start_timeout_s)
        except queue.Empty:
            self.process.terminate()
            raise RuntimeError(f"the worker did not start within {start_timeout_s:g} s") from None
        if first[0] == _FAILED:
            self.process.join(timeout=5.0)
            kind = {"OSError": OSError, "ValueError": ValueError}.get(first[1], RuntimeError)
            raise kind(first[2])
        self.info: Any = first[1]
        """What the worker passed to `ready`."""

    @property
    def alive(self) -> bool:
        """The process is still running (False after a crash or `close`)."""
        return self.process.is_alive()

    def get_nowait(self) -> Any:
        """The worker's next message; raises `queue.Empty` at once when there is none."""
        return self.outbox.get_nowait()

    def get(self, timeout_s: float) -> Any:
        """The worker's next message, waiting up to `timeout_s` for it.

        The wait sleeps on the queue's pipe; raises `queue.Empty` when nothing came in time.
        """
        return self.outbox.get(timeout=timeout_s)

    def close(self, timeout_s: float = 10.0) -> list:
        """Ask the worker to stop; returns what it sent until it stopped (killed if it hangs)."""
        rest = []
        if self.process.is_alive():
            self.inbox.put(None)
            deadline = time.monotonic() + timeout_s
            while (left := deadline - time.monotonic()) > 0:
                try:
                    item = self.outbox.get(timeout=left)
                except queue.Empty:
                    break
                if item is None:
                    break
                rest.append(item)
        self.process.join(timeout=1.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5.0)
        return rest


def _run(main, args, inbox, outbox) -> None:
    started = []

    def ready(info: Any = None) -> None:
        started.append(True)
        outbox.put((_READY, info))

    try:
        main(*args, inbox=inbox, outbox=outbox, ready=ready)
    except Exception as exc:
        if started:
            raise
        kind = next((k.__name__ for k in (OSError, ValueError) if isinstance(exc, k)), "")
        outbox.put((_FAILED, kind, f"{type(exc).__name__}: {exc}"))
        return
    outbox.put(None)
