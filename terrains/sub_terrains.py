"""Sub-terrains: one tile of heights per call, ``f(difficulty, rng, cfg) -> SubTerrain``.

Tile-local conventions (the grid keeps them, shifted by the tile's world origin):

* ``heights[ix, iy]``: ``ix`` runs along +x, the traversal direction, ``iy`` along +y. Cell ``(ix, iy)``
  covers ``[ix * c, (ix + 1) * c) x [iy * c, (iy + 1) * c)`` with ``c = cfg.cell_size``; its value is the
  height of that whole square (the floor lookup) and the surface sample at its centre (mesh, hfield).
* The ground is at height 0. Gaps and pits have a finite floor at ``cfg.floor_height``.
* Layout along x: a flat spawn pad ``[0, spawn_pad_length)`` at height 0 spanning the tile's width, the
  course, and flat exit ground ``[size_x - exit_pad_length, size_x)``. The robot spawns at the pad's
  centre (on the tile's centre line) and walks along +x (heading 0). Every course returns to height 0
  where it ends, so tiles placed end to end meet at the same height.
* Every feature edge lies on a cell edge: lengths are snapped to whole cells and the ``params`` dict of
  a ``SubTerrain`` holds the snapped values, in metres.

Each parameter that grows with difficulty is an ``(easy, hard)`` pair, interpolated linearly:
``value = easy + (hard - easy) * difficulty``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

Range = tuple[float, float]

# Order fixes the integer type index that TerrainMap.tile_type stores; append, never reorder.
TYPE_NAMES: tuple[str, ...] = (
    "flat", "rough",
    "stairs_up", "stairs_down", "gaps", "stepping_stones", "beams", "boxes", "platforms",
    "slope_up", "slope_down",
    "c1", "c2",
)


# --------------------------------------------------------------------------------------------- configs


@dataclass(kw_only=True)
class SubTerrainCfg:
    """What every tile shares. The grid imposes its own ``size`` and ``cell_size`` on each tile."""

    size: tuple[float, float] = (8.0, 8.0)
    """Tile extent in metres: (length along x, the traversal direction; width along y)."""
    cell_size: float = 0.05
    """Edge of one height cell in metres; every feature edge is snapped to this grid."""
    spawn_pad_length: float = 2.0
    """Length along x of the flat pad at the tile's -x edge; the robot spawns at its centre."""
    exit_pad_length: float = 0.5
    """Length along x of the flat ground at the tile's +x edge, after the course."""
    floor_height: float = -1.5
    """Height of the finite floor of gaps and pits, relative to the ground at 0, in metres."""
    goal_margin: float = 0.5
    """The goal line lies this far (m) past the far edge of the course's last feature, within the tile."""


@dataclass(kw_only=True)
class FlatCfg(SubTerrainCfg):
    """Flat ground everywhere."""


@dataclass(kw_only=True)
class RoughCfg(SubTerrainCfg):
    """Random uniform noise on the ground, everywhere but the spawn pad."""

    noise_amplitude: Range = (0.005, 0.05)
    """Half range of the noise in metres: heights are uniform in [-a, a]."""
    noise_cell_size: float = 0.10
    """Edge of one noise patch in metres (a whole number of cells); each patch has one height."""


@dataclass(kw_only=True)
class StairsCfg(SubTerrainCfg):
    """A flight of stairs, a top (or bottom) landing, and the mirror flight back to the ground."""

    step_height: Range = (0.02, 0.22)
    """Riser height in metres (positive; stairs_down descends by it)."""
    tread: Range = (0.40, 0.30)
    """Tread depth along x in metres."""
    num_steps: int = 6
    """Risers per flight (the same number leads back to the ground)."""
    landing_length: float = 1.0
    """Length along x of the landing between the two flights, in metres."""


@dataclass(kw_only=True)
class GapsCfg(SubTerrainCfg):
    """Trenches across the whole tile width, separated by ground; the first starts at the spawn pad."""

    gap_width: Range = (0.10, 1.30)
    """Gap width along x in metres (paper hardware: 1.2 m)."""
    landing_length: Range = (1.50, 1.00)
    """Ground after each gap, along x, in metres; a gap is placed only if its landing fits."""


