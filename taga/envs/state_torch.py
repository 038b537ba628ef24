"""``derive_state`` (taga.envs.state_kernel) vectorised over the envs in torch, on the device the arrays live on.

The same float32 arithmetic as the numba kernel, operation for operation: inputs are cast to float32 first,
sums of squares are added in the kernel's order ((x x + y y) + z z), divisions stay divisions (the constants
are one-element tensors on the device, so CUDA's division does not turn into a multiplication by a rounded
reciprocal, which it does for CPU scalars), no op is fused (no ``addcmul``/``alpha``, no ``norm``) and square
roots are taken in float64 and rounded once (torch's float32 sqrt is not correctly rounded on every backend).
Every op is then a correctly rounded IEEE +, -, *, / or sqrt, as in the kernel (numba compiles it without
fast-math or FMA contraction), and the results agree with it to the last bit.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from taga.envs.state_kernel import GRAVITY, SUPPORT_REACH, SUPPORT_TOLERANCE, StateIndex

_F32 = torch.float32


@dataclass(frozen=True)
class TorchStateIndex:
    """``StateIndex`` as int64 (``acc_mask``: bool) tensors on one device."""

    qpos_j: torch.Tensor
    dof_j: torch.Tensor
    gyro: torch.Tensor
    torso_quat: torch.Tensor
    torso_linvel: torch.Tensor
    hip_acc: torch.Tensor
    foot_vel: torch.Tensor
    foot_force: torch.Tensor
    nonfoot: torch.Tensor
    illegal: torch.Tensor
    acc_mask: torch.Tensor
    foot_sites: torch.Tensor
    foot_bodies: torch.Tensor

    _cache = {}  # (id(ix), device) -> (ix, TorchStateIndex); holding ix keeps its id from being reused

    @classmethod
    def from_index(cls, ix: StateIndex | TorchStateIndex, device) -> TorchStateIndex:
        """The tensors of ``ix`` on ``device``, converted once per (index, device)."""
        device = torch.device(device)
        if isinstance(ix, TorchStateIndex):
            return ix if ix.qpos_j.device == device else cls(**{k: v.to(device) for k, v in ix._fields().items()})
        key = (id(ix), device)
        hit = cls._cache.get(key)
        if hit is not None and hit[0] is ix:
            return hit[1]
        conv = {}
        for name in cls.__dataclass_fields__:
            a = np.asarray(getattr(ix, name))
            dtype = torch.bool if name == "acc_mask" else torch.int64
            conv[name] = torch.as_tensor(a.astype(np.bool_ if dtype is torch.bool else np.int64), device=device)
        out = cls(**conv)
        if len(cls._cache) > 64:
            cls._cache.clear()
        cls._cache[key] = (ix, out)
        return out

    def _fields(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@functools.lru_cache(maxsize=64)
def _constants(device: torch.device, cell: float, ox: float, oy: float, contact_force: float, dt: float) -> dict:
    """The kernel's float32 scalars as one-element tensors on ``device`` (see the module docstring)."""
    vals = {
        "cell": np.float32(cell), "ox": np.float32(ox), "oy": np.float32(oy),
        "contact_force": np.float32(contact_force), "grav_z": np.float32(-GRAVITY), "dt": np.float32(dt),
        "inv_dt": np.float32(1.0) / np.float32(dt), "tol": np.float32(SUPPORT_TOLERANCE),
    }  # fmt: skip
    return {k: torch.tensor([v], dtype=_F32, device=device) for k, v in vals.items()}


def _sqrt(v: torch.Tensor) -> torch.Tensor:
    """Correctly rounded float32 square root (the kernel's sqrtss): taken in float64 and rounded once to float32
    (exact, 53 >= 2 * 24 + 2 bits). torch's own float32 sqrt on the CPU was measured one ulp off in ~0.7% of
    random arguments (torch 2.13, AVX512 kernels)."""
    return torch.sqrt(v.to(torch.float64)).to(_F32)


def _sq3(v: torch.Tensor) -> torch.Tensor:
    """x x + y y + z z over the last axis, added in the kernel's order."""
    x, y, z = v.unbind(-1)
    return x * x + y * y + z * z


