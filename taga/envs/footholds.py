"""How much of a sole has ground under it: the footprint of the G1's sole laid on the terrain heightmap.

The sole is the two heel-to-toe capsules of taga.envs.robot (RewardParams.sole_half_length along the foot,
sole_half_width across it, about the foot site, which lies at the sole's underside), sampled on a
SOLE_POINTS_ALONG x SOLE_POINTS_ACROSS grid. A point is supported where the ground under it lies no more than
``drop`` below the site: a sole whose toe hangs over a trench or a stone's edge has the share of its points
beyond the edge unsupported. One batched look-up per call, no per-env Python (the reward term ``foot_edge`` and
scripts/foothold_probe.py both use it).
"""

from __future__ import annotations

from typing import Callable

import torch

SOLE_POINTS_ALONG = 9
"""Footprint samples heel to toe."""
SOLE_POINTS_ACROSS = 3
"""Footprint samples across the sole (its two capsule axes and the line between them)."""


def sole_points(half_length: float, half_width: float, device=None) -> torch.Tensor:
    """(P, 2) footprint sample offsets in the foot frame (x forward, y left) [m]."""
    x = torch.linspace(-half_length, half_length, SOLE_POINTS_ALONG, device=device)
    y = torch.linspace(-half_width, half_width, SOLE_POINTS_ACROSS, device=device)
    return torch.stack(torch.meshgrid(x, y, indexing="ij"), -1).reshape(-1, 2)


def sole_support(site: torch.Tensor, yaw: torch.Tensor, height_at: Callable[[torch.Tensor], torch.Tensor],
                 points: torch.Tensor, drop: float) -> torch.Tensor:
    """(...) share of each sole's footprint ``points`` (P, 2) over ground no more than ``drop`` below its site.
    ``site`` (..., 3) world sole sites [m], ``yaw`` (...) the soles' headings [rad], ``height_at`` maps (..., 2)
    world points to terrain heights."""
    c, s = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    px, py = points[:, 0], points[:, 1]
    xy = torch.stack([site[..., :1] + c * px - s * py, site[..., 1:2] + s * px + c * py], -1)
    return (height_at(xy) >= site[..., 2:3] - drop).float().mean(-1)
