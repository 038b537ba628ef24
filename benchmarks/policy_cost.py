"""Cost of the TAGA policy networks on CPU: parameters, ONNX Runtime latency, PPO training cost per sample.

Usage: python benchmarks/policy_cost.py [--threads 1] [--minibatch N] [--repeats 15] [--no-update] [--no-onnx]

Prints, for every actor variant, the parameter count, the batch-1 forward latency in ONNX Runtime on one thread
(median over many runs) and the forward+backward time per sample of a PPO-style loss at a PPO minibatch size;
TAGA and FullScan are timed interleaved in the same process. The minibatch and the update's step count follow
g1_taga's CPU training config (``taga.tasks``: 128 envs x 24 steps, 4 mini-batches, 5 epochs, symmetry augmentation
doubling each mini-batch: 2 * 3072 / 4 = 1536 samples per mini-batch, 20 optimizer steps per update); unless
--no-update, that update (actor + critic forward, backward, Adam step) is timed for TAGA and FullScan. The last line is exactly
``ratio <TAGA / FullScan forward+backward time per sample>``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import sys
import tempfile
import time

import torch
from tensordict import TensorDict

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from taga.modules import VARIANTS, TagaActor, TagaCritic, export_actor  # noqa: E402

NUM_ACTIONS = 29
DIST = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}


def make_obs(b: int, depth: bool = True) -> TensorDict:
    d = {
        "proprio": torch.randn(b, 480),
        "height_scan": torch.randn(b, 3, 21, 21) * 0.3,
        "privileged": torch.randn(b, 6),
    }
    if depth:
        d["depth"] = torch.rand(b, 1, 36, 64)
    return TensorDict(d, batch_size=[b])


def groups(variant: str) -> dict[str, list[str]]:
    actor = ["proprio", "height_scan"] + ([] if variant == "hs_only" else ["depth"])
    return {"actor": actor, "critic": ["privileged", "proprio", "height_scan"]}


def build(variant: str, obs: TensorDict) -> TagaActor:
    torch.manual_seed(0)
    return TagaActor(obs, groups(variant), "actor", NUM_ACTIONS, distribution_cfg=dict(DIST), variant=variant,
                     obs_normalization=True)


def n_params(module: torch.nn.Module | None) -> int:
    return 0 if module is None else sum(p.numel() for p in module.parameters())


def fwd_bwd_step(actor: TagaActor, obs: TensorDict, actions: torch.Tensor) -> None:
    actor.zero_grad(set_to_none=True)
    actor(obs, stochastic_output=True)
    loss = -actor.get_output_log_prob(actions).mean() - 0.005 * actor.output_entropy.mean()
    loss.backward()


def time_once(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def ort_latency(actor: TagaActor, runs: int) -> float:
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as d:
        with contextlib.redirect_stdout(io.StringIO()):  # the exporter's progress lines
            path = export_actor(actor, d)["onnx"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    obs = make_obs(1)
    feeds = {i.name: obs[i.name].numpy() for i in sess.get_inputs()}
    for _ in range(20):
        sess.run(None, feeds)
    ts = [time_once(lambda: sess.run(None, feeds)) for _ in range(runs)]
    return statistics.median(ts)


def ppo_update_time(actor: TagaActor, critic: TagaCritic, minibatch: int, steps: int) -> float:
    """Wall time of `steps` optimizer steps of actor + critic on minibatches of `minibatch` samples."""
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=1e-3)
    batches = [make_obs(minibatch) for _ in range(5)]
    actions = torch.randn(minibatch, NUM_ACTIONS)
    returns = torch.randn(minibatch, 1)

    def step(obs):
        opt.zero_grad(set_to_none=True)
        actor(obs, stochastic_output=True)
        loss = -actor.get_output_log_prob(actions).mean() - 0.005 * actor.output_entropy.mean()
        loss = loss + (critic(obs) - returns).pow(2).mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 1.0)
        opt.step()

    step(batches[0])
    t0 = time.perf_counter()
    for k in range(steps):
        step(batches[k % len(batches)])
    return time.perf_counter() - t0


def training_layout() -> tuple[int, int]:
    """(mirrored samples per mini-batch, optimizer steps per update) of g1_taga's CPU training config."""
    from taga.tasks import G1_TAGA_CPU_NUM_ENVS, get_task

    alg = get_task("g1_taga").train["algorithm"]
    rows = G1_TAGA_CPU_NUM_ENVS * get_task("g1_taga").train["num_steps_per_env"]
    return 2 * rows // alg["num_mini_batches"], alg["num_mini_batches"] * alg["num_learning_epochs"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--minibatch", type=int, default=None, help="default: g1_taga's CPU training mini-batch (mirrored)")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--ort-runs", type=int, default=500)
    ap.add_argument("--no-update", action="store_true")
    ap.add_argument("--no-onnx", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    minibatch, update_steps = training_layout()
    if args.minibatch is None:
        args.minibatch = minibatch
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, minibatch {args.minibatch}")

    obs = make_obs(args.minibatch)
    actors = {v: build(v, obs if v != "hs_only" else make_obs(args.minibatch, depth=False)) for v in VARIANTS}
    critic = TagaCritic(obs, groups("taga"), "critic", 1, obs_normalization=True)

    print("\nparameters")
    net = actors["taga"].net
    parts = {
        "proprio encoder": net.proprio_encoder,
        "depth encoder": net.depth_encoder,
        "f_roi": net.f_roi,
        "point features (CNN + coord MLP)": net.point_features,
        "f_proj": net.f_proj,
        "cross-attention (incl. E^m embed)": net.attention,
        "MoE decoder": net.decoder,
    }
    for name, mod in parts.items():
        print(f"  taga {name:36s} {n_params(mod):>9,d}")
    for v, a in actors.items():
        print(f"  actor {v:14s} {n_params(a):>9,d}")
    print(f"  critic {'':13s} {n_params(critic):>9,d}")

    if not args.no_onnx:
        print(f"\nONNX Runtime batch-1 forward latency, 1 thread, median of {args.ort_runs}")
        for v, a in actors.items():
            print(f"  {v:14s} {ort_latency(a, args.ort_runs) * 1e3:8.3f} ms")

    print(f"\nforward+backward per sample (PPO loss, minibatch {args.minibatch}, median of {args.repeats})")
    actions = torch.randn(args.minibatch, NUM_ACTIONS)
    inputs = {v: (obs if v != "hs_only" else make_obs(args.minibatch, depth=False)) for v in VARIANTS}
    for v in VARIANTS:  # warm-up
        for _ in range(2):
            fwd_bwd_step(actors[v], inputs[v], actions)
    times: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for _ in range(args.repeats):  # interleaved so that load changes hit all variants alike
        for v in VARIANTS:
            times[v].append(time_once(lambda: fwd_bwd_step(actors[v], inputs[v], actions)))
    per_sample = {v: statistics.median(t) / args.minibatch for v, t in times.items()}
    for v in VARIANTS:
        print(f"  {v:14s} {per_sample[v] * 1e6:8.1f} us/sample  ({statistics.median(times[v]) * 1e3:7.1f} ms/minibatch)")
    crit_t = statistics.median(
        [time_once(lambda: (critic.zero_grad(), critic(obs).sum().backward())) for _ in range(args.repeats)]
    )
    print(f"  {'critic':14s} {crit_t / args.minibatch * 1e6:8.1f} us/sample  ({crit_t * 1e3:7.1f} ms/minibatch)")

    if not args.no_update:
        steps = update_steps
        print(f"\nPPO update: {steps} steps x {args.minibatch} samples (actor + critic, Adam), {args.threads} thread(s)")
        for v in ("taga", "fullscan"):
            c = TagaCritic(obs, groups("taga"), "critic", 1, obs_normalization=True)
            print(f"  {v:14s} {ppo_update_time(actors[v], c, args.minibatch, steps):7.2f} s")

    ratio = per_sample["taga"] / per_sample["fullscan"]
    print(f"ratio {ratio:.3f}")


if __name__ == "__main__":
    main()
