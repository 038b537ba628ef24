"""Where PPO's KL budget goes: the policy KL of the optimiser's next step, per parameter group of the actor.

    python scripts/kl_share.py --checkpoint logs/g1_taga/<run>/model_2334.pt [--num_envs 64] [--steps 48]

The adaptive learning rate holds each update's KL near its target, so a policy that moves slowly may be one whose
KL is spent by a few parameters (an input layer fed by large inputs, the action std) while the rest barely move.
This script restores the checkpoint's actor and Adam state, collects observations with the stochastic policy on
the checkpoint's task (clean conditions, ``--num_envs`` envs, every second of ``--steps`` steps), and applies the
Adam step the stored moments give at the stored learning rate (-lr m_hat / (sqrt(v_hat) + eps); lr times the
run's ``alg.perception_lr_scale`` for the perception path, read from the settings the checkpoint records) to one parameter
group at a time, and to all of them together. Printed per group: its parameter count, the mean KL(pi_old ||
pi_new) of the Gaussian policy over the observations, and its share of the whole step's KL (the shares need not
sum to 1: the groups' effects interact). Groups: the actor's modules one level under ``net`` (the MoE decoder's
parts separately) and the action std.

Second table, what the action depends on: the KL between the policy on the collected observations and the policy
with one observation group shuffled across them (each sample gets another sample's depth image, height scan,
proprio history or clock). The envs start spread over curriculum levels 0..``--max_level`` so the terrain varies
across the batch.

Third table, what the value depends on: the critic's value with one of its observation groups shuffled, the
mean absolute change in units of the value's spread across the batch.

Fourth table (a learned gaze only): the gaze moved. f_roi's last bias is shifted so the batch's mean r_x becomes
each of ``GAZE_TARGETS``; printed: the ROI centre's x in the robot frame, the action KL against the policy as
trained, and how much the crop's heights vary across the batch there (the mean over crop points of their z's
standard deviation). A policy whose action follows where it looks but not what it sees there uses the ROI's
position, not the terrain. docs/results.md, "TAGA over the terrains" 2j.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the other scripts

import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.evaluation import clean_conditions  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_setting, task_for_checkpoint  # noqa: E402
from gaze_analysis import roi_to_metric  # noqa: E402


GAZE_TARGETS = (0.4, 0.52, 0.65)
"""Mean r_x the third table moves the gaze to (the scan spans x = -0.7 .. 1.3 m: r_x 0.5 is 0.3 m ahead)."""


def group_of(name: str) -> str:
    """The group a parameter of the actor belongs to: ``net.<module>``, ``net.decoder.<part>`` or the top module."""
    parts = name.split(".")
    if parts[0] != "net":
        return parts[0]
    return ".".join(parts[:3]) if parts[1] == "decoder" else ".".join(parts[:2])


def gaussian_kl(mu0: torch.Tensor, std0: torch.Tensor, mu1: torch.Tensor, std1: torch.Tensor) -> float:
    """Mean over the batch of KL(N(mu0, std0) || N(mu1, std1)), summed over the action dimensions.

    In float64 and in the form log(s1/s0) + (s0^2 - s1^2 + (m0 - m1)^2) / (2 s1^2), which is exact for equal
    stds: one optimiser step moves the mean by ~1e-5, whose KL (~1e-9) the textbook form's "+ s0^2/(2 s1^2) - 1/2"
    loses to float32 rounding."""
    mu0, std0, mu1, std1 = (t.double() for t in (mu0, std0, mu1, std1))
    return float((torch.log(std1 / std0) + (std0**2 - std1**2 + (mu0 - mu1) ** 2) / (2 * std1**2)).sum(-1).mean())


def kl_shares(checkpoint: str, num_envs: int = 64, steps: int = 48, seed: int = 1, max_level: int = 3) -> dict:
    """{"lr", "total_kl", "groups": {group: {"params", "kl", "share"}}, "inputs": {obs group: KL when shuffled}}
    of ``checkpoint`` (module docstring)."""
    ckpt = torch.load(checkpoint, weights_only=True, map_location="cpu")
    if "optimizer_state_dict" not in ckpt:
        raise SystemExit(f"{checkpoint} carries no optimiser state (a shipped or exported policy?)")
    task = clean_conditions(task_for_checkpoint(ckpt))
    for setting in (ckpt.get("infos") or {}).get("meta", {}).get("settings", []):
        if setting.startswith("alg."):  # the run's learner settings, e.g. its perception_lr_scale
            apply_setting(task, setting)
    torch.manual_seed(seed)  # the stochastic policy's action samples
    env = G1TagaEnv(task.env, num_envs=num_envs, seed=seed)
    try:
        runner = TagaRunner(env, task.train, log_dir=None, meta={"task": task.name, "variant": task.variant})
        runner.load(checkpoint, load_cfg={"actor": True, "critic": True, "optimizer": True, "iteration": True,
                                          "env": False, "rng": False, "logger": False})
        alg, actor = runner.alg, runner.alg.actor
        if env.terrain.curriculum and max_level > 0:
            gen = torch.Generator().manual_seed(seed)
            env.levels[:] = torch.randint(0, min(max_level, env.terrain.num_rows - 1) + 1, (num_envs,), generator=gen)
            env._reset_envs(torch.arange(num_envs, device=env.device))
        frames, obs = [], env.get_observations()
        with torch.inference_mode():
            for t in range(steps):
                obs, _, _, _ = env.step(actor(obs, stochastic_output=True))
                if t % 2 == 0:
                    frames.append(obs.clone())
    finally:
        env.close()
    batch = torch.cat(frames, dim=0)

    def policy() -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            mu = actor(batch)  # the deterministic output: the Gaussian's mean
            return mu.clone(), actor.distribution.std_param.clamp(min=1e-6).expand_as(mu).clone()

    opt, lr = alg.optimizer, float(alg.learning_rate)
    (b1, b2), eps = opt.param_groups[0]["betas"], opt.param_groups[0]["eps"]
    group_lr = {id(p): g["lr"] for g in opt.param_groups for p in g["params"]}  # a perception group steps faster

    def adam_step(p: torch.Tensor) -> torch.Tensor | None:
        st = opt.state.get(p)
        if not st:
            return None
        n = float(st["step"])
        return -group_lr[id(p)] * (st["exp_avg"] / (1 - b1**n)) / ((st["exp_avg_sq"] / (1 - b2**n)).sqrt() + eps)

    groups: dict[str, list[torch.Tensor]] = {}
    for name, p in actor.named_parameters():
        if p.requires_grad:
            groups.setdefault(group_of(name), []).append(p)
    mu0, std0 = policy()

    def kl_of(params: list[torch.Tensor]) -> float:
        saved = [p.detach().clone() for p in params]
        with torch.no_grad():
            for p in params:
                d = adam_step(p)
                if d is not None:
                    p.add_(d)
        kl = gaussian_kl(mu0, std0, *policy())
        with torch.no_grad():
            for p, s in zip(params, saved, strict=True):
                p.copy_(s)
        return kl

    total = kl_of([p for ps in groups.values() for p in ps])
    out = {name: {"params": sum(p.numel() for p in ps), "kl": kl_of(ps)} for name, ps in groups.items()}
    for g in out.values():
        g["share"] = g["kl"] / total if total > 0 else 0.0
    perm = torch.randperm(batch.shape[0], generator=torch.Generator().manual_seed(seed))
    inputs = {}
    for key in getattr(actor, "active_obs_groups", None) or actor.obs_groups:  # TagaActor, or rsl-rl's MLP
        shuffled = batch.clone()
        shuffled[key] = batch[key][perm]
        with torch.no_grad():
            inputs[key] = gaussian_kl(mu0, std0, actor(shuffled), std0)
    return {"lr": lr, "total_kl": total, "groups": out, "inputs": inputs, "critic": _critic_inputs(alg.critic, batch, perm),
            "gaze": _moved_gaze(actor, batch, mu0, std0, env.scan_cfg)}


def _critic_inputs(critic, batch, perm: torch.Tensor) -> dict[str, float]:
    """What the value depends on: per critic observation group, the mean |V(shuffled) - V| over the batch in units
    of the value's standard deviation across it. A critic that ignores the scan gives the actor advantages that
    say nothing about the terrain ahead."""
    with torch.no_grad():
        v0 = critic(batch).squeeze(-1)
        scale = float(v0.std()) or 1.0
        out = {}
        keys = list(critic.obs_groups)  # the 1D groups; TagaCritic's images come by role
        if hasattr(critic, "ccfg"):
            keys.append(critic.ccfg.scan_group)
            if critic.depth_encoder is not None:
                keys.append(critic.ccfg.depth_group)
        for key in keys:
            shuffled = batch.clone()
            shuffled[key] = batch[key][perm]
            out[key] = float((critic(shuffled).squeeze(-1) - v0).abs().mean()) / scale
    return out


def _moved_gaze(actor, batch, mu0: torch.Tensor, std0: torch.Tensor, scan_cfg) -> list[dict]:
    """The fourth table (module docstring); empty without a learned gaze."""
    if not getattr(actor, "gaze_learnable", False):
        return []
    net = actor.net
    depth = batch[actor.cfg.depth_group] if actor.cfg.uses_depth else None
    scan = batch[actor.cfg.scan_group]
    last = [m for m in net.f_roi.modules() if isinstance(m, torch.nn.Linear)][-1]
    rows = []
    with torch.no_grad():
        proprio = actor._proprio_input(batch)
        roi0 = net.encode(proprio, depth, scan)[1]
        saved = last.bias.clone()
        for target in (None, *GAZE_TARGETS):
            if target is not None:
                last.bias[0] = saved[0] + torch.logit(torch.tensor(target)) - torch.logit(roi0[:, 0].mean())
            _, roi, points, _ = net.encode(proprio, depth, scan)
            rows.append({"target": target, "roi_x_m": float(roi_to_metric(roi.numpy(), scan_cfg)[:, 0].mean()),
                         "action_kl": gaussian_kl(mu0, std0, actor(batch), std0),
                         "crop_z_std": float(points[:, 2].std(0).mean())})
            last.bias.copy_(saved)
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--num_envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=48)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--max_level", type=int, default=3, help="envs start on curriculum levels 0..max_level")
    a = p.parse_args(argv)
    r = kl_shares(a.checkpoint, a.num_envs, a.steps, a.seed, a.max_level)
    print(f"learning rate {r['lr']:.3g}; KL of the whole Adam step {r['total_kl']:.3g}")
    print("group | params | KL | share")
    for name, g in sorted(r["groups"].items(), key=lambda kv: -kv[1]["kl"]):
        print(f"{name} | {g['params']} | {g['kl']:.3g} | {g['share']:.2f}")
    print("\nobservation group shuffled across the batch | KL of the action distribution")
    for key, kl in sorted(r["inputs"].items(), key=lambda kv: -kv[1]):
        print(f"{key} | {kl:.3g}")
    print("\ncritic: observation group shuffled | mean |change of the value| / its std across the batch")
    for key, dv in sorted(r["critic"].items(), key=lambda kv: -kv[1]):
        print(f"{key} | {dv:.3g}")
    if r["gaze"]:
        print("\ngaze | ROI centre x [m] | action KL | crop z std across the batch [m]")
        for g in r["gaze"]:
            name = "as trained" if g["target"] is None else f"moved to r_x {g['target']}"
            print(f"{name} | {g['roi_x_m']:+.2f} | {g['action_kl']:.3g} | {g['crop_z_std']:.4f}")


if __name__ == "__main__":
    main()
