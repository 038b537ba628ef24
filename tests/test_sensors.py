"""Heightmap sensors (height scan, depth ray cast) against MuJoCo rays on the hfields baked from the same map."""

from __future__ import annotations

import dataclasses
import importlib

import mujoco
import numpy as np
import pytest
import torch

from taga.common.layout import DEPTH_SHAPE, SCAN_SHAPE
from taga.envs.hfield import add_heightmap_hfields, hit_points, mj_zdepth, terrain_pixels, wall_distance_mask
from taga.envs.sensors import (
    DepthCamera,
    DepthCameraCfg,
    DepthDegradeCfg,
    Heightmap,
    HeightScanCfg,
    degrade_depth,
    height_scan,
)

CELL = 0.05
ORIGIN = (-1.3, -2.2)
K = 2  # hfield samples per cell (add_heightmap_hfields default)


def make_terrain(seed: int = 0) -> np.ndarray:
    """7 m x 5.5 m: three 0.15 m steps along x, a gap with a floor, a box, a patch of random 5x5-cell blocks."""
    rng = np.random.default_rng(seed)
    h = np.zeros((140, 110), np.float32)
    h[30:45] = 0.15
    h[45:60] = 0.30
    h[60:75] = 0.45
    h[80:96, 10:100] = -1.2  # gap, floor 1.2 m down
    h[100:115, 60:80] = 0.5  # box
    h[115:140, :] = np.kron(rng.uniform(0.0, 0.2, (5, 22)), np.ones((5, 5)))
    return np.ascontiguousarray(h, np.float32)


@pytest.fixture(scope="module")
def terrain():
    h = make_terrain()
    spec = mujoco.MjSpec()
    names = add_heightmap_hfields(spec, h, CELL, ORIGIN, tile_cells=48)  # 140 = 48+48+44, 110 = 48+48+14
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return Heightmap(h, CELL, ORIGIN), model, data, names


def ray_down(model, data, xy, z_top=10.0):
    gid = np.zeros(1, np.int32)
    out = np.empty(len(xy))
    for k, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(model, data, np.array([x, y, z_top]), np.array([0.0, 0.0, -1.0]), None, 1, -1, gid)
        out[k] = z_top - dist if dist >= 0 else np.nan
    return out


def random_map_points(hm: Heightmap, n: int, rng) -> np.ndarray:
    x_lo, x_hi, y_lo, y_hi = hm.extent
    return np.stack([rng.uniform(x_lo, x_hi, n), rng.uniform(y_lo, y_hi, n)], axis=-1)


# ---------------------------------------------------------------------------------------------- hfields


def test_hfield_tiles_and_names(terrain):
    _, model, _, names = terrain
    assert names == [f"terrain_{i}_{j}" for i in range(3) for j in range(3)]
    assert model.nhfield == 9 and model.ngeom == 9
    # tile (0, 0): 48 cells * 2 samples + one sample before the map edge + the next tile's first sample
    hf = model.hfield(model.geom("terrain_0_0").dataid[0])
    assert (hf.ncol[0], hf.nrow[0]) == (98, 98)
    hf = model.hfield(model.geom("terrain_2_2").dataid[0])  # last tile: 44 x 14 cells, border sample repeated
    assert (hf.ncol[0], hf.nrow[0]) == (89, 29)


def test_hfield_matches_cell_centres_to_1mm(terrain):
    hm, model, data, _ = terrain
    h = hm.heights
    rng = np.random.default_rng(1)
    ix = rng.integers(1, h.shape[0] - 1, 3000)
    iy = rng.integers(1, h.shape[1] - 1, 3000)
    # keep cells whose 8 neighbours have the same height: the centre is >= 1 cell from any wall
    nb = np.stack([h[ix + a, iy + b] for a in (-1, 0, 1) for b in (-1, 0, 1)])
    keep = np.all(nb == h[ix, iy], axis=0)
    assert keep.sum() > 1000
    xy = hm.cell_centres(ix[keep], iy[keep])
    np.testing.assert_allclose(ray_down(model, data, xy), h[ix[keep], iy[keep]], atol=1e-3)


