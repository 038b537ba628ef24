"""Bake the terrain heightmap into MuJoCo hfields, one hfield asset + geom per square tile.

MuJoCo hfield facts this relies on (checked against MuJoCo 4.0.1 with ``mj_ray``): the data is a row-major
(nrow, ncol) array, ``ncol`` samples along x and ``nrow`` along y; sample (r, c) sits at
``x = -radius_x + 2 radius_x c / (ncol - 1)``, ``y = -radius_y + 2 radius_y r / (nrow - 1)`` in the geom
frame (row 0 at -y); its height is ``data * elevation_z`` above the geom origin, where MuJoCo rescales the
data to [0, 1] (min -> 0, max -> 1); the surface is triangulated between samples; ``base_z`` is the depth
of the solid base below the geom origin.

Sampling. The heightmap is piecewise constant per cell; an hfield is continuous. We place
``samples_per_cell`` = k samples per cell and axis at the cell-interior points ``x0 + (s + 0.5) c / k``
(sample s belongs to cell ``s // k``), so every sample takes its cell's height exactly. The hfield is then
exact everywhere except in a strip of half-width ``c / (2k)`` on either side of a wall (a height change
between neighbouring cells), where a wall of height dh becomes a ramp: vertical error up to dh / 2 right
at the wall, horizontal displacement of the wall face up to ``c / (2k)`` (1.25 cm for c = 5 cm, k = 2).
Tiles abut exactly: each tile owns its cells' samples plus the first sample of the next tile (the last
tile repeats its border sample), the first tile in each axis also gets one extra sample before the map
edge, so the union of tiles covers ``[x0 - c/(2k), x0 + NX c + c/(2k)]`` with no gap and no overlap, and
the ramp across a tile seam is the same as anywhere else. The geom origin sits at the tile's lowest
height (pit floors included) and ``elevation_z`` is the tile's height range, so all heights down to the
floor are represented; ``base_z`` (default 0.5 m) is solid below the floor.
"""

from __future__ import annotations

import mujoco
import numpy as np

from taga.envs.sensors.heightmap import check_heights

#: elevation_z used for a flat tile (MuJoCo needs a positive elevation range; the data is all zeros).
_FLAT_ELEVATION = 1e-3


def tile_ranges(n_cells: int, tile_cells: int) -> list[tuple[int, int]]:
    """[start, stop) cell ranges of the tiles along one axis; the last tile may be partial."""
    return [(a, min(a + tile_cells, n_cells)) for a in range(0, n_cells, tile_cells)]


