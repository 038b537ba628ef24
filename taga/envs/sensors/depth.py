"""Forward depth camera: an exact ray cast against the 2.5-D heightmap in compiled code, all envs at once.

Camera model: pinhole, ``width`` x ``height`` pixels (64 x 36), horizontal / vertical field of view
``hfov_deg`` / ``vfov_deg`` (87 / 58 deg, the D435's depth FOV). Camera axes follow MuJoCo: +x right,
+y up, the camera looks along -z. A pose is the camera's world position (B, 3) and rotation (B, 3, 3)
world-from-camera, whose columns are the camera's right, up and back axes in world coordinates: exactly
MuJoCo's ``data.cam_xmat`` reshaped to (3, 3) (pass ``cam_xpos`` / ``cam_xmat.reshape(-1, 3, 3)``).

Pixel (r, c) (r = 0 the top row, c = 0 the left column) looks along
``d = u_c * right - v_r * up - back`` with ``u_c = (c + 0.5 - W/2) / fx``, ``v_r = (r + 0.5 - H/2) / fy``,
``fx = (W/2) / tan(hfov/2)``, ``fy = (H/2) / tan(vfov/2)``. ``d`` has unit component along the optical
axis, so the ray parameter t at a hit is the depth as a D435 reports it: the z-distance along the optical
axis (not the euclidean range). The policy sees ``(clip(t, near, far) - near) / (far - near)`` in [0, 1];
rays with no hit within ``t <= far`` read 1.0, surfaces closer than ``near`` read 0.0.

The cast (``cast_ray``) walks the heightmap cells the ray crosses (Amanatides-Woo DDA) and is exact for
either surface ``DepthCameraCfg.surface_samples_per_cell`` names: the piecewise-constant cells (in each cell
the ray's height is linear in t, so it hits the cell's wall if it enters the column below its top, or its
top if it descends through it), or the MuJoCo hfield built from them, solved square by square near walls.
Empty space is skipped with a bound of the terrain under each pixel row (the max height of the
``block_cells`` x ``block_cells`` blocks the row's rays can reach): a ray starts where it descends to it.
Out-of-map points read the nearest border cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import torch
import torch.nn.functional as F

from taga.envs.sensors.heightmap import Heightmap

_EPS_T = 1e-7  # metres; nudge past a cell boundary when re-deriving cell indices from a ray parameter


@dataclass(kw_only=True)
class DepthCameraCfg:
    """Intrinsics, range and normalisation of the forward depth camera (D435-like)."""

    width: int = 64
    """Image width in pixels (layout.DEPTH_SHAPE[2])."""
    height: int = 36
    """Image height in pixels (layout.DEPTH_SHAPE[1])."""
    hfov_deg: float = 87.0
    """Horizontal field of view, degrees (D435 depth: 87)."""
    vfov_deg: float = 58.0
    """Vertical field of view, degrees (D435 depth: 58)."""
    near: float = 0.4
    """Depths below this clip to it (normalised 0), metres (paper Appendix C.4: [0.4, 3.0] m)."""
    far: float = 3.0
    """Depths above this, and rays with no hit, clip to it (normalised 1), metres."""
    block_cells: int = 8
    """Edge of the max-height blocks that bound the terrain under each pixel row, in cells (a speed knob;
    results are exact)."""
    update_hz: float = 30.0
    """Frame rate of the camera; the env renders a new frame when 1/update_hz has passed (paper: 30 Hz)."""
    surface_samples_per_cell: int = 0
    """Which surface the rays meet. 0: the heightmap's piecewise-constant cells (vertical walls). k >= 1: the
    MuJoCo hfield ``add_heightmap_hfields(..., samples_per_cell=k)`` builds from the same heightmap (walls
    are ramps of width c / k, each sample square split into two triangles as MuJoCo does), i.e. exactly the
    geometry the robot collides with. The env uses the scene's k."""

    def __post_init__(self):
        if not (0 < self.near < self.far):
            raise ValueError(f"DepthCameraCfg needs 0 < near < far, got near={self.near}, far={self.far}")
        if not (0 < self.hfov_deg < 180 and 0 < self.vfov_deg < 180):
            raise ValueError(f"fields of view must be in (0, 180) deg, got {self.hfov_deg}, {self.vfov_deg}")
        if self.width < 1 or self.height < 1 or self.block_cells < 1:
            raise ValueError("width, height and block_cells must be positive")
        if self.surface_samples_per_cell < 0:
            raise ValueError(f"surface_samples_per_cell must be >= 0, got {self.surface_samples_per_cell}")

    @property
    def fx(self) -> float:
        return 0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2)

    @property
    def fy(self) -> float:
        return 0.5 * self.height / math.tan(math.radians(self.vfov_deg) / 2)

    def pixel_tangents(self) -> tuple[np.ndarray, np.ndarray]:
        """(u (W,), v (H,)) float64: a pixel's ray in camera axes is (u_c, -v_r, -1)."""
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / self.fx
        v = (np.arange(self.height) + 0.5 - 0.5 * self.height) / self.fy
        return u, v

    def ray_directions(self, rot: np.ndarray) -> np.ndarray:
        """World ray directions (H, W, 3) of a camera with rotation ``rot`` (3, 3), unit optical component."""
        u, v = self.pixel_tangents()
        rot = np.asarray(rot, np.float64)
        return u[None, :, None] * rot[:, 0] - v[:, None, None] * rot[:, 1] - rot[:, 2]

    def normalize(self, depth_m):
        """Metric z-depth (no hit = inf) -> the policy's [0, 1] value; numpy or torch."""
        lib = torch if isinstance(depth_m, torch.Tensor) else np
        return (lib.clip(depth_m, self.near, self.far) - self.near) / (self.far - self.near)


