"""Facts about the Unitree G1 (29 DoF) shared by the env, the models and the algorithms.

Pure Python / torch: no MuJoCo here. The joint order is the one of the policy's action vector and of
every joint-sized observation slice (left leg, right leg, waist, left arm, right arm).
"""

from __future__ import annotations

import torch

JOINT_NAMES: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint",
    "left_knee_joint", "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint",
    "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint",
    "left_elbow_joint", "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint",
    "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)
NUM_JOINTS = len(JOINT_NAMES)
assert NUM_JOINTS == 29

LEG_JOINTS = tuple(range(0, 12))
WAIST_JOINTS = (12, 13, 14)
ARM_JOINTS = tuple(range(15, 29))
HIP_JOINTS = (1, 2, 7, 8)
"""Hip roll and yaw joints (the 'hip deviation' reward penalises these; hip pitch is the gait's own)."""

DEFAULT_JOINT_POS: dict[str, float] = {
    "left_hip_pitch_joint": -0.312, "left_knee_joint": 0.669, "left_ankle_pitch_joint": -0.363,
    "right_hip_pitch_joint": -0.312, "right_knee_joint": 0.669, "right_ankle_pitch_joint": -0.363,
    "left_shoulder_pitch_joint": 0.2, "left_shoulder_roll_joint": 0.2, "left_elbow_joint": 0.6,
    "right_shoulder_pitch_joint": 0.2, "right_shoulder_roll_joint": -0.2, "right_elbow_joint": 0.6,
}
"""Standing pose with bent knees (all unlisted joints 0)."""


def default_joint_pos() -> torch.Tensor:
    """The standing pose as a (29,) tensor in JOINT_NAMES order."""
    return torch.tensor([DEFAULT_JOINT_POS.get(n, 0.0) for n in JOINT_NAMES], dtype=torch.float32)


def _mirror_spec() -> tuple[list[int], list[float]]:
    """Left-right mirror of the joint vector: index permutation and sign.

    Mirroring about the robot's sagittal (x-z) plane swaps left and right joints; roll and yaw
    joints (rotation about x or z) change sign, pitch joints (about y) and the knee/elbow keep it.
    """
    perm, sign = [], []
    for name in JOINT_NAMES:
        if name.startswith("left_"):
            other = "right_" + name[len("left_"):]
        elif name.startswith("right_"):
            other = "left_" + name[len("right_"):]
        else:
            other = name
        perm.append(JOINT_NAMES.index(other))
        sign.append(-1.0 if ("roll" in name or "yaw" in name) else 1.0)
    return perm, sign


JOINT_MIRROR_PERM, JOINT_MIRROR_SIGN = _mirror_spec()


def mirror_joints(x: torch.Tensor) -> torch.Tensor:
    """Mirror a (..., 29) joint-space tensor (positions, velocities, actions, offsets from a symmetric pose)."""
    sign = torch.tensor(JOINT_MIRROR_SIGN, dtype=x.dtype, device=x.device)
    return x[..., JOINT_MIRROR_PERM] * sign


def mirror_vector(x: torch.Tensor) -> torch.Tensor:
    """Mirror a (..., 3) polar vector (velocity, gravity, position): y flips."""
    return x * torch.tensor([1.0, -1.0, 1.0], dtype=x.dtype, device=x.device)


def mirror_axial(x: torch.Tensor) -> torch.Tensor:
    """Mirror a (..., 3) axial vector (angular velocity): x and z flip."""
    return x * torch.tensor([-1.0, 1.0, -1.0], dtype=x.dtype, device=x.device)


def mirror_command(x: torch.Tensor) -> torch.Tensor:
    """Mirror a (..., 3) command (v_x, v_y, yaw rate): v_y and yaw rate flip."""
    return x * torch.tensor([1.0, -1.0, -1.0], dtype=x.dtype, device=x.device)
