"""Stage 7b: one box per surface, its top robust to noisy stance heights, within a budget.

Real retargets stand on one surface at heights that differ by centimetres between steps, so
clustering and splitting leave several small boxes per surface. Here they are merged before
the expansion: two parts merge when their normals agree within `merge_angle_deg`, their tops
lie within `merge_height_m` of each other along their mean normal, their points come within
`merge_gap_m` of each other, and the merged box can be placed without cutting the robot. A
part is the points of one fitted box; a placement is one touch of one link (its samples'
contact intervals overlap in time).

The merged box's normal is fitted to the lowest envelope of its placements after each is
shifted so that their lowest points agree (height jitter between steps cannot pass for a
tilt), and taken level within `level_snap_deg` of vertical (human-made supports are level,
and a retarget's feet tilt by a few degrees: docs/terrain.md); its top is the median over
placements of each placement's lowest point (the paper puts the top at the lowest
point of all, which on noisy data is the deepest outlier); the penetration guard may then sink
it down to the lowest point. A part of one placement, whose fitted normal rests on a few
centimetres of one link (a foot on its toe caps), takes the normal of a neighbouring surface
of several placements whose plane it lies on. A surface touched only by limbs (hands, knees)
at fewer than `limb_min_placements` placements is no box: a limb held still in the air reads
like one at rest. When a clip still has more boxes than the simulator has slots, the
least-supported boxes (fewest placements, then fewest points) are merged into their nearest
coplanar neighbour first; what cannot be merged is reported, never dropped for the budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import KDTree

from bwm.terrain import Box
from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.expansion import settle_box
from bwm.terrain.annotate.fitting import mean_normal, plane_frame, refined_normal


def placements(link: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Placement id per point: same link and contact intervals that overlap, shape (P,)."""
    out = np.empty(len(link), int)
    order = np.lexsort((start, link))
    current, reach, prev_link = -1, -1, None
    for i in order:
        if link[i] != prev_link or start[i] >= reach:
            current, reach, prev_link = current + 1, end[i], link[i]
        reach = max(reach, end[i])
        out[i] = current
    return out


@dataclass
class Part:
    """Points that one box is fitted to."""

    idx: np.ndarray
    """Indices into the clip's kept points, shape (K,)."""
    box: Box

    def support(self, place: np.ndarray) -> tuple[int, int]:
        """(placements, points) behind the part: what "least supported" orders by."""
        return len(np.unique(place[self.idx])), len(self.idx)


def surface_box(
    points: np.ndarray,
    normals: np.ndarray,
    place: np.ndarray,
    feet: np.ndarray,
    thick_m: float,
    normal: np.ndarray | None = None,
    level_snap_deg: float = 0.0,
) -> Box:
    """The thin box of one surface, its top the median of its placements' lowest points.

    Args:
        points: The surface's points (K, 3).
        normals: Their support normals (K, 3).
        place: Their placement ids (K,).
        feet: Which come from feet (K,).
        thick_m: Box thickness.
        normal: The normal when already known (a part of a cluster keeps the cluster's).
        level_snap_deg: A normal within this of vertical is taken as vertical.
    """
    ids, inv = np.unique(place, return_inverse=True)
    n = aligned_normal(points, normals, inv, feet) if normal is None else normal
    if n[2] >= np.cos(np.radians(level_snap_deg)):
        n = np.array([0.0, 0.0, 1.0])
    rot = plane_frame(n, points)
    local = points @ rot
    lows = [local[place == p, 2].min() for p in ids]
    top = float(np.median(lows))
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = 0.5 * (lo + hi)
    mid[2] = top - 0.5 * thick_m
    half = np.maximum(0.5 * (hi - lo), 0.005)
    half[2] = 0.5 * thick_m
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return Box(rot @ mid, quat, half)


def aligned_normal(
    points: np.ndarray, normals: np.ndarray, inv: np.ndarray, feet: np.ndarray
) -> np.ndarray:
    """Support normal of points (K, 3) from several placements (`inv`, ids 0..n-1, (K,)).

    Each placement is shifted along the mean normal so that its lowest point sits at the
    median of them: the normal is then fitted to the lowest envelope of all placements
    together (`fitting.refined_normal`), and height jitter between steps cannot pass for a
    tilt.
    """
    n0 = mean_normal(normals)
    height = points @ n0
    lows = np.array([height[inv == k].min() for k in range(inv.max() + 1)])
    aligned = points - np.outer(lows[inv] - np.median(lows), n0)
    return refined_normal(n0, aligned, normals, bool(feet.mean() > 0.5))


