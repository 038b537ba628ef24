"""Building blocks of the TAGA network (paper Sec. 3.2, Appendix B).

All blocks are plain ``nn.Module``s whose ``forward`` is TorchScript-compatible and exportable to ONNX (opset 18).
Shapes use B = batch, N = number of terrain points attended to (K*K for a crop, M*M for the full scan),
D = embedding width.
"""

from __future__ import annotations

import math
from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

from rsl_rl.modules import MLP
from rsl_rl.utils import resolve_nn_activation


class ConvEncoder(nn.Module):
    """Two strided convolutions, flatten, linear, activation: (B, C, H, W) -> (B, out_dim).

    ``kernels`` are the two kernel sizes (both stride 2). The depth encoder phi_d uses (5, 3): for the 1x36x64
    image that is 16x30 -> 7x14; the critic's scan encoder uses (3, 3): 21x21 -> 10x10 -> 4x4.
    """

    def __init__(self, in_shape: tuple[int, int, int], channels: tuple[int, int], out_dim: int, activation: str,
                 kernels: tuple[int, int]):
        super().__init__()
        c, h, w = (int(v) for v in in_shape)
        c1, c2 = (int(v) for v in channels)
        k1, k2 = (int(v) for v in kernels)
        self.conv = nn.Sequential(
            nn.Conv2d(c, c1, kernel_size=k1, stride=2),
            resolve_nn_activation(activation),
            nn.Conv2d(c1, c2, kernel_size=k2, stride=2),
            resolve_nn_activation(activation),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = int(self.conv(torch.zeros(1, c, h, w)).shape[-1])
        self.fc = nn.Sequential(nn.Linear(flat, out_dim), resolve_nn_activation(activation))
        self.in_shape = (c, h, w)
        self.flat_dim = flat

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x))


class DepthEncoder(ConvEncoder):
    """CNN depth encoder phi_d: conv 5x5/2 -> conv 3x3/2 -> linear -> e_d."""

    def __init__(self, in_shape: tuple[int, int, int], channels: tuple[int, int], out_dim: int, activation: str):
        super().__init__(in_shape, channels, out_dim, activation, kernels=(5, 3))


class ScanEncoder(ConvEncoder):
    """Small CNN over the full (B, 3, M, M) scan (critic only): two 3x3 stride-2 convs, flatten, linear, act."""

    def __init__(self, in_shape: tuple[int, int, int], channels: tuple[int, int], out_dim: int, activation: str):
        super().__init__(in_shape, channels, out_dim, activation, kernels=(3, 3))


def crop_offsets(crop_size: int) -> torch.Tensor:
    """Integer cell offsets k = -(K-1)/2 .. (K-1)/2 of a crop around its centre cell, as float (K,)."""
    half = (crop_size - 1) // 2
    return torch.arange(-half, half + 1, dtype=torch.float32)


