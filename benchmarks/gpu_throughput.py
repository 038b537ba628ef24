"""MuJoCo Warp throughput of the G1 TAGA model on a GPU: env-steps/s at 1024-8192 envs, with and without sensors,
and the time of one g1_taga PPO iteration.

One env-step = one 20 ms policy step = ``decimation`` (4) physics substeps of the g1_taga scene (training grid,
hfield terrain), stepped by ``taga.envs.physics.WarpBackend`` (all envs as mujoco_warp worlds, the substeps
replayed as one captured graph). Every world starts from a robot spawned by ``G1TagaEnv`` on the grid (64 spawn
states tiled) and holds the standing targets, so the timed steps are standing robots on the terrain: contacts of
the feet, no falls, no resets (a training rollout's resets and falls are not in these figures).

* physics: ``backend.step`` only;
* + sensors: also the height scan of every env (``TorchHeightScan``, on the GPU) and depth frames of 60 % of
  the envs (``WarpDepthCamera``; the env renders at 30 Hz of its 50 Hz steps with random phases, ~60 % a step);
  no rewards, observations or policy.

PPO iteration: ``TagaRunner.learn`` for one iteration of g1_taga with ``--ppo_envs`` envs, the update on the CUDA
device (after a warm-up iteration), twice: the env on the Warp backend (``sim="warp"``: physics, scan and depth
on the GPU with the state pass, docs/scale.md) and on C MuJoCo on the CPU's threads. Each line splits the
measured time into collection and update (``alg.update``).

Without CUDA it prints that and exits 0 (``--device cpu`` runs the same code on warp's CPU device: a smoke test
at small sizes, no GPU figures).

    python benchmarks/gpu_throughput.py [--sizes 1024 2048 4096 8192] [--steps 50] [--ppo_envs 1024]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from taga.envs.physics import warp_available  # noqa: E402

DEPTH_SHARE = 0.6
"""Share of envs that render a depth frame in a step (30 Hz camera, 50 Hz steps, random phases)."""


def _yaw(quat: torch.Tensor) -> torch.Tensor:
    w, x, y, z = quat.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def spawn_states(task, n_spawn: int = 64):
    """(qpos, ctrl, heightmap, camera cfg, model, decimation) of robots G1TagaEnv spawned on the grid (C MuJoCo)."""
    from taga.envs.g1_env import G1TagaEnv

    env = G1TagaEnv(task.env, n_spawn, seed=0)
    out = (env.np_qpos.copy(), env.np_ctrl.copy(), env.terrain.heightmap, env.depth_cam.cfg, env.model,
           task.env.decimation, env.scan_offsets)
    env.close()
    return out


def time_backend(n: int, steps: int, device: str, spawn, sensors: bool) -> float:
    """env-steps/s of ``n`` envs over ``steps`` timed steps (after 3 untimed ones)."""
    from taga.envs.physics import WarpBackend
    from taga.envs.sensors.height_scan import SURFACE_SAMPLES_PER_CELL
    from taga.envs.sensors.torch_scan import TorchHeightScan
    from taga.envs.sensors.warp_depth import WarpDepthCamera

    qpos, ctrl, hm, cam_cfg, model, dec, offsets = spawn
    rows = np.arange(n) % len(qpos)
    b = WarpBackend(model, n, dec, device=device)
    b.reset(np.arange(n), qpos[rows], np.zeros((n, model.nv)), ctrl[rows])
    tdev = b.array("qpos").device
    u = torch.as_tensor(ctrl[rows], device=tdev)
    scan = cam = None
    n_depth = int(round(DEPTH_SHARE * n))
    if sensors:
        scan = TorchHeightScan(hm.heights, hm.cell_size, hm.origin, offsets, SURFACE_SAMPLES_PER_CELL, device=tdev)
        cam = WarpDepthCamera(cam_cfg, hm, device=device)

    def one():
        b.step(u)
        if sensors:
            q = b.array("qpos")
            scan(q[:, :3], _yaw(q[:, 3:7]))
            cam.render(b.array("cam_xpos")[:n_depth, 0], b.array("cam_xmat")[:n_depth, 0].reshape(-1, 3, 3))

    for _ in range(3):
        one()
    b.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        one()
    b.synchronize()
    dt = time.perf_counter() - t
    del b, scan, cam
    return n * steps / dt


def ppo_iteration(num_envs: int, device: str, sim: str = "c", sim_device: str | None = None) -> dict:
    """Seconds of one g1_taga PPO iteration (the env on backend ``sim``, the update on ``device``)."""
    from benchmarks.train_throughput import UpdateTimer
    from taga.envs.g1_env import G1TagaEnv
    from taga.runner import TagaRunner
    from taga.tasks import get_task

    task = get_task("g1_taga")
    task.env.sim, task.env.sim_device = sim, sim_device
    env = G1TagaEnv(task.env, num_envs=num_envs, device=device)
    runner = TagaRunner(env, task.train, log_dir=None, device=device, meta={"task": "g1_taga", "variant": task.variant})
    runner.learn(num_learning_iterations=1, init_at_random_ep_len=True)  # warm-up
    with UpdateTimer(runner.alg) as upd:
        t = time.perf_counter()
        runner.learn(num_learning_iterations=1)
        total = time.perf_counter() - t
    env.close()
    return {"total": total, "update": upd.seconds[-1], "collect": total - upd.seconds[-1],
            "steps": task.train["num_steps_per_env"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048, 4096, 8192])
    p.add_argument("--steps", type=int, default=50, help="timed env-steps per size")
    p.add_argument("--ppo_envs", type=int, default=1024, help="envs of the PPO-iteration line (0: skip it)")
    p.add_argument("--device", default="cuda", help="warp device; 'cpu' for a smoke test on warp's CPU device")
    args = p.parse_args()

    ok, why = warp_available()
    if not ok:
        print(f"gpu_throughput: {why}; nothing measured")
        return
    import warp as wp

    wp.config.quiet = True
    wp.init()
    if args.device.startswith("cuda") and not wp.is_cuda_available():
        print("gpu_throughput: no CUDA device (warp sees only 'cpu'); nothing measured "
              "(--device cpu runs a smoke test on warp's CPU device)")
        return
    from taga.tasks import get_task

    print(f"device: {wp.get_device(args.device).name} ({args.device}); warp {wp.config.version}")
    spawn = spawn_states(get_task("g1_taga", stage=1))
    rates = {}
    print(f"{'envs':>6} | {'physics env-steps/s':>20} | {'+ scan + depth env-steps/s':>27}")
    for n in args.sizes:
        phys = time_backend(n, args.steps, args.device, spawn, sensors=False)
        full = time_backend(n, args.steps, args.device, spawn, sensors=True)
        rates[n] = full
        print(f"{n:>6} | {phys:>20,.0f} | {full:>27,.0f}", flush=True)
    if args.ppo_envs > 0:
        tdev = "cuda" if args.device.startswith("cuda") else "cpu"
        for sim, what in (("warp", f"Warp on {args.device}"), ("c", "C MuJoCo on CPU")):
            r = ppo_iteration(args.ppo_envs, tdev, sim, args.device if sim == "warp" else None)
            print(f"g1_taga PPO iteration, {args.ppo_envs} envs x {r['steps']} steps, env {what}, update on {tdev}: "
                  f"total {r['total']:.2f} s = collection {r['collect']:.2f} s + update {r['update']:.2f} s", flush=True)


if __name__ == "__main__":
    main()