def snap_deg(cfg: AnnotateCfg, feet: np.ndarray) -> float:
    """The level snap of a surface: feet carry their support's tilt, round links less so."""
    return cfg.level_snap_deg if feet.mean() > 0.5 else cfg.round_level_snap_deg


def lowest_drop(box: Box, points: np.ndarray, cfg: AnnotateCfg) -> float:
    """How far the guard may sink a box: to its lowest point, plus the usual allowance."""
    below = (box.top_center - points) @ box.normal
    return float(max(below.max(initial=0.0), 0.0)) + cfg.max_drop_m


@dataclass(frozen=True)
class Merger:
    """What merging needs of the clip: its points, normals, placements and the robot."""

    points: np.ndarray
    normals: np.ndarray
    place: np.ndarray
    feet: np.ndarray
    segments: tuple[np.ndarray, np.ndarray, np.ndarray]
    cfg: AnnotateCfg
    limb: np.ndarray | None = None
    """Which points come from `AnnotateCfg.limb_links` (default: none)."""

    def surface(self, idx: np.ndarray, normal: np.ndarray | None = None) -> Box:
        """The surface box of these points as fitted, not yet settled against the robot."""
        return surface_box(
            self.points[idx],
            self.normals[idx],
            self.place[idx],
            self.feet[idx],
            self.cfg.box_thickness_m,
            normal,
            snap_deg(self.cfg, self.feet[idx]),
        )

    def fit(self, idx: np.ndarray, normal: np.ndarray | None = None) -> Box | None:
        """The settled surface box of these points (None when it cannot clear the robot)."""
        p, cfg = self.points[idx], self.cfg
        box = self.surface(idx, normal)
        return settle_box(
            box,
            *self.segments,
            iters=cfg.expand_iters,
            tolerance_m=cfg.penetration_tolerance_m,
            max_drop_m=lowest_drop(box, p, cfg),
        )

    def coplanar(self, a: Part, b: Part, scale: float = 1.0) -> bool:
        """Normals within the angle and each top within the height of the other's plane."""
        cos = a.box.normal @ b.box.normal
        if cos < np.cos(np.radians(self.cfg.merge_angle_deg * scale)):
            return False
        # Along the mean normal: one tilted foot placement must not tilt the other's plane.
        mean = a.box.normal + b.box.normal
        gap = abs((b.box.top_center - a.box.top_center) @ mean) / np.linalg.norm(mean)
        return gap <= self.cfg.merge_height_m * scale

    def gap(self, a: Part, b: Part) -> float:
        """Smallest distance between the two parts' points."""
        d, _ = KDTree(self.points[a.idx]).query(self.points[b.idx], k=1)
        return float(d.min())

    def merged(self, a: Part, b: Part) -> Part | None:
        """The two parts as one, or None when their merged box would cut the robot."""
        idx = np.concatenate([a.idx, b.idx])
        normal = None
        if self.feet[idx].mean() <= 0.5:
            # Round links (buttocks, knees) say nothing of the support's tilt in their lowest
            # points (`fitting.shape_normal`): the parts' normals are averaged instead.
            normal = len(a.idx) * a.box.normal + len(b.idx) * b.box.normal
            normal /= np.linalg.norm(normal)
        box = self.fit(idx, normal)
        return None if box is None else Part(idx, box)


def merge_parts(parts: list[Part], m: Merger) -> list[Part]:
    """Merge coplanar, touching parts, closest pairs first, until none merges."""
    parts = list(parts)
    # Gaps by part identity (a merge makes a new part); the parts are held with their gap
    # so that no id is reused while the cache lives.
    gaps: dict[tuple[int, int], tuple[Part, Part, float]] = {}

    def gap(a: Part, b: Part) -> float:
        key = (id(a), id(b))
        if key not in gaps:
            gaps[key] = (a, b, m.gap(a, b))
        return gaps[key][2]

    while True:
        pairs = sorted(
            (gap(a, b), i, j)
            for i, a in enumerate(parts)
            for j, b in enumerate(parts[i + 1 :], i + 1)
            if m.coplanar(a, b)
        )
        for _, i, j in (p for p in pairs if p[0] <= m.cfg.merge_gap_m):
            union = m.merged(parts[i], parts[j])
            if union is not None:
                parts = [p for k, p in enumerate(parts) if k not in (i, j)] + [union]
                break
        else:
            return parts