class ScanCrop(nn.Module):
    """Differentiable K x K crop of an (B, C, M, M) scan around the gaze r in [0, 1]^2 (Appendix B).

    Index convention (taga.common.layout): scan axis 1 (index i) goes with r_x, axis 2 (index j) with r_y.
    The gaze is mapped to the continuous cell coordinates (c_i, c_j) = (r_x M - 1/2, r_y M - 1/2), i.e. r is read
    in units of the scan's extent, r = 0 and r = 1 being the outer edges of the first and last cell and
    r = (u + 1/2)/M the centre of cell u. The crop samples the K x K cell-spaced points (c_i + a, c_j + b),
    a, b in {-(K-1)/2, ..., (K-1)/2}, bilinearly (``F.grid_sample``, ``align_corners=False``, for which normalised
    grid coordinate g maps to cell coordinate ((g + 1) M - 1)/2, so g = 2 r - 1 + 2 a / M).

    Consequences:

    * When r lands on a cell, i.e. r = ((u + 1/2)/M, (v + 1/2)/M), every sample point is a cell centre and the
      crop equals Appendix B's set {h(i, j) : |i - u| <= K/2, |j - v| <= K/2} exactly (output[..., a, b] =
      h(u - (K-1)/2 + a, v - (K-1)/2 + b)).
    * For any r, the sample points are within half a cell of that set: round(c_i) = floor(r_x M) = u.
    * Points that fall outside the scan (u < (K-1)/2 or u > M - 1 - (K-1)/2) take the nearest edge cell
      (``padding_mode="border"``); see docs/network.md for why border rather than zeros.
    """

    def __init__(self, scan_size: int, crop_size: int):
        super().__init__()
        if crop_size % 2 != 1:
            raise ValueError("crop_size K must be odd so that Appendix B's set has K cells per side")
        self.scan_size = int(scan_size)
        self.crop_size = int(crop_size)
        off = crop_offsets(crop_size)
        # offsets[a, b] = (x: cell offset along W / axis 2 / j / r_y, y: cell offset along H / axis 1 / i / r_x);
        # integers, so exact in any float dtype
        offsets = torch.stack(torch.meshgrid(off, off, indexing="ij")[::-1], dim=-1)
        self.register_buffer("offsets", offsets, persistent=False)

    def grid(self, roi: torch.Tensor) -> torch.Tensor:
        """Sampling grid (B, K, K, 2) in grid_sample's normalised coordinates for gaze ``roi`` (B, 2).

        g = 2 (r M + k) / M - 1, i.e. cell coordinate r M - 1/2 + k under align_corners=False.
        """
        m = float(self.scan_size)
        centre = torch.flip(roi, dims=[1]) * m  # (B, 2) as (x <- r_y, y <- r_x), in cells
        return (centre.unsqueeze(1).unsqueeze(1) + self.offsets.to(roi.dtype)) * (2.0 / m) - 1.0

    def forward(self, scan: torch.Tensor, roi: torch.Tensor) -> torch.Tensor:
        grid = self.grid(roi.to(scan.dtype))
        return F.grid_sample(scan, grid, mode="bilinear", padding_mode="border", align_corners=False)

    def cell_centres(self, roi: torch.Tensor) -> torch.Tensor:
        """Continuous scan-index coordinates (i, j) of the crop's sample points, (B, K, K, 2), unclamped."""
        off = crop_offsets(self.crop_size).to(roi)
        ci = roi[:, 0] * self.scan_size - 0.5
        cj = roi[:, 1] * self.scan_size - 0.5
        ii = ci[:, None, None] + off[None, :, None]
        jj = cj[:, None, None] + off[None, None, :]
        k = self.crop_size
        return torch.stack([ii.expand(-1, k, k), jj.expand(-1, k, k)], dim=-1)


