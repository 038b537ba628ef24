"""Draw a top-down picture of the default training grid -> docs/terrain_grid.png.

World +x points right (the traversal direction; levels advance along it), +y points up (the type columns).
Colour is height (pits down to the finite floor are black), shaded by a light from the upper left so
that edges show; white dots are spawn points, white ticks the goal lines.

    python scripts/draw_terrain_grid.py [--out docs/terrain_grid.png] [--seed 0] [--px-per-m 10]
"""

from __future__ import annotations

import argparse
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from terrains import TerrainGridCfg, generate_grid  # noqa: E402

LOW, HIGH = -1.4, 1.4  # colour range in metres


def shade(h: np.ndarray, cell: float) -> np.ndarray:
    """Lambert shading in [0.55, 1] of a height image (rows: -y, cols: +x)."""
    gy, gx = np.gradient(h.astype(np.float64), cell)
    n = np.stack([-gx, gy, np.ones_like(h, dtype=np.float64)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    light = np.array([-0.5, 0.5, 0.7])
    light /= np.linalg.norm(light)
    return 0.55 + 0.45 * np.clip(n @ light, 0.0, 1.0)


def colour(h: np.ndarray, cell: float, floor: float) -> np.ndarray:
    u8 = np.clip((h - LOW) / (HIGH - LOW) * 255.0, 0, 255).astype(np.uint8)
    rgb = cv2.applyColorMap(u8, cv2.COLORMAP_VIRIDIS).astype(np.float64)
    rgb *= shade(h, cell)[..., None]
    rgb[h <= floor + 1e-3] = 0.0
    return rgb.astype(np.uint8)


def text(img, s, org, scale=0.45, colour=(20, 20, 20), thick=1):
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def draw(out: str, seed: int, px_per_m: float) -> None:
    cfg = TerrainGridCfg()
    m = generate_grid(cfg, seed)
    c = m.cell_size
    img_h = m.heights.T[::-1, :]  # image row 0 = largest y, image col = x
    rgb = colour(img_h, c, cfg.sub_terrains["gaps"].floor_height)
    scale = px_per_m * c
    rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    H, W = rgb.shape[:2]

    def px(x, y):  # world -> pixel in the resized map
        return (int(round((x - m.origin[0]) * px_per_m)), int(round(H - (y - m.origin[1]) * px_per_m)))

    tx, ty = m.tile_size
    for r in range(m.num_rows + 1):  # tile borders
        x = m.tile_origin[0, 0, 0] + r * tx
        cv2.line(rgb, px(x, m.tile_origin[0, 0, 1]), px(x, m.tile_origin[0, -1, 1] + ty), (255, 255, 255), 1)
    for k in range(m.num_cols + 1):
        y = m.tile_origin[0, 0, 1] + k * ty
        cv2.line(rgb, px(m.tile_origin[0, 0, 0], y), px(m.tile_origin[-1, 0, 0] + tx, y), (255, 255, 255), 1)
    for r in range(m.num_rows):
        for k in range(m.num_cols):
            sx, sy = m.spawn[r, k, :2]
            cv2.circle(rgb, px(sx, sy), 3, (255, 255, 255), -1, cv2.LINE_AA)
            gx, gy = m.goal_xy[r, k]
            cv2.line(rgb, px(gx, gy - 0.8), px(gx, gy + 0.8), (255, 255, 255), 2)

    left, top, right, bottom = 190, 60, 120, 70
    canvas = np.full((H + top + bottom, W + left + right, 3), 255, np.uint8)
    canvas[top:top + H, left:left + W] = rgb
    text(canvas, f"TAGA training grid: {m.num_rows} levels x {m.num_cols} columns, {tx:g} m tiles,"
                 f" {c * 100:g} cm cells (seed {seed})", (10, 22), 0.6, thick=1)
    text(canvas, "+x: traversal, level ->   +y: type columns ^   dot: spawn   tick: goal line", (10, 46), 0.45)
    for r in range(m.num_rows):  # level labels under each tile
        x = m.tile_origin[r, 0, 0] + tx / 2
        u, _ = px(x, 0)
        text(canvas, f"L{r}", (left + u - 10, top + H + 22), 0.5)
        text(canvas, f"d={m.difficulty[r, 0]:.2f}", (left + u - 22, top + H + 42), 0.38)
    for k in range(m.num_cols):  # type labels left of each column
        y = m.tile_origin[0, k, 1] + ty / 2
        _, v = px(0, y)
        text(canvas, f"{k:2d} {m.type_names[m.column_type[k]]}", (8, top + v + 5), 0.45)
    # colour bar
    x0, y0, bh = left + W + 30, top + 20, min(H - 40, 400)
    ramp = np.linspace(HIGH, LOW, bh)[:, None].repeat(20, 1)
    canvas[y0:y0 + bh, x0:x0 + 20] = colour(ramp, 1e9, -1e9)
    for v in (1.4, 0.7, 0.0, -0.7, -1.4):
        yy = y0 + int(round((HIGH - v) / (HIGH - LOW) * (bh - 1)))
        text(canvas, f"{v:+.1f} m", (x0 + 25, yy + 4), 0.4)
    canvas[y0 + bh + 10:y0 + bh + 30, x0:x0 + 20] = 0
    text(canvas, "floor", (x0 + 25, y0 + bh + 25), 0.4)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    if not cv2.imwrite(out, canvas, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {out}")
    print(f"wrote {out} ({canvas.shape[1]}x{canvas.shape[0]} px)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "docs",
                                                  "terrain_grid.png"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--px-per-m", type=float, default=10.0)
    args = ap.parse_args()
    draw(os.path.normpath(args.out), args.seed, args.px_per_m)


if __name__ == "__main__":
    main()
