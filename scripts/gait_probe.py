"""How a policy steps on flat ground: foot clearance in swing, contact pattern, swing duration and speed.

    python scripts/gait_probe.py --checkpoint logs/g1_taga/<run>/model_1600.pt [--num_envs 16] [--command_vx 0.5]
        [--seconds 6] [--warmup_s 1] [--set env.gait_period_from_reference=True ...]

The deterministic policy walks ``--num_envs`` envs on flat ground (the checkpoint's task, clean conditions: no
observation noise, randomisation or pushes) under the fixed command (v_x, 0, 0). After ``--warmup_s`` every policy
step is sampled. Reported:

* ``vx``: mean forward torso velocity in the heading frame [m/s] (against ``--command_vx``);
* ``swing_height_{mean,median,p90,max}``: sole height above the terrain of the feet the gait clock schedules in
  swing (phase >= the stance fraction) [m]; the walking recipe's swing_clearance term pays it up to 8 cm;
* ``swing_airborne``: share of those scheduled-swing foot-steps with the foot off the ground;
* ``double_support`` / ``single_support`` / ``flight``: share of env-steps with two, one or no foot in contact;
* ``swing_s``: mean duration of the swings completed in the window (the clock schedules 45 % of its period);
  ``swing_s_median``, and ``taps``: the share of those swings with the foot up for one or two policy steps
  (a foot that touches down and lifts again inside its scheduled swing, or a flickering stance contact);
* ``touchdowns_per_s``: completed swings per env-second, both feet together;
* ``step_length``: ``vx / touchdowns_per_s``, the forward advance per step [m] (the gait clock's is v T / 2).

``--set`` (repeatable) applies a setting to the checkpoint's task (taga.tasks.apply_cli_settings).

A policy that shuffles (feet sliding, lifted a few millimetres) cannot step over an edge or a riser, whatever it
sees: docs/results.md, "TAGA over the terrains" 2i.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402


def probe(checkpoint: str, num_envs: int = 16, command_vx: float = 0.5, seconds: float = 6.0,
          warmup_s: float = 1.0, seed: int = 0, settings=()) -> dict:
    """The gait figures of ``checkpoint`` (see the module docstring)."""
    if seconds <= warmup_s:
        raise ValueError(f"--seconds ({seconds}) must exceed --warmup_s ({warmup_s})")
    factory, policy = load_policy(checkpoint, settings=settings)
    task = factory()
    task.env.terrain.kind = "flat"
    task.env.terminations.episode_length_s = seconds + 1.0  # no time-out inside the window
    env = G1TagaEnv(task.env, num_envs=num_envs, seed=seed)
    stance = env.cfg.rewards.stance_fraction
    dt = env.dt
    heights, airborne, contacts, vx, swings = [], [], [], [], []
    try:
        env.set_commands(torch.tensor([[command_vx, 0.0, 0.0]]).repeat(num_envs, 1))
        obs = env.get_observations()
        prev = env._state.foot_contact.clone()
        alive = torch.ones(num_envs, dtype=torch.bool)
        steps = int(round(seconds / dt))
        start = int(round(warmup_s / dt))
        with torch.inference_mode():
            for t in range(steps):
                obs, _, dones, _ = env.step(policy(obs))
                alive &= dones.cpu() == 0  # a fallen env's next episode is not sampled
                s = env._state
                contact = s.foot_contact.cpu()
                if t >= start and alive.any():
                    a = alive
                    sched = s.gait_phase.cpu()[a] >= stance
                    heights.append(s.foot_height.cpu()[a][sched])
                    airborne.append(~contact[a][sched])
                    contacts.append(contact[a].sum(-1))
                    vx.append(s.torso_lin_vel.cpu()[a, 0])
                    touchdown = contact[a] & ~prev[a]
                    swings.append(s.foot_last_air_time.cpu()[a][touchdown])
                prev = contact
    finally:
        env.close()
    if not contacts:
        raise RuntimeError("every env fell before the sampling window")
    h, n, v, sw = torch.cat(heights), torch.cat(contacts), torch.cat(vx), torch.cat(swings)
    env_seconds = n.numel() * dt
    return {
        "envs_kept": int(alive.sum()), "vx": float(v.mean()),
        "swing_height_mean": float(h.mean()), "swing_height_median": float(h.median()),
        "swing_height_p90": float(h.quantile(0.9)), "swing_height_max": float(h.max()),
        "swing_airborne": float(torch.cat(airborne).float().mean()),
        "double_support": float((n == 2).float().mean()), "single_support": float((n == 1).float().mean()),
        "flight": float((n == 0).float().mean()),
        "swing_s": float(sw.mean()) if sw.numel() else 0.0,
        "swing_s_median": float(sw.median()) if sw.numel() else 0.0,
        # one or two policy steps in the air: the env's swing time counts the touchdown step too (air_time + dt)
        "taps": float((sw <= 3.0 * dt + 1e-6).float().mean()) if sw.numel() else 0.0,
        "touchdowns_per_s": float(sw.numel() / env_seconds),
        "step_length": float(v.mean()) * env_seconds / sw.numel() if sw.numel() else 0.0,
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--num_envs", type=int, default=16)
    p.add_argument("--command_vx", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--warmup_s", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE")
    a = p.parse_args(argv)
    r = probe(a.checkpoint, a.num_envs, a.command_vx, a.seconds, a.warmup_s, a.seed, a.settings)
    print(" | ".join(r))
    print(" | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r.values()))


if __name__ == "__main__":
    main()
