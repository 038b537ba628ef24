"""Multi-process training (taga.distributed): 2 CPU ranks over gloo, started once for the module by
torch.multiprocessing.spawn, each with its own tiny env (2 envs, 6 steps per iteration, a 3 x 4 curriculum grid,
0.3 s episodes), seeded seed + rank and with its own torch seed (so the ranks' models start different and their
rollouts differ). In the ranks:

* the normaliser merge and the all-ranks Sinkhorn on fixed data (rank 0 and 1 hold 5 / 7 and 3 / 9 rows);
* g1_mlp (PPO + observation normalisers, kl_adapt "update" with its early stop) for 2 iterations and g1_taga
  (AMP discriminator and replay buffer, CMoE, L_roi, symmetry augmentation, kl_adapt "minibatch") for 3,
  recording the first update: the rollout storage and the last observations before ``compute_returns``, the
  training state before and after ``update``, the mini-batch permutation and the pairs the discriminator sampled;
* g1_taga split: 2 iterations, a checkpoint (rank 0's file and rank 1's part), a new env and runner on every
  rank that loads it and runs 1 more.

The tests then check, in this process (no process group here, so nothing in it all-reduces):

(a) after the runs every rank holds identical (bit for bit) parameters, observation normalisers, optimiser states,
    CMoE prototypes, discriminator with its normaliser and optimiser, and learning rate, while the ranks' models
    started different and their rollouts and replay buffers differ;
(b) the ranks' first update equals one single-process update over the union of both ranks' rollouts: a TagaPPO
    for 4 envs is loaded with the state before the update, its storage filled with both ranks' rollouts side by
    side (env axis), its returns computed from both ranks' last observations, and it runs ``update`` with the
    permutation that makes its mini-batch k the union of the ranks' mini-batches k and with the discriminator
    given both ranks' sampled pairs. Its advantages, losses, learning rate, parameters, normalisers and
    optimiser states match rank 0's within float32 rounding (tolerances below);
(c) the merged normaliser (rsl-rl's EmpiricalNormalization under a process group) equals one normaliser updated
    with the union of the data and the exact statistics of all rows; the all-ranks Sinkhorn equals the Sinkhorn
    of all rows;
and that the 2-rank split run (checkpoint, new runners, resume) ends bit for bit where the straight one does,
on both ranks (envs, generators, replay buffers, models).
"""

from __future__ import annotations

import copy
import math
import os
import socket
import types
from datetime import timedelta

import pytest
import torch
import torch.distributed as dist
from tensordict import TensorDict
from _compare import same

WORLD = 2
ENVS = 2
"""Envs per rank."""
STEPS = 6
ITERATIONS = {"g1_mlp": 2, "g1_taga": 3}
SPLIT = 2
"""g1_taga's split run: iterations before the checkpoint (then ITERATIONS - SPLIT after the resume)."""
NORM_ROWS = ((5, 7), (3, 9))
"""(c): rows of rank 0 and rank 1 in each of two normaliser updates."""
SINKHORN_ROWS = (5, 7)

pytestmark = pytest.mark.skipif(
    not (dist.is_available() and dist.is_gloo_available()), reason="torch.distributed with gloo is unavailable"
)



def _with_randperm(batches, randperm):
    """Yield rsl-rl's mini-batches with ``torch.randperm`` replaced by ``randperm`` while the generator draws its
    permutation (on its first step), restored before anything else runs."""
    original = torch.randperm
    torch.randperm = randperm
    try:
        first = next(batches)
    finally:
        torch.randperm = original
    yield first
    yield from batches

def tiny_task(name: str):
    from taga.tasks import apply_overrides, get_task

    task = get_task(name)
    apply_overrides(task.env, {"terrain__kind": "grid", "terrain__num_rows": 3, "terrain__num_cols": 4,
                               "terrain__curriculum": True, "terminations__episode_length_s": 0.3, "nthread": 1})
    task.train.update(num_steps_per_env=STEPS, save_interval=1000)
    alg = task.train["algorithm"]
    alg.update(num_learning_epochs=2, num_mini_batches=2)
    if name == "g1_taga":
        alg["kl_adapt"] = "minibatch"  # the rate moves inside the update (g1_mlp keeps "update": its early stop)
        # a replay buffer that wraps; no discriminator input noise: the single-process update in (b) can then be
        # given exactly the pairs the ranks' discriminators saw
        alg["amp_cfg"].update(replay_buffer_size=40, input_noise_std=0.0)
    return task


