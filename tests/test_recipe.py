"""The blind baseline's recipe pieces: per-joint action scale, gait clock, positive-reward clip, level terrain as a
plane, --set overrides, fixed commands and the flat-ground evaluation protocol."""

from __future__ import annotations

import math

import mujoco
import pytest
import torch

from taga.common import g1
from taga.envs.g1_env import G1TagaEnv
from taga.evaluation import FLAT_COLUMNS, FlatEvalCfg, evaluate_flat
from taga.tasks import apply_setting, get_task


def _env(num_envs=4, **kw):
    task = get_task("g1_mlp", **kw)
    return G1TagaEnv(task.env, num_envs=num_envs, seed=0)


def test_action_scale_by_effort_is_quarter_effort_over_stiffness():
    env = _env()
    try:
        robot = env.cfg.robot
        for j, name in enumerate(g1.JOINT_NAMES):
            assert math.isclose(float(env.action_scale[j]), 0.25 * float(env.tau_max[j]) / robot.kp(name), rel_tol=1e-5)
        # the targets the PD receives follow that scale
        a = torch.zeros(4, 29)
        a[:, 3] = 1.0  # left knee
        env.step(a)
        assert math.isclose(float(env.np_ctrl[0, 3] - env.q0[3]), float(env.action_scale[3]), rel_tol=1e-5)
    finally:
        env.close()
    paper = _env(paper=True)
    try:
        assert torch.allclose(paper.action_scale, torch.full((29,), 0.25))
        assert "gait" not in paper.get_observations().keys()
    finally:
        paper.close()


def test_gait_clock_advances_and_restarts_at_reset():
    env = _env()
    try:
        period = env.cfg.gait_period_s
        assert period > 0
        start = env.gait_phase.clone()
        assert all(float(p) in (0.0, 0.5) for p in start)  # the left or the right leg first
        for _ in range(10):
            obs, *_ = env.step(torch.zeros(4, 29))
        expect = torch.remainder(start + 10 * env.dt / period, 1.0)
        live = env.sim_steps == 10
        assert bool(live.any())
        assert torch.allclose(env.gait_phase[live], expect[live])
        phase = 2 * math.pi * torch.stack([env.gait_phase, torch.remainder(env.gait_phase + 0.5, 1.0)], dim=1)
        assert torch.allclose(obs["gait"], torch.cat([phase.sin(), phase.cos()], dim=1), atol=1e-6)
        # over many resets the two starts come about equally often (400 draws: 200 +- 3 sigma = 30)
        starts = []
        for _ in range(100):
            env._reset_envs(torch.arange(4))
            starts.append(env.gait_phase.clone())
        starts = torch.cat(starts)
        assert set(starts.tolist()) == {0.0, 0.5}
        assert abs(int((starts == 0.5).sum()) - 200) < 30
        env.cfg.gait_mirror_start = False
        env._reset_envs(torch.tensor([0]))
        assert float(env.gait_phase[0]) == 0.0
    finally:
        env.close()


