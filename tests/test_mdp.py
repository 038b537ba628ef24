"""Every reward and termination term on hand-built states, against values computed by hand."""

from __future__ import annotations

import math

import pytest
import torch

from taga.common import g1
from taga.envs.mdp import rewards as R
from taga.envs.mdp import terminations as T
from taga.envs.mdp.state import MdpState

P = R.RewardParams()
TP = T.TerminationParams()


def make_state(B: int = 2, **kw) -> MdpState:
    z = lambda *s: torch.zeros(*s)  # noqa: E731
    q0 = g1.default_joint_pos()
    grav = torch.tensor([0.0, 0.0, -1.0]).expand(B, 3).clone()
    base = dict(
        command=z(B, 3), torso_lin_vel=z(B, 3), torso_ang_vel=z(B, 3), torso_gravity=grav.clone(), pelvis_gravity=grav.clone(),
        q=q0.expand(B, 29).clone(), dq=z(B, 29), ddq=z(B, 29), tau=z(B, 29), action=z(B, 29), prev_action=z(B, 29),
        link_acc=z(B, 5), nonfoot_force=z(B, 4, 3), illegal_force=z(B, 3), foot_force=z(B, 2, 3),
        foot_contact=torch.ones(B, 2, dtype=torch.bool), foot_air_time=z(B, 2), foot_contact_time=z(B, 2),
        foot_last_air_time=z(B, 2), foot_last_contact_time=z(B, 2), foot_vel=z(B, 2, 3),
        foot_gravity=grav.unsqueeze(1).expand(B, 2, 3).clone(),
        foot_pos=torch.tensor([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]).expand(B, 2, 3).clone(),
        foot_height=z(B, 2), gait_phase=z(B, 2),
        hip_pitch_acc=z(B, 2), flat_gate=torch.ones(B), root_height_terrain=torch.full((B,), 0.75),
        root_height_origin=torch.full((B,), 0.75), out_of_bounds=torch.zeros(B, dtype=torch.bool),
        penetration=torch.full((B, 3), -0.1), penetration_speed=z(B, 3),
        q0=q0, q_limits=torch.tensor([[-1.0, 1.0]] * 29), dq_max=torch.full((29,), 10.0), tau_max=torch.full((29,), 50.0),
        episode_time=z(B),
    )
    base.update(kw)
    return MdpState(**base)


def test_table_has_every_paper_row_with_both_stage_weights():
    assert len(R.REWARD_TABLE) == 29
    w1, w2 = R.reward_weights(1), R.reward_weights(2)
    assert w1["track_lin_vel"] == 2.0 and w2["track_lin_vel"] == 2.5
    assert w1["gait_time_variance"] == -0.7 and w2["gait_time_variance"] == -2.0
    assert w1["foot_stumble"] == -2.0 and w2["foot_stumble"] == -5.0
    assert w1["feet_too_near"] == -1.0 and w2["feet_too_near"] == -5.0
    assert w1["volume_penetration"] == 0.0 and w2["volume_penetration"] == -1.0
    assert w1["stand_still"] == 0.0 and w2["stand_still"] == -0.3
    assert w1["joint_torque"] == -1.5e-7 and w1["joint_acc"] == -1.25e-7
    with pytest.raises(ValueError):
        R.reward_weights(3)


