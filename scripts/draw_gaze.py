"""Gaze of a trained TAGA actor on a few terrains -> docs/gaze_sample.png.

Top-down view of the full 21x21 height scan (black dots, forward is up) and the gaze ROI's 11x11 points
coloured by their attention weight (red high, blue low), with the gaze centre r marked; one panel per
terrain type, the robot on the tile's course. As in the paper's Fig. 4, but from whatever checkpoint is given.

    python scripts/draw_gaze.py --checkpoint logs/g1_taga/<run>/model_1500.pt [--level 5]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from evaluate import load_policy  # noqa: E402
from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.viz import attention_colors  # noqa: E402

TYPES = ("gaps", "stepping_stones", "beams", "stairs_up")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--level", type=int, default=5)
    p.add_argument("--ahead", type=float, default=0.7)
    p.add_argument("--out", default=os.path.join("docs", "gaze_sample.png"))
    args = p.parse_args()
    factory, policy = load_policy(args.checkpoint)
    task = factory()
    env = G1TagaEnv(task.env, num_envs=len(TYPES), seed=0)
    names = env.terrain.map.type_names
    row_types = env.terrain.map.tile_type[args.level]
    env.levels[:] = args.level
    env.cols[:] = torch.tensor([int(np.nonzero(row_types == names.index(t))[0][0]) for t in TYPES])
    env.cfg.init_yaw_noise = env.cfg.init_joint_noise = 0.0
    env._reset_envs(torch.arange(len(TYPES)))
    env.np_qpos[:, 0] += args.ahead
    env.batch.forward()
    env._state = env._build_state(advance=False)
    env._compute_sensors(torch.arange(len(TYPES)))
    obs = env._compute_obs()
    info = policy.inspect(obs)
    size, pad = 300, 30
    panels = []
    for k, name in enumerate(TYPES):
        img = np.full((size + 40, size, 3), 255, np.uint8)
        scan = obs["height_scan"][k].numpy()
        xs, ys = scan[0].ravel(), scan[1].ravel()
        lo, span = xs.min(), xs.max() - xs.min()

        def px(x, y):  # forward (+x) up, left (+y) left
            return int(pad + (ys.max() - y) / span * (size - 2 * pad)), int(pad + (xs.max() - x) / span * (size - 2 * pad))

        z = scan[2].ravel()
        for x, y, h in zip(xs, ys, z):
            g = int(np.clip(180 * (1 - (h + 1.5) / 1.7), 0, 180))
            cv2.circle(img, px(x, y), 3, (g, g, g), -1)
        roi = info["crop_points"][k].numpy()
        cols = attention_colors(info["attention"][k].numpy())
        for (x, y), c in zip(roi[:2].reshape(2, -1).T, cols):
            cv2.circle(img, px(x, y), 5, (int(c[2]), int(c[1]), int(c[0])), -1)
        cv2.circle(img, px(0.0, 0.0), 7, (0, 160, 0), 2)  # pelvis
        r = info["roi"][k].tolist()
        cv2.putText(img, f"{name}  r=({r[0]:.2f}, {r[1]:.2f})", (8, size + 28), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        panels.append(img)
    cv2.imwrite(args.out, np.concatenate(panels, axis=1), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