def test_hfield_exact_beyond_half_sample_spacing_from_walls(terrain):
    """Everywhere farther than c/(2k) from a wall (tile seams and map edges included) the hfield is exact."""
    hm, model, data, _ = terrain
    rng = np.random.default_rng(2)
    xy = random_map_points(hm, 3000, rng)
    near = wall_distance_mask(hm.heights, CELL, ORIGIN, xy, CELL / (2 * K) + 1e-6)
    got = ray_down(model, data, xy)
    np.testing.assert_allclose(got[~near], hm.height_at(xy)[~near], atol=1e-3)
    # near walls the ramp lies between the two cell heights
    assert np.all(np.isfinite(got))
    assert 0.0 < near.mean() < 0.2


def test_hfield_flat_tile_and_validation():
    spec = mujoco.MjSpec()
    add_heightmap_hfields(spec, np.full((10, 6), 0.25, np.float32), 0.1, (0.0, 0.0), tile_cells=4, name_prefix="f")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(ray_down(model, data, [(0.33, 0.21), (0.95, 0.55)]), 0.25, atol=1e-6)
    bad = [
        dict(heights=np.zeros((4, 4), np.float64)),
        dict(heights=np.full((4, 4), np.nan, np.float32)),
        dict(tile_cells=0),
        dict(samples_per_cell=0),
        dict(cell_size=-0.05),
    ]
    for kw in bad:
        args = dict(heights=np.zeros((4, 4), np.float32), cell_size=0.05, origin_xy=(0, 0), tile_cells=2) | kw
        with pytest.raises(ValueError):
            add_heightmap_hfields(mujoco.MjSpec(), **args)


# ---------------------------------------------------------------------------------------------- height scan


def scan_reference(hm: Heightmap, pos, yaw, offsets):
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    wx = pos[:, :1] + c * offsets[None, :, 0] - s * offsets[None, :, 1]
    wy = pos[:, 1:2] + s * offsets[None, :, 0] + c * offsets[None, :, 1]
    return np.stack([wx, wy], -1), hm.height_at(np.stack([wx, wy], -1)) - pos[:, 2:3]


def test_scan_cfg_grid():
    cfg = HeightScanCfg()
    off = cfg.grid_offsets()
    assert off.shape == (441, 2) and off.dtype == np.float32
    g = off.reshape(21, 21, 2)
    assert np.all(np.diff(g[:, :, 0], axis=0) > 0) and np.allclose(np.diff(g[:, :, 0], axis=0), 0.1)  # i: +x
    assert np.all(np.diff(g[:, :, 1], axis=1) > 0) and np.allclose(g[:, :, 1], g[0:1, :, 1])  # j: +y
    np.testing.assert_allclose(g[10, 10], (cfg.scan_center_offset_x, 0.0), atol=1e-6)
    np.testing.assert_allclose(g[0, 0], (cfg.scan_center_offset_x - 1.0, -1.0), atol=1e-6)
    assert cfg.alloc(4).shape == (4,) + SCAN_SHAPE
    with pytest.raises(TypeError):
        HeightScanCfg(21)  # kw_only
    assert all(f.kw_only for f in dataclasses.fields(HeightScanCfg))


def test_scan_analytic_yaw_and_layout():
    """Heights rise with world x: facing +x the scan's z rises along axis 1; facing +y it rises along -axis 2."""
    h = np.ascontiguousarray(np.repeat(np.arange(100, dtype=np.float32)[:, None] * 0.01, 100, axis=1))
    hm = Heightmap(h, 0.1, (-5.0, -5.0))
    cfg = HeightScanCfg(scan_center_offset_x=0.0)
    off = cfg.grid_offsets()
    pos = np.array([[0.02, 0.03, 1.0], [0.02, 0.03, 1.0]], np.float32)
    yaw = np.array([0.0, np.pi / 2], np.float32)
    out = height_scan(hm.heights, hm.cell_size, hm.origin, pos, yaw, off, cfg.alloc(2))
    # world x of point (i, j) facing +x is 0.02 + (i - 10) * 0.1 -> cell 50 + (i - 10): z = 0.5 + 0.01 (i - 10) - 1
    i = np.arange(21)
    np.testing.assert_allclose(out[0, 2], (0.5 + 0.01 * (i - 10) - 1.0)[:, None].repeat(21, 1), atol=1e-6)
    # facing +y: grid +y (axis 2, left) points to world -x
    np.testing.assert_allclose(out[1, 2], (0.5 - 0.01 * (i - 10) - 1.0)[None, :].repeat(21, 0), atol=1e-6)
    np.testing.assert_allclose(out[:, 0], off[:, 0].reshape(21, 21)[None].repeat(2, 0))
    np.testing.assert_allclose(out[:, 1], off[:, 1].reshape(21, 21)[None].repeat(2, 0))


