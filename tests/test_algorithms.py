"""TagaPPO and its objectives: L_roi, CMoE (Sinkhorn, L_con), G1 mirror, AMP, checkpoints, an end-to-end update."""

from __future__ import annotations

import copy
import math

import pytest
import torch
import torch.nn as nn
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from taga.algorithms.amp import AmpCfg, AmpDiscriminator, ReplayBuffer, lsgan_style_reward
from taga.algorithms.cmoe import CmoeCfg, CmoeHead, cmoe_contrastive_loss, sinkhorn_knopp
from taga.algorithms.roi_loss import roi_boundary_loss
from taga.algorithms.symmetry import MIRRORS, g1_data_augmentation, mirror_actions, mirror_obs, symmetry_cfg
from taga.algorithms.taga_ppo import TagaPPO
from taga.common import g1, layout
from taga.common.amp import AMP_DIM, AMP_JOINT_POS

GATE_DIM = 8


# ------------------------------------------------------------------------------------------------ fakes
class FakeTagaActor(MLPModel):
    """A tiny MLP actor honouring TagaActor's aux contract (last_aux, has_gaze, gate_embed_dim)."""

    def __init__(self, obs, obs_groups, obs_set, output_dim, has_gaze: bool = True, **kwargs) -> None:
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims=(32,), **kwargs)
        self.has_gaze = has_gaze
        self.gate_embed_dim = GATE_DIM
        self.aux_head = nn.Linear(self.obs_dim, 2 + GATE_DIM + 5)
        self.last_aux: dict[str, torch.Tensor] = {}

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        h = self.aux_head(self.get_latent(obs))
        self.last_aux = {
            "roi": torch.sigmoid(3.0 * h[:, :2]),
            "gate_embedding": h[:, 2 : 2 + GATE_DIM],
            "gate_weights": torch.softmax(h[:, 2 + GATE_DIM :], dim=-1),
        }
        return super().forward(obs, masks, hidden_state, stochastic_output)

    def perception_parameters(self) -> list[nn.Parameter]:
        return list(self.aux_head.parameters())


def random_obs(n: int, generator: torch.Generator | None = None) -> TensorDict:
    r = lambda *shape: torch.randn(n, *shape, generator=generator)  # noqa: E731
    return TensorDict(
        {
            "proprio": r(layout.PROPRIO_DIM),
            "depth": torch.rand(n, *layout.DEPTH_SHAPE, generator=generator),
            "height_scan": r(*layout.SCAN_SHAPE),
            "privileged": r(layout.PRIV_DIM),
            "amp": r(AMP_DIM),
            "gait": r(4),
        },
        batch_size=[n],
    )


class FakeVecEnv(VecEnv):
    """Random observations of the right shapes, random rewards, some resets with terminal AMP states."""

    def __init__(self, num_envs: int = 6, seed: int = 0) -> None:
        self.num_envs = num_envs
        self.num_actions = g1.NUM_JOINTS
        self.max_episode_length = 20
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = {"name": "fake"}
        self.gen = torch.Generator().manual_seed(seed)
        self.obs = random_obs(num_envs, self.gen)

    def get_observations(self) -> TensorDict:
        return self.obs

    def step(self, actions):
        assert actions.shape == (self.num_envs, self.num_actions)
        dones = (torch.rand(self.num_envs, generator=self.gen) < 0.2).float()
        terminal_amp = torch.randn(self.num_envs, AMP_DIM, generator=self.gen)
        self.obs = random_obs(self.num_envs, self.gen)
        rewards = torch.randn(self.num_envs, generator=self.gen)
        time_outs = dones * (torch.rand(self.num_envs, generator=self.gen) < 0.5).float()
        return self.obs, rewards, dones, {"time_outs": time_outs, "terminal_amp": terminal_amp}


def small_amp_cfg(**kw) -> dict:
    return AmpCfg(hidden_dims=(32, 32), replay_buffer_size=512, **kw).to_dict()


def small_cmoe_cfg(**kw) -> dict:
    return CmoeCfg(num_prototypes=4, terrain_hidden_dims=(32,), **kw).to_dict()