def test_alive_and_velocity_tracking():
    s = make_state(command=torch.tensor([[1.0, 0.0, 0.5], [0.0, 0.0, 0.0]]),
                   torso_lin_vel=torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                   torso_ang_vel=torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert torch.equal(R.alive(s, P), torch.ones(2))
    lin = R.track_lin_vel(s, P)
    assert lin[0].item() == pytest.approx(math.exp(-0.25 / P.sigma_v**2))
    assert lin[1].item() == pytest.approx(1.0)
    yaw = R.track_yaw_vel(s, P)
    assert yaw[0].item() == pytest.approx(math.exp(-0.25 / P.sigma_omega**2))
    assert R.yaw_command(s, P).tolist() == [0.5, 0.0]


def test_forward_progress_counts_thresholds():
    vx = torch.tensor([0.5, 0.1, -0.05, -0.2])
    s = make_state(B=4, command=torch.tensor([[0.5, 0, 0]] * 4), torso_lin_vel=torch.stack([vx, 0 * vx, 0 * vx], -1))
    assert R.forward_progress(s, P).tolist() == [0.0, 1.0, 2.0, 3.0]
    s2 = make_state(B=4, command=torch.tensor([[0.2, 0, 0]] * 4), torso_lin_vel=torch.stack([vx, 0 * vx, 0 * vx], -1))
    assert R.forward_progress(s2, P).tolist() == [0.0] * 4


def test_posture_terms_and_flat_gate():
    g = torch.tensor([[0.1, 0.2, -0.97], [0.1, 0.2, -0.97]])
    s = make_state(torso_gravity=g, pelvis_gravity=g, flat_gate=torch.tensor([1.0, 0.0]),
                   torso_ang_vel=torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]))
    assert R.torso_orientation(s, P).tolist() == pytest.approx([0.05, 0.0])
    assert R.pelvis_orientation(s, P).tolist() == pytest.approx([0.05, 0.05])
    assert R.torso_ang_vel(s, P).tolist() == pytest.approx([5.0, 0.0])


def test_joint_regularisers():
    q0 = g1.default_joint_pos()
    q = q0.clone().expand(2, 29).clone()
    q[0, 1] += 0.2  # left hip roll
    q[0, 15] += 0.3  # left shoulder pitch (arm)
    q[0, 12] -= 0.4  # waist yaw
    s = make_state(q=q, tau=torch.full((2, 29), 2.0), dq=torch.full((2, 29), 1.0), ddq=torch.full((2, 29), 3.0))
    assert R.hip_deviation(s, P)[0].item() == pytest.approx(0.04)
    assert R.arm_deviation(s, P)[0].item() == pytest.approx(0.3)
    assert R.waist_deviation(s, P)[0].item() == pytest.approx(0.4)
    assert R.hip_deviation(s, P)[1].item() == 0.0
    assert R.joint_torque(s, P)[0].item() == pytest.approx(29 * 4.0)
    assert R.joint_vel(s, P)[0].item() == pytest.approx(29.0)
    assert R.joint_acc(s, P)[0].item() == pytest.approx(29 * 9.0)


def test_limit_terms():
    q = torch.zeros(1, 29)
    q[0, 0] = 1.1  # 0.15 past the soft limit 0.95
    q[0, 1] = -0.97  # 0.02 past
    dq = torch.zeros(1, 29)
    dq[0, 3] = -12.0  # |12| - 9 = 3
    tau = torch.zeros(1, 29)
    tau[0, 5] = 50.0  # (50 - 45)^2 = 25
    s = make_state(B=1, q=q, dq=dq, tau=tau)
    assert R.joint_pos_limit(s, P).item() == pytest.approx(0.17, abs=1e-6)
    assert R.joint_vel_limit(s, P).item() == pytest.approx(3.0)
    assert R.joint_torque_limit(s, P).item() == pytest.approx(25.0)


def test_action_rate_and_link_acc():
    a = torch.zeros(1, 29)
    a[0, :2] = torch.tensor([1.0, 2.0])
    s = make_state(B=1, action=a, link_acc=torch.tensor([[1.0, 2.0, 3.0, 4.0, 5.0]]))
    assert R.action_rate(s, P).item() == pytest.approx(5.0)
    assert R.link_acc(s, P).item() == pytest.approx(3.0)


