"""Run a trained policy and record it with rerun (robot, terrain, scan, gaze ROI, depth).

    python play.py --checkpoint logs/g1_taga/<run>/model_1500.pt [--steps 500] [--out play.rrd] [--live]
"""

from __future__ import annotations

import argparse
import os

import rerun as rr
import torch

from taga.envs.g1_env import G1TagaEnv
from taga.runner import TagaRunner
from taga.tasks import TASKS, apply_overrides, task_for_checkpoint
from taga.viz import RolloutLogger


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--task", default=None, choices=sorted(TASKS), help="default: the checkpoint's task")
    p.add_argument("--num_envs", type=int, default=4)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--terrain", default=None, help="flat, rough, grid or eval:<set>")
    p.add_argument("--out", default="play.rrd", help="rerun recording to write")
    p.add_argument("--live", action="store_true", help="also stream to a rerun viewer (spawns one)")
    p.add_argument("--export", default=None, help="folder to export the actor to (ONNX + TorchScript)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    ckpt = torch.load(args.checkpoint, weights_only=True, map_location="cpu")
    task = task_for_checkpoint(ckpt, args.task)
    if args.terrain:
        apply_overrides(task.env, {"terrain__kind": args.terrain})
    task.env.terminations.episode_length_s = max(task.env.terminations.episode_length_s, args.steps * 0.02)
    env = G1TagaEnv(task.env, num_envs=args.num_envs, seed=args.seed)
    runner = TagaRunner(env, task.train, log_dir=None, device="cpu", meta={"task": task.name, "variant": task.variant})
    runner.load(args.checkpoint, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    policy = runner.get_inference_policy("cpu")
    if args.export:
        from taga.modules.export import export_actor

        export_actor(policy, args.export)
        print(f"exported to {args.export}")

    rr.init("taga_play", spawn=args.live)
    rr.save(args.out)
    logger = RolloutLogger(env, 0, actor=policy)
    obs = env.get_observations()
    with torch.inference_mode():
        for step in range(args.steps):
            logger.log_step(step, obs)
            obs, _, dones, _ = env.step(policy(obs))
    print(f"wrote {os.path.abspath(args.out)} ({args.steps} steps of env 0)")


if __name__ == "__main__":
    main()
