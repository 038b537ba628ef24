"""The curriculum grid: rows are difficulty levels, columns are terrain types; one heightmap for all.

World conventions of a ``TerrainMap`` (shared with the sensors' lookup and the hfield/mesh builders):

* ``heights[ix, iy]`` with ``ix`` along world +x and ``iy`` along world +y, float32, metres.
* ``origin`` is the world (x, y) of the corner of cell (0, 0): cell (ix, iy) covers
  ``[x0 + ix*c, x0 + (ix+1)*c) x [y0 + iy*c, y0 + (iy+1)*c)``; the lookup is
  ``heights[floor((x - x0) / c), floor((y - y0) / c)]``. As a surface sample (mesh, MuJoCo hfield)
  the value sits at the cell's centre ``(x0 + (ix + 0.5) c, y0 + (iy + 0.5) c)``.
* Tile (row, col) occupies cells ``[b + row*nx, b + (row+1)*nx) x [b + col*ny, b + (col+1)*ny)`` with
  ``b = border_cells`` and ``(nx, ny) = tile_cells``; rows (levels) advance along +x, columns (types)
  along +y. With the default origin ``-border`` the corner of tile (0, 0) is the world origin.
* A flat border at height 0 surrounds the tiles. Robots walk along each tile's heading (0: +x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np

from terrains.perturbations import (
    TerrainPerturbationCfg, perturb_tile, perturbation_rng, roughness_field, roughness_weight,
)
from terrains.sub_terrains import (
    TERRAIN_FUNCTIONS, TYPE_NAMES, SubTerrain, SubTerrainCfg, default_sub_terrain_cfgs, flat, tile_cells, to_cells,
)

DEFAULT_PROPORTIONS: dict[str, float] = {
    "stepping_stones": 0.30,
    "stairs_up": 0.05, "stairs_down": 0.05, "slope_up": 0.05, "slope_down": 0.05,
    "gaps": 0.15, "boxes": 0.15, "platforms": 0.15, "beams": 0.05,
}
"""Terrain shares of the training grid, realised exactly by 20 columns (6, 1, 1, 1, 1, 3, 3, 3, 1). Paper
Appendix C.1: stepping stones 0.3 and stairs up/down, slopes up/down 0.05 each (kept), the remaining 0.5
"evenly distributed among gaps, box obstacles, and elevated platforms" (1/6 each). Ours: beams, a training
skill of Sec. 4 ("narrow-beam walking") and a Table 1 terrain that C.1 does not list, take one column (0.05)
of that remainder, and gaps, boxes and platforms share the rest evenly (0.15 each instead of 1/6)."""

PAPER_PROPORTIONS: dict[str, float] = {
    "stepping_stones": 0.30,
    "stairs_up": 0.05, "stairs_down": 0.05, "slope_up": 0.05, "slope_down": 0.05,
    "gaps": 1.0 / 6.0, "boxes": 1.0 / 6.0, "platforms": 1.0 / 6.0,
}
"""Appendix C.1's sampling probabilities as written (no beams); realised exactly by a multiple of 60 columns."""


