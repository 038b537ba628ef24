"""Stage-2 randomisation (taga/envs/randomization.py): every randomisation measured acting in simulation, plus the
ranges and distributions of the samplers, the env's wiring and the refusal of impossible configs."""

from __future__ import annotations

import math

import mujoco
import mujoco.batch
import numpy as np
import pytest
import torch

from taga.common import g1
from taga.common.math import yaw_from_quat
from taga.envs import make_env
from taga.envs.config import DomainRandCfg, ObservationCfg, TerrainCfg
from taga.envs.randomization import (
    DomainRandomizer, ObservationNoise, damping_ratio_for_restitution, delay_seconds, give_geoms_priority,
    restitution_solref, robot_geom_ids, write_contact,
)
from taga.envs.robot import ROBOT_CONTYPE, SOLE_GEOM_TYPES, TERRAIN_CONTYPE, G1RobotCfg, build_g1_spec
from taga.envs.scene import build_scene_terrain
from taga.envs.sensors import height_scan

G = 9.81
NO_PUSH = (1e6, 1e6)
"""A push interval no test reaches."""


def _scene_spec(body_xml: str) -> mujoco.MjSpec:
    """The env's flat terrain (its plane geom) with one free body, under the robot's physics options."""
    rc = G1RobotCfg()
    spec = mujoco.MjSpec.from_string(f"<mujoco><worldbody>{body_xml}</worldbody></mujoco>")
    spec.option.timestep = rc.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{rc.integrator.upper()}")
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    build_scene_terrain(TerrainCfg(kind="flat")).add_to_spec(spec)
    return spec


def _robot_geom(xml_attrs: str) -> str:
    return f'contype="{ROBOT_CONTYPE}" conaffinity="{TERRAIN_CONTYPE}" condim="3" {xml_attrs}'


def _set(dr: DomainRandomizer, batch: mujoco.batch.Batch, payload=0.0, com=(0.0, 0.0, 0.0), friction=1.0,
         restitution=0.0, delay=0) -> None:
    """Give every env of ``dr`` the stated values (scalars or per-env sequences), apply them and run forward."""
    n = batch.nsim
    dr.payload_kg[:] = torch.as_tensor(payload, dtype=torch.float64).expand(n)
    dr.com_offset_m[:] = torch.as_tensor(com, dtype=torch.float64).expand(n, 3)
    dr.friction[:] = torch.as_tensor(friction, dtype=torch.float64).expand(n)
    dr.restitution[:] = torch.as_tensor(restitution, dtype=torch.float64).expand(n)
    dr.delay_substeps[:] = torch.as_tensor(delay).expand(n)
    dr.apply(np.arange(n))
    batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)


def _standing_env(n: int, **overrides):
    """Stage-2 g1_mlp envs on flat ground, all starting in the same pose, no pushes, no gait prior."""
    kw = dict(init_joint_noise=0.0, init_yaw_noise=0.0, gait_swing_amplitude=0.0, domain_rand__push_interval_s=NO_PUSH)
    kw.update(overrides)
    return make_env("g1_mlp", n, seed=0, stage=2, **kw)


# ---------------------------------------------------------------------------------------------- contact


def test_friction_decelerates_a_sliding_body_at_mu_g():
    """A plate on four sole-sized spheres, pushed into sliding and released, decelerates at mu g on the env's
    ground; without the robot geoms' priority (the old setting) mu 0.3 and 1.0 slide alike (MuJoCo's max rule)."""
    feet = "".join(f'<geom type="sphere" size="0.01" pos="{x} {y} -0.02" mass="0.05" {_robot_geom("")}/>'
                   for x in (-0.15, 0.15) for y in (-0.15, 0.15))
    spec = _scene_spec(f'<body name="sled" pos="0 0 0.03"><freejoint/><geom type="box" size=".2 .2 .02" mass="2" '
                       f'contype="0" conaffinity="0"/>{feet}</body>')
    model = spec.compile()
    geoms = robot_geom_ids(model)
    mu = np.array([0.3, 1.0])
    decel = {}
    for priority in (True, False):
        b = mujoco.batch.Batch(model, 2, persistent=True)
        if priority:
            give_geoms_priority(b, geoms)
        write_contact(b, np.arange(2), geoms, mu, np.zeros(2))
        b.reset()
        qv, xf = b.bind("qvel"), b.bind("xfrc_applied")
        b.step(nstep=20)  # settle
        xf[:, 1, 0] = 1.5 * model.body_subtreemass[1] * G  # drag it into sliding, then let go
        b.step(nstep=60)
        xf[:, 1, 0] = 0.0
        b.step(nstep=2)
        v = []
        for _ in range(60):
            b.step(nstep=1)
            v.append(qv[:, 0].copy())
        v = np.array(v)
        t = np.arange(len(v)) * model.opt.timestep
        decel[priority] = np.array([-np.polyfit(t[v[:, k] > 0.05], v[v[:, k] > 0.05, k], 1)[0] / G for k in range(2)])
    assert decel[True] == pytest.approx(mu, rel=0.05)  # measured 0.303 and 1.014
    assert decel[False][0] == pytest.approx(decel[False][1], rel=0.02)  # both at the terrain's 1.0


