"""Does a policy stay on its lane? Heading error and lateral offset on the training grid (docs/results.md 2o).

    python scripts/lane_probe.py <checkpoint> [--envs 64] [--steps 500]

The checkpoint's task and ``--set`` settings, ``--envs`` envs placed on (level, column) pairs drawn without
replacement from the checkpoint's own curriculum state, the deterministic policy for ``--steps`` steps; per env its first episode only
(frozen at its end). Printed: how many ended before the last step, the final heading error yaw - tile heading
(median / p90 of its magnitude, signed mean), its mean magnitude over the episode, the final lateral offset from
the spawn point across the heading (+ = left) and the final progress along it.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_setting, task_for_checkpoint  # noqa: E402


def lane_probe(checkpoint: str, envs: int = 64, steps: int = 500, seed: int = 3) -> dict[str, torch.Tensor]:
    """Per env: ``ended`` (bool), final ``heading_error`` [rad], ``mean_abs_heading_error`` [rad],
    final ``lateral`` and ``progress`` [m] (module docstring)."""
    ckpt = torch.load(checkpoint, weights_only=True, map_location="cpu")
    meta = (ckpt.get("infos") or {}).get("meta", {})
    task = task_for_checkpoint(ckpt)
    for s in meta.get("settings", []):
        apply_setting(task, s)
    env = G1TagaEnv(task.env, num_envs=envs, seed=seed)
    runner = TagaRunner(env, task.train, log_dir=None, meta=meta)
    runner.load(checkpoint, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    policy = runner.get_inference_policy("cpu")
    cur = (ckpt.get("env_state") or {}).get("curriculum")
    if cur is not None:
        levels, cols = torch.as_tensor(cur["levels"]), torch.as_tensor(cur["cols"])
        order = torch.randperm(levels.numel(), generator=torch.Generator().manual_seed(0))
        pick = order[torch.arange(envs) % levels.numel()]  # without replacement up to the checkpoint's env count
        env.levels[:], env.cols[:] = levels[pick], cols[pick]
        env._reset_envs(torch.arange(envs))
    obs = env.get_observations()
    alive = torch.ones(envs, dtype=torch.bool)
    err = lat = fwd = torch.zeros(envs)
    err_sum, n = torch.zeros(envs), torch.zeros(envs)
    with torch.inference_mode():
        for _ in range(steps):
            h = env.target_heading
            d = env._pelvis_pos[:, :2] - env.spawn_pos[:, :2]
            e = env._heading_error(env._pelvis_quat)
            err = torch.where(alive, e, err)
            lat = torch.where(alive, -d[:, 0] * torch.sin(h) + d[:, 1] * torch.cos(h), lat)
            fwd = torch.where(alive, d[:, 0] * torch.cos(h) + d[:, 1] * torch.sin(h), fwd)
            err_sum += torch.where(alive, e.abs(), torch.zeros_like(e))
            n += alive.float()
            obs, _, dones, _ = env.step(policy(obs))
            alive &= ~dones.bool()
    env.close()
    return {"ended": ~alive, "heading_error": err, "mean_abs_heading_error": err_sum / n.clamp(min=1),
            "lateral": lat, "progress": fwd}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=500)
    a = p.parse_args(argv)
    deg = math.degrees
    for c in a.checkpoints:
        r = lane_probe(c, a.envs, a.steps)
        e, lat = r["heading_error"], r["lateral"]
        print(f"{c}: {a.envs} envs, {a.steps} steps; ended before {a.steps}: {int(r['ended'].sum())}")
        print(f"  final |heading error| deg: median {deg(e.abs().median()):.0f}, p90 {deg(e.abs().quantile(0.9)):.0f}; "
              f"mean signed {deg(e.mean()):+.0f}; mean |.| over the episode {deg(r['mean_abs_heading_error'].mean()):.0f}")
        print(f"  final lateral offset m: median |.| {lat.abs().median():.2f}, p90 {lat.abs().quantile(0.9):.2f}; "
              f"mean signed {lat.mean():+.2f} (+ = left)")
        print(f"  final progress along the heading m: median {r['progress'].median():.2f}, "
              f"p90 {r['progress'].quantile(0.9):.2f}")


if __name__ == "__main__":
    main()