@dataclass(kw_only=True)
class TerrainGridCfg:
    """The training grid."""

    num_rows: int = 10
    """Difficulty levels (paper Sec. 4: 10); row r has difficulty r / (num_rows - 1)."""
    num_cols: int = 20
    """Tiles per level, allocated to types by ``proportions`` (``allocate_columns``): every share times num_cols
    must be a whole number of columns (20 for ``DEFAULT_PROPORTIONS``), else the grid is refused."""
    tile_size: tuple[float, float] = (8.0, 8.0)
    """Tile extent in metres (x, y); imposed on every sub-terrain config."""
    cell_size: float = 0.05
    """Height cell edge in metres; imposed on every sub-terrain config."""
    border_size: float = 3.0
    """Width of the flat border around the tiles, in metres (whole cells)."""
    proportions: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_PROPORTIONS))
    """Sampling proportion of each type (normalised); a column share of the grid."""
    sub_terrains: dict[str, SubTerrainCfg] = field(default_factory=default_sub_terrain_cfgs)
    """Per-type configs (keys are names in ``terrains.TERRAIN_FUNCTIONS``)."""
    pit_free_rows: int = 1
    """Lowest curriculum rows on which the pit types (``PIT_TYPES``: gaps, stepping stones, beams) are flat
    ground; the column keeps its type, so its level is still counted as that type's. Above them the pit types
    run the paper's whole ramp over the remaining rows: row r >= k has difficulty (r - k) / (num_rows - 1 - k),
    so the first pit row is the paper's easiest pit (a 0.10 m gap) and the top row its hardest. A departure
    from the paper (docs/paper_map.md): at difficulty 0 those tiles already have a -1.5 m pit 0-5 cm past the
    spawn pad (a 0.10 m gap, stones with 5 cm edge gaps, a 1 m beam), and a policy that had just learned to
    walk on flat ground fell into them and was taught to stand (docs/results.md, "TAGA over the terrains" 2d);
    and a first pit row at the paper's row-1 difficulty (a 0.23 m gap) ended every episode at its first edge
    (2i). 0 keeps every row as the paper's interpolation."""
    perturbation: TerrainPerturbationCfg = field(default_factory=TerrainPerturbationCfg)
    """Stage-2 terrain perturbations (Perlin roughness, gap-edge transitions, edge obstacles); off unless
    ``perturbation.enabled``."""


PIT_TYPES: tuple[str, ...] = ("gaps", "stepping_stones", "beams")
"""Types whose courses are pits with a finite floor: where a misstep is a fall."""


def flat_grid_cfg(**overrides) -> TerrainGridCfg:
    """Flat tiles only (the env's first foundation map)."""
    return TerrainGridCfg(**{"proportions": {"flat": 1.0}, "num_cols": 1, **overrides})


def rough_grid_cfg(**overrides) -> TerrainGridCfg:
    """Random-uniform rough tiles only; the noise amplitude grows with the level."""
    return TerrainGridCfg(**{"proportions": {"rough": 1.0}, "num_cols": 4, **overrides})