def train_cfg(amp: bool = True, cmoe: bool = True, symmetry: bool = True, has_gaze: bool = True) -> dict:
    return {
        "num_steps_per_env": 4,
        "save_interval": 100,
        "obs_groups": {"actor": ["proprio"], "critic": ["proprio", "privileged"]},
        "algorithm": {
            "class_name": "taga.algorithms.taga_ppo:TagaPPO",
            "num_learning_epochs": 2,
            "num_mini_batches": 2,
            "learning_rate": 1e-3,
            "entropy_coef": 0.005,
            "amp_cfg": small_amp_cfg() if amp else None,
            "cmoe_cfg": small_cmoe_cfg() if cmoe else None,
            "roi_loss_coef": 1.0,
            "symmetry_cfg": symmetry_cfg() if symmetry else None,
        },
        "actor": {
            "class_name": FakeTagaActor,
            "has_gaze": has_gaze,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": [32]},
    }


def make_alg(seed: int = 0, **kw) -> tuple[TagaPPO, FakeVecEnv, dict]:
    torch.manual_seed(seed)
    env = FakeVecEnv(seed=seed)
    cfg = train_cfg(**kw)
    cfg["multi_gpu"] = None
    alg = TagaPPO.construct_algorithm(env.get_observations(), env, cfg, "cpu")
    return alg, env, cfg


def rollout(alg: TagaPPO, env: FakeVecEnv, steps: int) -> None:
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)


# ----------------------------------------------------------------------------------------------- L_roi
def test_roi_loss_hand_computed():
    roi = torch.tensor([[0.5, 0.5], [0.02, 0.5], [0.99, 0.97], [0.0, 1.0]], requires_grad=True)
    loss = roi_boundary_loss(roi, margin=0.05)
    # hinge sums per row: 0, 0.03, 0.04 + 0.02, 0.05 + 0.05 -> 0.19, over 2B = 8
    assert loss.item() == pytest.approx(0.19 / 8, abs=1e-7)
    loss.backward()
    expected = torch.tensor([[0.0, 0.0], [-1.0, 0.0], [1.0, 1.0], [-1.0, 1.0]]) / 8
    torch.testing.assert_close(roi.grad, expected)
    assert roi_boundary_loss(torch.full((7, 2), 0.05)).item() == 0.0  # on the margin: no penalty
    with pytest.raises(ValueError, match=r"\(B, 2\)"):
        roi_boundary_loss(torch.zeros(3, 3))


# ----------------------------------------------------------------------------------------------- CMoE
@pytest.mark.parametrize("clustered", [False, True])
def test_sinkhorn_marginals_are_uniform(clustered):
    g = torch.Generator().manual_seed(1)
    cfg = CmoeCfg()
    b, k, d = 256, cfg.num_prototypes, 32
    if clustered:  # a few tight clusters: the unbalanced case Sinkhorn exists for
        centres = torch.randn(3, d, generator=g)
        e = centres[torch.randint(0, 3, (b,), generator=g)] + 0.05 * torch.randn(b, d, generator=g)
    else:
        e = torch.randn(b, d, generator=g)
    c = nn.functional.normalize(torch.randn(k, d, generator=g), dim=-1)
    scores = (nn.functional.normalize(e, dim=-1) @ c.T).requires_grad_(True)
    q = sinkhorn_knopp(scores, cfg.sinkhorn_iters, cfg.sinkhorn_epsilon)
    assert not q.requires_grad
    assert q.shape == (b, k) and torch.all(q >= 0)
    torch.testing.assert_close(q.sum(1), torch.ones(b), atol=1e-3, rtol=0)  # each sample: one unit of mass
    torch.testing.assert_close(q.sum(0) / (b / k), torch.ones(k), atol=1e-3, rtol=0)  # each prototype: B/K


def test_contrastive_loss_matches_the_paper_formula():
    g = torch.Generator().manual_seed(2)
    b, k, d, temp = 5, 3, 4, 0.2
    e_g, e_h, c = torch.randn(b, d, generator=g), torch.randn(b, d, generator=g), torch.randn(k, d, generator=g)
    loss = cmoe_contrastive_loss(e_g, e_h, c, temp, sinkhorn_iters=20, sinkhorn_epsilon=0.05)
    n = lambda x: x / x.norm(dim=-1, keepdim=True)  # noqa: E731
    cn = n(c)
    total = 0.0
    for i in range(b):
        # Q of each embedding is its row of the batch assignment; P is a plain softmax over the prototypes
        q_g = sinkhorn_knopp(n(e_g) @ cn.T, 20, 0.05)[i]
        q_h = sinkhorn_knopp(n(e_h) @ cn.T, 20, 0.05)[i]
        log_p_g = torch.log(torch.softmax(n(e_g[i]) @ cn.T / temp, dim=-1))
        log_p_h = torch.log(torch.softmax(n(e_h[i]) @ cn.T / temp, dim=-1))
        total += (q_g @ log_p_h + q_h @ log_p_g).item()
    assert loss.item() == pytest.approx(-total / (2 * b * k), rel=1e-5)


