"""Train a TAGA policy: `python train.py --task g1_taga` (see README for the flags).

Multi-process: `torchrun --nproc_per_node N train.py --task ...` trains one policy across N processes
(taga.distributed; NCCL on cuda:LOCAL_RANK, gloo on the CPU); each has its own env seeded seed + rank.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time

import torch

from taga import distributed
from taga.envs.g1_env import G1TagaEnv
from taga.common.subnormals import flush_subnormals
from taga.envs.physics import BACKENDS, check_sim
from taga.runner import TagaRunner, TrainingStopped, rank_sidecar
from taga.tasks import TASKS, apply_overrides, apply_setting, get_task, interface_settings, setting_key

GPU_DEFAULTS = {1: {"num_envs": 8000, "max_iterations": 30000}, 2: {"num_envs": 8000, "max_iterations": 10000}}
"""Defaults on CUDA per stage (paper Sec. 5: 8000 envs, 30k iterations of stage 1, then 10k of fine-tuning)."""


STAGE2_LOAD_CFG = {"actor": True, "critic": True, "optimizer": True, "iteration": False, "rnd": False, "amp_replay": False}
"""What --stage 2 --checkpoint takes from the stage-1 checkpoint: the weights (CMoE and discriminator too), the
optimiser moments and the adaptive learning rate; a new iteration count, curriculum and replay buffer. A fresh Adam
at the initial 1e-3 moved the converged blind policy by a KL of 17 in its first mini-batch and cost it most of its
survival under the stage-2 conditions (docs/results.md)."""


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", default="g1_taga", choices=sorted(TASKS))
    p.add_argument("--num_envs", type=int, default=None, help="parallel envs of each process (CPU default: the task's, g1_taga 128, g1_mlp 256; CUDA: 8000 "
                        "in all, split over the processes of a multi-process run)")
    p.add_argument("--max_iterations", type=int, default=None, help="PPO iterations (CPU default: the task's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--stage", type=int, choices=(1, 2), default=1, help="2 = fine-tuning with randomisation (needs --checkpoint)")
    p.add_argument("--resume", action="store_true",
                   help="continue a run exactly from --checkpoint (or the newest in --log_dir), logging into its folder")
    p.add_argument("--checkpoint", default=None,
                   help="stage 1: start from everything this checkpoint holds (as --resume, in a new log dir; with "
                        "--terrain, everything but the env's curriculum and episodes); stage 2: fine-tune its weights")
    p.add_argument("--log_dir", default=None, help="default logs/<task>/<time>; with --resume the checkpoint's folder")
    p.add_argument("--terrain", default=None, help="override the terrain kind: flat, rough, grid")
    p.add_argument("--num_threads", type=int, default=None,
                   help="torch threads (default: all cores; multi-process: cores // processes on the node)")
    p.add_argument("--distributed", action="store_true",
                   help="train across the processes torchrun started (also on whenever WORLD_SIZE > 1): one policy, "
                        "one env per process; MuJoCo threads default to cores // processes on the node "
                        "(--set env.nthread=K overrides)")
    p.add_argument("--save_interval", type=int, default=None)
    p.add_argument("--sim", default="c", choices=BACKENDS,
                   help="physics backend (taga/envs/physics.py): c = C MuJoCo through mujoco.batch on CPU threads "
                        "(default); warp = MuJoCo Warp (stage 1; the warp extra; CUDA unless --sim_device cpu)")
    p.add_argument("--sim_device", default=None,
                   help="warp device of --sim warp: cuda (default), cuda:N, or cpu (warp's CPU device: slow, for tests)")
    # Ablations (paper Table 1)
    p.add_argument("--fullscan", action="store_true", help="TAGA-FullScan: no gaze, attention over all 441 scan points")
    p.add_argument("--inactive-gaze", dest="inactive_gaze", action="store_true", help="TAGA-InactiveGaze: fixed ROI")
    p.add_argument("--hs-only", dest="hs_only", action="store_true", help="TAGA-HSOnly: no depth")
    p.add_argument("--no-amp", dest="no_amp", action="store_true", help="TAGA-NoAMP: no discriminator, no style reward")
    p.add_argument("--paper", action="store_true",
                   help="the paper's reward table, action scale and PPO numbers instead of the CPU walking recipe (no gait clock)")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="override a config value, e.g. env.rewards.sigma_v=0.25, reward.alive=0.5, alg.num_mini_batches=4 "
                        "(repeatable; see taga.tasks.apply_setting)")
    p.add_argument("--motion-dir", dest="motion_dir", default=None, help="folder of reference clips (CSV / npz) for AMP")
    return p.parse_args(argv)


def variant_from_args(args) -> str:
    chosen = [n for n in ("fullscan", "inactive_gaze", "hs_only") if getattr(args, n)]
    if len(chosen) > 1:
        raise SystemExit(f"choose at most one of --fullscan, --inactive-gaze, --hs-only (got {chosen})")
    return chosen[0] if chosen else "taga"


def build(args):
    variant = variant_from_args(args)
    if args.task == "g1_taga":
        task = get_task(args.task, stage=args.stage, variant=variant, amp=not args.no_amp, paper=args.paper)
    else:
        if variant != "taga" or args.no_amp:
            raise SystemExit(f"ablation flags apply to g1_taga only, not to {args.task}")
        task = get_task(args.task, stage=args.stage, paper=args.paper)
    if args.terrain:
        apply_overrides(task.env, {"terrain__kind": args.terrain})
    if args.motion_dir:
        amp_cfg = task.train["algorithm"].get("amp_cfg")
        if amp_cfg is None:
            raise SystemExit("--motion-dir needs AMP (drop --no-amp)")
        amp_cfg["motion_dir"] = args.motion_dir
    task.env.sim, task.env.sim_device = args.sim, args.sim_device
    for setting in args.settings:
        apply_setting(task, setting)
    if args.save_interval:
        task.train["save_interval"] = args.save_interval
    return task


def setup_distributed(args) -> distributed.DistInfo | None:
    """Join the process group of a torchrun launch (``--distributed`` or WORLD_SIZE > 1); None for one process.

    Sets ``args.device`` to this rank's device and the torch threads to this rank's share of the node's cores
    (unless ``--num_threads``)."""
    if not (args.distributed or distributed.launched_distributed()):
        return None
    if "WORLD_SIZE" not in os.environ:
        raise SystemExit("--distributed needs a launcher that sets WORLD_SIZE, RANK and LOCAL_RANK, e.g. "
                         "torchrun --nproc_per_node 2 train.py --distributed ...")
    info = distributed.dist_info()
    if info.world_size == 1:
        print("--distributed with WORLD_SIZE=1: training in one process")
        return None
    try:
        args.device = distributed.rank_device(args.device, info.local_rank)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    distributed.init_process_group(args.device, info)
    if not args.num_threads:
        torch.set_num_threads(distributed.core_share(info.local_world_size))
    return info


def main(argv=None) -> None:
    flush_subnormals()  # before any thread pool starts (taga/common/subnormals.py: the update ran 2x slower without)
    args = parse_args(argv)
    if args.num_threads:
        torch.set_num_threads(args.num_threads)
    if args.stage == 2 and not (args.checkpoint or args.resume):
        raise SystemExit("--stage 2 fine-tunes a stage-1 policy: pass --checkpoint (or --resume a stage-2 run)")
    check_sim(args.sim, args.sim_device, args.stage)
    dist = setup_distributed(args)
    try:
        _train(args, dist)
    finally:
        if dist is not None and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _train(args, dist: distributed.DistInfo | None) -> None:
    task = build(args)
    rank = dist.rank if dist is not None else 0
    if dist is not None and not any(setting_key(s) == "env.nthread" for s in args.settings):
        task.env.nthread = distributed.core_share(dist.local_world_size)  # the ranks on a node share its cores
    on_gpu = args.device.startswith("cuda")
    gpu = GPU_DEFAULTS[args.stage]
    world = dist.world_size if dist is not None else 1
    # --num_envs counts this process's envs; the paper's 8000 on CUDA are the run's, split over the ranks
    num_envs = args.num_envs or (-(-gpu["num_envs"] // world) if on_gpu else task.cpu_num_envs)
    iters = args.max_iterations or (gpu["max_iterations"] if on_gpu else task.cpu_iterations)
    if dist is None:
        log_dir, ckpt = run_paths(args, task)
    else:  # rank 0's choices (the time-stamped folder, the newest checkpoint) on every rank, or its error
        chosen = None
        if rank == 0:
            try:
                chosen = run_paths(args, task)
            except SystemExit as err:
                chosen = str(err)
        chosen = distributed.broadcast_object(chosen)
        if isinstance(chosen, str):
            raise SystemExit(chosen)
        log_dir, ckpt = chosen
        print(f"rank {rank} of {dist.world_size} (local {dist.local_rank} of {dist.local_world_size}): {args.device}, "
              f"{torch.get_num_threads()} torch threads, {task.env.nthread} physics threads, env seed {args.seed + rank}")

    if ckpt:
        inherit_interface_settings(args, task, ckpt)
    env = G1TagaEnv(task.env, num_envs=num_envs, device=args.device, seed=args.seed + rank)
    meta = {"task": task.name, "variant": task.variant, "stage": args.stage, "settings": list(args.settings)}
    if args.paper:
        meta["paper"] = True
    runner = TagaRunner(env, task.train, log_dir=log_dir, device=args.device, meta=meta)
    if ckpt:
        if args.resume or args.stage == 1:
            check_resume_stage(ckpt, args.stage)
            load_cfg = None  # everything: iteration count, optimisers, curriculum, episodes, generators, logger
            if args.terrain and not args.resume:
                # another terrain: the policy, critic, optimisers, AMP replay, CMoE and iteration count carry over,
                # the env's curriculum and running episodes (and the logger's episode statistics) start afresh
                load_cfg = {"actor": True, "critic": True, "optimizer": True, "iteration": True, "env": False,
                            "logger": False}
        else:
            load_cfg = dict(STAGE2_LOAD_CFG)
        runner.load(ckpt, load_cfg=load_cfg)
        print(f"loaded {ckpt}" + (f": continuing at iteration {runner.current_learning_iteration}" if load_cfg is None else ""))
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _stop_handler(runner)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner.learn(num_learning_iterations=iters, init_at_random_ep_len=True)
    except TrainingStopped as stop:
        # between iterations: a checkpoint that resumes exactly
        path = os.path.join(log_dir, f"model_{stop.args[0]}.pt")
        runner.save(path)
        saved = path if runner.is_rank_zero else f"rank {rank}'s part {rank_sidecar(path, rank)}"
        print(f"\nstopped after iteration {stop.args[0]}: saved {saved} (--resume continues it exactly)")
    except KeyboardInterrupt:
        path = os.path.join(log_dir, f"model_{runner.iterations_done}_interrupted.pt")
        runner.save(path, exact=False)
        print(f"\ninterrupted: saved {path} (inside an iteration: a resume from it starts new episodes)")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        writer = runner.logger.writer
        if writer is not None and hasattr(writer, "close"):
            writer.close()


def inherit_interface_settings(args, task, ckpt: str) -> None:
    """Apply the checkpoint's policy-interface settings (taga.tasks.POLICY_INTERFACE_SETTINGS: the gait clock, the
    action scale) that this run's ``--set``s leave alone, and record them as this run's, so a continued policy keeps
    the inputs it was trained on; a ``--set`` of the same key is a deliberate change and wins."""
    ours = {setting_key(s) for s in args.settings}
    recorded = interface_settings(torch.load(ckpt, weights_only=True, map_location="cpu"))
    inherited = [s for s in recorded if setting_key(s) not in ours]
    for setting in inherited:
        apply_setting(task, setting)
    if inherited:
        print(f"from {ckpt}: the policy's interface settings {inherited}")
    args.settings = [*inherited, *args.settings]


def run_paths(args, task) -> tuple[str, str | None]:
    """The run's log dir and the checkpoint it starts from (None: from scratch)."""
    ckpt = args.checkpoint
    if args.resume:
        if ckpt is None:
            if args.log_dir is None:
                raise SystemExit("--resume needs --checkpoint or the --log_dir of the run to continue")
            ckpt = newest_checkpoint(args.log_dir)
        return args.log_dir or os.path.dirname(os.path.abspath(ckpt)), ckpt
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S") + f"_stage{args.stage}_{task.variant}"
    return args.log_dir or os.path.join("logs", task.name, stamp), ckpt


