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
    seed: int = 0
    """Seed of lane assignment and initial-state noise."""


def evaluate_set(task: TaskCfg, policy, name: str, cfg: EvalCfg, device: str = "cpu") -> dict:
    env_cfg = task.env
    env_cfg.terrain.kind = f"eval:{name}"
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
    return {"terrain": name, "trials": cfg.trials, "success_rate": float((outcome == 1).mean())}


def evaluate(task_factory, policy, cfg: EvalCfg, device: str = "cpu") -> list[dict]:
    """Success rate on every set; ``task_factory()`` returns a fresh TaskCfg per set."""
    return [evaluate_set(task_factory(), policy, name, cfg, device) for name in cfg.sets]
