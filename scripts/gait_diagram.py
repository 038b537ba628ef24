"""Gait diagram of a policy on flat ground: foot contacts, sole heights and forward speed against time.

    python scripts/gait_diagram.py --checkpoint checkpoints/g1_mlp_flat.pt --out docs/g1_mlp_gait.png [--vx 0.5 1.0]

One deterministic episode per forward command (v_y = yaw rate = 0), each a row of three panels: the stance
phases of both feet as bars (an alternating gait shows interleaved bars, a shuffle or a stance shows two solid
ones), the sole heights above the ground, and v_x against the command. Needs matplotlib (``.[plots]``).
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from evaluate import load_policy  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402


def rollout(factory, policy, vx: float, seconds: float, seed: int) -> dict:
    task = factory()
    task.env.terrain.kind = "flat"
    task.env.terminations.episode_length_s = seconds + 1.0
    env = G1TagaEnv(task.env, num_envs=1, seed=seed)
    env.set_commands(torch.tensor([[vx, 0.0, 0.0]]))
    obs = env.get_observations()
    rec = {"t": [], "contact": [], "height": [], "vx": []}
    with torch.inference_mode():
        for k in range(int(seconds / env.dt)):
            obs, _, dones, _ = env.step(policy(obs))
            if bool(dones[0]):
                break
            s = env._state
            rec["t"].append((k + 1) * env.dt)
            rec["contact"].append(s.foot_contact[0].tolist())
            rec["height"].append(s.foot_height[0].tolist())
            rec["vx"].append(float(s.torso_lin_vel[0, 0]))
    env.close()
    return rec


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--vx", type=float, nargs="+", default=[0.5, 1.0])
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    factory, policy = load_policy(args.checkpoint)
    fig, axes = plt.subplots(len(args.vx), 3, figsize=(14, 2.6 * len(args.vx)), squeeze=False)
    for row, vx in enumerate(args.vx):
        r = rollout(factory, policy, vx, args.seconds, args.seed)
        t = r["t"]
        for foot, (name, y) in enumerate((("left", 1.0), ("right", 0.0))):
            on = [c[foot] for c in r["contact"]]
            axes[row][0].fill_between(t, y, y + 0.8, where=on, step="post", color="C0" if foot == 0 else "C1", label=name)
            axes[row][1].plot(t, [h[foot] for h in r["height"]], label=name)
        axes[row][0].set_yticks([0.4, 1.4], ["right", "left"])
        axes[row][0].set_title(f"stance phases, command v_x = {vx} m/s")
        axes[row][1].set_ylabel("sole height [m]")
        axes[row][2].plot(t, r["vx"], label="v_x")
        axes[row][2].axhline(vx, color="k", ls="--", label="command")
        axes[row][2].set_ylabel("v_x [m/s]")
        if len(t) < int(args.seconds / 0.02):
            axes[row][0].set_title(f"command v_x = {vx} m/s: fell at {t[-1] if t else 0:.2f} s")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0][1].legend(fontsize=8)
    axes[0][2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