def snapshot(alg) -> dict:
    """The algorithm's state (models with normalisers, optimisers, learning rate, CMoE, discriminator) without the
    per-rank replay buffer, deep-copied."""
    state = alg.save()
    state.pop("amp_replay_state", None)
    return copy.deepcopy(state)


def record_first_update(alg) -> dict:
    """Wrap ``compute_returns`` and ``update`` of ``alg`` so that the first update's inputs and outputs are recorded."""
    rec: dict = {}
    compute_returns, update = alg.compute_returns, alg.update

    def recording_compute_returns(obs):
        st = alg.storage
        if "last_obs" not in rec:
            rec["last_obs"] = {k: v.clone() for k, v in obs.items()}
            rec["storage"] = {
                "observations": {k: v.clone() for k, v in st.observations.items()},
                **{k: getattr(st, k).clone() for k in ("actions", "rewards", "dones", "values", "actions_log_prob")},
                "distribution_params": [p.clone() for p in st.distribution_params],
            }
        compute_returns(obs)
        if "advantages" not in rec:
            rec["advantages"] = st.advantages.clone()

    def recording_update():
        if "before" in rec:
            return update()
        rec["before"] = snapshot(alg)
        if alg.discriminator is not None:  # this rank's (walked, commanded) metres for the AMP walk gate
            rec["walk_sums"] = alg._walk_sums.clone()
        generator = alg.storage.mini_batch_generator
        samples = {"policy": [], "reference": []}

        def recording_generator(num_mini_batches, num_epochs):
            randperm = torch.randperm

            def spy(*args, **kwargs):
                rec["perm"] = randperm(*args, **kwargs)
                return rec["perm"]

            yield from _with_randperm(generator(num_mini_batches, num_epochs), spy)

        def spying(store, fn):
            def call(*args, **kwargs):
                out = fn(*args, **kwargs)
                store.append(out.clone())
                return out
            return call

        alg.storage.mini_batch_generator = recording_generator
        if alg.discriminator is not None:
            alg.amp_replay.sample = spying(samples["policy"], alg.amp_replay.sample)
            alg.motion_library.sample_amp_pairs = spying(samples["reference"], alg.motion_library.sample_amp_pairs)
        try:
            rec["loss"] = update()
        finally:  # the instance attributes go, the methods come back
            del alg.storage.mini_batch_generator
            if alg.discriminator is not None:
                del alg.amp_replay.sample, alg.motion_library.sample_amp_pairs
        rec["after"] = snapshot(alg)
        rec["samples"] = samples
        return rec["loss"]

    alg.compute_returns, alg.update = recording_compute_returns, recording_update
    return rec


def make_runner(name: str, rank: int, log_dir: str | None):
    from taga.envs.g1_env import G1TagaEnv
    from taga.runner import TagaRunner

    task = tiny_task(name)
    torch.manual_seed(100 + rank)  # the ranks' models start different (rank 0's are broadcast) and sample apart
    env = G1TagaEnv(task.env, num_envs=ENVS, seed=rank)
    return TagaRunner(env, task.train, log_dir=log_dir, meta={"task": task.name, "variant": task.variant, "stage": 1})


def training_state(runner) -> dict:
    logger = {k: v for k, v in runner.logger.state_dict().items() if k != "tot_time"}  # wall-clock
    return {"alg": runner.alg.save(), "env": runner.env.state_dict(), "logger": logger,
            "iterations": runner.iterations_done, "torch_rng": torch.get_rng_state()}


