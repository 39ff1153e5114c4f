"""A terrain label per clip, from its boxes and the links that touched them."""

from __future__ import annotations

import numpy as np

from bwm.terrain import Box

LEVEL_COS = float(np.cos(np.radians(10.0)))
"""Boxes whose normal is within 10 degrees of vertical are level (seats, tops)."""
TREAD_COS = float(np.cos(np.radians(3.0)))
"""Foot boxes within 3 degrees of vertical count as treads (fitted treads are within 1); a
slope's boxes lean more, so a ramp up to a platform reads as a platform, not as stairs."""
LEVEL_GAP_M = 0.05
"""Level boxes whose tops differ by more than this are on different levels."""


def terrain_label(
    boxes: list[Box],
    box_links: list[set[str]],
    foot_links: tuple[str, ...],
    seat_links: tuple[str, ...] = (),
) -> str:
    """One of "flat", "stairs", "seat", "platform", "other".

    Args:
        boxes: The annotated boxes.
        box_links: For each box, the links whose contacts produced it.
        foot_links: The robot's foot links.
        seat_links: Links a body sits on (pelvis, buttocks, back).

    Returns:
        "flat" without boxes; "seat" when a level box carries a seat link but no foot; "stairs"
        when the feet stand on level boxes at two or more heights; "platform" at one height;
        "other" for everything else (slopes only, hand or knee supports).
    """
    if not boxes:
        return "flat"
    feet = set(foot_links)
    level = [b.normal[2] >= LEVEL_COS for b in boxes]
    sit = set(seat_links)
    if any(
        lv and links & sit and not links & feet for lv, links in zip(level, box_links, strict=True)
    ):
        return "seat"
    foot = [lv and bool(links & feet) for lv, links in zip(level, box_links, strict=True)]
    if not any(foot):
        return "other"
    heights = sorted(
        b.top_center[2] for b, f in zip(boxes, foot, strict=True) if f and b.normal[2] >= TREAD_COS
    )
    levels = 1 + int(np.sum(np.diff(heights) > LEVEL_GAP_M))
    return "stairs" if levels >= 2 else "platform"
