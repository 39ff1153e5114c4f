"""Where the live loop runs: one core of its own, optionally under real-time scheduling.

A robot's computer runs the 50 Hz loop on a core nothing else uses, at a real-time priority,
so that no other work preempts a step (a preempted step delays every frame waiting for it).
`pin_loop` does this for the calling thread (and the threads it starts later). The stream's
own process (`bwm.deploy.stream_process`), which receives, checks and retargets frames, then
belongs on the other cores (`other_cores`): there its IK of the next frame runs while the loop
steps, instead of waiting for the step to end on the loop's core.
"""

from __future__ import annotations

import contextlib
import os


def available_cores() -> frozenset[int]:
    """The cores this process may run on (all of the machine's where affinity is unknown)."""
    if hasattr(os, "sched_getaffinity"):
        return frozenset(os.sched_getaffinity(0))
    return frozenset(range(os.cpu_count() or 1))


def other_cores(cpu: int | None) -> frozenset[int] | None:
    """The available cores but `cpu`: where the stream's process goes when the loop has `cpu`.

    Returns:
        None when `cpu` is None (nothing pinned) or no other core is available (then the
        stream's process shares the loop's core, as without pinning).
    """
    if cpu is None:
        return None
    return available_cores() - {cpu} or None


def check_core(cpu: int) -> None:
    """Raise ValueError unless the calling thread can be pinned to core `cpu`."""
    if not hasattr(os, "sched_setaffinity"):
        raise ValueError("this system cannot pin threads to cores")
    if cpu not in available_cores():
        raise ValueError(f"core {cpu} is not available (cores: {sorted(available_cores())})")


def pin_loop(cpu: int | None, rt_priority: int | None) -> None:
    """Pin the calling thread to `cpu` and/or run it under SCHED_FIFO at `rt_priority`.

    Threads the caller starts afterwards inherit both.

    Args:
        cpu: Core to run on (None: leave the affinity as it is).
        rt_priority: SCHED_FIFO priority, 1-99 (None: leave the scheduling as it is).

    Raises:
        ValueError: `cpu` cannot be pinned to (`check_core`).
        PermissionError: SCHED_FIFO was refused (it needs root or CAP_SYS_NICE).
    """
    if cpu is not None:
        check_core(cpu)
        os.sched_setaffinity(0, {cpu})
    if rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except (OSError, AttributeError) as exc:
            raise PermissionError(f"cannot switch to SCHED_FIFO ({exc})") from None


def pin_process(cpus: frozenset[int]) -> None:
    """Move the calling process, all its threads included, to `cpus`.

    Threads a library started at import (BLAS pools) keep their own affinity when only the
    calling thread is moved, so on Linux every thread of the process is moved.
    """
    tasks = f"/proc/{os.getpid()}/task"
    for tid in os.listdir(tasks) if os.path.isdir(tasks) else ["0"]:
        with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
            os.sched_setaffinity(int(tid), cpus)


def unpin(cores: frozenset[int]) -> None:
    """Undo `pin_loop` for the calling thread: normal scheduling on `cores`."""
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.sched_setaffinity(0, cores)
