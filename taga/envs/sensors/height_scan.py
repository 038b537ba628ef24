"""The 21 x 21 (x, y, z) height scan: a look-up in the terrain heightmap for all envs at once.

Output ``(B, 3, M, M)`` float32 (``layout.SCAN_SHAPE``): channel 0 = x, 1 = y, 2 = z of each scan point in
the robot's yaw-aligned frame relative to the pelvis position. Axis 1 (index i) runs along +x (back to
front), axis 2 (index j) along +y (right to left). x, y are the nominal grid offsets (the grid is fixed in
the yaw frame); z = terrain height at the world point ``pelvis_xy + R(yaw) (offset + drift)`` minus pelvis z.
Points outside the map read the nearest border cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from taga.envs.sensors.heightmap import check_heights


@dataclass(kw_only=True)
class HeightScanCfg:
    """Geometry of the egocentric height-scan grid."""

    size: int = 21
    """Points per side M (the paper's 21 x 21 scan; layout.SCAN_SIZE)."""
    spacing: float = 0.1
    """Distance between neighbouring points in metres (21 points at 0.1 m span 2 m x 2 m)."""
    scan_center_offset_x: float = 0.3
    """Forward (+x, yaw frame) shift of the grid centre from the pelvis, metres. 0.3 m: the grid spans
    0.7 m behind to 1.3 m ahead, enough behind for the trailing foot of a stride and ahead for the far edge
    of the widest gaps; see docs/sensors.md."""
    scan_center_offset_y: float = 0.0
    """Lateral (+y = left) shift of the grid centre, metres. Keep 0 so the scan stays mirror-symmetric."""

    def __post_init__(self):
        if self.size < 1 or self.spacing <= 0:
            raise ValueError(f"HeightScanCfg needs size >= 1 and spacing > 0, got {self.size}, {self.spacing}")

    def grid_offsets(self) -> np.ndarray:
        """(M*M, 2) float32 offsets in the yaw frame; row ``i * M + j`` is point (i, j), x rising with i, y with j."""
        m = self.size
        a = (np.arange(m, dtype=np.float64) - 0.5 * (m - 1)) * self.spacing
        gx, gy = np.meshgrid(a + self.scan_center_offset_x, a + self.scan_center_offset_y, indexing="ij")
        return np.ascontiguousarray(np.stack([gx.ravel(), gy.ravel()], axis=-1), dtype=np.float32)

    def alloc(self, num_envs: int) -> np.ndarray:
        """A zeroed (B, 3, M, M) float32 output buffer (or use a numpy view of a torch tensor of that shape)."""
        return np.zeros((num_envs, 3, self.size, self.size), np.float32)


@numba.njit(cache=True, inline="always")
def _cell(v, v0, inv_c, n):
    # kept in this file: numba's cache=True does not see changes to njit functions in other files
    # branch-free clamp (int() truncates toward 0, which only matters for f in (-1, 0): cell 0 either way);
    # the float clamp first keeps far-away points from overflowing int
    f = min(max((v - v0) * inv_c, -1.0), np.float64(n))
    return min(max(int(f), 0), n - 1)


@numba.njit(cache=True, inline="always")
def _scan_one(b, heights, inv_c, x0, y0, pos, yaw, offsets, drift, use_drift, out):
    nx, ny = heights.shape
    m = out.shape[2]
    cy = np.cos(np.float64(yaw[b]))
    sy = np.sin(np.float64(yaw[b]))
    px = np.float64(pos[b, 0])
    py = np.float64(pos[b, 1])
    pz = np.float64(pos[b, 2])
    dx = 0.0
    dy = 0.0
    if use_drift:
        dx = np.float64(drift[b, 0])
        dy = np.float64(drift[b, 1])
    for i in range(m):
        for j in range(m):
            k = i * m + j
            ox = np.float64(offsets[k, 0])
            oy = np.float64(offsets[k, 1])
            sx = ox + dx
            sy_ = oy + dy
            wx = px + cy * sx - sy * sy_
            wy = py + sy * sx + cy * sy_
            out[b, 0, i, j] = ox
            out[b, 1, i, j] = oy
            out[b, 2, i, j] = heights[_cell(wx, x0, inv_c, nx), _cell(wy, y0, inv_c, ny)] - pz


@numba.njit(cache=True)
def _height_scan_serial(heights, inv_c, x0, y0, pos, yaw, offsets, drift, use_drift, out):
    for b in range(out.shape[0]):
        _scan_one(b, heights, inv_c, x0, y0, pos, yaw, offsets, drift, use_drift, out)


@numba.njit(cache=True, parallel=True)
def _height_scan_parallel(heights, inv_c, x0, y0, pos, yaw, offsets, drift, use_drift, out):
    for b in numba.prange(out.shape[0]):
        _scan_one(b, heights, inv_c, x0, y0, pos, yaw, offsets, drift, use_drift, out)


#: batches at least this large use the multi-threaded kernel (below it, thread start-up costs more than it saves)
PARALLEL_MIN_ENVS = 512

_NO_DRIFT = np.zeros((1, 2), np.float32)


def height_scan(
    heights: np.ndarray,
    cell_size: float,
    origin,
    pos_xyz: np.ndarray,
    yaw: np.ndarray,
    grid_offsets: np.ndarray,
    out: np.ndarray,
    drift: np.ndarray | None = None,
    parallel: bool | None = None,
) -> np.ndarray:
    """Fill ``out`` (B, 3, M, M) float32 with the height scan of B robots and return it.

    Args:
        heights: (NX, NY) float32 C-contiguous heightmap.
        cell_size: cell edge in metres.
        origin: (x0, y0) of cell (0, 0)'s low corner.
        pos_xyz: (B, 3) pelvis world positions (float32 or float64; any strides, e.g. a view of qpos).
        yaw: (B,) pelvis heading angles, radians.
        grid_offsets: (M*M, 2) offsets in the yaw frame, ``HeightScanCfg.grid_offsets()``.
        out: (B, 3, M, M) float32 output, written in place (a numpy view of a torch tensor works).
        drift: optional (B, 2) per-env shift of the sampled points in the yaw frame (stage-2 ray-cast drift
            noise); the reported x, y stay the nominal offsets, only z is read at the shifted points.
        parallel: use numba's threads (None: when B >= PARALLEL_MIN_ENVS). False keeps the kernel on the
            calling thread, which may then run beside a parallel numba kernel on another thread (numba's
            workqueue layer runs one parallel kernel at a time).
    """
    b = out.shape[0]
    m = out.shape[2] if out.ndim == 4 else -1
    if out.ndim != 4 or out.shape[1] != 3 or out.shape[3] != m or out.dtype != np.float32:
        raise ValueError(f"out must be float32 (B, 3, M, M), got {out.dtype} {out.shape}")
    if grid_offsets.shape != (m * m, 2):
        raise ValueError(f"grid_offsets must be ({m * m}, 2) for a {m}x{m} scan, got {grid_offsets.shape}")
    if pos_xyz.shape != (b, 3) or yaw.shape != (b,):
        raise ValueError(f"pos_xyz must be ({b}, 3) and yaw ({b},), got {pos_xyz.shape} and {yaw.shape}")
    if heights.dtype != np.float32 or heights.ndim != 2:
        check_heights(heights)
    if parallel is None:
        parallel = b >= PARALLEL_MIN_ENVS
    kernel = _height_scan_parallel if parallel else _height_scan_serial
    if drift is None:
        drift, use_drift = _NO_DRIFT, False
    else:
        if drift.shape != (b, 2):
            raise ValueError(f"drift must be ({b}, 2), got {drift.shape}")
        use_drift = True
    kernel(heights, 1.0 / cell_size, float(origin[0]), float(origin[1]), pos_xyz, yaw, grid_offsets, drift, use_drift, out)
    return out