def _drop_restitution(e: np.ndarray, v_imp: float, phases: int = 4) -> np.ndarray:
    """Rebound / impact speed of a sphere dropped on the env's ground at ``v_imp``, restitution ``e`` written by
    write_contact; (len(e), phases): each impact at another fraction of the 5 ms step (the spread it causes)."""
    r = 0.05
    model = _scene_spec(f'<body name="ball" pos="0 0 1"><freejoint/><geom type="sphere" size="{r}" mass="1" '
                        f'{_robot_geom("")}/></body>').compile()
    dt = model.opt.timestep
    ee = np.repeat(e, phases)
    n = ee.size
    b = mujoco.batch.Batch(model, n, persistent=True)
    give_geoms_priority(b, robot_geom_ids(model))
    write_contact(b, np.arange(n), robot_geom_ids(model), np.ones(n), ee)
    b.reset()
    q, qv = b.bind("qpos"), b.bind("qvel")
    t0 = (4 + np.tile(np.arange(phases) / phases, e.size)) * dt  # free fall reaching the ground at v_imp after t0
    v_start = v_imp - G * t0
    q[:, 2] = r + v_start * t0 + 0.5 * G * t0 ** 2
    qv[:, 2] = -v_start
    b.forward()
    z, ncon = [], []
    for _ in range(int((0.2 + 2.2 * v_imp / G) / dt)):
        b.step(nstep=1)
        z.append(q[:, 2].copy())
        ncon.append(b.bind("ncon").copy())
    z, ncon = np.array(z), np.array(ncon)
    out = np.zeros(n)
    for k in range(n):  # apex of the first flight after the first contact: e = sqrt(2 g h) / v_imp
        first = np.flatnonzero(ncon[:, k] > 0)[0]
        left = np.flatnonzero(ncon[first:, k] == 0)
        if left.size:
            sep = first + left[0]
            back = np.flatnonzero(ncon[sep:, k] > 0)
            end = sep + (back[0] if back.size else len(z) - sep)
            out[k] = math.sqrt(2 * G * max(z[sep:end, k].max() - r, 0.0)) / v_imp
    return out.reshape(e.size, phases)


def test_restitution_of_a_dropped_sphere_matches_the_sampled_value():
    """The realised coefficient of restitution (rebound / impact speed, from the rebound's apex) matches e within
    0.05 on average over the impact's phase in the step (single impacts within 0.07), at 1 m/s."""
    e = np.array([0.0, 0.25, 0.5])
    got = _drop_restitution(e, 1.0)
    assert np.abs(got.mean(axis=1) - e).max() < 0.05  # measured means 0, 0.225, 0.496
    assert np.abs(got - e[:, None]).max() < 0.07
    assert got[0].max() == 0.0  # e = 0: no rebound at all
    # the old mapping (damping ratio 1 - e, averaged with the terrain's 1): e = 0.5 became ~0
    zeta_old = 1.0 - 0.5 * 0.5
    zeta = damping_ratio_for_restitution(np.array([0.5]))[0]
    assert zeta == pytest.approx(0.2155, abs=1e-3) and zeta < zeta_old


def test_restitution_keeps_the_contact_stiffness():
    """Only the damping carries e: e = 0 is MuJoCo's default contact (0.02 s, ratio 1) exactly, in direct form."""
    solref = restitution_solref(np.array([0.0, 0.5]), np.array([50.0]))
    assert solref.shape == (2, 1, 2)
    assert solref[:, 0, 0].tolist() == [-2500.0, -2500.0]
    assert solref[0, 0, 1] == pytest.approx(-100.0)  # 2 sqrt(stiffness): critical damping
    assert solref[1, 0, 1] == pytest.approx(-100.0 * 0.2155, rel=1e-3)