def test_gait_period_from_reference_steps_at_the_style_references_cadence():
    from taga.algorithms.reference_motion import HUMAN_LEG_LENGTH, ROBOT_LEG_LENGTH, gait_params

    task = get_task("g1_mlp")
    task.env.gait_period_from_reference = True
    task.env.gait_period_max_s = 1.1
    env = G1TagaEnv(task.env, num_envs=4, seed=0)
    try:
        speeds = [0.0, 0.8, 1.0, 2.0]
        env.set_commands(torch.tensor([[v, 0.0, 0.0] for v in speeds]))
        r = math.sqrt(HUMAN_LEG_LENGTH / ROBOT_LEG_LENGTH)
        # two steps at the Froude-scaled human cadence 59 + 39 v steps/min, clamped to [0.8, 1.1] s
        expect = [min(max(2.0 / (r * (59.0 + 39.0 * v * r) / 60.0), 0.8), 1.1) for v in speeds]
        assert expect[0] == 1.1 and expect[3] == 0.8 and 0.8 < expect[1] < 1.1 and expect[2] < expect[1]
        assert torch.allclose(env.gait_period(), torch.tensor(expect), atol=1e-6)
        # the same period as the reference walk's: two steps of gait_params' length at its speed
        assert math.isclose(expect[1], 2.0 * gait_params(0.8).step_length / 0.8, rel_tol=1e-6)
        start = env.gait_phase.clone()
        env.step(torch.zeros(4, 29))
        assert torch.allclose(env.gait_phase, torch.remainder(start + env.dt / torch.tensor(expect), 1.0), atol=1e-6)
    finally:
        env.close()
    task.env.gait_period_max_s = 0.5  # shorter than gait_period_s (0.8): no period fits
    with pytest.raises(ValueError, match="gait_period_max_s"):
        G1TagaEnv(task.env, num_envs=1, seed=0)


def test_only_positive_rewards_clips_the_step_reward():
    task = get_task("g1_mlp")
    task.env.reward_weights = {"alive": 1.0, "action_rate": -100.0}
    env = G1TagaEnv(task.env, num_envs=4, seed=0)
    try:
        _, rew, *_ = env.step(torch.ones(4, 29) * 3.0)  # a large action change: the summed reward is negative ...
        assert torch.equal(rew, torch.zeros(4))  # ... and clipped at 0
        env.cfg.only_positive_rewards = False
        _, rew, *_ = env.step(-torch.ones(4, 29) * 3.0)
        assert bool((rew < 0).all())
    finally:
        env.close()


def test_level_terrain_collides_as_a_plane_and_others_as_hfields():
    env = _env()
    try:
        types = set(env.model.geom_type[env.model.geom_contype == 1].tolist())
        assert types == {int(mujoco.mjtGeom.mjGEOM_PLANE)} and env.model.nhfield == 0
        # the robot stands on it: feet in contact at the keyframe height after a few steps
        for _ in range(5):
            env.step(torch.zeros(4, 29))
        assert bool(env._state.foot_contact.all())
    finally:
        env.close()
    grid = get_task("g1_mlp")
    grid.env.terrain.kind, grid.env.terrain.num_rows, grid.env.terrain.num_cols = "grid", 2, 4
    env = G1TagaEnv(grid.env, num_envs=2, seed=0)
    try:
        assert env.model.nhfield > 0
    finally:
        env.close()


def test_taga_recipe_adds_the_papers_forward_progress_penalty_and_stronger_gait_terms():
    from taga.envs.mdp.rewards import REWARD_TABLE
    from taga.tasks import G1_MLP_REWARD_WEIGHTS, G1_TAGA_GAIT_WEIGHTS

    taga, mlp = get_task("g1_taga"), get_task("g1_mlp")
    assert taga.env.reward_weights == {**G1_MLP_REWARD_WEIGHTS, "forward_progress": -0.5, **G1_TAGA_GAIT_WEIGHTS}
    for term in ("swing_clearance", "gait_contact"):  # the baseline keeps its own gait weights
        assert mlp.env.reward_weights[term] == G1_MLP_REWARD_WEIGHTS[term] < G1_TAGA_GAIT_WEIGHTS[term]
    assert taga.env.reward_weights["forward_progress"] == REWARD_TABLE["forward_progress"].stage1  # the paper's weight
    # g1_taga's swing clearance is measured at the lowest sole corner, the baseline's at the sole site
    assert taga.env.rewards.clearance_at_lowest_point and not mlp.env.rewards.clearance_at_lowest_point
    assert "forward_progress" not in mlp.env.reward_weights