def test_contact_terms():
    f = torch.zeros(2, 4, 3)
    f[0, 0, 2] = 5.0
    f[0, 1, 0] = 0.5  # below eps_f
    f[1, 2, 1] = 2.0
    s = make_state(nonfoot_force=f)
    assert R.undesired_contact(s, P).tolist() == [1.0, 1.0]

    ff = torch.zeros(2, 2, 3)
    ff[0, 0] = torch.tensor([50.0, 0.0, 10.0])  # 50 > 4 * 10: stumble
    ff[1, 0] = torch.tensor([30.0, 0.0, 10.0])
    s = make_state(foot_force=ff)
    assert R.foot_stumble(s, P).tolist() == [1.0, 0.0]

    s = make_state(foot_contact=torch.tensor([[True, False], [False, False]]),
                   foot_vel=torch.tensor([[[0.3, 0.4, 0.0], [1.0, 0.0, 0.0]]] * 2),
                   foot_gravity=torch.tensor([[[0.6, 0.0, -0.8], [0.0, 0.6, -0.8]]] * 2))
    assert R.foot_slide(s, P).tolist() == pytest.approx([0.5, 0.0])
    assert R.foot_orientation(s, P).tolist() == pytest.approx([0.6, 0.0])
    assert R.no_fly(s, P).tolist() == [0.0, 1.0]

    s = make_state(foot_pos=torch.tensor([[[0.0, 0.05, 0.0], [0.0, -0.05, 0.0]], [[0.0, 0.2, 0.0], [0.0, -0.2, 0.0]]]))
    assert R.feet_too_near(s, P).tolist() == pytest.approx([0.1, 0.0])


def test_air_time_single_stance_only():
    s = make_state(B=3, command=torch.tensor([[0.5, 0, 0], [0.5, 0, 0], [0.0, 0, 0]]),
                   foot_contact=torch.tensor([[True, False], [True, True], [True, False]]),
                   foot_contact_time=torch.tensor([[0.3, 0.0], [0.2, 0.2], [0.3, 0.0]]),
                   foot_air_time=torch.tensor([[0.0, 0.25], [0.0, 0.0], [0.0, 0.25]]))
    assert R.foot_air_time(s, P).tolist() == pytest.approx([0.25, 0.0, 0.0])
    long = make_state(B=1, command=torch.tensor([[0.5, 0, 0]]), foot_contact=torch.tensor([[True, False]]),
                      foot_contact_time=torch.tensor([[0.9, 0.0]]), foot_air_time=torch.tensor([[0.0, 0.8]]))
    assert R.foot_air_time(long, P).item() == pytest.approx(P.air_time_mode_max)


def test_gait_time_variance():
    s = make_state(B=1, foot_last_air_time=torch.tensor([[0.2, 0.4]]), foot_last_contact_time=torch.tensor([[0.3, 0.9]]))
    # Var(0.2, 0.4) = 0.01; contact clipped to (0.3, 0.5): Var = 0.01
    assert R.gait_time_variance(s, P).item() == pytest.approx(0.02)


def test_fine_tuning_terms():
    s = make_state(B=1, penetration=torch.tensor([[0.02, -0.1, 0.05]]), penetration_speed=torch.tensor([[1.0, 5.0, 0.0]]))
    assert R.volume_penetration(s, P).item() == pytest.approx((1.0 + 0.1) * 0.02 + (0.0 + 0.1) * 0.05)
    q = g1.default_joint_pos().clone().unsqueeze(0)
    q[0, 0] += 0.3
    s = make_state(B=1, q=q)
    assert R.stand_still(s, P).item() == pytest.approx(0.3 - P.stand_still_b)
    s = make_state(B=1, q=q, command=torch.tensor([[0.5, 0.0, 0.0]]))
    assert R.stand_still(s, P).item() == 0.0