# ---------------------------------------------------------------------------------------------- mass and CoM


def _statue(n: int):
    """The G1 as one rigid body (the free joint only, no actuators) standing on its soles on the env's ground, with a
    DomainRandomizer over a batch of ``n``: a robot that stands still, so its contact forces are its statics."""
    spec = build_g1_spec()
    for a in list(spec.actuators):
        spec.delete(a)
    for j in list(spec.joints):
        if j.type != mujoco.mjtJoint.mjJNT_FREE:
            spec.delete(j)
    for k in list(spec.keys):
        spec.delete(k)
    build_scene_terrain(TerrainCfg(kind="flat")).add_to_spec(spec)
    model = spec.compile()
    b = mujoco.batch.Batch(model, n, persistent=True)
    dr = DomainRandomizer(DomainRandCfg(enabled=True, motor_delay_substeps=(0, 0)), model, b, torch.Generator().manual_seed(0))
    b.reset()
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    soles = np.flatnonzero(np.isin(model.geom_type, SOLE_GEOM_TYPES))
    b.bind("qpos")[:, 2] -= d.geom_xpos[soles, 2].min() - model.geom_size[soles, 0].max()  # soles on the ground
    return model, b, dr


def _contact_wrench(batch: mujoco.batch.Batch, sim: int) -> tuple[float, np.ndarray]:
    """(total normal force [N], centre of pressure xy [m]) of one sim's contacts."""
    m, d = batch.get_model(sim), batch.get_data(sim)
    f = np.zeros(6)
    fz, moment = 0.0, np.zeros(2)
    for c in range(d.ncon):
        mujoco.mj_contactForce(m, d, c, f)
        z = f[0] * d.contact[c].frame[2]
        fz += z
        moment += z * d.contact[c].pos[:2]
    return fz, moment / fz


def test_payload_adds_its_weight_to_the_contact_forces():
    """A standing robot's contact forces carry (M + payload) g: +3 kg against -1 kg is 4 g more (statics), and on the
    articulated robot under its PD (which sags) the foot sensors' 0.4 s mean grows by it within 10 %."""
    model, b, dr = _statue(2)
    _set(dr, b, payload=[-1.0, 3.0])
    b.step(nstep=80)
    (f0, _), (f1, _) = _contact_wrench(b, 0), _contact_wrench(b, 1)
    mass = model.body_mass.sum()
    assert f0 == pytest.approx((mass - 1.0) * G, rel=1e-3) and f1 == pytest.approx((mass + 3.0) * G, rel=1e-3)

    env = _standing_env(2)
    _set(env.dr, env.batch, payload=[-1.0, 3.0])
    forces = []
    for _ in range(25):
        env.step(torch.zeros(2, 29))
        forces.append(-env._state.foot_force[:, :, 2].sum(dim=1))
    forces = torch.stack(forces[5:]).mean(dim=0)
    assert float(forces[1] - forces[0]) == pytest.approx(4.0 * G, rel=0.1)  # measured 39.5 N
    env.close()


def test_com_offset_moves_the_centre_of_pressure():
    """Standing still, the centre of pressure is under the centre of mass: a torso CoM offset of +-5 cm along x
    (and along y) moves it by m_torso / M times the offset (in the torso's frame), 2.3 cm between the two."""
    model, b, dr = _statue(4)
    off = 0.05
    _set(dr, b, com=[[off, 0, 0], [-off, 0, 0], [0, off, 0], [0, -off, 0]])
    b.step(nstep=100)
    cop = np.array([_contact_wrench(b, i)[1] for i in range(4)])
    torso = dr.body
    rot = b.bind("xmat")[0, torso].reshape(3, 3)
    share = model.body_mass[torso] / model.body_mass.sum()
    expect_x = share * (rot @ np.array([2 * off, 0, 0]))[:2]
    expect_y = share * (rot @ np.array([0, 2 * off, 0]))[:2]
    assert cop[0] - cop[1] == pytest.approx(expect_x, abs=1e-3)  # measured 2.40 cm
    assert cop[2] - cop[3] == pytest.approx(expect_y, abs=1e-3)
    com = b.bind("subtree_com")[:, 1, :2]
    assert np.abs(cop - com).max() < 5e-4  # statics: the CoP is the CoM's projection (measured 0.08 mm)


