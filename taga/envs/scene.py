"""The env's view of the terrain: one heightmap (from the ``terrains`` package) baked into MuJoCo hfields
(one per tile), the per-tile metadata resets and the curriculum use, and batched torch look-ups.

The heightmap is the single source of truth: physics collides with hfields cut from it, the sensors
(height scan, depth) and every terrain-dependent reward and termination read the same array.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

import terrains
from taga.envs.config import TerrainCfg
from taga.envs.hfield import add_heightmap_hfields
from taga.envs.robot import ROBOT_CONTYPE, TERRAIN_CONTYPE
from taga.envs.sensors import Heightmap

WALKABLE_ABOVE_FLOOR = 0.25
"""A cell counts as walkable surface (not a pit floor) when it is this far above the tiles' floor [m]."""
HFIELD_TILE_CELLS = 160
"""Edge of one MuJoCo hfield in cells (8 m at 5 cm), independent of the terrain's own tiles: DESIGN.md
measured per-tile hfields ~20% faster than one huge one; the last hfield of a row may be partial."""
HFIELD_SAMPLES_PER_CELL = 2
"""hfield samples per heightmap cell and axis: walls become ramps c / k wide (2.5 cm). k = 4 narrows them but
made physics ~33 % slower and the hfield data 4x larger (docs/sensors.md); the depth camera casts against
this same surface (DepthCameraCfg.surface_samples_per_cell)."""
BOUNDS_MARGIN = 0.5
"""The pelvis leaves the valid terrain this close to the map's edge [m]."""


def _terrain_map(cfg: TerrainCfg) -> terrains.TerrainMap:
    kind = cfg.kind
    if kind == "flat":
        return terrains.generate_grid(terrains.flat_grid_cfg(num_rows=4, num_cols=4), seed=cfg.seed)
    if kind == "rough":
        return terrains.generate_grid(terrains.rough_grid_cfg(num_rows=cfg.num_rows), seed=cfg.seed)
    if kind == "grid":
        shares = {} if cfg.proportions is None else {"proportions": dict(cfg.proportions)}
        grid = terrains.TerrainGridCfg(num_rows=cfg.num_rows, num_cols=cfg.num_cols, pit_free_rows=cfg.pit_free_rows,
                                       perturbation=cfg.perturbation, **shares)
        return terrains.generate_grid(grid, seed=cfg.seed)
    if kind.startswith("eval:"):
        # "eval:<set>" is the Table 1 geometry, "eval:<set>@<difficulty>" the training geometry at that difficulty
        name, _, level = kind.split(":", 1)[1].partition("@")
        if name not in terrains.EVAL_SET_NAMES:
            raise ValueError(f"unknown evaluation set '{name}'; known: {list(terrains.EVAL_SET_NAMES)}")
        try:
            difficulty = float(level) if level else None
        except ValueError:
            raise ValueError(f"terrain kind '{kind}': the difficulty after '@' must be a number in [0, 1]") from None
        return terrains.make_eval_set(name, seed=cfg.seed, difficulty=difficulty)
    raise ValueError(f"unknown terrain kind '{kind}': use flat, rough, grid or eval:<{'|'.join(terrains.EVAL_SET_NAMES)}>[@difficulty]")


