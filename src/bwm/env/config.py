"""Configuration of the tracking environment. Every paper number lives here, once.

Table 2 of the paper gives reward weights and kernel widths and the randomization ranges and
intervals; section 3.2 the reference window and the root-translation mask; 3.5 the terrain
ratio and fallen starts. Numbers the paper does not give come from mjlab / BeyondMimic (their
G1 tracking task) and say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from bwm.sim.scene import SceneCfg

# Table 2's reward rows, named once. Each term `x` has a field `x_weight` in `RewardCfg`, and each
# tracking term a kernel width `x_sigma_<unit>`; construction checks both and the gated names.
TRACKING_TERMS = (
    "anchor_pos",
    "anchor_ori",
    "body_pos",
    "body_ori",
    "body_lin_vel",
    "body_ang_vel",
    "local_points",
    "local_wrist_ori",
    "local_feet",
)
PENALTY_TERMS = ("action_rate", "joint_limit", "undesired_contacts", "anti_shake", "ankle_acc")


@dataclass(frozen=True, kw_only=True)
class RewardCfg:
    """Weights and Gaussian kernel widths sigma (r = exp(-|e|^2 / sigma^2), paper Eq. 5)."""

    anchor_pos_weight: float = 1.0  # paper Table 2
    anchor_pos_sigma_m: float = 0.30  # paper Table 2
    anchor_ori_weight: float = 0.5  # paper Table 2
    anchor_ori_sigma_rad: float = 0.40  # paper Table 2
    body_pos_weight: float = 1.0  # paper Table 2
    body_pos_sigma_m: float = 0.30  # paper Table 2
    body_ori_weight: float = 1.0  # paper Table 2
    body_ori_sigma_rad: float = 0.40  # paper Table 2
    body_lin_vel_weight: float = 1.0  # paper Table 2
    body_lin_vel_sigma_m_s: float = 1.00  # paper Table 2
    body_ang_vel_weight: float = 1.0  # paper Table 2
    body_ang_vel_sigma_rad_s: float = 3.14  # paper Table 2
    local_points_weight: float = 2.0  # paper Table 2 (head proxy and wrists)
    local_points_sigma_m: float = 0.10  # paper Table 2
    local_wrist_ori_weight: float = 2.0  # paper Table 2
    local_wrist_ori_sigma_rad: float = 0.30  # paper Table 2
    local_feet_weight: float = 1.0  # paper Table 2
    local_feet_sigma_m: float = 0.15  # paper Table 2
    action_rate_weight: float = -1e-1  # paper Table 2
    joint_limit_weight: float = -10.0  # paper Table 2
    undesired_contacts_weight: float = -1e-1  # paper Table 2
    anti_shake_weight: float = -5e-3  # paper Table 2
    ankle_acc_weight: float = -2.5e-6  # paper Table 2
    scale_by_control_dt: bool = True
    """Multiply every weighted term by the control period (mjlab's reward manager does)."""
    soft_joint_limit_factor: float = 0.9
    """Fraction of the joint range inside which the joint-limit penalty is zero (mjlab G1)."""
    gated_terms: tuple[str, ...] = (
        "body_pos",
        "body_ori",
        "body_lin_vel",
        "body_ang_vel",
        "local_points",
        "local_wrist_ori",
        "local_feet",
    )
    """Precise tracking terms the recovery gate scales while a fallen start recovers (3.5)."""
    gate_height_ratio_low: float = 0.5
    """Gate is 0 at or below this robot/reference anchor height ratio (our choice)."""
    gate_height_ratio_high: float = 0.9
    """Gate is 1 at or above this ratio; reaching it ends the recovery (our choice)."""

    def __post_init__(self) -> None:
        names = {f.name for f in fields(self)}
        missing = [f"{n}_weight" for n in (*TRACKING_TERMS, *PENALTY_TERMS)]
        missing = [m for m in missing if m not in names]
        unknown = [g for g in self.gated_terms if g not in TRACKING_TERMS]
        if missing or unknown:
            raise ValueError(
                f"RewardCfg: missing weight fields {missing}, gated_terms not tracking terms "
                f"{unknown}; tracking terms are {TRACKING_TERMS}"
            )
        reward_sigmas(self)  # every tracking term has exactly one kernel width


def reward_sigmas(cfg: RewardCfg) -> dict[str, float]:
    """Kernel width of every tracking term, read from its `<term>_sigma_<unit>` field."""
    out = {}
    for term in TRACKING_TERMS:
        found = [f.name for f in fields(cfg) if f.name.startswith(f"{term}_sigma_")]
        if len(found) != 1:
            raise ValueError(f"RewardCfg needs one kernel width `{term}_sigma_<unit>`, has {found}")
        out[term] = getattr(cfg, found[0])
    return out


@dataclass(frozen=True, kw_only=True)
class RandomizationCfg:
    """Domain randomization (paper Table 2, right half). Ranges are (low, high)."""

    enabled: bool = True
    """Master switch (evaluation turns everything off)."""
    static_friction: tuple[float, float] = (0.3, 1.6)  # paper Table 2, startup
    dynamic_friction: tuple[float, float] = (0.3, 1.2)  # paper Table 2, startup
    restitution: tuple[float, float] = (0.0, 0.5)  # paper Table 2, startup
    restitution_as_damping: bool = False
    """Write the restitution draw into the robot contacts' damping ratio. Off: MuJoCo has no
    restitution, and an underdamped soft contact bounces resting feet too, not only impacts
    (measured, zero action: bodies reach 10 m/s instead of 3.5, episodes 21 steps instead of
    29); the draw is then only logged, like the static friction."""
    wrist_torso_mass_scale: tuple[float, float] = (0.8, 2.5)  # paper Table 2, startup
    torso_com_x_m: tuple[float, float] = (-0.025, 0.025)  # paper Table 2, startup
    torso_com_yz_m: tuple[float, float] = (-0.05, 0.05)  # paper Table 2, startup
    joint_default_offset_rad: tuple[float, float] = (-0.01, 0.01)  # paper Table 2, startup
    push_interval_s: tuple[float, float] = (4.0, 6.0)  # paper Table 2
    push_lin_xy_m_s: tuple[float, float] = (-0.5, 0.5)  # paper Table 2
    push_lin_z_m_s: tuple[float, float] = (-0.2, 0.2)  # paper Table 2
    push_ang_rp_rad_s: tuple[float, float] = (-0.52, 0.52)  # paper Table 2
    push_ang_yaw_rad_s: tuple[float, float] = (-0.78, 0.78)  # paper Table 2
    wrench_interval_s: tuple[float, float] = (2.0, 5.0)  # paper Table 2
    force_n: tuple[float, float] = (-5.0, 5.0)  # paper Table 2, per axis, wrists and torso
    torque_nm: tuple[float, float] = (-0.3, 0.3)  # paper Table 2, per axis
    reset_pos_xy_m: tuple[float, float] = (-0.05, 0.05)  # mjlab tracking reset pose noise
    reset_pos_z_m: tuple[float, float] = (-0.01, 0.01)  # mjlab
    reset_rp_rad: tuple[float, float] = (-0.1, 0.1)  # mjlab
    reset_yaw_rad: tuple[float, float] = (-0.2, 0.2)  # mjlab
    reset_joint_rad: tuple[float, float] = (-0.1, 0.1)  # mjlab


@dataclass(frozen=True, kw_only=True)
class ObservationCfg:
    """Reference window and proprioception (paper 3.1, 3.2)."""

    window_frames: int = 10  # paper 3.2: 10 future frames
    window_noise: float = 0.05  # paper Table 2: reference-window noise +-0.05, each step
    root_translation_mask_prob: float = 2.0 / 3.0  # paper Table 2: masked w.p. 2/3
    mask_interval_s: tuple[float, float] = (2.0, 5.0)  # paper Table 2 / 3.2
    latent_dim: int = 64  # paper 3.2: z_t in R^64, two 32-d tokens
    critic_history: int = 10  # paper 3.5: 10 frames of proprioception and action history


@dataclass(frozen=True, kw_only=True)
class TerminationCfg:
    """Deviation terminations as mjlab / BeyondMimic, plus time limits."""

    enabled: bool = True
    """Evaluation plays every clip to its end: set False there."""
    anchor_height_m: float = 0.25  # mjlab bad_anchor_pos_z_only
    anchor_tilt: float = 0.8  # mjlab bad_anchor_ori (projected-gravity z difference)
    end_effector_height_m: float = 0.25  # mjlab bad_motion_body_pos_z_only
    max_episode_s: float | None = None
    """Extra time limit; None lets an episode run to the end of its clip (long episodes, 3.2)."""


@dataclass(frozen=True, kw_only=True)
class SamplingCfg:
    """Motion sampling from the corpus (paper 3.3, 3.5)."""

    terrain_ratio: float = 0.2  # paper 3.3: terrain and flat motions mix at a ratio of 0.2
    category_weights: tuple[tuple[str, float], ...] = (
        ("stairs", 1.0),
        ("seat", 1.0),
        ("platform", 1.0),
        ("other", 1.0),
    )
    """Relative rate of each terrain category inside the terrain share (configurable, 3.3)."""
    random_start: bool = True
    """Start episodes at a uniformly drawn frame (else at frame 0)."""
    min_remaining_s: float = 1.0
    """A random start leaves at least this much of the clip."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.terrain_ratio <= 1.0:
            raise ValueError(f"terrain_ratio must be in [0, 1], got {self.terrain_ratio}")
        if any(w < 0 for _, w in self.category_weights):
            raise ValueError(f"category weights must be >= 0: {self.category_weights}")


@dataclass(frozen=True, kw_only=True)
class FallenCfg:
    """Fallen-state initialization (paper 3.5)."""

    fraction: float = 0.1
    """Share of flat-ground episodes that start fallen (our choice; the paper gives none)."""
    max_inclination_rad: float = 1.5707963267948966
    """Curriculum ceiling: trunk inclination up to fully prone (pi/2), paper 3.5."""
    bank_size: int = 64
    """Fallen poses synthesized and settled at startup."""
    settle_s: float = 0.25
    """Settling time of each synthesized pose: contacts settle, the tilt is kept (a longer
    settle collapses every tilted pose to lying, which would leave the curriculum nothing)."""
    joint_noise_fraction: float = 0.3
    """Joint angles drawn around the default pose within this fraction of each range."""
    max_penetration_m: float = 0.003
    """A settled pose with a deeper contact (self or floor) is discarded."""
    bank_stream: int = 0
    """Random stream of the bank: 0 is training's; evaluation draws its fallen poses from
    another stream (numpy SeedSequence spawn key), so it never starts from a trained-on pose."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.fraction <= 1.0 or self.bank_size < 1 or self.bank_stream < 0:
            raise ValueError(f"bad fallen-start config: {self}")


@dataclass(frozen=True, kw_only=True)
class EnvCfg:
    """The whole tracking environment."""

    scene: SceneCfg = field(default_factory=SceneCfg)
    rewards: RewardCfg = field(default_factory=RewardCfg)
    randomization: RandomizationCfg = field(default_factory=RandomizationCfg)
    observations: ObservationCfg = field(default_factory=ObservationCfg)
    terminations: TerminationCfg = field(default_factory=TerminationCfg)
    sampling: SamplingCfg = field(default_factory=SamplingCfg)
    fallen: FallenCfg = field(default_factory=FallenCfg)
    eval_mode: bool = False
    """Evaluation / deployment: block (iv) always zero, no noise, no randomization, no pushes."""
    auto_reset: bool = True
    """Reset finished episodes inside `step` (evaluation drives resets itself)."""
    num_threads: int = 2
    """Worker threads of the mujoco backend."""


def eval_cfg(cfg: EnvCfg | None = None) -> EnvCfg:
    """`cfg` for evaluation: no noise or randomization, block (iv) zero, no terminations."""
    from dataclasses import replace

    cfg = cfg or EnvCfg()
    return replace(
        cfg,
        eval_mode=True,
        auto_reset=False,
        randomization=replace(cfg.randomization, enabled=False),
        terminations=replace(cfg.terminations, enabled=False),
        fallen=replace(cfg.fallen, fraction=0.0),
    )
