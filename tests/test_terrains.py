"""Terrains: geometry measured from the height arrays against the configs, grid layout and metadata,
curriculum rule, mesh export, eval sets. numpy only (trimesh for the mesh tests); well under 30 s."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import terrains as T
from terrains.sub_terrains import tile_cells

C = 0.05
FLOOR = -1.5
EPS = 1e-5


def make(name: str, d: float, cfg=None, seed: int = 0) -> T.SubTerrain:
    cfg = cfg if cfg is not None else T.default_sub_terrain_cfgs()[name]
    return T.TERRAIN_FUNCTIONS[name](d, np.random.default_rng(seed), cfg)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open (start, end) index ranges where a 1-D boolean mask is True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def risers(profile: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices i (between cell i-1 and i) and heights of the height jumps along a profile."""
    dz = np.diff(profile.astype(np.float64))
    idx = np.flatnonzero(np.abs(dz) > EPS)
    return idx + 1, dz[idx]


def constant_across_y(t: T.SubTerrain) -> np.ndarray:
    assert np.all(t.heights == t.heights[:, :1]), "profile terrain must be constant across y"
    return t.heights[:, 0].astype(np.float64)


def pad_end(t: T.SubTerrain) -> int:
    return t.pad[1]


def close_to_cfg(measured: float, cfg_value: float) -> bool:
    """A snapped length is within half a cell of the config's value."""
    return abs(measured - cfg_value) <= C / 2 + 1e-9


ALL_TYPES = list(T.TERRAIN_FUNCTIONS)


# ------------------------------------------------------------------------------------- every type


@pytest.mark.parametrize("name", ALL_TYPES)
@pytest.mark.parametrize("d", [0.0, 0.5, 1.0])
def test_tile_shape_pad_floor_and_heading(name, d):
    t = make(name, d)
    cfg = T.default_sub_terrain_cfgs()[name]
    nx, ny = tile_cells(cfg)
    assert (nx, ny) == (160, 160)
    assert t.heights.shape == (nx, ny) and t.heights.dtype == np.float32
    assert np.all(np.isfinite(t.heights))
    assert t.heights.min() >= cfg.floor_height - EPS
    # Flat spawn pad at the -x edge, full width, spawn point at its centre, on its surface.
    ix0, ix1, iy0, iy1 = t.pad
    assert (ix0, iy0, iy1) == (0, 0, ny) and ix1 == round(cfg.spawn_pad_length / C)
    assert np.all(t.heights[ix0:ix1, iy0:iy1] == t.spawn[2])
    assert t.spawn[2] == 0.0
    assert t.spawn[0] == pytest.approx(ix1 * C / 2) and t.spawn[1] == pytest.approx(ny * C / 2)
    # Heading +x: the course lies ahead of the pad; the goal line is past the course, inside the tile.
    assert t.heading == 0.0 and np.allclose(t.direction, [1.0, 0.0])
    assert t.params["course_end"] <= nx * C + EPS
    assert t.spawn[0] + t.goal_distance == pytest.approx(min(t.params["course_end"] + cfg.goal_margin, nx * C))
    # Every course returns to the ground: the tile's last cells (exit ground) are at 0 (rough: noise).
    if name != "rough":
        assert np.all(t.heights[-1] == 0.0)


@pytest.mark.parametrize("name", ALL_TYPES)
def test_same_rng_same_tile(name):
    a, b = make(name, 0.7, seed=3), make(name, 0.7, seed=3)
    assert np.array_equal(a.heights, b.heights)


def test_bad_difficulty_and_too_small_tile():
    with pytest.raises(ValueError, match="difficulty"):
        make("gaps", 1.5)
    with pytest.raises(ValueError, match="stairs"):
        make("stairs_up", 1.0, T.StairsCfg(size=(4.0, 4.0)))
    with pytest.raises(ValueError, match="whole number"):
        make("flat", 0.0, T.FlatCfg(size=(8.02, 8.0)))


# ------------------------------------------------------------------------------------- per-type geometry


