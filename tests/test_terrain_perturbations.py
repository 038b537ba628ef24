"""Stage-2 terrain perturbations (terrains/perturbations.py) and the exact terrain shares (terrains/grid.py):
the roughness measured against Perlin noise's analytic properties, the bevels against their formula, the edge
obstacles against their definition, the shares counted tile by tile. numpy only; a few seconds."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest

import terrains as T
from taga.envs.config import TerrainCfg
from taga.envs.scene import _terrain_map
from taga.tasks import g1_mlp, g1_taga

C = 0.05
FLOOR = -1.5
SEED = 5
ROWS = 3
OFF = dict(roughness_amplitude=0.0, gap_edge_width=(0.0, 0.0), edge_obstacles_per_edge=0)


def grid(seed: int = SEED, rows: int = ROWS, **pert) -> T.TerrainMap:
    cfg = T.TerrainGridCfg(num_rows=rows, perturbation=T.TerrainPerturbationCfg(**pert))
    return T.generate_grid(cfg, seed=seed)


@pytest.fixture(scope="module")
def clean():
    return grid()


@pytest.fixture(scope="module")
def rough_only():
    return grid(enabled=True, **{**OFF, "roughness_amplitude": 0.03})


@pytest.fixture(scope="module")
def bevels_only():
    return grid(enabled=True, **{**OFF, "gap_edge_width": (0.0, 0.15)})


@pytest.fixture(scope="module")
def obstacles_only():
    return grid(enabled=True, **{**OFF, "edge_obstacles_per_edge": 4})


def tiles_of(m: T.TerrainMap, name: str):
    """(row, col) of the tiles built as type ``name`` (pit-free rows of a pit type are flat tiles)."""
    k = m.type_names.index(name)
    for col in np.flatnonzero(m.column_type == k):
        for r in range(m.num_rows):
            if m.params[r][col]["type"] == name:
                yield r, int(col)


def autocorrelation(n: np.ndarray, lag: int) -> float:
    n = n - n.mean()
    return float((n[:-lag] * n[lag:]).mean() / (n * n).mean()) if lag else 1.0


# ------------------------------------------------------------------------------------- roughness


def test_perlin_noise_is_smooth_bounded_and_scales_with_its_wavelength():
    xs = (np.arange(800) + 0.5) * C
    for wavelength in (0.5, 1.0, 2.0):
        n = T.perlin_noise(xs, xs, wavelength, seed=3).astype(np.float64)
        assert np.abs(n).max() <= 1.0 + 1e-6 and np.abs(n).max() > 0.8  # normalised by the analytic peak
        lattice = np.arange(0.0, 40.0, wavelength)  # gradient noise is exactly 0 at every lattice point
        assert np.abs(T.perlin_noise(lattice, lattice, wavelength, seed=3)).max() < 1e-6
        lag = int(round(wavelength / C))
        rho = np.array([autocorrelation(n, k) for k in range(2 * lag + 1)])
        assert rho[1] > 0.95  # neighbouring cells nearly equal: smooth
        half = np.argmax(rho < 0.5) * C  # correlation length is a fixed fraction of the wavelength
        assert 0.3 * wavelength <= half <= 0.5 * wavelength
        assert abs(rho[2 * lag]) < 0.05  # points two lattice cells apart share no gradient: uncorrelated
    iid = np.random.default_rng(0).uniform(-1, 1, (800, 800))
    assert abs(autocorrelation(iid, 1)) < 0.01  # the old per-cell noise: no correlation at all


def test_fractal_noise_bounded_and_much_smoother_than_its_amplitude():
    xs = (np.arange(600) + 0.5) * C
    a = 0.03
    r = a * T.fractal_noise(xs, xs, 1.0, 3, 0.5, seed=1).astype(np.float64)
    assert np.abs(r).max() <= a + 1e-7 and np.abs(r).max() > 0.5 * a
    step = np.concatenate([np.abs(np.diff(r, axis=0)).ravel(), np.abs(np.diff(r, axis=1)).ravel()])
    assert step.mean() < 0.05 * a and step.max() < 0.25 * a  # i.i.d. uniform noise: mean 2a/3


def test_roughness_zero_on_pads_and_pit_floors_and_bounded(clean, rough_only):
    d = rough_only.heights.astype(np.float64) - clean.heights
    a = 0.03
    assert np.abs(d).max() <= a + 1e-6 and np.abs(d).max() > 0.5 * a
    pit = clean.heights <= FLOOR + 1e-6
    assert pit.sum() > 100_000 and np.all(d[pit] == 0.0)  # pit floors and gap bottoms untouched
    b = rough_only.border_cells
    assert np.all(d[:b] == 0) and np.all(d[-b:] == 0) and np.all(d[:, :b] == 0) and np.all(d[:, -b:] == 0)
    for r in range(rough_only.num_rows):
        for k in range(rough_only.num_cols):
            sx, sy = rough_only.tile_slices(r, k)
            assert np.all(d[sx, sy][:40] == 0.0)  # the 2 m spawn pad
            assert rough_only.spawn[r, k, 2] == rough_only.height_at(*rough_only.spawn[r, k, :2])
    # walkable cells away from pads and edges carry the field itself, stone tops and the beam included
    pert = T.TerrainPerturbationCfg(roughness_amplitude=a)
    field = T.roughness_field(rough_only.heights.shape, C, rough_only.origin, pert, SEED)
    for name in ("stepping_stones", "beams", "boxes", "gaps"):
        r, k = next(tiles_of(clean, name))
        sx, sy = clean.tile_slices(r, k)
        inner = np.zeros((160, 160), bool)
        inner[60:140, 10:150] = True  # > 0.3 m (the ramp) from the pad, the tile's +x end and the map edge
        walk = inner & (clean.heights[sx, sy] > FLOOR + 1e-6)
        assert walk.sum() > 100
        assert np.allclose(d[sx, sy][walk], field[sx, sy][walk], atol=1e-6)
        assert np.mean(np.abs(d[sx, sy][walk]) > 1e-4) > 0.9


def test_roughness_adds_no_step_at_pads_seams_or_border():
    """On flat tiles every height change is the roughness's own: the ramps keep it continuous into the pads,
    across tile seams and into the border."""
    g = T.generate_grid(replace(T.flat_grid_cfg(num_rows=3, num_cols=3),
                                perturbation=T.TerrainPerturbationCfg(enabled=True, roughness_amplitude=0.03)), seed=0)
    h = g.heights.astype(np.float64)
    step = max(np.abs(np.diff(h, axis=0)).max(), np.abs(np.diff(h, axis=1)).max())
    assert 0.0 < step < 0.25 * 0.03


def test_roughness_seeded_and_fixed_to_the_world():
    a = grid(enabled=True, **{**OFF, "roughness_amplitude": 0.03}, rows=2)
    b = grid(enabled=True, **{**OFF, "roughness_amplitude": 0.03}, rows=2)
    other = grid(seed=SEED + 1, enabled=True, **{**OFF, "roughness_amplitude": 0.03}, rows=2)
    base = grid(rows=2)
    assert np.array_equal(a.heights, b.heights)
    da, do = a.heights - base.heights, other.heights - grid(seed=SEED + 1, rows=2).heights
    assert np.abs(da - do).max() > 0.01  # another seed, another field
    # The field belongs to world positions: a taller grid (other difficulties per row) has the same roughness
    # on the walkable cells of its first row of tiles.
    taller = grid(enabled=True, **{**OFF, "roughness_amplitude": 0.03}, rows=3)
    n = a.border_cells + 160
    walk = (base.heights[:n] > FLOOR + 1e-6)
    dt = (taller.heights - grid(rows=3).heights)[:n]
    assert np.array_equal(dt[walk], da[:n][walk]) and np.abs(dt).max() > 0.01


# ------------------------------------------------------------------------------------- gap edges


def test_gap_edge_transitions_sampled_in_range_and_realised(clean, bevels_only):
    cfg = T.TerrainPerturbationCfg()
    widths = []
    for r, k in tiles_of(clean, "gaps"):
        sx, sy = clean.tile_slices(r, k)
        d = bevels_only.heights[sx, sy].astype(np.float64) - clean.heights[sx, sy]
        p = bevels_only.params[r][k]
        record = p["gap_edge_transitions"]
        assert len(record) == 2 * p["num_gaps"] - 1  # the first gap's take-off edge is the spawn pad's: sharp
        expect = np.zeros(160)
        for boundary, side, w in record:
            assert 0.0 <= w <= 0.15
            widths.append(w)
            for j in range(4):
                cell = boundary + j if side > 0 else boundary - 1 - j
                dist = (j + 0.5) * C
                if dist < w:
                    expect[cell] = -cfg.gap_edge_drop * (1.0 - dist / w)
        assert np.allclose(d, expect[:, None], atol=1e-6)  # the bevel profile, across the whole width
        assert np.all(d[:40] == 0.0)
    assert len(widths) >= 10 and np.std(widths) > 0.02  # randomised per edge
    assert any(w > 0.1 for w in widths) and np.min(bevels_only.heights) == FLOOR


def test_gap_edge_widths_follow_the_configured_range():
    m = grid(enabled=True, **{**OFF, "gap_edge_width": (0.06, 0.09)}, rows=2)
    ws = [w for r, k in tiles_of(m, "gaps") for _, _, w in m.params[r][k]["gap_edge_transitions"]]
    assert ws and min(ws) >= 0.06 and max(ws) <= 0.09


# ------------------------------------------------------------------------------------- edge obstacles


def test_edge_obstacles_lie_at_the_drop_edges(clean, obstacles_only):
    cfg = T.TerrainPerturbationCfg()
    for name in ("gaps", "stepping_stones", "beams"):
        for r, k in tiles_of(clean, name):
            sx, sy = clean.tile_slices(r, k)
            base = clean.heights[sx, sy]
            h = obstacles_only.heights[sx, sy]
            tile = T.SubTerrain(heights=base, cell_size=C, spawn=np.zeros(3), heading=0.0, pad=(0, 40, 0, 160),
                                goal_distance=0.0, params=clean.params[r][k])
            edges = T.drop_edges(tile)
            assert edges and all(e[2] >= 40 for e in edges)  # no edge on the spawn pad's side
            obstacles = obstacles_only.params[r][k]["edge_obstacles"]
            assert len(obstacles) == 4 * len(edges)  # the ground stretches are long enough for every one
            expect = base.copy()
            for ix0, ix1, iy0, iy1, top in obstacles:
                assert cfg.edge_obstacle_height[0] <= top <= cfg.edge_obstacle_height[1]
                assert 1 <= ix1 - ix0 <= 3 and 4 <= iy1 - iy0 <= 20  # 5-15 cm deep, 0.2-1.0 m long
                near = min(min(abs(ix0 - e[0]), abs(ix1 - e[0])) for e in edges)
                assert near * C <= cfg.edge_obstacle_distance[1] + C / 2  # within 0.4 m of an edge
                assert np.all(base[ix0:ix1, iy0:iy1] == 0.0)  # on the ground, never in a pit
                expect[ix0:ix1, iy0:iy1] = np.maximum(expect[ix0:ix1, iy0:iy1], top)
            assert np.array_equal(h, expect)
    for name in ("stairs_up", "boxes", "platforms", "slope_down"):  # no drop edges: nothing added
        for r, k in tiles_of(clean, name):
            sl = clean.tile_slices(r, k)
            assert np.array_equal(obstacles_only.heights[sl], clean.heights[sl])
            assert obstacles_only.params[r][k].get("edge_obstacles", []) == []


def test_all_perturbations_together_keep_pads_and_pits(clean):
    m = grid(enabled=True)
    d = m.heights.astype(np.float64) - clean.heights
    assert np.all(d[clean.heights <= FLOOR + 1e-6] == 0.0)
    for r in range(m.num_rows):
        for k in range(m.num_cols):
            assert np.all(d[m.tile_slices(r, k)][:40] == 0.0)
    assert np.abs(d).max() <= 0.08 + 0.03 + 1e-6 and d.min() >= -(0.10 + 0.03) - 1e-6


def test_perturbation_off_is_the_clean_grid_and_bad_numbers_are_refused(clean):
    on_but_zero = grid(enabled=True, **OFF)
    assert np.array_equal(on_but_zero.heights, clean.heights)
    assert np.array_equal(grid(enabled=False, roughness_amplitude=0.05).heights, clean.heights)
    for bad in ({"roughness_amplitude": -0.01}, {"roughness_wavelength": 0.0}, {"gap_edge_width": (0.1, 0.05)},
                {"edge_obstacle_height": (0.0, 0.05)}, {"roughness_octaves": 0}):
        with pytest.raises(ValueError):
            grid(enabled=True, rows=1, **bad)


def test_stage_switch_and_env_terrain():
    assert not g1_taga(stage=1).env.terrain.perturbation.enabled
    assert g1_taga(stage=2).env.terrain.perturbation.enabled
    assert g1_mlp(stage=2).env.terrain.perturbation.enabled  # set, though the flat terrain is never perturbed
    s1 = _terrain_map(TerrainCfg(kind="grid", num_rows=2, num_cols=20))
    cfg2 = g1_taga(stage=2).env.terrain
    cfg2.num_rows = 2
    s2 = _terrain_map(cfg2)
    direct = T.generate_grid(T.TerrainGridCfg(num_rows=2, perturbation=T.TerrainPerturbationCfg(enabled=True)))
    assert np.array_equal(s2.heights, direct.heights) and not np.array_equal(s1.heights, s2.heights)
    assert np.array_equal(s1.heights, grid(seed=0, rows=2).heights)
    flat = g1_mlp(stage=2).env.terrain
    assert np.all(_terrain_map(flat).heights == 0.0)


# ------------------------------------------------------------------------------------- shares


def test_realised_shares_are_the_configured_ones_to_the_tile(clean):
    m = T.generate_grid(T.TerrainGridCfg(), seed=0)  # the default 10 x 20 grid
    counts = Counter(m.type_names[i] for i in m.tile_type.ravel())
    assert sum(counts.values()) == 200
    assert dict(counts) == {n: round(p * 200) for n, p in T.DEFAULT_PROPORTIONS.items()}
    assert {n: v / 200 for n, v in counts.items()} == pytest.approx(T.DEFAULT_PROPORTIONS, abs=1e-12)
    for r in range(m.num_rows):  # every level holds the shares too (one type per column)
        row = Counter(m.type_names[i] for i in m.tile_type[r])
        assert {n: v / 20 for n, v in row.items()} == pytest.approx(T.DEFAULT_PROPORTIONS, abs=1e-12)
    assert TerrainCfg().num_cols == 20 and T.exact_column_count(T.DEFAULT_PROPORTIONS) == 20
    with pytest.raises(ValueError, match="cannot realise"):
        T.generate_grid(T.TerrainGridCfg(num_rows=1, num_cols=10))
