"""A state and its physical mirror, stepped with mirrored actions on flat ground, give mirrored observations.

This ties the mirror functions of the symmetry augmentation to the simulator: if a sign or a joint
swap were wrong, the mirrored twin would drift away from the mirror of the original.
"""

from __future__ import annotations

import torch

from taga.algorithms.symmetry import g1_data_augmentation
from taga.common import g1, layout
from taga.envs import make_env


def _mirror_state(env, src: int, dst: int) -> None:
    qpos, qvel = env.np_qpos[src].copy(), env.np_qvel[src].copy()
    w, x, y, z = qpos[3:7]
    mq = qpos.copy()
    mq[0:2] = env.np_qpos[dst, 0:2]  # flat ground: the twin stays where it is
    mq[3:7] = [w, -x, y, -z]  # reflection about the x-z plane
    mq[7:] = g1.mirror_joints(torch.as_tensor(qpos[7:])).numpy()
    mv = qvel.copy()
    mv[0:3] = [qvel[0], -qvel[1], qvel[2]]  # world linear velocity
    mv[3:6] = [-qvel[3], qvel[4], -qvel[5]]  # body angular velocity (axial)
    mv[6:] = g1.mirror_joints(torch.as_tensor(qvel[6:])).numpy()
    env.np_qpos[dst], env.np_qvel[dst] = mq, mv


def test_mirrored_twin_tracks_the_mirror_of_the_original():
    env = make_env("g1_mlp", 2, seed=0, observations__amp=True, observations__height_scan=True)
    gen = torch.Generator().manual_seed(0)
    env.commands[0] = torch.tensor([0.5, 0.2, 0.3])
    env.commands[1] = g1.mirror_command(env.commands[0])
    env.cfg.commands.heading_control = False
    for _ in range(3):  # let env 0 move off the symmetric default pose
        a = 0.3 * torch.randn(1, 29, generator=gen)
        env.step(torch.cat([a, g1.mirror_joints(a)]))
    _mirror_state(env, 0, 1)
    env.actions[1] = g1.mirror_joints(env.actions[0])
    # the mirror of a gait clock swaps the legs: the twin's left leg runs on the original's right-leg phase
    env.gait_phase = torch.stack([env.gait_phase[0], torch.remainder(env.gait_phase[0] + 0.5, 1.0)])
    env.batch.forward()
    for _ in range(5):
        a = 0.3 * torch.randn(1, 29, generator=gen)
        obs, *_ = env.step(torch.cat([a, g1.mirror_joints(a)]))
    mirrored, _ = g1_data_augmentation(env=env, obs=obs[0:1], actions=None)
    m = mirrored["proprio"][1].view(layout.HISTORY, layout.FRAME)
    twin = obs["proprio"][1].view(layout.HISTORY, layout.FRAME)
    # Contacts (pyramidal friction cones, the URDF's small left/right differences) are not exactly
    # mirror-invariant, so velocities drift a little; a wrong sign or swap would be off by ~2x the value.
    tol = {"ang_vel": 0.1, "gravity": 0.01, "q": 0.02, "action": 1e-6, "command": 1e-6}
    for name, sl in [("ang_vel", layout.ANG_VEL), ("gravity", layout.GRAVITY), ("q", layout.JOINT_POS),
                     ("action", layout.PREV_ACTION), ("command", layout.COMMAND)]:
        assert (m[:, sl] - twin[:, sl]).abs().max() < tol[name], name
    dq_err = (m[:, layout.JOINT_VEL] - twin[:, layout.JOINT_VEL]).abs().max()
    assert dq_err < 0.15 * twin[:, layout.JOINT_VEL].abs().max()
    assert (mirrored["privileged"][1] - obs["privileged"][1]).abs().max() < 0.05
    assert (mirrored["height_scan"][1] - obs["height_scan"][1]).abs().max() < 0.01
    assert (mirrored["amp"][1, :10] - obs["amp"][1, :10]).abs().max() < 0.1
    # and the mirror is not trivially satisfied: the original itself differs from its twin
    assert (obs["proprio"][0] - obs["proprio"][1]).abs().max() > 0.05