def borrow_normals(parts: list[Part], m: Merger) -> list[Part]:
    """Parts take the normal of a surface of more placements whose plane they lie on.

    A part's normal rests on its lowest points, and when they are a handful (one placement
    of a foot on its toe caps, its heel or a sole edge, or one such stance that sits lowest
    among a part's placements) it is ill-conditioned: 10-20 degrees off its support, too far
    for the merge and the level snap. A part is refitted with the normal of the nearest part
    of more placements whose plane it lies on (its lowest point within `merge_height_m` of
    it), whose normal is within twice `merge_angle_deg` of its own and whose points come
    within twice `merge_gap_m` (the budget's looser bounds: only the normal is taken, the part
    keeps its footprint and its top is its lowest point along that normal); then merging runs
    again. A part that agrees with a surface it lies on, or lies on none (a single toe rest
    on a ramp), keeps its own normal.

    Parts are refitted best supported first, and each lends the normal it has taken: a toe
    rest nearest to a tilted stance of a few placements, which itself lies on the top, gets
    the top's normal, not the stance's tilt. The normal is taken even where the refitted box
    cannot be settled against the robot: a link that passes down through the support at
    some frame (a retarget's transient) leaves no box there clear of it, level or tilted,
    and a tilted fit that dodges it is no evidence of a tilted surface. Such a box is left to
    the expansion, which shrinks it off the link or drops it.

    Borrowing and merging repeat until nothing merges: a merge refits its union's normal from
    the points, and a union of parts that had each taken the top's normal (two toe rests side
    by side, or two pieces of one) leaned 10 degrees again on noisy tall-box climbs; the
    union then borrows in its turn.
    """
    while True:
        out, changed = _borrow_once(parts, m)
        if not changed:
            return out
        parts = merge_parts(out, m)
        if len(parts) == len(out):
            return parts


def _borrow_once(parts: list[Part], m: Merger) -> tuple[list[Part], bool]:
    """One round of `borrow_normals` without its merging, and whether any part changed."""
    counts = [len(np.unique(m.place[p.idx])) for p in parts]
    cos_angle = np.cos(np.radians(2.0 * m.cfg.merge_angle_deg))
    out, changed = list(parts), False
    # Best supported first, so that a part lends the normal it has itself taken (a toe rest
    # beside a tilted stance of a few placements beside the top gets the top's normal).
    for k in sorted(range(len(parts)), key=lambda i: -counts[i]):
        part = parts[k]
        below = []
        for j, other in enumerate(out):
            n = other.box.normal
            if counts[j] <= counts[k] or part.box.normal @ n < cos_angle:
                continue
            low = float(((m.points[part.idx] - other.box.top_center) @ n).min())
            if abs(low) <= m.cfg.merge_height_m:
                below.append(j)
        # Cheap first: a part level with a level surface it lies on needs nothing.
        if not below or any(part.box.normal @ out[j].box.normal > 1 - 1e-12 for j in below):
            continue
        gap, j = min((m.gap(part, out[j]), j) for j in below)
        if gap > 2 * m.cfg.merge_gap_m:
            continue
        normal = out[j].box.normal
        box = m.fit(part.idx, normal)
        out[k], changed = Part(part.idx, m.surface(part.idx, normal) if box is None else box), True
    return out, changed


def drop_limb_only(parts: list[Part], m: Merger) -> list[Part]:
    """Parts touched by limbs only, at fewer than `limb_min_placements` placements, go.

    A hand or knee touches with the round end of a capsule, and one held still in the air
    reads like one at rest: the approach test (`contacts.approached`) tells them apart only
    by speed, and capture noise gives a hand hanging beside a standing body the few
    centimetres per second that pass it. One still limb is therefore no evidence of a
    support; a surface also stood or sat on, or touched at several placements, is kept.
    """
    if m.limb is None:
        return list(parts)
    need = m.cfg.limb_min_placements
    return [p for p in parts if not m.limb[p.idx].all() or len(np.unique(m.place[p.idx])) >= need]


def fit_budget(parts: list[Part], m: Merger, budget: int) -> list[Part]:
    """Merge the least-supported parts into their nearest looser-coplanar neighbour."""
    parts = list(parts)
    tried: set[int] = set()
    while len(parts) > budget:
        order = sorted(
            (k for k in range(len(parts)) if id(parts[k]) not in tried),
            key=lambda k: parts[k].support(m.place),
        )
        if not order:
            break
        k = order[0]
        weak = parts[k]
        others = sorted(
            (m.gap(weak, p), j) for j, p in enumerate(parts) if j != k and m.coplanar(weak, p, 2.0)
        )
        for _, j in others:
            union = m.merged(weak, parts[j])
            if union is not None:
                parts = [p for i, p in enumerate(parts) if i not in (k, j)] + [union]
                break
        else:
            tried.add(id(weak))
    return parts
