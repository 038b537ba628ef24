"""The compiled state pass (taga.envs.state_kernel) against the torch formulation it replaced.

The reference below is the env's former ``_build_state`` arithmetic in torch (``taga.common.math``), reading the
same MuJoCo arrays and the same finite-difference history; every field the kernel writes must agree to float32
rounding, with and without resets, advancing or not.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from taga.common.math import heading_rotate_inverse, projected_gravity, quat_rotate
from taga.envs.g1_env import G1TagaEnv
from taga.tasks import get_task


def reference(env: G1TagaEnv, hist, advance: bool, reset_ids):
    t = lambda a: torch.from_numpy(np.asarray(a, dtype=np.float32))  # noqa: E731
    qpos, qvel, sens = t(env.np_qpos), t(env.np_qvel), t(env.np_sensor)
    if reset_ids is not None:
        sens[reset_ids.unsqueeze(1), env._acc_sensor_cols] = 0.0
    xpos, xquat = t(env.np_xpos), t(env.np_xquat)
    last_pos, last_vel, body_acc, last_dq, ddq = [torch.from_numpy(h.copy()) for h in hist]
    ix = env._state_ix
    q, dq = qpos[:, ix.qpos_j], qvel[:, ix.dof_j]
    torso_quat = sens[:, ix.torso_quat]
    foot_force = torch.stack([sens[:, c] for c in ix.foot_force], dim=1)
    if advance:
        body_vel = (xpos - last_pos) / env.dt
        body_acc = (body_vel - last_vel) / env.dt
        last_vel = body_vel
        ddq = (dq - last_dq) / env.dt
    site = t(env.np_site_xpos)
    foot_pos = site[:, ix.foot_sites]
    grav = projected_gravity(torch.cat([torso_quat.unsqueeze(1), qpos[:, None, 3:7], xquat[:, ix.foot_bodies]], dim=1))
    pts = torch.cat([xpos[:, 1:], foot_pos], dim=1)
    under = env.terrain_t.height_at(torch.cat([pts[..., :2], qpos[:, None, :2]], dim=1))
    g = torch.tensor([0.0, 0.0, -9.81])
    return {
        "q": q, "dq": dq, "ddq": ddq,
        "torso_lin_vel": heading_rotate_inverse(torso_quat, sens[:, ix.torso_linvel]),
        "torso_ang_vel": sens[:, ix.gyro], "grav": grav, "tau": t(env.np_force),
        "link_acc": body_acc[:, 1:].norm(dim=-1),
        "nonfoot_force": sens[:, ix.nonfoot.reshape(-1)].view(env.num_envs, -1, 3),
        "illegal_force": sens[:, ix.illegal.reshape(-1)].view(env.num_envs, -1, 3).norm(dim=-1),
        "foot_force": foot_force, "contact": (foot_force.norm(dim=-1) > env.cfg.terminations.foot_contact_force).float(),
        "foot_vel": torch.stack([sens[:, c] for c in ix.foot_vel], dim=1), "foot_pos": foot_pos,
        "hip_acc": torch.stack([sens[:, c] + g for c in ix.hip_acc], dim=1).norm(dim=-1),
        "ground": under[:, -1], "pen": under[:, :-1] - pts[..., 2],
        "pts_speed": torch.cat([last_vel[:, 1:], last_vel[:, ix.foot_bodies]], dim=1).norm(dim=-1),
        "pelvis_pos": qpos[:, :3], "pelvis_quat": qpos[:, 3:7], "lin_vel_w": qvel[:, :3],
        "ang_vel_w": quat_rotate(qpos[:, 3:7], qvel[:, 3:6]),
    }


@pytest.mark.parametrize("kind", ["flat", "grid"])
def test_kernel_state_equals_the_torch_formulation(kind):
    task = get_task("g1_mlp")
    task.env.terrain.kind = kind
    task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 4
    task.env.terminations.episode_length_s = 0.3
    env = G1TagaEnv(task.env, num_envs=8, seed=0)
    gen = torch.Generator().manual_seed(0)
    checked = 0
    try:
        for step in range(40):
            env.step(torch.randn(8, 29, generator=gen) * 1.5)
            if step % 7 != 3:
                continue
            for advance, reset_ids in ((False, None), (False, torch.tensor([1, 5])), (True, torch.tensor([2]))):
                hist = [h.copy() for h in env._hist]
                ref = reference(env, hist, advance, reset_ids)
                if advance:  # the kernel advances the env's own history: restore it afterwards
                    saved = [h.copy() for h in env._hist]
                    timers = (env.air_time, env.contact_time, env.last_air_time, env.last_contact_time, env.last_contact)
                env._build_state(advance=advance, reset_ids=reset_ids)
                got = env._state_buf.tensors("cpu")
                got["ddq"] = torch.from_numpy(env._hist[4].copy())
                for name, want in ref.items():
                    assert got[name].shape == want.shape, name
                    assert torch.allclose(got[name], want, rtol=1e-5, atol=1e-5), (name, (got[name] - want).abs().max())
                if advance:
                    for h, s in zip(env._hist, saved):
                        h[:] = s
                    env.air_time, env.contact_time, env.last_air_time, env.last_contact_time, env.last_contact = timers
                checked += 1
    finally:
        env.close()
    assert checked >= 12
