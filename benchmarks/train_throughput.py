"""Training-loop throughput on this machine: the real loop (collection + PPO update, every objective on) of
``g1_taga`` and ``g1_mlp`` at their CPU defaults, against physics-only stepping of the same model in the same
process, and the per-part cost of one ``g1_taga`` PPO mini-batch.

Per task: ``--iterations`` PPO iterations of ``runner.learn`` after one warm-up iteration (first-call costs,
compilation); collection and update timed apart (the update is ``alg.update``, collection the rest of the
iteration). Physics-only replays the physics states the last iteration stepped (``benchmarks.env_throughput``:
the same contacts, resets included), so training and physics are measured on the same model and env count.

Per-part costs (g1_taga): one mini-batch of the last rollout, at the task's mini-batch layout, each part timed
alone over ``--repeats`` runs (median): symmetry augmentation, actor forward + backward (all actor terms: PPO
log-prob, entropy, L_roi), critic forward + backward, the CMoE loss (terrain encoder + Sinkhorn) forward +
backward, the AMP discriminator loss (replay + reference sampling, gradient penalty) forward + backward, and
the optimiser steps. Their sum is set against the measured update time per mini-batch.

``--checkpoint PATH`` (a g1_taga checkpoint) measures g1_taga's loop twice in the same process: with a fresh
network, then with the checkpoint's weights, optimiser state, env episodes and replay buffer, so the cost of a
trained network (which can differ from a fresh one: docs/results.md, subnormal floats) is set against the fresh
one's; the per-part costs and the ratio are then the trained network's.

The last line is ``ratio <g1_taga training samples/s / physics-only env-steps/s>``.

    python benchmarks/train_throughput.py [--iterations 3] [--repeats 5] [--num_envs N] [--set SECTION.PATH=VALUE]
        [--checkpoint logs/g1_taga/<run>/model_N.pt]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from benchmarks.env_throughput import StateRecorder, time_physics  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_setting, get_task  # noqa: E402


class UpdateTimer:
    """Wraps ``alg.update``: seconds of each call, and a copy of the first mini-batch of the last rollout."""

    def __init__(self, alg):
        self.alg, self.seconds, self.batch = alg, [], None
        self._update = alg.update

    def __call__(self):
        alg = self.alg
        gen = alg.storage.mini_batch_generator(alg.num_mini_batches, 1)
        self.batch = copy.deepcopy(next(gen))
        t = time.perf_counter()
        out = self._update()
        self.seconds.append(time.perf_counter() - t)
        return out

    def __enter__(self):
        self.alg.update = self
        return self

    def __exit__(self, *exc):
        del self.alg.update


def build_runner(task_name: str, num_envs: int | None, settings: list[str]):
    task = get_task(task_name)
    for s in settings:
        apply_setting(task, s)
    n = num_envs or task.cpu_num_envs
    env = G1TagaEnv(task.env, num_envs=n)
    runner = TagaRunner(env, task.train, log_dir=None, device="cpu", meta={"task": task_name, "variant": task.variant})
    return task, env, runner


def measure_loop(task_name: str, num_envs: int | None, iterations: int, settings: list[str],
                 checkpoint: str | None = None, built: tuple | None = None) -> dict:
    task, env, runner = built or build_runner(task_name, num_envs, settings)
    if checkpoint is not None:
        runner.load(checkpoint)
    runner.learn(num_learning_iterations=1, init_at_random_ep_len=checkpoint is None)  # warm-up
    steps = task.train["num_steps_per_env"]
    samples = env.num_envs * steps * iterations
    with StateRecorder(env) as rec, UpdateTimer(runner.alg) as upd:
        t = time.perf_counter()
        runner.learn(num_learning_iterations=iterations)
        total = time.perf_counter() - t
    physics = env.num_envs * steps / time_physics(env, rec.states[-steps:])
    update = sum(upd.seconds)
    return {
        "task": task, "env": env, "runner": runner, "batch": upd.batch, "num_envs": env.num_envs,
        "samples_per_s": samples / total, "physics": physics, "update_share": update / total,
        "collect_s": (total - update) / iterations, "update_s": update / iterations,
    }


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)


def part_costs(runner, batch, repeats: int) -> dict[str, float]:
    """Milliseconds of each part of one TagaPPO mini-batch (fresh copies of ``batch`` per run)."""
    alg = runner.alg
    n = batch.observations.batch_size[0]
    actor, critic = alg.actor, alg.critic

    def augmented():
        b = copy.copy(batch)
        if alg.symmetry:
            alg.symmetry.augment_batch(b, n)
        return b

    aug = augmented()
    params = [p for m in (actor, critic, alg.cmoe, alg.discriminator) if m is not None for p in m.parameters()]

    def zero():
        for p in params:
            p.grad = None

    def actor_part():
        zero()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=alg.use_mixed_precision):
            actor(aug.observations, stochastic_output=True)
            logp = actor.get_output_log_prob(aug.actions)
            loss = -(logp * aug.advantages.squeeze(-1)).mean() - alg.entropy_coef * actor.output_entropy[:n].mean()
            if alg.use_roi_loss:
                from taga.algorithms.roi_loss import roi_boundary_loss  # noqa: PLC0415

                loss = loss + alg.roi_loss_coef * roi_boundary_loss(actor.last_aux["roi"].float(), alg.roi_margin)
        loss.backward()

    def critic_part():
        zero()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=alg.use_mixed_precision):
            loss = (critic(aug.observations) - aug.returns).pow(2).mean()
        loss.backward()

    costs = {"symmetry augmentation": _median_ms(augmented, repeats) if alg.symmetry else 0.0,
             "actor fwd+bwd": _median_ms(actor_part, repeats),
             "critic fwd+bwd": _median_ms(critic_part, repeats)}
    if alg.cmoe is not None:
        with torch.no_grad():
            actor(aug.observations)
        embedding = actor.last_aux["gate_embedding"].detach()

        def cmoe_part():
            zero()
            e = embedding.clone().requires_grad_(True)
            alg.cmoe(e, aug.observations[alg.cmoe_cfg.scan_group]).backward()

        costs["CMoE L_con fwd+bwd"] = _median_ms(cmoe_part, repeats)
    if alg.discriminator is not None:
        def disc_part():
            zero()
            loss, _ = alg._discriminator_loss(n)
            loss.backward()

        costs["AMP discriminator fwd+bwd"] = _median_ms(disc_part, repeats)
    actor_part(), critic_part()
    state = copy.deepcopy(alg.optimizer.state_dict())

    def step():
        alg.optimizer.step()
        if alg.discriminator is not None:
            alg.disc_optimizer.step()

    costs["optimiser steps"] = _median_ms(step, repeats)
    alg.optimizer.load_state_dict(state)
    return costs


def main() -> None:
    from taga.common.subnormals import flush_subnormals

    flush_subnormals()  # as train.py does
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--num_envs", type=int, default=None, help="default: each task's CPU default")
    p.add_argument("--set", dest="settings", action="append", default=[], help="g1_taga override (taga.tasks.apply_setting)")
    p.add_argument("--checkpoint", default=None, help="g1_taga: also measure with this checkpoint's trained state")
    args = p.parse_args()
    print(f"cores: {os.cpu_count()}, torch threads: {torch.get_num_threads()}, iterations: {args.iterations}")

    lines = {}
    runs = [("g1_mlp", None), ("g1_taga", None)] + ([("g1_taga", args.checkpoint)] if args.checkpoint else [])
    for name, ckpt in runs:
        built = None
        if ckpt is not None:  # the same process, env count and network shape as the fresh g1_taga run
            prev = lines[name]
            built = (prev["task"], prev["env"], prev["runner"])
        r = measure_loop(name, args.num_envs, args.iterations, args.settings if name == "g1_taga" else [], ckpt, built)
        lines[name] = r
        alg = r["runner"].alg
        label = name if ckpt is None else f"{name} (checkpoint {os.path.basename(ckpt)})"
        print(f"{label:8s} {r['num_envs']:4d} envs: training {r['samples_per_s']:7.0f} samples/s   physics-only "
              f"{r['physics']:7.0f} env-steps/s   training/physics {r['samples_per_s'] / r['physics']:.3f}   "
              f"collection {r['collect_s']:.2f} s + update {r['update_s']:.2f} s per iteration "
              f"(update share {r['update_share']:.2f}; {alg.num_learning_epochs} epochs x {alg.num_mini_batches} mini-batches)")
    r = lines["g1_taga"]
    alg = r["runner"].alg
    per_mb = 1e3 * r["update_s"] / (alg.num_learning_epochs * alg.num_mini_batches)
    rows = r["batch"].observations.batch_size[0]
    print(f"g1_taga update per mini-batch: {per_mb:.1f} ms measured ({rows} rollout rows, "
          f"{2 * rows if alg.symmetry else rows} after augmentation); parts, each alone (median ms):")
    costs = part_costs(r["runner"], r["batch"], args.repeats)
    for k, v in costs.items():
        print(f"  {k:28s} {v:8.1f}")
    print(f"  {'sum of parts':28s} {sum(costs.values()):8.1f}")
    print(f"ratio {r['samples_per_s'] / r['physics']:.3f}")


if __name__ == "__main__":
    main()
