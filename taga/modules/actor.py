"""TAGA actor as an rsl-rl 5.5 model (paper Sec. 3.2 and Table 1 variants).

Data flow of the default "taga" variant (sizes from :class:`taga.modules.config.TagaConfig`)::

    proprio (480) --[norm]--> phi_p (MLP) ----------------------------> e_p (128)
    depth (1x36x64) --------> phi_d (CNN) ----------------------------> e_d (128)
    f_roi([e_d, e_p]) -> sigmoid -> r (2)
    height_scan (3x21x21) --Crop(., r), bilinear--> patch (3x11x11)
    patch --CNN + coord MLP--> h (121 x 32) --linear--> E^m (121 x 128)   (keys / values)
    f_proj([e_p, e_d]) -> query (128)
    MHA(query, E^m, E^m) -> e_pg (128)
    e_pi = [e_p, e_pg] -> MoE (gate -> e_g (64) -> softmax over 5; 5 expert MLPs) -> action mean (29)

"fullscan" attends over all 441 scan points (no f_roi, no crop); "inactive_gaze" crops at the fixed
``fixed_roi``; "hs_only" has no phi_d, so f_roi and f_proj read e_p alone.
"""

from __future__ import annotations

import copy
from typing import Optional

import torch
import torch.nn as nn
from tensordict import TensorDict

from rsl_rl.models import MLPModel
from rsl_rl.modules import HiddenState
from rsl_rl.utils import resolve_nn_activation, unpad_trajectories

from taga.modules.config import TagaConfig
from taga.modules.layers import DepthEncoder, MoEDecoder, PointCrossAttention, PointFeatures, ScanCrop


class TagaNet(nn.Module):
    """Everything of the actor between the (normalised) observations and the distribution's input.

    ``forward(proprio, depth, scan, need_weights)`` returns
    ``(output, roi, gate_embedding, gate_weights, points, attention)`` where ``points`` is the (B, 3, K, K) crop
    (the full (B, 3, M, M) scan for "fullscan") and ``attention`` the (B, N) head-averaged attention weights when
    ``need_weights`` is True, else None. TorchScript-compatible: absent blocks are ``None`` attributes.
    """

    def __init__(
        self,
        cfg: TagaConfig,
        proprio_dim: int,
        depth_shape: Optional[tuple[int, int, int]],
        output_dim: int | list[int],
    ):
        super().__init__()
        d = cfg.embed_dim
        act = cfg.activation
        self.proprio_encoder = nn.Sequential(
            *_mlp_layers(proprio_dim, list(cfg.proprio_hidden_dims) + [d], act, last_activation=True)
        )
        if cfg.uses_depth:
            assert depth_shape is not None
            self.depth_encoder: Optional[DepthEncoder] = DepthEncoder(depth_shape, cfg.depth_channels, d, act)
            ctx_dim = 2 * d
        else:
            self.depth_encoder = None
            ctx_dim = d

        mode = cfg.gaze_mode
        if mode == "active":
            self.f_roi: Optional[nn.Sequential] = nn.Sequential(
                *_mlp_layers(ctx_dim, [cfg.roi_hidden_dim, 2], act, last_activation=False)
            )
            last = self.f_roi[-1]
            with torch.no_grad():
                last.weight.mul_(cfg.roi_init_gain)
                last.bias.zero_()
        else:
            self.f_roi = None
        self.full_scan: bool = mode == "full"
        roi_const = (0.5, 0.5) if mode == "full" else tuple(float(v) for v in cfg.fixed_roi)
        # not persistent: the config, not a checkpoint, decides the fixed gaze
        self.register_buffer("const_roi", torch.tensor([roi_const], dtype=torch.float32), persistent=False)
        self.crop: Optional[ScanCrop] = None if self.full_scan else ScanCrop(cfg.scan_size, cfg.crop_size)

        self.point_features = PointFeatures(cfg.patch_channels, cfg.coord_hidden_dim, act,
                                            cfg.point_z_reference, cfg.point_z_scale, cfg.point_xy_relative)
        self.f_proj = nn.Sequential(*_mlp_layers(ctx_dim, [cfg.proj_hidden_dim, d], act, last_activation=False))
        self.attention = PointCrossAttention(self.point_features.out_dim, d, cfg.num_heads)
        self.decoder = MoEDecoder(2 * d, output_dim, cfg.num_experts, cfg.gate_embed_dim, cfg.expert_hidden_dims, act)

    def encode(
        self, proprio: torch.Tensor, depth: Optional[torch.Tensor], scan: torch.Tensor, need_weights: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, Optional[torch.Tensor]]:
        """-> (e_pi = [e_p, e_pg] (B, 2D), roi (B, 2), points, attention or None)."""
        e_p = self.proprio_encoder(proprio)
        if self.depth_encoder is not None:
            assert depth is not None, "this variant needs the depth image"
            e_d = self.depth_encoder(depth)
            roi_in = torch.cat([e_d, e_p], dim=-1)  # paper: f_roi([e_d, e_p])
            query_in = torch.cat([e_p, e_d], dim=-1)  # paper: f_proj([e_p, e_d])
        else:
            roi_in = e_p
            query_in = e_p

        if self.f_roi is not None:
            roi = torch.sigmoid(self.f_roi(roi_in))
        else:
            roi = self.const_roi.expand(proprio.shape[0], 2)
        if self.crop is not None:
            points = self.crop(scan, roi)
        else:
            points = scan

        feats = self.point_features(points)
        query = self.f_proj(query_in)
        e_pg, attn = self.attention(query, feats, need_weights)
        return torch.cat([e_p, e_pg], dim=-1), roi, points, attn

    def forward(
        self, proprio: torch.Tensor, depth: Optional[torch.Tensor], scan: torch.Tensor, need_weights: bool = False
    ) -> tuple[
        torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, Optional[torch.Tensor]
    ]:
        e_pi, roi, points, attn = self.encode(proprio, depth, scan, need_weights)
        out, gate_embedding, gate_weights = self.decoder(e_pi)
        return out, roi, gate_embedding, gate_weights, points, attn


