"""Procedural terrains for TAGA: sub-terrain tiles -> one heightmap, the curriculum grid, eval sets.

numpy only (trimesh is imported lazily by the mesh export). Conventions, in world coordinates:
``heights[ix, iy]``, ix along +x, iy along +y, metres; ``origin`` is the corner of cell (0, 0) and the
height under (x, y) is ``heights[floor((x - x0) / c), floor((y - y0) / c)]``. See docs/terrains.md.
"""

from terrains.curriculum import update_levels
from terrains.eval_sets import (
    EVAL_SET_NAMES, LANE_FUNCTIONS, C1Cfg, C2Cfg, EvalSetCfg, c1, c2, eval_set_cfg, make_eval_set, make_eval_sets,
)
from terrains.grid import (
    DEFAULT_PROPORTIONS, PAPER_PROPORTIONS, PIT_TYPES, TerrainGridCfg, TerrainMap, allocate_columns, assemble_map,
    exact_column_count, flat_grid_cfg, generate_grid, pit_difficulties, rough_grid_cfg, tile_rng,
)
from terrains.mesh import heightmap_to_mesh, write_mesh, write_obj, write_stl
from terrains.perturbations import (
    TerrainPerturbationCfg, drop_edges, fractal_noise, perlin_noise, perturbation_rng, roughness_field,
)
from terrains.sub_terrains import (
    TERRAIN_FUNCTIONS, TYPE_NAMES, BeamsCfg, BoxesCfg, FlatCfg, GapsCfg, PlatformsCfg, RoughCfg, SlopeCfg,
    StairsCfg, SteppingStonesCfg, SubTerrain, SubTerrainCfg, beams, boxes, default_sub_terrain_cfgs, flat, gaps,
    lerp, platforms, rough, slope_down, slope_up, stairs_down, stairs_up, stepping_stones,
)

__all__ = [
    "update_levels",
    "EVAL_SET_NAMES", "LANE_FUNCTIONS", "C1Cfg", "C2Cfg", "EvalSetCfg", "c1", "c2", "eval_set_cfg",
    "make_eval_set", "make_eval_sets",
    "DEFAULT_PROPORTIONS", "PAPER_PROPORTIONS", "PIT_TYPES", "TerrainGridCfg", "TerrainMap", "allocate_columns",
    "assemble_map", "exact_column_count", "flat_grid_cfg", "generate_grid", "pit_difficulties", "rough_grid_cfg",
    "tile_rng",
    "TerrainPerturbationCfg", "drop_edges", "fractal_noise", "perlin_noise", "perturbation_rng", "roughness_field",
    "heightmap_to_mesh", "write_mesh", "write_obj", "write_stl",
    "TERRAIN_FUNCTIONS", "TYPE_NAMES", "BeamsCfg", "BoxesCfg", "FlatCfg", "GapsCfg", "PlatformsCfg", "RoughCfg",
    "SlopeCfg", "StairsCfg", "SteppingStonesCfg", "SubTerrain", "SubTerrainCfg", "beams", "boxes",
    "default_sub_terrain_cfgs", "flat", "gaps", "lerp", "platforms", "rough", "slope_down", "slope_up",
    "stairs_down", "stairs_up", "stepping_stones",
]