def worker(rank: int, port: int, out_dir: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(WORLD), RANK=str(rank),
                      LOCAL_RANK=str(rank), LOCAL_WORLD_SIZE=str(WORLD))
    torch.set_num_threads(1)
    from rsl_rl.modules import EmpiricalNormalization

    from taga import distributed
    from taga.algorithms.cmoe import sinkhorn_knopp

    distributed.init_process_group("cpu", timeout=timedelta(seconds=120))  # a stuck collective fails, not hangs
    out: dict = {}
    # (c) the normaliser merge and the all-ranks Sinkhorn on fixed data
    gen = torch.Generator().manual_seed(0)
    data = [torch.randn(sum(rows), 3, generator=gen) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 30.0])
            for rows in NORM_ROWS]
    norm = EmpiricalNormalization(3)
    for rows, x in zip(NORM_ROWS, data):
        start = sum(rows[:rank])
        norm.update(x[start:start + rows[rank]])
    out["normalizer"] = copy.deepcopy(norm.state_dict())
    scores = torch.randn(2, sum(SINKHORN_ROWS), 6, generator=gen)
    start = sum(SINKHORN_ROWS[:rank])
    out["sinkhorn"] = sinkhorn_knopp(scores[:, start:start + SINKHORN_ROWS[rank]], 20, 0.05, across_ranks=True)

    # (a), (b): straight runs with the first update recorded
    for name, iterations in ITERATIONS.items():
        log_dir = os.path.join(out_dir, f"{name}_straight")
        runner = make_runner(name, rank, log_dir)
        initial = copy.deepcopy(runner.alg.actor.state_dict())
        rec = record_first_update(runner.alg)
        runner.learn(iterations, init_at_random_ep_len=True)
        out[name] = {"initial_actor": initial, "first_update": rec, "final": snapshot(runner.alg),
                     "replay": runner.alg.replay_state() if runner.alg.discriminator is not None else None,
                     "state": training_state(runner)}
        runner.env.close()

    # resume: g1_taga split at SPLIT iterations, a checkpoint, new runners that load it
    split_dir = os.path.join(out_dir, "g1_taga_split")
    b = make_runner("g1_taga", rank, split_dir)
    b.learn(SPLIT, init_at_random_ep_len=True)
    b.env.close()
    c = make_runner("g1_taga", rank, split_dir)
    torch.manual_seed(123)  # whatever the new process's generators hold: the checkpoint's (and rank part's) replace them
    c.load(os.path.join(split_dir, f"model_{SPLIT - 1}.pt"))
    c.learn(ITERATIONS["g1_taga"] - SPLIT, init_at_random_ep_len=True)
    out["resumed"] = training_state(c)
    out["resumed_start"] = c.current_learning_iteration
    c.env.close()
    torch.save(out, os.path.join(out_dir, f"rank{rank}.pt"))
    dist.destroy_process_group()


@pytest.fixture(scope="module")
def ranks(tmp_path_factory):
    """What each of the 2 ranks recorded (list by rank)."""
    import torch.multiprocessing as mp

    out_dir = str(tmp_path_factory.mktemp("ddp"))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(worker, args=(port, out_dir), nprocs=WORLD, join=True)
    results = [torch.load(os.path.join(out_dir, f"rank{r}.pt"), weights_only=False) for r in range(WORLD)]
    for r in results:
        r["out_dir"] = out_dir
    return results




RTOL, ATOL = 1e-4, 1e-6
"""(b)'s tolerance (|a - b| <= ATOL + RTOL |b| elementwise; optimiser moments relative to the tensor's largest
entry). The two updates add the same float32 numbers in other orders (a mini-batch mean on one process vs the
mean of the ranks' means, the Sinkhorn column logsumexp over all rows vs over the ranks' logsumexps), so they
differ in the last bits: measured, losses agree to ~1e-7 relative, normalisers to ~1e-6, Adam moments to ~1e-5
of their largest entry, and all but a few parameter entries to <= 1e-6."""
NOISE_SHARE = 1e-3
NOISE_ENTRIES = 8
"""A parameter tensor may have up to max(NOISE_SHARE of its entries, NOISE_ENTRIES) entries beyond (b)'s tolerance,
each within the largest move the update's Adam steps can make (``step_bound``). The entries allowed for small
tensors are for those whose gradient is itself rounding noise: with the point features' x, y relative to the
crop's centre, f_roi's last bias gets no gradient over flat ground but the two summation orders' last bits, and
Adam turns any such gradient into a step of order lr (measured: its 2 entries differ by 2e-6; with the sole capsules'
rollouts, 5 of f_roi's last weight's 128 entries by up to 1.7e-6, and one Adam first moment by 2.6e-12 absolute:
MOMENT_ATOL)."""
MOMENT_ATOL = 1e-11
"""Absolute floor of the Adam moments' tolerance (the moments of a layer whose gradient is rounding noise)."""
"""Parameters: the share of a tensor's entries allowed beyond ATOL + RTOL |b| (measured: at most 8 of 123 904).
Adam's step is lr m / (sqrt(v) + eps), about lr sign(g) for the first steps: an entry whose gradient is at the
rounding-noise level of the sum it comes from can step differently in the two runs; such entries stay within
2 lr per step (NOISE_STEPS x the largest learning rate of the update)."""


