"""The rollout data path: what the env hands to rsl-rl is what the policy acted on.

rsl-rl keeps references to the observations, rewards, dones and extras the env returns (``PPO.act`` stores
``transition.observations = obs`` and copies it into the rollout storage only after the next ``env.step``), so
an env that writes into a tensor it returned corrupts the stored transition. These tests run rollouts with
many resets (short episodes and large random actions) for every task and variant and check

* every returned tensor is bit-for-bit unchanged after all later steps (the env never mutates what it gave);
* inside the real training loop, each stored observation equals the one its action was sampled from, so the
  KL between the stored action distribution and a recompute on the stored observations is exactly 0 before
  the first gradient step.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from taga.envs.g1_env import G1TagaEnv
from taga.runner import TagaRunner
from taga.tasks import get_task

VARIANTS = [("g1_mlp", {}), ("g1_taga", {"variant": "taga"}), ("g1_taga", {"variant": "fullscan"}),
            ("g1_taga", {"variant": "inactive_gaze"}), ("g1_taga", {"variant": "hs_only"}),
            ("g1_taga", {"variant": "taga", "amp": False})]


def _task(name: str, kwargs: dict, stage: int = 1):
    task = get_task(name, stage=stage, **kwargs)
    task.env.terminations.episode_length_s = 0.2  # 10 policy steps: every env times out several times
    task.env.terrain.num_rows, task.env.terrain.num_cols = 2, 4
    return task


def _tensors(x, prefix=""):
    """(name, tensor) of every tensor inside a TensorDict / dict / tensor."""
    if isinstance(x, torch.Tensor):
        yield prefix, x
    elif isinstance(x, (TensorDict, dict)):
        for k in x.keys():
            yield from _tensors(x[k], f"{prefix}/{k}")


def _returned_tensors_stay_unchanged(env: G1TagaEnv, steps: int, gen: torch.Generator) -> int:
    handed = [(name, t, t.clone()) for name, t in _tensors(env.get_observations(), "obs0")]
    resets = 0
    for i in range(steps):
        a = torch.randn(env.num_envs, env.num_actions, generator=gen) * 2.0
        obs, rew, dones, extras = env.step(a)
        resets += int(dones.sum())
        for name, t in [*_tensors(obs, "obs"), ("rew", rew), ("dones", dones), *_tensors(extras, "extras")]:
            handed.append((f"{name}@{i}", t, t.clone()))
        for name, t, snap in handed:
            assert torch.equal(t, snap), f"the env wrote into {name} after returning it (step {i})"
    return resets


@pytest.mark.parametrize("name,kwargs", VARIANTS, ids=lambda v: v if isinstance(v, str) else "-".join(map(str, v.values())))
def test_env_never_writes_into_returned_tensors(name, kwargs):
    task = _task(name, kwargs)
    env = G1TagaEnv(task.env, num_envs=6, seed=3)
    try:
        resets = _returned_tensors_stay_unchanged(env, 30, torch.Generator().manual_seed(0))
    finally:
        env.close()
    assert resets >= 6 * 2  # the rollout really crossed resets


def test_stage2_env_never_writes_into_returned_tensors():
    task = _task("g1_taga", {"variant": "taga"}, stage=2)
    task.env.domain_rand.push_interval_s = (0.04, 0.1)  # pushes inside the short episodes
    env = G1TagaEnv(task.env, num_envs=4, seed=5)
    try:
        assert _returned_tensors_stay_unchanged(env, 25, torch.Generator().manual_seed(1)) > 0
    finally:
        env.close()


@pytest.mark.parametrize("name,kwargs", [VARIANTS[0], VARIANTS[1]], ids=["g1_mlp", "g1_taga"])
def test_stored_rollout_is_what_the_policy_acted_on(name, kwargs):
    """In the real training loop: the stored observations equal those the actions were sampled from, and the
    KL of the stored action distributions against a recompute on the stored observations is 0 (not just small)."""
    task = _task(name, kwargs)
    task.train["num_steps_per_env"] = 16
    task.env.commands.standing_fraction = 0.0
    env = G1TagaEnv(task.env, num_envs=4, seed=1)
    runner = TagaRunner(env, task.train, log_dir=None, device="cpu", meta={"task": name})
    alg = runner.alg
    seen, dones_seen = [], []
    act, step = alg.act, env.step

    def recording_act(obs):
        seen.append(obs.clone())  # what the policy sees at the moment it acts
        return act(obs)

    def recording_step(actions):
        out = step(actions * 4.0)  # large actions: falls and resets inside the rollout
        dones_seen.append(out[2].clone())
        return out

    checked = {}

    def checking_update():
        st = alg.storage
        for t, obs in enumerate(seen):
            for k in alg.actor.obs_groups:
                assert torch.equal(st.observations[t][k], obs[k]), f"stored {k} of step {t} differs from the acted-on one"
        with torch.no_grad():
            obs = st.observations.flatten(0, 1)
            alg.actor(obs, stochastic_output=True)
            new = alg.actor.output_distribution_params
            old = tuple(p.flatten(0, 1) for p in st.distribution_params)
            kl = alg.actor.get_kl_divergence(old, new)
        checked["kl_max"] = float(kl.abs().max())
        checked["resets"] = int(torch.stack(dones_seen).sum())
        st.clear()
        return {"value": 0.0, "surrogate": 0.0, "entropy": 0.0}

    alg.act, env.step, alg.update = recording_act, recording_step, checking_update
    try:
        runner.learn(num_learning_iterations=1, init_at_random_ep_len=True)
    finally:
        env.close()
    assert checked["resets"] >= 4
    assert checked["kl_max"] == 0.0


# ---- the three smaller faults of the data path ---------------------------------------------------------------

def test_reward_is_scored_on_the_observed_command(monkeypatch):
    """Heading control changes the yaw command every step; the step's reward must use the command the policy
    observed when it acted (the last frame of the previous proprio observation), not the next one."""
    import dataclasses

    import taga.envs.mdp.rewards as rewards
    from taga.common import layout

    scored = []
    term = rewards.REWARD_TABLE["track_yaw_vel"]

    def recording_term(s, p):
        scored.append(s.command.clone())  # the command as the reward term reads it
        return term.func(s, p)

    table = {**rewards.REWARD_TABLE, "track_yaw_vel": dataclasses.replace(term, func=recording_term)}
    monkeypatch.setattr(rewards, "REWARD_TABLE", table)  # term_function reads it when the env is built
    task = _task("g1_mlp", {})
    task.env.terrain.kind = "grid"  # heading control acts on terrain tiles
    task.env.terminations.episode_length_s = 20.0
    env = G1TagaEnv(task.env, num_envs=8, seed=2)
    obs = env.get_observations()
    try:
        diffs = []
        for _ in range(5):
            observed = obs["proprio"].view(env.num_envs, layout.HISTORY, layout.FRAME)[:, -1, layout.COMMAND].clone()
            obs, *_ = env.step(torch.zeros(env.num_envs, env.num_actions))
            assert torch.equal(scored[-1], observed)
            diffs.append((obs["proprio"].view(env.num_envs, layout.HISTORY, layout.FRAME)[:, -1, layout.COMMAND][:, 2]
                          - observed[:, 2]).abs().max())
    finally:
        env.close()
    assert max(diffs) > 1e-3  # heading control did change the command between steps: the check was not vacuous


def _randomised_clock_env(kind: str):
    task = _task("g1_mlp", {})
    task.env.terrain.kind = kind
    task.env.terminations.episode_length_s = 20.0
    env = G1TagaEnv(task.env, num_envs=16, seed=4)
    # what rsl-rl's learn(init_at_random_ep_len=True) does at every start, resume and stage change
    env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
    return env


def test_curriculum_ignores_the_randomised_episode_clock():
    """A perfect tracker (walked = commanded distance of its real episode) is never demoted, whatever
    episode_length_buf rsl-rl drew."""
    env = _randomised_clock_env("grid")
    try:
        ids = torch.arange(env.num_envs)
        env.levels[:] = 1
        env.sim_steps[:] = 100
        heading = env.target_heading
        dist = env.commands[:, :2].norm(dim=-1) * 100 * env.dt
        env._pelvis_pos = env.spawn_pos.clone()
        env._pelvis_pos[:, 0] += dist * torch.cos(heading)
        env._pelvis_pos[:, 1] += dist * torch.sin(heading)
        assert bool((env.episode_length_buf > 150).any())  # the clock really was randomised away from 100
        env._curriculum(ids)
        assert bool((env.levels >= 1).all())
    finally:
        env.close()


def test_episode_reward_logs_use_the_real_episode_length():
    """Episode_Reward/alive is the per-second mean of weight * dt per step: exactly the weight, 3.0."""
    env = _randomised_clock_env("flat")
    try:
        logged = []
        for _ in range(80):
            _, _, dones, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
            if dones.any():
                logged.append(float(extras["log"]["Episode_Reward/alive"]))
    finally:
        env.close()
    assert logged, "no episode ended"
    assert max(abs(v - env.weights["alive"]) for v in logged) < 1e-4


def test_unstable_envs_earn_no_style_reward_and_stay_out_of_the_replay():
    task = _task("g1_taga", {"variant": "hs_only"})
    env = G1TagaEnv(task.env, num_envs=4, seed=0)
    try:
        runner = TagaRunner(env, task.train, log_dir=None, device="cpu", meta={"task": "g1_taga"})
        alg = runner.alg
        alg.amp_gate = 1.0  # the walk gate open (it starts closed: AmpCfg.walk_gate)
        with torch.inference_mode():
            obs = env.get_observations()
            alg.act(obs)
            obs, rew, dones, extras = env.step(torch.zeros(4, 29))
            unstable = torch.tensor([True, False, False, False])
            extras = {**extras, "unstable": unstable, "time_outs": torch.zeros(4, dtype=torch.bool)}
            rew = torch.where(unstable, torch.zeros_like(rew), rew)
            before = alg.amp_replay.size
            alg.process_env_step(obs, rew, torch.zeros(4), extras)
        assert alg.amp_replay.size - before == 3
        stored = alg.storage.rewards[0].view(-1)
        assert stored[0] == 0.0 and bool((stored[1:] > rew[1:]).all())  # the stable envs did get eta r_AMP > 0
    finally:
        env.close()
