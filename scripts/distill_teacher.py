"""Warm-start a TAGA policy from a walking teacher by DAgger, then hand it back to PPO.

    python scripts/distill_teacher.py --checkpoint logs/g1_taga/<run>/model_3900.pt \
        --teacher checkpoints/g1_mlp_stage2.pt --out logs/g1_taga/<new run>/model_3900.pt [--iterations 40] \
        [--set reward.track_lin_vel=4.0 ...]
    python train.py --task g1_taga --resume --checkpoint logs/g1_taga/<new run>/model_3900.pt [--set ... as above]

A departure from the paper, which trains TAGA by PPO alone (docs/paper_map.md). At this machine's budget the TAGA
policy's walk stayed a slow shuffle (0.2-0.25 m/s on level 0 whatever the command, docs/results.md 2m), so the
curriculum demoted it before any edge could teach its perception, while the blind baseline's stage-2 policy walks
10-12 m in 20 s there. This script copies that walk into the TAGA actor: the student's env (its checkpoint's task,
training conditions, curriculum on) runs a mixture of the two policies, every visited observation is labelled with
the teacher's deterministic action, and the student's action mean is fitted to the labels (mean squared error,
plus the gaze boundary loss L_roi so that the ROI stays inside the scan) over the newest ``--buffer`` rollouts
(DAgger's aggregated data set). The executed action is the teacher's with probability beta, falling linearly from
1 to 0 over ``--beta_iterations``, and the student's sampled action otherwise, so the data covers the states the
student itself reaches under PPO's noise. The critic is fitted on each rollout's GAE(lambda) returns (the PPO
run's gamma, lambda and reward weights: pass the same ``--set`` values), so that PPO does not start from the value
of the old policy.

``--mirror`` (on by default when the PPO run augments its batches with mirrored samples) also fits the student on
every stored observation's left-right mirror, labelled with the mirror of the teacher's action: the student then
learns the symmetrised teacher. Without it an asymmetric teacher (one PPO trained without the mirror, as the blind
baseline) hands its asymmetry to the student, and PPO's augmentation cannot remove it: a mirrored sample's
importance ratio pi(M a | M s) / pi_old(a | s) is about exp(-30) when the policy is that far from symmetric, so the
clipped objective gives it no gradient (docs/results.md 2n). Each row reports the student's asymmetry, rsl-rl's
symmetry metric mean((mu(M s) - M mu(s))^2) over the rollout's observations.

The teacher reads a subset of the student's observations (g1_mlp: proprio + gait clock); its env must act like the
student's (same action scale, decimation, gait clock and prior): ``check_compatible`` refuses otherwise. The output
is a full checkpoint written by the student's runner (actor, critic, PPO and AMP optimisers, CMoE, curriculum,
running episodes, replay buffer in its sidecar), so ``train.py --resume`` continues from it exactly; its PPO
iteration counter is the input's (DAgger iterations are not PPO iterations). Only the actor's and critic's
weights change (the PPO optimiser's Adam moments are the input's).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.algorithms.roi_loss import roi_boundary_loss  # noqa: E402
from taga.algorithms.symmetry import mirror_actions, mirror_obs  # noqa: E402
from taga.common.subnormals import flush_subnormals  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_setting, task_for_checkpoint  # noqa: E402

ACTION_FIELDS = ("decimation", "action_scale", "action_scale_by_effort", "action_clip", "gait_period_s",
                 "gait_swing_amplitude")
"""EnvCfg fields that decide what an action does: teacher and student must agree on each."""


def check_compatible(teacher_env, student_env, teacher_groups: list[str], student_obs) -> None:
    """Raise ValueError unless the teacher's actions mean the same in the student's env and the student's env
    hands out every observation group the teacher reads."""
    diff = [f"{k}: teacher {getattr(teacher_env, k)!r}, student {getattr(student_env, k)!r}"
            for k in ACTION_FIELDS if getattr(teacher_env, k) != getattr(student_env, k)]
    if teacher_env.robot != student_env.robot:
        diff.append("robot model (G1RobotCfg) differs")
    if diff:
        raise ValueError("the teacher's actions would mean something else in the student's env: " + "; ".join(diff))
    missing = [g for g in teacher_groups if g not in student_obs.keys()]
    if missing:
        raise ValueError(f"the student's env hands out no {missing} group(s), which the teacher reads")


def _load_teacher(path: str):
    """The teacher's deterministic policy (with its normaliser), its task and the observation groups it reads."""
    factory, policy = load_policy(path)
    task = factory()
    return policy, task, list(task.train["obs_groups"]["actor"])


