"""Configuration of the G1 TAGA env: plain dataclasses, a docstring under every field."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from taga.envs.mdp.rewards import RewardParams
from taga.envs.mdp.terminations import TerminationParams
from taga.envs.robot import G1RobotCfg
from terrains.perturbations import TerrainPerturbationCfg


@dataclass(kw_only=True)
class CommandCfg:
    """Velocity commands (v_x, v_y, yaw rate), sampled per episode."""

    lin_vel_x: tuple[float, float] = (0.0, 1.0)
    """Range of v_x [m/s] (forward: the terrains are crossed in their traversal direction)."""
    lin_vel_y: tuple[float, float] = (-0.3, 0.3)
    """Range of v_y [m/s]."""
    yaw_rate: tuple[float, float] = (-0.5, 0.5)
    """Range of the yaw rate [rad/s] on flat tiles; on obstacle tiles the yaw rate steers to the heading."""
    heading_control: bool = True
    """On terrain tiles, replace the sampled yaw rate by heading_gain * heading error, so the robot keeps
    pointing across its tile (commands point across the tile)."""
    heading_gain: float = 0.5
    """Proportional gain from heading error [rad] to yaw-rate command [rad/s]."""
    lane_gain: Optional[float] = None
    """On terrain tiles, replace the sampled v_y by -lane_gain [1/s] x the pelvis's lateral offset [m] from the
    tile's centre line (the lane every course is laid along), clamped to +-``lane_max_vy``; 0 commands v_y = 0
    there. None (default) keeps the sampled v_y on every tile. Not in the paper: with v_y drawn from +-0.3 m/s for
    a whole episode, the tracking term asks to leave the 1 m wide beam within 1.7-3.3 s of walking it, and the
    policy learned to step sideways along the pit edges instead of crossing (docs/results.md 2q)."""
    lane_max_vy: float = 0.3
    """Largest |v_y| lane control commands [m/s] (its own bound, not ``lin_vel_y``: the evaluation protocols
    sample no lateral command, lin_vel_y = (0, 0), and lane control still steers there when set)."""
    standing_fraction: float = 0.1
    """Fraction of episodes whose command is exactly zero (stand still)."""


@dataclass(kw_only=True)
class ObservationCfg:
    """Observation groups (see taga.common.layout)."""

    depth: bool = True
    """Produce the depth group (the HSOnly variant turns it off to save the ray-march)."""
    height_scan: bool = True
    """Produce the height_scan group. False skips the scan on a level terrain (the blind baseline reads none); on
    other terrains the scan still runs, since G_flat reads it."""
    amp: bool = True
    """Produce the AMP descriptor group and extras['terminal_amp'] (tasks that train no discriminator turn it off)."""
    depth_rate_hz: float = 30.0
    """Depth refresh rate; between refreshes the last image is held (policy at 50 Hz)."""
    depth_sees_hfield: bool = True
    """Cast depth rays against the MuJoCo hfield the robot collides with (100 % of pixels within 2 cm of
    mj_multiRay on the grid), or, if False, against the ideal heightmap cells with vertical walls: ~2x cheaper
    per frame but only 97.7 % of pixels within 2 cm, since the hfield's walls are 2.5 cm ramps (docs/sensors.md)."""
    noise: bool = False
    """Add the stage-2 observation noise below (taga.envs.randomization.ObservationNoise)."""
    noise_ang_vel: float = 0.2
    """Max uniform noise on the torso angular velocity [rad/s] (paper C.5)."""
    noise_gravity: float = 0.05
    """Max uniform noise on the projected gravity (paper C.5)."""
    noise_joint_pos: float = 0.01
    """Max uniform noise on joint positions [rad] (paper C.5)."""
    noise_joint_vel: float = 1.5
    """Max uniform noise on joint velocities [rad/s] (paper C.5)."""
    scan_noise_z: float = 0.05
    """Max uniform z noise on each height-scan point [m], drawn every step (paper C.5)."""
    scan_drift: float = 0.05
    """Max uniform drift of the whole scan grid along each of x, y, z [m] (paper C.5: "ray-cast drift ... along each
    axis"), drawn per env at every reset and held for the episode: a bias of the robot's pose estimate, which the
    policy cannot average away over steps (the per-step part is scan_noise_z). x, y shift the points sampled (the
    reported x, y stay the nominal grid), z offsets every height."""
    scan_corrupt_fraction: float = 0.02
    """Fraction of scan points replaced by a wrong height each step (missing / unreliable returns, stage 2)."""
    scan_corrupt_height: float = 1.0
    """A corrupted return reads a height uniform in [-scan_corrupt_height, scan_corrupt_height] relative to the
    pelvis [m] (not from the paper, which gives no value)."""
    flat_gate_range: float = 0.05
    """G_flat: the terrain counts as flat when the scan heights within flat_gate_radius span less than this [m]."""
    flat_gate_radius: float = 0.5
    """G_flat: radius around the pelvis inspected [m]."""


