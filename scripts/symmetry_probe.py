"""Is a policy left-right symmetric, and does it turn? (docs/results.md 2n)

    python scripts/symmetry_probe.py <checkpoint> [more checkpoints] [--envs 16] [--steps 500]

Per checkpoint, on flat ground at 0.5 m/s forward with a zero yaw command (heading control off), the mean yaw
rate of:

* ``pi``, the deterministic policy, with the gait clock started at phase 0 (the left leg's stance first) and at 0.5
  (the right leg's: the mirror image of that start);
* ``pi_m(s) = M_a(pi(M_s(s)))``, its mirror image through ``taga.algorithms.symmetry``'s mirrors. If the mirrors
  are the physical ones, pi_m from one start turns as pi does from the other, with the sign flipped.

Also the policy's asymmetry, mean |pi(s) - pi_m(s)| per joint on the visited states, and on its own rollout on the
task's terrain the log importance ratio log pi(M a | M s) - log pi(a | s) of the mirrored samples that PPO's
augmentation adds (quantiles, and the share inside the clip range [0.8, 1.2]): near 0 the augmentation works, far
below it gives no gradient.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.algorithms.symmetry import mirror_actions, mirror_obs  # noqa: E402
from taga.common.math import wrap_to_pi, yaw_from_quat  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402


def yaw_rate(factory, policy, mirrored: bool, start_phase: float, envs: int, steps: int) -> tuple[float, float]:
    """(mean yaw rate [deg/s] over the envs that did not fall, mean |pi - pi_m|) of one flat-ground run."""
    task = factory()
    task.env.terrain.kind = "flat"
    task.env.commands.heading_control = False
    task.env.gait_mirror_start = False
    env = G1TagaEnv(task.env, num_envs=envs, seed=0)
    env.set_commands(torch.tensor([[0.5, 0.0, 0.0]]).repeat(envs, 1))
    cmd = env.commands.clone()
    env.gait_phase = torch.full_like(env.gait_phase, start_phase)
    obs = env.get_observations()
    alive = torch.ones(envs, dtype=torch.bool)
    yaws, diffs = [], []
    with torch.inference_mode():
        for _ in range(steps):
            a = policy(obs)
            a_m = mirror_actions(policy(mirror_obs(obs)))
            diffs.append((a - a_m).abs().mean().item())
            obs, _, dones, _ = env.step(a_m if mirrored else a)
            env.commands = cmd.clone()
            alive &= ~(dones.cpu() > 0)
            yaws.append(yaw_from_quat(torch.as_tensor(env.np_qpos[:, 3:7])))
    y = torch.stack(yaws)
    d = wrap_to_pi(y[1:] - y[:-1]).sum(0) / ((steps - 1) * env.dt)
    rate = math.degrees(d[alive].mean().item()) if bool(alive.any()) else float("nan")
    return rate, sum(diffs) / len(diffs)


def mirrored_log_ratio(ckpt: str, factory, policy, envs: int, steps: int = 48) -> torch.Tensor:
    """log pi(M a | M s) - log pi(a | s) of a ~ pi(.|s) over a rollout of the task's own terrain."""
    std = torch.load(ckpt, weights_only=True, map_location="cpu")["actor_state_dict"]["distribution.std_param"]
    env = G1TagaEnv(factory().env, num_envs=envs, seed=0)
    obs = env.get_observations()
    gen = torch.Generator().manual_seed(0)
    out = []
    with torch.inference_mode():
        for _ in range(steps):
            mu = policy(obs)
            a = mu + std * torch.randn(mu.shape, generator=gen)
            mu_m = policy(mirror_obs(obs))
            out.append(-(((mirror_actions(a) - mu_m) / std) ** 2).sum(-1) / 2 + (((a - mu) / std) ** 2).sum(-1) / 2)
            obs, *_ = env.step(a)
    return torch.cat(out)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--steps", type=int, default=500, help="flat-ground steps per run (50 Hz)")
    p.add_argument("--ratio_envs", type=int, default=32, help="envs of the mirrored-ratio rollout (0: skip it)")
    a = p.parse_args(argv)
    for ck in a.checkpoints:
        factory, policy = load_policy(ck)
        runs = {}
        for name, mirrored, phase in (("pi, clock at 0", False, 0.0), ("pi, clock at 0.5", False, 0.5),
                                      ("pi_m, clock at 0", True, 0.0)):
            runs[name], asym = yaw_rate(factory, policy, mirrored, phase, a.envs, a.steps)
        line = "; ".join(f"{k} {v:+.1f} deg/s" for k, v in runs.items())
        print(f"{ck}: yaw rate under a zero command: {line}; mean |pi - pi_m| {asym:.3f}")
        if a.ratio_envs > 0:
            lr = mirrored_log_ratio(ck, factory, policy, a.ratio_envs)
            q = torch.quantile(lr, torch.tensor([0.1, 0.5, 0.9])).tolist()
            inside = ((lr > math.log(0.8)) & (lr < math.log(1.2))).float().mean().item()
            print(f"{ck}: mirrored samples' log ratio p10 / median / p90 {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f}, "
                  f"{100 * inside:.1f} % inside the clip range")


if __name__ == "__main__":
    main()
