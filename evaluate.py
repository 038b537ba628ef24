"""Evaluate a checkpoint with the paper's Table 1 protocol (success rate per terrain).

    python evaluate.py --checkpoint logs/g1_taga/<run>/model_1500.pt [--trials 100] [--sets gaps beam]
"""

from __future__ import annotations

import argparse
import json

import torch

from taga.evaluation import EvalCfg, evaluate
from taga.envs.g1_env import G1TagaEnv
from taga.runner import TagaRunner
from taga.tasks import get_task
import terrains


def load_policy(checkpoint: str):
    ckpt = torch.load(checkpoint, weights_only=True, map_location="cpu")
    meta = (ckpt.get("infos") or {}).get("meta", {})
    name = meta.get("task", "g1_taga")
    kwargs = {"stage": meta.get("stage", 1)}
    if name == "g1_taga":
        kwargs["variant"] = meta.get("variant", "taga")
    factory = lambda: get_task(name, **kwargs)  # noqa: E731
    task = factory()
    task.env.terrain.kind = "flat"
    env = G1TagaEnv(task.env, num_envs=1)
    runner = TagaRunner(env, task.train, log_dir=None, meta={"task": task.name, "variant": task.variant})
    runner.load(checkpoint, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    return factory, runner.get_inference_policy("cpu")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--sets", nargs="*", default=list(terrains.EVAL_SET_NAMES), choices=list(terrains.EVAL_SET_NAMES))
    p.add_argument("--command_vx", type=float, default=0.8)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    args = p.parse_args(argv)
    factory, policy = load_policy(args.checkpoint)
    cfg = EvalCfg(trials=args.trials, sets=tuple(args.sets), command_vx=args.command_vx)
    results = evaluate(factory, policy, cfg)
    print(f"{'terrain':<18}{'trials':>8}{'success':>10}")
    for r in results:
        print(f"{r['terrain']:<18}{r['trials']:>8}{100 * r['success_rate']:>9.1f}%")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