@dataclass(kw_only=True)
class SteppingStonesCfg(SubTerrainCfg):
    """Square stones on a regular grid over a pit; the lane centre line runs between two stone columns."""

    stone_size: Range = (0.45, 0.30)
    """Edge of a square stone in metres."""
    stone_spacing: Range = (0.50, 0.80)
    """Centre-to-centre distance of consecutive stone rows along x, in metres (paper hardware: 0.5-0.7)."""
    lateral_spacing: Range = (0.50, 0.40)
    """Centre-to-centre distance of stone columns along y, in metres."""
    height_variation: Range = (0.0, 0.15)
    """Peak-to-peak stone height variation in metres: tops uniform in [-v/2, v/2] (hardware: 0.1)."""


@dataclass(kw_only=True)
class BeamsCfg(SubTerrainCfg):
    """One straight beam along the lane centre line over a pit, from the spawn pad to the exit ground."""

    beam_width: Range = (1.00, 0.20)
    """Beam width along y in metres."""


@dataclass(kw_only=True)
class BoxesCfg(SubTerrainCfg):
    """Axis-aligned boxes at random places on the ground of the course; overlaps take the higher box."""

    box_height: Range = (0.02, 0.30)
    """Largest box height in metres; each box is uniform in [box_height_min_ratio, 1] x this."""
    box_height_min_ratio: float = 0.5
    """Lowest box height as a fraction of ``box_height``."""
    num_boxes: Range = (10, 25)
    """Number of boxes (rounded)."""
    box_footprint: Range = (0.40, 1.00)
    """Sampling interval (min, max) of each box side in metres; not interpolated by difficulty."""


@dataclass(kw_only=True)
class PlatformsCfg(SubTerrainCfg):
    """Elevated platforms across the tile width, alternating with ground: climb up, walk, step down."""

    platform_height: Range = (0.05, 0.50)
    """Platform top above the ground in metres (paper hardware: 0.4)."""
    platform_length: Range = (2.00, 1.20)
    """Platform length along x in metres."""
    ground_length: float = 1.0
    """Ground between two platforms, along x, in metres."""


@dataclass(kw_only=True)
class SlopeCfg(SubTerrainCfg):
    """A ramp, a flat top (or bottom), and the mirror ramp back to the ground."""

    slope_angle: Range = (0.0, 0.40)
    """Ramp inclination in radians (positive; slope_down descends)."""
    ramp_length: float = 2.0
    """Horizontal length of each ramp along x, in metres."""
    top_length: float = 1.0
    """Length along x of the flat part between the ramps, in metres."""


# --------------------------------------------------------------------------------------------- result


@dataclass
class SubTerrain:
    """One generated tile, in tile-local coordinates (cell (0, 0)'s corner at (0, 0))."""

    heights: np.ndarray
    """(nx, ny) float32, ``heights[ix, iy]``, ix along x (traversal), iy along y."""
    cell_size: float
    """Edge of one cell in metres."""
    spawn: np.ndarray
    """(3,) spawn point: centre of the spawn pad, z = ground height there."""
    heading: float
    """Traversal heading in radians (0: +x), pointing across the tile from the spawn pad."""
    pad: tuple[int, int, int, int]
    """Spawn pad as half-open cell ranges (ix0, ix1, iy0, iy1); every cell in it equals spawn z."""
    goal_distance: float
    """Distance along the heading from the spawn point to the goal line (past the end of the course)."""
    params: dict = field(default_factory=dict)
    """Geometry actually used, snapped to cells: lengths in metres, keys ending in ``_cells`` (and
    ``boxes``: (ix0, ix1, iy0, iy1, height)) in tile-local cell indices; plus ``type`` and ``difficulty``."""

    @property
    def direction(self) -> np.ndarray:
        """Unit 2-vector of the traversal heading."""
        return np.array([math.cos(self.heading), math.sin(self.heading)])


# --------------------------------------------------------------------------------------------- helpers


def lerp(pair: Range, difficulty: float) -> float:
    """Interpolate an (easy, hard) pair at a difficulty in [0, 1]."""
    easy, hard = pair
    return float(easy + (hard - easy) * difficulty)


def to_cells(length: float, cell_size: float, minimum: int = 0) -> int:
    """A length in metres as the nearest whole number of cells (at least ``minimum``)."""
    return max(minimum, int(math.floor(length / cell_size + 0.5)))


