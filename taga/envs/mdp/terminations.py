"""Termination conditions of the paper's Appendix C.3, one small function each.

Each maps ``(state: MdpState, p: TerminationParams) -> BoolTensor[B]``. ``TERMINATION_TABLE`` lists
them in the paper's order, then ``off_course`` and ``stalled`` (ours, off unless ``max_heading_error`` /
``stall_window_s`` is set); ``time_out`` and ``out_of_terrain`` are reported to PPO as time-outs (bootstrapped).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import torch

from taga.envs.mdp.state import MdpState


@dataclass(kw_only=True)
class TerminationParams:
    """Thresholds of Appendix C.3 (all given by the paper but ``max_heading_error``, ours and off by default)."""

    episode_length_s: float = 20.0
    """Maximum episode length [s]."""
    illegal_contact_force: float = 1.0
    """Contact force on a monitored non-foot link that ends the episode [N]."""
    max_tilt: float = 0.8
    """Angle between the torso-frame gravity and the downward axis that ends the episode [rad]."""
    min_root_height_origin: float = 0.5
    """Pelvis height above the terrain origin (the tile's lowest walkable surface) below which the episode ends [m]."""
    min_root_clearance: float = 0.2
    """Pelvis height above the local terrain below which the episode ends [m]."""
    foot_contact_force: float = 1.0
    """A foot is in contact above this force [N] (for the hip-acceleration check)."""
    max_hip_acc: float = 225.0
    """Hip-pitch link acceleration while its foot is in contact that ends the episode [m/s^2]."""
    max_heading_error: Optional[float] = None
    """Ours, not in the paper; None: off. |yaw - the tile's heading| above which the episode ends as a failure
    (``off_course``) [rad]: a robot that turns away from its obstacle course has not crossed it. Without it PPO
    bought survival on the grid by turning off the lane (docs/results.md 2o: after 700 iterations the seeing MLP
    teacher ended its episodes 83 deg off its heading, median, 2.7 m to the left of its lane)."""
    stall_window_s: Optional[float] = None
    """Ours, not in the paper; None: off. Every this many seconds of an episode the env compares the progress
    made over the window with ``stall_min_progress`` x the commanded distance; short of it the episode ends as a
    failure (``stalled``) [s]. Without it the seeing teacher learned to stop before a pit edge and step in place
    there, or back away, rather than risk the crossing (docs/results.md 2p)."""
    stall_min_progress: float = 0.25
    """Share of the window's commanded distance (forward command x window) that must be walked along the heading
    (the planar distance from the spawn point on terrain that does not steer) for the episode to go on."""
    stall_min_command: float = 0.2
    """Forward commands below this [m/s] (standing ones included) are never stalled."""


Cond = Callable[[MdpState, TerminationParams], torch.Tensor]


def time_out(s: MdpState, p: TerminationParams) -> torch.Tensor:
    return s.episode_time >= p.episode_length_s - 1e-6


def out_of_terrain(s: MdpState, p: TerminationParams) -> torch.Tensor:
    return s.out_of_bounds


def illegal_contact(s: MdpState, p: TerminationParams) -> torch.Tensor:
    return (s.illegal_force > p.illegal_contact_force).any(dim=-1)


def bad_orientation(s: MdpState, p: TerminationParams) -> torch.Tensor:
    cos = (-s.torso_gravity[:, 2]).clamp(-1.0, 1.0)
    return torch.acos(cos) > p.max_tilt


def low_height(s: MdpState, p: TerminationParams) -> torch.Tensor:
    return (s.root_height_origin < p.min_root_height_origin) | (s.root_height_terrain < p.min_root_clearance)


def off_course(s: MdpState, p: TerminationParams) -> torch.Tensor:
    if p.max_heading_error is None or s.heading_error is None:
        return torch.zeros(s.num_envs, dtype=torch.bool, device=s.command.device)
    return s.heading_error.abs() > p.max_heading_error


def stalled(s: MdpState, p: TerminationParams) -> torch.Tensor:
    if p.stall_window_s is None or s.stalled is None:
        return torch.zeros(s.num_envs, dtype=torch.bool, device=s.command.device)
    return s.stalled


def hip_impact(s: MdpState, p: TerminationParams) -> torch.Tensor:
    in_contact = s.foot_force.norm(dim=-1) > p.foot_contact_force
    return (in_contact & (s.hip_pitch_acc > p.max_hip_acc)).any(dim=-1)


TERMINATION_TABLE: dict[str, Cond] = {
    "time_out": time_out,
    "out_of_terrain": out_of_terrain,
    "illegal_contact": illegal_contact,
    "bad_orientation": bad_orientation,
    "low_height": low_height,
    "hip_impact": hip_impact,
    "off_course": off_course,
    "stalled": stalled,
}
TIME_OUT_TERMS = ("time_out", "out_of_terrain")
"""Truncations, not failures (paper item 1: timeout and terrain boundary): PPO bootstraps them."""
