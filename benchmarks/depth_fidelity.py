"""Depth camera vs MuJoCo's own rays on the training grid, from the env's own camera poses.

Builds the ``g1_taga`` env (terrain grid, default hfield), steps it with zero actions and, every
``--every`` steps, renders every env's frame both ways the camera can cast (against the hfield surface, the
default, and against the ideal heightmap cells) and compares the z-depth with ``mj_multiRay`` on a model
holding only the same hfield. Terrain pixels: either cast hits inside the map within ``far``; depths are
compared clipped to [near, far], as the policy sees them. Prints the fraction within 2 cm for each cast,
then the cost of a frame of all envs for each cast at the same poses (alternated, median of ``--repeats``).

    python benchmarks/depth_fidelity.py [--num_envs 32] [--frames 3] [--every 8] [--stage 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from taga.envs import make_env  # noqa: E402
from taga.envs.hfield import add_heightmap_hfields, mj_zdepth, terrain_pixels  # noqa: E402
from taga.envs.scene import HFIELD_SAMPLES_PER_CELL, HFIELD_TILE_CELLS  # noqa: E402
from taga.envs.sensors import DepthCamera, DepthCameraCfg  # noqa: E402


def agreement(model, data, cfg, extent, pos, rot, metric, tol=0.02):
    """(terrain pixels, of them within ``tol``) of z-depth ``metric`` (B, H*W) vs mj_multiRay."""
    mj = mj_zdepth(model, data, cfg, pos, rot)
    counted = terrain_pixels(extent, cfg, pos, rot, mj, metric)
    close = np.abs(np.clip(mj, cfg.near, cfg.far) - np.clip(metric, cfg.near, cfg.far)) <= tol
    return counted.sum(), (counted & close).sum()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--num_envs", type=int, default=32)
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--every", type=int, default=8)
    p.add_argument("--stage", type=int, default=1, help="2: the stage-2 terrain (2 cm height perturbation)")
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args()
    env = make_env("g1_taga", args.num_envs, seed=0, stage=args.stage)
    hm = env.terrain.heightmap
    spec = mujoco.MjSpec()
    add_heightmap_hfields(spec, hm.heights, hm.cell_size, hm.origin, HFIELD_TILE_CELLS, samples_per_cell=HFIELD_SAMPLES_PER_CELL)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cams = {
        "hfield surface (default)": DepthCamera(DepthCameraCfg(surface_samples_per_cell=HFIELD_SAMPLES_PER_CELL), hm),
        "heightmap cells": DepthCamera(DepthCameraCfg(), hm),
    }
    counts = {k: np.zeros(2, np.int64) for k in cams}
    poses = []
    for _ in range(args.frames):
        for _ in range(args.every):
            env.step(torch.zeros(args.num_envs, env.num_actions))
        pos = np.ascontiguousarray(env.np_cam_pos[:, 0], np.float64)
        rot = np.ascontiguousarray(env.np_cam_mat[:, 0].reshape(-1, 3, 3))
        poses.append((pos, rot))
        for name, cam in cams.items():
            metric = cam.render(pos, rot, metric=True)[:, 0].reshape(len(pos), -1)
            counts[name] += agreement(model, data, cam.cfg, hm.extent, pos, rot, metric)
    print(f"stage {args.stage}, {args.num_envs} envs x {args.frames} frames on the {hm.shape} grid, hfield with {HFIELD_SAMPLES_PER_CELL} samples per cell")
    for name, (n, ok) in counts.items():
        print(f"{name:26s} {100 * ok / n:7.3f} % of {n} terrain pixels within 2 cm of mj_multiRay")
    out = next(iter(cams.values())).alloc(args.num_envs)
    times = {k: [] for k in cams}
    for _ in range(args.repeats):
        for name, cam in cams.items():
            t = time.perf_counter()
            for pos, rot in poses:
                cam.render(pos, rot, out)
            times[name].append((time.perf_counter() - t) / len(poses))
    base = times["heightmap cells"]
    for name, ts in times.items():
        ratio = statistics.median([a / b for a, b in zip(ts, base)])
        print(f"{name:26s} {1e3 * statistics.median(ts):7.2f} ms per frame of {args.num_envs} envs   x{ratio:.2f} the cell cast")


if __name__ == "__main__":
    main()