def tile_cells(cfg: SubTerrainCfg) -> tuple[int, int]:
    """(nx, ny) of a tile; the size must be a whole number of cells."""
    nx, ny = (to_cells(s, cfg.cell_size) for s in cfg.size)
    if abs(nx * cfg.cell_size - cfg.size[0]) > 1e-6 or abs(ny * cfg.cell_size - cfg.size[1]) > 1e-6:
        raise ValueError(f"tile size {cfg.size} m is not a whole number of {cfg.cell_size} m cells")
    return nx, ny


def _tidy(value):
    """Round float noise of snapped lengths (e.g. 189 * 0.05) away, inside tuples and lists too."""
    if isinstance(value, float):
        return round(value, 9)
    if isinstance(value, (tuple, list)):
        return type(value)(_tidy(v) for v in value)
    return value


def check_difficulty(difficulty: float) -> float:
    d = float(difficulty)
    if not 0.0 <= d <= 1.0:
        raise ValueError(f"difficulty must lie in [0, 1], got {difficulty}")
    return d


class Course:
    """A tile being built: the height array, the spawn pad, and the free course range [i0, i1) along x.

    The ``draw_*`` functions below write one feature starting at a cell ``i`` and return the cell where it
    ends (ground at 0 from there on); chaining them builds a lane (the eval sets C1 and C2 do).
    """

    def __init__(self, cfg: SubTerrainCfg, name: str, difficulty: float):
        self.cfg = cfg
        self.c = cfg.cell_size
        self.nx, self.ny = tile_cells(cfg)
        self.heights = np.zeros((self.nx, self.ny), dtype=np.float32)
        self.i0 = to_cells(cfg.spawn_pad_length, self.c, minimum=1)
        self.i1 = self.nx - to_cells(cfg.exit_pad_length, self.c)
        if self.i1 <= self.i0:
            raise ValueError(f"{name}: pads ({cfg.spawn_pad_length} + {cfg.exit_pad_length} m) leave no course"
                             f" on a {cfg.size[0]} m tile")
        self.name = name
        self.params: dict = {"type": name, "difficulty": difficulty}

    def fits(self, i_end: int, what: str) -> None:
        if i_end > self.i1:
            raise ValueError(f"{self.name}: {what} needs {(i_end - self.i0) * self.c:.2f} m of course, the tile"
                             f" has {(self.i1 - self.i0) * self.c:.2f} m (size {self.cfg.size}, pads"
                             f" {self.cfg.spawn_pad_length} + {self.cfg.exit_pad_length} m)")

    def finish(self, i_end: int) -> SubTerrain:
        c = self.c
        spawn = np.array([self.i0 * c / 2.0, self.ny * c / 2.0, 0.0])
        goal_x = min(i_end * c + self.cfg.goal_margin, self.nx * c)
        self.params["course_end"] = i_end * c
        raw = ("boxes", "stone_tops")  # random draws: kept exactly as written into the array
        self.params = {k: v if k in raw else _tidy(v) for k, v in self.params.items()}
        return SubTerrain(
            heights=self.heights, cell_size=c, spawn=spawn, heading=0.0,
            pad=(0, self.i0, 0, self.ny), goal_distance=float(goal_x - spawn[0]), params=self.params,
        )


def draw_profile(course: Course, i: int, profile: np.ndarray, what: str) -> int:
    """Write a 1-D height profile along x (constant across y) from cell i; return its end."""
    end = i + len(profile)
    course.fits(end, what)
    course.heights[i:end, :] = profile[:, None]
    return end


def draw_stairs(course: Course, i: int, step: float, tread_cells: int, num_steps: int, landing_cells: int) -> int:
    """``num_steps`` risers of ``step`` (negative: down), a landing, then the mirror flight back to 0."""
    levels = np.arange(1, num_steps, dtype=np.float64) * step
    up = np.repeat(levels, tread_cells)
    landing = np.full(landing_cells, num_steps * step)
    return draw_profile(course, i, np.concatenate([up, landing, up[::-1]]), "stairs")


def draw_gap(course: Course, i: int, gap_cells: int) -> int:
    """A trench across the whole width down to the floor; return its far edge."""
    return draw_profile(course, i, np.full(gap_cells, course.cfg.floor_height), "gap")


