"""Tests of taga.modules: TAGA actor variants, critic, gaze crop, attention, MoE, inspection, export, rsl-rl wiring."""

from __future__ import annotations

import copy
import math
import types

import numpy as np
import pytest
import torch
import torch.nn as nn
from tensordict import TensorDict

from taga.modules import VARIANTS, TagaActor, TagaConfig, TagaCritic, export_actor
from taga.modules.layers import MoEDecoder, PointCrossAttention, ScanCrop

torch.set_num_threads(1)

M, K, NA = 21, 11, 29
DIST = {"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"}
GROUPS = {"actor": ["proprio", "depth", "height_scan"], "critic": ["privileged", "proprio", "height_scan"]}


def make_obs(b: int = 6, seed: int = 0, depth: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    d = {
        "proprio": torch.randn(b, 480, generator=g),
        "height_scan": torch.randn(b, 3, M, M, generator=g),
        "privileged": torch.randn(b, 6, generator=g),
        "amp": torch.randn(b, 68, generator=g),
    }
    if depth:
        d["depth"] = torch.rand(b, 1, 36, 64, generator=g)
    return TensorDict(d, batch_size=[b])


def make_actor(variant: str = "taga", obs: TensorDict | None = None, groups=None, **kw) -> TagaActor:
    torch.manual_seed(0)
    obs = make_obs() if obs is None else obs
    return TagaActor(obs, groups or GROUPS, "actor", NA, distribution_cfg=dict(DIST), variant=variant, **kw)


def index_scan(dtype=torch.float64) -> torch.Tensor:
    """(1, 3, M, M) scan with distinct values: h[c, i, j] = c * M * M + i * M + j."""
    c, i, j = torch.meshgrid(torch.arange(3), torch.arange(M), torch.arange(M), indexing="ij")
    return (c * M * M + i * M + j).to(dtype).unsqueeze(0)


# ------------------------------------------------------------------------------------------------ shapes / ranges
@pytest.mark.parametrize("variant", VARIANTS)
def test_forward_shapes_ranges_and_aux(variant):
    obs = make_obs(7)
    actor = make_actor(variant, obs)
    out = actor(obs, stochastic_output=True)
    assert out.shape == (7, NA)
    assert actor.get_output_log_prob(out).shape == (7,)
    mean = actor(obs)
    assert mean.shape == (7, NA) and torch.isfinite(mean).all()

    aux = actor.last_aux
    assert set(aux) == {"roi", "gate_embedding", "gate_weights"}
    assert aux["roi"].shape == (7, 2)
    assert ((aux["roi"] >= 0) & (aux["roi"] <= 1)).all()
    assert aux["gate_embedding"].shape == (7, actor.gate_embed_dim)
    assert aux["gate_weights"].shape == (7, 5)
    torch.testing.assert_close(aux["gate_weights"].sum(-1), torch.ones(7))
    assert aux["gate_embedding"].requires_grad and aux["gate_weights"].requires_grad
    assert actor.has_gaze == (variant != "fullscan")
    assert actor.gaze_learnable == (variant in ("taga", "hs_only"))
    if variant == "fullscan":
        torch.testing.assert_close(aux["roi"], torch.full((7, 2), 0.5))
    if variant == "inactive_gaze":
        torch.testing.assert_close(aux["roi"], torch.full((7, 2), 0.5))
    if actor.gaze_learnable:
        assert aux["roi"].requires_grad and aux["roi"].grad_fn is not None


def test_aux_is_live_and_from_latest_forward():
    actor = make_actor()
    obs1, obs2 = make_obs(4, seed=1), make_obs(5, seed=2)
    actor(obs1)
    first = actor.last_aux
    actor(obs2)
    assert actor.last_aux["roi"].shape[0] == 5 and first["roi"].shape[0] == 4
    # gate embedding and roi carry gradient back into the gating network and f_roi
    actor.zero_grad()
    (actor.last_aux["gate_embedding"].square().sum() + actor.last_aux["roi"].sum()).backward()
    assert actor.net.decoder.gate_hidden[0].weight.grad.abs().sum() > 0
    assert actor.net.f_roi[0].weight.grad.abs().sum() > 0


def test_paper_sizes_in_config():
    cfg = TagaConfig()
    assert (cfg.embed_dim, cfg.crop_size, cfg.scan_size, cfg.num_experts) == (128, 11, 21, 5)
    actor = make_actor()
    obs = make_obs(3)
    assert actor.get_latent(obs).shape == (3, 256)
    ins = actor.inspect(obs)
    assert ins["crop_points"].shape == (3, 3, K, K)


# ---------------------------------------------------------------------------------------------------- gradients
@pytest.mark.parametrize("variant", ["taga", "hs_only"])
def test_action_loss_reaches_f_roi_through_crop(variant):
    obs = make_obs(8)
    actor = make_actor(variant, obs)
    actor.zero_grad()
    actor(obs).square().sum().backward()
    for name, p in actor.net.f_roi.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    # f_roi's only route to the action is the crop: a spatially constant scan gives r no influence
    flat = obs.clone()
    flat["height_scan"] = torch.ones_like(flat["height_scan"]) * torch.tensor([0.3, -0.2, -0.7]).view(1, 3, 1, 1)
    actor.zero_grad()
    actor(flat).square().sum().backward()
    for name, p in actor.net.f_roi.named_parameters():
        assert p.grad is None or p.grad.abs().max() < 1e-6, name


# -------------------------------------------------------------------------------------------- Appendix B crop
def appendix_b_crop(scan: torch.Tensor, u: int, v: int) -> torch.Tensor:
    """Cells |i-u| <= K/2, |j-v| <= K/2, indices clamped to the scan (the border padding at the edge)."""
    half = K // 2
    ii = torch.clamp(torch.arange(u - half, u + half + 1), 0, M - 1)
    jj = torch.clamp(torch.arange(v - half, v + half + 1), 0, M - 1)
    return scan[:, :, ii][:, :, :, jj]


@pytest.mark.parametrize("dtype,atol", [(torch.float64, 1e-9), (torch.float32, 2.5e-4)])
def test_crop_equals_appendix_b_where_r_lands_on_a_cell(dtype, atol):
    crop = ScanCrop(M, K)
    scan = index_scan(dtype)
    uv = torch.stack(torch.meshgrid(torch.arange(M), torch.arange(M), indexing="ij"), -1).reshape(-1, 2)
    roi = ((uv.to(dtype) + 0.5) / M)  # centre of cell (u, v)
    assert torch.equal(torch.floor(roi * M).long(), uv)
    out = crop(scan.expand(len(uv), -1, -1, -1), roi)
    assert out.shape == (len(uv), 3, K, K)
    expected = torch.cat([appendix_b_crop(scan, int(u), int(v)) for u, v in uv])
    assert (out - expected).abs().max().item() <= atol
    # interior crops are exactly Appendix B's set with i along rows (r_x) and j along columns (r_y)
    u, v = 7, 13
    k = int(torch.nonzero((uv[:, 0] == u) & (uv[:, 1] == v))[0])
    got = out[k, 0].round().long()
    assert torch.equal(got // M, torch.arange(u - 5, u + 6).view(-1, 1).expand(K, K))
    assert torch.equal(got % M, torch.arange(v - 5, v + 6).view(1, -1).expand(K, K))


def test_crop_centre_rounds_to_floor_index_for_any_r():
    crop = ScanCrop(M, K)
    roi = torch.rand(500, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    cells = crop.cell_centres(roi)
    centre = cells[:, K // 2, K // 2]
    assert torch.equal(torch.round(centre).long(), torch.floor(roi * M).long())
    # bilinear samples lie within half a cell of Appendix B's cells, so the crop is close to it on a smooth scan
    scan = index_scan(torch.float64)
    out = crop(scan.expand(len(roi), -1, -1, -1), roi)
    uv = torch.floor(roi * M).long()
    interior = ((uv >= 5) & (uv <= 15)).all(-1)
    expected = torch.cat([appendix_b_crop(scan, int(u), int(v)) for u, v in uv[interior]])
    # h changes by M per row and 1 per column: half a cell off is at most (M + 1) / 2
    assert (out[interior] - expected).abs().max() <= (M + 1) / 2 + 1e-9


def test_inactive_gaze_crops_centre_window_and_inspect_reports_it():
    obs = make_obs(2)
    actor = make_actor("inactive_gaze", obs)
    ins = actor.inspect(obs)
    torch.testing.assert_close(ins["crop_points"], obs["height_scan"][:, :, 5:16, 5:16], rtol=0, atol=1e-5)
    assert torch.equal(ins["crop_index"], torch.full((2, 2), 10))
    assert ins["crop_cells_valid"].all()
    torch.testing.assert_close(ins["crop_cells"][0, 0, 0], torch.tensor([5.0, 5.0]))
    torch.testing.assert_close(ins["crop_cells"][0, -1, -1], torch.tensor([15.0, 15.0]))


def test_fixed_roi_is_configurable_and_edge_uses_border():
    obs = make_obs(2)
    actor = make_actor("inactive_gaze", obs, fixed_roi=(0.5 / M, 20.5 / M))  # cell (0, 20): a corner
    ins = actor.inspect(obs)
    expected = appendix_b_crop(obs["height_scan"], 0, 20)
    torch.testing.assert_close(ins["crop_points"], expected, rtol=0, atol=1e-5)
    assert not ins["crop_cells_valid"].all() and ins["crop_cells_valid"].any()
    assert torch.equal(ins["crop_index"], torch.tensor([[0, 20], [0, 20]]))


# ------------------------------------------------------------------------------------------ attention and MoE
def test_point_attention_equals_torch_mha_and_weights_sum_to_one():
    torch.manual_seed(1)
    b, n, c, d, h = 4, 121, 32, 128, 4
    att = PointCrossAttention(c, d, h).double()
    mha = nn.MultiheadAttention(d, h, batch_first=True).double()
    with torch.no_grad():
        mha.in_proj_weight.copy_(torch.cat([att.q_proj.weight, att.k_proj.weight, att.v_proj.weight]))
        mha.in_proj_bias.copy_(torch.cat([att.q_proj.bias, att.k_proj.bias, att.v_proj.bias]))
        mha.out_proj.weight.copy_(att.out_proj.weight)
        mha.out_proj.bias.copy_(att.out_proj.bias)
    query = torch.randn(b, d, dtype=torch.float64)
    feats = torch.randn(b, n, c, dtype=torch.float64)
    out, w = att(query, feats, need_weights=True)
    e = att.embeddings(feats)
    ref, ref_w = mha(query[:, None], e, e, need_weights=True, average_attn_weights=True)
    torch.testing.assert_close(out, ref[:, 0], rtol=0, atol=1e-10)
    torch.testing.assert_close(w, ref_w[:, 0], rtol=0, atol=1e-12)
    torch.testing.assert_close(w.sum(-1), torch.ones(b, dtype=torch.float64))
    assert att(query, feats)[1] is None


def test_moe_is_gate_weighted_sum_of_experts():
    torch.manual_seed(2)
    moe = MoEDecoder(256, NA, 5, 64, (32,), "elu")
    x = torch.randn(9, 256)
    out, e_g, w = moe(x)
    torch.testing.assert_close(w.sum(-1), torch.ones(9))
    assert (w > 0).all() and e_g.shape == (9, 64)
    ref = sum(w[:, i : i + 1] * moe.experts[i](x) for i in range(5))
    torch.testing.assert_close(out, ref)


@pytest.mark.parametrize("variant", VARIANTS)
def test_inspect(variant):
    obs = make_obs(3)
    actor = make_actor(variant, obs)
    actor(obs)
    aux_before = actor.last_aux
    ins = actor.inspect(obs)
    assert actor.last_aux is aux_before
    n = M * M if variant == "fullscan" else K * K
    side = M if variant == "fullscan" else K
    assert ins["roi"].shape == (3, 2)
    assert ins["crop_points"].shape == (3, 3, side, side)
    assert ins["attention"].shape == (3, n)
    torch.testing.assert_close(ins["attention"].sum(-1), torch.ones(3))
    torch.testing.assert_close(ins["gate_weights"].sum(-1), torch.ones(3))
    assert ins["crop_cells"].shape == (3, side, side, 2)
    assert not any(t.requires_grad for t in ins.values() if isinstance(t, torch.Tensor))
    if variant != "fullscan":
        # the crop's points are the scan bilinearly sampled at the reported cells, clamped to the scan (border)
        torch.testing.assert_close(ins["crop_points"], manual_bilinear(obs["height_scan"], ins["crop_cells"]))
    else:
        torch.testing.assert_close(ins["crop_points"], obs["height_scan"])


def manual_bilinear(scan: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """Sample (B, C, M, M) at continuous (i, j) cells (B, K, K, 2), coordinates clamped to [0, M - 1]."""
    ic = cells[..., 0].clamp(0, M - 1)
    jc = cells[..., 1].clamp(0, M - 1)
    i0 = ic.floor().clamp(max=M - 2).long()
    j0 = jc.floor().clamp(max=M - 2).long()
    wi, wj = (ic - i0)[:, None], (jc - j0)[:, None]
    b = torch.arange(scan.shape[0]).view(-1, 1, 1)

    def at(i, j):
        return scan[b, :, i, j].permute(0, 3, 1, 2)

    return ((1 - wi) * (1 - wj) * at(i0, j0) + (1 - wi) * wj * at(i0, j0 + 1)
            + wi * (1 - wj) * at(i0 + 1, j0) + wi * wj * at(i0 + 1, j0 + 1))


# ------------------------------------------------------------------------------------------------ hs_only / critic
def test_hs_only_needs_no_depth():
    obs = make_obs(4, depth=False)
    groups = {"actor": ["proprio", "height_scan"], "critic": ["privileged", "proprio", "height_scan"]}
    actor = make_actor("hs_only", obs, groups)
    assert actor.net.depth_encoder is None
    assert actor(obs).shape == (4, NA)
    assert actor.as_onnx(False).input_names == ["proprio", "height_scan"]
    with pytest.raises(ValueError):
        make_actor("taga", obs, groups)


def test_groups_found_by_role_not_order():
    obs = make_obs(3)
    a1 = make_actor("taga", obs, {"actor": ["proprio", "depth", "height_scan"]})
    a2 = make_actor("taga", obs, {"actor": ["height_scan", "amp", "depth", "proprio"]})
    a2.load_state_dict(a1.state_dict())
    torch.testing.assert_close(a1(obs), a2(obs))
    renamed = TensorDict({"p": obs["proprio"], "d": obs["depth"], "s": obs["height_scan"]}, batch_size=[3])
    a3 = make_actor("taga", renamed, {"actor": ["s", "d", "p"]}, proprio_group="p", depth_group="d", scan_group="s")
    a3.load_state_dict(a1.state_dict())
    torch.testing.assert_close(a1(obs), a3(renamed))
    with pytest.raises(TypeError):
        make_actor("taga", obs, hidden_dimz=(1,))
    with pytest.raises(ValueError):
        make_actor("nogaze", obs)


def test_critic_shapes_depth_option_and_normalization():
    obs = make_obs(5)
    critic = TagaCritic(obs, GROUPS, "critic", 1, obs_normalization=True)
    assert critic.depth_encoder is None
    assert critic(obs).shape == (5, 1)
    critic.update_normalization(obs)
    assert int(critic.obs_normalizer.count) == 5
    groups = dict(GROUPS, critic=["privileged", "proprio", "height_scan", "depth"])
    c2 = TagaCritic(obs, groups, "critic", 1)
    assert c2.depth_encoder is not None and c2(obs).shape == (5, 1)
    c3 = TagaCritic(obs, groups, "critic", 1, use_depth=False)
    assert c3.depth_encoder is None and c3(obs).shape == (5, 1)
    n_actor = sum(p.numel() for p in make_actor().parameters())
    assert sum(p.numel() for p in critic.parameters()) < n_actor


def test_proprio_normalization_updates_and_is_used():
    obs = make_obs(16)
    actor = make_actor("taga", obs, obs_normalization=True)
    before = actor(obs).detach()
    shifted = obs.clone()
    shifted["proprio"] = obs["proprio"] * 3 + 5
    actor.update_normalization(shifted)
    assert int(actor.obs_normalizer.count) == 16
    torch.testing.assert_close(actor.obs_normalizer.mean, shifted["proprio"].mean(0))
    assert not torch.allclose(actor(obs), before)


# ----------------------------------------------------------------------------------------------------- export
def _run_ort(path: str, feeds: dict[str, np.ndarray]) -> np.ndarray:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == list(feeds)
    assert [o.name for o in sess.get_outputs()] == ["actions"]
    return sess.run(None, feeds)[0]


def _feeds(actor: TagaActor, obs: TensorDict) -> dict[str, np.ndarray]:
    names = ["proprio", "depth", "height_scan"] if actor.cfg.uses_depth else ["proprio", "height_scan"]
    return {n: obs[n].numpy() for n in names}


@pytest.mark.parametrize("variant", ["taga", "fullscan", "inactive_gaze"])
def test_export_onnx_and_jit_match_pytorch(variant, tmp_path):
    obs = make_obs(3, seed=5)
    actor = make_actor(variant, obs, obs_normalization=True)
    actor.update_normalization(make_obs(32, seed=6))  # non-trivial normaliser statistics travel with the export
    actor.eval()
    with torch.no_grad():
        ref = actor(obs).numpy()
    paths = export_actor(actor, str(tmp_path))
    out = _run_ort(paths["onnx"], _feeds(actor, obs))  # dynamic batch (3)
    assert np.abs(out - ref).max() < 1e-5
    out1 = _run_ort(paths["onnx"], {k: v[:1] for k, v in _feeds(actor, obs).items()})
    assert np.abs(out1 - ref[:1]).max() < 1e-5
    jit = torch.jit.load(paths["jit"])
    with torch.no_grad():
        out_jit = jit(*[torch.from_numpy(v) for v in _feeds(actor, obs).values()]).numpy()
    assert np.abs(out_jit - ref).max() < 1e-5
    # the export holds deep copies: changing the live actor does not change an already built export module
    mod = actor.as_onnx(False)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(1.0)
    assert all(not torch.equal(a, b) for a, b in zip(mod.net.parameters(), actor.net.parameters()))


def test_runner_export_path_hs_only(tmp_path):
    """rsl-rl's OnPolicyRunner.export_policy_to_onnx / _jit (the real methods) on an hs_only actor."""
    from rsl_rl.runners import OnPolicyRunner

    obs = make_obs(2, depth=False)
    actor = make_actor("hs_only", obs, {"actor": ["proprio", "height_scan"]})
    actor.eval()
    stub = types.SimpleNamespace(alg=types.SimpleNamespace(get_policy=lambda: actor))
    OnPolicyRunner.export_policy_to_onnx(stub, str(tmp_path))
    OnPolicyRunner.export_policy_to_jit(stub, str(tmp_path))
    with torch.no_grad():
        ref = actor(obs[:1]).numpy()
    feeds = {"proprio": obs["proprio"][:1].numpy(), "height_scan": obs["height_scan"][:1].numpy()}
    out = _run_ort(str(tmp_path / "policy.onnx"), feeds)
    assert np.abs(out - ref).max() < 1e-5
    jit = torch.jit.load(str(tmp_path / "policy.pt"))
    out_jit = jit(obs["proprio"][:1], obs["height_scan"][:1]).detach().numpy()
    assert np.abs(out_jit - ref).max() < 1e-5


def test_jit_scriptable_for_every_variant():
    for variant in VARIANTS:
        obs = make_obs(2, depth=variant != "hs_only")
        groups = {"actor": ["proprio", "height_scan"] + (["depth"] if variant != "hs_only" else [])}
        actor = make_actor(variant, obs, groups).eval()
        scripted = torch.jit.script(actor.as_jit())
        args = [obs["proprio"]] + ([obs["depth"]] if variant != "hs_only" else []) + [obs["height_scan"]]
        with torch.no_grad():
            torch.testing.assert_close(scripted(*args), actor(obs), rtol=0, atol=1e-5)


# ------------------------------------------------------------------------------------------- rsl-rl PPO wiring
@pytest.mark.parametrize("variant", ["taga", "fullscan"])
def test_ppo_construct_algorithm_and_update(variant):
    from rsl_rl.algorithms import PPO

    num_envs, steps = 4, 3
    obs = make_obs(num_envs)
    env = types.SimpleNamespace(num_envs=num_envs, num_actions=NA)
    cfg = {
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 2, "num_mini_batches": 2, "learning_rate": 1e-3},
        "actor": {"class_name": "taga.modules.actor:TagaActor", "variant": variant, "obs_normalization": True,
                  "distribution_cfg": dict(DIST)},
        "critic": {"class_name": "taga.modules.critic:TagaCritic", "obs_normalization": True},
        "obs_groups": copy.deepcopy(GROUPS),
        "num_steps_per_env": steps,
        "multi_gpu": None,
    }
    torch.manual_seed(0)
    alg = PPO.construct_algorithm(obs, env, cfg, "cpu")
    assert isinstance(alg.actor, TagaActor) and isinstance(alg.critic, TagaCritic)
    for t in range(steps):
        actions = alg.act(obs)
        assert actions.shape == (num_envs, NA)
        assert alg.transition.actions_log_prob.shape == (num_envs,)
        obs = make_obs(num_envs, seed=10 + t)
        alg.process_env_step(obs, torch.randn(num_envs), torch.zeros(num_envs, dtype=torch.long), {})
    alg.compute_returns(obs)
    before = [p.detach().clone() for p in alg.actor.parameters()]
    losses = alg.update()
    assert all(math.isfinite(v) for v in losses.values())
    assert any(not torch.equal(a, b) for a, b in zip(before, alg.actor.parameters()))
    assert int(alg.actor.obs_normalizer.count) == num_envs * steps
    assert alg.actor.last_aux["gate_weights"].shape[0] == num_envs * steps // 2


def test_state_dependent_std_distribution():
    obs = make_obs(4)
    dist = {"class_name": "HeteroscedasticGaussianDistribution", "init_std": 0.5, "std_type": "scalar"}
    actor = TagaActor(obs, GROUPS, "actor", NA, distribution_cfg=dist)
    out = actor(obs, stochastic_output=True)
    assert out.shape == (4, NA)
    assert actor.get_output_log_prob(out).shape == (4,)
    torch.testing.assert_close(actor.output_std, torch.full((4, NA), 0.5))  # per-expert std head init, mixed
    assert actor(obs).shape == (4, NA)


def test_clock_group_joins_the_proprio_input():
    """The gait clock ("gait", a clock group) is appended to proprio as phi_p's input, normalised with it; the
    actor's output depends on it and its gradient reaches it; other 1D groups (amp) stay ignored."""
    obs = make_obs(4)
    obs["gait"] = torch.randn(4, 4)
    groups = {"actor": ["proprio", "gait", "amp", "depth", "height_scan"]}
    actor = make_actor("taga", obs, groups, obs_normalization=True)
    assert actor.obs_groups == ["proprio", "gait"] and actor.obs_dim == 484
    assert actor.net.proprio_encoder[0].in_features == 484
    actor.update_normalization(obs)
    assert int(actor.obs_normalizer.count) == 4 and actor.obs_normalizer._mean.shape[-1] == 484
    gait = obs["gait"].clone().requires_grad_(True)
    obs2 = obs.clone()
    obs2["gait"] = gait
    out = actor(obs2)
    out.sum().backward()
    assert gait.grad is not None and gait.grad.abs().sum() > 0
    shifted = obs.clone()
    shifted["gait"] = obs["gait"] + 1.0
    assert not torch.allclose(actor(obs), actor(shifted))
    # without the clock group in the set the actor is the paper's (480 inputs)
    assert make_actor("taga", obs).obs_dim == 480


def test_point_features_normalise_z_and_renormalise_without_changing_the_features():
    from taga.modules.layers import PointFeatures

    torch.manual_seed(0)
    pts = torch.randn(4, 3, 11, 11) * torch.tensor([0.6, 0.6, 0.3])[:, None, None] + torch.tensor([0.3, 0.0, -0.78])[:, None, None]
    raw = PointFeatures((8, 8), 16, "elu")  # identity normalisation: raw points
    norm = copy.deepcopy(raw)
    before = raw(pts)
    norm.renormalise(-0.78, 0.1)
    assert norm.point_offset.tolist() == pytest.approx([0.0, 0.0, -0.78]) and norm.point_scale.tolist() == pytest.approx([1.0, 1.0, 0.1])
    torch.testing.assert_close(norm(pts), before, atol=1e-5, rtol=1e-5)  # same features, other parameterisation
    # the z the layers see is now (z + 0.78) / 0.1: the first layer's z weights shrank by the scale
    torch.testing.assert_close(norm.coord_mlp[0].weight[:, 2], raw.coord_mlp[0].weight[:, 2] * 0.1)
    norm.renormalise(0.0, 1.0)  # and back
    torch.testing.assert_close(norm(pts), before, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="positive"):
        norm.renormalise(0.0, 0.0)


def test_relative_point_xy_take_the_gaze_position_out_of_the_features():
    from taga.modules.layers import PointFeatures, ScanCrop

    torch.manual_seed(0)
    m, k, cell = 21, 11, 0.1
    # a regular pelvis-frame grid (x along axis 1, y along axis 2) over flat ground with one 0.2 m step
    i, j = torch.meshgrid(torch.arange(m, dtype=torch.float32), torch.arange(m, dtype=torch.float32), indexing="ij")
    z = torch.full((m, m), -0.78)
    scan = torch.stack([(i - 10) * cell, (j - 10) * cell, z])[None].repeat(2, 1, 1, 1)
    crop = ScanCrop(m, k)
    rel = PointFeatures((8, 8), 16, "elu", -0.78, 0.1, xy_relative=True)
    ab = copy.deepcopy(rel)
    ab.set_xy_relative(False)
    assert rel.xy_relative and not ab.xy_relative
    # two interior gazes 3 and 2 cells apart, on flat ground: the same terrain around the gaze
    roi = torch.tensor([[(7 + 0.5) / m, (10 + 0.5) / m], [(10 + 0.5) / m, (8 + 0.5) / m]])
    pts = crop(scan, roi)
    f_rel, f_ab = rel(pts), ab(pts)
    torch.testing.assert_close(f_rel[0], f_rel[1], atol=1e-6, rtol=0)  # relative: the gaze's place is gone
    assert (f_ab[0] - f_ab[1]).abs().max() > 1e-2  # absolute: the features say where the gaze is
    # relative x, y is the same as absolute x, y of the patch moved to its centre
    centred = pts.clone()
    centred[:, :2] -= pts[:, :2, k // 2:k // 2 + 1, k // 2:k // 2 + 1]
    torch.testing.assert_close(ab(centred), f_rel, atol=1e-6, rtol=0)
    # heights still count: a step in front of the first gaze changes its features
    stepped = scan.clone()
    stepped[:, 2, 9:] += 0.2
    assert (rel(crop(stepped, roi))[0] - f_rel[0]).abs().max() > 1e-2
    # the z renormalisation stays function-preserving with relative x, y
    moved = copy.deepcopy(rel)
    moved.renormalise(-0.5, 0.3)
    torch.testing.assert_close(moved(pts), f_rel, atol=1e-5, rtol=1e-5)


def test_actor_point_normalisation_comes_from_the_config_and_old_state_dicts_load_raw():
    obs = make_obs(5)
    actor = make_actor("taga", obs)
    pf = actor.net.point_features
    cfg = TagaConfig()
    assert pf.point_offset.tolist() == pytest.approx([0.0, 0.0, cfg.point_z_reference])
    assert pf.point_scale.tolist() == pytest.approx([1.0, 1.0, cfg.point_z_scale])
    assert pf.xy_relative == cfg.point_xy_relative
    sd = actor.state_dict()
    assert "net.point_features.point_offset" in sd and "net.point_features.point_scale" in sd
    # a checkpoint from before the normalisation: no buffers; it loads strictly, with the identity (raw points)
    old = {k: v for k, v in sd.items() if not k.startswith("net.point_features.point_")}
    raw = make_actor("taga", obs)
    raw.load_state_dict(old)
    assert raw.net.point_features.point_offset.tolist() == [0.0, 0.0, 0.0]
    assert raw.net.point_features.point_scale.tolist() == [1.0, 1.0, 1.0]
    assert not raw.net.point_features.xy_relative  # and absolute x, y, as it was trained
    moved = copy.deepcopy(raw)
    moved.net.point_features.renormalise(cfg.point_z_reference, cfg.point_z_scale)
    torch.testing.assert_close(moved(obs), raw(obs), atol=1e-5, rtol=1e-5)


# ------------------------------------------------------------------------------------------- ScanMLPModel
def _scan_obs(n: int = 6) -> TensorDict:
    g = torch.Generator().manual_seed(3)
    return TensorDict({"proprio": torch.randn(n, 7, generator=g), "gait": torch.randn(n, 4, generator=g),
                       "height_scan": torch.randn(n, 3, 5, 5, generator=g)}, batch_size=[n])


def test_scan_mlp_flattens_each_group_and_is_rsl_rls_mlp_on_the_flat_vector():
    from rsl_rl.models import MLPModel

    from taga.modules.scan_mlp import ScanMLPModel

    obs = _scan_obs()
    groups = {"actor": ["proprio", "gait", "height_scan"]}
    model = ScanMLPModel(obs, groups, "actor", 3, hidden_dims=[16], obs_normalization=True)
    assert model.obs_dim == 7 + 4 + 75
    assert model.group_slices() == {"proprio": slice(0, 7), "gait": slice(7, 11), "height_scan": slice(11, 86)}
    flat = TensorDict({"flat": torch.cat([obs["proprio"], obs["gait"], obs["height_scan"].reshape(6, -1)], -1)},
                      batch_size=[6])
    ref = MLPModel(flat, {"actor": ["flat"]}, "actor", 3, hidden_dims=[16], obs_normalization=True)
    ref.load_state_dict(model.state_dict())  # the same state-dict layout
    model.update_normalization(obs)
    ref.update_normalization(flat)
    assert torch.equal(model.obs_normalizer._mean, ref.obs_normalizer._mean)
    model.eval(), ref.eval()
    assert torch.allclose(model(obs), ref(flat), atol=1e-6)
    with pytest.raises(ValueError, match="depth"):
        ScanMLPModel(obs, {"actor": ["proprio", "depth"]}, "actor", 3, hidden_dims=[16])


def test_widening_a_blind_mlp_keeps_its_actions_and_zeroes_the_scan_columns():
    import importlib.util
    import os

    from rsl_rl.models import MLPModel

    from taga.modules.scan_mlp import ScanMLPModel

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "widen_mlp.py")
    spec = importlib.util.spec_from_file_location("widen_mlp", path)
    wm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(wm)

    obs = _scan_obs()
    blind = MLPModel(obs, {"actor": ["proprio", "gait"]}, "actor", 3, hidden_dims=[16, 8], obs_normalization=True)
    blind.update_normalization(obs)
    with torch.no_grad():  # a trained-looking first layer: nothing zero by chance
        blind.mlp[0].weight.normal_()
    wide = ScanMLPModel(obs, {"actor": ["proprio", "gait", "height_scan"]}, "actor", 3, hidden_dims=[16, 8],
                        obs_normalization=True)
    wide.load_state_dict(wm.widen_state(blind.state_dict(), wide.state_dict(), 11))
    assert torch.equal(wide.mlp[0].weight[:, :11], blind.mlp[0].weight)
    assert torch.count_nonzero(wide.mlp[0].weight[:, 11:]) == 0
    wm.set_scan_statistics(wide, torch.cat([obs["proprio"], obs["gait"], obs["height_scan"].flatten(1)], -1), 11)
    assert torch.allclose(wide.obs_normalizer._mean[0, 11:], obs["height_scan"].flatten(1).mean(0))
    assert torch.equal(wide.obs_normalizer._mean[0, :11], blind.obs_normalizer._mean[0])
    blind.eval(), wide.eval()
    assert torch.allclose(wide(obs), blind(obs), atol=1e-6)
    # the scan now moves the action once the scan columns learn
    with torch.no_grad():
        wide.mlp[0].weight[:, 11:] = 0.1
    assert not torch.allclose(wide(obs), blind(obs), atol=1e-3)
    other = MLPModel(obs, {"actor": ["proprio", "gait"]}, "actor", 3, hidden_dims=[32, 8], obs_normalization=True)
    with pytest.raises(ValueError, match="mlp"):
        wm.widen_state(other.state_dict(), wide.state_dict(), 11)
