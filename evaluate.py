"""Evaluate a checkpoint: the paper's Table 1 protocol (success rate per terrain), or the flat-ground protocol.

    python evaluate.py --checkpoint logs/g1_taga/<run>/model_1500.pt [--trials 100] [--sets gaps beam] [--difficulty 0.33]
        [--plot table1.png] [--stage2-conditions] [--set env.commands.lane_gain=1.0]

Evaluation runs in clean conditions (no observation noise, randomisation, pushes or terrain perturbations);
--stage2-conditions turns the stage-2 perturbations on for any checkpoint (stage 1 and 2 compared alike). The Table 1 protocol prints each set's success rate with its
95 % Wilson interval, at the fixed Table 1 geometry or, with --difficulty, at a training difficulty.
    python evaluate.py --checkpoint checkpoints/g1_mlp_flat.pt --protocol flat [--trials 10] [--csv flat.csv]

The flat protocol runs every command of a (v_x, yaw rate) grid for --trials episodes of 20 s and prints, per
command, the survival rate, the tracking errors |mean v - c| of each episode's mean velocity and the per-step
mean |v - c|, the mean speed and yaw rate, the mean swing (air) time of each foot, the stepping rate and the
time fractions with no / both feet down (taga.evaluation.FLAT_COLUMNS).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from collections.abc import Sequence

import torch

from taga.evaluation import (
    FLAT_COLUMNS, EvalCfg, FlatEvalCfg, clean_conditions, evaluate, evaluate_flat, stage2_conditions,
)
from taga.envs.g1_env import G1TagaEnv
from taga.runner import TagaRunner
from taga.tasks import apply_cli_settings, task_for_checkpoint
import terrains


def load_policy(checkpoint: str, stage2: bool = False, settings: Sequence[str] = ()):
    """(task factory, deterministic policy) of a checkpoint; the factory's env is clean, or under the stage-2
    perturbations when ``stage2`` (whatever stage the checkpoint was trained in), then has ``settings``
    (``SECTION.PATH=VALUE``, taga.tasks.apply_cli_settings) applied."""
    if not os.path.isfile(checkpoint):
        raise SystemExit(f"checkpoint not found: {checkpoint}")
    ckpt = torch.load(checkpoint, weights_only=True, map_location="cpu")
    conditions = stage2_conditions if stage2 else clean_conditions

    def factory():
        task = conditions(task_for_checkpoint(ckpt))
        apply_cli_settings(task, settings)
        return task

    task = factory()
    task.env.terrain.kind = "flat"
    env = G1TagaEnv(task.env, num_envs=1)
    runner = TagaRunner(env, task.train, log_dir=None, meta={"task": task.name, "variant": task.variant})
    runner.load(checkpoint, load_cfg={"actor": True, "critic": False, "optimizer": False, "iteration": False})
    return factory, runner.get_inference_policy("cpu")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--protocol", choices=("table1", "flat"), default="table1")
    p.add_argument("--trials", type=int, default=None, help="trials per set (table1, default 100) / per command (flat, default 10)")
    p.add_argument("--csv", default=None, help="flat: write the table as CSV here")
    p.add_argument("--sets", nargs="*", default=list(terrains.EVAL_SET_NAMES), choices=list(terrains.EVAL_SET_NAMES))
    p.add_argument("--command_vx", type=float, default=0.8)
    p.add_argument("--out", default=None, help="write the results as JSON here")
    p.add_argument("--difficulty", type=float, default=None,
                   help="table1: evaluate the single-type sets at this training difficulty in [0, 1] (level l is l/9) "
                        "instead of the fixed Table 1 geometry")
    p.add_argument("--plot", default=None, help="table1: bar chart of the success rates with their 95%% intervals (PNG)")
    p.add_argument("--stage2-conditions", dest="stage2_conditions", action="store_true",
                   help="evaluate under the stage-2 perturbations (observation noise, randomisation, pushes, perturbed "
                        "terrain) whatever stage the checkpoint was trained in (default: clean conditions)")
    p.add_argument("--set", dest="settings", action="append", default=[], metavar="SECTION.PATH=VALUE",
                   help="override a config value of the evaluation env, e.g. env.commands.lane_gain=1.0 (repeatable;"
                        " see taga.tasks.apply_setting)")
    args = p.parse_args(argv)
    factory, policy = load_policy(args.checkpoint, args.stage2_conditions, args.settings)
    if args.protocol == "flat":
        rows = evaluate_flat(factory(), policy, FlatEvalCfg(trials=args.trials or 10))
        print(f"conditions: {'stage 2 (noise, randomisation, pushes)' if args.stage2_conditions else 'clean'}")
        print_flat(rows)
        if args.csv:
            with open(args.csv, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=FLAT_COLUMNS)
                w.writeheader()
                w.writerows(rows)
        return
    cfg = EvalCfg(trials=args.trials or 100, sets=tuple(args.sets), command_vx=args.command_vx, difficulty=args.difficulty)
    results = evaluate(factory, policy, cfg)
    print(f"conditions: {'stage 2 (noise, randomisation, pushes, perturbed terrain)' if args.stage2_conditions else 'clean'}")
    print(f"{'terrain':<18}{'difficulty':>11}{'trials':>8}{'success':>10}{'95% Wilson interval':>22}")
    for r in results:
        d = r["difficulty"] if isinstance(r["difficulty"], str) else f"{r['difficulty']:.2f}"
        print(f"{r['terrain']:<18}{d:>11}{r['trials']:>8}{100 * r['success_rate']:>9.1f}%"
              f"{100 * r['ci95_low']:>12.1f}% - {100 * r['ci95_high']:.1f}%")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    if args.plot:
        plot_table1(results, args.plot, os.path.basename(args.checkpoint))


def plot_table1(results: list[dict], path: str, title: str) -> None:
    """Bar chart of the success rate per set with its 95 % Wilson interval."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = [r["terrain"] for r in results]
    rate = [100 * r["success_rate"] for r in results]
    err = [[100 * (r["success_rate"] - r["ci95_low"]) for r in results], [100 * (r["ci95_high"] - r["success_rate"]) for r in results]]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(names, rate, yerr=err, capsize=4, color="tab:blue")
    for k, r in enumerate(results):
        d = "T1" if isinstance(r["difficulty"], str) else f"d={r['difficulty']:.2f}"
        ax.text(k, 2, f"{r['successes']}/{r['trials']}\n{d}", ha="center", va="bottom", fontsize=7,
                color="white" if rate[k] > 15 else "black")  # inside the bar, or above an empty one
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate [%] (95 % Wilson)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def print_flat(rows: list[dict]) -> None:
    head = ["vx_cmd", "yaw_cmd", "trials", "survival", "vx_err", "vy_err", "yaw_err", "vx_err_s", "yaw_err_s",
            "vx_mean", "yaw_mean", "air_L", "air_R", "steps/s", "flight", "double", "reward/s"]
    print("".join(f"{h:>9}" for h in head))
    for r in rows:
        vals = [r[c] for c in FLAT_COLUMNS]
        print("".join(f"{v:>9}" if isinstance(v, (str, int)) else f"{v:>9.3f}" for v in vals))


if __name__ == "__main__":
    main()