def draw_platform(course: Course, i: int, height: float, length_cells: int) -> int:
    """A platform across the whole width: riser up at i, riser down at its end."""
    return draw_profile(course, i, np.full(length_cells, height), "platform")


def draw_ridge(course: Course, i: int, slope: float, ramp_cells: int, top_cells: int) -> int:
    """A ramp of gradient ``slope`` (tan of the angle; negative: down), a flat top, the mirror ramp."""
    c = course.c
    ramp = (np.arange(ramp_cells) + 0.5) * c * slope  # sampled at cell centres
    top = np.full(top_cells, ramp_cells * c * slope)
    return draw_profile(course, i, np.concatenate([ramp, top, ramp[::-1]]), "slope")


def draw_stones(course: Course, i: int, size_cells: int, spacing_cells: int, lateral_cells: int,
                num_rows: int, variation: float, rng: np.random.Generator) -> int:
    """Stone rows over a pit from cell i. The pit edge-gap before the first and after the last row equals
    the gap between rows; stone columns straddle the tile's centre line. Returns the pit's far edge."""
    edge = spacing_cells - size_cells
    end = i + 2 * edge + (num_rows - 1) * spacing_cells + size_cells
    course.fits(end, "stepping stones")
    ny = course.ny
    # Row index of each x cell (-1: pit), column index of each y cell (-1: pit).
    row_of = np.full(end - i, -1)
    starts_x = edge + spacing_cells * np.arange(num_rows)
    for k, s in enumerate(starts_x):
        row_of[s:s + size_cells] = k
    centre = ny / 2.0
    half = int(math.ceil((centre + size_cells) / lateral_cells)) + 1
    col_centres = centre + (np.arange(-half, half) + 0.5) * lateral_cells
    starts_y = np.floor(col_centres - size_cells / 2.0 + 0.5).astype(int)
    keep = (starts_y >= 0) & (starts_y + size_cells <= ny)
    starts_y = starts_y[keep]
    col_of = np.full(ny, -1)
    for m, s in enumerate(starts_y):
        col_of[s:s + size_cells] = m
    tops = rng.uniform(-variation / 2.0, variation / 2.0, size=(num_rows, len(starts_y))) if variation > 0 \
        else np.zeros((num_rows, len(starts_y)))
    on = (row_of[:, None] >= 0) & (col_of[None, :] >= 0)
    block = np.where(on, tops[np.maximum(row_of, 0)[:, None], np.maximum(col_of, 0)[None, :]],
                     course.cfg.floor_height)
    course.heights[i:end, :] = block
    course.params.setdefault("stone_row_cells", []).extend((i + starts_x).tolist())
    course.params["stone_col_cells"] = starts_y.tolist()
    course.params.setdefault("stone_tops", []).extend(tops.tolist())
    return end


def draw_beam(course: Course, i: int, width_cells: int, length_cells: int) -> int:
    """A pit from cell i with one beam of ``width_cells`` centred on the tile's centre line."""
    end = i + length_cells
    course.fits(end, "beam")
    j0 = (course.ny - width_cells) // 2
    block = np.full((length_cells, course.ny), course.cfg.floor_height)
    block[:, j0:j0 + width_cells] = 0.0
    course.heights[i:end, :] = block
    course.params["beam_y_cells"] = (j0, j0 + width_cells)
    return end


# --------------------------------------------------------------------------------------------- tiles


def flat(difficulty: float, rng: np.random.Generator, cfg: FlatCfg) -> SubTerrain:
    """Flat ground. The goal line is the start of the exit ground."""
    course = Course(cfg, "flat", check_difficulty(difficulty))
    return course.finish(course.i1)