def test_contrastive_loss_falls_with_learnable_embeddings():
    torch.manual_seed(3)
    b, k, d = 64, 8, 16
    e_g = nn.Parameter(torch.randn(b, d))
    e_h = nn.Parameter(torch.randn(b, d))
    protos = nn.Parameter(torch.randn(k, d))
    cfg = CmoeCfg(num_prototypes=k)
    opt = torch.optim.Adam([e_g, e_h, protos], lr=0.05)

    def loss_fn():
        return cmoe_contrastive_loss(e_g, e_h, protos, cfg.temperature, cfg.sinkhorn_iters, cfg.sinkhorn_epsilon)

    first = loss_fn().item()
    assert first > math.log(k) / k  # unrelated random embeddings: worse than the uniform cross-entropy (over K)
    for _ in range(200):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    assert loss_fn().item() < 0.5 * first


def test_cmoe_head_uses_the_height_channel():
    head = CmoeHead(CmoeCfg(num_prototypes=4, terrain_hidden_dims=(16,)), embed_dim=GATE_DIM)
    scan = torch.randn(10, *layout.SCAN_SHAPE)
    out = head.terrain_encoder(scan)
    scan2 = scan.clone()
    scan2[:, :2] += 1.0  # x, y channels are not read with terrain_input="z"
    torch.testing.assert_close(head.terrain_encoder(scan2), out)
    loss = head(torch.randn(10, GATE_DIM, requires_grad=True), scan)
    loss.backward()
    assert head.prototypes.grad is not None and all(p.grad is not None for p in head.terrain_encoder.parameters())


# ------------------------------------------------------------------------------------------------ mirror
def test_mirror_twice_is_identity_for_every_group_and_actions():
    obs = random_obs(7, torch.Generator().manual_seed(4))
    assert set(obs.keys()) == set(MIRRORS)
    once = mirror_obs(obs)
    twice = mirror_obs(once)
    for key in obs.keys():
        assert not torch.equal(once[key], obs[key]), key  # the mirror does change every group
        torch.testing.assert_close(twice[key], obs[key], rtol=0, atol=0)
    a = torch.randn(7, g1.NUM_JOINTS)
    torch.testing.assert_close(mirror_actions(mirror_actions(a)), a, rtol=0, atol=0)


def test_mirror_of_the_default_pose_is_itself():
    q0 = g1.default_joint_pos()
    torch.testing.assert_close(g1.mirror_joints(q0), q0, rtol=0, atol=0)


def test_mirror_group_semantics():
    n = 2
    obs = random_obs(n, torch.Generator().manual_seed(5))
    m = mirror_obs(obs)
    # proprio: every frame's left knee offset becomes the right knee's; yaw rate and commanded v_y flip
    frames, mframes = obs["proprio"].view(n, 5, 96), m["proprio"].view(n, 5, 96)
    lk, rk = g1.JOINT_NAMES.index("left_knee_joint"), g1.JOINT_NAMES.index("right_knee_joint")
    torch.testing.assert_close(mframes[..., layout.JOINT_POS][..., rk], frames[..., layout.JOINT_POS][..., lk])
    lr = g1.JOINT_NAMES.index("left_hip_roll_joint")
    rr = g1.JOINT_NAMES.index("right_hip_roll_joint")
    torch.testing.assert_close(mframes[..., layout.PREV_ACTION][..., rr], -frames[..., layout.PREV_ACTION][..., lr])
    torch.testing.assert_close(mframes[..., layout.ANG_VEL][..., 2], -frames[..., layout.ANG_VEL][..., 2])
    torch.testing.assert_close(mframes[..., layout.COMMAND][..., 1], -frames[..., layout.COMMAND][..., 1])
    torch.testing.assert_close(mframes[..., layout.COMMAND][..., 0], frames[..., layout.COMMAND][..., 0])
    # height scan: a symmetric grid maps to itself in x and y; heights move to the mirrored column
    idx = torch.arange(layout.SCAN_SIZE, dtype=torch.float32) - layout.SCAN_SIZE // 2
    scan = torch.zeros(1, *layout.SCAN_SHAPE)
    scan[0, 0] = idx.view(-1, 1).expand(21, 21) * 0.1
    scan[0, 1] = idx.view(1, -1).expand(21, 21) * 0.1
    scan[0, 2] = torch.randn(21, 21)
    ms = MIRRORS["height_scan"](scan)
    torch.testing.assert_close(ms[0, :2], scan[0, :2])
    torch.testing.assert_close(ms[0, 2, :, 3], scan[0, 2, :, 17])
    # depth: left-right flip of the image
    torch.testing.assert_close(m["depth"][..., 0], obs["depth"][..., -1])
    # privileged: v_y flips, height stays, contact flags swap
    p, mp = obs["privileged"], m["privileged"]
    torch.testing.assert_close(mp[:, 1], -p[:, 1])
    torch.testing.assert_close(mp[:, 3], p[:, 3])
    torch.testing.assert_close(mp[:, 4:6], p[:, [5, 4]])
    # amp: joint offsets mirrored like proprio
    torch.testing.assert_close(m["amp"][:, AMP_JOINT_POS][:, rk], obs["amp"][:, AMP_JOINT_POS][:, lk])