# ---------------------------------------------------------------------------------------------- motor delay


def test_motor_delay_lags_the_joint_response_by_whole_physics_steps():
    """Envs with delays of 0-3 physics steps get a knee-target step: each responds exactly as a delay-free env (run
    one physics step per policy step) whose target switches k x 5 ms later, and as no other."""
    knee = g1.JOINT_NAMES.index("left_knee_joint")
    a = _standing_env(4)
    ref = _standing_env(4, decimation=1)  # one physics step per env step: switches at any physics step
    _set(a.dr, a.batch, delay=[0, 1, 2, 3])
    _set(ref.dr, ref.batch, delay=0)
    assert np.array_equal(a.np_qpos, ref.np_qpos)
    step = torch.zeros(4, 29)
    step[:, knee] = 1.0
    dec = a.cfg.decimation
    knee_a, knee_ref = [], []
    for t in range(4):
        a.step(step if t >= 1 else torch.zeros(4, 29))
        for s in range(dec):
            k = torch.arange(4)
            ref.step(torch.where((t * dec + s - dec >= k)[:, None], step, torch.zeros(4, 29)))
        knee_a.append(a.np_qpos[:, 7 + knee].copy())
        knee_ref.append(ref.np_qpos[:, 7 + knee].copy())
    knee_a, knee_ref = np.array(knee_a), np.array(knee_ref)
    assert np.abs(knee_a - knee_ref).max() < 1e-9  # measured 0: the same floats
    # and as no other: env k against the reference switched j != k steps late
    final = np.abs(knee_a[-1][:, None] - knee_ref[-1][None, :])
    assert (final[~np.eye(4, dtype=bool)] > 1e-3).all()
    assert (np.diff(knee_a[1]) < 0).all()  # 20 ms after the switch: the later the target, the less the knee moved
    for env in (a, ref):
        env.close()


def test_delay_in_seconds_reads_whole_physics_steps():
    dt = 0.005
    assert delay_seconds(np.array([0, 1, 3]), dt).tolist() == [0.0, 0.0025, 0.0125]


# ---------------------------------------------------------------------------------------------- pushes


def test_push_changes_the_base_velocity_by_the_sampled_amount():
    """Twin robots on near-frictionless ground (mu 0.02, so the feet do not brake the robot within the step); one is
    pushed: its base velocity differs from its twin's by the push's draw, within 2 %."""
    env = _standing_env(2)
    _set(env.dr, env.batch, friction=0.02)
    for _ in range(3):
        env.step(torch.zeros(2, 29))
    env.dr.push_timer_s[:] = torch.tensor([1e-9, 1e9], dtype=torch.float64)
    env.step(torch.zeros(2, 29))
    dv = env.dr.last_push[0].numpy()
    assert env.dr.push_count == 1 and np.abs(dv).max() > 0.05 and (env.dr.last_push[1] == 0).all()
    jump = (env._pelvis_lin_vel_w[0, :2] - env._pelvis_lin_vel_w[1, :2]).numpy()
    assert np.abs(jump - dv).max() < 0.02 * np.abs(dv).max() + 1e-3  # measured within 0.8 %
    lo, hi = env.cfg.domain_rand.push_interval_s
    assert lo <= float(env.dr.push_timer_s[0]) <= hi  # the next push is scheduled
    env.close()


# ---------------------------------------------------------------------------------------------- scan drift


def _lookup(env, drift_xy: np.ndarray) -> torch.Tensor:
    """The env's clean scan z at its current poses with the given x, y drift."""
    hm = env.terrain.heightmap
    out = np.zeros((env.num_envs, 3, 21, 21), np.float32)
    yaw = yaw_from_quat(torch.from_numpy(env.np_qpos[:, 3:7])).numpy()
    height_scan(hm.heights, hm.cell_size, hm.origin, env.np_qpos[:, :3], yaw, env.scan_offsets, out,
                drift=np.ascontiguousarray(drift_xy, np.float32))
    return torch.from_numpy(out[:, 2])