def rough(difficulty: float, rng: np.random.Generator, cfg: RoughCfg) -> SubTerrain:
    """Uniform noise in [-a, a] on square patches of ``noise_cell_size``, everywhere but the spawn pad."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "rough", d)
    a = lerp(cfg.noise_amplitude, d)
    k = to_cells(cfg.noise_cell_size, course.c, minimum=1)
    n = course.nx - course.i0
    coarse = rng.uniform(-a, a, size=(-(-n // k), -(-course.ny // k)))
    course.heights[course.i0:, :] = np.repeat(np.repeat(coarse, k, 0), k, 1)[:n, :course.ny]
    course.params.update(noise_amplitude=a, noise_cell_size=k * course.c)
    return course.finish(course.nx)


def _stairs(difficulty: float, cfg: StairsCfg, sign: float, name: str) -> SubTerrain:
    d = check_difficulty(difficulty)
    course = Course(cfg, name, d)
    c = course.c
    step = lerp(cfg.step_height, d)
    tread = to_cells(lerp(cfg.tread, d), c, minimum=1)
    landing = to_cells(cfg.landing_length, c, minimum=1)
    end = draw_stairs(course, course.i0, sign * step, tread, cfg.num_steps, landing)
    course.params.update(step_height=step, tread=tread * c, num_steps=cfg.num_steps, landing_length=landing * c,
                         total_rise=sign * step * cfg.num_steps)
    return course.finish(end)


def stairs_up(difficulty: float, rng: np.random.Generator, cfg: StairsCfg) -> SubTerrain:
    """Climb ``num_steps`` risers to a landing, then descend back to the ground."""
    return _stairs(difficulty, cfg, +1.0, "stairs_up")


def stairs_down(difficulty: float, rng: np.random.Generator, cfg: StairsCfg) -> SubTerrain:
    """Descend ``num_steps`` risers to a landing, then climb back to the ground."""
    return _stairs(difficulty, cfg, -1.0, "stairs_down")


def gaps(difficulty: float, rng: np.random.Generator, cfg: GapsCfg) -> SubTerrain:
    """Gap, landing, gap, landing, ... from the spawn pad on, as many as fit with their landings."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "gaps", d)
    c = course.c
    gap = to_cells(lerp(cfg.gap_width, d), c, minimum=1)
    landing = to_cells(lerp(cfg.landing_length, d), c, minimum=1)
    i, starts = course.i0, []
    while i + gap + landing <= course.i1:
        starts.append(i)
        i = draw_gap(course, i, gap) + landing
    if not starts:
        course.fits(i + gap + landing, "one gap and its landing")
    course.params.update(gap_width=gap * c, landing_length=landing * c, num_gaps=len(starts),
                         gap_start_cells=starts)
    return course.finish(i)


def stepping_stones(difficulty: float, rng: np.random.Generator, cfg: SteppingStonesCfg) -> SubTerrain:
    """As many stone rows as fit in the course, over a pit with a finite floor."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "stepping_stones", d)
    c = course.c
    size = to_cells(lerp(cfg.stone_size, d), c, minimum=1)
    spacing = max(size, to_cells(lerp(cfg.stone_spacing, d), c, minimum=1))
    lateral = max(size, to_cells(lerp(cfg.lateral_spacing, d), c, minimum=1))
    variation = lerp(cfg.height_variation, d)
    edge = spacing - size
    rows = (course.i1 - course.i0 - 2 * edge - size) // spacing + 1
    if rows < 1:
        course.fits(course.i0 + 2 * edge + size, "one row of stones")
    end = draw_stones(course, course.i0, size, spacing, lateral, rows, variation, rng)
    course.params.update(stone_size=size * c, stone_spacing=spacing * c, lateral_spacing=lateral * c,
                         height_variation=variation, num_rows=rows)
    return course.finish(end)


def beams(difficulty: float, rng: np.random.Generator, cfg: BeamsCfg) -> SubTerrain:
    """One beam over a pit along the whole course."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "beams", d)
    c = course.c
    width = to_cells(lerp(cfg.beam_width, d), c, minimum=1)
    end = draw_beam(course, course.i0, width, course.i1 - course.i0)
    course.params.update(beam_width=width * c, beam_length=(end - course.i0) * c)
    return course.finish(end)


