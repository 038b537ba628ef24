"""Reward terms of the paper's reward table (tab:reward_terms), one small function each.

Every function maps ``(state: MdpState, p: RewardParams) -> Tensor[B]`` and returns the *unweighted*
term exactly as the table's formula column writes it; the weights live in ``REWARD_TABLE`` below,
one row per term, stage-1 weight and stage-2 (fine-tuning) weight side by side, as the paper lists
them. The env multiplies by weight * dt (the policy step) and sums.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from taga.common.g1 import ARM_JOINTS, HIP_JOINTS, WAIST_JOINTS
from taga.envs.mdp.state import MdpState


@dataclass(kw_only=True)
class RewardParams:
    """Constants inside the reward formulas. The paper leaves these open unless noted."""

    sigma_v: float = 0.5
    """sigma_v of linear velocity tracking [m/s]: error 0.5 m/s gives exp(-1)."""
    sigma_omega: float = 0.5
    """sigma_omega of yaw velocity tracking [rad/s]."""
    progress_cmd_min: float = 0.3
    """Forward progress is checked only when c_x exceeds this [m/s] (paper)."""
    progress_v_slow: float = 0.15
    """Forward progress: first and third thresholds +-0.15 m/s on v_x (paper)."""
    air_time_mode_max: float = 0.4
    """Foot air time: the mode time T_mode (current air or stance time) is clipped here [s]."""
    air_time_cmd_min: float = 0.1
    """I_cmd of foot air time: the command norm must exceed this [m/s or rad/s]."""
    gait_time_clip: float = 0.5
    """Clip of the air/contact time variance (paper: 0.5 s)."""
    stumble_ratio: float = 4.0
    """Foot stumble: horizontal contact force above this times the vertical one (paper: 4)."""
    d_min: float = 0.2
    """Feet too near: minimum horizontal distance between the soles [m]."""
    rho_q: float = 0.95
    """Soft joint position limits: the central fraction rho_q of each joint's range."""
    rho_dq: float = 0.9
    """Joint velocity limit: fraction rho_qdot of the URDF velocity limit."""
    rho_tau: float = 0.9
    """Joint torque limit: fraction rho_tau of the URDF effort limit."""
    eps_f: float = 1.0
    """Undesired contact: force threshold epsilon_f [N] (same as the termination's 1 N)."""
    eps_c: float = 0.1
    """Stand still: the command counts as zero below epsilon_c [m/s, rad/s]."""
    stand_still_b: float = 0.1
    """Stand still: allowance b on ||q - q0||_1 [rad] before the penalty starts."""
    penetration_eps: float = 0.1
    """Volume penetration: epsilon added to the point speed [m/s]."""
    stance_fraction: float = 0.55
    """Gait clock (baseline terms): a leg is scheduled in stance while its phase is below this."""
    swing_height: float = 0.08
    """Gait clock (baseline terms): target sole height of a swing foot above the terrain [m]."""
    clearance_at_lowest_point: bool = False
    """Swing clearance (baseline term): measure a foot's height at the lowest point of its sole (toe or heel,
    from the foot's tilt) instead of at its sole site, so a foot that lifts its heel and drags its toe earns
    nothing."""
    gait_tracking_gate: bool = False
    """Gait clock (baseline terms): multiply gait_contact and swing_clearance by the linear-velocity tracking kernel
    exp(-|v_xy - c_xy|^2 / sigma_v^2), so the clock pays a step only in proportion to how well the robot moves as
    commanded. Without it, stepping in place earns the clock's terms in full (about 70 % of g1_taga's reward per
    second), and on the terrain grid PPO turned a walk that fell into stepping in place that did not
    (docs/results.md 2o)."""
    sole_half_length: float = 0.085
    """Distance from the G1 sole site to its toe and heel spheres along the foot [m] (URDF: 0.12 and -0.05 m
    about the site's 0.035)."""
    sole_half_width: float = 0.03
    """Distance from the G1 sole site to its outer sole spheres across the foot [m]."""
    foot_edge_drop: float = 0.05
    """Foot edge (baseline term): a footprint point counts as supported where the ground under it lies no more
    than this below the sole [m] (taga.envs.footholds)."""


Term = Callable[[MdpState, RewardParams], torch.Tensor]


# ---- Task objective ---------------------------------------------------------------------------