def _mlp_layers(in_dim: int, dims: list[int], activation: str, last_activation: bool) -> list[nn.Module]:
    layers: list[nn.Module] = []
    for k, dim in enumerate(dims):
        layers.append(nn.Linear(in_dim, dim))
        if k < len(dims) - 1 or last_activation:
            layers.append(resolve_nn_activation(activation))
        in_dim = dim
    return layers


PERCEPTION_MODULES = ("depth_encoder", "f_roi", "point_features", "f_proj", "attention")
"""TagaNet's blocks between the depth image and height scan and e_pg: the gaze head, the point features, the
attention's query projection and the cross-attention (the proprio encoder and the MoE decoder are not among them)."""


class TagaActor(MLPModel):
    """TAGA actor (all Table 1 variants via ``variant``), an rsl-rl ``MLPModel`` subclass.

    Built by rsl-rl as ``TagaActor(obs, obs_groups, "actor", num_actions, **cfg)``; ``cfg`` holds
    ``distribution_cfg`` and any :class:`TagaConfig` field (``variant``, ``obs_normalization``, sizes, group names).

    Observation groups are found by role (``proprio_group``, ``depth_group``, ``scan_group``), not by order;
    the clock groups (``clock_groups``, e.g. "gait") join proprio as phi_p's input; other groups in the actor set are
    ignored ("hs_only" ignores depth even if the set lists it).

    Aux contract (for TagaPPO): after every ``forward`` ``self.last_aux`` holds live (not detached) tensors of that
    forward: ``"roi"`` (B, 2) gaze r in [0, 1] (a constant for "inactive_gaze" and, with value 0.5, for "fullscan"),
    ``"gate_embedding"`` (B, gate_embed_dim) and ``"gate_weights"`` (B, N_e). ``self.has_gaze`` is False only for
    "fullscan"; ``self.gaze_learnable`` is True only where r comes from f_roi ("taga", "hs_only").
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
        self.cfg = TagaConfig.from_kwargs(**cfg)
        super().__init__(
            obs,
            obs_groups,
            obs_set,
            output_dim,
            hidden_dims=[1],  # placeholder MLP, replaced by the MoE decoder below
            activation=self.cfg.activation,
            obs_normalization=self.cfg.obs_normalization,
            distribution_cfg=distribution_cfg,
        )
        del self.mlp
        net_out = self.distribution.input_dim if self.distribution is not None else output_dim
        self.net = TagaNet(self.cfg, self.obs_dim, self.depth_shape, net_out)
        if self.distribution is not None:
            for expert in self.net.decoder.experts:
                self.distribution.init_mlp_weights(expert)

        self.output_dim = output_dim
        self.variant = self.cfg.variant
        self.has_gaze = self.cfg.gaze_mode != "full"
        self.gaze_learnable = self.cfg.gaze_mode == "active"
        self.gate_embed_dim = self.cfg.gate_embed_dim
        self.num_experts = self.cfg.num_experts
        self.crop_size = self.cfg.crop_size
        self.scan_size = self.cfg.scan_size
        self.last_aux: dict[str, torch.Tensor] = {}

    # ----------------------------------------------------------------------------------------------- rsl-rl hooks
    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        """Check the role groups and return the normalised 1D group (proprio) and its size."""
        cfg = self.cfg
        active = list(obs_groups[obs_set])
        needed = [cfg.proprio_group, cfg.scan_group] + ([cfg.depth_group] if cfg.uses_depth else [])
        missing = [g for g in needed if g not in active]
        if missing:
            raise ValueError(f"TagaActor ({cfg.variant}) needs groups {missing} in obs_groups[{obs_set!r}]={active}")
        p = obs[cfg.proprio_group]
        if p.dim() != 2:
            raise ValueError(f"'{cfg.proprio_group}' must be (B, D), got {tuple(p.shape)}")
        s = obs[cfg.scan_group]
        if tuple(s.shape[1:]) != (3, cfg.scan_size, cfg.scan_size):
            raise ValueError(f"'{cfg.scan_group}' must be (B, 3, {cfg.scan_size}, {cfg.scan_size}), got {tuple(s.shape)}")
        if cfg.uses_depth:
            dpt = obs[cfg.depth_group]
            if dpt.dim() != 4:
                raise ValueError(f"'{cfg.depth_group}' must be (B, C, H, W), got {tuple(dpt.shape)}")
            self.depth_shape: Optional[tuple[int, int, int]] = tuple(int(v) for v in dpt.shape[1:])  # type: ignore
        else:
            self.depth_shape = None
        # The clock groups of the set (cfg.clock_groups, e.g. the gait clock "gait") join the proprio history as the
        # input of phi_p, normalised together with it, in the set's order after proprio; other groups are ignored.
        extra = [g for g in active if g in cfg.clock_groups and g not in needed]
        for g in extra:
            if obs[g].dim() != 2:
                raise ValueError(f"clock group '{g}' must be (B, D), got {tuple(obs[g].shape)}")
        self.active_obs_groups = needed + extra
        return [cfg.proprio_group, *extra], int(p.shape[-1]) + sum(int(obs[g].shape[-1]) for g in extra)

    def _get_latent_dim(self) -> int:
        """Width of e_pi = [e_p, e_pg]."""
        return 2 * self.cfg.embed_dim

    def _proprio_input(self, obs: TensorDict) -> torch.Tensor:
        """phi_p's normalised input: the proprio history, then any other 1D groups of the set (``obs_groups``)."""
        if len(self.obs_groups) == 1:
            return self.obs_normalizer(obs[self.obs_groups[0]])
        return self.obs_normalizer(torch.cat([obs[g] for g in self.obs_groups], dim=-1))

    def _run(self, obs: TensorDict, need_weights: bool = False):
        cfg = self.cfg
        proprio = self._proprio_input(obs)
        depth = obs[cfg.depth_group] if cfg.uses_depth else None
        return self.net(proprio, depth, obs[cfg.scan_group], need_weights)

    def forward(
        self,
        obs: TensorDict,
        masks: torch.Tensor | None = None,
        hidden_state: HiddenState = None,
        stochastic_output: bool = False,
    ) -> torch.Tensor:
        """Same contract as ``MLPModel.forward``; also stores ``self.last_aux`` (see class docstring)."""
        obs = unpad_trajectories(obs, masks) if masks is not None and not self.is_recurrent else obs
        out, roi, gate_embedding, gate_weights, _, _ = self._run(obs)
        self.last_aux = {"roi": roi, "gate_embedding": gate_embedding, "gate_weights": gate_weights}
        if self.distribution is not None:
            if stochastic_output:
                self.distribution.update(out)
                return self.distribution.sample()
            return self.distribution.deterministic_output(out)
        return out

    def get_latent(
        self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state: HiddenState = None
    ) -> torch.Tensor:
        """e_pi = [e_p, e_pg] (B, 2 * embed_dim), the decoder's input (not used on the hot path)."""
        cfg = self.cfg
        depth = obs[cfg.depth_group] if cfg.uses_depth else None
        return self.net.encode(self._proprio_input(obs), depth, obs[cfg.scan_group])[0]

    def perception_parameters(self) -> list[nn.Parameter]:
        """The parameters of the path from the depth image and the height scan to e_pg: ``PERCEPTION_MODULES``
        of the net that this variant has (TagaPPO's ``perception_lr_scale`` steps them at their own rate)."""
        return [p for name in PERCEPTION_MODULES if getattr(self.net, name, None) is not None
                for p in getattr(self.net, name).parameters()]

    # ------------------------------------------------------------------------------------------------ inspection
    @torch.no_grad()
    def inspect(self, obs: TensorDict) -> dict[str, torch.Tensor]:
        """Gaze, crop, attention and gate of a batch, detached (off the hot path; ``last_aux`` is left untouched).

        Returns a dict:
            ``roi`` (B, 2): gaze r = (r_x, r_y) in [0, 1] (0.5 constant for "fullscan").
            ``crop_points`` (B, 3, K, K): the cropped xyz points (for "fullscan" the whole (B, 3, M, M) scan).
            ``attention`` (B, N): attention weights over those points, row-major (N = K*K, or M*M), head-averaged.
            ``gate_weights`` (B, N_e): MoE gate weights.
            ``crop_cells`` (B, K, K, 2): continuous scan-index coordinates (i, j) of each sample point, unclamped
                (outside [0, M-1] where the crop overhangs the scan edge and the border cell is repeated).
            ``crop_cells_valid`` (B, K, K): True where the sample point lies inside the scan.
            ``crop_index`` (B, 2): Appendix B's (u, v) = (floor(r_x M), floor(r_y M)), clamped to [0, M-1].
        """
        _, roi, _, gate_weights, points, attn = self._run(obs, need_weights=True)
        m = self.scan_size
        if self.net.crop is not None:
            cells = self.net.crop.cell_centres(roi)
        else:
            idx = torch.arange(m, dtype=roi.dtype, device=roi.device)
            grid = torch.stack(torch.meshgrid(idx, idx, indexing="ij"), dim=-1)
            cells = grid.unsqueeze(0).expand(roi.shape[0], m, m, 2)
        valid = ((cells >= -1e-4) & (cells <= m - 1 + 1e-4)).all(dim=-1)
        crop_index = torch.clamp(torch.floor(roi * m), 0, m - 1).long()
        return {
            "roi": roi.clone(),
            "crop_points": points.clone(),
            "attention": attn,
            "gate_weights": gate_weights,
            "crop_cells": cells.clone(),
            "crop_cells_valid": valid,
            "crop_index": crop_index,
        }

    # ---------------------------------------------------------------------------------------------------- export
    def as_jit(self) -> nn.Module:
        """A deep-copied, TorchScript-scriptable deterministic policy; inputs (proprio[, depth], height_scan)."""
        return _export_module(self, verbose=False)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """A deep-copied, ONNX-exportable deterministic policy with named inputs and output "actions"."""
        return _export_module(self, verbose=verbose)