def boxes(difficulty: float, rng: np.random.Generator, cfg: BoxesCfg) -> SubTerrain:
    """Random boxes in the course; ``params['boxes']`` lists (ix0, ix1, iy0, iy1, height) per box."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "boxes", d)
    c = course.c
    top = lerp(cfg.box_height, d)
    n = int(round(lerp(cfg.num_boxes, d)))
    lo, hi = (to_cells(v, c, minimum=1) for v in cfg.box_footprint)
    sx = rng.integers(lo, hi + 1, size=n)
    sy = rng.integers(lo, hi + 1, size=n)
    span = course.i1 - course.i0
    if span < hi:
        course.fits(course.i0 + hi, "the largest box")
    x0 = course.i0 + rng.integers(0, span - sx + 1)
    y0 = rng.integers(0, course.ny - sy + 1)
    h = rng.uniform(cfg.box_height_min_ratio * top, top, size=n)
    ix = np.arange(course.nx)[None, :, None]
    iy = np.arange(course.ny)[None, None, :]
    inside = ((ix >= x0[:, None, None]) & (ix < (x0 + sx)[:, None, None])
              & (iy >= y0[:, None, None]) & (iy < (y0 + sy)[:, None, None]))
    if n:
        course.heights[:] = np.max(np.where(inside, h[:, None, None], 0.0), axis=0)
    course.params.update(box_height=top, num_boxes=n,
                         boxes=[(int(a), int(a + b), int(e), int(e + f), float(g))
                                for a, b, e, f, g in zip(x0, sx, y0, sy, h)])
    return course.finish(course.i1)


def platforms(difficulty: float, rng: np.random.Generator, cfg: PlatformsCfg) -> SubTerrain:
    """Platform, ground, platform, ... from the spawn pad on, as many platforms as fit."""
    d = check_difficulty(difficulty)
    course = Course(cfg, "platforms", d)
    c = course.c
    height = lerp(cfg.platform_height, d)
    length = to_cells(lerp(cfg.platform_length, d), c, minimum=1)
    ground = to_cells(cfg.ground_length, c, minimum=1)
    i, end, starts = course.i0, course.i0, []
    while i + length <= course.i1:
        starts.append(i)
        end = draw_platform(course, i, height, length)
        i = end + ground
    if not starts:
        course.fits(i + length, "one platform")
    course.params.update(platform_height=height, platform_length=length * c, ground_length=ground * c,
                         num_platforms=len(starts), platform_start_cells=starts)
    return course.finish(end)


def _slope(difficulty: float, cfg: SlopeCfg, sign: float, name: str) -> SubTerrain:
    d = check_difficulty(difficulty)
    course = Course(cfg, name, d)
    c = course.c
    angle = lerp(cfg.slope_angle, d)
    ramp = to_cells(cfg.ramp_length, c, minimum=1)
    top = to_cells(cfg.top_length, c)
    end = draw_ridge(course, course.i0, sign * math.tan(angle), ramp, top)
    course.params.update(slope_angle=angle, ramp_length=ramp * c, top_length=top * c,
                         total_rise=sign * math.tan(angle) * ramp * c)
    return course.finish(end)


def slope_up(difficulty: float, rng: np.random.Generator, cfg: SlopeCfg) -> SubTerrain:
    """Ramp up, flat top, ramp down to the ground."""
    return _slope(difficulty, cfg, +1.0, "slope_up")


def slope_down(difficulty: float, rng: np.random.Generator, cfg: SlopeCfg) -> SubTerrain:
    """Ramp down, flat bottom, ramp up to the ground."""
    return _slope(difficulty, cfg, -1.0, "slope_down")


SubTerrainFn = Callable[[float, np.random.Generator, SubTerrainCfg], SubTerrain]

TERRAIN_FUNCTIONS: dict[str, SubTerrainFn] = {
    "flat": flat, "rough": rough,
    "stairs_up": stairs_up, "stairs_down": stairs_down, "gaps": gaps, "stepping_stones": stepping_stones,
    "beams": beams, "boxes": boxes, "platforms": platforms, "slope_up": slope_up, "slope_down": slope_down,
}
"""Training sub-terrain types by name (the eval-only composites C1/C2 live in terrains.eval_sets)."""


def default_sub_terrain_cfgs() -> dict[str, SubTerrainCfg]:
    """A fresh default config for every training type."""
    return {
        "flat": FlatCfg(), "rough": RoughCfg(),
        "stairs_up": StairsCfg(), "stairs_down": StairsCfg(),
        "gaps": GapsCfg(), "stepping_stones": SteppingStonesCfg(), "beams": BeamsCfg(), "boxes": BoxesCfg(),
        "platforms": PlatformsCfg(), "slope_up": SlopeCfg(), "slope_down": SlopeCfg(),
    }