def close(a, b, path: str, tol: dict, param: bool = False) -> list[str]:
    """Where a and b differ beyond (b)'s tolerance (recursively), as messages. Keys of the modules' state dicts
    but the normalisers' are parameters (``param``); ``exp_avg*`` are Adam moments."""
    bad = []
    if isinstance(a, torch.Tensor):
        if not a.is_floating_point():
            if not torch.equal(a, b):
                bad.append(path)
            return bad
        diff = (a - b).abs()
        leaf = path.rsplit(".", 1)[-1]
        if leaf.startswith("exp_avg"):
            over = diff > RTOL * b.abs().max() + MOMENT_ATOL
        else:
            over = diff > ATOL + RTOL * b.abs()
        if param and "normalizer" not in path:
            allowed = max(NOISE_SHARE * over.numel(), NOISE_ENTRIES)
            if int(over.sum()) > allowed or float(diff.max()) > tol["step_bound"]:
                bad.append(f"{path}: {int(over.sum())} of {over.numel()} entries differ, by up to {float(diff.max()):.3g}")
        elif bool(over.any()):
            bad.append(f"{path}: max |diff| {float(diff.max()):.3g}")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), f"{path}: {sorted(a)} vs {sorted(b)}"
        for k in a:
            bad += close(a[k], b[k], f"{path}.{k}", tol, param or str(k).endswith("_state_dict") and "optimizer" not in str(k))
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            bad += close(x, y, f"{path}[{i}]", tol, param)
    elif isinstance(a, float):
        if not math.isclose(a, b, rel_tol=RTOL, abs_tol=ATOL):
            bad.append(f"{path}: {a} vs {b}")
    else:
        assert a == b, f"{path}: {a} vs {b}"
    return bad


@pytest.mark.parametrize("name", list(ITERATIONS))
def test_a_every_rank_holds_the_same_training_state(ranks, name):
    r0, r1 = ranks[0][name], ranks[1][name]
    # the ranks started from different models and collected different rollouts
    weight = next(k for k in r0["initial_actor"] if k.endswith("weight"))
    assert not torch.equal(r0["initial_actor"][weight], r1["initial_actor"][weight])
    obs0, obs1 = (r["first_update"]["storage"]["observations"]["proprio"] for r in (r0, r1))
    assert not torch.equal(obs0, obs1)
    # after the run: models with their normalisers, optimisers, learning rate, CMoE, discriminator identical
    same(r0["final"], r1["final"])
    final = r0["final"]
    assert final["actor_state_dict"]["obs_normalizer.count"] == ITERATIONS[name] * WORLD * ENVS * STEPS
    assert final["optimizer_state_dict"]["state"]  # the optimiser has stepped
    if name == "g1_taga":
        assert "prototypes" in final["cmoe_state_dict"] and final["disc_optimizer_state_dict"]["state"]
        assert int(final["discriminator_state_dict"]["normalizer.count"]) > 0
        # each rank's replay buffer holds its own pairs
        assert not torch.equal(r0["replay"]["rows"], r1["replay"]["rows"])
    loss0, loss1 = r0["first_update"]["loss"], r1["first_update"]["loss"]
    assert loss0 == loss1  # logged losses are the means over ranks
    if name == "g1_taga":
        assert loss0["lr_min"] != loss0["lr_max"]  # the rate moved (per mini-batch), alike on both ranks
    if name == "g1_mlp":
        assert loss0["update_fraction"] < 1  # the early stop of kl_adapt "update" fired, on both ranks alike


