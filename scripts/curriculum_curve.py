"""Curriculum curve of a (possibly resumed, multi-session) g1_taga run: mean terrain level and each terrain type's
mean level against iterations and training wall-clock.

    python scripts/curriculum_curve.py /work/runs/taga_main [more run dirs of the same run] \
        --out docs/g1_taga_curriculum.png --csv docs/curves/g1_taga_curriculum.csv

* Mean level, episode length and reward per iteration come from the TensorBoard logs (``Curriculum/terrain_level``,
  ``Train/mean_episode_length``, ``Train/mean_reward``).
* Training wall-clock is the sum of rsl-rl's per-iteration ``Perf/collection_time`` + ``Perf/learning_time``, so
  the gaps between sessions of a resumed run do not count.
* Per-type mean levels per iteration come from the logs (``Curriculum/level_<type>``) where the env logged them;
  the per-checkpoint table (``--csv``) and the highest levels come from the checkpoints.
* Per-type levels are read from every checkpoint's env state (``env_state["curriculum"]``: each env's level and
  column; exact-resume checkpoints carry it): the mean level of the envs on each terrain type's columns (the
  column types the state recorded; ``terrains.allocate_columns`` of the default grid for states saved before they
  were) and the highest level any env of the type reached.
* ``mean_level_default_shares`` (CSV) weighs those per-type means by the default grid's shares
  (``terrains.DEFAULT_PROPORTIONS``): the logged mean level depends on how many envs each type has, so a run trained
  under other shares (``--set env.terrain.proportions=...``) is compared with the rest of its line on this one.
"""

from __future__ import annotations

import argparse
import csv
import glob
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
import torch  # noqa: E402

import terrains  # noqa: E402

TAGS = {"level": "Curriculum/terrain_level", "episode_length": "Train/mean_episode_length",
        "reward": "Train/mean_reward", "collect_s": "Perf/collection_time", "learn_s": "Perf/learning_time"}
"""Column -> TensorBoard tag."""


def broken(its: list[int], ys: list[float], max_step: float, xs: list[float] | None = None):
    """(x, y) with a NaN between consecutive points more than ``max_step`` iterations apart, so that a line does
    not bridge the stretches of the run without curriculum data (the flat-ground sessions); x defaults to its."""
    xs = list(its) if xs is None else list(xs)
    out_x, out_y = [], []
    for k, (i, x, y) in enumerate(zip(its, xs, ys)):
        if k and i - its[k - 1] > max_step:
            out_x.append(np.nan)
            out_y.append(np.nan)
        out_x.append(x)
        out_y.append(y)
    return out_x, out_y


def load_scalars(run_dirs: list[str]) -> dict[int, dict]:
    """Per-iteration scalars of every run dir (later dirs win on repeated iterations); ``type:<name>`` is the
    mean level of the envs on that terrain type's columns, as the env logs it (``Curriculum/level_<name>``)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: PLC0415

    rows: dict[int, dict] = {}
    for d in run_dirs:
        acc = EventAccumulator(d, size_guidance={"scalars": 0})
        acc.Reload()
        tags = set(acc.Tags()["scalars"])
        per_type = {f"type:{t}": f"Curriculum/level_{t}" for t in terrains.TYPE_NAMES}
        for col, tag in {**TAGS, **per_type}.items():
            if tag in tags:
                for ev in acc.Scalars(tag):
                    rows.setdefault(ev.step, {"iteration": ev.step})[col] = ev.value
    wall = 0.0
    for it in sorted(rows):
        r = rows[it]
        wall += r.get("collect_s", 0.0) + r.get("learn_s", 0.0)
        r["wall_h"] = wall / 3600.0
    return rows


def running_mean(ys: np.ndarray, n: int) -> list[float]:
    """Mean of each value and the up to n - 1 before it."""
    c = np.cumsum(np.concatenate([[0.0], np.asarray(ys, dtype=np.float64)]))
    k = np.arange(1, len(ys) + 1)
    lo = np.maximum(k - n, 0)
    return list((c[k] - c[lo]) / (k - lo))


def column_types(cur: dict) -> list[str]:
    """Terrain type of every grid column of a saved curriculum: as recorded (``column_types``), or, in a state
    saved before they were, as the default grid allocates them."""
    if "column_types" in cur:
        return list(cur["column_types"])
    return terrains.allocate_columns(terrains.DEFAULT_PROPORTIONS, int(cur["grid"][1]))  # as G1TagaEnv._retype_columns


def share_weighted_level(levels: dict[str, tuple[float, int]]) -> float:
    """The per-type mean levels weighted by the default grid's shares (renormalised over the types present)."""
    shares = {t: p for t, p in terrains.DEFAULT_PROPORTIONS.items() if t in levels}
    if not shares:
        return float("nan")
    return sum(p * levels[t][0] for t, p in shares.items()) / sum(shares.values())