def test_data_augmentation_contract():
    obs = random_obs(3)
    a = torch.randn(3, g1.NUM_JOINTS)
    obs_aug, a_aug = g1_data_augmentation(env=None, obs=obs, actions=a)
    assert obs_aug.batch_size == torch.Size([6]) and a_aug.shape == (6, 29)
    torch.testing.assert_close(obs_aug["proprio"][:3], obs["proprio"])  # originals first
    torch.testing.assert_close(a_aug[3:], g1.mirror_joints(a))
    assert g1_data_augmentation(env=None, obs=None, actions=a)[0] is None
    assert g1_data_augmentation(env=None, obs=obs, actions=None)[1] is None
    bad = TensorDict({"proprio": obs["proprio"], "lidar": torch.zeros(3, 5)}, batch_size=[3])
    with pytest.raises(ValueError, match="lidar"):
        g1_data_augmentation(env=None, obs=bad, actions=None)
    with pytest.raises(ValueError, match="proprio"):
        mirror_obs(TensorDict({"proprio": torch.zeros(3, 96)}, batch_size=[3]))


# ------------------------------------------------------------------------------------------------ AMP
def test_lsgan_style_reward_is_in_unit_interval():
    d = torch.linspace(-20, 20, 4001)
    r = lsgan_style_reward(d)
    assert r.min().item() == 0.0 and r.max().item() == pytest.approx(1.0)
    assert lsgan_style_reward(torch.tensor(1.0)).item() == 1.0 and lsgan_style_reward(torch.tensor(-1.0)).item() == 0.0
    disc = AmpDiscriminator(hidden_dims=(16,))
    with torch.no_grad():
        disc.logit.weight.mul_(50.0)  # a saturating discriminator still gives rewards in [0, 1]
    r = disc.style_reward(10.0 * torch.randn(500, 2 * AMP_DIM))
    assert r.min() >= 0.0 and r.max() <= 1.0 and r.std() > 0


def test_discriminator_separates_reference_from_policy():
    torch.manual_seed(6)
    disc = AmpDiscriminator(hidden_dims=(32, 32))
    opt = torch.optim.Adam(disc.param_groups(1e-4, 1e-2), lr=1e-3)
    ref = lambda n: torch.randn(n, 2 * AMP_DIM) * 0.5 + 1.0  # noqa: E731
    pol = lambda n: torch.randn(n, 2 * AMP_DIM) * 0.5 - 1.0  # noqa: E731
    for _ in range(100):
        r, p = ref(128), pol(128)
        disc.update_normalization(torch.cat((r, p)))
        out = disc.loss(r, p, grad_penalty_coef=10.0)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    out = disc.loss(ref(512), pol(512), 10.0)
    assert out["acc_expert"] > 0.95 and out["acc_policy"] > 0.95
    assert disc.style_reward(ref(256)).mean() > disc.style_reward(pol(256)).mean() + 0.5


def test_replay_buffer_is_circular():
    buf = ReplayBuffer(capacity=5, dim=2)
    buf.push(torch.arange(6.0).view(3, 2))
    assert len(buf) == 3
    buf.push(torch.arange(6.0, 14.0).view(4, 2))
    assert len(buf) == 5 and buf.ptr == 2
    torch.testing.assert_close(buf.last(5)[:, 0], torch.tensor([4.0, 6.0, 8.0, 10.0, 12.0]))
    samples = buf.sample(200, torch.Generator().manual_seed(0))
    assert set(samples[:, 0].tolist()) <= {4.0, 6.0, 8.0, 10.0, 12.0}
    buf.push(torch.arange(20.0).view(10, 2))  # more rows than the capacity: the newest win
    torch.testing.assert_close(buf.last(5)[:, 0], torch.tensor([10.0, 12.0, 14.0, 16.0, 18.0]))