def test_terminations():
    B = 6
    g = torch.tensor([[0.0, 0.0, -1.0]] * B)
    g[1] = torch.tensor([math.sin(0.9), 0.0, -math.cos(0.9)])  # tilt 0.9 > 0.8
    g[2] = torch.tensor([math.sin(0.7), 0.0, -math.cos(0.7)])  # tilt 0.7, fine
    illegal = torch.zeros(B, 3)
    illegal[3, 1] = 1.5
    rht = torch.full((B,), 0.75)
    rht[4] = 0.15
    hip = torch.zeros(B, 2)
    hip[5, 0] = 300.0
    ff = torch.zeros(B, 2, 3)
    ff[5, 0, 2] = 100.0
    s = make_state(B=B, torso_gravity=g, illegal_force=illegal, root_height_terrain=rht, hip_pitch_acc=hip, foot_force=ff,
                   episode_time=torch.tensor([20.0, 0, 0, 0, 0, 0]))
    assert T.time_out(s, TP).tolist() == [True] + [False] * 5
    assert T.bad_orientation(s, TP).tolist() == [False, True, False, False, False, False]
    assert T.illegal_contact(s, TP).tolist() == [False, False, False, True, False, False]
    assert T.low_height(s, TP).tolist() == [False, False, False, False, True, False]
    assert T.hip_impact(s, TP).tolist() == [False] * 5 + [True]
    # hip acceleration without foot contact does not terminate
    s2 = make_state(B=1, hip_pitch_acc=torch.tensor([[300.0, 0.0]]))
    assert not T.hip_impact(s2, TP).item()
    s3 = make_state(B=2, root_height_origin=torch.tensor([0.4, 0.6]))
    assert T.low_height(s3, TP).tolist() == [True, False]
    s4 = make_state(B=2, out_of_bounds=torch.tensor([True, False]))
    assert T.out_of_terrain(s4, TP).tolist() == [True, False]
    assert set(T.TIME_OUT_TERMS) <= set(T.TERMINATION_TABLE)


def test_frame_helpers_match_their_definitions():
    """The closed forms in taga.common.math equal the quaternion compositions they replace, and known values."""
    from taga.common.math import (heading_rotate_inverse, projected_gravity, quat_conj, quat_from_yaw, quat_mul,
                                  quat_rotate, quat_rotate_inverse, yaw_from_quat)
    gen = torch.Generator().manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(256, 4, generator=gen, dtype=torch.float64), dim=-1)
    v = torch.randn(256, 3, generator=gen, dtype=torch.float64)
    # inverse rotation undoes the rotation, and equals rotating by the conjugate
    torch.testing.assert_close(quat_rotate_inverse(q, quat_rotate(q, v)), v)
    torch.testing.assert_close(quat_rotate_inverse(q, v), quat_rotate(quat_conj(q), v))
    g = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand(256, 3)
    torch.testing.assert_close(projected_gravity(q), quat_rotate_inverse(q, g))
    torch.testing.assert_close(heading_rotate_inverse(q, v), quat_rotate_inverse(quat_from_yaw(yaw_from_quat(q)), v))
    # rolled 90 deg about x, the body y axis points up: gravity reads -y in the body frame
    roll = torch.tensor([[math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]], dtype=torch.float64)
    torch.testing.assert_close(projected_gravity(roll), torch.tensor([[0.0, -1.0, 0.0]], dtype=torch.float64))
    # heading frame ignores pitch: yaw 90 deg then pitch 30 deg; world +y is the heading frame's +x
    qy = quat_mul(quat_from_yaw(torch.tensor([math.pi / 2], dtype=torch.float64)),
                  torch.tensor([[math.cos(math.pi / 12), 0.0, math.sin(math.pi / 12), 0.0]], dtype=torch.float64))
    torch.testing.assert_close(heading_rotate_inverse(qy, torch.tensor([[0.0, 2.0, 0.5]], dtype=torch.float64)),
                               torch.tensor([[2.0, 0.0, 0.5]], dtype=torch.float64))


def test_gait_clock_terms():
    # left scheduled in stance (phase 0.2 < 0.55), right in swing (0.7): left down + right up matches twice
    phase = torch.tensor([[0.2, 0.7], [0.2, 0.7], [0.6, 0.1]])
    contact = torch.tensor([[True, False], [True, True], [True, True]])
    s = make_state(B=3, gait_phase=phase, foot_contact=contact, foot_height=torch.tensor([[0.0, 0.05], [0.0, 0.0], [0.0, 0.0]]))
    assert R.gait_contact(s, P).tolist() == [2.0, 1.0, 1.0]
    # only feet in the air count: (0.05 - 0.08)^2 for the first env's right foot, nothing for the others
    assert torch.allclose(R.swing_height(s, P), torch.tensor([0.03**2, 0.0, 0.0]))
    assert R.term_function("gait_contact") is R.gait_contact and R.term_function("alive") is R.alive
    with pytest.raises(KeyError):
        R.term_function("nope")