def per_type_levels(run_dirs: list[str]) -> dict[int, dict[str, tuple[float, int]]]:
    """{iteration: {type: (mean level, max level)}} from the checkpoints' env states."""
    out: dict[int, dict[str, tuple[float, int]]] = {}
    for d in run_dirs:
        for path in glob.glob(os.path.join(d, "model_*.pt")):
            m = re.fullmatch(r"model_(\d+)\.pt", os.path.basename(path))
            if not m:
                continue
            ckpt = torch.load(path, weights_only=True, map_location="cpu")
            cur = (ckpt.get("env_state") or {}).get("curriculum")
            if cur is None:
                continue
            levels, cols = np.asarray(cur["levels"]), np.asarray(cur["cols"])
            types = np.asarray(column_types(cur))[cols]
            out[int(m.group(1))] = {t: (float(levels[types == t].mean()), int(levels[types == t].max()))
                                    for t in sorted(set(types.tolist()))}
    return dict(sorted(out.items()))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="log dirs of the run, in session order")
    p.add_argument("--out", default="docs/g1_taga_curriculum.png")
    p.add_argument("--csv", default=None, help="per-checkpoint table (iteration, wall-clock, mean and per-type levels)")
    args = p.parse_args(argv)
    scalars = load_scalars(args.runs)
    per_type = per_type_levels(args.runs)
    types = sorted({t for v in per_type.values() for t in v})

    if args.csv:
        os.makedirs(os.path.dirname(os.path.abspath(args.csv)), exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["iteration", "wall_h", "mean_level", "mean_level_default_shares", "episode_length",
                        *[f"{t}_mean" for t in types],
                        *[f"{t}_max" for t in types]])
            for it, lv in per_type.items():
                s = scalars.get(it, {})
                w.writerow([it, f"{s.get('wall_h', float('nan')):.4f}", f"{s.get('level', float('nan')):.4f}",
                            f"{share_weighted_level(lv):.4f}", f"{s.get('episode_length', float('nan')):.2f}",
                            *[f"{lv[t][0]:.3f}" if t in lv else "" for t in types],
                            *[lv[t][1] if t in lv else "" for t in types]])
        print(f"wrote {args.csv}")

    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    its = sorted(i for i in scalars if "level" in scalars[i])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    ax[0].plot(*broken(its, [scalars[i]["level"] for i in its], 1), label="mean level")
    ax0b = ax[0].twinx()
    ax0b.plot(*broken(its, [scalars[i].get("episode_length", np.nan) for i in its], 1), color="tab:gray", alpha=0.6,
              lw=0.8)
    ax0b.set_ylabel("mean episode length [steps]", color="tab:gray")
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("mean terrain level")
    ax[0].set_title("mean level (blue) and episode length (grey)")
    wall, level = broken(its, [scalars[i]["level"] for i in its], 1, [scalars[i]["wall_h"] for i in its])
    ax[1].plot(wall, level)
    ax[1].set_xlabel("training wall-clock [h] (collection + update, sessions summed)")
    ax[1].set_ylabel("mean terrain level")
    logged = sorted({k[5:] for r in scalars.values() for k in r if k.startswith("type:")})
    for t in logged:  # every iteration, from the logs: a 10-iteration running mean
        xs = [i for i in sorted(scalars) if f"type:{t}" in scalars[i]]
        ys = np.array([scalars[i][f"type:{t}"] for i in xs])
        ax[2].plot(*broken(xs, running_mean(ys, 10), 1), label=t, lw=1.0)
    for t in ([] if logged else types):  # older logs: the checkpoints' env states
        xs = sorted(per_type)
        spacing = float(np.median(np.diff(xs))) if len(xs) > 1 else 1.0
        ax[2].plot(*broken(xs, [per_type[i][t][0] if t in per_type[i] else np.nan for i in xs], 3 * spacing),
                   label=t, marker=".")
    ax[2].set_xlabel("iteration (logged, 10-iteration means)" if logged else "iteration (checkpoints)")
    ax[2].set_ylabel("mean level of the type's envs")
    ax[2].set_title("per terrain type")
    ax[2].legend(fontsize=7, ncol=2)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    last = max(per_type) if per_type else None
    if last is not None:
        print(f"iteration {last}: " + ", ".join(f"{t} {v[0]:.2f} (max {v[1]})" for t, v in per_type[last].items())
              + f"; at the default shares {share_weighted_level(per_type[last]):.2f}")


if __name__ == "__main__":
    main()