@dataclass
class TerrainMap:
    """One heightmap for a grid of tiles plus the per-tile metadata an env and an evaluator need.
    Per-tile arrays have shape (num_rows, num_cols, ...); world units are metres and radians."""

    heights: np.ndarray
    """(Nx, Ny) float32 with Nx = num_rows * nx + 2 * border_cells, Ny = num_cols * ny + 2 * border_cells."""
    cell_size: float
    """Cell edge in metres."""
    origin: np.ndarray
    """(2,) world (x, y) of the corner of cell (0, 0)."""
    tile_cells: tuple[int, int]
    """(nx, ny) cells of one tile."""
    border_cells: int
    """Width of the flat border in cells."""
    tile_origin: np.ndarray
    """(R, C, 2) world (x, y) of each tile's -x/-y corner."""
    spawn: np.ndarray
    """(R, C, 3) world spawn point per tile (ground point at the spawn pad's centre)."""
    heading: np.ndarray
    """(R, C) traversal heading per tile, radians (0: +x)."""
    goal_distance: np.ndarray
    """(R, C) distance along the heading from the spawn point to the tile's goal line."""
    tile_type: np.ndarray
    """(R, C) int64 index into ``type_names``."""
    level: np.ndarray
    """(R, C) int64 curriculum level (the row)."""
    difficulty: np.ndarray
    """(R, C) float64 difficulty in [0, 1] the tile was generated at."""
    params: list[list[dict]]
    """[row][col] geometry actually used by each tile (SubTerrain.params)."""
    type_names: tuple[str, ...] = TYPE_NAMES
    """Names of the type indices."""
    name: str = "grid"
    """What this map is ('grid' or an eval set's name)."""

    @property
    def num_rows(self) -> int:
        return self.tile_type.shape[0]

    @property
    def num_cols(self) -> int:
        return self.tile_type.shape[1]

    @property
    def tile_size(self) -> np.ndarray:
        """(2,) tile extent in metres."""
        return np.asarray(self.tile_cells, dtype=np.float64) * self.cell_size

    @property
    def size(self) -> np.ndarray:
        """(2,) extent of the whole heightmap in metres."""
        return np.asarray(self.heights.shape, dtype=np.float64) * self.cell_size

    @property
    def direction(self) -> np.ndarray:
        """(R, C, 2) unit traversal direction per tile."""
        return np.stack([np.cos(self.heading), np.sin(self.heading)], axis=-1)

    @property
    def goal_xy(self) -> np.ndarray:
        """(R, C, 2) centre of each goal line; the line is perpendicular to the heading through it."""
        return self.spawn[..., :2] + self.goal_distance[..., None] * self.direction

    @property
    def column_type(self) -> np.ndarray:
        """(C,) type index of each column (the training grid keeps one type per column)."""
        return self.tile_type[0]

    def cell_index(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices of world points (floor lookup), clipped to the map."""
        ix = np.floor((np.asarray(x) - self.origin[0]) / self.cell_size).astype(np.int64)
        iy = np.floor((np.asarray(y) - self.origin[1]) / self.cell_size).astype(np.int64)
        return np.clip(ix, 0, self.heights.shape[0] - 1), np.clip(iy, 0, self.heights.shape[1] - 1)

    def height_at(self, x, y) -> np.ndarray:
        """Terrain height under world points (any broadcastable shapes), by the floor lookup."""
        return self.heights[self.cell_index(x, y)]

    def tile_at(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of the tile under world points; -1 where a point is outside every tile."""
        b = self.border_cells * self.cell_size
        fx = np.floor((np.asarray(x) - self.origin[0] - b) / self.tile_size[0]).astype(np.int64)
        fy = np.floor((np.asarray(y) - self.origin[1] - b) / self.tile_size[1]).astype(np.int64)
        out = (fx < 0) | (fx >= self.num_rows) | (fy < 0) | (fy >= self.num_cols)
        return np.where(out, -1, fx), np.where(out, -1, fy)

    def tile_slices(self, row: int, col: int) -> tuple[slice, slice]:
        """Index slices of tile (row, col) in ``heights``."""
        nx, ny = self.tile_cells
        b = self.border_cells
        return slice(b + row * nx, b + (row + 1) * nx), slice(b + col * ny, b + (col + 1) * ny)

    def progress(self, row, col, xy) -> np.ndarray:
        """Signed distance walked along the tile's heading from its spawn point, for points (..., 2)."""
        row, col = np.asarray(row), np.asarray(col)
        d = np.asarray(xy, dtype=np.float64) - self.spawn[row, col, :2]
        return np.sum(d * self.direction[row, col], axis=-1)

    def reached_goal(self, row, col, xy) -> np.ndarray:
        """True where a point has crossed the goal line of tile (row, col)."""
        return self.progress(row, col, xy) >= self.goal_distance[np.asarray(row), np.asarray(col)]

    def to_mesh(self):
        """The heightmap as a trimesh.Trimesh in world coordinates (see terrains.mesh)."""
        from terrains.mesh import heightmap_to_mesh
        return heightmap_to_mesh(self.heights, self.cell_size, self.origin)


def _positive_shares(proportions: dict[str, float]) -> tuple[list[str], np.ndarray]:
    """Names (in ``TYPE_NAMES`` order) and normalised shares of the types with a positive proportion."""
    for name, p in proportions.items():
        if name not in TERRAIN_FUNCTIONS:
            raise ValueError(f"unknown terrain type {name!r} in proportions; known: {sorted(TERRAIN_FUNCTIONS)}")
        if not (p >= 0.0 and math.isfinite(p)):
            raise ValueError(f"proportion of {name!r} must be a finite number >= 0, got {p}")
    names = [n for n in TYPE_NAMES if proportions.get(n, 0.0) > 0.0]
    if not names:
        raise ValueError("proportions has no type with a positive share")
    p = np.array([proportions[n] for n in names], dtype=np.float64)
    return names, p / p.sum()


_SHARE_TOL = 1e-6
"""A quota (share x columns) within this of a whole number counts as whole."""


def exact_column_count(proportions: dict[str, float], limit: int = 10_000) -> int:
    """The smallest column count at which every share is a whole number of columns (20 for
    ``DEFAULT_PROPORTIONS``, 60 for ``PAPER_PROPORTIONS``); its multiples are the other exact counts. Raises
    if no count up to ``limit`` is exact."""
    names, share = _positive_shares(proportions)
    n = 1
    for s in share:
        n = math.lcm(n, Fraction(float(s)).limit_denominator(limit).denominator)
        if n > limit:
            break
    if n > limit or not np.allclose(share * n, np.rint(share * n), rtol=0.0, atol=_SHARE_TOL):
        shares = dict(zip(names, share.round(6).tolist()))
        raise ValueError(f"no column count up to {limit} realises the shares {shares}")
    return n


def allocate_columns(proportions: dict[str, float], num_cols: int) -> list[str]:
    """Type name of each column; columns of one type are contiguous, in ``TYPE_NAMES`` order.

    With at least as many columns as types of positive proportion, the realised column shares are exactly the
    normalised proportions: every share x ``num_cols`` must be a whole number (``exact_column_count``), else a
    ValueError says which counts work. With fewer columns than types the grid cannot hold every type at all; it
    is a reduced grid (tests, previews) and takes the largest-remainder apportionment, ties to the type listed
    first in ``TYPE_NAMES``; its shares are not the configured ones."""
    if num_cols < 1:
        raise ValueError(f"num_cols must be at least 1, got {num_cols}")
    names, share = _positive_shares(proportions)
    quota = share * num_cols
    if num_cols >= len(names):
        count = np.rint(quota).astype(np.int64)
        if not np.allclose(quota, count, rtol=0.0, atol=_SHARE_TOL):
            try:
                hint = f"use a multiple of {exact_column_count(proportions)} columns"
            except ValueError as err:
                hint = str(err)
            raise ValueError(
                f"{num_cols} columns cannot realise the terrain shares exactly: share x columns ="
                f" {dict(zip(names, np.round(quota, 4).tolist()))} are not all whole numbers; {hint}, or fewer"
                f" columns than the {len(names)} types for a reduced test grid")
        return [n for n, k in zip(names, count) for _ in range(int(k))]
    count = np.floor(quota + 1e-9).astype(np.int64)
    while count.sum() < num_cols:  # largest remainder; argmax takes the first of equal remainders
        count[int(np.argmax(quota - count))] += 1
    return [n for n, k in zip(names, count) for _ in range(int(k))]


def assemble_map(tiles: list[list[SubTerrain]], type_index: np.ndarray, level: np.ndarray,
                 difficulty: np.ndarray, border_cells: int, name: str) -> TerrainMap:
    """Place equally sized tiles row by row (rows along +x) inside a flat border."""
    rows, cols = len(tiles), len(tiles[0])
    nx, ny = tiles[0][0].heights.shape
    c = tiles[0][0].cell_size
    heights = np.zeros((rows * nx + 2 * border_cells, cols * ny + 2 * border_cells), dtype=np.float32)
    origin = np.array([-border_cells * c, -border_cells * c])
    tile_origin = np.zeros((rows, cols, 2))
    spawn = np.zeros((rows, cols, 3))
    heading = np.zeros((rows, cols))
    goal = np.zeros((rows, cols))
    for r in range(rows):
        for k in range(cols):
            t = tiles[r][k]
            if t.heights.shape != (nx, ny) or t.cell_size != c:
                raise ValueError(f"tile ({r}, {k}) has shape {t.heights.shape} / cell {t.cell_size}, expected"
                                 f" {(nx, ny)} / {c}")
            x0, y0 = border_cells + r * nx, border_cells + k * ny
            heights[x0:x0 + nx, y0:y0 + ny] = t.heights
            tile_origin[r, k] = origin + np.array([x0, y0]) * c
            spawn[r, k] = t.spawn + np.array([*tile_origin[r, k], 0.0])
            heading[r, k] = t.heading
            goal[r, k] = t.goal_distance
    return TerrainMap(
        heights=heights, cell_size=c, origin=origin, tile_cells=(nx, ny), border_cells=border_cells,
        tile_origin=tile_origin, spawn=spawn, heading=heading, goal_distance=goal,
        tile_type=np.asarray(type_index, dtype=np.int64), level=np.asarray(level, dtype=np.int64),
        difficulty=np.asarray(difficulty, dtype=np.float64),
        params=[[tiles[r][k].params for k in range(cols)] for r in range(rows)], name=name,
    )


def tile_rng(seed: int, row: int, col: int) -> np.random.Generator:
    """The generator of tile (row, col): independent of the other tiles and of the allocation."""
    return np.random.default_rng([int(seed), int(row), int(col)])


def pit_difficulties(num_rows: int, pit_free_rows: int) -> np.ndarray:
    """(num_rows,) difficulty of each row of a pit type: 0 on the pit-free rows, then the paper's ramp from 0
    to 1 over the rows above them (1 on a single pit row; every row pit-free when pit_free_rows >= num_rows)."""
    r = np.arange(num_rows, dtype=np.float64)
    span = num_rows - 1 - pit_free_rows
    if span <= 0:
        return np.where(r < pit_free_rows, 0.0, 1.0)
    return np.clip((r - pit_free_rows) / span, 0.0, 1.0)


def generate_grid(cfg: TerrainGridCfg | None = None, seed: int = 0) -> TerrainMap:
    """Build the curriculum grid: tile (row, col) is the column's type at difficulty row / (rows - 1), the pit
    types at ``pit_difficulties`` (flat on their pit-free rows)."""
    cfg = cfg or TerrainGridCfg()
    if cfg.num_rows < 1:
        raise ValueError(f"num_rows must be at least 1, got {cfg.num_rows}")
    if cfg.pit_free_rows < 0:
        raise ValueError(f"pit_free_rows must be at least 0, got {cfg.pit_free_rows}")
    columns = allocate_columns(cfg.proportions, cfg.num_cols)
    missing = sorted(set(columns) - set(cfg.sub_terrains))
    if missing:
        raise ValueError(f"proportions name types without a config in sub_terrains: {missing}")
    sub_cfgs = {n: replace(cfg.sub_terrains[n], size=tuple(cfg.tile_size), cell_size=cfg.cell_size)
                for n in set(columns)}
    tile_cells(next(iter(sub_cfgs.values())))  # validates the tile size against the cell size
    border = to_cells(cfg.border_size, cfg.cell_size)
    rows, cols = cfg.num_rows, cfg.num_cols
    diff = np.array([r / (rows - 1) if rows > 1 else 0.0 for r in range(rows)])
    pit_diff = pit_difficulties(rows, cfg.pit_free_rows)
    tile_diff = np.zeros((rows, cols))
    pert = cfg.perturbation
    if pert.enabled:
        pert.validate()
    rough = pert.enabled and pert.roughness_amplitude > 0.0
    tiles, weights = [], []
    for r in range(rows):
        row_tiles, row_weights = [], []
        for k, name in enumerate(columns):
            d = float(pit_diff[r] if name in PIT_TYPES else diff[r])
            if r < cfg.pit_free_rows and name in PIT_TYPES:
                t = flat(d, tile_rng(seed, r, k), sub_cfgs[name])
                t.params["pit_free"] = name
            else:
                t = TERRAIN_FUNCTIONS[name](d, tile_rng(seed, r, k), sub_cfgs[name])
            tile_diff[r, k] = d
            if pert.enabled:
                perturb_tile(t, pert, perturbation_rng(seed, r, k))
            if rough:
                row_weights.append(roughness_weight(t, sub_cfgs[name].floor_height, pert.roughness_ramp_length,
                                                    first_col=k == 0, last_col=k == cols - 1))
            row_tiles.append(t)
        tiles.append(row_tiles)
        weights.append(row_weights)
    type_index = np.tile(np.array([TYPE_NAMES.index(n) for n in columns]), (rows, 1))
    level = np.repeat(np.arange(rows)[:, None], cols, axis=1)
    m = assemble_map(tiles, type_index, level, tile_diff, border, "grid")
    if rough:
        nx, ny = m.tile_cells
        field_ = roughness_field((rows * nx, cols * ny), m.cell_size, m.tile_origin[0, 0], pert, seed)
        field_ *= np.block(weights)
        m.heights[border:border + rows * nx, border:border + cols * ny] += field_
    return m
