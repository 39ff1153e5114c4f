"""`annotate`: motion in, boxes out, through the eight stages of paper 3.3."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bwm.motion.motion import Motion
from bwm.robots.model import RobotModel
from bwm.terrain import Terrain
from bwm.terrain.annotate.candidates import candidate_mask, voxel_dedup
from bwm.terrain.annotate.clustering import cluster_points
from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.contacts import approached, contacts_from_signals
from bwm.terrain.annotate.expansion import expand_box
from bwm.terrain.annotate.fitting import fit_cluster
from bwm.terrain.annotate.geometry import geom_segments
from bwm.terrain.annotate.labels import terrain_label
from bwm.terrain.annotate.penetration import penetration_keep
from bwm.terrain.annotate.replay import geom_poses, replay
from bwm.terrain.annotate.sampling import sample_links
from bwm.terrain.annotate.surfaces import (
    Merger,
    Part,
    borrow_normals,
    drop_limb_only,
    fit_budget,
    lowest_drop,
    merge_parts,
    placements,
    snap_deg,
    surface_box,
)


@dataclass(frozen=True)
class AnnotateResult:
    """The terrain of one clip plus what a person needs to audit it."""

    terrain: Terrain
    label: str
    points: np.ndarray
    """Candidate points after deduplication, shape (P, 3)."""
    kept: np.ndarray
    """Which of them passed the penetration filter, shape (P,)."""
    point_links: np.ndarray
    """Link name of each candidate point, shape (P,)."""
    box_links: list[set[str]]
    """Links whose points made each box."""
    timings_s: dict[str, float] = field(default_factory=dict)
    """Seconds per stage."""
    overflow: int = 0
    """Boxes beyond `AnnotateCfg.max_boxes` that merging could not remove (0: within it)."""


class _Clock:
    def __init__(self) -> None:
        self.t, self.times = time.perf_counter(), {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + now - self.t
        self.t = now


def _candidates(rm, motion, cfg, links, clock):
    samples = sample_links(rm, links, cfg.sample_spacing_m)
    poses = geom_poses(rm, motion)
    segments = geom_segments(rm, *poses)
    tracks = replay(
        samples,
        poses,
        segments,
        motion.fps,
        cfg.savgol_window_s,
        cfg.savgol_order,
        cfg.hull_band_m,
    )
    clock.lap("replay")
    names = np.array(links)[samples.link]
    exempt = np.isin(names, cfg.vertical_band_exempt)
    limb = np.isin(names, cfg.limb_links)
    band = np.where(limb, cfg.limb_vertical_band_m, cfg.vertical_band_m)
    reachable = exempt | (tracks.height < band)
    signals = (tracks.speed_n, tracks.speed_t, tracks.decel)
    drift = np.where(limb, cfg.limb_drift_m, cfg.drift_m)
    exposed = tracks.exposed & reachable
    may_start = np.ones(exposed.shape, bool)
    cols = np.flatnonzero(limb)
    if len(cols):
        may_start[:, cols] = approached(
            tracks.pos[:, cols],
            tracks.normal[:, cols],
            motion.fps,
            cfg.limb_approach_mps,
            cfg.decel_window_frames,
        )
    con = contacts_from_signals(tracks.pos, tracks.normal, signals, cfg, exposed, drift, may_start)
    clock.lap("contacts")
    link = samples.link[con.sample]
    is_foot = np.isin(np.array(links)[link], rm.robot.foot_bodies)
    foot_z = np.cos(np.radians(cfg.foot_max_support_tilt_deg))
    min_z = np.where(is_foot, foot_z, cfg.min_support_normal_z)
    ok = np.flatnonzero(candidate_mask(con.point, con.support_normal, min_z, cfg.floor_height_m))
    ok = ok[voxel_dedup(con.point[ok], cfg.voxel_m)]
    return (
        segments,
        con.point[ok],
        con.support_normal[ok],
        np.array(links)[link[ok]],
        placements(link[ok], con.start[ok], con.end[ok]),
    )


def annotate(rm: RobotModel, motion: Motion, cfg: AnnotateCfg | None = None) -> AnnotateResult:
    """Recover the boxes a clip was performed on.

    Args:
        rm: The robot the clip is retargeted to.
        motion: The clip.
        cfg: Pipeline parameters (paper 3.3 defaults).

    Returns:
        The terrain (boxes in the world frame), its label and the intermediate points.
    """
    from threadpoolctl import threadpool_limits

    # The stages' matrix products are thin (k = 3); BLAS threads only add contention, and a
    # corpus run already puts one clip on each core.
    with threadpool_limits(limits=1):
        return _annotate(rm, motion, cfg or AnnotateCfg())


def _annotate(rm: RobotModel, motion: Motion, cfg: AnnotateCfg) -> AnnotateResult:
    links = cfg.contact_links or rm.robot.contact_links_default
    clock = _Clock()
    (a, b, r), points, normals, plinks, place = _candidates(rm, motion, cfg, links, clock)
    kept = penetration_keep(
        points,
        normals,
        a,
        b,
        r,
        cfg.penetration_offset_m,
        cfg.penetration_start_m,
        cfg.penetration_tolerance_m,
    )
    clock.lap("penetration")
    p, n, pl, place = points[kept], normals[kept], plinks[kept], place[kept]
    labels = cluster_points(
        p,
        n,
        radius_m=cfg.cluster_radius_m,
        angle_deg=cfg.cluster_angle_deg,
        offset_m=cfg.cluster_offset_m,
        min_samples=cfg.cluster_min_samples,
    )
    clock.lap("clustering")
    feet, limb = np.isin(pl, rm.robot.foot_bodies), np.isin(pl, cfg.limb_links)
    merger = Merger(p, n, place, feet, (a, b, r), cfg, limb)
    parts = _parts(merger, labels)
    clock.lap("fit")
    parts = drop_limb_only(borrow_normals(merge_parts(parts, merger), merger), merger)
    parts = fit_budget(parts, merger, cfg.max_boxes)
    clock.lap("merge")
    boxes, box_links = _expand(parts, merger, pl)
    clock.lap("expand")
    overflow = max(len(boxes) - cfg.max_boxes, 0)
    terrain = Terrain(tuple(boxes), tuple(links), motion.source or motion.name, _params(cfg))
    label = terrain_label(boxes, box_links, rm.robot.foot_bodies, cfg.seat_links)
    return AnnotateResult(
        terrain, label, points, kept, plinks, box_links, clock.times, overflow=overflow
    )


def _parts(m: Merger, labels: np.ndarray) -> list[Part]:
    """Fit and split every cluster; each part's box from the robust surface statistics.

    A foot part of several placements takes the normal of their aligned lowest envelope
    (`surfaces.aligned_normal`, as a merged surface does): the cluster's own normal rests on
    its lowest points, and of placements a centimetre apart in height these may be the lowest
    placement's few (a noisy tall-box strip of twelve placements one sole wide came out 8.1
    degrees off level). Parts of one placement, and of round links, keep the cluster's normal.
    """
    parts = []
    for k in range(labels.max(initial=-1) + 1):
        members = np.flatnonzero(labels == k)
        fits = fit_cluster(m.points[members], m.normals[members], m.cfg, feet=m.feet[members])
        for fitted, idx in fits:
            ids = members[idx]
            several = len(np.unique(m.place[ids])) > 1 and m.feet[ids].mean() > 0.5
            box = surface_box(
                m.points[ids],
                m.normals[ids],
                m.place[ids],
                m.feet[ids],
                m.cfg.box_thickness_m,
                None if several else fitted.normal,
                snap_deg(m.cfg, m.feet[ids]),
            )
            parts.append(Part(ids, box))
    return parts


def _expand(parts: list[Part], m: Merger, pl: np.ndarray) -> tuple[list, list[set[str]]]:
    """Grow every box as far as the robot allows; each with the links that made it."""
    boxes, box_links = [], []
    for part in parts:
        grown = expand_box(
            part.box,
            *m.segments,
            max_m=m.cfg.expand_max_m,
            iters=m.cfg.expand_iters,
            tolerance_m=m.cfg.penetration_tolerance_m,
            max_drop_m=lowest_drop(part.box, m.points[part.idx], m.cfg),
            anchored=m.cfg.expand_anchored,
        )
        if grown is not None:
            boxes.append(grown)
            box_links.append(set(pl[part.idx].tolist()))
    return boxes, box_links


def _params(cfg: AnnotateCfg) -> dict:
    from dataclasses import asdict

    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}
