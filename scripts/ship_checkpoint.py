"""Copy a run's checkpoint into checkpoints/ with a record of how it was trained.

    python scripts/ship_checkpoint.py logs/exp/r6/model_1499.pt checkpoints/g1_mlp_flat.pt \
        --command "python train.py --task g1_mlp" --num_envs 256 --steps_per_env 24

Adds ``infos["training"]``: the command, the iteration, samples (iterations x envs x steps), the wall-clock from
the run's TensorBoard events, and the git commit of the code. A policy trained over several runs and sessions
passes what its run dir cannot know: ``--samples`` and ``--wall_clock_s`` (accumulated over the lineage) and any
``--record KEY=VALUE`` (e.g. the levels reached), stored as given. The actor, critic (with their observation
normalisers), optimiser state and the task metadata stay as train.py wrote them, so the file still resumes.
Written atomically; loads with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from taga.runner import atomic_torch_save  # noqa: E402


def wall_clock_s(run_dir: str) -> float | None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: PLC0415

    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    tag = "Train/mean_episode_length"
    if tag not in acc.Tags()["scalars"]:
        return None
    ev = acc.Scalars(tag)
    return ev[-1].wall_time - ev[0].wall_time if len(ev) > 1 else None


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("checkpoint")
    p.add_argument("out")
    p.add_argument("--command", required=True)
    p.add_argument("--num_envs", type=int, required=True)
    p.add_argument("--steps_per_env", type=int, default=24)
    p.add_argument("--samples", type=int, help="accumulated samples (default: iterations x envs x steps)")
    p.add_argument("--wall_clock_s", type=float, help="accumulated wall-clock (default: this run dir's events)")
    p.add_argument("--record", action="append", default=[], metavar="KEY=VALUE", help="extra fields (repeatable)")
    args = p.parse_args(argv)
    extra = {}
    for item in args.record:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"--record wants KEY=VALUE, got '{item}'")
        extra[key.strip()] = value.strip()
    ckpt = torch.load(args.checkpoint, weights_only=True, map_location="cpu")
    it = int(ckpt["iter"]) + 1
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    infos = dict(ckpt.get("infos") or {})
    infos["training"] = {
        "command": args.command, "iterations": it,
        "samples": args.samples if args.samples is not None else it * args.num_envs * args.steps_per_env,
        "num_envs": args.num_envs,
        "wall_clock_s": args.wall_clock_s if args.wall_clock_s is not None
        else wall_clock_s(os.path.dirname(os.path.abspath(args.checkpoint))),
        "machine": "2-core CPU, no GPU", "code_commit": commit, **extra,
    }
    ckpt["infos"] = infos
    atomic_torch_save(ckpt, args.out)
    print(f"wrote {args.out}: {infos['training']}")


if __name__ == "__main__":
    main()
