"""`AnnotateCfg`: every number of the annotation pipeline, paper 3.3 numbers marked."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class AnnotateCfg:
    """Parameters of `bwm.terrain.annotate.annotate`."""

    contact_links: tuple[str, ...] = ()
    """Links to sample; empty means the robot's default contact links (the two ankles)."""
    sample_spacing_m: float = 0.01
    """Mean distance between surface samples (one point per spacing squared)."""
    savgol_window_s: float = 0.18
    """Savitzky-Golay window (9 frames at 50 Hz)."""
    savgol_order: int = 3
    """Savitzky-Golay polynomial order."""
    normal_speed_mps: float = 0.2  # paper 3.3
    """A contact starts only below this speed along the surface normal."""
    tangential_speed_mps: float = 0.3  # paper 3.3
    """... and below this speed across it; above it while in contact, the sample slides."""
    decel_window_frames: int = 10  # paper 3.3
    """Frames before the start that are searched for the deceleration signature."""
    decel_min_frames: int = 2  # paper 3.3
    """At least this many of them must show normal deceleration ..."""
    decel_mps2: float = 1.0  # paper 3.3
    """... above this value."""
    drift_m: float = 0.05  # paper 3.3
    """A contact ends when the sample has moved this far from where it started."""
    min_contact_frames: int = 10  # paper 3.3
    """Shorter contacts are discarded."""
    hull_band_m: float = 0.01
    """A sample more than this below its link's leading surface along its normal is not in
    contact (the paper leaves which of a still link's samples touch to the velocities)."""
    vertical_band_m: float = 0.02
    """A sample more than this above its link's lowest point is not in contact, except on
    the links below, so a foot resting on its toe does not make its raised sole a support."""
    vertical_band_exempt: tuple[str, ...] = ("torso_link",)
    """Links exempt from the band (the back of the torso meets backrests from the side)."""
    limb_links: tuple[str, ...] = (
        "left_wrist_yaw_link",
        "right_wrist_yaw_link",
        "left_elbow_link",
        "right_elbow_link",
        "left_knee_link",
        "right_knee_link",
    )
    """Hands, elbows and knees: links that touch with the round end of a capsule and swing
    slowly in the air (a hanging hand moves with a walking body at a few cm/s) ..."""
    limb_vertical_band_m: float = 0.005
    """... so only their samples within this of the link's lowest point can touch (the side of
    a round end faces away from the support: its normal is not the support's) ..."""
    limb_drift_m: float = 0.015
    """... their contacts end after this much drift (a resting hand or knee moves less; one
    swinging in the air with the body drifts more in `min_contact_frames`) ..."""
    limb_approach_mps: float = 0.1
    """... and start only after the sample moved into the support faster than this within the
    deceleration window: a hand comes down onto a top, one hanging beside a body that stops
    only decelerates with it."""
    limb_min_placements: int = 2
    """... and a surface touched only by them needs this many placements (touches) to be a
    box: a limb held still in the air reads like one at rest on something."""
    seat_links: tuple[str, ...] = (
        "pelvis",
        "left_hip_roll_link",
        "right_hip_roll_link",
        "torso_link",
    )
    """Links that sit: a level box they touch without the feet labels the clip a seat (on
    mjlab's G1 the hip-roll capsules are the buttocks)."""
    floor_height_m: float = 0.10  # paper 3.3
    """Candidate points below this height are the floor and are discarded."""
    min_support_normal_z: float = 0.0  # paper 3.3 (down-facing supports are dropped)
    """Support normals with a smaller z component are dropped."""
    foot_max_support_tilt_deg: float = 25.0
    """Feet stand only on supports at most this steep; steeper foot contacts are the rims of
    the sole capsules (toe and heel caps), which are still whenever the sole is."""
    voxel_m: float = 0.001  # paper 3.3
    """Deduplication grid of the candidate points."""
    penetration_offset_m: float = 0.05  # paper 3.3
    """A support under a point extends this far along the sample's outward normal."""
    penetration_start_m: float = 0.003
    """The tested column starts this far below the point, so the touching link is allowed."""
    penetration_tolerance_m: float = 0.005
    """Penetration depth counted as touching, not intersecting (the 5 mm the issue allows feet)."""
    cluster_angle_deg: float = 40.0  # paper 3.3
    """Two points connect only if their support normals agree within this angle ..."""
    cluster_offset_m: float = 0.10  # paper 3.3
    """... and their mutual offset along the normals is below this."""
    cluster_radius_m: float = 0.15
    """... and they are laterally within this distance (the neighbourhood DBSCAN searches)."""
    cluster_min_samples: int = 4
    """DBSCAN core-point neighbourhood size."""
    box_thickness_m: float = 0.01  # paper 3.3
    """Thickness of the fitted boxes along their normal."""
    fill_ratio: float = 0.5
    """A box whose footprint cells cover less than this fraction of it is split."""
    fill_cell_m: float = 0.02
    """Cell size of the footprint raster used for the fill ratio."""
    max_normal_spread_m: float = 0.03
    """A cluster deeper than this along its normal is not one plane and is split too."""
    min_box_points: int = 4
    """Clusters or split parts with fewer points give no box."""
    max_split_depth: int = 4
    """Recursion limit of the splitting."""
    merge_angle_deg: float = 15.0
    """Boxes merge into one surface only if their normals agree within this ..."""
    merge_height_m: float = 0.04
    """... their tops lie within this along their mean normal (stair rises are 10 cm or more) ..."""
    merge_gap_m: float = 0.20
    """... their points come this close (two feet side by side on one tread are 17 cm apart),
    and the merged box clears the robot."""
    level_snap_deg: float = 6.0
    """A fitted support within this of level is taken level: supports are level more often
    than not, and a retargeted foot stands tilted by up to about 5 degrees (docs/terrain.md);
    the crawl clip's 12.6 degree ramp stays a ramp."""
    round_level_snap_deg: float = 10.0
    """The same for supports found by round links only (buttocks, knees, hands): a capsule
    resting on one end leans by several degrees on a level seat; 10 degrees is also where
    `labels` stops calling a box level."""
    max_boxes: int = 16
    """Per-clip box budget: the simulator's box slots (`bwm.sim.scene.SceneCfg.num_box_slots`);
    beyond it the least-supported boxes are merged, and a clip still over it is reported."""
    max_drop_m: float = 0.015
    """A fitted box that cuts the robot is first sunk up to this far along its normal."""
    expand_max_m: float = 0.10
    """Largest lateral growth per side of the penetration-safe expansion (the margin)."""
    expand_iters: int = 7
    """Binary-search steps per side (0.1 m / 2^7 ~ 1 mm)."""
    expand_anchored: bool = True
    """Keep each box's centre over the footprint it was fitted to: a side grows at most the
    fitted width further than the opposite side (a toe box a few centimetres behind an edge
    the motion never comes near otherwise grows the whole margin over it, into the air, its
    centre off the support; False: every side grows as far as the robot allows)."""

    def __post_init__(self) -> None:
        positive = (
            "sample_spacing_m",
            "savgol_window_s",
            "normal_speed_mps",
            "tangential_speed_mps",
            "decel_mps2",
            "drift_m",
            "limb_vertical_band_m",
            "limb_drift_m",
            "limb_approach_mps",
            "voxel_m",
            "penetration_offset_m",
            "cluster_angle_deg",
            "cluster_offset_m",
            "cluster_radius_m",
            "box_thickness_m",
            "fill_cell_m",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"AnnotateCfg.{name} must be positive")
        if not 0 < self.decel_min_frames <= self.decel_window_frames:
            raise ValueError("AnnotateCfg needs 0 < decel_min_frames <= decel_window_frames")
        if not 0 < self.fill_ratio < 1:
            raise ValueError("AnnotateCfg.fill_ratio must lie in (0, 1)")
        if self.max_boxes < 1 or self.merge_angle_deg < 0 or self.merge_height_m < 0:
            raise ValueError("AnnotateCfg needs max_boxes >= 1 and non-negative merge bounds")
        if (
            self.min_contact_frames < 1
            or self.cluster_min_samples < 1
            or self.limb_min_placements < 1
        ):
            raise ValueError("AnnotateCfg frame and sample counts must be at least 1")