def _export_module(actor: TagaActor, verbose: bool) -> nn.Module:
    cls = _TagaExport if actor.cfg.uses_depth else _TagaExportNoDepth
    return cls(actor, verbose)


class _TagaExportBase(nn.Module):
    """Deterministic inference wrapper holding deep copies of the actor's normaliser, network and output head."""

    is_recurrent: bool = False
    __jit_unused_properties__ = ["input_names", "output_names"]

    def __init__(self, actor: TagaActor, verbose: bool) -> None:
        super().__init__()
        self.verbose = verbose
        self.obs_normalizer = copy.deepcopy(actor.obs_normalizer)
        self.net = copy.deepcopy(actor.net)
        if actor.distribution is not None:
            self.deterministic_output = actor.distribution.as_deterministic_output_module()
        else:
            self.deterministic_output = nn.Identity()
        self.proprio_dim = int(actor.obs_dim)
        self.depth_shape = actor.depth_shape
        self.scan_size = int(actor.cfg.scan_size)

    def _act(self, proprio: torch.Tensor, depth: Optional[torch.Tensor], height_scan: torch.Tensor) -> torch.Tensor:
        out = self.net(self.obs_normalizer(proprio), depth, height_scan, False)[0]
        return self.deterministic_output(out)

    @torch.jit.export
    def reset(self) -> None:
        """No recurrent state."""
        pass

    @property
    def output_names(self) -> list[str]:
        return ["actions"]


class _TagaExport(_TagaExportBase):
    def forward(self, proprio: torch.Tensor, depth: torch.Tensor, height_scan: torch.Tensor) -> torch.Tensor:
        return self._act(proprio, depth, height_scan)

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        m = self.scan_size
        return (torch.zeros(1, self.proprio_dim), torch.zeros(1, *self.depth_shape), torch.zeros(1, 3, m, m))

    @property
    def input_names(self) -> list[str]:
        return ["proprio", "depth", "height_scan"]


class _TagaExportNoDepth(_TagaExportBase):
    def forward(self, proprio: torch.Tensor, height_scan: torch.Tensor) -> torch.Tensor:
        return self._act(proprio, None, height_scan)

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        m = self.scan_size
        return (torch.zeros(1, self.proprio_dim), torch.zeros(1, 3, m, m))

    @property
    def input_names(self) -> list[str]:
        return ["proprio", "height_scan"]