class PointFeatures(nn.Module):
    """Per-point terrain features h (B, N, C) of an xyz patch (B, 3, n1, n2), N = n1 * n2 (row-major).

    A light CNN (two size-preserving, replicate-padded 3x3 convolutions) extracts local terrain features per cell and
    an MLP embeds each point's (x, y, z) coordinates; h is their concatenation, C = patch_channels[1] +
    coord_hidden_dim. The pointwise embeddings E^m = W_e h + b_e (B, N, D) are formed by
    :class:`PointCrossAttention`.

    Input scaling: each point enters as ((x, y, (z - z_reference) / z_scale)); with ``xy_relative`` its x, y are
    taken relative to the patch's centre sample (the gaze centre for a crop), so the features say what the terrain
    is around the gaze and not where the gaze is. Both are buffers, so a checkpoint carries its own; checkpoints
    from before either option load with the identity (raw z, absolute x, y).
    """

    __jit_unused_properties__ = ["xy_relative"]

    def __init__(self, patch_channels: tuple[int, int], coord_hidden_dim: int, activation: str,
                 z_reference: float = 0.0, z_scale: float = 1.0, xy_relative: bool = False):
        super().__init__()
        if z_scale <= 0.0:
            raise ValueError(f"z_scale must be positive, got {z_scale}")
        self.register_buffer("point_offset", torch.tensor([0.0, 0.0, float(z_reference)]))
        self.register_buffer("point_scale", torch.tensor([1.0, 1.0, float(z_scale)]))
        # 1 on the channels taken relative to the patch's centre sample (x and y), 0 elsewhere
        rel = 1.0 if xy_relative else 0.0
        self.register_buffer("point_centre_mask", torch.tensor([rel, rel, 0.0]))
        c1, c2 = (int(v) for v in patch_channels)
        self.cnn = nn.Sequential(
            nn.Conv2d(3, c1, kernel_size=3, padding=1, padding_mode="replicate"),
            resolve_nn_activation(activation),
            nn.Conv2d(c1, c2, kernel_size=3, padding=1, padding_mode="replicate"),
            resolve_nn_activation(activation),
        )
        self.coord_mlp = nn.Sequential(
            nn.Linear(3, coord_hidden_dim),
            resolve_nn_activation(activation),
            nn.Linear(coord_hidden_dim, coord_hidden_dim),
            resolve_nn_activation(activation),
        )
        self.out_dim = c2 + coord_hidden_dim

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # a checkpoint from before the normalisation was trained on raw points: it loads with the identity
        for name, identity in (("point_offset", torch.zeros(3)), ("point_scale", torch.ones(3)),
                               ("point_centre_mask", torch.zeros(3))):
            state_dict.setdefault(prefix + name, identity.to(getattr(self, name)))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def renormalise(self, z_reference: float, z_scale: float) -> None:
        """Set the z normalisation and re-parameterise the first convolution and the first coordinate layer so
        that the features stay what they were: a trained model moves to another input scaling without changing
        its output (the convolution's replicate padding commutes with the affine map)."""
        if z_scale <= 0.0:
            raise ValueError(f"z_scale must be positive, got {z_scale}")
        old_off, old_scale = self.point_offset[2].item(), self.point_scale[2].item()
        conv, lin = self.cnn[0], self.coord_mlp[0]
        with torch.no_grad():
            # raw z = old_scale * u_old + old_off = z_scale * u_new + z_reference: u_old = a u_new + c
            a, c = z_scale / old_scale, (z_reference - old_off) / old_scale
            conv.bias += c * conv.weight[:, 2].sum(dim=(-1, -2))
            conv.weight[:, 2] *= a
            lin.bias += c * lin.weight[:, 2]
            lin.weight[:, 2] *= a
            self.point_offset[2] = z_reference
            self.point_scale[2] = z_scale

    @property
    def xy_relative(self) -> bool:
        """Whether x, y enter relative to the patch's centre sample."""
        return bool(self.point_centre_mask[0].item() > 0.5)

    def set_xy_relative(self, relative: bool) -> None:
        """Switch x, y between absolute and centre-relative. Unlike :meth:`renormalise` this changes what the
        features are (the gaze's position leaves them); weights are kept as they are."""
        v = 1.0 if relative else 0.0
        with torch.no_grad():
            self.point_centre_mask.copy_(torch.tensor([v, v, 0.0]))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        ci, cj = points.shape[2] // 2, points.shape[3] // 2
        centre = points[:, :, ci:ci + 1, cj:cj + 1] * self.point_centre_mask[:, None, None]
        points = (points - centre - self.point_offset[:, None, None]) / self.point_scale[:, None, None]
        feat = self.cnn(points).flatten(2).transpose(1, 2)  # (B, N, c2)
        coords = self.coord_mlp(points.flatten(2).transpose(1, 2))  # (B, N, coord_hidden)
        return torch.cat([feat, coords], dim=-1)


