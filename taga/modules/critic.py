"""Asymmetric TAGA critic as an rsl-rl 5.5 model.

Reads every 1D group of its observation set (typically ``privileged`` (6) and ``proprio`` (480)), the full
``height_scan`` (3x21x21) through a small CNN and, optionally, ``depth`` through a small CNN; an MLP maps the
concatenation to the value. Built by rsl-rl as ``TagaCritic(obs, obs_groups, "critic", 1, **cfg)``.
"""

from __future__ import annotations

from typing import Optional

import torch
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import HiddenState

from taga.modules.config import TagaCriticConfig
from taga.modules.layers import DepthEncoder, ScanEncoder


class TagaCritic(MLPModel):
    """Value network: MLP([norm(1D groups), scan CNN(height_scan), depth CNN(depth)?]) -> value.

    Keyword arguments: ``distribution_cfg`` (normally None) and any :class:`TagaCriticConfig` field.
    """

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        distribution_cfg: dict | None = None,
        **cfg,
    ) -> None:
        self.ccfg = TagaCriticConfig.from_kwargs(**cfg)
        super().__init__(
            obs,
            obs_groups,
            obs_set,
            output_dim,
            hidden_dims=list(self.ccfg.hidden_dims),
            activation=self.ccfg.activation,
            obs_normalization=self.ccfg.obs_normalization,
            distribution_cfg=distribution_cfg,
        )
        c = self.ccfg
        self.scan_encoder = ScanEncoder(self.scan_shape, c.scan_channels, c.scan_embed_dim, c.activation)
        if self.depth_shape is not None:
            self.depth_encoder: Optional[DepthEncoder] = DepthEncoder(
                self.depth_shape, c.depth_channels, c.depth_embed_dim, c.activation
            )
        else:
            self.depth_encoder = None

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        """Split the set into 1D groups (returned, for the normaliser) and the scan / depth images (by role)."""
        c = self.ccfg
        active = list(obs_groups[obs_set])
        groups_1d, dim_1d = [], 0
        for g in active:
            shape = obs[g].shape
            if len(shape) == 2:
                groups_1d.append(g)
                dim_1d += int(shape[-1])
            elif len(shape) == 4:
                if g not in (c.scan_group, c.depth_group):
                    raise ValueError(f"TagaCritic: image group '{g}' is neither scan_group nor depth_group")
            else:
                raise ValueError(f"TagaCritic: unsupported shape {tuple(shape)} for '{g}'")
        if c.scan_group not in active:
            raise ValueError(f"TagaCritic needs '{c.scan_group}' in obs_groups[{obs_set!r}]={active}")
        self.scan_shape = tuple(int(v) for v in obs[c.scan_group].shape[1:])
        has_depth = c.depth_group in active
        if c.use_depth is True and not has_depth:
            raise ValueError(f"TagaCritic(use_depth=True) needs '{c.depth_group}' in obs_groups[{obs_set!r}]")
        use_depth = has_depth if c.use_depth is None else bool(c.use_depth)
        self.depth_shape = tuple(int(v) for v in obs[c.depth_group].shape[1:]) if use_depth else None
        return groups_1d, dim_1d

    def _get_latent_dim(self) -> int:
        c = self.ccfg
        return self.obs_dim + c.scan_embed_dim + (c.depth_embed_dim if self.depth_shape is not None else 0)

    def get_latent(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None
    ) -> torch.Tensor:
        parts = []
        if self.obs_groups:
            parts.append(super().get_latent(obs))
        parts.append(self.scan_encoder(obs[self.ccfg.scan_group]))
        if self.depth_encoder is not None:
            parts.append(self.depth_encoder(obs[self.ccfg.depth_group]))
        return torch.cat(parts, dim=-1)

    def update_normalization(self, obs: TensorDict) -> None:
        if self.obs_normalization and self.obs_groups:
            super().update_normalization(obs)