def test_scan_strided_inputs_drift_and_clamping(terrain):
    hm, *_ = terrain
    rng = np.random.default_rng(3)
    b = 8
    qpos = np.zeros((b, 7))  # float64, a strided view like bound qpos[:, :3]
    qpos[:, :2] = random_map_points(hm, b, rng)
    qpos[0, :2] = (-30.0, 40.0)  # far off the map: every point clamps to the corner cell
    qpos[:, 2] = 0.8
    yaw = rng.uniform(-np.pi, np.pi, b)
    cfg = HeightScanCfg()
    off = cfg.grid_offsets()
    out = cfg.alloc(b)
    height_scan(hm.heights, hm.cell_size, hm.origin, qpos[:, :3], yaw, off, out)
    _, ref = scan_reference(hm, qpos[:, :3], yaw, off)
    np.testing.assert_allclose(out[:, 2].reshape(b, -1), ref, atol=1e-6)
    np.testing.assert_allclose(out[0, 2], hm.heights[0, -1] - 0.8, atol=1e-6)
    drift = rng.uniform(-0.05, 0.05, (b, 2)).astype(np.float32)
    height_scan(hm.heights, hm.cell_size, hm.origin, qpos[:, :3], yaw, off, out, drift=drift)
    for e in range(b):
        _, ref_e = scan_reference(hm, qpos[e:e + 1, :3], yaw[e:e + 1], off + drift[e])
        np.testing.assert_allclose(out[e, 2].ravel(), ref_e[0], atol=1e-6)
    np.testing.assert_allclose(out[:, 0].reshape(b, -1), np.broadcast_to(off[:, 0], (b, 441)))  # nominal x, y
    with pytest.raises(ValueError):
        height_scan(hm.heights, hm.cell_size, hm.origin, qpos[:, :3], yaw, off, np.zeros((b, 3, 21, 21)))
    with pytest.raises(ValueError):
        height_scan(hm.heights, hm.cell_size, hm.origin, qpos[:, :3], yaw, off[:100], out)


def test_scan_parallel_kernel_matches_serial(terrain):
    hm, *_ = terrain
    hs = importlib.import_module("taga.envs.sensors.height_scan")
    rng = np.random.default_rng(4)
    b = hs.PARALLEL_MIN_ENVS
    pos = np.concatenate([random_map_points(hm, b, rng), np.full((b, 1), 0.7)], 1).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, b).astype(np.float32)
    cfg = HeightScanCfg()
    out = height_scan(hm.heights, hm.cell_size, hm.origin, pos, yaw, cfg.grid_offsets(), cfg.alloc(b))  # parallel
    out1 = height_scan(hm.heights, hm.cell_size, hm.origin, pos[:7], yaw[:7], cfg.grid_offsets(), cfg.alloc(7))
    np.testing.assert_array_equal(out[:7], out1)


def test_scan_matches_mj_ray(terrain):
    hm, model, data, _ = terrain
    rng = np.random.default_rng(5)
    b = 6
    pos = np.concatenate([random_map_points(hm, b, rng), np.full((b, 1), 0.75)], 1).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, b).astype(np.float32)
    cfg = HeightScanCfg()
    off = cfg.grid_offsets()
    out = height_scan(hm.heights, hm.cell_size, hm.origin, pos, yaw, off, cfg.alloc(b))
    world, _ = scan_reference(hm, pos.astype(np.float64), yaw.astype(np.float64), off.astype(np.float64))
    world = world.reshape(-1, 2)
    x_lo, x_hi, y_lo, y_hi = hm.extent
    inside = (world[:, 0] > x_lo) & (world[:, 0] < x_hi) & (world[:, 1] > y_lo) & (world[:, 1] < y_hi)
    near = wall_distance_mask(hm.heights, CELL, ORIGIN, world, CELL / (2 * K) + 1e-6)
    mj = ray_down(model, data, world) - np.repeat(pos[:, 2], 441)
    mine = out[:, 2].reshape(-1)
    use = inside & ~near
    assert use.mean() > 0.7, f"only {use.mean():.2%} of scan points usable"
    err = np.abs(mine - mj)[use]
    assert np.mean(err <= 0.01) >= 0.99 and err.max() <= 1e-3, err.max()


