"""Batched quaternion and frame helpers (torch). Quaternions are (w, x, y, z), MuJoCo's convention."""

from __future__ import annotations

import torch


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """Conjugate of (..., 4) unit quaternions."""
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) quaternions."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) vectors v by (..., 4) unit quaternions q (body -> world)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def quat_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) world vectors v into the frame of (..., 4) unit quaternions q (world -> body).

    quat_rotate by the conjugate (w, -u), with the signs folded into the cross products (no conjugate built).
    """
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.cross(v, u, dim=-1)
    return v + w * t + torch.cross(t, u, dim=-1)


def yaw_from_quat(q: torch.Tensor) -> torch.Tensor:
    """Heading angle (rotation about world z) of (..., 4) quaternions."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_from_yaw(yaw: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions of pure rotations about z."""
    half = 0.5 * yaw
    zeros = torch.zeros_like(half)
    return torch.stack((torch.cos(half), zeros, zeros, torch.sin(half)), dim=-1)


def projected_gravity(q: torch.Tensor) -> torch.Tensor:
    """World gravity direction (0, 0, -1) expressed in the frame of (..., 4) unit quaternions q.

    Closed form: minus the third row of q's rotation matrix, i.e. R(q)^T (0, 0, -1).
    """
    w, x, y, z = q.unbind(-1)
    return torch.stack((2.0 * (w * y - x * z), -2.0 * (y * z + w * x), 2.0 * (x * x + y * y) - 1.0), dim=-1)


def heading_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate (..., 3) world vectors v into the heading (yaw-only) frame of (..., 4) quaternions q.

    The same as ``quat_rotate_inverse(quat_from_yaw(yaw_from_quat(q)), v)``, with the yaw's cosine and sine
    read off q directly.
    """
    w, x, y, z = q.unbind(-1)
    s = 2.0 * (w * z + x * y)
    c = 1.0 - 2.0 * (y * y + z * z)
    n = torch.sqrt(s * s + c * c).clamp_min(1e-12)
    c, s = c / n, s / n
    vx, vy, vz = v.unbind(-1)
    return torch.stack((c * vx + s * vy, c * vy - s * vx, vz), dim=-1)


def wrap_to_pi(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(a + torch.pi, 2 * torch.pi) - torch.pi