def _stop_handler(runner: TagaRunner):
    """First SIGINT / SIGTERM: stop after the current iteration (exact checkpoint); a second one: stop now."""
    def handler(signum, frame):
        if runner.logger.stop_requested:
            raise KeyboardInterrupt
        runner.request_stop()
        print(f"\n{signal.Signals(signum).name}: stopping after this iteration (again to stop at once)")
    return handler


def check_resume_stage(ckpt: str, stage: int) -> None:
    """A resume continues a run of the same stage; a stage-1 checkpoint starts stage 2 without --resume."""
    meta = (torch.load(ckpt, weights_only=True, map_location="cpu").get("infos") or {}).get("meta", {})
    theirs = meta.get("stage", 1)
    if theirs != stage:
        hint = " (fine-tune it with --stage 2 --checkpoint, without --resume)" if theirs == 1 else ""
        raise SystemExit(f"{ckpt} is a stage-{theirs} checkpoint, this run is stage {stage}{hint}")


def newest_checkpoint(log_dir: str) -> str:
    """The newest checkpoint in ``log_dir`` saved between iterations (``model_<it>.pt``); an interrupted one
    (``model_<it>_interrupted.pt``) only if there is no other, with a note if it is newer."""
    if not os.path.isdir(log_dir):
        raise SystemExit(f"--resume without --checkpoint needs an existing --log_dir, {log_dir} does not exist")
    pts = [f for f in os.listdir(log_dir) if f.startswith("model_") and f.endswith(".pt")]
    if not pts:
        raise SystemExit(f"no checkpoint in {log_dir}")
    mtime = lambda f: os.path.getmtime(os.path.join(log_dir, f))  # noqa: E731
    exact = [f for f in pts if not f.endswith("_interrupted.pt")]
    newest = max(pts, key=mtime)
    chosen = max(exact, key=mtime) if exact else newest
    if chosen != newest:
        print(f"resuming from {chosen}, not the newer {newest} (saved inside an iteration; pass it as --checkpoint)")
    return os.path.join(log_dir, chosen)


if __name__ == "__main__":
    main()