def test_amp_pairs_never_use_a_post_reset_state():
    alg, env, _ = make_alg()
    obs0 = random_obs(env.num_envs)
    obs1 = random_obs(env.num_envs)
    terminal = torch.randn(env.num_envs, AMP_DIM)
    dones = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    rewards = torch.randn(env.num_envs)
    extras = {"time_outs": torch.zeros(env.num_envs), "terminal_amp": terminal}
    assert alg.amp_gate == 0.0  # the walk gate keeps the style reward off until the policy walks
    alg.amp_gate = 0.7
    with torch.inference_mode():
        alg.act(obs0)
        alg.process_env_step(obs1, rewards, dones, extras)
    pairs = alg.amp_replay.last(env.num_envs)
    done = dones.bool()
    torch.testing.assert_close(pairs[:, :AMP_DIM], obs0["amp"])
    torch.testing.assert_close(pairs[done, AMP_DIM:], terminal[done])
    torch.testing.assert_close(pairs[~done, AMP_DIM:], obs1["amp"][~done])
    # r~ = r_env + eta g r_AMP went into the storage
    expected = rewards + alg.amp_cfg.reward_coef * 0.7 * alg.discriminator.style_reward(pairs)
    torch.testing.assert_close(alg.storage.rewards[0, :, 0], expected)
    # a reset without the terminal state is refused
    with torch.inference_mode(), pytest.raises(KeyError, match="terminal_amp"):
        alg.act(obs1)
        alg.process_env_step(obs0, rewards, dones, {"time_outs": torch.zeros(env.num_envs)})


def test_walk_gate_follows_the_walked_share_of_the_commanded_distance():
    alg, env, _ = make_alg()
    cfg = alg.amp_cfg  # walk_gate 0.5, momentum 0.9
    dones = torch.tensor([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])

    def rollout_with(walked: float, commanded: float, steps: int = 2) -> dict:
        for _ in range(steps):
            with torch.inference_mode():
                obs = random_obs(env.num_envs)
                alg.act(obs)
                log = {"Episode_Distance/walked_m": torch.tensor(walked), "Episode_Distance/commanded_m": torch.tensor(commanded)}
                extras = {"time_outs": torch.zeros(env.num_envs), "terminal_amp": torch.randn(env.num_envs, AMP_DIM), "log": log}
                alg.process_env_step(random_obs(env.num_envs), torch.zeros(env.num_envs), dones, extras)
        alg.storage.clear()
        sums = alg._walk_sums.clone()
        alg._update_walk_gate()
        return sums

    sums = rollout_with(1.0, 4.0)  # rho = 0.25: target min(1, 0.25 / 0.5) = 0.5
    torch.testing.assert_close(sums, torch.tensor([4.0, 16.0]))  # 2 steps x 2 ended episodes
    assert alg.amp_gate == pytest.approx((1 - cfg.walk_gate_momentum) * 0.5)
    g = alg.amp_gate
    rollout_with(6.0, 4.0)  # rho = 1.5: target capped at 1
    assert alg.amp_gate == pytest.approx(cfg.walk_gate_momentum * g + (1 - cfg.walk_gate_momentum))
    g = alg.amp_gate
    rollout_with(0.0, 0.0)  # nothing commanded: the gate holds
    assert alg.amp_gate == g
    # saved and loaded with the learner
    saved = alg.save()
    assert saved["amp_gate"] == pytest.approx(g)
    other, _, _ = make_alg()
    other.load(saved, None, strict=True)
    assert other.amp_gate == pytest.approx(g)
    # walk_gate None: the paper's fixed eta
    cfg_fixed = train_cfg()
    cfg_fixed["algorithm"]["amp_cfg"] = small_amp_cfg(walk_gate=None)
    cfg_fixed["multi_gpu"] = None
    fixed = TagaPPO.construct_algorithm(env.get_observations(), env, cfg_fixed, "cpu")
    assert fixed.amp_gate == 1.0


# ----------------------------------------------------------------------------------------------- TagaPPO
KL_TRACE_KEYS = {"kl_first", "kl_mean", "kl_max", "kl_last", "lr_min", "lr_max", "update_fraction"}


def test_update_end_to_end_reports_every_term():
    alg, env, cfg = make_alg()
    assert alg.symmetry is not None and alg.use_roi_loss and alg.cmoe is not None
    # the prototypes and terrain encoder are trained by the policy optimiser
    opt_params = {id(p) for group in alg.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in opt_params for p in alg.cmoe.parameters())
    assert not any(id(p) in opt_params for p in alg.discriminator.parameters())
    before = {k: v.clone() for k, v in alg.discriminator.state_dict().items()}
    protos = alg.cmoe.prototypes.detach().clone()
    rollout(alg, env, cfg["num_steps_per_env"])
    loss = alg.update()
    expected = {
        "surrogate", "value", "entropy", "symmetry", "mirror_in_clip", "con", "roi", "gate_entropy",
        "amp_disc", "amp_grad_pen", "disc_acc_policy", "disc_acc_expert", "amp_reward", "amp_gate",
    } | KL_TRACE_KEYS  # fmt: skip
    assert set(loss) == expected
    assert loss["kl_first"] == 0.0  # the first mini-batch is measured before any gradient step
    assert all(math.isfinite(v) for v in loss.values()), loss
    assert 0.0 <= loss["amp_reward"] <= 1.0
    assert 0.0 <= loss["disc_acc_policy"] <= 1.0 and 0.0 <= loss["disc_acc_expert"] <= 1.0
    assert loss["roi"] > 0.0  # the fake actor's gaze saturates at the scan edges
    assert not torch.allclose(alg.cmoe.prototypes, protos)
    torch.testing.assert_close(alg.cmoe.prototypes.norm(dim=-1), torch.ones(4))
    assert any(not torch.equal(before[k], v) for k, v in alg.discriminator.state_dict().items())
    assert len(alg.amp_replay) == env.num_envs * cfg["num_steps_per_env"]


