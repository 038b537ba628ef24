"""Sample depth images next to the height-scan points, for a few terrains -> docs/sensor_samples.png.

Each row: one terrain type at a chosen level, the robot standing on the tile's spawn pad facing the
course. Left: the D435 depth image (36x64, normalised, near = dark). Right: the 21x21 scan seen from
above, coloured by z (relative to the pelvis), with the pelvis marked.

    python scripts/draw_sensor_samples.py [--level 7] [--out docs/sensor_samples.png]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from taga.envs.g1_env import G1TagaEnv  # noqa: E402
from taga.tasks import get_task  # noqa: E402

TYPES = ("gaps", "stairs_up", "stepping_stones", "beams", "platforms")


def panel(img: np.ndarray, scale: int, cmap: int, lo: float, hi: float) -> np.ndarray:
    u8 = (255 * np.clip((img - lo) / max(hi - lo, 1e-6), 0, 1)).astype(np.uint8)
    big = cv2.resize(u8, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    return cv2.applyColorMap(big, cmap)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--level", type=int, default=7)
    p.add_argument("--ahead", type=float, default=0.7, help="metres to move the robot past the spawn point")
    p.add_argument("--out", default=os.path.join("docs", "sensor_samples.png"))
    args = p.parse_args()
    task = get_task("g1_taga")
    env = G1TagaEnv(task.env, num_envs=len(TYPES), seed=0)
    tmap_types = env.terrain.map.tile_type[args.level]
    names = env.terrain.map.type_names
    cols = [int(np.nonzero(tmap_types == names.index(t))[0][0]) for t in TYPES]
    ids = torch.arange(len(TYPES))
    env.levels[:] = args.level
    env.cols[:] = torch.tensor(cols)
    env.cfg.init_yaw_noise = 0.0
    env.cfg.init_joint_noise = 0.0
    env._reset_envs(ids)
    env.np_qpos[:, 0] += args.ahead  # step up to the course so the scan reaches the feature
    env.batch.forward()
    env._state = env._build_state(advance=False)
    env._compute_sensors(torch.arange(len(TYPES)))
    depth = env.depth_buf[:, 0].numpy()
    scan = env.scan_buf.numpy()
    rows = []
    for k, name in enumerate(TYPES):
        d = panel(depth[k], 6, cv2.COLORMAP_BONE, 0.0, 1.0)  # 216 x 384
        # Scan from above: axis 1 (x, forward) up the image, axis 2 (y, left) to the left.
        z = scan[k, 2][::-1, ::-1]
        s = panel(z, 10, cv2.COLORMAP_VIRIDIS, -1.5, 0.2)  # 210 x 210
        ci = int(round((0.0 - scan[k, 0, 0, 0]) / 0.1))  # pelvis row index in the scan
        cv2.circle(s, (105, 210 - 10 * ci - 5), 6, (0, 0, 255), -1)
        s = cv2.copyMakeBorder(s, 3, 3, 0, 0, cv2.BORDER_CONSTANT, value=(255, 255, 255))
        row = np.full((216, 384 + 20 + 210 + 160, 3), 255, np.uint8)
        row[:, :384] = d
        row[:, 404:614] = s[:216]
        cv2.putText(row, name, (624, 100), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(row, f"level {args.level}", (624, 125), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 60), 1, cv2.LINE_AA)
        rows.append(row)
        rows.append(np.full((8, row.shape[1], 3), 255, np.uint8))
    header = np.full((30, rows[0].shape[1], 3), 255, np.uint8)
    cv2.putText(header, "depth (0.4 m dark - 3 m light)", (5, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(header, "scan z from above (fwd up)", (404, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    out = np.concatenate([header] + rows)
    cv2.imwrite(args.out, out, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