def _grav(q: torch.Tensor) -> torch.Tensor:
    """Gravity direction in the frame of the (..., 4) quaternions (w, x, y, z): the kernel's ``_grav``."""
    w, x, y, z = q.unbind(-1)
    return torch.stack([2.0 * (w * y - x * z), -2.0 * (y * z + w * x), 2.0 * (x * x + y * y) - 1.0], dim=-1)


def _cell_index(v: torch.Tensor, o: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """Unclamped cell index: floor of float32 (v - o) / cell (int64, like ``int(np.floor(...))``)."""
    return torch.floor((v - o) / cell).to(torch.int64)


def height_at(heights: torch.Tensor, cell: torch.Tensor, ox: torch.Tensor, oy: torch.Tensor,
              x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The kernel's ``_height`` on float32 tensors of any (equal) shape."""
    nx, ny = heights.shape
    i = _cell_index(x, ox, cell).clamp(0, nx - 1)
    j = _cell_index(y, oy, cell).clamp(0, ny - 1)
    return heights[i, j]


def foot_support_torch(heights: torch.Tensor, cell: torch.Tensor, ox: torch.Tensor, oy: torch.Tensor,
                       x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, reach: int, tol: torch.Tensor) -> torch.Tensor:
    """The kernel's ``foot_support`` for float32 tensors of sole positions (any equal shape).

    Gathers the (2 reach + 1)^2 block of cells around each site's cell (indices clamped to the map), takes the
    highest one no more than ``tol`` above the sole, and falls back to the cell under the site if there is none.
    """
    nx, ny = heights.shape
    i = _cell_index(x, ox, cell)
    j = _cell_index(y, oy, cell)
    top = z + tol
    off = torch.arange(-reach, reach + 1, device=heights.device)
    ii = (i.unsqueeze(-1) + off).clamp(0, nx - 1)  # (..., W)
    jj = (j.unsqueeze(-1) + off).clamp(0, ny - 1)
    block = heights[ii.unsqueeze(-1), jj.unsqueeze(-2)].flatten(-2)  # (..., W * W)
    best = torch.where(block <= top.unsqueeze(-1), block, -np.inf).amax(dim=-1)
    under = heights[i.clamp(0, nx - 1), j.clamp(0, ny - 1)]
    return torch.where(best == -np.inf, under, best)


def derive_state_torch(arrays, reset_mask: torch.Tensor, ix: StateIndex | TorchStateIndex, heights: torch.Tensor,
                       cell: float, origin, contact_force: float, dt: float, advance: bool, hist,
                       support: torch.Tensor) -> dict:
    """``derive_state`` in torch: the state fields (new tensors, ``StateBuffers.fields`` shapes) by name.

    ``arrays`` are ``(qpos, qvel, sensordata, xpos, xquat, site_xpos, actuator_force)`` tensors in the
    mujoco.batch shapes (any float dtype, one device); ``hist`` the five float32 finite-difference tensors
    ``(last_body_pos, last_body_vel, body_acc, last_dq, ddq)``, updated in place when ``advance``; ``support``
    the (B,) float32 carried support height, updated in place (feet in contact, both feet of a reset env).
    """
    qpos, qvel, sens, xpos, xquat, site_xpos, force = arrays
    device = qpos.device
    t = TorchStateIndex.from_index(ix, device)
    c = _constants(device, float(cell), float(origin[0]), float(origin[1]), float(contact_force), float(dt))
    reach = max(int(round(SUPPORT_REACH / cell)), 0)
    last_body_pos, last_body_vel, body_acc, last_dq, ddq = hist
    reset = torch.as_tensor(reset_mask, device=device).to(torch.bool)
    heights = heights.to(device)

    row = sens.to(_F32).masked_fill(reset.unsqueeze(1) & t.acc_mask.unsqueeze(0), 0.0)
    nj = t.qpos_j.shape[0]
    q = qpos[:, t.qpos_j].to(_F32)
    dq = qvel[:, t.dof_j].to(_F32)
    tau = force[:, :nj].to(_F32, copy=True)
    if advance:
        ddq.copy_((dq - last_dq) / c["dt"])
        last_dq.copy_(dq)

    # torso: velocity in the heading frame, gyro; gravity in the torso, pelvis and foot frames
    tquat = row[:, t.torso_quat]
    w, x, y, z = tquat.unbind(-1)
    s = 2.0 * (w * z + x * y)
    cc = 1.0 - 2.0 * (y * y + z * z)
    n = _sqrt(s * s + cc * cc).clamp_min(1e-12)
    cc, s = cc / n, s / n
    vx, vy, vz = row[:, t.torso_linvel].unbind(-1)
    tlin = torch.stack([cc * vx + s * vy, cc * vy - s * vx, vz], dim=-1)
    tang = row[:, t.gyro]
    pquat = qpos[:, 3:7].to(_F32, copy=True)
    grav = _grav(torch.cat([tquat.unsqueeze(1), pquat.unsqueeze(1), xquat[:, t.foot_bodies].to(_F32)], dim=1))

    # pelvis: position, orientation, velocities (angular to the world: v + w t + u x t, t = 2 u x v)
    ppos = qpos[:, :3].to(_F32, copy=True)
    lvw = qvel[:, :3].to(_F32, copy=True)
    ax, ay, az = qvel[:, 3:6].to(_F32).unbind(-1)
    pw, px, py, pz = pquat.unbind(-1)
    t0 = 2.0 * (py * az - pz * ay)
    t1 = 2.0 * (pz * ax - px * az)
    t2 = 2.0 * (px * ay - py * ax)
    avw = torch.stack([ax + pw * t0 + (py * t2 - pz * t1),
                       ay + pw * t1 + (pz * t0 - px * t2),
                       az + pw * t2 + (px * t1 - py * t0)], dim=-1)

    # feet: forces, contact, velocity, sole position; hip accelerometers with gravity added back
    ffoot = row[:, t.foot_force]  # (B, 2, 3)
    contact = (_sqrt(_sq3(ffoot)) > c["contact_force"]).to(_F32)
    fvel = row[:, t.foot_vel]
    fpos = site_xpos[:, t.foot_sites].to(_F32)
    hx, hy, hz = row[:, t.hip_acc].unbind(-1)
    hz = hz + c["grav_z"]
    hip_acc = _sqrt(hx * hx + hy * hy + hz * hz)
    nonfoot = row[:, t.nonfoot]
    illegal = _sqrt(_sq3(row[:, t.illegal]))

    # bodies: finite differences, then the sample points (bodies 1.., the two feet)
    p = xpos.to(_F32)
    if advance:
        v = (p - last_body_pos) * c["inv_dt"]
        body_acc.copy_((v - last_body_vel) * c["inv_dt"])
        last_body_vel.copy_(v)
        last_body_pos.copy_(p)
    link_acc = _sqrt(_sq3(body_acc[:, 1:]))
    pts_speed = torch.cat([_sqrt(_sq3(last_body_vel[:, 1:])), _sqrt(_sq3(last_body_vel[:, t.foot_bodies]))], dim=1)
    pts = torch.cat([p[:, 1:], fpos], dim=1)
    pen = height_at(heights, c["cell"], c["ox"], c["oy"], pts[..., 0], pts[..., 1]) - pts[..., 2]
    ground = height_at(heights, c["cell"], c["ox"], c["oy"], ppos[:, 0], ppos[:, 1])

    # support: the lower of the feet in contact (both feet of a reset env), held while none is
    fs = foot_support_torch(heights, c["cell"], c["ox"], c["oy"], fpos[..., 0], fpos[..., 1], fpos[..., 2], reach, c["tol"])
    low = torch.where(reset.unsqueeze(1) | (contact > 0.5), fs, np.inf).amin(dim=1)
    support.copy_(torch.where(low < np.inf, low, support))

    return {
        "q": q, "dq": dq, "torso_lin_vel": tlin, "torso_ang_vel": tang, "grav": grav, "tau": tau,
        "link_acc": link_acc, "nonfoot_force": nonfoot, "illegal_force": illegal, "foot_force": ffoot,
        "foot_vel": fvel, "foot_pos": fpos, "contact": contact, "hip_acc": hip_acc, "ground": ground, "pen": pen,
        "pts_speed": pts_speed, "pelvis_pos": ppos, "pelvis_quat": pquat, "lin_vel_w": lvw, "ang_vel_w": avw,
        "support": support.clone(),
    }  # fmt: skip