def block_max(heights: np.ndarray, block_cells: int) -> np.ndarray:
    """(ceil(NX/b), ceil(NY/b)) float32 maximum height of each b x b block of cells."""
    nx, ny = heights.shape
    b = int(block_cells)
    px, py = (-nx) % b, (-ny) % b
    padded = np.pad(heights, ((0, px), (0, py)), mode="edge")
    return np.ascontiguousarray(padded.reshape(padded.shape[0] // b, b, padded.shape[1] // b, b).max(axis=(1, 3)))


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clampi(i, n):
    if i < 0:
        return 0
    if i > n - 1:
        return n - 1
    return i


@numba.njit(cache=True, error_model="numpy", inline="always")
def _dda_setup(g0, u, inv_u, i, size):
    """Next boundary parameter, parameter step and index step of an axis-aligned grid of ``size`` cells."""
    if u > 0.0:
        return ((i + 1) * size - g0) * inv_u, size * inv_u, 1
    if u < 0.0:
        return (i * size - g0) * inv_u, -size * inv_u, -1
    return np.inf, np.inf, 0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _sample_cell(i, inv_k, n):
    """Cell of hfield sample i along an axis of n cells: floor(i / k) clamped, without an integer division
    ((i + 0.5) / k is never within 0.5 / k of an integer, so float rounding cannot change the floor)."""
    return _clampi(int(np.floor((i + 0.5) * inv_k)), n)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _seg_hit(ta, tb, fa, fb):
    """Root of a function linear on [ta, tb] with values fa > 0 and fb <= 0."""
    return ta + (tb - ta) * fa / (fa - fb)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _square_hit(heights, inv_k, i, j, gx0, gy0, ux, uy, pz, dz, ta, tb):
    """First t in [ta, tb] where the ray meets the two triangles of hfield sample square (i, j), or -1.

    Square coordinates: the ray is at (gx0 + ux t, gy0 + uy t) in sample units. MuJoCo splits the square
    along its (i, j)-(i+1, j+1) diagonal: for fractional (u, v) with u >= v the plane through samples
    00, 10, 11, else through 00, 01, 11 (checked against mj_ray in the tests).
    """
    nx, ny = heights.shape
    cx0 = _sample_cell(i, inv_k, nx)
    cx1 = _sample_cell(i + 1, inv_k, nx)
    cy0 = _sample_cell(j, inv_k, ny)
    cy1 = _sample_cell(j + 1, inv_k, ny)
    h00 = heights[cx0, cy0]
    if cx0 == cx1 and cy0 == cy1:
        h10 = h01 = h11 = h00  # the square lies inside one cell
    else:
        h10 = heights[cx1, cy0]
        h01 = heights[cx0, cy1]
        h11 = heights[cx1, cy1]
    za = pz + dz * ta
    zb = pz + dz * tb
    if h00 == h10 and h00 == h01 and h00 == h11:  # flat square, the common case
        if za <= h00:
            return ta
        if zb <= h00:
            return (h00 - pz) / dz
        return -1.0
    if min(za, zb) > max(h00, h10, h01, h11):
        return -1.0
    # split [ta, tb] where the ray crosses the diagonal u = v
    u0 = gx0 - i
    v0 = gy0 - j
    w = ux - uy
    tm = tb
    if w != 0.0:
        td = (v0 - u0) / w
        if ta < td < tb:
            tm = td
    t0 = ta
    for seg in range(2):
        t1 = tm if seg == 0 else tb
        if t1 > t0:
            th = 0.5 * (t0 + t1)
            if (u0 + ux * th) >= (v0 + uy * th):
                a, bu, bv = h00, h10 - h00, h11 - h10
            else:
                a, bu, bv = h00, h11 - h01, h01 - h00
            f0 = pz + dz * t0 - (a + bu * (u0 + ux * t0) + bv * (v0 + uy * t0))
            if f0 <= 0.0:
                return t0
            f1 = pz + dz * t1 - (a + bu * (u0 + ux * t1) + bv * (v0 + uy * t1))
            if f1 <= 0.0:
                return _seg_hit(t0, t1, f0, f1)
        t0 = t1
        if tm >= tb:
            break
    return -1.0


@numba.njit(cache=True, error_model="numpy")
def _squares_hit(heights, inv_k, sx0, sy0, vx, vy, inv_vx, inv_vy, pz, dz, tc, tn):
    """First t in [tc, tn] where the ray meets the hfield, walking the sample squares it crosses, or -1.

    The ray is at (sx0 + vx t, sy0 + vy t) in sample-square units; ``inv_v*`` are 1 / v* (inf for 0).
    """
    te = tc + _EPS_T
    i = int(np.floor(sx0 + vx * te))
    j = int(np.floor(sy0 + vy * te))
    qx, dqx, si = _dda_setup(sx0, vx, inv_vx, i, 1)
    qy, dqy, sj = _dda_setup(sy0, vy, inv_vy, j, 1)
    ta = tc
    while True:
        tq = min(qx, qy, tn)
        hit = _square_hit(heights, inv_k, i, j, sx0, sy0, vx, vy, pz, dz, ta, tq)
        if hit >= 0.0 or tq >= tn:
            return hit
        if qx <= qy:
            i += si
            qx += dqx
        else:
            j += sj
            qy += dqy
        ta = tq


@numba.njit(cache=True, error_model="numpy", inline="always")  # inlined into the row loop: ~8 % faster frames
def cast_ray(heights, bounds, k, inv_c, x0, y0, hmax, px, py, pz, dx, dy, dz, tmax):
    """First t in [0, tmax] where p + t d meets the terrain surface, or -1.0 if none.

    ``bounds`` (NX, NY, 2) holds per cell an upper and a lower bound of the surface over the cell (from
    ``neighbourhood_range``; interleaved, so one cache line serves both reads): where they agree the surface
    over the cell is that flat height (the ray hits the cell's column wall if it enters it below, its top
    if it descends through it); where they differ it is the hfield of ``heights`` with ``k`` samples per
    cell, solved exactly sample square by sample square once the ray dips below the upper bound. With
    ``bounds = None`` this is the exact cast against the piecewise-constant cells of ``heights`` (``k``
    unused; numba compiles that case without the hfield path).

    ``hmax`` is any upper bound of the surface along the ray for t in [0, tmax] (the map's maximum, or the
    bound of a pixel row's fan from ``_fan_top``); a ray starting above it is first advanced to where it
    descends to it. Then one DDA over the cells the ray crosses, in cell units.
    """
    nx, ny = heights.shape
    t = 0.0
    if pz > hmax:
        if dz >= 0.0:
            return -1.0
        t = (hmax - pz) / dz  # the ray cannot meet the terrain above its maximum
        if t >= tmax:
            return -1.0
    gx0 = (px - x0) * inv_c
    gy0 = (py - y0) * inv_c
    ux = dx * inv_c
    uy = dy * inv_c
    inv_ux = 1.0 / ux if ux != 0.0 else np.inf
    inv_uy = 1.0 / uy if uy != 0.0 else np.inf
    te = t + _EPS_T
    ix = int(np.floor(gx0 + ux * te))
    iy = int(np.floor(gy0 + uy * te))
    tx, dtx, sx = _dda_setup(gx0, ux, inv_ux, ix, 1)
    ty, dty, sy = _dda_setup(gy0, uy, inv_uy, iy, 1)
    tc = t
    zc = pz + dz * t
    while tc < tmax:
        tn = min(tx, ty, tmax)
        zn = pz + dz * tn
        cx = _clampi(ix, nx)
        cy = _clampi(iy, ny)
        h = heights[cx, cy] if bounds is None else bounds[cx, cy, 0]
        if min(zc, zn) <= h:
            if bounds is None or bounds[cx, cy, 1] == h:  # flat here (numba drops the test when bounds is None)
                if zc <= h:
                    return tc  # entered the column below its top: a wall (or the start point)
                return (h - pz) / dz  # descended through the top inside this cell
            # within c / (2k) of a wall: the sample squares (sample s sits at cell coordinate (s + 0.5) / k)
            # the ray crosses over [tc, tn]
            inv_k = 1.0 / k
            hit = _squares_hit(heights, inv_k, gx0 * k - 0.5, gy0 * k - 0.5, ux * k, uy * k,
                               inv_ux * inv_k, inv_uy * inv_k, pz, dz, tc, tn)
            if hit >= 0.0:
                return hit
        if tx <= ty:
            ix += sx
            tx += dtx
        else:
            iy += sy
            ty += dty
        tc = tn
        zc = zn
    return -1.0


def neighbourhood_range(heights: np.ndarray) -> np.ndarray:
    """(NX, NY, 2) float32 C array: [..., 0] upper and [..., 1] lower bound of the hfield over each cell's
    area; equal where it is flat.

    A cell's area holds only the parts of sample squares nearest to its own samples (the cell boundary
    halves every square that straddles it), where the barycentric weight of the cell's own samples is at
    least 1/2; so the surface there lies within (h + min) / 2 and (h + max) / 2 of the cell's height h and
    the 3 x 3 neighbourhood's min and max (edge cells repeat the border).
    """
    p = np.pad(heights, 1, mode="edge")
    nx, ny = heights.shape
    views = np.stack([p[i:i + nx, j:j + ny] for i in range(3) for j in range(3)])
    vmax, vmin = views.max(0), views.min(0)
    flat = vmax == vmin
    hi = np.where(flat, heights, 0.5 * (heights + vmax))
    lo = np.where(flat, heights, 0.5 * (heights + vmin))
    return np.ascontiguousarray(np.stack([hi, lo], axis=-1), np.float32)


@numba.njit(cache=True, error_model="numpy")
def _fan_top(bmax, inv_bc, x0, y0, ax, ay, bx, by, cx, cy):
    """Max block height over the xy bounding box of the triangle (a, b, c) (clamped to the block map).

    A pixel row's rays for t in [0, far] sweep the triangle spanned by the camera centre and the far
    points of the row's two end rays (the rays are affine in the column tangent), so this bounds the
    terrain any of them can meet.
    """
    nbx, nby = bmax.shape
    i0 = _clampi(int(np.floor((min(ax, bx, cx) - x0) * inv_bc)), nbx)
    i1 = _clampi(int(np.floor((max(ax, bx, cx) - x0) * inv_bc)), nbx)
    j0 = _clampi(int(np.floor((min(ay, by, cy) - y0) * inv_bc)), nby)
    j1 = _clampi(int(np.floor((max(ay, by, cy) - y0) * inv_bc)), nby)
    top = -np.inf
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            top = max(top, bmax[i, j])
    return top


@numba.njit(cache=True, error_model="numpy", inline="always")
def _render_row(row, heights, bounds, bmax, bs, inv_c, x0, y0, k, pos, rot, u, v, near, far, metric, out):
    """Pixel row ``row`` (env-major) of the (B, H, W) output: one ``cast_ray`` per pixel (arguments as there)."""
    nb, nh, nw = out.shape
    b = row // nh
    r = row % nh
    px = np.float64(pos[b, 0])
    py = np.float64(pos[b, 1])
    pz = np.float64(pos[b, 2])
    vr = v[r]
    # d = u * right - v * up - back; right/up/back are the columns of rot
    bxw = -vr * rot[b, 0, 1] - rot[b, 0, 2]
    byw = -vr * rot[b, 1, 1] - rot[b, 1, 2]
    bzw = -vr * rot[b, 2, 1] - rot[b, 2, 2]
    rx = np.float64(rot[b, 0, 0])
    ry = np.float64(rot[b, 1, 0])
    rz = np.float64(rot[b, 2, 0])
    ua = u[0]
    ub = u[nw - 1]
    top = _fan_top(bmax, inv_c / bs, x0, y0, px, py,
                   px + far * (ua * rx + bxw), py + far * (ua * ry + byw),
                   px + far * (ub * rx + bxw), py + far * (ub * ry + byw))
    inv_range = 1.0 / (far - near)
    for c in range(nw):
        uc = u[c]
        t = cast_ray(heights, bounds, k, inv_c, x0, y0, top, px, py, pz,
                     uc * rx + bxw, uc * ry + byw, uc * rz + bzw, far)
        if metric:
            out[b, r, c] = t if t >= 0.0 else np.inf
        elif t < 0.0:
            out[b, r, c] = 1.0
        else:
            out[b, r, c] = (min(max(t, near), far) - near) * inv_range


@numba.njit(cache=True, error_model="numpy", parallel=True, nogil=True)
def _render_kernel(heights, bounds, bmax, bs, inv_c, x0, y0, k, pos, rot, u, v, near, far, metric, out):
    """All rows of all envs on numba's threads."""
    for row in numba.prange(out.shape[0] * out.shape[1]):
        _render_row(row, heights, bounds, bmax, bs, inv_c, x0, y0, k, pos, rot, u, v, near, far, metric, out)


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _render_kernel_serial(heights, bounds, bmax, bs, inv_c, x0, y0, k, pos, rot, u, v, near, far, metric, out):
    """The same on the calling thread: faster for a few envs (waking numba's workers costs more than they
    save), and safe to run from several Python threads at once."""
    for row in range(out.shape[0] * out.shape[1]):
        _render_row(row, heights, bounds, bmax, bs, inv_c, x0, y0, k, pos, rot, u, v, near, far, metric, out)


#: batches smaller than this render on the calling thread (measured: about even at 2-4 envs, parallel 1.5-2.4x at 38-64)
PARALLEL_MIN_ENVS = 8


class DepthCamera:
    """Renders (B, 1, H, W) depth frames of B cameras over one heightmap.

    Usage::

        cam = DepthCamera(DepthCameraCfg(), Heightmap(heights, 0.05, (x0, y0)))
        buf = cam.alloc(num_envs)                      # or a numpy view of a torch (B, 1, 36, 64) tensor
        cam.render(cam_pos, cam_rot, buf)              # cam_pos (B, 3), cam_rot (B, 3, 3): cam_xpos / cam_xmat
    """

    def __init__(self, cfg: DepthCameraCfg, heightmap: Heightmap):
        self.cfg = cfg
        u, v = cfg.pixel_tangents()
        self._u = np.ascontiguousarray(u)
        self._v = np.ascontiguousarray(v)
        self.set_heightmap(heightmap)

    def set_heightmap(self, heightmap: Heightmap) -> None:
        """Use a new terrain (rebuilds the block max-height map)."""
        self.heightmap = heightmap
        if self.cfg.surface_samples_per_cell == 0:  # the cells themselves: flat everywhere
            self._bounds, top = None, heightmap.heights
        else:
            self._bounds = neighbourhood_range(heightmap.heights)
            top = self._bounds[..., 0]
        self._bmax = block_max(top, self.cfg.block_cells)

    def alloc(self, num_envs: int) -> np.ndarray:
        """A (B, 1, H, W) float32 output buffer."""
        return np.zeros((num_envs, 1, self.cfg.height, self.cfg.width), np.float32)

    def render(self, pos: np.ndarray, rot: np.ndarray, out: np.ndarray | None = None, metric: bool = False,
               parallel: bool | None = None) -> np.ndarray:
        """Fill ``out`` (B, 1, H, W) or (B, H, W) float32 with normalised depth (or metric z-depth, no hit = inf).

        Args:
            pos: (B, 3) camera world positions, float32/float64, any strides.
            rot: (B, 3, 3) world-from-camera rotations (columns: right, up, back), e.g. cam_xmat.reshape(-1, 3, 3).
            out: output buffer, written in place; allocated if None.
            metric: write metric z-depth in metres (unclipped; inf where no hit within ``far``) instead.
            parallel: use numba's threads (None: when B >= PARALLEL_MIN_ENVS). False renders on the calling
                thread, which may run beside a parallel render on another thread (numba's workqueue layer runs
                one parallel kernel at a time).
        """
        cfg = self.cfg
        b = pos.shape[0]
        if out is None:
            out = self.alloc(b)
        img = out[:, 0] if out.ndim == 4 else out
        if img.shape != (b, cfg.height, cfg.width) or out.dtype != np.float32 or (out.ndim == 4 and out.shape[1] != 1):
            raise ValueError(f"out must be float32 ({b}, 1, {cfg.height}, {cfg.width}), got {out.dtype} {out.shape}")
        if pos.shape != (b, 3) or rot.shape != (b, 3, 3):
            raise ValueError(f"pos must be ({b}, 3) and rot ({b}, 3, 3), got {pos.shape} and {rot.shape}")
        hm = self.heightmap
        # contiguous float64 poses: the kernel compiled for C-contiguous arrays runs ~10 % faster than on the
        # strided views of MuJoCo's bound cam_xpos / cam_xmat
        pos = np.ascontiguousarray(pos, np.float64)
        rot = np.ascontiguousarray(rot, np.float64)
        if parallel is None:
            parallel = b >= PARALLEL_MIN_ENVS
        kernel = _render_kernel if parallel else _render_kernel_serial
        kernel(hm.heights, self._bounds, self._bmax, cfg.block_cells, 1.0 / hm.cell_size,
               hm.origin[0], hm.origin[1], max(int(cfg.surface_samples_per_cell), 1),  # k unused for cells
               pos, rot, self._u, self._v, float(cfg.near), float(cfg.far), bool(metric), img)
        return out


def render_depth(cfg: DepthCameraCfg, heightmap: Heightmap, pos, rot, out=None, metric=False) -> np.ndarray:
    """One-shot ``DepthCamera(cfg, heightmap).render(...)`` (rebuilds the block map: keep a DepthCamera per terrain)."""
    return DepthCamera(cfg, heightmap).render(pos, rot, out, metric)


# ----------------------------------------------------------------------------------------------------------
# Stage-2 depth degradation (paper Appendix C.4)
# ----------------------------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class DepthDegradeCfg:
    """Sim-to-real corruption of normalised depth frames, applied per image with independent draws.

    Values are in the normalised [0, 1] depth unit unless said otherwise; 0 is ``near`` (0.4 m), 1 is
    ``far`` (3.0 m) or no return. Invalid stereo pixels are written as 0 or 1 (``invalid_far_prob``).
    """

    near: float = 0.4
    """Metric depth of normalised 0 (must match DepthCameraCfg.near)."""
    far: float = 3.0
    """Metric depth of normalised 1 (must match DepthCameraCfg.far)."""
    invalid_far_prob: float = 0.5
    """Probability that an invalid region reads 1 (no return) rather than 0 (zero depth clipped to near)."""
    blur_prob: float = 0.5
    """Probability of a Gaussian blur of the image."""
    blur_sigma_px: tuple[float, float] = (0.3, 1.2)
    """Range of the blur's standard deviation, pixels (5 x 5 kernel)."""
    noise_std: float = 0.01
    """Standard deviation of per-pixel Gaussian noise."""
    hole_prob: float = 0.5
    """Probability that an image gets random holes (invalid rectangles)."""
    max_holes: int = 3
    """Maximum number of holes per image (1..max_holes when it gets any)."""
    hole_size_px: tuple[int, int] = (1, 6)
    """Range of a hole's half-extent, pixels."""
    stereo_fail_prob: float = 0.3
    """Probability that surfaces closer than stereo_min_depth fail (read invalid) in an image."""
    stereo_min_depth: float = 0.5
    """Metric depth below which stereo matching can fail, metres."""
    contour_prob: float = 0.5
    """Probability of contour corruption (invalid pixels along depth discontinuities) in an image."""
    contour_threshold: float = 0.04
    """Normalised depth jump between neighbouring pixels that counts as a contour."""
    contour_pixel_prob: float = 0.5
    """Fraction of contour pixels corrupted when an image has contour corruption."""
    reflection_prob: float = 0.1
    """Probability of a reflection artifact: a rectangle reading a wrong constant depth."""
    sky_prob: float = 0.1
    """Probability of sky artifacts: speckles of random depth in no-return (value 1) pixels."""
    sky_pixel_prob: float = 0.05
    """Fraction of no-return pixels that become speckles in such an image."""
    self_occlusion_prob: float = 0.1
    """Probability of a self-occlusion blob (a limb in view): an ellipse from the bottom edge reading 0."""
    self_occlusion_size_px: tuple[int, int] = (3, 10)
    """Range of the blob's semi-axes, pixels."""


def _rand(shape, gen, device):
    return torch.rand(shape, generator=gen, device=device)


def _rect_mask(b, h, w, centres_r, centres_c, half_r, half_c, active):
    """(B, H, W) union over K rectangles given (B, K) centre/half-extent tensors and an active (B, K) mask."""
    dev = centres_r.device
    rr = torch.arange(h, device=dev).view(1, 1, h, 1)
    cc = torch.arange(w, device=dev).view(1, 1, 1, w)
    m = ((rr - centres_r[..., None, None]).abs() <= half_r[..., None, None]) & (
        (cc - centres_c[..., None, None]).abs() <= half_c[..., None, None]
    )
    return (m & active[..., None, None]).any(dim=1)


def _gaussian_blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Per-image 5x5 Gaussian blur of (B, 1, H, W) with (B,) sigmas in pixels (replicate padding)."""
    b = x.shape[0]
    k = torch.arange(-2, 3, device=x.device, dtype=x.dtype)
    g = torch.exp(-0.5 * (k[None] / sigma[:, None].clamp_min(1e-3)) ** 2)
    g = g / g.sum(dim=1, keepdim=True)
    kern = (g[:, :, None] * g[:, None, :]).unsqueeze(1)  # (B, 1, 5, 5)
    xp = F.pad(x.reshape(1, b, *x.shape[2:]), (2, 2, 2, 2), mode="replicate")
    return F.conv2d(xp, kern, groups=b).reshape_as(x)


def degrade_depth(depth: torch.Tensor, generator: torch.Generator | None, cfg: DepthDegradeCfg) -> torch.Tensor:
    """Return a degraded copy of normalised depth ``depth`` (B, 1, H, W) in [0, 1] (stage-2 visual DR).

    Order: self-occlusion blob, stereo failure of too-close surfaces, contour corruption, reflections, sky
    speckles, Gaussian blur, pixel noise, holes; the result is clamped to [0, 1]. Every effect is drawn
    per image with ``generator`` (on ``depth``'s device), so a fixed seed gives a fixed result.
    """
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    b, _, h, w = depth.shape
    dev = depth.device
    gen = generator
    x = depth.clone()
    img = x[:, 0]

    def invalid_value(shape):
        return (_rand(shape, gen, dev) < cfg.invalid_far_prob).to(x.dtype)

    # self-occlusion: an ellipse entering from the bottom edge (a hand or knee close to the lens)
    occ = _rand(b, gen, dev) < cfg.self_occlusion_prob
    if occ.any():
        lo, hi = cfg.self_occlusion_size_px
        ar = lo + (hi - lo) * _rand(b, gen, dev)
        ac = lo + (hi - lo) * _rand(b, gen, dev)
        cc0 = w * _rand(b, gen, dev)
        rr = torch.arange(h, device=dev).view(1, h, 1).to(x.dtype)
        cc = torch.arange(w, device=dev).view(1, 1, w).to(x.dtype)
        blob = ((rr - (h - 1)) / ar.view(b, 1, 1)) ** 2 + ((cc - cc0.view(b, 1, 1)) / ac.view(b, 1, 1)) ** 2 <= 1.0
        img[blob & occ.view(b, 1, 1)] = 0.0

    # stereo failure for surfaces too close to the camera
    near_n = (cfg.stereo_min_depth - cfg.near) / (cfg.far - cfg.near)
    fail_env = _rand(b, gen, dev) < cfg.stereo_fail_prob
    if fail_env.any():
        fail = fail_env.view(b, 1, 1) & (img < near_n)
        img[:] = torch.where(fail, invalid_value((b, 1, 1)).expand(b, h, w), img)

    # contour corruption: invalid pixels along depth discontinuities
    cont_env = _rand(b, gen, dev) < cfg.contour_prob
    if cont_env.any():
        jump = torch.zeros_like(img, dtype=torch.bool)
        dr = (img[:, 1:, :] - img[:, :-1, :]).abs() > cfg.contour_threshold
        dc = (img[:, :, 1:] - img[:, :, :-1]).abs() > cfg.contour_threshold
        jump[:, 1:, :] |= dr
        jump[:, :-1, :] |= dr
        jump[:, :, 1:] |= dc
        jump[:, :, :-1] |= dc
        cont = cont_env.view(b, 1, 1) & jump & (_rand((b, h, w), gen, dev) < cfg.contour_pixel_prob)
        img[:] = torch.where(cont, invalid_value((b, h, w)), img)

    # reflections: a rectangle with a wrong constant depth
    refl = _rand((b, 1), gen, dev) < cfg.reflection_prob
    if refl.any():
        m = _rect_mask(b, h, w, h * _rand((b, 1), gen, dev), w * _rand((b, 1), gen, dev),
                       1 + 5 * _rand((b, 1), gen, dev), 1 + 8 * _rand((b, 1), gen, dev), refl)
        img[:] = torch.where(m, _rand((b, 1, 1), gen, dev).expand(b, h, w), img)

    # sky artifacts: spurious returns in no-return pixels
    sky_env = _rand(b, gen, dev) < cfg.sky_prob
    if sky_env.any():
        sky = sky_env.view(b, 1, 1) & (img >= 1.0) & (_rand((b, h, w), gen, dev) < cfg.sky_pixel_prob)
        img[:] = torch.where(sky, _rand((b, h, w), gen, dev), img)

    # Gaussian blur
    blur = _rand(b, gen, dev) < cfg.blur_prob
    if blur.any():
        lo, hi = cfg.blur_sigma_px
        sigma = lo + (hi - lo) * _rand(b, gen, dev)
        blurred = _gaussian_blur(x, sigma.to(x.dtype))
        x[:] = torch.where(blur.view(b, 1, 1, 1), blurred, x)

    # pixel noise
    if cfg.noise_std > 0:
        x += cfg.noise_std * torch.randn(x.shape, generator=gen, device=dev, dtype=x.dtype)

    # holes: invalid rectangles
    k = max(int(cfg.max_holes), 1)
    has = _rand((b, 1), gen, dev) < cfg.hole_prob
    if has.any():
        nh = 1 + (_rand((b, 1), gen, dev) * k).long().clamp_max(k - 1)
        active = has & (torch.arange(k, device=dev).view(1, k) < nh)
        lo, hi = cfg.hole_size_px
        m = _rect_mask(b, h, w, h * _rand((b, k), gen, dev), w * _rand((b, k), gen, dev),
                       lo + (hi - lo) * _rand((b, k), gen, dev), lo + (hi - lo) * _rand((b, k), gen, dev), active)
        x[:, 0] = torch.where(m, invalid_value((b, 1, 1)).expand(b, h, w), x[:, 0])
    return x.clamp_(0.0, 1.0)


__all__ = ["DepthCamera", "DepthCameraCfg", "DepthDegradeCfg", "block_max", "cast_ray", "neighbourhood_range", "degrade_depth", "render_depth"]
