"""What a checkpoint's AMP discriminator thinks of each reference clip and of the policy's own motion.

    python scripts/amp_check.py --checkpoint logs/g1_taga/<run>/model_<it>.pt [--pairs 4096]

Prints the style reward r_AMP (in [0, 1], taga.algorithms.amp) averaged over every consecutive-frame pair of each
reference clip, and over pairs sampled from the policy replay buffer the checkpoint's resume sidecar holds (the
replay is empty without the sidecar: then only the clips are scored). A discriminator that scores a standing clip as
high as the walking ones rewards a policy that stands still exactly as much as one that walks like the clips.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_overrides, task_for_checkpoint  # noqa: E402


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--pairs", type=int, default=4096, help="policy replay pairs to score")
    args = p.parse_args(argv)
    ckpt = torch.load(args.checkpoint, weights_only=True, map_location="cpu")
    task = task_for_checkpoint(ckpt)
    apply_overrides(task.env, {"terrain__kind": "flat"})  # the env only hosts the runner here
    env = G1TagaEnv(task.env, num_envs=2)
    runner = TagaRunner(env, task.train, log_dir=None, meta={"task": task.name, "variant": task.variant})
    # "iteration" makes it read the resume sidecar (the replay); the env, generators and logger stay this run's
    runner.load(args.checkpoint, load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": True,
                                           "env": False, "logger": False, "rng": False, "amp_replay": True})
    alg = runner.alg
    if getattr(alg, "discriminator", None) is None:
        raise SystemExit("this checkpoint trains no AMP discriminator (--no-amp)")
    disc, lib = alg.discriminator, alg.motion_library
    disc.eval()
    with torch.no_grad():
        for clip in lib.clips:
            d = clip.amp_descriptors().to(lib.device)
            r = disc.style_reward(torch.cat((d[:-1], d[1:]), dim=-1))
            print(f"reference {clip.name:12s} {d.shape[0] - 1:5d} pairs  style reward {float(r.mean()):.3f} "
                  f"(min {float(r.min()):.3f})")
        if alg.amp_replay.size > 0:
            r = disc.style_reward(alg.amp_replay.sample(args.pairs))
            print(f"policy replay {alg.amp_replay.size:7d} pairs held  style reward {float(r.mean()):.3f} "
                  f"({args.pairs} sampled)")
        else:
            print("policy replay empty (no resume sidecar beside the checkpoint)")
    env.close()


if __name__ == "__main__":
    main()