def alive(s: MdpState, p: RewardParams) -> torch.Tensor:
    return torch.ones(s.num_envs, device=s.command.device)


def track_lin_vel(s: MdpState, p: RewardParams) -> torch.Tensor:
    err = (s.torso_lin_vel[:, :2] - s.command[:, :2]).square().sum(-1)
    return torch.exp(-err / p.sigma_v**2)


def track_yaw_vel(s: MdpState, p: RewardParams) -> torch.Tensor:
    err = (s.torso_ang_vel[:, 2] - s.command[:, 2]).square()
    return torch.exp(-err / p.sigma_omega**2)


def yaw_command(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.command[:, 2].abs()


def forward_progress(s: MdpState, p: RewardParams) -> torch.Tensor:
    vx = s.torso_lin_vel[:, 0]
    active = (s.command[:, 0] > p.progress_cmd_min).float()
    slow = (vx < p.progress_v_slow).float() + (vx < 0.0).float() + (vx < -p.progress_v_slow).float()
    return active * slow


# ---- Posture ----------------------------------------------------------------------------------

def torso_ang_vel(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.torso_ang_vel[:, :2].square().sum(-1)


def torso_orientation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.flat_gate * s.torso_gravity[:, :2].square().sum(-1)


def pelvis_orientation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.pelvis_gravity[:, :2].square().sum(-1)


# ---- Joints -----------------------------------------------------------------------------------

def joint_torque(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.tau.square().sum(-1)


def joint_vel(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.dq.square().sum(-1)


def joint_acc(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.ddq.square().sum(-1)


def link_acc(s: MdpState, p: RewardParams) -> torch.Tensor:
    return s.link_acc.mean(-1)


def _deviation(s: MdpState, idx: slice | torch.Tensor) -> torch.Tensor:
    return s.q[:, idx] - s.q0[idx]


_HIP = torch.tensor(HIP_JOINTS)
# the arm and waist joints are contiguous in g1.JOINT_NAMES: slices, no gather
_ARMS = slice(ARM_JOINTS[0], ARM_JOINTS[-1] + 1)
_WAIST = slice(WAIST_JOINTS[0], WAIST_JOINTS[-1] + 1)
assert tuple(range(29)[_ARMS]) == ARM_JOINTS and tuple(range(29)[_WAIST]) == WAIST_JOINTS


def hip_deviation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return _deviation(s, _HIP.to(s.q.device)).square().sum(-1)


def arm_deviation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return _deviation(s, _ARMS).abs().sum(-1)


def waist_deviation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return _deviation(s, _WAIST).abs().sum(-1)


def joint_pos_limit(s: MdpState, p: RewardParams) -> torch.Tensor:
    """dist(q, Q): how far each joint is outside its soft range Q (the central rho_q of its limits)."""
    lo, hi = s.q_limits[:, 0], s.q_limits[:, 1]
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * p.rho_q
    return ((mid - half - s.q).clamp(min=0.0) + (s.q - mid - half).clamp(min=0.0)).sum(-1)


def joint_vel_limit(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.dq.abs() - p.rho_dq * s.dq_max).clamp(min=0.0).sum(-1)


def joint_torque_limit(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.tau.abs() - p.rho_tau * s.tau_max).clamp(min=0.0).square().sum(-1)


def action_rate(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.action - s.prev_action).square().sum(-1)


# ---- Contact and gait -------------------------------------------------------------------------

def undesired_contact(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.nonfoot_force.norm(dim=-1) > p.eps_f).float().sum(-1)


def foot_air_time(s: MdpState, p: RewardParams) -> torch.Tensor:
    """I_cmd * I_single * min_f T_mode: in single stance, the shorter of the stance foot's contact
    time and the swing foot's air time (each clipped), so long, clean single-support phases pay."""
    mode_time = torch.where(s.foot_contact, s.foot_contact_time, s.foot_air_time).clamp(max=p.air_time_mode_max)
    single = (s.foot_contact.sum(-1) == 1).float()
    cmd = (s.command.norm(dim=-1) > p.air_time_cmd_min).float()
    return cmd * single * mode_time.min(dim=-1).values


def gait_time_variance(s: MdpState, p: RewardParams) -> torch.Tensor:
    air = s.foot_last_air_time.clamp(max=p.gait_time_clip)
    con = s.foot_last_contact_time.clamp(max=p.gait_time_clip)
    return air.var(dim=-1, unbiased=False) + con.var(dim=-1, unbiased=False)


def foot_stumble(s: MdpState, p: RewardParams) -> torch.Tensor:
    fxy = s.foot_force[..., :2].norm(dim=-1)
    return (fxy > p.stumble_ratio * s.foot_force[..., 2].abs()).any(dim=-1).float()


def foot_slide(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.foot_contact.float() * s.foot_vel[..., :2].norm(dim=-1)).sum(-1)


def foot_orientation(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.foot_contact.float() * s.foot_gravity[..., :2].norm(dim=-1)).sum(-1)


def no_fly(s: MdpState, p: RewardParams) -> torch.Tensor:
    return (s.foot_contact.sum(-1) == 0).float()


def feet_too_near(s: MdpState, p: RewardParams) -> torch.Tensor:
    d = (s.foot_pos[:, 0, :2] - s.foot_pos[:, 1, :2]).norm(dim=-1)
    return (p.d_min - d).clamp(min=0.0)


# ---- Fine-tuning only -------------------------------------------------------------------------

def volume_penetration(s: MdpState, p: RewardParams) -> torch.Tensor:
    depth = s.penetration.clamp(min=0.0)
    return ((depth > 0).float() * (s.penetration_speed + p.penetration_eps) * depth).sum(-1)


def stand_still(s: MdpState, p: RewardParams) -> torch.Tensor:
    zero_cmd = (s.command[:, :2].norm(dim=-1) < p.eps_c) & (s.command[:, 2].abs() < p.eps_c)
    return zero_cmd.float() * ((s.q - s.q0).abs().sum(-1) - p.stand_still_b)


@dataclass(frozen=True)
class RewardTerm:
    func: Term
    stage1: float
    """Weight in the first stage."""
    stage2: float
    """Weight in the second (fine-tuning) stage: the table's value in parentheses, else the same."""


# The paper's tab:reward_terms, row for row.
REWARD_TABLE: dict[str, RewardTerm] = {
    # Task objective
    "alive":              RewardTerm(alive,              3.0,      3.0),
    "track_lin_vel":      RewardTerm(track_lin_vel,      2.0,      2.5),
    "track_yaw_vel":      RewardTerm(track_yaw_vel,      3.0,      3.0),
    "yaw_command":        RewardTerm(yaw_command,       -1.0,     -1.0),
    "forward_progress":   RewardTerm(forward_progress,  -0.5,     -0.5),
    # Posture regularization
    "torso_ang_vel":      RewardTerm(torso_ang_vel,     -0.05,    -0.05),
    "torso_orientation":  RewardTerm(torso_orientation, -2.0,     -2.0),
    "pelvis_orientation": RewardTerm(pelvis_orientation, -0.5,    -0.5),
    # Joint regularization
    "joint_torque":       RewardTerm(joint_torque,      -1.5e-7,  -1.5e-7),
    "joint_vel":          RewardTerm(joint_vel,         -5.0e-4,  -5.0e-4),
    "joint_acc":          RewardTerm(joint_acc,         -1.25e-7, -1.25e-7),
    "link_acc":           RewardTerm(link_acc,          -0.01,    -0.01),
    "hip_deviation":      RewardTerm(hip_deviation,     -0.1,     -0.1),
    "arm_deviation":      RewardTerm(arm_deviation,     -0.3,     -0.3),
    "waist_deviation":    RewardTerm(waist_deviation,   -1.0,     -1.0),
    "joint_pos_limit":    RewardTerm(joint_pos_limit,   -5.0,     -5.0),
    "joint_vel_limit":    RewardTerm(joint_vel_limit,   -1.0,     -1.0),
    "joint_torque_limit": RewardTerm(joint_torque_limit, -0.01,   -0.01),
    "action_rate":        RewardTerm(action_rate,       -0.005,   -0.005),
    # Contact and gait
    "undesired_contact":  RewardTerm(undesired_contact, -1.0,     -1.0),
    "foot_air_time":      RewardTerm(foot_air_time,      0.25,     0.25),
    "gait_time_variance": RewardTerm(gait_time_variance, -0.7,    -2.0),
    "foot_stumble":       RewardTerm(foot_stumble,      -2.0,     -5.0),
    "foot_slide":         RewardTerm(foot_slide,        -0.1,     -0.1),
    "foot_orientation":   RewardTerm(foot_orientation,  -0.5,     -0.5),
    "no_fly":             RewardTerm(no_fly,            -2.0,     -2.0),
    "feet_too_near":      RewardTerm(feet_too_near,     -1.0,     -5.0),
    # Fine-tuning only
    "volume_penetration": RewardTerm(volume_penetration, 0.0,     -1.0),
    "stand_still":        RewardTerm(stand_still,        0.0,     -0.3),
}


# ---- Blind-baseline terms (not in the paper: the g1_mlp recipe's gait clock) -------------------------------

def gait_contact(s: MdpState, p: RewardParams) -> torch.Tensor:
    """Number of feet (0-2) whose contact matches the gait clock's schedule: stance while phase < stance_fraction."""
    scheduled = s.gait_phase < p.stance_fraction
    return _gait_gate((s.foot_contact == scheduled).float().sum(-1), s, p)


def _gait_gate(term: torch.Tensor, s: MdpState, p: RewardParams) -> torch.Tensor:
    """``term`` times the linear-velocity tracking kernel when ``gait_tracking_gate`` is on."""
    return term * track_lin_vel(s, p) if p.gait_tracking_gate else term


def swing_height(s: MdpState, p: RewardParams) -> torch.Tensor:
    """Sum over the feet in the air of (sole height above the terrain - target)^2 [m^2]."""
    air = (~s.foot_contact).float()
    return (air * (s.foot_height - p.swing_height).square()).sum(-1)


def lowest_sole_height(s: MdpState, p: RewardParams) -> torch.Tensor:
    """(B, 2) height above the terrain of each foot's lowest sole corner [m]: the sole site's height less the
    corners' drop under the foot's tilt, a |g_x| + b |g_y| for the projected gravity g in the foot frame (a, b the
    sole's half length and width)."""
    g = s.foot_gravity
    return s.foot_height - p.sole_half_length * g[..., 0].abs() - p.sole_half_width * g[..., 1].abs()


def swing_clearance(s: MdpState, p: RewardParams) -> torch.Tensor:
    """Sum over the feet scheduled in swing of their sole height above the terrain as a fraction of the target
    height, capped at 1: a dense pull to lift each foot when its clock says so. With
    ``clearance_at_lowest_point`` the height is the lowest sole corner's (``lowest_sole_height``)."""
    swing = (s.gait_phase >= p.stance_fraction).float()
    height = lowest_sole_height(s, p) if p.clearance_at_lowest_point else s.foot_height
    return _gait_gate((swing * (height / p.swing_height).clamp(0.0, 1.0)).sum(-1), s, p)


def foot_edge(s: MdpState, p: RewardParams) -> torch.Tensor:
    """Sum over the feet in contact of the share of the sole's footprint without ground under it (0-2): a dense
    penalty for standing with the toe or heel over a trench or a stone's edge, where a foothold gives way.
    Not in the paper (Extreme Parkour's feet-edge penalty, in shares of the sole): on g1_taga the gap crossings
    landed short, the sole half over the far edge, and a third of the stones' touchdowns had less than 3/4 of the
    sole on a stone (docs/results.md 2r). Needs ``s.foot_support`` (the env sets it when this term is weighted)."""
    if s.foot_support is None:
        raise ValueError("foot_edge needs MdpState.foot_support (set by the env when the term has a weight)")
    return (s.foot_contact.float() * (1.0 - s.foot_support)).sum(-1)


BASELINE_TERMS: dict[str, Term] = {
    "gait_contact": gait_contact,
    "swing_height": swing_height,
    "swing_clearance": swing_clearance,
    "foot_edge": foot_edge,
}
"""Terms only the blind baseline's recipe weights (tasks.G1_MLP_REWARD_WEIGHTS); the paper's table stays as printed."""


def term_function(name: str) -> Term:
    """The function of a reward term of the paper's table or of the baseline terms."""
    if name in REWARD_TABLE:
        return REWARD_TABLE[name].func
    if name in BASELINE_TERMS:
        return BASELINE_TERMS[name]
    raise KeyError(f"unknown reward term '{name}'; known: {sorted(REWARD_TABLE) + sorted(BASELINE_TERMS)}")


def reward_weights(stage: int) -> dict[str, float]:
    """The table's weights for training stage 1 or 2."""
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage}")
    return {k: (t.stage1 if stage == 1 else t.stage2) for k, t in REWARD_TABLE.items()}