def test_set_overrides_reach_every_section_and_reject_unknown_names():
    task = get_task("g1_mlp")
    apply_setting(task, "env.rewards.sigma_v=0.25")
    apply_setting(task, "reward.alive=0.5")
    apply_setting(task, "alg.num_mini_batches=8")
    apply_setting(task, "actor.distribution_cfg.init_std=0.7")
    apply_setting(task, "train.num_steps_per_env=48")
    assert task.env.rewards.sigma_v == 0.25 and task.env.reward_weights["alive"] == 0.5
    assert task.train["algorithm"]["num_mini_batches"] == 8
    assert task.train["actor"]["distribution_cfg"]["init_std"] == 0.7 and task.train["num_steps_per_env"] == 48
    for bad in ("env.rewards.nope=1", "reward.nope=1", "alg.nope=1", "nope.x=1", "alive=1"):
        with pytest.raises((KeyError, ValueError)):
            apply_setting(task, bad)


def test_set_commands_rebuilds_the_observation_and_refuses_after_a_step():
    env = _env()
    try:
        cmds = torch.tensor([[0.5, 0.0, 0.2], [0.0, 0.0, 0.0], [1.0, 0.1, -0.3], [0.25, 0.0, 0.0]])
        env.set_commands(cmds)
        frames = env.get_observations()["proprio"].view(4, 5, -1)
        from taga.common import layout

        assert torch.equal(frames[:, :, layout.COMMAND], cmds.unsqueeze(1).expand(4, 5, 3))
        env.step(torch.zeros(4, 29))
        with pytest.raises(RuntimeError):
            env.set_commands(cmds)
    finally:
        env.close()


def test_flat_evaluation_measures_a_falling_policy_as_failing():
    """Zero actions: the robot falls within ~1 s (DESIGN.md), so no episode survives and no error is measured
    after the 2 s settling time; the table has one row per command plus 'all'."""
    task = get_task("g1_mlp")
    cfg = FlatEvalCfg(vx=(0.0, 0.5), yaw=(0.0,), trials=2, episode_s=3.0)
    rows = evaluate_flat(task, lambda obs: torch.zeros(obs.batch_size[0], 29), cfg)
    assert [r["vx_cmd"] for r in rows] == [0.0, 0.5, "all"]
    assert all(set(r) == set(FLAT_COLUMNS) for r in rows)
    assert all(r["survival"] == 0.0 for r in rows)
    assert all(r["double_frac"] > 0.5 for r in rows)  # it stands on both feet until it tips over
    assert all(r["reward_per_s"] > 0 for r in rows)  # the recipe's step reward is clipped at 0 and pays alive


def test_gait_prior_bends_the_swing_leg_and_leaves_the_stance_leg():
    env = _env(num_envs=3)
    try:
        A, stance = env.cfg.gait_swing_amplitude, env.cfg.rewards.stance_fraction
        assert A > 0
        # left in mid-swing, left in stance (right then in mid-swing... of its own phase), left at swing start
        mid = stance + 0.5 * (1 - stance)
        env.gait_phase = torch.tensor([mid, mid - 0.5, stance])
        prior = env._gait_prior()
        hip, knee, ankle = 0, 3, 4
        torch.testing.assert_close(prior[0, [hip, knee, ankle]], torch.tensor([-A, 2 * A, -A]))
        assert torch.equal(prior[0, 6:12], torch.zeros(6))  # the right leg is in stance at that phase
        torch.testing.assert_close(prior[1, [6, 9, 10]], torch.tensor([-A, 2 * A, -A]))  # ... and here in mid-swing
        assert torch.equal(prior[1, :6], torch.zeros(6))
        assert prior[2].abs().max() < 1e-6  # swing starts from zero offset
        assert torch.equal(prior[:, 12:], torch.zeros(3, 17))  # waist and arms untouched
        # the targets the PD receives carry it
        env.gait_phase = torch.full((3,), mid)
        env.step(torch.zeros(3, 29))
        assert abs(float(env.np_ctrl[0, knee] - env.q0[knee]) - 2 * A) < 1e-5
    finally:
        env.close()