def tile_sample_cells(a: int, b: int, n_cells: int, k: int) -> tuple[np.ndarray, float, float]:
    """Cells sampled by the tile owning cells [a, b) along one axis with k samples per cell.

    Returns (cell index per sample, low sample coordinate, high sample coordinate) with coordinates in
    cell units measured from the map origin.
    """
    s_lo = k * a - (1 if a == 0 else 0)
    s_hi = k * b  # first sample of the next tile (clamped to the border cell for the last tile)
    s = np.arange(s_lo, s_hi + 1)
    cells = np.clip(s // k, 0, n_cells - 1)
    return cells, (s_lo + 0.5) / k, (s_hi + 0.5) / k


def add_heightmap_hfields(
    spec: mujoco.MjSpec,
    heights: np.ndarray,
    cell_size: float,
    origin_xy,
    tile_cells: int,
    name_prefix: str = "terrain",
    *,
    samples_per_cell: int = 2,
    base_z: float = 0.5,
    geom_kwargs: dict | None = None,
) -> list[str]:
    """Add one hfield asset and one world geom per ``tile_cells`` x ``tile_cells`` tile of ``heights``.

    Args:
        spec: the MjSpec to add to (assets and geoms in its worldbody).
        heights: (NX, NY) float32 heightmap, ``heights[ix, iy]`` = height of the cell at
            x in [x0 + ix c, x0 + (ix+1) c), y in [y0 + iy c, y0 + (iy+1) c).
        cell_size: c in metres.
        origin_xy: (x0, y0), world position of the low corner of cell (0, 0).
        tile_cells: tile edge in cells (160 -> 8 m tiles at 5 cm). NX, NY need not be multiples: the last
            tile in each axis is partial.
        name_prefix: geoms are named ``f"{name_prefix}_{ti}_{tj}"``, hfields ``f"{name_prefix}_hf_{ti}_{tj}"``
            (ti along x, tj along y).
        samples_per_cell: hfield samples per cell and axis (k >= 1); walls become ramps of width c / k.
        base_z: depth of the solid base below each tile's lowest point, metres.
        geom_kwargs: extra attributes set on every geom (e.g. ``friction``, ``group``, ``rgba``, ``contype``).

    Returns:
        The geom names, in tile order (ti major).
    """
    heights = check_heights(heights)
    if not (isinstance(tile_cells, (int, np.integer)) and tile_cells >= 1):
        raise ValueError(f"tile_cells must be a positive int, got {tile_cells!r}")
    if not (isinstance(samples_per_cell, (int, np.integer)) and samples_per_cell >= 1):
        raise ValueError(f"samples_per_cell must be a positive int, got {samples_per_cell!r}")
    if not cell_size > 0:
        raise ValueError(f"cell_size must be positive, got {cell_size}")
    if not base_z > 0:
        raise ValueError(f"base_z must be positive, got {base_z}")
    if len(origin_xy) != 2:
        raise ValueError(f"origin_xy must be (x0, y0), got {origin_xy!r}")
    nx, ny = heights.shape
    k = int(samples_per_cell)
    x0, y0 = float(origin_xy[0]), float(origin_xy[1])
    c = float(cell_size)
    names = []
    for ti, (ax, bx) in enumerate(tile_ranges(nx, tile_cells)):
        cx, xlo, xhi = tile_sample_cells(ax, bx, nx, k)
        for tj, (ay, by) in enumerate(tile_ranges(ny, tile_cells)):
            cy, ylo, yhi = tile_sample_cells(ay, by, ny, k)
            samples = heights[cx[:, None], cy[None, :]].astype(np.float64)  # (ncol along x, nrow along y)
            hmin, hmax = float(samples.min()), float(samples.max())
            if hmax - hmin > 0:
                elevation = hmax - hmin
                data = (samples - hmin) / elevation
            else:
                elevation = _FLAT_ELEVATION
                data = np.zeros_like(samples)
            data = np.ascontiguousarray(data.T, dtype=np.float32)  # row index along y
            nrow, ncol = data.shape
            hf_name = f"{name_prefix}_hf_{ti}_{tj}"
            geom_name = f"{name_prefix}_{ti}_{tj}"
            radius_x = 0.5 * (xhi - xlo) * c
            radius_y = 0.5 * (yhi - ylo) * c
            spec.add_hfield(
                name=hf_name,
                size=[radius_x, radius_y, elevation, float(base_z)],
                nrow=nrow,
                ncol=ncol,
                userdata=data.ravel(),
            )
            geom = spec.worldbody.add_geom(
                name=geom_name,
                type=mujoco.mjtGeom.mjGEOM_HFIELD,
                hfieldname=hf_name,
                pos=[x0 + 0.5 * (xlo + xhi) * c, y0 + 0.5 * (ylo + yhi) * c, hmin],
            )
            for key, val in (geom_kwargs or {}).items():
                setattr(geom, key, val)
            names.append(geom_name)
    return names


def wall_distance_mask(heights: np.ndarray, cell_size: float, origin_xy, xy: np.ndarray, margin: float) -> np.ndarray:
    """True for world points ``xy`` (..., 2) lying within ``margin`` (metres, along x or y) of a wall.

    A wall is a cell boundary across which the height changes. Points farther than ``c / (2k)`` from every
    wall are represented exactly by ``add_heightmap_hfields``; this is the mask tests and docs use to
    quantify the residual mismatch.
    """
    heights = check_heights(heights)
    nx, ny = heights.shape
    x0, y0 = float(origin_xy[0]), float(origin_xy[1])
    xy = np.asarray(xy, np.float64)
    gx = (xy[..., 0] - x0) / cell_size
    gy = (xy[..., 1] - y0) / cell_size
    m = margin / cell_size
    if not 0 <= m <= 1:
        raise ValueError(f"margin must be in [0, cell_size], got {margin} with cell_size {cell_size}")
    # sample the heights on a 3x3 pattern over the (2 margin)-square around each point: the square spans at
    # most 3 cells per axis and the pattern hits each of them; a wall crosses the square iff heights differ
    ref = heights[np.clip(np.floor(gx).astype(np.int64), 0, nx - 1), np.clip(np.floor(gy).astype(np.int64), 0, ny - 1)]
    near = np.zeros(gx.shape, bool)
    for dx in (-m, 0.0, m):
        for dy in (-m, 0.0, m):
            ix = np.clip(np.floor(gx + dx).astype(np.int64), 0, nx - 1)
            iy = np.clip(np.floor(gy + dy).astype(np.int64), 0, ny - 1)
            near |= heights[ix, iy] != ref
    return near


def mj_zdepth(model: mujoco.MjModel, data: mujoco.MjData, cam_cfg, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Reference depth: (B, H*W) z-depth of each pixel ray by ``mj_multiRay`` on ``model`` (inf: no hit).

    ``cam_cfg`` is a ``DepthCameraCfg`` (its pixel rays), ``pos`` (B, 3) and ``rot`` (B, 3, 3) the camera
    poses as ``DepthCamera.render`` takes them. Every geom of ``model`` counts; build it from the hfields alone.
    """
    out = []
    for e in range(len(pos)):
        dirs = cam_cfg.ray_directions(rot[e]).reshape(-1, 3)
        norm = np.linalg.norm(dirs, axis=1)
        dist = np.empty(len(dirs))
        mujoco.mj_multiRay(model, data, np.asarray(pos[e], np.float64), (dirs / norm[:, None]).ravel(), None, 1, -1,
                           np.empty(len(dirs), np.int32), dist, None, len(dirs), 20.0)
        out.append(np.where(dist >= 0, dist / norm, np.inf))  # distance along the unit ray -> z-depth
    return np.stack(out)


def hit_points(cam_cfg, pos: np.ndarray, rot: np.ndarray, zdepth: np.ndarray) -> np.ndarray:
    """(B, H*W, 3) world points at z-depth ``zdepth`` (B, H*W) along each pixel ray (the camera centre where inf)."""
    dirs = np.stack([cam_cfg.ray_directions(r).reshape(-1, 3) for r in rot])
    return np.asarray(pos, np.float64)[:, None] + np.where(np.isfinite(zdepth), zdepth, 0.0)[..., None] * dirs


def terrain_pixels(extent, cam_cfg, pos: np.ndarray, rot: np.ndarray, *zdepths: np.ndarray) -> np.ndarray:
    """(B, H*W) True where any of the ``zdepths`` hits within ``cam_cfg.far`` inside the map ``extent``."""
    x_lo, x_hi, y_lo, y_hi = extent
    counted = np.zeros(zdepths[0].shape, bool)
    for z in zdepths:
        p = hit_points(cam_cfg, pos, rot, z)
        counted |= (z <= cam_cfg.far) & (p[..., 0] > x_lo) & (p[..., 0] < x_hi) & (p[..., 1] > y_lo) & (p[..., 1] < y_hi)
    return counted
