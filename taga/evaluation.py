"""The paper's Table 1 protocol: success rate per terrain over N trials.

For each evaluation set (gaps, stepping stones, beam, high platform, C1, C2; see terrains.eval_sets)
N envs start on random lanes with a fixed forward command. A trial succeeds when the pelvis crosses
the lane's goal line before any failure termination (falls, illegal contact, hip impact) and before
the time limit; each env counts its first episode only. Trials run in parallel, batched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

import terrains
from taga.envs.g1_env import G1TagaEnv
from taga.tasks import TaskCfg


@dataclass(kw_only=True)
class EvalCfg:
    """Evaluation protocol."""

    trials: int = 100
    """Trials per terrain (paper: 1000; a CPU default of 100)."""
    command_vx: float = 0.8
    """Forward speed command of every trial [m/s]."""
    time_limit_s: float = 20.0
    """A trial that has not reached the goal by then fails."""
    sets: tuple[str, ...] = terrains.EVAL_SET_NAMES
    """Which Table 1 columns to evaluate."""
    difficulty: float | None = None
    """None: the fixed Table 1 geometry; a number in [0, 1]: the single-type sets at that training difficulty
    (terrains.eval_set_cfg; level l of the 10-level grid is l / 9). C1 and C2 are fixed courses either way."""
    seed: int = 0
    """Seed of lane assignment and initial-state noise."""


WILSON_Z = 1.959963984540054
"""z of a two-sided 95 % interval."""


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial success rate (95 % by default); (0, 1) for no trials."""
    if trials <= 0:
        return 0.0, 1.0
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # at 0 or n successes the closed form's bound equals the estimate; rounding can put it a hair across it
    return float(min(p, max(0.0, centre - half))), float(max(p, min(1.0, centre + half)))


def clean_conditions(task: TaskCfg) -> TaskCfg:
    """The task's env without stage-2 perturbations: no observation noise, no dynamics randomisation or pushes,
    clean terrain (evaluation's default)."""
    return _set_perturbations(task, False)


def stage2_conditions(task: TaskCfg) -> TaskCfg:
    """The task's env with the stage-2 perturbations on, whatever stage the policy was trained in: observation
    noise and depth degradation, dynamics randomisation and pushes, perturbed terrain (``--stage2-conditions``:
    a stage-1 and a stage-2 policy evaluated under the same conditions)."""
    return _set_perturbations(task, True)


def _set_perturbations(task: TaskCfg, on: bool) -> TaskCfg:
    task.env.observations.noise = on
    task.env.domain_rand.enabled = on
    perturbation = getattr(task.env.terrain, "perturbation", None)
    if perturbation is not None:
        perturbation.enabled = on
    return task


def evaluate_set(task: TaskCfg, policy, name: str, cfg: EvalCfg, device: str = "cpu") -> dict:
    env_cfg = task.env
    env_cfg.terrain.kind = f"eval:{name}" + ("" if cfg.difficulty is None else f"@{cfg.difficulty:g}")
    env_cfg.terrain.curriculum = False
    env_cfg.commands.lin_vel_x = (cfg.command_vx, cfg.command_vx)
    env_cfg.commands.lin_vel_y = (0.0, 0.0)
    env_cfg.commands.standing_fraction = 0.0
    env_cfg.terminations.episode_length_s = cfg.time_limit_s
    env = G1TagaEnv(env_cfg, num_envs=cfg.trials, device=device, seed=cfg.seed)
    tmap = env.terrain.map
    rows, cols = env.levels.cpu().numpy().copy(), env.cols.cpu().numpy().copy()
    outcome = np.zeros(cfg.trials, dtype=np.int8)  # 0 running, 1 success, -1 failure
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(env.max_episode_length + 1):
            xy = env.np_qpos[:, :2]
            reached = tmap.reached_goal(rows, cols, xy)
            outcome[(outcome == 0) & reached] = 1
            if (outcome != 0).all():
                break
            obs, _, dones, extras = env.step(policy(obs))
            d = dones.cpu().numpy() > 0
            outcome[(outcome == 0) & d] = -1
    outcome[outcome == 0] = -1
    successes = int((outcome == 1).sum())
    low, high = wilson_interval(successes, cfg.trials)
    return {"terrain": name, "trials": cfg.trials, "successes": successes, "success_rate": successes / cfg.trials,
            "ci95_low": low, "ci95_high": high,
            "difficulty": "table1" if cfg.difficulty is None or name in ("c1", "c2") else cfg.difficulty}


def evaluate(task_factory, policy, cfg: EvalCfg, device: str = "cpu") -> list[dict]:
    """Success rate on every set; ``task_factory()`` returns a fresh TaskCfg per set."""
    return [evaluate_set(task_factory(), policy, name, cfg, device) for name in cfg.sets]


# ---- flat-ground protocol: survival, velocity tracking and gait over a grid of commands -----------------------

@dataclass(kw_only=True)
class FlatEvalCfg:
    """The flat-ground protocol (``evaluate.py --protocol flat``)."""

    vx: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    """Forward-speed commands of the grid [m/s]."""
    yaw: tuple[float, ...] = (-0.5, 0.0, 0.5)
    """Yaw-rate commands of the grid [rad/s] (every v_x with every yaw rate; v_y = 0)."""
    trials: int = 10
    """Episodes per command (each env counts its first episode only)."""
    episode_s: float = 20.0
    """Episode length [s]: an episode that lasts it counts as survived."""
    settle_s: float = 2.0
    """Tracking errors are averaged from this time on (the start from standing is left out) [s]."""
    seed: int = 0
    """Seed of the initial-state noise."""


