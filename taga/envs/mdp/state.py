"""The per-step quantities every reward and termination term reads.

The env fills one ``MdpState`` per policy step from its batched MuJoCo arrays (no per-env Python);
reward and termination functions are pure functions of it, so each can be unit-tested on a state
built by hand. All tensors have the env batch B as their first dimension.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional

import torch


@dataclass
class MdpState:
    # Task
    command: torch.Tensor
    """(B, 3) commanded (v_x, v_y, yaw rate) in the robot's heading frame."""
    torso_lin_vel: torch.Tensor
    """(B, 3) torso linear velocity in the torso's yaw-aligned (heading) frame [m/s]."""
    torso_ang_vel: torch.Tensor
    """(B, 3) torso angular velocity in the torso frame [rad/s] (the IMU gyro)."""
    torso_gravity: torch.Tensor
    """(B, 3) gravity direction in the torso frame."""
    pelvis_gravity: torch.Tensor
    """(B, 3) gravity direction in the pelvis frame."""
    # Joints
    q: torch.Tensor
    """(B, 29) joint positions [rad]."""
    dq: torch.Tensor
    """(B, 29) joint velocities [rad/s]."""
    ddq: torch.Tensor
    """(B, 29) joint accelerations [rad/s^2] (finite difference over the policy step)."""
    tau: torch.Tensor
    """(B, 29) actuator torques [N m]."""
    action: torch.Tensor
    """(B, 29) current policy action."""
    prev_action: torch.Tensor
    """(B, 29) previous policy action."""
    # Links and contacts
    link_acc: torch.Tensor
    """(B, nbody) norm of each link's linear acceleration [m/s^2] (finite difference of positions)."""
    nonfoot_force: torch.Tensor
    """(B, n_nonfoot, 3) net contact force on each non-foot link [N]."""
    illegal_force: torch.Tensor
    """(B, n_illegal) norm of the net contact force on each link whose contact is terminal [N]."""
    foot_force: torch.Tensor
    """(B, 2, 3) net contact force on each foot (left, right), world frame [N]."""
    foot_contact: torch.Tensor
    """(B, 2) bool, foot in contact (force above the contact threshold)."""
    foot_air_time: torch.Tensor
    """(B, 2) time since the foot last left the ground, 0 while in contact [s]."""
    foot_contact_time: torch.Tensor
    """(B, 2) time since the foot last touched down, 0 while in the air [s]."""
    foot_last_air_time: torch.Tensor
    """(B, 2) duration of the foot's last completed swing [s]."""
    foot_last_contact_time: torch.Tensor
    """(B, 2) duration of the foot's last completed stance [s]."""
    foot_vel: torch.Tensor
    """(B, 2, 3) foot (sole site) linear velocity, world frame [m/s]."""
    foot_gravity: torch.Tensor
    """(B, 2, 3) gravity direction in each foot's frame."""
    foot_pos: torch.Tensor
    """(B, 2, 3) sole site positions, world frame [m]."""
    foot_height: torch.Tensor
    """(B, 2) sole height above the terrain under it [m]."""
    gait_phase: torch.Tensor
    """(B, 2) gait-clock phase of each leg (left, right) in [0, 1) (all 0 without a clock)."""
    hip_pitch_acc: torch.Tensor
    """(B, 2) norm of each hip-pitch link's linear acceleration, gravity removed [m/s^2]."""
    # Terrain
    flat_gate: torch.Tensor
    """(B,) G_flat(h_t): 1 where the local terrain is flat enough to ask for an upright torso, else 0."""
    root_height_terrain: torch.Tensor
    """(B,) pelvis height above the terrain under it [m]."""
    root_height_origin: torch.Tensor
    """(B,) pelvis height above the tile's lowest walkable surface (the terrain origin) [m]."""
    out_of_bounds: torch.Tensor
    """(B,) bool, pelvis outside the valid terrain region."""
    penetration: torch.Tensor
    """(B, npts) depth of the robot's volume sample points below the terrain surface [m] (>0 inside)."""
    penetration_speed: torch.Tensor
    """(B, npts) speed of those sample points [m/s]."""
    # Limits (broadcast, (29,) or (29, 2))
    q0: torch.Tensor
    """(29,) default joint positions."""
    q_limits: torch.Tensor
    """(29, 2) joint position limits [rad]."""
    dq_max: torch.Tensor
    """(29,) joint velocity limits [rad/s]."""
    tau_max: torch.Tensor
    """(29,) joint torque limits [N m]."""
    # Episode
    episode_time: torch.Tensor
    """(B,) time since the episode began [s]."""
    heading_error: Optional[torch.Tensor] = None
    """(B,) wrap(yaw - the tile's heading) of the pelvis on terrain that steers, 0 elsewhere [rad] (the env always
    sets it; None in a state built without it, where ``off_course`` never ends an episode)."""
    stalled: Optional[torch.Tensor] = None
    """(B,) bool: this step closes a stall window (``TerminationParams.stall_window_s``) over which the env walked
    less than required (the env sets it when the window is on; None otherwise, where ``stalled`` never fires)."""
    foot_support: Optional[torch.Tensor] = None
    """(B, 2) share of each sole's footprint over ground no more than ``RewardParams.foot_edge_drop`` below it
    (taga.envs.footholds; the env sets it only when the ``foot_edge`` term is weighted, None otherwise)."""

    @property
    def num_envs(self) -> int:
        return self.command.shape[0]

    @staticmethod
    def field_names() -> list[str]:
        return [f.name for f in fields(MdpState)]