def test_swing_clearance_pays_scheduled_swing_feet_up_to_the_target():
    phase = torch.tensor([[0.2, 0.7], [0.6, 0.1]])  # env 0: right foot in swing; env 1: left foot in swing
    height = torch.tensor([[0.05, 0.04], [0.2, 0.3]])
    s = make_state(B=2, gait_phase=phase, foot_height=height)
    assert torch.allclose(R.swing_clearance(s, P), torch.tensor([0.04 / 0.08, 1.0]))


def test_off_course_ends_an_episode_turned_away_from_its_heading_only_when_asked():
    err = torch.tensor([0.0, 1.0, -1.2, 3.0])
    s = make_state(B=4, heading_error=err)
    assert not T.off_course(s, TP).any()  # off by default (the paper's terminations)
    on = T.TerminationParams(max_heading_error=math.radians(60.0))
    assert T.off_course(s, on).tolist() == [False, False, True, True]
    assert not T.off_course(make_state(B=4), on).any()  # a state without a heading error
    assert "off_course" in T.TERMINATION_TABLE and "off_course" not in T.TIME_OUT_TERMS  # a failure, not bootstrapped


def test_stalled_ends_an_episode_only_when_the_window_is_on():
    flags = torch.tensor([True, False])
    s = make_state(B=2, stalled=flags)
    assert not T.stalled(s, TP).any()  # off by default (the paper's terminations)
    on = T.TerminationParams(stall_window_s=4.0)
    assert T.stalled(s, on).tolist() == [True, False]
    assert not T.stalled(make_state(B=2), on).any()  # a state built without the window
    assert "stalled" in T.TERMINATION_TABLE and "stalled" not in T.TIME_OUT_TERMS


def test_gait_tracking_gate_pays_the_clock_only_as_the_robot_moves_as_commanded():
    # both envs step perfectly (right foot in swing at the target height, left in stance); env 0 moves at its
    # command, env 1 steps in place under a 0.5 m/s command
    phase = torch.tensor([[0.2, 0.7], [0.2, 0.7]])
    contact = torch.tensor([[True, False], [True, False]])
    height = torch.tensor([[0.0, 0.08], [0.0, 0.08]])
    command = torch.tensor([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]])
    vel = torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    s = make_state(B=2, gait_phase=phase, foot_contact=contact, foot_height=height, command=command, torso_lin_vel=vel)
    gated = R.RewardParams(gait_tracking_gate=True)
    assert R.gait_contact(s, P).tolist() == [2.0, 2.0] and R.swing_clearance(s, P).tolist() == [1.0, 1.0]
    in_place = math.exp(-(0.5**2) / P.sigma_v**2)  # exp(-1)
    torch.testing.assert_close(R.gait_contact(s, gated), torch.tensor([2.0, 2.0 * in_place]))
    torch.testing.assert_close(R.swing_clearance(s, gated), torch.tensor([1.0, in_place]))


