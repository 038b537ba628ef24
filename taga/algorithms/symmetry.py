"""Left-right mirror of G1 observations and actions, for rsl-rl's symmetry extension (Mittal et al. 2024).

``g1_data_augmentation`` follows rsl-rl 5.5.1's ``data_augmentation_func(env, obs, actions)`` contract: it returns
``(obs_aug, actions_aug)`` with the originals first and their mirrors stacked after them along dim 0 (either may be
None when given None). The mirror is about the robot's sagittal (x-z) plane:

============ ==================================================================================================
group        mirror
============ ==================================================================================================
proprio      per frame (5 x 96): angular velocity axial (x, z flip), gravity polar (y flips), q - q0, qdot and the
             previous action by the joint mirror (swap left/right, negate roll and yaw), command (v_y, yaw flip)
height_scan  (3, 21, 21): reverse the j (y) index and negate the y channel
depth        (1, 36, 64): reverse the width (the horizontally flipped virtual camera)
privileged   linear velocity polar, height unchanged, contact flags (left, right) swapped
amp          taga.common.amp.mirror_amp
gait         the blind baseline's clock (sin L, sin R, cos L, cos R): left and right swapped
actions      the joint mirror (targets are q0 + scale * a with a symmetric q0)
============ ==================================================================================================
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict

from taga.common import g1, layout
from taga.common.amp import AMP_DIM, mirror_amp

SYMMETRY_FUNC = "taga.algorithms.symmetry:g1_data_augmentation"


def symmetry_cfg(use_data_augmentation: bool = True, use_mirror_loss: bool = False, mirror_loss_coeff: float = 0.0) -> dict:
    """The ``symmetry_cfg`` dict of the rsl-rl algorithm config."""
    return {
        "use_data_augmentation": use_data_augmentation,
        "use_mirror_loss": use_mirror_loss,
        "mirror_loss_coeff": mirror_loss_coeff,
        "data_augmentation_func": SYMMETRY_FUNC,
    }


def _check_last(x: torch.Tensor, shape: tuple[int, ...], name: str) -> None:
    if tuple(x.shape[x.dim() - len(shape):]) != shape:
        raise ValueError(f"observation group '{name}' must end in shape {shape}, got {tuple(x.shape)}")


def mirror_proprio(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., HISTORY * FRAME) proprioceptive histories."""
    _check_last(x, (layout.PROPRIO_DIM,), "proprio")
    f = x.reshape(x.shape[:-1] + (layout.HISTORY, layout.FRAME))
    out = torch.cat(
        (
            g1.mirror_axial(f[..., layout.ANG_VEL]),
            g1.mirror_vector(f[..., layout.GRAVITY]),
            g1.mirror_joints(f[..., layout.JOINT_POS]),
            g1.mirror_joints(f[..., layout.JOINT_VEL]),
            g1.mirror_joints(f[..., layout.PREV_ACTION]),
            g1.mirror_command(f[..., layout.COMMAND]),
        ),
        dim=-1,
    )
    return out.reshape(x.shape)


def mirror_height_scan(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., 3, 21, 21) scans: point (x, y, z) at (i, j) becomes (x, -y, z) at (i, M-1-j)."""
    _check_last(x, layout.SCAN_SHAPE, "height_scan")
    out = torch.flip(x, dims=(-1,))
    sign = torch.tensor([1.0, -1.0, 1.0], dtype=x.dtype, device=x.device).view(3, 1, 1)
    return out * sign


def mirror_depth(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., 1, 36, 64) depth images: reverse the width."""
    _check_last(x, layout.DEPTH_SHAPE, "depth")
    return torch.flip(x, dims=(-1,))


def mirror_privileged(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., 6) privileged state: [lin vel 3 (polar), height 1, contact (left, right) 2]."""
    _check_last(x, (layout.PRIV_DIM,), "privileged")
    return torch.cat(
        (
            g1.mirror_vector(x[..., layout.PRIV_LIN_VEL]),
            x[..., layout.PRIV_HEIGHT],
            x[..., layout.PRIV_CONTACT].flip(-1),
        ),
        dim=-1,
    )


def mirror_amp_group(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., k * 68) AMP descriptors."""
    if x.shape[-1] % AMP_DIM != 0:
        raise ValueError(f"observation group 'amp' must end in a multiple of {AMP_DIM}, got {tuple(x.shape)}")
    return mirror_amp(x)


def mirror_gait(x: torch.Tensor) -> torch.Tensor:
    """Mirror (..., 4) gait clocks [sin L, sin R, cos L, cos R]: the legs swap (the right leg runs half a period
    behind the left either way, so the mirrored clock is a valid clock)."""
    _check_last(x, (4,), "gait")
    return x[..., [1, 0, 3, 2]]


MIRRORS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "proprio": mirror_proprio,
    "height_scan": mirror_height_scan,
    "depth": mirror_depth,
    "privileged": mirror_privileged,
    "amp": mirror_amp_group,
    "gait": mirror_gait,
}
"""Mirror function per observation group."""


def mirror_obs(obs: TensorDict) -> TensorDict:
    """Mirror every group of an observation TensorDict (unknown groups raise)."""
    unknown = [k for k in obs.keys() if k not in MIRRORS]
    if unknown:
        raise ValueError(f"no mirror defined for observation group(s) {unknown}; known groups: {sorted(MIRRORS)}")
    return TensorDict({k: MIRRORS[k](v) for k, v in obs.items()}, batch_size=obs.batch_size, device=obs.device)


def mirror_actions(actions: torch.Tensor) -> torch.Tensor:
    """Mirror (..., 29) actions."""
    if actions.shape[-1] != g1.NUM_JOINTS:
        raise ValueError(f"actions must end in {g1.NUM_JOINTS}, got {tuple(actions.shape)}")
    return g1.mirror_joints(actions)


def g1_data_augmentation(
    env=None, obs: TensorDict | None = None, actions: torch.Tensor | None = None
) -> tuple[TensorDict | None, torch.Tensor | None]:
    """rsl-rl symmetry function: originals first, mirrored copies stacked after them (dim 0)."""
    obs_aug = None
    if obs is not None:
        mirrored = mirror_obs(obs)
        batch = list(obs.batch_size)
        batch[0] *= 2
        obs_aug = TensorDict(
            {k: torch.cat((v, mirrored[k]), dim=0) for k, v in obs.items()}, batch_size=batch, device=obs.device
        )
    actions_aug = None
    if actions is not None:
        actions_aug = torch.cat((actions, mirror_actions(actions)), dim=0)
    return obs_aug, actions_aug