def test_mirror_in_clip_tells_an_inert_mirror_from_a_working_one():
    """The mirrored samples' importance ratio pi(M a | M s) / pi_old(a | s) is 1 for a symmetric policy (here: a
    constant zero mean, one std for every joint) and about 0 for a random policy with a small std, whose mirrored
    actions lie far outside its distribution: the augmentation then gives no gradient (docs/results.md 2n)."""
    fractions = {}
    for name, std in (("symmetric", 1.0), ("asymmetric", 0.05)):
        alg, env, cfg = make_alg(amp=False, cmoe=False)
        alg.actor.distribution.std_param.data.fill_(std)
        alg.learning_rate = 1e-7  # the policy stays the one measured: the ratio moves by the mirror alone
        for group in alg.optimizer.param_groups:
            group["lr"] = 1e-7
        if name == "symmetric":
            last = alg.actor.mlp[-1]
            last.weight.data.zero_()
            last.bias.data.zero_()
        rollout(alg, env, cfg["num_steps_per_env"])
        fractions[name] = alg.update()["mirror_in_clip"]
    assert fractions["symmetric"] > 0.9
    assert fractions["asymmetric"] < 0.05


def test_variants_without_amp_cmoe_gaze_or_symmetry():
    alg, env, cfg = make_alg(amp=False, cmoe=False, symmetry=False, has_gaze=False)
    assert alg.discriminator is None and alg.cmoe is None and not alg.use_roi_loss
    rollout(alg, env, cfg["num_steps_per_env"])
    loss = alg.update()
    assert set(loss) - KL_TRACE_KEYS == {"surrogate", "value", "entropy", "gate_entropy"}
    assert "cmoe_state_dict" not in alg.save() and "discriminator_state_dict" not in alg.save()


def test_checkpoint_round_trip_restores_new_parts_exactly():
    alg, env, cfg = make_alg(seed=0)
    rollout(alg, env, cfg["num_steps_per_env"])
    alg.update()
    saved = copy.deepcopy(alg.save())
    fresh, _, _ = make_alg(seed=1)
    assert not torch.equal(fresh.cmoe.prototypes, alg.cmoe.prototypes)
    fresh.load(saved, load_cfg=None, strict=True)
    for name, a, b in (
        ("discriminator", alg.discriminator, fresh.discriminator),
        ("cmoe", alg.cmoe, fresh.cmoe),
        ("actor", alg.actor, fresh.actor),
    ):
        sa, sb = a.state_dict(), b.state_dict()
        assert sa.keys() == sb.keys()
        for key in sa:
            assert torch.equal(sa[key], sb[key]), f"{name}.{key}"
    assert fresh.disc_optimizer.state_dict()["state"].keys() == alg.disc_optimizer.state_dict()["state"].keys()
    # a load_cfg written for plain PPO (stage-2 fine-tuning) still restores the new parts
    third, _, _ = make_alg(seed=2)
    third.load(saved, load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False}, strict=True)
    assert torch.equal(third.cmoe.prototypes, alg.cmoe.prototypes)
    assert all(torch.equal(v, alg.discriminator.state_dict()[k]) for k, v in third.discriminator.state_dict().items())
    # a checkpoint without CMoE cannot silently leave the prototypes untrained
    plain, _, _ = make_alg(cmoe=False)
    with pytest.raises((KeyError, ValueError), match="CMoE"):
        fresh.load(plain.save(), load_cfg=None, strict=True)
    with pytest.raises(KeyError, match="cmoe_state_dict"):
        fresh.load(plain.save(), load_cfg={"actor": True, "cmoe": True}, strict=True)
    fresh.load(plain.save(), load_cfg={"actor": True}, strict=True)  # not asked for, not there: skipped


def test_on_policy_runner_trains_saves_and_loads(tmp_path):
    torch.manual_seed(7)
    env = FakeVecEnv(seed=7)
    runner = OnPolicyRunner(env, train_cfg(), log_dir=str(tmp_path), device="cpu")
    assert isinstance(runner.alg, TagaPPO)
    runner.learn(num_learning_iterations=2)
    ckpts = sorted(tmp_path.glob("model_*.pt"))
    assert ckpts
    other = OnPolicyRunner(FakeVecEnv(seed=8), train_cfg(), log_dir=None, device="cpu")
    other.load(str(ckpts[-1]))
    for key, value in runner.alg.discriminator.state_dict().items():
        assert torch.equal(value, other.alg.discriminator.state_dict()[key]), key