FLAT_COLUMNS = ("vx_cmd", "yaw_cmd", "trials", "survival", "vx_err", "vy_err", "yaw_err", "vx_err_step", "yaw_err_step",
                "vx_mean", "yaw_mean", "air_time_left", "air_time_right", "steps_per_s", "flight_frac", "double_frac",
                "reward_per_s")
"""Columns of a flat-evaluation row: the command; the fraction of episodes that lasted; the tracking errors
|mean v - c| of each episode's mean velocity per axis (heading frame, after settle_s, over its live steps: what
the robot walks, over whole gait cycles); the per-step mean |v - c| of v_x and the yaw rate (which also counts
the within-step sway of the torso); the mean forward speed and yaw rate; the mean duration of completed swings
per foot [s]; touchdowns per second (both feet); the fractions of time with no / both feet down; and the env's
reward per second of live episode (the task's own reward table, the training objective without AMP)."""


def evaluate_flat(task: TaskCfg, policy, cfg: FlatEvalCfg, device: str = "cpu") -> list[dict]:
    """One batched env of len(vx) * len(yaw) * trials envs on flat ground, each with its fixed command; returns
    one row per command (FLAT_COLUMNS) and a last row 'all' averaged over the commands."""
    env_cfg = task.env
    env_cfg.terrain.kind = "flat"
    env_cfg.terminations.episode_length_s = cfg.episode_s
    grid = torch.tensor([(vx, 0.0, w) for vx in cfg.vx for w in cfg.yaw], dtype=torch.float32)
    cmds = grid.repeat_interleave(cfg.trials, dim=0)
    n = cmds.shape[0]
    env = G1TagaEnv(env_cfg, num_envs=n, device=device, seed=cfg.seed)
    try:
        env.set_commands(cmds)
        obs = env.get_observations()
        running = torch.ones(n, dtype=torch.bool)
        survived = torch.zeros(n, dtype=torch.bool)
        err_sum, v_sum, cnt = torch.zeros(n, 3), torch.zeros(n, 3), torch.zeros(n)
        air_sum, air_cnt = torch.zeros(n, 2), torch.zeros(n, 2)
        flight, double, steps, reward = torch.zeros(n), torch.zeros(n), torch.zeros(n), torch.zeros(n)
        contact = env._state.foot_contact.cpu().clone()
        settle = int(round(cfg.settle_s / env.dt))
        with torch.inference_mode():
            for t in range(env.max_episode_length):
                obs, rew, dones, extras = env.step(policy(obs))
                done = dones.cpu() > 0
                s = env._state
                reward += rew.cpu() * (running & ~done)
                live = running & ~done  # the state of these envs is their own episode's (no reset this step)
                now = s.foot_contact.cpu()
                touchdown = now & ~contact & live.unsqueeze(1)
                air_sum += torch.where(touchdown, s.foot_last_air_time.cpu(), torch.zeros(()))
                air_cnt += touchdown.float()
                contact = now
                flight += (live & (now.sum(-1) == 0)).float()
                double += (live & (now.sum(-1) == 2)).float()
                steps += live.float()
                if t >= settle:
                    v = torch.cat([s.torso_lin_vel[:, :2], s.torso_ang_vel[:, 2:3]], dim=-1).cpu()
                    err_sum += (v - cmds).abs() * live.unsqueeze(1)
                    v_sum += v * live.unsqueeze(1)
                    cnt += live.float()
                survived |= running & done & extras["time_outs"].cpu()
                running &= ~done
                if not running.any():
                    break
        survived |= running
    finally:
        env.close()
    dur = steps.clamp(min=1) * env.dt
    per_env = {
        "survival": survived.float(),
        "err_step": err_sum / cnt.clamp(min=1).unsqueeze(1),
        "v_mean": v_sum / cnt.clamp(min=1).unsqueeze(1),
        "err": (v_sum / cnt.clamp(min=1).unsqueeze(1) - cmds).abs(),
        "air": air_sum / air_cnt.clamp(min=1),
        "steps_per_s": air_cnt.sum(-1) / dur,
        "flight": flight / steps.clamp(min=1),
        "double": double / steps.clamp(min=1),
        "reward_per_s": reward / dur,
        "tracked": cnt > 0,
    }
    rows = []
    for k, (vx, _, w) in enumerate(grid.tolist()):
        sl = slice(k * cfg.trials, (k + 1) * cfg.trials)
        rows.append(_flat_row(vx, w, per_env, sl))
    rows.append(_flat_row("all", "all", per_env, slice(0, n)))
    return rows


def _flat_row(vx, w, e: dict, sl: slice) -> dict:
    tracked = e["tracked"][sl]
    m = lambda x: float(x[sl][tracked].mean()) if bool(tracked.any()) else float("nan")  # noqa: E731
    return {
        "vx_cmd": vx, "yaw_cmd": w, "trials": int(e["survival"][sl].numel()),
        "survival": float(e["survival"][sl].mean()),
        "vx_err": m(e["err"][:, 0]), "vy_err": m(e["err"][:, 1]), "yaw_err": m(e["err"][:, 2]),
        "vx_err_step": m(e["err_step"][:, 0]), "yaw_err_step": m(e["err_step"][:, 2]),
        "vx_mean": m(e["v_mean"][:, 0]), "yaw_mean": m(e["v_mean"][:, 2]),
        "air_time_left": m(e["air"][:, 0]), "air_time_right": m(e["air"][:, 1]),
        "steps_per_s": float(e["steps_per_s"][sl].mean()),
        "flight_frac": float(e["flight"][sl].mean()), "double_frac": float(e["double"][sl].mean()),
        "reward_per_s": float(e["reward_per_s"][sl].mean()),
    }