def union_update(name: str, recs: list[dict]):
    """One single-process TagaPPO update over the union of the ranks' first rollouts (see the module docstring);
    returns (the algorithm after its update, its loss dict, its advantages before the update)."""
    from taga.algorithms.taga_ppo import TagaPPO

    task = tiny_task(name)
    cfg = task.train
    cfg["multi_gpu"] = None
    cat = lambda key: torch.cat([r["storage"][key] for r in recs], dim=1)  # noqa: E731 (env axis)
    last_obs = TensorDict({k: torch.cat([r["last_obs"][k] for r in recs]) for k in recs[0]["last_obs"]},
                          batch_size=[WORLD * ENVS])
    env = types.SimpleNamespace(num_envs=WORLD * ENVS, num_actions=recs[0]["storage"]["actions"].shape[-1])
    alg = TagaPPO.construct_algorithm(last_obs, env, cfg, "cpu")
    alg.load(recs[0]["before"], None, True)
    st = alg.storage
    for k in recs[0]["storage"]["observations"]:
        st.observations[k].copy_(torch.cat([r["storage"]["observations"][k] for r in recs], dim=1))
    for k in ("actions", "rewards", "dones", "values", "actions_log_prob"):
        getattr(st, k).copy_(cat(k))
    st.distribution_params = tuple(torch.cat([r["storage"]["distribution_params"][i] for r in recs], dim=1)
                                   for i in range(len(recs[0]["storage"]["distribution_params"])))
    st.step = STEPS
    alg.train_mode()
    alg.compute_returns(last_obs)
    advantages = st.advantages.clone()

    # mini-batch k of the union = the ranks' mini-batches k: rank r's flat index t * ENVS + e is the union's
    # t * (WORLD * ENVS) + r * ENVS + e
    mini = STEPS * ENVS // alg.num_mini_batches
    parts = []
    for k in range(alg.num_mini_batches):
        for r, rec in enumerate(recs):
            idx = rec["perm"][k * mini:(k + 1) * mini]
            parts.append((idx // ENVS) * (WORLD * ENVS) + r * ENVS + idx % ENVS)
    perm = torch.cat(parts)
    generator = st.mini_batch_generator

    def union_generator(num_mini_batches, num_epochs):
        yield from _with_randperm(generator(num_mini_batches, num_epochs), lambda *args, **kwargs: perm.clone())

    st.mini_batch_generator = union_generator
    if alg.discriminator is not None:
        calls = {"policy": 0, "reference": 0}

        def both(kind):
            def sample(m):
                i = calls[kind]
                calls[kind] += 1
                return torch.cat([r["samples"][kind][i] for r in recs])
            return sample

        alg.amp_replay.push(torch.zeros(1, alg.amp_replay.dim))  # not empty: the discriminator steps
        alg._walk_sums = torch.stack([r["walk_sums"] for r in recs]).sum(0)  # the union's episodes, for the gate
        alg.amp_replay.sample = both("policy")
        alg.motion_library.sample_amp_pairs = both("reference")
    loss = alg.update()
    if alg.discriminator is not None:
        assert calls["policy"] == len(recs[0]["samples"]["policy"]) > 0
    return alg, loss, advantages


@pytest.mark.parametrize("name", list(ITERATIONS))
def test_b_the_first_update_is_one_update_over_the_union_of_the_rollouts(ranks, name):
    torch.set_num_threads(1)
    recs = [r[name]["first_update"] for r in ranks]
    same(recs[0]["before"], recs[1]["before"])  # the update started from the same (broadcast) state
    assert len(recs[0]["perm"]) == STEPS * ENVS and not torch.equal(recs[0]["perm"], recs[1]["perm"])
    alg, loss, advantages = union_update(name, recs)
    # advantages normalised over both ranks: the union's, rank by rank (rank r holds envs r * ENVS ...)
    for r, rec in enumerate(recs):
        union_part = advantages[:, r * ENVS:(r + 1) * ENVS]
        assert torch.allclose(rec["advantages"], union_part, rtol=RTOL, atol=ATOL)
    assert abs(float(advantages.mean())) < 1e-5 and abs(float(advantages.std()) - 1) < 1e-4
    # every logged loss term (the ranks log their mean) and the training state after the update
    steps = round(loss["update_fraction"] * alg.num_learning_epochs * alg.num_mini_batches)
    tol = {"step_bound": 2 * loss["lr_max"] * steps}
    assert loss["update_fraction"] == recs[0]["loss"]["update_fraction"]  # the early stop alike
    rank_loss = {k: v for k, v in recs[0]["loss"].items() if k != "amp_reward"}  # a rollout statistic
    bad = close(rank_loss, loss, "loss", tol)
    bad += close(recs[0]["after"], snapshot(alg), "state", tol)
    assert not bad, "\n".join(bad)
    # the update did change the parameters (the comparison is not of two untouched copies)
    assert close(recs[0]["before"]["actor_state_dict"], recs[0]["after"]["actor_state_dict"], "", {"step_bound": 0.0})
    if name == "g1_taga":
        for key in ("con", "roi", "amp_disc", "symmetry"):
            assert key in loss, key
        assert not math.isclose(loss["lr_min"], loss["lr_max"])  # the per-mini-batch rate moved inside the update


def test_c_merged_normaliser_and_sinkhorn_equal_those_of_the_union(ranks):
    from rsl_rl.modules import EmpiricalNormalization

    from taga.algorithms.cmoe import sinkhorn_knopp

    same(ranks[0]["normalizer"], ranks[1]["normalizer"])
    gen = torch.Generator().manual_seed(0)
    data = [torch.randn(sum(rows), 3, generator=gen) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 30.0])
            for rows in NORM_ROWS]
    union = EmpiricalNormalization(3)
    for x in data:
        union.update(x)
    merged = ranks[0]["normalizer"]
    assert int(merged["count"]) == int(union.count) == sum(map(sum, NORM_ROWS))
    for key in ("_mean", "_var", "_std"):
        assert torch.allclose(merged[key], union.state_dict()[key], rtol=1e-5, atol=1e-6), key
    # and the statistics of all rows, in float64 (population variance)
    rows = torch.cat(data).double()
    assert torch.allclose(merged["_mean"].double(), rows.mean(0, keepdim=True), rtol=1e-5, atol=1e-5)
    assert torch.allclose(merged["_var"].double(), rows.var(0, unbiased=False, keepdim=True), rtol=1e-4, atol=1e-6)

    scores = torch.randn(2, sum(SINKHORN_ROWS), 6, generator=gen)
    whole = sinkhorn_knopp(scores, 20, 0.05)
    start = 0
    for r, n in enumerate(SINKHORN_ROWS):
        assert torch.allclose(ranks[r]["sinkhorn"], whole[:, start:start + n], rtol=1e-4, atol=1e-6), r
        start += n
    assert torch.allclose(whole.sum(-1), torch.ones(2, sum(SINKHORN_ROWS)), atol=1e-5)