# ---------------------------------------------------------------------------------------------- depth


def look_at(yaw: float, pitch: float) -> np.ndarray:
    """World-from-camera rotation (columns right, up, back) looking along heading ``yaw``, ``pitch`` below horizon."""
    f = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)])
    r = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    return np.stack([r, np.cross(r, f), -f], axis=1)


def test_depth_flat_ground_straight_down_is_exact():
    hm = Heightmap(np.zeros((200, 200), np.float32), 0.05, (-5.0, -5.0))
    cam = DepthCamera(DepthCameraCfg(), hm)
    heights = np.array([0.2, 0.4, 1.3, 2.9, 3.0, 3.5])
    pos = np.stack([np.full(6, 0.01), np.full(6, -0.02), heights], -1)
    rot = np.repeat(look_at(0.3, np.pi / 2)[None], 6, 0)
    out = cam.render(pos, rot, cam.alloc(6))
    assert out.shape == (6,) + DEPTH_SHAPE and out.dtype == np.float32
    expected = (np.clip(heights, 0.4, 3.0) - 0.4) / 2.6  # z-depth == height for every pixel, not the range
    np.testing.assert_allclose(out[:, 0], np.broadcast_to(expected[:, None, None], (6, 36, 64)), atol=1e-6)
    metric = cam.render(pos, rot, metric=True)
    np.testing.assert_allclose(metric[:4, 0], np.broadcast_to(heights[:4, None, None], (4, 36, 64)), atol=1e-6)
    assert np.all(np.isinf(metric[5]))  # 3.5 m: no hit within far
    np.testing.assert_allclose(cam.cfg.normalize(metric), out, atol=1e-6)


def test_depth_wall_ahead_is_exact():
    """A tall wall 1.3 m ahead of a level camera: every pixel reads z-depth 1.3 (walls, not only tops)."""
    h = np.full((200, 100), -10.0, np.float32)
    h[126:, :] = 5.0  # wall face at x = -5 + 126 * 0.05 = 1.3
    hm = Heightmap(h, 0.05, (-5.0, -2.5))
    cam = DepthCamera(DepthCameraCfg(), hm)
    out = cam.render(np.array([[0.0, 0.0, 0.0]]), look_at(0.0, 0.0)[None], metric=True)
    np.testing.assert_allclose(out, 1.3, atol=1e-6)


def test_depth_outside_map_reads_border_cells():
    h = np.zeros((40, 40), np.float32)
    h[0, :] = 0.3  # low-x border row
    hm = Heightmap(h, 0.05, (0.0, 0.0))
    cam = DepthCamera(DepthCameraCfg(), hm)
    out = cam.render(np.array([[-2.0, 1.0, 1.3], [1.0, 1.0, 1.3]]), np.repeat(look_at(0.0, np.pi / 2)[None], 2, 0), metric=True)
    np.testing.assert_allclose(out[0], 1.0, atol=1e-6)  # off the map (x < 0): the border cell's 0.3 m
    np.testing.assert_allclose(out[1], 1.3, atol=1e-6)