def test_lowest_sole_height_is_the_lowest_tilted_sole_corner():
    # random foot orientations: the formula against the corners (+-a, +-b, 0) rotated explicitly
    gen = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(64, 3, generator=gen), dim=-1)
    angle = torch.rand(64, 1, generator=gen) * 0.6
    k = torch.zeros(64, 3, 3)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(1, 2)
    rot = torch.eye(3) + torch.sin(angle)[..., None] * k + (1 - torch.cos(angle))[..., None] * (k @ k)  # Rodrigues
    a, b = P.sole_half_length, P.sole_half_width
    corners = torch.tensor([[sx * a, sy * b, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    expected = 0.05 + (rot @ corners.T)[:, 2].min(dim=-1).values  # world z of the lowest corner, site 5 cm up
    g_foot = rot.transpose(1, 2) @ torch.tensor([0.0, 0.0, -1.0])  # projected gravity in the foot frame
    s = make_state(B=32, foot_gravity=g_foot.reshape(32, 2, 3), foot_height=torch.full((32, 2), 0.05))
    torch.testing.assert_close(R.lowest_sole_height(s, P).flatten(), expected, atol=1e-6, rtol=0)


def test_swing_clearance_at_the_lowest_point_does_not_pay_a_dragged_toe():
    pitch = math.radians(20.0)  # toe down: the site 5 cm up, the toe 8.5 cm ahead of it 2.9 cm lower
    g = torch.tensor([[math.sin(pitch), 0.0, -math.cos(pitch)], [0.0, 0.0, -1.0]])
    s = make_state(B=1, gait_phase=torch.tensor([[0.7, 0.2]]), foot_height=torch.tensor([[0.05, 0.0]]),
                   foot_gravity=g.unsqueeze(0))
    at_site = R.swing_clearance(s, P)
    at_lowest = R.swing_clearance(s, R.RewardParams(clearance_at_lowest_point=True))
    assert float(at_site) == pytest.approx(0.05 / 0.08)
    assert float(at_lowest) == pytest.approx((0.05 - P.sole_half_length * math.sin(pitch)) / 0.08, abs=1e-6)
    flat = make_state(B=1, gait_phase=torch.tensor([[0.7, 0.2]]), foot_height=torch.tensor([[0.05, 0.0]]))
    assert float(R.swing_clearance(flat, R.RewardParams(clearance_at_lowest_point=True))) == pytest.approx(0.05 / 0.08)


def test_sole_support_is_the_share_of_the_footprint_over_ground():
    from taga.envs.footholds import SOLE_POINTS_ACROSS, SOLE_POINTS_ALONG, sole_points, sole_support

    pts = sole_points(P.sole_half_length, P.sole_half_width)
    assert pts.shape == (SOLE_POINTS_ALONG * SOLE_POINTS_ACROSS, 2)
    assert float(pts[:, 0].min()) == pytest.approx(-P.sole_half_length) and float(pts[:, 1].max()) == pytest.approx(P.sole_half_width)
    edge = lambda xy: torch.where(xy[..., 0] < 1.0, 0.0, -1.5)  # noqa: E731  ground up to x = 1 m, a trench beyond
    site = torch.tensor([[0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.2, 0.0, 0.0], [0.5, 0.0, 0.2]])
    yaw = torch.tensor([0.0, 0.0, math.pi / 2, 0.0, 0.0])
    got = sole_support(site, yaw, edge, pts, P.foot_edge_drop)
    # heel to toe across the edge: the 4 of 9 rows behind it; turned 90 deg the sole lies along the edge, its left
    # column at x = 1 - half width: 1/3; past the edge: 0; 0.2 m above flat ground (a swing foot): nothing in reach
    torch.testing.assert_close(got, torch.tensor([1.0, 4 / 9, 1 / 3, 0.0, 0.0]))
    # a step down of 3 cm under half the sole is still support, 10 cm is not
    for step, share in ((-0.03, 1.0), (-0.10, 4 / 9)):
        down = lambda xy, step=step: torch.where(xy[..., 0] < 1.0, 0.0, step)  # noqa: E731
        assert float(sole_support(site[1:2], yaw[1:2], down, pts, P.foot_edge_drop)) == pytest.approx(share)


def test_foot_edge_penalises_the_unsupported_sole_of_each_foot_in_contact():
    support = torch.tensor([[1.0, 1.0], [0.5, 1.0], [0.25, 0.0]])
    contact = torch.tensor([[True, True], [True, True], [True, False]])
    s = make_state(B=3, foot_support=support, foot_contact=contact)
    torch.testing.assert_close(R.foot_edge(s, P), torch.tensor([0.0, 0.5, 0.75]))  # a foot in the air is not counted
    with pytest.raises(ValueError, match="foot_support"):
        R.foot_edge(make_state(B=1), P)