class SceneTerrain:
    """A TerrainMap plus what the env derives from it once."""

    def __init__(self, cfg: TerrainCfg, tmap: terrains.TerrainMap):
        self.cfg = cfg
        self.map = tmap
        self.heightmap = Heightmap(np.ascontiguousarray(tmap.heights, np.float32), tmap.cell_size, tuple(tmap.origin))
        self.num_rows, self.num_cols = tmap.num_rows, tmap.num_cols
        self.curriculum = bool(cfg.curriculum and cfg.kind == "grid")
        self.steer = cfg.kind != "flat"
        self.tile_length = float(tmap.tile_cells[0] * tmap.cell_size)
        floor = float(tmap.heights.min())
        nx, ny = tmap.tile_cells
        b = tmap.border_cells
        # Terrain origin of each tile: its lowest walkable surface (pit floors excluded).
        origin_h = np.zeros((self.num_rows, self.num_cols), np.float32)
        for r in range(self.num_rows):
            for c in range(self.num_cols):
                tile = tmap.heights[b + r * nx: b + (r + 1) * nx, b + c * ny: b + (c + 1) * ny]
                walk = tile[tile > floor + WALKABLE_ABOVE_FLOOR]
                origin_h[r, c] = walk.min() if walk.size else tile.min()
        self.origin_height = origin_h

    @property
    def is_level(self) -> bool:
        """True when the whole heightmap is one height (the flat terrain)."""
        h = self.heightmap.heights
        return bool(h.size) and float(h.max()) == float(h.min())

    def add_to_spec(self, spec: mujoco.MjSpec) -> list[str]:
        """Add the terrain's collision geoms: hfields cut from the heightmap, or one plane where it is level.

        A level heightmap collides as a MuJoCo plane at its height: the same surface, and sphere-plane contacts
        cost a fraction of sphere-hfield ones (the robot's feet are spheres; contacts were ~70 % of physics
        time on the flat hfield, docs/results.md).
        """
        hm = self.heightmap
        if self.is_level:
            x0, x1, y0, y1 = hm.extent
            geom = spec.worldbody.add_geom(
                name="terrain_plane", type=mujoco.mjtGeom.mjGEOM_PLANE,
                pos=[0.5 * (x0 + x1), 0.5 * (y0 + y1), float(hm.heights[0, 0])],
                size=[0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.1], contype=TERRAIN_CONTYPE, conaffinity=ROBOT_CONTYPE,
            )
            return [geom.name]
        return add_heightmap_hfields(
            spec, hm.heights, hm.cell_size, hm.origin, HFIELD_TILE_CELLS, samples_per_cell=HFIELD_SAMPLES_PER_CELL,
            geom_kwargs={"contype": TERRAIN_CONTYPE, "conaffinity": ROBOT_CONTYPE},
        )

    def update_levels(self, levels, walked, commanded, rng) -> np.ndarray:
        return terrains.update_levels(levels, walked, commanded, self.tile_length, self.num_rows, rng)

    def to_torch(self, device) -> "TerrainTensors":
        hm = self.heightmap
        x0, x1, y0, y1 = hm.extent
        return TerrainTensors(
            heights=torch.as_tensor(hm.heights, device=device),
            cell_size=hm.cell_size,
            origin=torch.tensor(hm.origin, dtype=torch.float32, device=device),
            bounds=(x0 + BOUNDS_MARGIN, x1 - BOUNDS_MARGIN, y0 + BOUNDS_MARGIN, y1 - BOUNDS_MARGIN),
            spawn=torch.as_tensor(self.map.spawn, dtype=torch.float32, device=device),
            heading=torch.as_tensor(self.map.heading, dtype=torch.float32, device=device),
            origin_height=torch.as_tensor(self.origin_height, device=device),
        )


@dataclass
class TerrainTensors:
    """Batched torch look-ups into the heightmap and the tile tables (no per-env Python)."""

    heights: torch.Tensor
    cell_size: float
    origin: torch.Tensor
    bounds: tuple[float, float, float, float]
    spawn: torch.Tensor
    heading: torch.Tensor
    origin_height: torch.Tensor

    def height_at(self, xy: torch.Tensor) -> torch.Tensor:
        """Terrain height under (..., 2) world points (border cells extend outward)."""
        nx, ny = self.heights.shape
        ij = torch.floor((xy - self.origin) / self.cell_size).long()
        i = ij[..., 0].clamp(0, nx - 1)
        j = ij[..., 1].clamp(0, ny - 1)
        return self.heights[i, j]

    def out_of_bounds(self, xy: torch.Tensor) -> torch.Tensor:
        x0, x1, y0, y1 = self.bounds
        return (xy[..., 0] < x0) | (xy[..., 0] > x1) | (xy[..., 1] < y0) | (xy[..., 1] > y1)

    def tile_info(self, rows: torch.Tensor, cols: torch.Tensor):
        """(spawn (n, 3), heading (n,), origin height (n,)) of the given tiles."""
        return self.spawn[rows, cols], self.heading[rows, cols], self.origin_height[rows, cols]


def build_scene_terrain(cfg: TerrainCfg) -> SceneTerrain:
    return SceneTerrain(cfg, _terrain_map(cfg))