def test_config_dataclasses_round_trip_and_reject_unknown_keys():
    assert AmpCfg.from_dict(AmpCfg(reward_coef=0.1).to_dict()) == AmpCfg(reward_coef=0.1)
    assert CmoeCfg.from_dict(CmoeCfg(num_prototypes=8).to_dict()).num_prototypes == 8
    with pytest.raises(ValueError, match="reward_scale"):
        AmpCfg.from_dict({"reward_scale": 1.0})
    with pytest.raises(ValueError, match="protos"):
        CmoeCfg.from_dict({"protos": 3})


def test_discriminator_ignores_entries_the_reference_never_moves():
    from taga.algorithms.amp import AmpDiscriminator
    from taga.algorithms.motion import MotionLibrary
    from taga.algorithms.reference_motion import default_motion_dir
    from taga.common.amp import AMP_DIM, AMP_JOINT_POS
    from taga.common import g1

    lib = MotionLibrary(default_motion_dir())
    mask = lib.animated_entries(1e-4)
    hip_roll = AMP_JOINT_POS.start + g1.JOINT_NAMES.index("left_hip_roll_joint")
    knee = AMP_JOINT_POS.start + g1.JOINT_NAMES.index("left_knee_joint")
    assert mask[hip_roll] == 0 and mask[knee] == 1  # the default gait set is sagittal only
    d = AmpDiscriminator(AMP_DIM)
    d.set_input_mask(mask)
    pairs = lib.sample_amp_pairs(8)
    moved = pairs.clone()
    moved[:, hip_roll] += 0.5
    assert torch.allclose(d(pairs), d(moved))
    moved[:, knee] += 0.5
    assert not torch.allclose(d(pairs), d(moved))


def test_default_reference_set_leaves_out_the_standing_clip_unless_asked():
    from pathlib import Path

    alg, _, _ = make_alg()  # AmpCfg defaults: motion_dir None, default_stand_clip False
    assert sorted(Path(f).stem for f in alg.motion_library.files) == ["walk_0p5", "walk_1p0", "walk_1p5"]
    cfg = train_cfg()
    cfg["algorithm"]["amp_cfg"] = small_amp_cfg(default_stand_clip=True)
    cfg["multi_gpu"] = None
    env = FakeVecEnv()
    with_stand = TagaPPO.construct_algorithm(env.get_observations(), env, cfg, "cpu")
    assert sorted(Path(f).stem for f in with_stand.motion_library.files) == ["stand", "walk_0p5", "walk_1p0", "walk_1p5"]
    # standing frames: every joint velocity of the standing clip is 0, none of the walking clips' sampled pairs is
    from taga.common.amp import AMP_JOINT_VEL

    walk_pairs = alg.motion_library.sample_amp_pairs(256)
    assert bool((walk_pairs[:, AMP_JOINT_VEL].abs().amax(dim=-1) > 1e-3).all())


def test_instance_noise_trains_on_noisy_inputs_but_reports_clean_accuracy():
    from taga.algorithms.amp import AmpDiscriminator
    from taga.common.amp import AMP_DIM

    torch.manual_seed(0)
    reference = torch.randn(256, 2 * AMP_DIM)
    policy = torch.randn(256, 2 * AMP_DIM) + 0.3
    d = AmpDiscriminator(AMP_DIM, (32,))
    d.update_normalization(torch.cat((reference, policy)))
    clean = d.loss(reference, policy, 10.0)
    noisy = d.loss(reference, policy, 10.0, input_noise_std=1.0)
    assert not torch.allclose(clean["disc"], noisy["disc"])  # the noise reaches the training inputs
    with torch.no_grad():
        assert noisy["acc_policy"] == (d(policy) < 0).float().mean()  # accuracy is that of the clean inputs
        assert noisy["acc_expert"] == (d(reference) > 0).float().mean()
    zero = torch.zeros(AMP_DIM)
    d.set_input_mask(zero)  # masked entries get no noise either: a fully masked D sees constants
    a, b = d.loss(reference, policy, 0.0, input_noise_std=1.0), d.loss(reference, policy, 0.0, input_noise_std=1.0)
    assert torch.allclose(a["disc"], b["disc"])


