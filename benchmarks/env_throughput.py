"""Env throughput on this machine, measured in one process on the same model and env count.

Figures (env-steps/s, one env-step = one 20 ms policy step = 4 physics substeps):

* thread-pool mj_step: a plain Python ThreadPoolExecutor over per-env MjData (the reference loop);
* physics-only: the env's own batched stepping (``mujoco.batch.Batch.step``), nothing else;
* full env: ``env.step`` without depth (proprio, scan, rewards, terminations, resets);
* full env with sensors: height scan every step and depth ray-marched at 30 Hz, on the terrain grid.

Every timed window starts from the same saved physics state (the envs' own), so physics cost is
compared on the same contacts. Medians over windows. The last line is ``ratio <full with sensors/physics>``.

    python benchmarks/env_throughput.py [--num_envs 64] [--windows 7] [--steps 25]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.tasks import get_task  # noqa: E402


def snapshot(env):
    return env.np_qpos.copy(), env.np_qvel.copy(), env.np_ctrl.copy()


def restore(env, snap):
    qpos, qvel, ctrl = snap
    env.np_qpos[:] = qpos
    env.np_qvel[:] = qvel
    env.np_ctrl[:] = ctrl
    env.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)


def time_physics(env, snap, steps):
    restore(env, snap)
    t = time.perf_counter()
    for _ in range(steps):
        env.batch.step(nstep=env.cfg.decimation, stage=mujoco.mjtStage.mjSTAGE_VEL)
    return env.num_envs * steps / (time.perf_counter() - t)


def time_threadpool(env, snap, steps, pool, datas, nthread):
    qpos, qvel, ctrl = snap
    m = env.model
    for i, d in enumerate(datas):
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[i], qvel[i], ctrl[i]
        mujoco.mj_forward(m, d)
    chunks = np.array_split(np.arange(len(datas)), nthread)

    def run(ids):
        for _ in range(env.cfg.decimation):
            for i in ids:
                mujoco.mj_step(m, datas[i])

    t = time.perf_counter()
    for _ in range(steps):
        list(pool.map(run, chunks))
    return env.num_envs * steps / (time.perf_counter() - t)


def time_env(env, actions, steps):
    t = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return env.num_envs * steps / (time.perf_counter() - t)


def measure(env, windows, steps, with_threadpool):
    nthread = os.cpu_count() or 1
    actions = torch.zeros(env.num_envs, env.num_actions)
    pool = ThreadPoolExecutor(nthread) if with_threadpool else None
    datas = [mujoco.MjData(env.model) for _ in range(env.num_envs)] if with_threadpool else None
    full, phys, tp = [], [], []
    for _ in range(windows):
        snap = snapshot(env)
        phys.append(time_physics(env, snap, steps))
        if with_threadpool:
            tp.append(time_threadpool(env, snap, steps, pool, datas, nthread))
        restore(env, snap)
        full.append(time_env(env, actions, steps))
    med = statistics.median
    return med(full), med(phys), (med(tp) if tp else None), med([f / p for f, p in zip(full, phys)])


def warm_env(task_name: str, num_envs: int) -> G1TagaEnv:
    """The task's env after 10 zero-action steps (compiled kernels, settled contacts)."""
    env = G1TagaEnv(get_task(task_name).env, num_envs=num_envs)
    for _ in range(10):
        env.step(torch.zeros(num_envs, env.num_actions))
    return env


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--num_envs", type=int, default=64)
    p.add_argument("--windows", type=int, default=7)
    p.add_argument("--steps", type=int, default=25)
    args = p.parse_args()
    print(f"cores: {os.cpu_count()}, envs: {args.num_envs}, torch threads: {torch.get_num_threads()}")

    env = warm_env("g1_mlp", args.num_envs)  # flat terrain, no depth
    full, phys, tp, ratio = measure(env, args.windows, args.steps, with_threadpool=True)
    print(f"thread-pool mj_step loop      {tp:9.0f} env-steps/s")
    print(f"physics-only (batch.step)     {phys:9.0f} env-steps/s   physics/thread-pool = {phys / tp:.3f}")
    print(f"full env, no depth            {full:9.0f} env-steps/s   full/physics = {ratio:.3f}")
    del env

    env = warm_env("g1_taga", args.num_envs)  # terrain grid, scan + depth at 30 Hz
    full_s, phys_s, _, ratio_s = measure(env, args.windows, args.steps, with_threadpool=False)
    print(f"physics-only on the grid      {phys_s:9.0f} env-steps/s")
    print(f"full env, scan + depth 30 Hz  {full_s:9.0f} env-steps/s   full/physics = {ratio_s:.3f}")
    print(f"ratio {ratio_s:.3f}")


if __name__ == "__main__":
    main()