def test_scan_drift_is_held_over_the_episode_and_redrawn_at_reset():
    """On rough ground, without the per-step noise: the scan reads the terrain at the nominal grid shifted by the
    env's x, y drift, plus its z drift, at every step of the episode; a reset redraws it (that env's only)."""
    env = make_env("g1_mlp", 2, seed=1, stage=2, terrain__kind="rough", terrain__num_rows=2, observations__height_scan=True,
                   observations__scan_noise_z=0.0, observations__scan_corrupt_fraction=0.0,
                   domain_rand__push_interval_s=NO_PUSH)
    drift = env.obs_noise.scan_drift_m.clone()
    assert (drift.abs() <= env.cfg.observations.scan_drift).all() and (drift.abs() > 1e-4).all()
    obs = env.get_observations()
    for t in range(4):
        expect = _lookup(env, drift[:, :2].numpy()) + drift[:, 2].view(-1, 1, 1)
        assert torch.allclose(obs["height_scan"][:, 2], expect, atol=1e-6)
        assert not torch.allclose(obs["height_scan"][:, 2], _lookup(env, np.zeros((2, 2))), atol=1e-3)
        obs, *_ = env.step(torch.zeros(2, 29))
        assert torch.equal(env.obs_noise.scan_drift_m, drift)
    env.episode_length_buf[0] = env.max_episode_length  # env 0 times out at the next step
    obs, _, dones, _ = env.step(torch.zeros(2, 29))
    assert dones.tolist() == [1.0, 0.0]
    new = env.obs_noise.scan_drift_m
    assert torch.equal(new[1], drift[1]) and (new[0] - drift[0]).abs().min() > 0
    expect = _lookup(env, new[:, :2].numpy()) + new[:, 2].view(-1, 1, 1)
    assert torch.allclose(obs["height_scan"][:, 2], expect, atol=1e-6)
    env.close()


def test_scan_z_noise_is_redrawn_every_step_around_the_drift():
    """The per-step z noise is uniform within scan_noise_z around the episode's z drift and new at every step."""
    noise = ObservationNoise(ObservationCfg(noise=True), 3, torch.Generator().manual_seed(0), torch.device("cpu"))
    noise.reset(torch.arange(3))
    clean = torch.zeros(3, 3, 21, 21)
    draws = torch.stack([noise.scan(clean)[:, 2] for _ in range(50)])  # (50, 3, 21, 21)
    err = draws - noise.scan_drift_m[:, 2].view(1, 3, 1, 1)
    ok = err.abs() <= 0.05 + 1e-6  # the corrupted returns are the rest
    assert 0.95 < ok.float().mean() < 0.995
    assert err[ok].std() == pytest.approx(0.05 / math.sqrt(3), rel=0.05)
    assert (draws[1:] != draws[:-1]).float().mean() > 0.99  # new noise each step
    assert torch.equal(clean, torch.zeros(3, 3, 21, 21))  # the input is never written


# ---------------------------------------------------------------------------------------------- samplers


def _uniform_ok(x: np.ndarray, lo: float, hi: float) -> None:
    x = np.asarray(x, np.float64).ravel()
    n, w = x.size, hi - lo
    assert x.min() >= lo and x.max() <= hi
    assert x.min() < lo + 0.01 * w and x.max() > hi - 0.01 * w
    assert abs(x.mean() - 0.5 * (lo + hi)) < 4 * w / math.sqrt(12 * n)
    q = np.quantile(x, [0.25, 0.5, 0.75])
    assert np.abs(q - (lo + w * np.array([0.25, 0.5, 0.75]))).max() < 0.04 * w


