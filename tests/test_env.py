"""The G1 model and the batched env: shapes, frames, resets, failure containment, the VecEnv contract."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

from taga.common import g1, layout
from taga.common.amp import AMP_DIM
from taga.envs import make_env
from taga.envs.robot import G1RobotCfg, build_g1_spec, find_g1_urdf


@pytest.fixture(scope="module")
def model():
    spec = build_g1_spec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10, 10, 0.1], contype=1, conaffinity=2)
    return spec.compile()


@pytest.fixture(scope="module")
def env():
    # g1_mlp reads neither the AMP descriptor nor the scan: both on for these tests
    return make_env("g1_mlp", 4, seed=1, observations__amp=True, observations__height_scan=True)


def test_urdf_comes_from_the_installed_distribution():
    path = find_g1_urdf()
    assert path.endswith("g1_29dof_rev_1_0.urdf") and "example-robot-data" in path


def _with_probe(cfg: G1RobotCfg) -> tuple[mujoco.MjModel, mujoco.MjData, int]:
    """The G1 at its keyframe plus a 5 mm probe sphere on a mocap body (terrain collision bits)."""
    spec = build_g1_spec(cfg)
    body = spec.worldbody.add_body(name="probe", mocap=True)
    body.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005, 0, 0], contype=1, conaffinity=2)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")


def test_sole_capsules_join_the_urdf_spheres_and_hold_an_edge_under_the_midsole():
    ms, ds, _ = _with_probe(G1RobotCfg(sole_capsules=False))
    mc, dc, probe = _with_probe(G1RobotCfg())
    foot = mujoco.mj_name2id(mc, mujoco.mjtObj.mjOBJ_BODY, "left_ankle_roll_link")
    spheres = [g for g in range(ms.ngeom) if ms.geom_bodyid[g] == foot and ms.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    capsules = [g for g in range(mc.ngeom) if mc.geom_bodyid[g] == foot and mc.geom_contype[g]]
    assert len(spheres) == 4 and len(capsules) == 2
    assert all(mc.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in capsules)
    assert mc.geom_size[capsules, 0] == pytest.approx(ms.geom_size[spheres, 0][:2])  # the spheres' radius
    ends = []
    for g in capsules:  # each capsule's segment ends, world frame: the heel and the toe sphere of its side
        axis = dc.geom_xmat[g].reshape(3, 3)[:, 2] * mc.geom_size[g, 1]
        ends += [dc.geom_xpos[g] - axis, dc.geom_xpos[g] + axis]
    centres = ds.geom_xpos[spheres]
    assert max(np.linalg.norm(centres - e, axis=1).min() for e in ends) < 1e-6
    # a probe touching the sole from below midway between heel and toe: the capsules hold it, the spheres do not
    mid = dc.geom_xpos[capsules[0]] - [0.0, 0.0, 2 * mc.geom_size[capsules[0], 0]]
    dist = {}
    for m, d, gs in ((mc, dc, capsules), (ms, ds, spheres)):
        d.mocap_pos[0] = mid
        mujoco.mj_forward(m, d)
        dist[len(gs)] = min(mujoco.mj_geomDistance(m, d, probe, g, 1.0, None) for g in gs)
    assert abs(dist[2]) < 1e-3 and dist[4] > 0.05


def test_model_has_the_g1_layout(model):
    assert model.nu == 29 and model.nq == 36 and model.nv == 35
    assert model.opt.timestep == 0.005
    assert model.body_mass.sum() == pytest.approx(33.34, abs=0.01)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu)]
    assert tuple(names) == g1.JOINT_NAMES
    cfg = G1RobotCfg()
    knee = names.index("left_knee_joint")
    assert model.actuator_gainprm[knee, 0] == pytest.approx(cfg.armature["left_knee_joint"] * (2 * math.pi * 10) ** 2)
    assert model.actuator_biasprm[knee, 2] == pytest.approx(-cfg.kd("left_knee_joint"))
    assert model.actuator_forcerange[knee].tolist() == [-139.0, 139.0]  # URDF effort limit


def test_camera_looks_forward_and_down(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_forward(model, d)
    look = -d.cam_xmat[0].reshape(3, 3)[:, 2]
    pitch = math.atan2(-look[2], look[0])
    assert look[0] > 0 and look[2] < 0
    assert pitch == pytest.approx(0.8308, abs=1e-3)
    assert d.cam_xpos[0][2] > 1.1  # on the torso, above the pelvis


def test_robot_collides_with_terrain_only(model):
    robot = model.geom_contype == 2
    assert robot.sum() == model.ngeom - 1
    assert (model.geom_conaffinity[robot] == 1).all()  # robot-robot: (2 & 1) == 0, no self collision


def test_pd_holds_the_standing_pose_briefly(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    for _ in range(40):  # 0.2 s
        mujoco.mj_step(model, d)
    q = d.qpos[7:]
    # Soft armature-based gains: the knees sag ~0.16 rad under the body weight, no joint runs away.
    assert np.abs(q - g1.default_joint_pos().numpy()).max() < 0.25
    assert d.qpos[2] > 0.7


def test_observation_groups_and_spaces(env):
    obs = env.get_observations()
    B = env.num_envs
    assert obs["proprio"].shape == (B, layout.PROPRIO_DIM)
    assert obs["height_scan"].shape == (B, *layout.SCAN_SHAPE)
    assert obs["privileged"].shape == (B, layout.PRIV_DIM)
    assert obs["amp"].shape == (B, AMP_DIM)
    assert "depth" not in obs.keys()  # g1_mlp runs without the camera
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert env.observation_space["proprio"].shape == (480,)
    assert env.action_space.shape == (29,)
    # At reset all five history frames equal the current frame.
    hist = obs["proprio"].view(B, layout.HISTORY, layout.FRAME)
    assert torch.allclose(hist[:, 0], hist[:, -1])


def test_step_contract(env):
    a = torch.zeros(env.num_envs, 29)
    obs, rew, dones, extras = env.step(a)
    assert rew.shape == (env.num_envs,) and dones.shape == (env.num_envs,)
    assert extras["time_outs"].dtype == torch.bool
    assert extras["terminal_amp"].shape == (env.num_envs, AMP_DIM)
    assert torch.isfinite(rew).all()
    frame = obs["proprio"].view(env.num_envs, layout.HISTORY, layout.FRAME)[:, -1]
    # proprio frame: projected gravity near (0, 0, -1) while standing, command slice equals the env's command.
    assert torch.allclose(frame[:, layout.GRAVITY][:, 2], torch.full((env.num_envs,), -1.0), atol=0.05)
    assert torch.equal(frame[:, layout.COMMAND], env.commands)
    with pytest.raises(ValueError):
        env.step(torch.zeros(env.num_envs, 12))


def test_history_is_oldest_first(env):
    a = torch.zeros(env.num_envs, 29)
    a[:, 0] = 0.5
    obs, *_ = env.step(a)
    a2 = a.clone()
    a2[:, 0] = -0.5
    obs, *_ = env.step(a2)
    hist = obs["proprio"].view(env.num_envs, layout.HISTORY, layout.FRAME)
    prev_action = layout.PREV_ACTION.start
    assert torch.allclose(hist[:, -1, prev_action], torch.full((env.num_envs,), -0.5))
    assert torch.allclose(hist[:, -2, prev_action], torch.full((env.num_envs,), 0.5))


def test_scan_on_flat_ground_is_at_minus_pelvis_height(env):
    obs = env.get_observations()
    z = obs["height_scan"][:, 2]
    pelvis_z = torch.as_tensor(env.np_qpos[:, 2], dtype=torch.float32)
    assert torch.allclose(z, -pelvis_z.view(-1, 1, 1).expand_as(z), atol=1e-5)
    x = obs["height_scan"][0, 0]
    assert (x[1:] > x[:-1]).all()  # axis 1 runs along +x


def test_unstable_physics_is_reset_and_counted(env):
    env.episode_length_buf[:] = torch.randint(0, 900, (env.num_envs,))  # as rsl-rl's random episode start
    obs, *_ = env.step(torch.zeros(env.num_envs, 29))
    before = env.unstable_count
    assert before == 0  # a random episode clock alone is not instability
    env.np_qvel[1, :] = np.nan
    obs, rew, dones, extras = env.step(torch.zeros(env.num_envs, 29))
    assert env.unstable_count == before + 1
    assert dones[1] == 1 and not extras["time_outs"][1]
    assert rew[1] == 0
    for k in obs.keys():
        assert torch.isfinite(obs[k]).all(), k
    assert np.isfinite(env.np_qpos).all()


def test_amp_and_scan_groups_only_when_configured():
    e = make_env("g1_mlp", 2, seed=0)
    keys = set(e.get_observations().keys())
    assert not e.cfg.observations.amp and "amp" not in keys and "height_scan" not in keys
    _, _, _, extras = e.step(torch.zeros(2, 29))
    assert "terminal_amp" not in extras
    # off a level terrain the scan runs anyway (G_flat reads it)
    g = make_env("g1_mlp", 2, seed=0, terrain__kind="grid", terrain__num_rows=2, terrain__num_cols=4)
    assert "height_scan" in g.get_observations().keys()


def test_terminal_amp_is_the_state_before_reset(env):
    # Tilt env 2 far past 0.8 rad: it terminates this step; its terminal descriptor shows the tilt,
    # the new observation the fresh upright state.
    q = env.np_qpos[2, 3:7].copy()
    env.np_qpos[2, 3:7] = [math.cos(0.6), math.sin(0.6), 0.0, 0.0]  # 1.2 rad roll
    env.batch.forward([2])
    obs, _, dones, extras = env.step(torch.zeros(env.num_envs, 29))
    assert dones[2] == 1
    term_g = extras["terminal_amp"][2, 1:4]
    new_g = obs["amp"][2, 1:4]
    assert term_g[2] > -0.5  # tilted
    assert new_g[2] < -0.95  # upright again
    env.np_qpos[2, 3:7] = q


def test_unknown_task_and_override_are_rejected():
    with pytest.raises(KeyError, match="unknown task"):
        make_env("g1_nope", 2)
    with pytest.raises(KeyError, match="unknown config field"):
        make_env("g1_mlp", 2, terrain__nope=1)
    with pytest.raises(ValueError, match="unknown terrain kind"):
        make_env("g1_mlp", 2, terrain__kind="lava")


def test_gait_log_counts_touchdowns_swings_and_step_length():
    env = make_env("g1_mlp", 2, seed=0)
    dt = env.dt
    env.last_contact[:] = True
    env.air_time[:] = 0.0
    env.gait_log[:] = 0.0
    both, left_up = torch.tensor([[True, True]] * 2), torch.tensor([[False, True], [True, True]])
    for contact in [left_up] * 4 + [both]:  # env 0 lifts its left foot for 4 steps and puts it down; env 1 stands
        env._update_gait_timers(contact)
    assert env.gait_log[0].tolist() == pytest.approx([1.0, 5 * dt])  # the swing as last_air_time counts it
    assert float(env.last_air_time[0, 0]) == pytest.approx(5 * dt)
    assert env.gait_log[1].tolist() == [0.0, 0.0]
    env.np_qpos[0, 0] = env.spawn_pos[0, 0].item() + 0.3
    env.np_qpos[1, 0] = env.spawn_pos[1, 0].item()
    env.sim_steps[:] = 100  # 2 s episodes
    env.batch.forward()
    env._state = env._build_state(advance=False)
    log = {}
    env._log_episodes(torch.tensor([0, 1]), {}, torch.zeros(2, dtype=torch.bool), log)
    assert float(log["Gait/touchdowns_per_s"]) == pytest.approx((1 / (100 * dt) + 0.0) / 2)
    assert float(log["Gait/swing_s"]) == pytest.approx(5 * dt)
    assert float(log["Gait/step_length_m"]) == pytest.approx(0.3, abs=1e-4)  # 0.3 m walked over one touchdown
    env._reset_envs(torch.tensor([0]))
    assert env.gait_log[0].tolist() == [0.0, 0.0]


def test_a_state_without_the_gait_log_loads_with_a_note():
    env = make_env("g1_mlp", 2, seed=0)
    env.gait_log[:] = 3.0
    state = env.state_dict()
    del state["episodes"]["gait_log"]  # a checkpoint written before the gait log existed
    notes = env.load_state_dict(state)
    assert any("gait_log" in n for n in notes)
    assert env.gait_log.abs().sum() == 0


def test_curriculum_counts_progress_along_the_heading_not_a_walk_beside_the_terrain():
    env = make_env("g1_mlp", 3, seed=0, terrain__kind="grid")
    env.levels[:] = 3
    env.sim_steps[:] = 500
    env.commands[:, :2] = torch.tensor([1.0, 0.0])  # 10 m asked in 10 s
    h = env.target_heading.clone()
    # env 0 4.5 m along its tile's heading, env 1 4.5 m across it, env 2 4.5 m back
    for i, (along, across) in enumerate([(4.5, 0.0), (0.0, 4.5), (-4.5, 0.0)]):
        c, s = float(torch.cos(h[i])), float(torch.sin(h[i]))
        env.np_qpos[i, 0] = env.spawn_pos[i, 0].item() + along * c - across * s
        env.np_qpos[i, 1] = env.spawn_pos[i, 1].item() + along * s + across * c
    env.batch.forward()
    env._state = env._build_state(advance=False)
    walked, _ = env._episode_distances(torch.arange(3))
    assert walked.tolist() == pytest.approx([4.5, 0.0, 0.0], abs=1e-3)
    env._curriculum(torch.arange(3))
    assert env.levels.tolist() == [4, 2, 2]
    env.cfg.terrain.progress_along_heading = False  # legged_gym's planar rule promotes all three
    env.levels[:] = 3
    walked, _ = env._episode_distances(torch.arange(3))
    assert walked.tolist() == pytest.approx([4.5, 4.5, 4.5], abs=1e-3)


def test_heading_error_is_the_yaw_off_the_tiles_heading_and_ends_an_episode_when_asked():
    from taga.envs.mdp.terminations import off_course

    env = make_env("g1_mlp", 2, seed=0, terrain__kind="grid")
    h = env.target_heading.clone()
    for i, off in enumerate((0.3, -2.0)):
        yaw = float(h[i]) + off
        env.np_qpos[i, 3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    env.batch.forward()
    s = env._build_state(advance=False)
    assert s.heading_error.tolist() == pytest.approx([0.3, -2.0], abs=1e-4)
    assert not off_course(s, env.cfg.terminations).any()  # off by default
    env.cfg.terminations.max_heading_error = 1.0
    assert off_course(s, env.cfg.terminations).tolist() == [False, True]


def test_lane_control_commands_v_y_back_to_the_tiles_centre_line_when_asked():
    env = make_env("g1_mlp", 4, seed=0, terrain__kind="grid")
    h = env.target_heading.clone()
    # lateral offsets (left of the heading positive) 0.2, -0.4 and 1.0 m, each 2 m along; env 3 stands
    for i, (along, across) in enumerate([(2.0, 0.2), (2.0, -0.4), (2.0, 1.0), (2.0, 0.2)]):
        c, s = float(torch.cos(h[i])), float(torch.sin(h[i]))
        env.np_qpos[i, 0] = env.spawn_pos[i, 0].item() + along * c - across * s
        env.np_qpos[i, 1] = env.spawn_pos[i, 1].item() + along * s + across * c
    env.batch.forward()
    env._state = env._build_state(advance=False)
    assert env._lane_offset().tolist() == pytest.approx([0.2, -0.4, 1.0, 0.2], abs=1e-4)
    sampled = torch.tensor([[0.5, 0.25, 0.1], [0.5, -0.1, 0.1], [0.5, 0.0, 0.1], [0.0, 0.0, 0.0]])
    env.commands = sampled.clone()
    env._standing = torch.tensor([False, False, False, True])
    env.cfg.commands.heading_control = False
    env._update_commands()  # off by default: the sampled v_y stays
    assert torch.equal(env.commands, sampled)
    env.cfg.commands.lane_gain = 0.5
    env._update_commands()
    # -0.5 x offset, clamped to +-lane_max_vy (0.3); the standing env keeps 0; v_x and the yaw rate untouched
    assert env.commands[:, 1].tolist() == pytest.approx([-0.1, 0.2, -0.3, 0.0], abs=1e-4)
    assert torch.equal(env.commands[:, [0, 2]], sampled[:, [0, 2]])
    env.cfg.commands.lin_vel_y = (0.0, 0.0)  # as in the evaluation protocols: no sampled v_y, lane control still acts
    env.cfg.commands.lane_max_vy = 0.15
    env._update_commands()
    assert env.commands[:, 1].tolist() == pytest.approx([-0.1, 0.15, -0.15, 0.0], abs=1e-4)
    env.cfg.commands.lane_gain = 0.0  # v_y = 0 on terrain tiles
    env._update_commands()
    assert env.commands[:, 1].abs().max() == 0.0


def test_stall_window_compares_each_windows_progress_with_the_commanded_distance():
    env = make_env("g1_mlp", 4, seed=0, terrain__kind="grid")
    env.cfg.terminations.stall_window_s = 1.0  # 50 policy steps; 0.25 x 0.5 m/s x 1 s = 0.125 m required
    h = env.target_heading
    along = torch.stack([torch.cos(h), torch.sin(h)], dim=-1)
    env.commands = torch.tensor([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    env.sim_steps = torch.tensor([50, 50, 50, 49])
    xy = env.spawn_pos[:, :2] + along * torch.tensor([0.05, 0.2, 0.0, 0.0])[:, None]
    assert env._stalled(xy).tolist() == [True, False, False, False]  # short / enough / standing / mid-window
    assert env.stall_ref.tolist() == pytest.approx([0.05, 0.2, 0.0, 0.0], abs=1e-5)
    env.sim_steps = torch.tensor([100, 100, 100, 99])
    xy = env.spawn_pos[:, :2] + along * torch.tensor([0.15, 0.3, 0.0, 0.0])[:, None]
    assert env._stalled(xy).tolist() == [True, True, False, False]  # this window: 0.10 and 0.10 m of 0.125
    env.cfg.terminations.stall_window_s = None
    assert env._stalled(xy) is None


def test_a_robot_standing_under_a_forward_command_ends_as_stalled_when_asked():
    env = make_env("g1_mlp", 2, seed=0, terrain__kind="grid")
    env.cfg.terminations.stall_window_s = 0.2  # 10 policy steps
    env.set_commands(torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    zero = torch.zeros(2, env.num_actions)
    for _ in range(9):
        assert not env.step(zero)[2].any()
    _, _, dones, extras = env.step(zero)
    assert dones.tolist() == [1, 0] and not extras["time_outs"].any()  # a failure, not bootstrapped
    assert env.sim_steps.tolist() == [0, 10] and env.stall_ref[0] == 0.0  # env 0 reset, a new window
    assert float(env.stall_ref[1]) == pytest.approx(float(env._progress(env._pelvis_pos[:, :2])[1]), abs=1e-6)


def test_curriculum_promotes_walkers_and_demotes_stragglers():
    env = make_env("g1_mlp", 2, seed=0, terrain__kind="grid")
    assert env.terrain.curriculum and env.terrain.num_rows == 10
    env.levels[:] = torch.tensor([3, 3])
    env.np_qpos[0, 0] = env.spawn_pos[0, 0].item() + 4.5  # walked 4.5 m > half of the 8 m tile
    env.np_qpos[1, 0] = env.spawn_pos[1, 0].item() + 0.5  # walked 0.5 m ...
    env.commands[1, :2] = torch.tensor([1.0, 0.0])  # ... of the 10 m asked in 10 s
    env.sim_steps[:] = 500  # the real episode clock (episode_length_buf may be randomised by rsl-rl)
    env.batch.forward()
    env._state = env._build_state(advance=False)
    log = {}
    env._log_episodes(torch.tensor([0, 1]), {}, torch.zeros(2, dtype=torch.bool), log)
    # the distances the rule compares are logged: walked (4.5 + 0.5) / 2 m; commanded (|c0| 10 s + 10 m) / 2
    assert abs(float(log["Episode_Distance/walked_m"]) - 2.5) < 1e-4
    expected = (float(env.commands[0, :2].norm()) * 10.0 + 10.0) / 2
    assert abs(float(log["Episode_Distance/commanded_m"]) - expected) < 1e-4
    env._curriculum(torch.tensor([0, 1]))
    assert env.levels.tolist() == [4, 2]
    # spawn follows the level: the reset puts each env on a tile of its new row
    env._reset_envs(torch.tensor([0, 1]))
    spawn, _, _ = env.terrain_t.tile_info(env.levels, env.cols)
    assert torch.allclose(env.spawn_pos, spawn)


def test_curriculum_logs_each_terrain_types_mean_level():
    env = make_env("g1_mlp", 6, seed=0, terrain__kind="grid")
    names = env.terrain.map.type_names
    col_type = env.terrain.map.tile_type[0]
    first = [int(np.flatnonzero(col_type == t)[0]) for t in np.unique(col_type)[:3]]  # first column of 3 types
    env.cols[:] = torch.tensor([first[0], first[0], first[1], first[1], first[2], first[2]])
    env.levels[:] = torch.tensor([0, 2, 5, 6, 1, 3])
    log = {}
    ids = torch.arange(6)
    env._log_episodes(ids, {}, torch.zeros(6, dtype=torch.bool), log)
    types = env._col_type[env.cols]
    assert len({int(t) for t in types}) == 3
    for t in set(types.tolist()):
        expected = env.levels[types == t].float().mean()
        assert torch.isclose(log[f"Curriculum/level_{names[t]}"], expected)
    assert sum(k.startswith("Curriculum/level_") and not k.endswith("_fraction") for k in log) == 3


def test_stage2_env_randomises_and_steps():
    """Stage 2 turns on the randomiser and the observation noise (their effects: tests/test_randomization.py)."""
    env = make_env("g1_mlp", 4, seed=0, stage=2)
    assert env.cfg.domain_rand.enabled and env.cfg.observations.noise
    assert env.dr is not None and env.obs_noise is not None and env.dr.friction.std() > 0
    obs, rew, *_ = env.step(torch.zeros(4, 29))
    assert torch.isfinite(rew).all() and torch.isfinite(obs["proprio"]).all()


def test_depth_frames_from_the_worker_thread_match_a_direct_render():
    """Frames rendered on the worker during the step equal a render at the poses the step ends with."""
    env = make_env("g1_taga", 3, seed=2)
    assert env.depth_cam.cfg.surface_samples_per_cell == 2  # the camera sees the physics hfield
    period = env.depth_period
    assert ((env.depth_clock >= 0) & (env.depth_clock < period)).all() and env.depth_clock.std() > 0
    for _ in range(3):
        env.depth_clock[:] = period  # every camera due this step
        obs, *_ = env.step(torch.zeros(3, 29))
        direct = env.depth_cam.render(env.np_cam_pos[:, 0], env.np_cam_mat[:, 0].reshape(-1, 3, 3))
        assert torch.equal(obs["depth"], torch.from_numpy(direct))
    # no camera due: the frames are held (except for an env that reset, which gets a fresh frame)
    held = obs["depth"].clone()
    env.depth_clock[:] = 0.0
    obs, _, dones, _ = env.step(torch.zeros(3, 29))
    kept = dones == 0
    assert kept.any() and torch.equal(obs["depth"][kept], held[kept])


def test_reset_by_state_row_equals_batch_reset():
    """_reset_envs writes the keyframe's integration state row instead of calling batch.reset: the reset envs'
    derived fields, observation and the trajectory that follows are the same bit for bit."""
    env = make_env("g1_mlp", 3, seed=4)
    gen = torch.Generator().manual_seed(0)
    for _ in range(15):  # knock the robots about: contacts, velocities, warm-start all non-trivial
        env.step(0.5 * torch.randn(3, 29, generator=gen))
    ids = torch.tensor([0, 2])
    saved = env.batch.state.copy()
    rng_state = env.rng.get_state()
    runs = []
    for use_batch_reset in (False, True):
        env.batch.state[:] = saved
        env.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        env.rng.set_state(rng_state)
        if use_batch_reset:  # the reference: MuJoCo's own keyframe reset in place of the row write
            real_write = env.sim._key_state.copy()
            env.batch.reset(ids.numpy(), keyframe=0, stage=mujoco.mjtStage.mjSTAGE_NONE)
            env.sim._key_state = env.batch.state[ids.numpy()].copy()  # the row write then rewrites the same values
        env._reset_envs(ids)
        if use_batch_reset:
            env.sim._key_state = real_write
        s = env._build_state(advance=False, reset_ids=ids)
        derived = [env.np_xpos[ids.numpy()].copy(), env.np_cam_pos[ids.numpy()].copy(), s.foot_force[ids].clone()]
        for _ in range(20):
            env.batch.step(nstep=4, stage=mujoco.mjtStage.mjSTAGE_VEL)
        runs.append((derived, env.batch.state.copy()))
    (d_row, end_row), (d_ref, end_ref) = runs
    assert np.array_equal(d_row[0], d_ref[0]) and np.array_equal(d_row[1], d_ref[1])
    assert torch.equal(d_row[2], d_ref[2]) and (d_row[2] == 0).all()  # no contact force computed yet
    assert np.array_equal(end_row, end_ref)


def test_foot_edge_reads_the_soles_support_only_when_weighted():
    from taga.tasks import apply_setting, get_task
    from taga.envs.g1_env import G1TagaEnv

    plain = make_env("g1_mlp", 2, seed=0, terrain__kind="flat")
    assert plain._state.foot_support is None  # not weighted: not computed
    task = get_task("g1_mlp")
    apply_setting(task, "reward.foot_edge=-1.0")
    task.env.terrain.kind = "grid"
    env = G1TagaEnv(task.env, num_envs=2, seed=0)
    s = env._state
    assert s.foot_support.shape == (2, 2)
    # on the spawn pads, 3 mm above the ground: both soles whole over it
    assert torch.equal(s.foot_support, torch.ones(2, 2))
    env.step(torch.zeros(2, 29))
    assert torch.equal(env._state.foot_support, torch.ones(2, 2))
    # a trench dug from the cell after env 0's left site on (+x), the soles turned to heading 0: the heel half of
    # that sole stays on ground, its toe hangs over the trench; the other soles are untouched
    site = env._state.foot_pos.clone()
    env.terrain_t.heights = env.terrain_t.heights.clone()
    ix = torch.floor((site[0, 0, :2] - env.terrain_t.origin) / env.terrain_t.cell_size).long()
    env.terrain_t.heights[ix[0] + 1:ix[0] + 10, ix[1] - 1:ix[1] + 2] = -1.5
    heading0 = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 2)
    sup = env._foot_support(site, heading0)
    assert 0.0 < float(sup[0, 0]) < 1.0 and float(sup[0, 1]) == 1.0 and torch.equal(sup[1], torch.ones(2))
    env.close()
    plain.close()


def test_a_curriculum_resumed_under_other_terrain_shares_restarts_the_envs_of_retyped_columns():
    import terrains

    old = make_env("g1_mlp", 8, seed=0, terrain__kind="grid")
    assert old.state_dict(episodes=False)["curriculum"]["column_types"] == terrains.allocate_columns(
        terrains.DEFAULT_PROPORTIONS, 20)
    # columns 11 (beams), 12, 13 (boxes -> beams), 14 (boxes), 0, 5, 12, 19
    old.cols[:] = torch.tensor([11, 12, 13, 14, 0, 5, 12, 19])
    old.levels[:] = 7
    for _ in range(3):
        old.step(torch.zeros(8, old.num_actions))
    state = old.state_dict()
    assert (state["episodes"]["episode_length_buf"] > 0).any()
    shares = dict(terrains.DEFAULT_PROPORTIONS, beams=0.15, boxes=0.05)
    new = make_env("g1_mlp", 8, seed=0, terrain__kind="grid", terrain__proportions=shares)
    retyped = torch.tensor([False, True, True, False, False, False, True, False])
    for legacy in (False, True):  # a state saved before the column types were recorded: the default shares
        s = {**state, "curriculum": dict(state["curriculum"])}
        if legacy:
            del s["curriculum"]["column_types"]
        notes = new.load_state_dict(s)
        assert any("3 envs on re-typed columns (12: boxes -> beams, 13: boxes -> beams)" in n for n in notes)
        assert any("running episodes" in n for n in notes)  # they stood on the old tiles: every env starts anew
        assert (new.episode_length_buf == 0).all()
        assert new.cols.tolist() == [11, 12, 13, 14, 0, 5, 12, 19]
        assert (new.levels[~retyped] == 7).all() and (new.levels[retyped] <= new.cfg.terrain.max_init_level).all()
    # the same shares: nothing re-typed, the episodes come back
    same = make_env("g1_mlp", 8, seed=0, terrain__kind="grid")
    notes = same.load_state_dict(state)
    assert not any("re-typed" in n for n in notes) and (same.levels == 7).all()
    assert torch.equal(same.episode_length_buf, old.episode_length_buf)