def test_per_update_kl_schedule_stops_early_and_adapts_once():
    """kl_adapt='update': one rate for the whole update; a mini-batch whose KL to the rollout policy exceeds
    KL_STOP x desired_kl ends the update unstepped; the rate is then adapted once by rsl-rl's rule."""
    from taga.algorithms.ppo import KL_STOP, adapted_lr

    alg, env, cfg = make_alg()
    alg.kl_adapt = "update"
    alg.desired_kl = 1e-4  # so small that a rate of 1e-2 overshoots within the first steps
    alg.learning_rate = 1e-2
    for g in alg.optimizer.param_groups:
        g["lr"] = 1e-2
    rollout(alg, env, cfg["num_steps_per_env"])
    loss = alg.update()
    total = alg.num_learning_epochs * alg.num_mini_batches
    assert loss["lr_min"] == loss["lr_max"] == 1e-2  # every stepped mini-batch used the update's one rate
    assert loss["kl_last"] > KL_STOP * 1e-4 and loss["update_fraction"] < 1.0  # stopped early ...
    assert round(loss["update_fraction"] * total) >= 1  # ... after at least one step (the first KL is 0)
    assert alg.learning_rate == adapted_lr(1e-2, loss["kl_last"], 1e-4) == 1e-2 / 1.5
    assert all(g["lr"] == alg.learning_rate for g in alg.optimizer.param_groups)


# ------------------------------------------------------------------------------- perception step size
def make_scaled_alg(scale: float, seed: int = 0) -> tuple[TagaPPO, FakeVecEnv]:
    torch.manual_seed(seed)
    env = FakeVecEnv(seed=seed)
    cfg = train_cfg()
    cfg["algorithm"]["perception_lr_scale"] = scale
    cfg["multi_gpu"] = None
    return TagaPPO.construct_algorithm(env.get_observations(), env, cfg, "cpu"), env


def _moments_by_name(alg: TagaPPO) -> dict[str, torch.Tensor]:
    names = {id(p): f"actor.{n}" for n, p in alg.actor.named_parameters()}
    names.update({id(p): f"critic.{n}" for n, p in alg.critic.named_parameters()})
    names.update({id(p): f"cmoe.{n}" for n, p in alg.cmoe.named_parameters()})
    return {names[id(p)]: alg.optimizer.state[p]["exp_avg_sq"].clone()
            for g in alg.optimizer.param_groups for p in g["params"] if p in alg.optimizer.state}


def test_perception_lr_scale_steps_the_perception_path_at_its_multiple():
    alg, env = make_scaled_alg(10.0)
    groups = alg.optimizer.param_groups
    assert len(groups) == 3  # actor + critic without perception, the CMoE head, perception
    assert {id(p) for p in groups[2]["params"]} == {id(p) for p in alg.actor.aux_head.parameters()}
    assert not {id(p) for p in groups[2]["params"]} & {id(p) for p in groups[0]["params"]}
    rollout(alg, env, 4)
    alg.update()
    base = alg.learning_rate
    assert [g["lr"] for g in groups] == [base, base, pytest.approx(10.0 * base)]
    alg._set_learning_rate(2e-4)
    assert [g["lr"] for g in alg.optimizer.param_groups] == [2e-4, 2e-4, pytest.approx(2e-3)]
    plain, _ = make_scaled_alg(1.0)
    assert len(plain.optimizer.param_groups) == 2  # rsl-rl's layout: actor + critic, then the CMoE head
    with pytest.raises(ValueError, match="positive"):
        make_scaled_alg(0.0)


def test_perception_lr_scale_needs_perception_parameters(monkeypatch):
    monkeypatch.setattr(FakeTagaActor, "perception_parameters", lambda self: [])
    with pytest.raises(ValueError, match="perception parameters"):
        make_scaled_alg(10.0)


def test_checkpoints_hold_the_optimizer_state_in_one_layout_whatever_the_perception_group():
    scaled, env = make_scaled_alg(10.0)
    rollout(scaled, env, 4)
    scaled.update()
    moments = _moments_by_name(scaled)
    saved = scaled.save()
    assert [len(g["params"]) for g in saved["optimizer_state_dict"]["param_groups"]] == \
        [len(g["params"]) for g in make_scaled_alg(1.0)[0].optimizer.param_groups]
    assert all("lr_scale" not in g for g in saved["optimizer_state_dict"]["param_groups"])
    for scale in (1.0, 10.0):  # into a run without the group, and back into one with it
        other, _ = make_scaled_alg(scale, seed=1)
        other.load(saved, None, strict=True)
        got = _moments_by_name(other)
        assert got.keys() == moments.keys()
        assert all(torch.equal(got[k], moments[k]) for k in moments)
        lrs = [g["lr"] for g in other.optimizer.param_groups]
        assert lrs[0] == saved["learning_rate"] and lrs[-1] == pytest.approx(scale * saved["learning_rate"])