def test_samplers_draw_uniformly_from_their_ranges():
    env = make_env("g1_mlp", 4, seed=0, stage=2)
    cfg = env.cfg.domain_rand
    dr, ids = env.dr, np.arange(4)
    draws = {k: [] for k in ("payload_kg", "com_offset_m", "friction", "restitution", "delay_substeps", "push_timer_s")}
    for _ in range(500):
        dr.sample(ids)
        for k in draws:
            draws[k].append(getattr(dr, k).clone())
    d = {k: torch.stack(v).numpy() for k, v in draws.items()}
    _uniform_ok(d["payload_kg"], *cfg.payload_kg)
    for axis in range(3):
        _uniform_ok(d["com_offset_m"][..., axis], *cfg.com_offset_m)
    _uniform_ok(d["friction"], *cfg.static_friction)
    _uniform_ok(d["restitution"], *cfg.restitution)
    _uniform_ok(d["push_timer_s"], *cfg.push_interval_s)
    counts = np.bincount(d["delay_substeps"].ravel(), minlength=4)
    assert counts.size == 4 and (np.abs(counts / counts.sum() - 0.25) < 0.03).all()  # 0..3 physics steps, inclusive
    # pushes: every env due at every call
    pushes = []
    for _ in range(500):
        dr.push_timer_s[:] = 0.0
        dr.push(env.dt)
        pushes.append(dr.last_push.clone())
    _uniform_ok(torch.stack(pushes).numpy(), -cfg.push_vel, cfg.push_vel)
    # observation noise: proprio half ranges, scan drift per axis
    oc = env.cfg.observations
    z = torch.zeros(2000, 29)
    ang, grav, q, dq = env.obs_noise.proprio(z[:, :3], z[:, :3], z, z)
    for x, a in ((ang, oc.noise_ang_vel), (grav, oc.noise_gravity), (q, oc.noise_joint_pos), (dq, oc.noise_joint_vel)):
        _uniform_ok(x.numpy(), -a, a)
    drifts = []
    for _ in range(500):
        env.obs_noise.reset(torch.arange(4))
        drifts.append(env.obs_noise.scan_drift_m.clone())
    drifts = torch.stack(drifts).numpy()
    for axis in range(3):
        _uniform_ok(drifts[..., axis], -oc.scan_drift, oc.scan_drift)
    env.close()


# ---------------------------------------------------------------------------------------------- wiring, config


def test_stage2_env_writes_each_envs_draws_into_its_sim():
    env = _standing_env(4)
    dr, b, m = env.dr, env.batch, env.model
    robot = robot_geom_ids(m)
    prio = b.expanded("geom_priority")
    assert (prio[:, robot] > np.delete(prio, robot, axis=1).max()).all()
    torso = env.idx.torso
    assert dr.body == torso
    assert np.allclose(b.expanded("body_mass")[:, torso], m.body_mass[torso] + dr.payload_kg.numpy())
    assert np.allclose(b.expanded("body_ipos")[:, torso], m.body_ipos[torso] + dr.com_offset_m.numpy())
    assert np.allclose(b.expanded("geom_friction")[:, robot, 0], dr.friction.numpy()[:, None])
    omega = 1.0 / (m.geom_solref[robot, 0] * m.geom_solref[robot, 1])
    assert np.allclose(b.expanded("geom_solref")[:, robot], restitution_solref(dr.restitution.numpy(), omega))
    assert np.allclose(b.expanded("actuator_delay"), delay_seconds(dr.delay_substeps.numpy(), m.opt.timestep)[:, None])
    for k in ("payload_kg", "friction", "restitution"):
        assert getattr(dr, k).std() > 0  # per env
    # after a reset every past target in the motors' history is the reset's own target
    hist, slots = b.bind("history"), dr._slots
    assert slots.shape == (29, 3)
    assert np.array_equal(hist[:, slots], np.repeat(env.np_ctrl[:, :, None], 3, axis=2))
    # stage 1: no randomiser, no control history, no per-sim contact fields
    clean = make_env("g1_mlp", 2, seed=0)
    assert clean.dr is None and clean.obs_noise is None and clean.model.nhistory == 0
    assert clean.batch.expanded("geom_priority") is None
    for e in (env, clean):
        e.close()


def test_impossible_configs_are_refused():
    with pytest.raises(ValueError, match="restitution"):
        DomainRandCfg(restitution=(0.0, 1.0))
    with pytest.raises(ValueError, match="motor_delay_substeps"):
        DomainRandCfg(motor_delay_substeps=(2, 1))
    with pytest.raises(ValueError, match="motor_delay_substeps"):
        DomainRandCfg(motor_delay_substeps=(-1, 2))
    with pytest.raises(ValueError, match="static_friction"):
        DomainRandCfg(static_friction=(0.0, 1.0))
    with pytest.raises(ValueError, match="restitution"):
        damping_ratio_for_restitution(np.array([1.0]))
    with pytest.raises(ValueError, match="without mass"):
        make_env("g1_mlp", 1, stage=2, domain_rand__payload_kg=(-20.0, 0.0))
    with pytest.raises(ValueError, match="payload_body"):
        make_env("g1_mlp", 1, stage=2, domain_rand__payload_body="no_such_link")
    env = _standing_env(1)
    env.dr.delay_substeps[:] = 4  # beyond the 3-sample history
    with pytest.raises(ValueError, match="history"):
        env.dr.apply(np.arange(1))
    env.close()