@pytest.mark.parametrize("name,sign", [("stairs_up", 1.0), ("stairs_down", -1.0)])
@pytest.mark.parametrize("d", [0.0, 1.0])
def test_stairs_geometry(name, sign, d):
    cfg = T.StairsCfg()
    t = make(name, d)
    prof = constant_across_y(t)
    where, dz = risers(prof)
    n, s = cfg.num_steps, cfg.step_height[int(d)]
    assert len(dz) == 2 * n
    assert np.allclose(dz[:n], sign * s, atol=EPS) and np.allclose(dz[n:], -sign * s, atol=EPS)
    assert where[0] == pad_end(t)
    tread = np.diff(where[:n]) * C
    assert np.allclose(tread, t.params["tread"]) and close_to_cfg(t.params["tread"], cfg.tread[int(d)])
    assert (where[n] - where[n - 1]) * C == pytest.approx(cfg.landing_length)
    assert prof.max() - prof.min() == pytest.approx(n * s, abs=EPS)
    assert t.params["step_height"] == pytest.approx(s)


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_gaps_geometry(d):
    cfg = T.GapsCfg()
    t = make("gaps", d)
    prof = constant_across_y(t)
    pits = runs(prof == FLOOR)
    assert len(pits) == t.params["num_gaps"] >= 2
    widths = [(b - a) * C for a, b in pits]
    assert np.allclose(widths, t.params["gap_width"]) and close_to_cfg(widths[0], cfg.gap_width[int(d)])
    assert pits[0][0] == pad_end(t)
    landings = [(pits[k + 1][0] - pits[k][1]) * C for k in range(len(pits) - 1)]
    assert np.allclose(landings, t.params["landing_length"])
    assert close_to_cfg(landings[0], cfg.landing_length[int(d)])
    assert set(np.unique(prof)) == {0.0, FLOOR}
    assert t.heights.min() == FLOOR  # a finite floor, exactly


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_stepping_stones_geometry(d):
    cfg = T.SteppingStonesCfg()
    t = make("stepping_stones", d, seed=1)
    p = t.params
    size, spacing, lateral = (round(p[k] / C) for k in ("stone_size", "stone_spacing", "lateral_spacing"))
    assert close_to_cfg(p["stone_size"], cfg.stone_size[int(d)])
    assert close_to_cfg(p["stone_spacing"], cfg.stone_spacing[int(d)])
    assert close_to_cfg(p["lateral_spacing"], cfg.lateral_spacing[int(d)])
    i0, i1 = pad_end(t), round(p["course_end"] / C)
    region = t.heights[i0:i1]
    stone = region > FLOOR
    # Along x, through a stone column: rows of equal size at the configured centre-to-centre spacing.
    jy = p["stone_col_cells"][len(p["stone_col_cells"]) // 2] + size // 2
    rows = runs(stone[:, jy])
    assert len(rows) == p["num_rows"] >= 3
    assert all(b - a == size for a, b in rows)
    assert set(np.diff([a for a, _ in rows]).tolist()) == {spacing}
    assert rows[0][0] == spacing - size  # pit edge before the first row = gap between rows
    # Along y, through a stone row: columns of equal size at the lateral spacing, straddling the centre line.
    cols = runs(stone[rows[0][0] + size // 2, :])
    assert all(b - a == size for a, b in cols) and set(np.diff([a for a, _ in cols]).tolist()) == {lateral}
    centres = np.array([(a + b) / 2 * C for a, b in cols])
    nearest = np.sort(np.abs(centres - t.spawn[1]))[:2]
    assert np.allclose(nearest, p["lateral_spacing"] / 2, atol=C / 2 + 1e-9)
    # Each stone is flat; tops within +-v/2, spread over most of v at the hard end.
    tops = np.array([[region[a, b_] for b_, _ in cols] for a, _ in rows])
    for (a, b), top_row in zip(rows, tops):
        for (e, f), top in zip(cols, top_row):
            assert np.all(region[a:b, e:f] == np.float32(top))
    v = cfg.height_variation[int(d)]
    assert np.all(np.abs(tops) <= v / 2 + EPS)
    if d == 1.0:
        assert tops.max() - tops.min() >= 0.8 * v
    else:
        assert np.all(tops == 0.0)
    assert region[~stone].size and np.all(region[~stone] == FLOOR)


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_beam_geometry(d):
    cfg = T.BeamsCfg()
    t = make("beams", d)
    i0, i1 = pad_end(t), round(t.params["course_end"] / C)
    region = t.heights[i0:i1]
    width_cells = np.count_nonzero(region > FLOOR, axis=1)
    assert np.all(width_cells == width_cells[0])
    assert width_cells[0] * C == pytest.approx(cfg.beam_width[int(d)])
    (a, b), = runs(region[0] > FLOOR)
    assert (a + b) / 2 * C == pytest.approx(t.spawn[1], abs=C / 2)
    assert np.all(region[:, a:b] == 0.0) and np.all(np.delete(region, np.s_[a:b], axis=1) == FLOOR)
    assert (i1 - i0) * C == pytest.approx(8.0 - cfg.spawn_pad_length - cfg.exit_pad_length)


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_boxes_geometry(d):
    cfg = T.BoxesCfg()
    t = make("boxes", d, seed=2)
    p = t.params
    assert p["num_boxes"] == len(p["boxes"]) == round(cfg.num_boxes[int(d)])
    expect = np.zeros_like(t.heights)
    lo, hi = (round(v / C) for v in cfg.box_footprint)
    for x0, x1, y0, y1, h in p["boxes"]:
        assert lo <= x1 - x0 <= hi and lo <= y1 - y0 <= hi
        assert x0 >= pad_end(t) and x1 <= 160 - round(cfg.exit_pad_length / C)
        assert cfg.box_height_min_ratio * p["box_height"] - EPS <= h <= p["box_height"] + EPS
        expect[x0:x1, y0:y1] = np.maximum(expect[x0:x1, y0:y1], h)
    assert np.array_equal(t.heights, expect)
    assert t.heights.max() <= cfg.box_height[int(d)] + EPS and p["box_height"] == pytest.approx(cfg.box_height[int(d)])


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_platforms_geometry(d):
    cfg = T.PlatformsCfg()
    t = make("platforms", d)
    prof = constant_across_y(t)
    h = cfg.platform_height[int(d)]
    tops = runs(prof > EPS)
    assert len(tops) == t.params["num_platforms"] >= 2
    assert tops[0][0] == pad_end(t)
    assert all((b - a) * C == pytest.approx(t.params["platform_length"]) for a, b in tops)
    assert close_to_cfg(t.params["platform_length"], cfg.platform_length[int(d)])
    assert (tops[1][0] - tops[0][1]) * C == pytest.approx(cfg.ground_length)
    _, dz = risers(prof)
    assert np.allclose(np.abs(dz), h, atol=EPS) and prof.max() == pytest.approx(h, abs=EPS)


@pytest.mark.parametrize("name,sign", [("slope_up", 1.0), ("slope_down", -1.0)])
@pytest.mark.parametrize("d", [0.0, 1.0])
def test_slope_geometry(name, sign, d):
    cfg = T.SlopeCfg()
    t = make(name, d)
    prof = constant_across_y(t)
    angle = cfg.slope_angle[int(d)]
    i0, ramp = pad_end(t), round(cfg.ramp_length / C)
    grad = np.diff(prof[i0:i0 + ramp]) / C
    assert np.allclose(np.arctan(sign * grad), angle, atol=1e-4)
    top = prof[i0 + ramp:i0 + ramp + round(cfg.top_length / C)]
    assert np.allclose(top, sign * math.tan(angle) * cfg.ramp_length, atol=1e-4)
    assert abs(prof).max() == pytest.approx(math.tan(angle) * cfg.ramp_length, abs=1e-4)
    if d == 0.0:
        assert np.all(prof == 0.0)


@pytest.mark.parametrize("d", [0.0, 1.0])
def test_rough_and_flat(d):
    cfg = T.RoughCfg()
    t = make("rough", d)
    a = cfg.noise_amplitude[int(d)]
    course = t.heights[pad_end(t):]
    assert np.abs(course).max() <= a + EPS and np.abs(course).max() >= 0.8 * a
    k = round(cfg.noise_cell_size / C)
    assert np.all(course[:k, :k] == course[0, 0]) and course[0, 0] != course[k, 0]
    assert np.all(make("flat", d).heights == 0.0)


def test_difficulty_ends_match_the_paper():
    """Difficulty 0 is nearly flat; difficulty 1 goes past the paper's hardware numbers (Table 2, Sec. 5.2)."""
    easy = {n: make(n, 0.0).params for n in ALL_TYPES}
    hard = {n: make(n, 1.0).params for n in ALL_TYPES}
    assert easy["stairs_up"]["step_height"] <= 0.03 and easy["gaps"]["gap_width"] <= 0.1
    assert easy["stepping_stones"]["stone_spacing"] - easy["stepping_stones"]["stone_size"] <= 0.05 + EPS
    assert easy["stepping_stones"]["height_variation"] == 0.0 and easy["slope_up"]["slope_angle"] == 0.0
    assert easy["boxes"]["box_height"] <= 0.03 and easy["platforms"]["platform_height"] <= 0.05
    assert easy["beams"]["beam_width"] >= 1.0 - EPS
    assert hard["gaps"]["gap_width"] > 1.2                                  # hardware: 1.2 m gap
    assert hard["platforms"]["platform_height"] >= 0.45                     # hardware: 0.4 m platform
    assert hard["stepping_stones"]["stone_spacing"] > 0.7                   # hardware: 0.7 m spacing
    assert hard["stepping_stones"]["height_variation"] > 0.1                # hardware: 0.1 m variation
    assert hard["beams"]["beam_width"] <= 0.2 + EPS


# ------------------------------------------------------------------------------------- grid


def test_allocation_realises_the_shares_exactly():
    p = T.DEFAULT_PROPORTIONS
    assert sum(p.values()) == pytest.approx(1.0) and p["stepping_stones"] == 0.3 and p["stairs_up"] == 0.05
    assert T.exact_column_count(p) == 20 and T.exact_column_count(T.PAPER_PROPORTIONS) == 60
    for n in (20, 40, 60):
        cols = T.allocate_columns(p, n)
        assert {k: cols.count(k) / n for k in p} == {k: pytest.approx(v, abs=1e-12) for k, v in p.items()}
    count20 = {k: T.allocate_columns(p, 20).count(k) for k in p}
    assert count20 == {"stepping_stones": 6, "stairs_up": 1, "stairs_down": 1, "slope_up": 1, "slope_down": 1,
                       "gaps": 3, "boxes": 3, "platforms": 3, "beams": 1}
    paper = T.allocate_columns(T.PAPER_PROPORTIONS, 60)
    assert [paper.count(k) for k in ("gaps", "boxes", "platforms", "stepping_stones")] == [10, 10, 10, 18]
    assert "beams" not in paper
    for n in (9, 10, 30):  # enough columns for every type but not exact: refused, with the counts that work
        with pytest.raises(ValueError, match="multiple of 20 columns"):
            T.allocate_columns(p, n)
    with pytest.raises(ValueError, match="multiple of 60 columns"):
        T.allocate_columns(T.PAPER_PROPORTIONS, 20)
    # Fewer columns than types: a reduced grid, plain largest remainder (ties to the type listed first).
    assert T.allocate_columns(p, 4) == ["gaps", "stepping_stones", "boxes", "platforms"]
    for n in [*range(1, 9), 20, 40, 60]:
        cols = T.allocate_columns(p, n)
        assert len(cols) == n
        if n >= len(p):
            assert set(cols) == set(p)
        # contiguous blocks
        assert [k for k in range(1, n) if cols[k] != cols[k - 1]] == sorted(
            {cols.index(x) for x in set(cols)} - {0})
    with pytest.raises(ValueError, match="warp"):
        T.allocate_columns({"warp": 1.0}, 3)
    with pytest.raises(ValueError, match="positive"):
        T.allocate_columns({"gaps": 0.0}, 3)


@pytest.fixture(scope="module")
def grid():
    return T.generate_grid(T.TerrainGridCfg(num_cols=20), seed=7)


def test_grid_shape_and_metadata(grid):
    m = grid
    b = round(3.0 / C)
    assert m.heights.shape == (10 * 160 + 2 * b, 20 * 160 + 2 * b) and m.heights.dtype == np.float32
    assert m.cell_size == C and m.tile_cells == (160, 160) and m.border_cells == b
    assert np.allclose(m.origin, [-3.0, -3.0]) and np.allclose(m.tile_origin[0, 0], [0.0, 0.0])
    assert np.allclose(m.tile_origin[3, 5], [3 * 8.0, 5 * 8.0])
    for arr, shape in ((m.spawn, (10, 20, 3)), (m.heading, (10, 20)), (m.tile_type, (10, 20)),
                       (m.level, (10, 20)), (m.difficulty, (10, 20)), (m.goal_distance, (10, 20))):
        assert arr.shape == shape
    assert np.array_equal(m.level, np.repeat(np.arange(10)[:, None], 20, 1))
    assert np.allclose(m.difficulty[:, 0], np.arange(10) / 9)
    cols = T.allocate_columns(T.DEFAULT_PROPORTIONS, 20)
    assert [m.type_names[i] for i in m.column_type] == cols and np.all(m.tile_type == m.tile_type[0])
    assert np.all(m.heading == 0.0)
    assert np.allclose(m.spawn[..., 2], m.height_at(m.spawn[..., 0], m.spawn[..., 1]))
    assert np.all(m.heights[:b] == 0) and np.all(m.heights[-b:] == 0)
    assert np.all(m.heights[:, :b] == 0) and np.all(m.heights[:, -b:] == 0)
    assert np.all(np.isfinite(m.heights)) and m.heights.min() == FLOOR


def test_grid_tiles_are_the_sub_terrains_in_place(grid):
    m = grid
    cfgs = T.default_sub_terrain_cfgs()
    for r, k in ((0, 0), (9, 3), (5, 2), (9, 9), (7, 19)):
        name = m.type_names[m.tile_type[r, k]]
        d = (r - 1) / 8 if name in T.PIT_TYPES else r / 9  # the pit types' ramp starts above the pit-free row
        assert m.difficulty[r, k] == pytest.approx(d)
        t = T.TERRAIN_FUNCTIONS[name](d, T.tile_rng(7, r, k), cfgs[name])
        assert np.array_equal(m.heights[m.tile_slices(r, k)], t.heights)
        assert np.allclose(m.spawn[r, k], t.spawn + [*m.tile_origin[r, k], 0.0])
        assert m.params[r][k]["type"] == name


def test_pit_free_rows_make_level_zero_of_the_pit_types_flat(grid):
    m = grid  # the default pit_free_rows = 1
    cols = [m.type_names[i] for i in m.column_type]
    pit_cols = [k for k, n in enumerate(cols) if n in T.PIT_TYPES]
    assert {cols[k] for k in pit_cols} == {"gaps", "stepping_stones", "beams"}
    for k in pit_cols:
        assert np.all(m.heights[m.tile_slices(0, k)] == 0.0)  # no pit anywhere on the tile
        assert m.params[0][k]["type"] == "flat" and m.params[0][k]["pit_free"] == cols[k]
        assert m.tile_type[0, k] == m.tile_type[1, k]  # the column keeps its type for the curriculum
        assert m.heights[m.tile_slices(1, k)].min() == FLOOR  # row 1 is the paper's easiest pit
        assert m.params[1][k]["type"] == cols[k] and m.difficulty[1, k] == 0.0
        assert m.difficulty[9, k] == 1.0  # and the top row its hardest
    k = cols.index("gaps")
    widths = [m.params[r][k]["gap_width"] for r in range(1, 10)]
    assert widths[0] == pytest.approx(0.10) and widths[-1] == pytest.approx(1.30)
    assert np.all(np.diff(widths) > 0)
    for k in set(range(m.num_cols)) - set(pit_cols):  # the other types keep their difficulty-0 tile
        t = T.TERRAIN_FUNCTIONS[cols[k]](0.0, T.tile_rng(7, 0, k), T.default_sub_terrain_cfgs()[cols[k]])
        assert np.array_equal(m.heights[m.tile_slices(0, k)], t.heights)
    # pit_free_rows = 0: the paper's interpolation on row 0 too (a 0.10 m gap over the -1.5 m floor)
    paper = T.generate_grid(T.TerrainGridCfg(num_rows=2, num_cols=20, pit_free_rows=0), seed=7)
    k = cols.index("gaps")
    assert paper.params[0][k]["type"] == "gaps" and paper.params[0][k]["gap_width"] == pytest.approx(0.10)
    assert paper.heights[paper.tile_slices(0, k)].min() == FLOOR
    with pytest.raises(ValueError, match="pit_free_rows"):
        T.generate_grid(T.TerrainGridCfg(num_rows=2, pit_free_rows=-1))


def test_pit_difficulties_ramp_over_the_rows_above_the_pit_free_ones():
    assert np.allclose(T.pit_difficulties(10, 0), np.arange(10) / 9)
    assert np.allclose(T.pit_difficulties(10, 1), [0.0] + list(np.arange(9) / 8))
    assert np.allclose(T.pit_difficulties(10, 3), [0, 0, 0] + list(np.arange(7) / 6))
    assert np.allclose(T.pit_difficulties(2, 1), [0.0, 1.0])  # a single pit row is the hardest
    assert np.allclose(T.pit_difficulties(3, 5), [0.0, 0.0, 0.0])  # every row pit-free


def test_lookup_convention(grid):
    """heights[floor((x - x0) / c), floor((y - y0) / c)], ix along x: the first 1.3 m gap of the hardest gaps
    tile starts exactly at the spawn pad's far edge, 2.0 m past the tile's -x edge, across the whole width."""
    m = grid
    k = m.type_names.index("gaps")
    col = int(np.flatnonzero(m.column_type == k)[0])
    x_tile, y_tile = m.tile_origin[9, col]
    y = y_tile + np.array([0.01, 4.0, 7.99])
    assert np.all(m.height_at(x_tile + 2.0 - 0.01, y) == 0.0)
    assert np.all(m.height_at(x_tile + 2.0 + 0.01, y) == FLOOR)
    assert np.all(m.height_at(x_tile + 3.3 - 0.01, y) == FLOOR)
    assert np.all(m.height_at(x_tile + 3.3 + 0.01, y) == 0.0)
    ix, iy = m.cell_index(x_tile + 2.0 + 0.01, y_tile + 0.01)
    assert (ix, iy) == (m.border_cells + 9 * 160 + 40, m.border_cells + col * 160)
    assert m.heights[ix, iy] == FLOOR
    row, c = m.tile_at(np.array([x_tile + 0.1, -1.0]), np.array([y_tile + 7.9, 1.0]))
    assert row.tolist() == [9, -1] and c.tolist() == [col, -1]
    assert m.progress(9, col, m.spawn[9, col, :2] + [1.5, 0.3]) == pytest.approx(1.5)


def test_grid_seeded_and_fast_to_rebuild(grid):
    again = T.generate_grid(T.TerrainGridCfg(num_cols=20), seed=7)
    assert np.array_equal(again.heights, grid.heights)
    other = T.generate_grid(T.TerrainGridCfg(num_cols=20), seed=8)
    assert not np.array_equal(other.heights, grid.heights)


def test_flat_rough_and_roughness_grids():
    flat = T.generate_grid(T.flat_grid_cfg(), seed=0)
    assert np.all(flat.heights == 0.0) and set(flat.type_names[i] for i in flat.tile_type.ravel()) == {"flat"}
    rough = T.generate_grid(T.rough_grid_cfg(), seed=0)
    amp = T.RoughCfg().noise_amplitude
    lo = np.abs(rough.heights[rough.tile_slices(0, 0)]).max()
    hi = np.abs(rough.heights[rough.tile_slices(9, 0)]).max()
    assert lo <= amp[0] + EPS and amp[1] * 0.8 <= hi <= amp[1] + EPS
    pert = T.TerrainPerturbationCfg(enabled=True, roughness_amplitude=0.02)
    noisy = T.generate_grid(replace(T.flat_grid_cfg(num_rows=2), perturbation=pert), seed=0)
    tile = noisy.heights[noisy.tile_slices(1, 0)]
    assert np.all(tile[:40] == 0.0)  # spawn pads stay flat
    assert 0.01 <= np.abs(tile[40:]).max() <= 0.02 + EPS  # (tests/test_terrain_perturbations.py for the rest)
    with pytest.raises(ValueError, match="without a config"):
        T.generate_grid(T.TerrainGridCfg(sub_terrains={"flat": T.FlatCfg()}), seed=0)


# ------------------------------------------------------------------------------------- curriculum


def test_update_levels_rules():
    levels = np.array([0, 3, 5, 2, 0, 4])
    walked = np.array([5.0, 1.0, 3.0, 0.5, 0.1, 4.5])
    commanded = np.array([4.0, 4.0, 4.0, 0.8, 4.0, 20.0])
    new = T.update_levels(levels, walked, commanded, 8.0, 10, np.random.default_rng(0))
    # promote (5 > 4), demote (1 < 2), stay, stay (0.5 >= 0.4), clamp at 0, promotion wins over demotion
    assert new.tolist() == [1, 2, 5, 2, 0, 5]
    assert levels.tolist() == [0, 3, 5, 2, 0, 4] and new.dtype == levels.dtype
    # exactly half a tile is not "more than half"; exactly half the command is not "less than half"
    assert T.update_levels(np.array([4]), np.array([4.0]), np.array([8.0]), 8.0, 10,
                           np.random.default_rng(0)).tolist() == [4]


def test_update_levels_overflow_goes_to_a_uniform_random_level():
    n = 20000
    top = np.full(n, 9)
    new = T.update_levels(top, np.full(n, 6.0), np.full(n, 4.0), 8.0, 10, np.random.default_rng(1))
    counts = np.bincount(new, minlength=10)
    assert new.min() >= 0 and new.max() <= 9 and len(counts) == 10
    assert np.all(np.abs(counts - n / 10) < 5 * math.sqrt(n * 0.1 * 0.9))
    below = T.update_levels(np.array([8]), np.array([6.0]), np.array([4.0]), 8.0, 10, np.random.default_rng(1))
    assert below.tolist() == [9]  # reaching the top level is a plain promotion
    with pytest.raises(ValueError, match="shape"):
        T.update_levels(np.array([1, 2]), np.array([1.0]), np.array([1.0, 1.0]), 8.0, 10, np.random.default_rng(0))
    with pytest.raises(TypeError, match="integers"):
        T.update_levels(np.array([1.0]), np.array([1.0]), np.array([1.0]), 8.0, 10, np.random.default_rng(0))


# ------------------------------------------------------------------------------------- mesh


def test_mesh_counts_positions_and_normals():
    h = np.arange(12, dtype=np.float32).reshape(3, 4) * 0.1
    h[1, 2] = -1.5
    mesh = T.heightmap_to_mesh(h, 0.05, origin=(1.0, 2.0))
    assert len(mesh.vertices) == 12 and len(mesh.faces) == 2 * 2 * 3
    v = mesh.vertices[1 * 4 + 2]
    assert v[2] == pytest.approx(-1.5) and v[0] == pytest.approx(1.0 + 1.5 * 0.05) and v[1] == pytest.approx(2.0 + 2.5 * 0.05)
    assert np.allclose(mesh.vertices[:, 2], h.ravel())
    flat = T.heightmap_to_mesh(np.zeros((3, 3)), 0.1)
    assert np.all(flat.face_normals[:, 2] > 0.999)
    assert flat.area == pytest.approx(0.2 * 0.2)
    with pytest.raises(ValueError, match="2-D"):
        T.heightmap_to_mesh(np.zeros(5), 0.1)


def test_mesh_files(tmp_path):
    import trimesh

    h = np.zeros((4, 5), dtype=np.float32)
    h[2, 3] = 0.3
    for suffix in ("obj", "stl"):
        path = tmp_path / f"t.{suffix}"
        (T.write_obj if suffix == "obj" else T.write_stl)(h, 0.05, path)
        back = trimesh.load(path, force="mesh")
        assert len(back.faces) == 2 * 3 * 4 and back.bounds[1, 2] == pytest.approx(0.3, abs=1e-6)
    with pytest.raises(ValueError, match="unsupported"):
        T.write_mesh(T.heightmap_to_mesh(h, 0.05), tmp_path / "t.xyz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.obj", "t.stl"]  # nothing half-written left


def test_map_to_mesh_vertex_matches_lookup():
    m = T.make_eval_set("high_platform")
    mesh = m.to_mesh()
    nx, ny = m.heights.shape
    assert len(mesh.vertices) == nx * ny
    ix, iy = m.border_cells + 45, m.border_cells + 30
    v = mesh.vertices[ix * ny + iy]
    assert v[2] == pytest.approx(0.4, abs=1e-6) and m.height_at(v[0], v[1]) == pytest.approx(v[2])


# ------------------------------------------------------------------------------------- eval sets


@pytest.mark.parametrize("name", T.EVAL_SET_NAMES)
def test_eval_sets_build_with_start_and_goal(name):
    m = T.make_eval_set(name, seed=0)
    cfg = T.eval_set_cfg(name)
    assert m.name == name and m.num_rows == 1 and m.num_cols == cfg.num_lanes
    assert m.type_names[m.tile_type[0, 0]] == cfg.terrain and np.all(m.heading == 0.0)
    lane_x = m.tile_size[0]
    for k in range(m.num_cols):
        sx, sy, sz = m.spawn[0, k]
        assert sz == 0.0 and np.all(m.heights[m.tile_slices(0, k)][:round(cfg.sub_terrain.spawn_pad_length / C)] == 0)
        assert 0 < m.goal_distance[0, k] and sx + m.goal_distance[0, k] <= m.tile_origin[0, k, 0] + lane_x + EPS
        goal = m.goal_xy[0, k]
        assert m.reached_goal(0, k, goal + [0.01, 0.0]) and not m.reached_goal(0, k, goal - [0.01, 0.0])
        # Everything between the spawn and the goal line that is not pit is reachable ground or obstacle.
        assert np.all(np.isfinite(m.heights)) and m.heights.min() >= FLOOR
    with pytest.raises(ValueError, match="unknown eval set"):
        T.make_eval_set("lava")


def test_eval_single_type_geometry_is_the_hardware_numbers():
    p = T.make_eval_set("gaps").params[0][0]
    assert p["gap_width"] == pytest.approx(1.2) and p["num_gaps"] >= 2
    s = T.make_eval_set("stepping_stones").params[0][2]
    assert s["stone_spacing"] == pytest.approx(0.7) and s["height_variation"] == pytest.approx(0.1)
    assert np.ptp(s["stone_tops"]) <= 0.1 + EPS
    assert T.make_eval_set("beam").params[0][0]["beam_width"] == pytest.approx(0.2)
    assert T.make_eval_set("high_platform").params[0][0]["platform_height"] == pytest.approx(0.4)
    lanes = T.make_eval_set("stepping_stones")
    assert not np.array_equal(lanes.heights[lanes.tile_slices(0, 0)], lanes.heights[lanes.tile_slices(0, 1)])


def test_c1_chains_gap_stones_platform():
    m = T.make_eval_set("c1")
    p = m.params[0][0]
    tile = m.heights[m.tile_slices(0, 0)]
    cfg = T.C1Cfg()
    centre = tile[:, tile.shape[1] // 2 + round(cfg.lateral_spacing / 2 / C)]  # through a stone column
    cells = lambda x: round(x / C)  # noqa: E731
    g0, g1 = map(cells, p["gap_x"])
    s0, s1 = map(cells, p["stones_x"])
    q0, q1 = map(cells, p["platform_x"])
    assert g0 == round(cfg.spawn_pad_length / C) and (g1 - g0) * C == pytest.approx(cfg.gap_width)
    assert np.all(tile[g0:g1] == FLOOR) and np.all(tile[g1:s0] == 0.0)
    stones = runs(centre[s0:s1] > FLOOR)
    assert len(stones) == cfg.stone_rows
    assert np.allclose(np.diff([a for a, _ in stones]) * C, cfg.stone_spacing)
    assert np.all(tile[s1:q0] == 0.0) and np.all(np.isclose(tile[q0:q1], cfg.platform_height))
    assert np.all(tile[q1:] == 0.0)
    assert g1 < s0 < s1 < q0 < q1  # the order along the lane


def test_c2_chains_beam_gap_stairs_with_narrow_landings():
    m = T.make_eval_set("c2")
    p = m.params[0][0]
    cfg = T.C2Cfg()
    tile = m.heights[m.tile_slices(0, 0)]
    cells = lambda x: round(x / C)  # noqa: E731
    b0, b1 = map(cells, p["beam_x"])
    g0, g1 = map(cells, p["gap_x"])
    t0, t1 = map(cells, p["stairs_x"])
    assert b1 == g0 and (b1 - b0) * C == pytest.approx(cfg.beam_length)  # the gap starts at the beam's end
    assert np.all(np.count_nonzero(tile[b0:b1] > FLOOR, axis=1) == cells(cfg.beam_width))
    assert np.all(tile[g0:g1] == FLOOR) and (g1 - g0) * C == pytest.approx(cfg.gap_width)
    assert (t0 - g1) * C == pytest.approx(cfg.landing_length) and np.all(tile[g1:t0] == 0.0)
    prof = tile[:, 0].astype(np.float64)
    where, dz = risers(prof[t0 - 1:t1 + 1])
    assert np.allclose(dz[:cfg.num_steps], cfg.step_height) and np.allclose(dz[cfg.num_steps:], -cfg.step_height)
    assert (where[cfg.num_steps] - where[cfg.num_steps - 1]) * C == pytest.approx(cfg.top_landing)
    assert np.all(tile[t1:] == 0.0)


def test_no_torch_or_mujoco_import():
    import subprocess
    import sys

    code = ("import sys, terrains; terrains.generate_grid(terrains.TerrainGridCfg(num_rows=2, num_cols=20));"
            "bad = [m for m in ('torch', 'mujoco', 'trimesh') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    assert out.returncode == 0, out.stdout + out.stderr