@dataclass(kw_only=True)
class DomainRandCfg:
    """Stage-2 dynamics randomisation (paper Appendix C.5), drawn per env at every reset except the pushes
    (taga.envs.randomization.DomainRandomizer; docs/env.md, section Randomisation)."""

    enabled: bool = False
    """Master switch (stage 2 turns it on)."""
    payload_kg: tuple[float, float] = (-1.0, 3.0)
    """Mass added to payload_body [kg] (paper: "added base payload")."""
    com_offset_m: tuple[float, float] = (-0.05, 0.05)
    """Offset of payload_body's centre of mass along each of x, y, z of its frame [m]."""
    payload_body: str = "torso_link"
    """The body that carries the payload and the CoM offset. The paper says "base"; torso_link (7.8 kg, the upper
    body above the waist joints) is where a G1 carries a load, and its CoM moves the whole robot's 2x more per metre
    than the pelvis's (3.8 kg) would."""
    motor_delay_substeps: tuple[int, int] = (0, 3)
    """Motor delay in physics steps of G1RobotCfg.timestep (5 ms: 0-15 ms), inclusive range, per episode. Physics
    steps, not 20 ms policy steps: the paper trains in Isaac Lab, whose delayed-PD actuator counts its delay in
    physics steps (the PD loop's 200 Hz), and the paper's "0-3 delay steps" sit beside its 200 Hz PD. Applied by
    MuJoCo's actuator delay (each motor reads its target from its control history), so a delay shorter than a
    policy step acts within the step."""
    static_friction: tuple[float, float] = (0.3, 1.0)
    """Sliding friction coefficient of every robot geom's contacts. The robot's geoms outrank the terrain's (geom
    priority), so a contact takes this value, not MuJoCo's max of the two geoms (which kept every contact at the
    terrain's 1.0). The paper's dynamic friction [0.3, 0.8] is not used: MuJoCo's contact has one coefficient, the
    friction cone's, for sticking and sliding alike, so there is nothing a second coefficient could set."""
    restitution: tuple[float, float] = (0.0, 0.5)
    """Coefficient of restitution of the robot's contacts, in [0, 1): the rebound / impact speed of a bounce. Set
    through the contact's damping at unchanged stiffness (direct solref, taga.envs.randomization.restitution_solref);
    the realised value of a dropped body is measured in docs/env.md."""
    push_interval_s: tuple[float, float] = (10.0, 15.0)
    """Interval between pushes [s], redrawn after each push and at every reset."""
    push_vel: float = 0.5
    """A push changes the whole robot's planar velocity by a uniform draw in [-push_vel, push_vel] per axis [m/s]."""

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ValueError on an impossible range (also called by the randomiser, after any override)."""
        for name in ("payload_kg", "com_offset_m", "motor_delay_substeps", "static_friction", "restitution", "push_interval_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"DomainRandCfg.{name}: low {lo} above high {hi}")
        lo, hi = self.motor_delay_substeps
        if int(lo) != lo or int(hi) != hi or lo < 0:
            raise ValueError(f"DomainRandCfg.motor_delay_substeps must be integers >= 0, got {self.motor_delay_substeps}")
        if self.static_friction[0] <= 0:
            raise ValueError(f"DomainRandCfg.static_friction must be > 0, got {self.static_friction}")
        if self.restitution[0] < 0 or self.restitution[1] >= 1:
            raise ValueError(f"DomainRandCfg.restitution must lie in [0, 1), got {self.restitution}")
        if self.push_interval_s[0] <= 0 or self.push_vel < 0:
            raise ValueError(f"DomainRandCfg needs push_interval_s > 0 and push_vel >= 0, got {self.push_interval_s}, {self.push_vel}")


@dataclass(kw_only=True)
class TerrainCfg:
    """Which terrain the env builds (from the terrains package)."""

    kind: str = "flat"
    """'flat', 'rough' (random uniform heights), 'grid' (the curriculum grid of all types) or an
    evaluation set name ('eval:gaps', 'eval:stepping_stones', 'eval:beam', 'eval:high_platform', 'eval:c1', 'eval:c2')."""
    num_rows: int = 10
    """Grid rows = difficulty levels (paper: 10)."""
    num_cols: int = 20
    """Grid columns, allocated to terrain types by their sampling proportions (terrains.DEFAULT_PROPORTIONS):
    20 realises every share exactly (a count that cannot is refused, see terrains.allocate_columns; fewer columns
    than the 9 types make a reduced test grid)."""
    curriculum: bool = True
    """Move envs between levels by walking distance (grid only)."""
    progress_along_heading: bool = True
    """On tiles that steer (every kind but flat): the curriculum's walked distance is the progress along the tile's
    heading, max(0, (p - spawn) . heading), the traversal the paper promotes on, rather than the planar distance
    from the spawn point (legged_gym's rule, False), which a policy that turns away from an obstacle and walks beside
    it also earns (docs/results.md 2n)."""
    max_init_level: int = 2
    """Envs start on a level drawn uniformly from [0, max_init_level]."""
    pit_free_rows: int = 1
    """Lowest grid rows on which the pit types (gaps, stepping stones, beams) are flat ground
    (terrains.TerrainGridCfg.pit_free_rows; 0: the paper's interpolation on every row)."""
    proportions: Optional[dict[str, float]] = None
    """Column share of each terrain type on the grid (terrains.TerrainGridCfg.proportions); None takes
    terrains.DEFAULT_PROPORTIONS (one beam column in 20). Set whole, e.g. ``--set env.terrain.proportions="{...}"``.
    A run resumed under other shares restarts the envs whose column changed type on an initial level
    (G1TagaEnv.load_state_dict)."""
    seed: int = 0
    """Seed of the terrain generator."""
    perturbation: TerrainPerturbationCfg = field(default_factory=TerrainPerturbationCfg)
    """Stage-2 terrain perturbations of the grid (paper C.5): Perlin roughness, randomised gap-edge transition
    widths, edge obstacles; each number is a named field of terrains.TerrainPerturbationCfg (the paper gives
    none: all ours). Off unless perturbation.enabled, which tasks._stage_env sets for stage 2."""


@dataclass(kw_only=True)
class EnvCfg:
    """Everything the G1 TAGA env needs."""

    robot: G1RobotCfg = field(default_factory=G1RobotCfg)
    """The robot model."""
    terrain: TerrainCfg = field(default_factory=TerrainCfg)
    """The terrain."""
    commands: CommandCfg = field(default_factory=CommandCfg)
    """Velocity commands."""
    observations: ObservationCfg = field(default_factory=ObservationCfg)
    """Observation groups, noise, sensor rates."""
    rewards: RewardParams = field(default_factory=RewardParams)
    """Constants inside the reward formulas."""
    reward_weights: dict[str, float] | None = None
    """Per-term weights; None takes the paper's table for `stage`."""
    terminations: TerminationParams = field(default_factory=TerminationParams)
    """Termination thresholds."""
    domain_rand: DomainRandCfg = field(default_factory=DomainRandCfg)
    """Stage-2 domain randomisation."""
    stage: int = 1
    """Training stage: 1 (clean) or 2 (fine-tuning: stage-2 weights, noise, randomisation)."""
    decimation: int = 4
    """Physics steps per policy step: 4 x 5 ms = 20 ms, the policy runs at 50 Hz (paper)."""
    action_scale: float = 0.25
    """Joint target = default pose + action_scale * action [rad] (see action_scale_by_effort)."""
    action_scale_by_effort: bool = False
    """If True, joint j's scale is action_scale * effort_limit_j / kp_j (mjlab's convention): an action of 1/action_scale
    asks for the joint's full torque from its PD, so every joint gets the same torque authority per unit action."""
    only_positive_rewards: bool = False
    """Clip each step's summed reward at 0 (legged_gym's only_positive_rewards): with penalties larger than the
    positive terms, a negative step reward pays the policy to end its episode early (measured, docs/results.md)."""
    gait_swing_amplitude: float = 0.0
    """Gait prior [rad] (with the gait clock): each leg in its scheduled swing gets joint-target offsets hip pitch
    -A s, knee +2A s, ankle pitch -A s with s = sin(pi (phase - stance) / (1 - stance)), a periodic stepping
    reference the policy's action adds to (as in policies modulating trajectory generators); 0.25 rad lifts the
    sole ~7 cm. 0 turns it off."""
    gait_period_s: float = 0.0
    """Gait clock (the blind baseline's recipe, not in the paper): with a period > 0 the env keeps a phase per env
    advancing by dt / period each step (the right leg half a period behind the left), hands out sin / cos of each
    leg's phase as the ``gait`` observation group, and the gait_contact / swing_height terms read it
    (their constants in RewardParams); 0 turns the clock off."""
    gait_period_from_reference: bool = False
    """With the gait clock: each env's period follows its commanded forward speed as two steps at the cadence of the
    AMP style reference's walk at that speed (taga.algorithms.reference_motion.step_frequency, human cadence by
    dynamic similarity), clamped to [gait_period_s, gait_period_max_s]. The fixed 0.8 s clock steps 2.5 times a
    second at every speed, a 0.30 m step at 0.8 m/s where the reference steps 0.43 m and level 2's 0.25 m trenches
    need ~0.42 m (docs/results.md 2u). False keeps the fixed period gait_period_s."""
    gait_period_max_s: float = 1.1
    """With gait_period_from_reference: the longest gait period [s] (the reference's period at |c_x| = 0.74 m/s;
    slower commands keep it, so a resumed 0.8 s walk meets at most a 1.375x longer step)."""
    gait_mirror_start: bool = True
    """With the gait clock: a reset starts an env's clock at phase 0 (the left leg's stance first) or, with
    probability 1/2, at 0.5 (the right leg's first: the mirror image of the other start), so that the episodes'
    start states are mirror-symmetric as a whole. Started always at 0, a symmetric policy whose gait settled into a
    turning limit cycle entered the same cycle in every episode and turned one way everywhere (docs/results.md 2n);
    False restores that start."""
    action_clip: float = 10.0
    """Actions are clipped to [-action_clip, action_clip] before scaling."""
    nthread: int = 0
    """Threads of MuJoCo's batch stepping; 0 uses every core."""
    sim: str = "c"
    """Physics backend (taga.envs.physics.BACKENDS; train.py --sim): "c", C MuJoCo on CPU threads through
    mujoco.batch (the default), or "warp", MuJoCo Warp on ``sim_device`` (stage 1 only: the stage-2 randomisation
    writes per-env model fields through mujoco.batch; docs/scale.md)."""
    sim_device: str | None = None
    """Warp device of the "warp" backend: "cuda", "cuda:N" or "cpu" (warp's CPU device: slow, for tests); None
    picks CUDA and fails clearly without it."""
    max_joint_vel_sane: float = 200.0
    """A joint speed above this [rad/s] (or any NaN) marks the physics of an env unstable: it is reset."""
    init_joint_noise: float = 0.05
    """Uniform noise on the initial joint positions [rad]."""
    init_yaw_noise: float = 0.3
    """Uniform noise on the initial heading around the tile's traversal direction [rad]."""
