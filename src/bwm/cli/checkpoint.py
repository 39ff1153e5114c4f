"""`bwm checkpoint upgrade`: convert a checkpoint of the old pickled format."""

from __future__ import annotations

import sys
from pathlib import Path


def upgrade(old: Path, new: Path, /) -> int:
    """Rewrite an old checkpoint (pickled Python objects) as tensors plus plain data.

    This UNPICKLES `old`, which runs whatever code the file holds: only use it on checkpoints
    you trust (your own runs). The new file is then safe to share and to open anywhere.

    Args:
        old: Checkpoint written by an older bwm.
        new: Where to write the converted checkpoint.
    """
    from bwm.checkpoint import upgrade_checkpoint

    sys.stderr.write(
        f"warning: unpickling {old}: this runs any code the file holds; "
        "only convert checkpoints you trust\n"
    )
    print(f"wrote {upgrade_checkpoint(old, new)}")
    return 0