def test_depth_image_orientation_with_mujoco_camera():
    """Pass MuJoCo's cam_xpos / cam_xmat: row 0 is the top of the image, column 0 its left."""
    h = np.zeros((200, 200), np.float32)
    h[120:140, 100:130] = 1.0  # a box ahead (+x) and to the left (+y) of a camera at the origin facing +x
    hm = Heightmap(h, 0.05, (-5.0, -5.0))
    # right = -y, up tilted forward: the camera looks along +x, pitched down
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><camera name="c" pos="0 0 1.2" xyaxes="0 -1 0 0.6 0 0.8"/></worldbody></mujoco>')
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pos, rot = data.cam_xpos.copy(), data.cam_xmat.reshape(-1, 3, 3).copy()
    img = DepthCamera(DepthCameraCfg(), hm).render(pos, rot, metric=True)[0, 0]
    flat = DepthCamera(DepthCameraCfg(), Heightmap(np.zeros_like(h), 0.05, (-5.0, -5.0))).render(pos, rot, metric=True)[0, 0]
    col = flat[:, 5]
    assert np.isinf(col[0]) and np.isfinite(col[-1])  # top rows look far (past 3 m), bottom rows near
    assert np.all(np.diff(col[np.isfinite(col)]) < 0)
    np.testing.assert_allclose(flat, flat[:, ::-1], atol=1e-5)  # pixel grid symmetric about the optical axis
    box = img < flat - 1e-3
    assert box.sum() > 20 and box[:, :32].sum() > 10 * box[:, 32:].sum()  # the box is on the image's left


