"""Start the seeing MLP teacher (``g1_mlp_scan``) from the blind baseline's walk.

    python scripts/widen_mlp.py --blind checkpoints/g1_mlp_stage2.pt --out logs/g1_mlp_scan/<run>/model_0.pt \
        [--set reward.track_lin_vel=4.0 ...]
    python train.py --task g1_mlp_scan --checkpoint logs/g1_mlp_scan/<run>/model_0.pt --log_dir logs/g1_mlp_scan/<run2> \
        [--set ... as above]

``g1_mlp_scan``'s actor and critic read the blind ``g1_mlp``'s inputs first and the flattened height scan last
(taga.tasks), so the blind model is a prefix of the seeing one: every weight is copied, the first layer's scan
columns are set to zero, and the widened policy acts exactly as the blind one (checked here on a batch of the new
env's observations: the largest action difference is printed and must stay below 1e-5, the rounding of a
matrix product whose sum runs over more, zero, terms). The observation normalisers keep the
blind statistics on the shared columns; the scan columns get the mean and variance of the scan over
``--steps`` steps of the new env under that policy (otherwise they would start at mean 0, variance 1 and, behind
the blind run's sample count, move only slowly). The PPO optimiser starts fresh (the blind run's Adam moments
belong to other shapes) at the blind run's last adaptive learning rate (``--learning_rate`` to choose another):
fresh Adam steps every weight by about the learning rate whatever its gradient, and at the task's initial 1e-3 the
1323 new columns moved the first update's KL to 42-84 and the walk collapsed into standing within 100 iterations
(docs/results.md 2o). The env (curriculum, levels) is the new one's.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import torch  # noqa: E402

from taga.common.subnormals import flush_subnormals  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.runner import TagaRunner  # noqa: E402
from taga.tasks import apply_setting, get_task  # noqa: E402

NORMALISER_STATS = ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer._std")


def widen_state(blind: dict[str, torch.Tensor], wide: dict[str, torch.Tensor], blind_dim: int) -> dict[str, torch.Tensor]:
    """The wide model's state dict with every blind weight copied into it: the first layer's first ``blind_dim``
    input columns and the normaliser's first ``blind_dim`` statistics from the blind model, the rest of those two as
    in ``wide`` except the first layer's extra columns, which are zero; every other tensor must match in shape."""
    out = {}
    for key, value in wide.items():
        if key not in blind:
            raise KeyError(f"the blind model has no {key!r}: not the same architecture")
        old = blind[key]
        if key == "mlp.0.weight":
            if old.shape != (value.shape[0], blind_dim):
                raise ValueError(f"mlp.0.weight: blind {tuple(old.shape)}, expected ({value.shape[0]}, {blind_dim})")
            new = torch.zeros_like(value)
            new[:, :blind_dim] = old
        elif key in NORMALISER_STATS:
            if old.shape[-1] != blind_dim:
                raise ValueError(f"{key}: blind width {old.shape[-1]}, expected {blind_dim}")
            new = value.clone()
            new[..., :blind_dim] = old
        else:
            if old.shape != value.shape:
                raise ValueError(f"{key}: blind {tuple(old.shape)}, wide {tuple(value.shape)}")
            new = old.clone()
        out[key] = new
    return out


def set_scan_statistics(model, flat_obs: torch.Tensor, start: int) -> None:
    """Normaliser mean / variance / std of columns ``start:`` from ``flat_obs`` (rows, columns) of the model's input."""
    norm = model.obs_normalizer
    part = flat_obs[:, start:]
    with torch.no_grad():
        norm._mean[..., start:] = part.mean(0)
        norm._var[..., start:] = part.var(0, unbiased=False)
        norm._std[..., start:] = torch.sqrt(norm._var[..., start:] + norm.eps)


def main(argv=None) -> None:
    flush_subnormals()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blind", required=True, help="a g1_mlp checkpoint (train.py)")
    p.add_argument("--out", required=True)
    p.add_argument("--num_envs", type=int, default=None, help="default: the task's CPU env count")
    p.add_argument("--steps", type=int, default=50, help="env steps whose scans set the scan columns' statistics")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--learning_rate", type=float, default=None, help="default: the blind checkpoint's adaptive rate")
    p.add_argument("--set", dest="settings", action="append", default=[], help="g1_mlp_scan override")
    args = p.parse_args(argv)

    blind = torch.load(args.blind, weights_only=True, map_location="cpu")
    meta = (blind.get("infos") or {}).get("meta", {})
    if meta.get("task") != "g1_mlp":
        raise SystemExit(f"{args.blind} is a {meta.get('task')!r} checkpoint, not g1_mlp")
    task = get_task("g1_mlp_scan", paper=bool(meta.get("paper")))
    for s in args.settings:
        apply_setting(task, s)
    task.train["seed"] = args.seed
    env = G1TagaEnv(task.env, num_envs=args.num_envs or task.cpu_num_envs, seed=args.seed)
    runner = TagaRunner(env, task.train, log_dir=None, meta={"task": task.name, "variant": task.variant, "stage": 1})
    alg = runner.alg
    for name, model, state in (("actor", alg.actor, blind["actor_state_dict"]), ("critic", alg.critic, blind["critic_state_dict"])):
        slices = model.group_slices()
        if "height_scan" not in slices or slices["height_scan"].stop != model.obs_dim:
            raise SystemExit(f"{name}: the height scan must be the last input group, got {list(slices)}")
        blind_dim = slices["height_scan"].start
        model.load_state_dict(widen_state(state, model.state_dict(), blind_dim))

    lr = args.learning_rate if args.learning_rate is not None else blind.get("learning_rate")
    if lr is not None:
        alg._set_learning_rate_after_load(float(lr))
    print(f"PPO learning rate: {alg.learning_rate:.3g}")

    # scan statistics from the new env under the widened (= blind) policy
    obs = env.get_observations()
    policy = runner.get_inference_policy("cpu")
    actor_rows, critic_rows = [], []
    with torch.inference_mode():
        for _ in range(args.steps):
            actor_rows.append(alg.actor._flat_obs(obs).clone())
            critic_rows.append(alg.critic._flat_obs(obs).clone())
            obs, _, _, _ = env.step(policy(obs))
    for model, rows in ((alg.actor, actor_rows), (alg.critic, critic_rows)):
        set_scan_statistics(model, torch.cat(rows), model.group_slices()["height_scan"].start)

    # the widened policy acts as the blind one
    blind_task = get_task("g1_mlp", stage=int(meta.get("stage", 1)), paper=bool(meta.get("paper")))
    blind_runner = TagaRunner(G1TagaEnv(blind_task.env, num_envs=1), blind_task.train, log_dir=None, meta=meta)
    blind_runner.load(args.blind, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    blind_policy = blind_runner.get_inference_policy("cpu")
    with torch.inference_mode():
        obs = env.get_observations()
        diff = (policy(obs) - blind_policy(obs)).abs().max().item()
    print(f"widened actor vs blind actor on {env.num_envs} observations: largest action difference {diff:.3g}")
    if not diff < 1e-5:
        raise SystemExit("the widened policy does not act as the blind one")
    runner.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
