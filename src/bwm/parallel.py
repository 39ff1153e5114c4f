"""Starting workers: one process pool and one Ray set-up for every corpus-wide job.

Annotation, evaluation and offline retargeting spread clips over processes in the same way:
a fresh interpreter per worker (never a fork of a process that runs torch's OpenMP pool or a
progress-bar thread), optionally a fork server that has imported the job's module once, and
the same chunks as Ray tasks when `--backend ray` is asked for.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_all_start_methods, get_context
from multiprocessing.context import BaseContext
from typing import Any

from bwm.errors import BwmInputError


def process_context(preload: Sequence[str] = ()) -> BaseContext:
    """A start method that gives each worker a fresh interpreter.

    With `preload`, a fork server that has imported those modules once where the platform
    has one (workers then start at once instead of importing NumPy, SciPy, MuJoCo and bwm
    each); otherwise, and without a fork server, `spawn`.
    """
    if not preload or "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))
    return ctx


def process_pool(
    workers: int,
    preload: Sequence[str] = (),
    initializer: Callable[..., object] | None = None,
    initargs: tuple = (),
) -> ProcessPoolExecutor:
    """`workers` processes started by `process_context(preload)`."""
    return ProcessPoolExecutor(
        workers, mp_context=process_context(preload), initializer=initializer, initargs=initargs
    )


def ray_remote(fn: Callable[..., Any], workers: int) -> Any:
    """`fn` as a one-CPU Ray task, Ray started if needed.

    `RAY_ADDRESS` names a cluster; unset, a local Ray with `workers` CPUs is started.

    Raises:
        BwmInputError: When the `ray` extra is not installed.
    """
    try:
        import ray
    except ImportError:
        raise BwmInputError(
            "--backend ray", "Ray is not installed", "pip install 'bwm[ray]'"
        ) from None
    if not ray.is_initialized():
        cluster = os.environ.get("RAY_ADDRESS")
        ray.init(address=cluster, include_dashboard=False, num_cpus=None if cluster else workers)
    return ray.remote(num_cpus=1)(fn)
