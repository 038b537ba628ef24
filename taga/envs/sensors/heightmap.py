"""The terrain heightmap as the sensors see it, and compiled point look-ups in it.

Convention (shared with ``terrains``): ``heights`` is a float32 array (NX, NY); ``heights[ix, iy]`` is the
height of the cell whose world x lies in ``[x0 + ix * c, x0 + (ix + 1) * c)`` and y in
``[y0 + iy * c, y0 + (iy + 1) * c)``, with ``c`` the cell size and ``(x0, y0)`` the origin. The terrain is
2.5-D: piecewise constant per cell, vertical walls between cells. Points outside the map read the nearest
border cell (indices are clamped), i.e. the border cells extend to infinity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def cell_index(v: float, v0: float, inv_c: float, n: int) -> int:
    """Index of the cell containing coordinate ``v`` along one axis, clamped to ``[0, n - 1]``."""
    f = (v - v0) * inv_c
    if f < 1.0:  # also f < 0 (outside, low side): truncation == floor only for f >= 0
        return 0
    if f >= n:
        return n - 1
    return int(f)


@numba.njit(cache=True)
def _heights_at(heights, inv_c, x0, y0, xy, out):
    nx, ny = heights.shape
    for k in range(xy.shape[0]):
        out[k] = heights[cell_index(xy[k, 0], x0, inv_c, nx), cell_index(xy[k, 1], y0, inv_c, ny)]


def check_heights(heights: np.ndarray) -> np.ndarray:
    """Validate a heightmap array: 2-D, float32, C-contiguous, finite (no holes: pits need a floor)."""
    if not isinstance(heights, np.ndarray) or heights.ndim != 2:
        raise ValueError(f"heights must be a 2-D numpy array (NX, NY), got {type(heights).__name__} "
                         f"with shape {getattr(heights, 'shape', None)}")
    if heights.dtype != np.float32 or not heights.flags.c_contiguous:
        raise ValueError(f"heights must be C-contiguous float32, got {heights.dtype} "
                         f"(contiguous={heights.flags.c_contiguous}); use np.ascontiguousarray(h, np.float32)")
    if heights.shape[0] < 1 or heights.shape[1] < 1:
        raise ValueError(f"heights is empty: shape {heights.shape}")
    if not np.all(np.isfinite(heights)):
        raise ValueError("heights contains NaN or inf; pits and gaps need a finite floor")
    return heights


@dataclass(frozen=True)
class Heightmap:
    """One terrain heightmap: the array plus its placement in the world. Sensors and hfields read it."""

    heights: np.ndarray
    """(NX, NY) float32, C-contiguous: height of cell (ix, iy) in metres."""
    cell_size: float = 0.05
    """Cell edge length in metres."""
    origin: tuple[float, float] = (0.0, 0.0)
    """World (x, y) of the low corner of cell (0, 0)."""

    def __post_init__(self):
        check_heights(self.heights)
        if not self.cell_size > 0:
            raise ValueError(f"cell_size must be positive, got {self.cell_size}")
        if len(self.origin) != 2:
            raise ValueError(f"origin must be (x0, y0), got {self.origin}")
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "cell_size", float(self.cell_size))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the map in world coordinates."""
        nx, ny = self.heights.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.cell_size, y0, y0 + ny * self.cell_size

    def height_at(self, xy: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Terrain height at world points ``xy`` (..., 2) -> (...) float32; out-of-map points clamp to the border."""
        xy = np.asarray(xy, dtype=np.float64)
        flat = xy.reshape(-1, 2)
        res = np.empty(flat.shape[0], np.float32) if out is None else out.reshape(-1)
        _heights_at(self.heights, 1.0 / self.cell_size, self.origin[0], self.origin[1], flat, res)
        return res.reshape(xy.shape[:-1]) if out is None else out

    def cell_centres(self, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        """World (x, y) of the centres of cells (ix, iy) -> (..., 2) float64."""
        x0, y0 = self.origin
        c = self.cell_size
        return np.stack([x0 + (np.asarray(ix) + 0.5) * c, y0 + (np.asarray(iy) + 0.5) * c], axis=-1)