class PointCrossAttention(nn.Module):
    """Fusion of per-point features into E^m and multi-head cross-attention of one query over them.

    E^m = embed(h) (B, N, D) are the keys and values; the result equals
    ``nn.MultiheadAttention(D, num_heads, batch_first=True)(query[:, None], E^m, E^m)`` with the same projection
    weights (checked in tests/test_modules.py). It is computed in an order that never forms E^m or the N projected
    keys / values, which would dominate the cost: per head h,

        q_h . (W_k,h (W_e h_n + b_e) + b_k,h) = ((W_k,h W_e)^T q_h) . h_n + const   (const cancels in the softmax)
        sum_n a_hn (W_v,h (W_e h_n + b_e) + b_v,h) = W_v,h (W_e (sum_n a_hn h_n) + b_e) + b_v,h   (sum_n a_hn = 1)

    so the per-point cost is O(num_heads * C) instead of O(D * C + D^2).
    """

    def __init__(self, feat_dim: int, embed_dim: int, num_heads: int):
        super().__init__()
        if embed_dim % num_heads != 0:
            raise ValueError("embed_dim must be divisible by num_heads")
        self.embed_dim = int(embed_dim)
        self.num_heads = int(num_heads)
        self.head_dim = embed_dim // num_heads
        self.embed = nn.Linear(feat_dim, embed_dim)
        self.q_proj = nn.Linear(embed_dim, embed_dim)
        self.k_proj = nn.Linear(embed_dim, embed_dim)
        self.v_proj = nn.Linear(embed_dim, embed_dim)
        self.out_proj = nn.Linear(embed_dim, embed_dim)

    def embeddings(self, feats: torch.Tensor) -> torch.Tensor:
        """The pointwise terrain embeddings E^m (B, N, D) (keys and values); for inspection and tests."""
        return self.embed(feats)

    def forward(
        self, query: torch.Tensor, feats: torch.Tensor, need_weights: bool = False
    ) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """query (B, D), feats (B, N, C) -> (output (B, D), weights (B, N) averaged over heads, or None)."""
        b = query.shape[0]
        h, dh, d = self.num_heads, self.head_dim, self.embed_dim
        q = self.q_proj(query).reshape(b, h, dh) * (1.0 / math.sqrt(dh))
        u = torch.einsum("bhk,hkd->bhd", q, self.k_proj.weight.reshape(h, dh, d))  # (B, H, D)
        u = torch.matmul(u, self.embed.weight)  # (B, H, C): query pulled back through W_k and W_e
        scores = torch.bmm(u, feats.transpose(1, 2))  # (B, H, N)
        attn = torch.softmax(scores, dim=-1)
        pooled = self.embed(torch.bmm(attn, feats))  # (B, H, D) = sum_n a_hn E^m_n
        v = torch.einsum("bhd,hkd->bhk", pooled, self.v_proj.weight.reshape(h, dh, d)) + self.v_proj.bias.reshape(h, dh)
        out = self.out_proj(v.reshape(b, d))
        if need_weights:
            return out, attn.mean(dim=1)
        return out, None


class MoEDecoder(nn.Module):
    """Soft mixture-of-experts action decoder (CMoE style).

    gate embedding e_g = act(W_g x + b_g) (B, gate_embed_dim); weights alpha = softmax(W_o e_g + b_o) (B, N_e);
    output = sum_i alpha_i E_i(x), each expert E_i an rsl-rl MLP (so distribution-specific output layouts and
    ``Distribution.init_mlp_weights`` apply per expert).
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int | list[int],
        num_experts: int,
        gate_embed_dim: int,
        expert_hidden_dims: tuple[int, ...],
        activation: str,
    ):
        super().__init__()
        self.gate_hidden = nn.Sequential(nn.Linear(in_dim, gate_embed_dim), resolve_nn_activation(activation))
        self.gate_out = nn.Linear(gate_embed_dim, num_experts)
        self.experts = nn.ModuleList(
            [MLP(in_dim, out_dim, list(expert_hidden_dims), activation) for _ in range(num_experts)]
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (B, in_dim) -> (output (B, *out_dim), gate embedding (B, gate_embed_dim), gate weights (B, N_e))."""
        e_g = self.gate_hidden(x)
        w = torch.softmax(self.gate_out(e_g), dim=-1)
        outs = torch.stack([expert(x) for expert in self.experts], dim=1)  # (B, N_e, *out)
        wb = w
        while wb.dim() < outs.dim():
            wb = wb.unsqueeze(-1)
        return (wb * outs).sum(dim=1), e_g, w
