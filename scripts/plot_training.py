"""Training curves of one or more runs: a CSV per run and one PNG, against iterations, samples and wall-clock.

    python scripts/plot_training.py logs/g1_mlp/<run> [more runs] --out docs/g1_mlp_flat_curve.png [--csv-dir docs/curves]

Reads each run's TensorBoard event file (what rsl-rl writes). Samples are iteration x num_envs x steps per env,
(--samples-per-iteration); rsl-rl logs ``Train/mean_episode_length`` etc. by iteration and
the event wall time by step, so the wall-clock axis is the event time since the first iteration. Needs matplotlib
(``pip install -e ".[plots]"``).
"""

from __future__ import annotations

import argparse
import csv
import os

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

COLUMNS = {
    "episode_length": "Train/mean_episode_length",
    "reward": "Train/mean_reward",
    "track_lin_vel": "Episode_Reward/track_lin_vel",
    "track_yaw_vel": "Episode_Reward/track_yaw_vel",
    "gait_contact": "Episode_Reward/gait_contact",
    "swing_clearance": "Episode_Reward/swing_clearance",
    "terrain_level": "Curriculum/terrain_level",
    "time_out": "Episode_Termination/time_out",
    "walked_m": "Episode_Distance/walked_m",
    "commanded_m": "Episode_Distance/commanded_m",
    "touchdowns_per_s": "Gait/touchdowns_per_s",
    "swing_s": "Gait/swing_s",
    "step_length_m": "Gait/step_length_m",
    "learning_rate": "Loss/learning_rate",
    "lr_min": "Loss/lr_min",
    "lr_max": "Loss/lr_max",
    "kl_first": "Loss/kl_first",
    "kl_mean": "Loss/kl_mean",
    "kl_max": "Loss/kl_max",
    "kl_last": "Loss/kl_last",
    "update_fraction": "Loss/update_fraction",
    "action_std": "Policy/mean_std",
}
"""CSV column -> TensorBoard tag (missing tags are left empty)."""


def load_run(run_dir: str) -> list[dict]:
    acc = EventAccumulator(run_dir, size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    by_it: dict[int, dict] = {}
    t0 = None
    for col, tag in COLUMNS.items():
        if tag not in tags:
            continue
        for ev in acc.Scalars(tag):
            row = by_it.setdefault(ev.step, {"iteration": ev.step})
            row[col] = ev.value
            row.setdefault("wall_s", ev.wall_time)
            t0 = ev.wall_time if t0 is None else min(t0, ev.wall_time)
    rows = [by_it[k] for k in sorted(by_it)]
    for r in rows:
        r["wall_s"] = r["wall_s"] - t0
    return rows


def write_csv(rows: list[dict], path: str) -> None:
    cols = ["iteration", "wall_s", *COLUMNS]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})


def plot(runs: dict[str, list[dict]], out: str, samples_per_it: dict[str, int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("episode_length", "mean episode length [steps]"), ("reward", "mean episode reward"),
              ("track_lin_vel", "track_lin_vel [reward/s]"), ("track_yaw_vel", "track_yaw_vel [reward/s]"),
              ("lr_max", "learning rate (max over update)")]
    if any("walked_m" in r for rows in runs.values() for r in rows):  # runs whose env logged Episode_Distance
        panels.insert(2, ("walked_m", "walked per ended episode [m]"))
    if any("terrain_level" in r for rows in runs.values() for r in rows):  # runs on the curriculum grid
        panels.insert(3, ("terrain_level", "mean terrain level"))
        panels.insert(4, ("swing_clearance", "swing_clearance [reward/s, as weighted]"))
    if any("swing_s" in r for rows in runs.values() for r in rows):  # runs whose env logged Gait/*
        panels.insert(-1, ("touchdowns_per_s", "touchdowns per env-second"))
        panels.insert(-1, ("swing_s", "mean swing of the ended episodes [s]"))
    fig, axes = plt.subplots(len(panels), 2, figsize=(11, 3.0 * len(panels)), squeeze=False)
    for i, (key, label) in enumerate(panels):
        for name, rows in runs.items():
            rs = [r for r in rows if key in r]
            if not rs:
                continue
            axes[i][0].plot([r["wall_s"] / 60 for r in rs], [r[key] for r in rs], label=name)
            axes[i][1].plot([r["iteration"] * samples_per_it[name] / 1e6 for r in rs], [r[key] for r in rs], label=name)
        axes[i][0].set_ylabel(label)
        if key.startswith("lr"):
            axes[i][0].set_yscale("log")
            axes[i][1].set_yscale("log")
    axes[-1][0].set_xlabel("wall-clock [min] (2-core CPU)")
    axes[-1][1].set_xlabel("samples [millions]")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("runs", nargs="+")
    p.add_argument("--out", required=True, help="PNG path")
    p.add_argument("--csv-dir", default=None, help="write <run name>.csv here")
    p.add_argument("--samples-per-iteration", type=int, default=256 * 24)
    args = p.parse_args(argv)
    runs = {os.path.basename(os.path.normpath(r)): load_run(r) for r in args.runs}
    if args.csv_dir:
        os.makedirs(args.csv_dir, exist_ok=True)
        for name, rows in runs.items():
            write_csv(rows, os.path.join(args.csv_dir, f"{name}.csv"))
    plot(runs, args.out, {name: args.samples_per_iteration for name in runs})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