def _gae(rewards, dones, values, last_value, gamma: float, lam: float) -> torch.Tensor:
    """GAE(lambda) returns of one rollout (T, N) as rsl-rl computes them."""
    adv = torch.zeros_like(last_value)
    returns = torch.zeros_like(rewards)
    for t in reversed(range(rewards.shape[0])):
        nxt = last_value if t == rewards.shape[0] - 1 else values[t + 1]
        not_done = 1.0 - dones[t]
        delta = rewards[t] + gamma * nxt * not_done - values[t]
        adv = delta + gamma * lam * not_done * adv
        returns[t] = adv + values[t]
    return returns


def asymmetry(policy, obs) -> float:
    """rsl-rl's symmetry metric of a deterministic policy on a batch of observations: mean((mu(M s) - M mu(s))^2)."""
    with torch.no_grad():
        return F.mse_loss(policy(mirror_obs(obs)), mirror_actions(policy(obs))).item()


def _augments_with_mirror(alg_cfg: dict) -> bool:
    sym = alg_cfg.get("symmetry_cfg")
    return bool(sym) and bool(sym.get("use_data_augmentation", False))


def distill(checkpoint: str, teacher: str, out: str, iterations: int = 40, num_envs: int = 128,
            settings: tuple[str, ...] = (), buffer: int = 8, epochs: int = 2, mini_batch: int = 1024,
            lr: float = 3e-4, critic_lr: float = 1e-4, critic_epochs: int = 4, beta_iterations: int = 10,
            mirror: bool | None = None, seed: int = 0, log=print) -> list[dict]:
    """Run the DAgger loop (module docstring) and write ``out``; returns one row of figures per iteration.

    ``mirror`` None: on iff the student's PPO config augments with mirrored samples."""
    if os.path.abspath(out) == os.path.abspath(checkpoint):
        raise SystemExit("--out must be another file than --checkpoint")
    torch.manual_seed(seed)
    t_actor, t_task, t_groups = _load_teacher(teacher)
    ckpt = torch.load(checkpoint, weights_only=True, map_location="cpu")
    task = task_for_checkpoint(ckpt)
    for s in settings:
        apply_setting(task, s)
    env = G1TagaEnv(task.env, num_envs=num_envs, seed=seed)
    alg_cfg = task.train["algorithm"]
    if mirror is None:
        mirror = _augments_with_mirror(alg_cfg)
    meta = dict((ckpt.get("infos") or {}).get("meta", {}))
    meta["distilled_from"] = {"teacher": os.path.basename(teacher), "iterations": iterations, "mirror": mirror}
    runner = TagaRunner(env, task.train, log_dir=None, meta=meta)
    runner.load(checkpoint)
    check_compatible(t_task.env, task.env, t_groups, env.get_observations())
    actor, critic = runner.alg.actor, runner.alg.critic
    gamma, lam = alg_cfg["gamma"], alg_cfg["lam"]
    roi_coef = float(alg_cfg.get("roi_loss_coef", 0.0)) if getattr(actor, "gaze_learnable", False) else 0.0
    a_opt = torch.optim.Adam([p for p in actor.parameters() if p.requires_grad], lr=lr)
    c_opt = torch.optim.Adam(critic.parameters(), lr=critic_lr)
    steps = task.train["num_steps_per_env"]
    clip = task.env.action_clip
    data: list[tuple] = []
    rows = []
    obs = env.get_observations()
    for it in range(iterations):
        t0 = time.time()
        beta = max(0.0, 1.0 - it / beta_iterations) if beta_iterations > 0 else 0.0
        stored, labels, rew, done = [], [], [], []
        with torch.no_grad():  # not inference_mode: the stored rows are fitted on below
            for _ in range(steps):
                target = t_actor(obs).clamp(-clip, clip)  # the env clips what it executes
                own = actor(obs, stochastic_output=True)
                use_teacher = torch.rand(num_envs, 1) < beta
                stored.append(obs.clone())
                labels.append(target.clone())
                obs, r, d, extras = env.step(torch.where(use_teacher, target, own))
                # time-outs bootstrap as in rsl-rl: r + gamma V(s) where the episode was cut, not failed
                tout = extras["time_outs"].float()
                rew.append(r.clone() + gamma * critic(stored[-1]).squeeze(-1) * tout)
                done.append(d.float().clone())
            roll = torch.cat(stored)  # (steps * N) rows, step-major
            target_all = torch.cat(labels)
            if it == 0:
                log(f"teacher asymmetry {asymmetry(t_actor, roll):.4g} (student {asymmetry(actor, roll):.4g}) "
                    f"on the first rollout; mirror {'on' if mirror else 'off'}")
            mse_before = F.mse_loss(actor(roll), target_all).item()
            values = critic(roll).squeeze(-1).view(steps, num_envs)
            returns = _gae(torch.stack(rew), torch.stack(done), values, critic(obs).squeeze(-1), gamma, lam)
            flat_ret = returns.reshape(-1)
            fit_obs, fit_tgt = roll, target_all
            if mirror:  # the symmetrised teacher: M s is labelled M a_teacher(s); the value is mirror-invariant
                fit_obs = torch.cat((roll, mirror_obs(roll)))
                fit_tgt = torch.cat((target_all, mirror_actions(target_all)))
                flat_ret = torch.cat((flat_ret, flat_ret))
        data.append((fit_obs, fit_tgt))
        data = data[-buffer:]
        all_obs = torch.cat([d[0] for d in data])
        all_tgt = torch.cat([d[1] for d in data])
        n = all_tgt.shape[0]
        for _ in range(epochs):
            for idx in torch.randperm(n).split(mini_batch):
                loss = F.mse_loss(actor(all_obs[idx]), all_tgt[idx])
                if roi_coef:
                    loss = loss + roi_coef * roi_boundary_loss(actor.last_aux["roi"].float())
                a_opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
                a_opt.step()
        with torch.no_grad():
            mse_after = F.mse_loss(actor(roll), target_all).item()
        v_loss = 0.0
        for _ in range(critic_epochs):
            for idx in torch.randperm(flat_ret.shape[0]).split(mini_batch):
                c_loss = F.mse_loss(critic(fit_obs[idx]).squeeze(-1), flat_ret[idx])
                c_opt.zero_grad(set_to_none=True)
                c_loss.backward()
                torch.nn.utils.clip_grad_norm_(critic.parameters(), 1.0)
                c_opt.step()
                v_loss = c_loss.item()
        row = {"iteration": it, "beta": beta, "mse_on_new_states": mse_before,
               "mse_after_fit": mse_after, "value_loss": v_loss, "asymmetry": asymmetry(actor, roll),
               "reward_per_step": torch.stack(rew).mean().item(), "mean_level": env.levels.float().mean().item(),
               "seconds": time.time() - t0}
        rows.append(row)
        log(" ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    runner.save(out)
    log(f"wrote {out} (PPO iteration counter {runner.iterations_done}); continue with train.py --resume --checkpoint {out}")
    return rows


def main(argv=None) -> None:
    flush_subnormals()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="the TAGA run to warm-start (a full checkpoint)")
    p.add_argument("--teacher", default="checkpoints/g1_mlp_stage2.pt", help="a walking policy's checkpoint")
    p.add_argument("--out", required=True)
    p.add_argument("--iterations", type=int, default=40, help="DAgger rollouts")
    p.add_argument("--num_envs", type=int, default=128)
    p.add_argument("--buffer", type=int, default=8, help="newest rollouts the actor is fitted on")
    p.add_argument("--epochs", type=int, default=2, help="passes over the buffer per rollout")
    p.add_argument("--lr", type=float, default=3e-4, help="the actor's Adam step size")
    p.add_argument("--beta_iterations", type=int, default=10,
                   help="rollouts over which the teacher's share of the executed actions falls from 1 to 0")
    p.add_argument("--mirror", action=argparse.BooleanOptionalAction, default=None,
                   help="also fit the mirrored observations on the mirrored labels (default: on iff the PPO run "
                        "augments with the mirror)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="the PPO run's settings (taga.tasks.apply_setting), for the critic's returns")
    a = p.parse_args(argv)
    try:
        distill(a.checkpoint, a.teacher, a.out, iterations=a.iterations, num_envs=a.num_envs,
                settings=tuple(a.settings), buffer=a.buffer, epochs=a.epochs, lr=a.lr,
                beta_iterations=a.beta_iterations, mirror=a.mirror, seed=a.seed)
    except ValueError as err:
        raise SystemExit(str(err)) from None


if __name__ == "__main__":
    main()