def depth_agreement(hm, model, cfg, pos, rot, metric, k):
    """Compare z-depth with mj_multiRay on ``model``: (terrain pixels, of them within 2 cm, tops >= c/(2k) from
    walls, of them within 2 cm). Terrain pixels: either cast hits inside the map within ``far``; depths are
    compared clipped to [near, far], as the policy sees them."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mj = mj_zdepth(model, data, cfg, pos, rot)
    counted = terrain_pixels(hm.extent, cfg, pos, rot, mj, metric)
    ok = np.abs(np.clip(mj, cfg.near, cfg.far) - np.clip(metric, cfg.near, cfg.far)) <= 0.02
    hit = hit_points(cfg, pos, rot, metric)
    top = np.abs(hit[..., 2] - hm.height_at(hit[..., :2])) < 1e-4
    top &= ~wall_distance_mask(hm.heights, hm.cell_size, hm.origin, hit[..., :2], hm.cell_size / (2 * k) + 1e-6)
    return np.array([counted.sum(), (counted & ok).sum(), (counted & top).sum(), (counted & top & ok).sum()])


def test_depth_matches_mj_multiray(terrain):
    """The env's camera (cast against the hfield surface) agrees with mj_multiRay on virtually every pixel.

    The cell cast (surface_samples_per_cell=0) is exact for the ideal map with vertical walls; the hfield
    turns each wall into a ramp of width c / k, displacing the wall faces (23 % of pixels over this terrain)
    by up to c / (2k): that cast agrees on tops, not on all walls. docs/sensors.md has the figures.
    """
    hm, model, _, _ = terrain
    cfg = DepthCameraCfg()
    rng = np.random.default_rng(6)
    b = 5
    pos = np.stack([rng.uniform(-1.0, 1.5, b), rng.uniform(-1.2, 1.5, b), np.zeros(b)], -1)
    pos[:, 2] = hm.height_at(pos[:, :2]) + rng.uniform(1.0, 1.4, b)
    rot = np.stack([look_at(rng.uniform(-0.6, 0.6), rng.uniform(0.6, 1.0)) for _ in range(b)])
    pos[-1] = (4.5, 0.5, 1.4)
    rot[-1] = look_at(np.pi + 0.2, 0.7)  # from the block patch back over the box and the gap
    hf_cam = DepthCamera(DepthCameraCfg(surface_samples_per_cell=K), hm)
    metric = hf_cam.render(pos.astype(np.float32), rot.astype(np.float32), metric=True)[:, 0].reshape(b, -1)
    total, agree, tops, tops_agree = depth_agreement(hm, model, cfg, pos, rot, metric, K)
    assert total > 0.8 * b * 36 * 64 and tops > 0.5 * total
    assert agree / total >= 0.999, f"hfield cast: {agree / total:.4f} of {total} terrain pixels within 2 cm"
    cells = DepthCamera(cfg, hm).render(pos.astype(np.float32), rot.astype(np.float32), metric=True)[:, 0].reshape(b, -1)
    total, agree, tops, tops_agree = depth_agreement(hm, model, cfg, pos, rot, cells, K)
    assert tops_agree / tops >= 0.999, f"cell cast, tops: {tops_agree / tops:.4f} of {tops} within 2 cm"
    assert 0.9 <= agree / total < 0.99, f"cell cast, all: {agree / total:.4f} (walls are ramps in the hfield)"


@pytest.mark.parametrize("k", [1, 3])
def test_depth_hfield_cast_is_exact_for_any_sampling(k):
    """Against mj_multiRay on hfields with 1 and 3 samples per cell (MuJoCo's triangle split included):
    z-depth equal to 1 mm on >= 99.9 % of the terrain pixels, and no pixel off by more than 2 cm."""
    h = make_terrain(1)[20:120, 40:110].copy()
    origin = (-0.7, 0.3)
    spec = mujoco.MjSpec()
    add_heightmap_hfields(spec, h, CELL, origin, tile_cells=40, samples_per_cell=k)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hm = Heightmap(h, CELL, origin)
    cfg = DepthCameraCfg(surface_samples_per_cell=k)
    rng = np.random.default_rng(k)
    b = 4
    pos = np.stack([rng.uniform(0.0, 3.0, b), rng.uniform(0.8, 3.0, b), np.zeros(b)], -1)
    pos[:, 2] = hm.height_at(pos[:, :2]) + rng.uniform(0.8, 1.4, b)
    rot = np.stack([look_at(rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 1.1)) for _ in range(b)])
    metric = DepthCamera(cfg, hm).render(pos, rot, metric=True)[:, 0].reshape(b, -1)
    mj = mj_zdepth(model, data, cfg, pos, rot)
    inside = terrain_pixels(hm.extent, cfg, pos, rot, mj)
    err = np.abs(np.clip(mj, 0, cfg.far) - np.clip(metric, 0, cfg.far))[inside]
    n = inside.sum()
    close = (err <= 1e-3).sum()
    assert err.max() <= 0.02, f"k={k}: worst pixel off by {err.max():.4f} m"
    assert n > 0.5 * b * 36 * 64
    assert close / n >= 0.999, f"k={k}: {close / n:.4f} of {n} pixels within 1 mm"


@pytest.mark.parametrize("k", [0, 2])
def test_depth_serial_kernel_matches_parallel(terrain, k):
    """Small batches render on the calling thread: bit-identical to the multi-threaded kernel."""
    from taga.envs.sensors import depth as depth_mod

    hm, *_ = terrain
    cam = DepthCamera(DepthCameraCfg(surface_samples_per_cell=k), hm)
    rng = np.random.default_rng(11)
    b = depth_mod.PARALLEL_MIN_ENVS + 3
    pos = np.stack([rng.uniform(-1.0, 4.0, b), rng.uniform(-2.0, 3.0, b), rng.uniform(0.9, 1.5, b)], -1)
    rot = np.stack([look_at(rng.uniform(-np.pi, np.pi), rng.uniform(0.4, 1.0)) for _ in range(b)])
    together = cam.render(pos, rot, metric=True)
    one_by_one = np.concatenate([cam.render(pos[i:i + 1], rot[i:i + 1], metric=True) for i in range(b)])
    np.testing.assert_array_equal(together, one_by_one)
    assert np.isfinite(together).mean() > 0.5


def test_depth_out_buffer_views_and_errors():
    hm = Heightmap(np.zeros((50, 50), np.float32), 0.05, (-1.25, -1.25))
    cam = DepthCamera(DepthCameraCfg(), hm)
    buf = torch.zeros((3,) + DEPTH_SHAPE)
    pos = np.array([[0.0, 0.0, 1.0]] * 3, np.float32)
    rot = np.repeat(look_at(0.0, np.pi / 2)[None], 3, 0).astype(np.float32)
    cam.render(pos, rot, buf.numpy())  # writes through the numpy view of the tensor
    assert torch.allclose(buf, torch.full_like(buf, 0.6 / 2.6))
    with pytest.raises(ValueError):
        cam.render(pos, rot, np.zeros((3, 1, 36, 64)))  # float64
    with pytest.raises(ValueError):
        cam.render(pos, rot[:2], buf.numpy())
    with pytest.raises(ValueError):
        DepthCameraCfg(near=3.0, far=0.4)


def test_threading_layer_is_workqueue():
    import numba

    assert numba.config.THREADING_LAYER == "workqueue"


# ---------------------------------------------------------------------------------------------- degradation


def _frames(b=16):
    hm = Heightmap(make_terrain(), CELL, ORIGIN)
    cam = DepthCamera(DepthCameraCfg(), hm)
    rng = np.random.default_rng(7)
    pos = np.stack([rng.uniform(-1.0, 1.5, b), rng.uniform(-1.2, 1.5, b), np.full(b, 1.2)], -1).astype(np.float32)
    rot = np.stack([look_at(rng.uniform(-0.6, 0.6), 0.8) for _ in range(b)]).astype(np.float32)
    return torch.from_numpy(cam.render(pos, rot))


def test_degrade_depth_identity_deterministic_and_range():
    x = _frames()
    off = DepthDegradeCfg(blur_prob=0, noise_std=0, hole_prob=0, stereo_fail_prob=0, contour_prob=0,
                          reflection_prob=0, sky_prob=0, self_occlusion_prob=0)
    assert torch.equal(degrade_depth(x, torch.Generator().manual_seed(0), off), x)
    cfg = DepthDegradeCfg()
    a = degrade_depth(x, torch.Generator().manual_seed(1), cfg)
    b = degrade_depth(x, torch.Generator().manual_seed(1), cfg)
    c = degrade_depth(x, torch.Generator().manual_seed(2), cfg)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.shape == x.shape and a.min() >= 0 and a.max() <= 1
    assert torch.equal(x, _frames())  # input untouched


def test_degrade_depth_components():
    x = _frames(8)
    none = dict(blur_prob=0, noise_std=0, hole_prob=0, stereo_fail_prob=0, contour_prob=0, reflection_prob=0,
                sky_prob=0, self_occlusion_prob=0)
    g = torch.Generator().manual_seed(3)
    # stereo failure: every pixel nearer than stereo_min_depth becomes invalid (0 or 1), the rest untouched
    y = degrade_depth(x, g, DepthDegradeCfg(**(none | dict(stereo_fail_prob=1.0, stereo_min_depth=1.2))))
    near = x < (1.2 - 0.4) / 2.6
    assert near.any() and torch.all((y[near] == 0) | (y[near] == 1)) and torch.equal(y[~near], x[~near])
    # self-occlusion: a blob touching the bottom edge reads 0
    y = degrade_depth(x, g, DepthDegradeCfg(**(none | dict(self_occlusion_prob=1.0))))
    assert torch.all((y[:, 0, -1] == 0).any(dim=1)) and torch.all((y == 0).sum(dim=(1, 2, 3)) >= 3)
    # contour corruption only touches pixels next to depth jumps
    y = degrade_depth(x, g, DepthDegradeCfg(**(none | dict(contour_prob=1.0, contour_pixel_prob=1.0))))
    changed = y != x
    assert changed.any()
    img = x[:, 0]
    jump = torch.zeros_like(img, dtype=torch.bool)
    jump[:, 1:] |= (img[:, 1:] - img[:, :-1]).abs() > 0.04
    jump[:, :-1] |= (img[:, 1:] - img[:, :-1]).abs() > 0.04
    jump[:, :, 1:] |= (img[:, :, 1:] - img[:, :, :-1]).abs() > 0.04
    jump[:, :, :-1] |= (img[:, :, 1:] - img[:, :, :-1]).abs() > 0.04
    assert not (changed[:, 0] & ~jump).any()
    # blur keeps a constant image constant and smooths a step
    flat = torch.full((2, 1, 36, 64), 0.5)
    y = degrade_depth(flat, g, DepthDegradeCfg(**(none | dict(blur_prob=1.0))))
    assert torch.allclose(y, flat, atol=1e-6)
    step = torch.zeros(2, 1, 36, 64)
    step[..., 32:] = 1.0
    y = degrade_depth(step, g, DepthDegradeCfg(**(none | dict(blur_prob=1.0, blur_sigma_px=(1.0, 1.0)))))
    assert 0 < y[0, 0, 10, 31] < 0.5 < y[0, 0, 10, 32] < 1
    # holes: rectangles of invalid pixels
    y = degrade_depth(x, g, DepthDegradeCfg(**(none | dict(hole_prob=1.0))))
    assert torch.all((y != x).sum(dim=(1, 2, 3)) > 0)
