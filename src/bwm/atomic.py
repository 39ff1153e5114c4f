"""Atomic file writes: nothing half-written is ever left under the final name.

Every writer in bwm goes through `atomic_write`: the content goes to a temporary file in the
same folder (same suffix, so libraries that dispatch on it behave), is made world-readable
(`mkstemp` creates private files), and is renamed over the target; on failure the temporary
file is removed.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

FILE_MODE = 0o644
"""Permissions of written files (corpora, terrain, checkpoints, pictures are for sharing)."""


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call `write(tmp_path)`, then rename the result to `path`; return `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write `text` atomically."""
    return atomic_write(path, lambda p: p.write_text(text))


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` atomically."""
    return atomic_write(path, lambda p: p.write_bytes(data))
