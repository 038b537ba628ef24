"""Rerun logging of a rollout: terrain mesh, robot bodies, the full 21x21 scan (black), the gaze ROI
points coloured by attention weight (red high, blue low), the gaze centre, MoE gate weights and the
depth image. Off the training path; used by play.py.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import torch

import terrains
from taga.common.math import quat_from_yaw, quat_rotate, yaw_from_quat


def attention_colors(w: np.ndarray) -> np.ndarray:
    """(N,) weights -> (N, 3) uint8 colours from blue (lowest) to red (highest)."""
    w = np.asarray(w, np.float64)
    span = w.max() - w.min()
    t = (w - w.min()) / span if span > 1e-12 else np.full_like(w, 0.5)
    return np.stack([255 * t, 40 * np.ones_like(t), 255 * (1 - t)], axis=-1).astype(np.uint8)


def scan_to_world(points: torch.Tensor, pelvis_pos: torch.Tensor, yaw: torch.Tensor) -> np.ndarray:
    """(3, ...) yaw-frame points relative to the pelvis -> (N, 3) world points."""
    p = points.reshape(3, -1).T
    q = quat_from_yaw(yaw.reshape(1)).expand(p.shape[0], 4)
    return (quat_rotate(q, p) + pelvis_pos).cpu().numpy()


def log_terrain(tmap, center_xy, half_size: float = 6.0, path: str = "world/terrain") -> None:
    """Log the part of the heightmap within half_size of center_xy as a mesh."""
    c = tmap.cell_size
    x0, y0 = tmap.origin
    nx, ny = tmap.heights.shape
    i0 = max(int((center_xy[0] - half_size - x0) / c), 0)
    i1 = min(int((center_xy[0] + half_size - x0) / c), nx)
    j0 = max(int((center_xy[1] - half_size - y0) / c), 0)
    j1 = min(int((center_xy[1] + half_size - y0) / c), ny)
    h = tmap.heights[i0:i1, j0:j1]
    mesh = terrains.heightmap_to_mesh(h, c, (x0 + i0 * c, y0 + j0 * c))
    z = mesh.vertices[:, 2]
    t = (z - z.min()) / max(z.max() - z.min(), 1e-6)
    colors = np.stack([90 + 120 * t, 110 + 100 * t, 90 + 60 * t], -1).astype(np.uint8)
    rr.log(path, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces, vertex_colors=colors), static=True)


class RolloutLogger:
    """Logs one env (index ``env_id``) of a G1TagaEnv per call to ``log_step``."""

    def __init__(self, env, env_id: int = 0, actor=None):
        self.env, self.i, self.actor = env, env_id, actor
        m = env.model
        self.parents = m.body_parentid.copy()
        log_terrain(env.terrain.map, env.spawn_pos[env_id, :2].cpu().numpy())

    def log_step(self, step: int, obs) -> None:
        env, i = self.env, self.i
        rr.set_time("step", sequence=step)
        xpos = env.np_xpos[i]
        rr.log("world/robot/bodies", rr.Points3D(xpos[1:], radii=0.03, colors=[230, 230, 230]))
        strips = [[xpos[self.parents[b]], xpos[b]] for b in range(2, len(xpos))]
        rr.log("world/robot/links", rr.LineStrips3D(strips, radii=0.015, colors=[200, 200, 200]))
        pelvis = torch.as_tensor(env.np_qpos[i, :3], dtype=torch.float32)
        yaw = yaw_from_quat(torch.as_tensor(env.np_qpos[i, 3:7], dtype=torch.float32))
        scan = obs["height_scan"][i]
        rr.log("world/scan", rr.Points3D(scan_to_world(scan, pelvis, yaw), radii=0.012, colors=[0, 0, 0]))
        if "depth" in obs.keys():
            rr.log("sensors/depth", rr.DepthImage(obs["depth"][i, 0].cpu().numpy(), meter=1.0))
        cmd = env.commands[i].tolist()
        rr.log("stats/command_vx", rr.Scalars(cmd[0]))
        rr.log("stats/torso_vx", rr.Scalars(float(env._state.torso_lin_vel[i, 0])))
        if self.actor is not None and hasattr(self.actor, "inspect"):
            info = self.actor.inspect(obs[i : i + 1])
            pts = scan_to_world(info["crop_points"][0], pelvis, yaw)
            rr.log("world/gaze/roi", rr.Points3D(pts, radii=0.025, colors=attention_colors(info["attention"][0].cpu().numpy())))
            rr.log("stats/gaze_rx", rr.Scalars(float(info["roi"][0, 0])))
            rr.log("stats/gaze_ry", rr.Scalars(float(info["roi"][0, 1])))
            for k, w in enumerate(info["gate_weights"][0].tolist()):
                rr.log(f"stats/moe_gate/expert_{k}", rr.Scalars(w))
