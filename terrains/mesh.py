"""Heightmap -> triangle mesh (for viewers, rerun, or a MuJoCo mesh asset), and OBJ/STL writers.

One vertex per cell, at the cell's centre ``(x0 + (ix + 0.5) c, y0 + (iy + 0.5) c, heights[ix, iy])``;
vertex ``ix * ny + iy``. Each quad of four neighbouring vertices gives two triangles with upward
normals, so a vertical edge of the map becomes a steep band one cell wide (as in a MuJoCo hfield).
trimesh is imported only here, and only when a mesh is made.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np


def heightmap_to_mesh(heights: np.ndarray, cell_size: float, origin=(0.0, 0.0)):
    """A ``trimesh.Trimesh`` with nx*ny vertices and 2*(nx-1)*(ny-1) faces. ``origin``: world (x, y) or
    (x, y, z) of the corner of cell (0, 0); z (default 0) is added to every height."""
    import trimesh

    h = np.asarray(heights)
    if h.ndim != 2 or min(h.shape) < 2:
        raise ValueError(f"heights must be a 2-D array of at least 2x2 cells, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("heights contain non-finite values")
    o = np.zeros(3)
    o[:len(origin)] = origin
    nx, ny = h.shape
    xs = o[0] + (np.arange(nx) + 0.5) * cell_size
    ys = o[1] + (np.arange(ny) + 0.5) * cell_size
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.stack([gx.ravel(), gy.ravel(), h.astype(np.float64).ravel() + o[2]], axis=1)
    v00 = (np.arange(nx - 1)[:, None] * ny + np.arange(ny - 1)[None, :]).ravel()
    v10, v01, v11 = v00 + ny, v00 + 1, v00 + ny + 1
    faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def write_mesh(mesh, path) -> str:
    """Write a mesh as .obj, .stl or .ply (from the suffix), atomically: a failed write leaves nothing."""
    path = os.fspath(path)
    kind = os.path.splitext(path)[1].lower().lstrip(".")
    if kind not in ("obj", "stl", "ply"):
        raise ValueError(f"unsupported mesh file type {kind!r} for {path}; use .obj, .stl or .ply")
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, suffix="." + kind)
    try:
        with os.fdopen(fd, "wb") as f:
            mesh.export(file_obj=f, file_type=kind)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def write_obj(heights: np.ndarray, cell_size: float, path, origin=(0.0, 0.0)) -> str:
    """Heightmap straight to an OBJ file."""
    return write_mesh(heightmap_to_mesh(heights, cell_size, origin), path)


def write_stl(heights: np.ndarray, cell_size: float, path, origin=(0.0, 0.0)) -> str:
    """Heightmap straight to a binary STL file."""
    return write_mesh(heightmap_to_mesh(heights, cell_size, origin), path)
