"""`bwm demo`: the whole pipeline on the embedded sample data, stage by stage."""

from __future__ import annotations

from pathlib import Path

from bwm.cli.report import corpus_table
from bwm.motion.samples import fetch_samples


def demo(root: Path | None = None) -> int:
    """Fetch the real sample clips and print their summary.

    Args:
        root: Cache folder (default: $BWM_CACHE or ~/.cache/bwm).
    """
    print("== 1. motion: the real G1 sample clips")
    corpus = fetch_samples(root)
    print(corpus_table(corpus))
    return 0
