"""`bwm checkpoint upgrade`: convert a checkpoint of the old pickled format."""

from __future__ import annotations

import sys
from pathlib import Path


def upgrade(old: Path, new: Path, /) -> int:
    """Rewrite an old checkpoint (pickled Python objects) as tensors plus plain data.

    `old` is read by torch's restricted unpickler admitting only tensors, containers, paths
    and bwm's config dataclasses; a file naming any other Python object is refused unread.
    Still, only convert checkpoints you trust (your own runs). The new file is safe to share
    and to open anywhere.

    Args:
        old: Checkpoint written by an older bwm.
        new: Where to write the converted checkpoint.
    """
    from bwm.checkpoint import upgrade_checkpoint

    sys.stderr.write(
        f"warning: reading {old}, a pickled checkpoint (restricted to plain data); "
        "only convert checkpoints you trust\n"
    )
    print(f"wrote {upgrade_checkpoint(old, new)}")
    return 0