def test_a_two_rank_resume_is_bit_exact(ranks):
    from taga.runner import rank_sidecar, resume_sidecar

    out_dir = ranks[0]["out_dir"]
    ckpt = os.path.join(out_dir, "g1_taga_split", f"model_{SPLIT - 1}.pt")
    saved = torch.load(ckpt, weights_only=True)
    part = torch.load(rank_sidecar(ckpt, 1), weights_only=True)
    assert saved["ranks"] == {"world_size": WORLD, "token": part["token"]}
    assert os.path.exists(resume_sidecar(ckpt)) and not os.path.exists(rank_sidecar(ckpt, 0))
    assert set(part) >= {"env_state", "rng_state", "logger_state", "amp_replay_state"}
    assert "episodes" in part["env_state"]
    for r in range(WORLD):
        assert ranks[r]["resumed_start"] == SPLIT
        same(ranks[r]["g1_taga"]["state"], ranks[r]["resumed"], f"rank {r}")
    # the ranks' envs are their own (the resumed rank 1 did not take rank 0's)
    commands = [ranks[r]["resumed"]["env"]["episodes"]["commands"] for r in range(WORLD)]
    assert not torch.equal(*commands)


def test_launch_settings_and_their_errors(monkeypatch):
    import train
    from taga import distributed

    for var in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE"):
        monkeypatch.delenv(var, raising=False)
    assert distributed.dist_info() == distributed.DistInfo(rank=0, local_rank=0, world_size=1, local_world_size=1)
    assert not distributed.launched_distributed()
    with pytest.raises(SystemExit, match="needs a launcher"):
        train.main(["--task", "g1_mlp", "--device", "cpu", "--distributed"])
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "5")
    with pytest.raises(ValueError, match="RANK 5 is outside"):
        distributed.dist_info()
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")  # 2 nodes x 2 processes: rank 3 is node 1's second
    assert distributed.dist_info() == distributed.DistInfo(rank=3, local_rank=1, world_size=4, local_world_size=2)
    assert distributed.launched_distributed()
    assert distributed.rank_device("cuda", 1) == "cuda:1" and distributed.rank_device("cpu", 1) == "cpu"
    with pytest.raises(ValueError, match="does not match local rank 1"):
        distributed.rank_device("cuda:0", 1)
    assert distributed.backend_for("cuda:1") == "nccl" and distributed.backend_for("cpu") == "gloo"
    assert distributed.core_share(2, cores=16) == 8 and distributed.core_share(4, cores=2) == 1
