"""The torch state pass (taga.envs.state_torch) against the numba kernel it mirrors (taga.envs.state_kernel).

Both run on copies of the same MuJoCo arrays, finite-difference history and carried support; every output
field, the in-place history and the support must agree to float32 rounding (the torch pass is written to agree
bit for bit). The inputs are made to exercise every branch: real stepped states (contacts, velocities), reset
envs (acceleration-stage sensors masked), a history from before the last step (so advancing it moves it),
synthetic non-foot contact forces, a foot with its contact zeroed (support held) and pits dug under feet
(support from a neighbouring cell, not the one under the site).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from taga.envs.g1_env import G1TagaEnv
from taga.envs.state_kernel import (GRAVITY, SUPPORT_REACH, SUPPORT_TOLERANCE, StateBuffers, _height, derive_state,
                                    foot_support)
from taga.envs.state_torch import TorchStateIndex, derive_state_torch, foot_support_torch, height_at
from taga.tasks import get_task

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA"))]
ATOL, RTOL = 1e-5, 1e-6
"""Allowed difference (float32 rounding); measured on the CPU: 0 in every field."""


def _run_both(env, arrays, hist, support, reset_mask, advance, heights, device):
    """Kernel on numpy copies and torch pass on tensor copies; asserts agreement, returns the kernel's outputs."""
    hm, ix, B = env.terrain.heightmap, env._state_ix, env.num_envs
    args = (hm.cell_size, hm.origin, env.cfg.terminations.foot_contact_force, env.dt)
    n_hist = [h.copy() for h in hist]
    out = StateBuffers(B, arrays[3].shape[1], env.n_nonfoot, env.n_illegal)
    out.support[:] = support
    derive_state(tuple(a.copy() for a in arrays), reset_mask, ix, heights, *args, advance, n_hist, out)

    dev = torch.device(device)
    t_hist = tuple(torch.from_numpy(h.copy()).to(dev) for h in hist)
    t_support = torch.from_numpy(support.copy()).to(dev)
    got = derive_state_torch(tuple(torch.from_numpy(a.copy()).to(dev) for a in arrays), torch.from_numpy(reset_mask).to(dev),
                             ix, torch.from_numpy(heights).to(dev), *args, advance, t_hist, t_support)
    assert set(got) == set(out.fields)
    diffs = {}
    for name, shape in out.fields.items():
        want = torch.from_numpy(np.array(getattr(out, name)))
        g = got[name]
        assert g.shape == (B, *shape) and g.dtype == torch.float32 and g.device.type == dev.type, name
        torch.testing.assert_close(g.cpu(), want, rtol=RTOL, atol=ATOL, msg=lambda m, n=name: f"{n}: {m}")
        diffs[name] = float((g.cpu() - want).abs().max()) if want.numel() else 0.0
    for k, (th, nh) in enumerate(zip(t_hist, n_hist)):
        torch.testing.assert_close(th.cpu(), torch.from_numpy(nh), rtol=RTOL, atol=ATOL,
                                   msg=lambda m, k=k: f"hist[{k}]: {m}")
        diffs[f"hist[{k}]"] = float((th.cpu() - torch.from_numpy(nh)).abs().max())
    torch.testing.assert_close(t_support.cpu(), torch.from_numpy(out.support.copy()), rtol=0, atol=ATOL)
    assert got["support"].data_ptr() != t_support.data_ptr()  # a new tensor, not the carried one
    return out, n_hist, diffs


def _dig_pits(heights, hm, pos_xy):
    """A copy of ``heights`` with the cells under the (n, 2) points lowered by 0.5 m."""
    h = heights.copy()
    nx, ny = h.shape
    for x, y in pos_xy:
        i = min(max(int(np.floor((np.float32(x) - np.float32(hm.origin[0])) / np.float32(hm.cell_size))), 0), nx - 1)
        j = min(max(int(np.floor((np.float32(y) - np.float32(hm.origin[1])) / np.float32(hm.cell_size))), 0), ny - 1)
        h[i, j] -= 0.5
    return h


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("kind", ["flat", "grid"])
def test_torch_state_equals_the_kernel(kind, device):
    task = get_task("g1_mlp")
    task.env.terrain.kind = kind
    task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 6
    B = 5
    env = G1TagaEnv(task.env, num_envs=B, seed=0)
    hm, ix = env.terrain.heightmap, env._state_ix
    gen = torch.Generator().manual_seed(0)
    rng = np.random.default_rng(0)
    seen = dict(contact=0, no_contact=0, reset_masked=0, moved=0, held=0, updated=0, pit=0, nonfoot=0, compared=0)
    worst: dict[str, float] = {}
    try:
        for step in range(12):
            hist_pre = [h.copy() for h in env._hist]  # the history before this step: advancing it moves it
            env.step(torch.randn(B, 29, generator=gen) * 1.5)
            if step not in (5, 11):
                continue
            real = tuple(np.array(a, copy=True) for a in (env.np_qpos, env.np_qvel, env.np_sensor, env.np_xpos,
                                                          env.np_xquat, env.np_site_xpos, env.np_force))
            support0 = rng.uniform(-1.0, 1.0, B).astype(np.float32)  # distinct from any foot_support: held is visible
            for synthetic in (False, True):
                arrays, heights = real, hm.heights
                if synthetic:
                    sens = real[2].copy()
                    sens[:, ix.nonfoot.reshape(-1)] = rng.normal(0.0, 50.0, (B, ix.nonfoot.size))
                    sens[4, ix.foot_force.reshape(-1)] = 0.0  # env 4: no foot in contact, its support is held
                    arrays = (real[0], real[1], sens, *real[3:])
                    heights = _dig_pits(hm.heights, hm, real[5][[0, 0, 2, 2], ix.foot_sites[[0, 1, 0, 1]], :2])
                for advance in (True, False):
                    for resets in ((), (1, 3)):
                        reset_mask = np.zeros(B, np.bool_)
                        reset_mask[list(resets)] = True
                        out, n_hist, diffs = _run_both(env, arrays, hist_pre, support0, reset_mask, advance, heights, device)
                        for k, v in diffs.items():
                            worst[k] = max(worst.get(k, 0.0), v)
                        seen["compared"] += 1
                        # the inputs exercised what they were meant to
                        live = ~reset_mask
                        seen["contact"] += int(out.contact[live].sum())
                        seen["no_contact"] += int((out.contact[live] == 0).all(axis=1).sum())
                        if resets:
                            masked = arrays[2][reset_mask][:, ix.acc_mask]
                            assert np.abs(masked).max() > 0  # there was something to mask
                            assert np.all(out.foot_force[reset_mask] == 0)
                            np.testing.assert_array_equal(out.hip_acc[reset_mask], np.float32(GRAVITY))
                            seen["reset_masked"] += 1
                        if advance:
                            assert not np.array_equal(n_hist[0], hist_pre[0]) and out.link_acc.max() > 0
                            seen["moved"] += 1
                        upd = reset_mask | (out.contact > 0.5).any(axis=1)
                        np.testing.assert_array_equal(out.support[~upd], support0[~upd])
                        seen["held"] += int((~upd).sum())
                        seen["updated"] += int((out.support[upd] != support0[upd]).sum())
                        if synthetic:
                            assert np.abs(out.nonfoot_force).max() > 0 and out.illegal_force.max() > 0
                            seen["nonfoot"] += 1
                            cell, ox, oy = np.float32(hm.cell_size), np.float32(hm.origin[0]), np.float32(hm.origin[1])
                            reach = max(int(round(SUPPORT_REACH / hm.cell_size)), 0)
                            for b in (0, 2):
                                for f in range(2):
                                    if out.contact[b, f] > 0.5 or reset_mask[b]:
                                        x, y, z = out.foot_pos[b, f]
                                        fs = foot_support(heights, cell, ox, oy, x, y, z, reach, SUPPORT_TOLERANCE)
                                        seen["pit"] += int(fs != _height(heights, cell, ox, oy, x, y))
    finally:
        env.close()
    print(f"\n{kind}/{device} max |torch - kernel| per field:", {k: f"{v:.3g}" for k, v in worst.items()})
    assert seen["compared"] == 16
    assert seen["contact"] > 0 and seen["no_contact"] > 0 and seen["held"] > 0 and seen["updated"] > 0, seen
    assert seen["pit"] > 0 and seen["reset_masked"] == 8 and seen["moved"] == 8 and seen["nonfoot"] == 8, seen


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("cell", [0.05, 0.03, 0.3])
def test_foot_support_and_height_match_the_kernel(cell, device):
    """The vectorised look-ups against the kernel's on random points, in and around the map, cell edges included."""
    rng = np.random.default_rng(1)
    nx, ny = 17, 23
    heights = rng.uniform(-0.4, 0.4, (nx, ny)).astype(np.float32)
    heights[rng.random((nx, ny)) < 0.15] -= 1.0  # pits
    ox, oy = -0.37, 0.21
    c32, ox32, oy32 = np.float32(cell), np.float32(ox), np.float32(oy)
    reach = max(int(round(SUPPORT_REACH / cell)), 0)
    n = 3000
    x = (ox + rng.uniform(-4, nx + 4, n) * cell).astype(np.float32)
    y = (oy + rng.uniform(-4, ny + 4, n) * cell).astype(np.float32)
    edges = rng.random(n) < 0.2  # exactly on cell boundaries
    x[edges] = (ox + rng.integers(-2, nx + 2, edges.sum()) * cell).astype(np.float32)
    y[edges] = (oy + rng.integers(-2, ny + 2, edges.sum()) * cell).astype(np.float32)
    under = np.array([_height(heights, c32, ox32, oy32, a, b) for a, b in zip(x, y)], np.float32)
    z = (under + rng.uniform(-0.5, 0.3, n)).astype(np.float32)
    z[:100] -= 3.0  # soles sunk below every cell: the fallback to the cell under the site
    want = np.array([foot_support(heights, c32, ox32, oy32, a, b, cz, reach, SUPPORT_TOLERANCE)
                     for a, b, cz in zip(x, y, z)], np.float32)

    dev = torch.device(device)
    T = lambda a: torch.from_numpy(np.asarray(a, np.float32)).to(dev)  # noqa: E731
    one = lambda v: torch.tensor([np.float32(v)], device=dev)  # noqa: E731
    ht = T(heights)
    got_under = height_at(ht, one(cell), one(ox), one(oy), T(x), T(y)).cpu().numpy()
    got = foot_support_torch(ht, one(cell), one(ox), one(oy), T(x).view(-1, 2), T(y).view(-1, 2), T(z).view(-1, 2), reach,
                             one(SUPPORT_TOLERANCE)).cpu().numpy().reshape(-1)
    np.testing.assert_array_equal(got_under, under)
    np.testing.assert_array_equal(got, want)
    # the cases that matter occurred: a neighbour cell chosen (reach 0 at 30 cm cells: always the site's), the
    # fallback, points off the map
    assert (want != under).sum() > 50 if reach > 0 else np.array_equal(want, under)
    fallback = z + np.float32(SUPPORT_TOLERANCE) < heights.min()
    assert (want == under).sum() > 50 and fallback.sum() > 0 and np.all(want[fallback] == under[fallback])
    assert ((x < ox) | (x >= ox + nx * cell) | (y < oy) | (y >= oy + ny * cell)).sum() > 100


def test_index_is_converted_once():
    task = get_task("g1_mlp")
    env = G1TagaEnv(task.env, num_envs=1, seed=0)
    try:
        a = TorchStateIndex.from_index(env._state_ix, "cpu")
        assert TorchStateIndex.from_index(env._state_ix, torch.device("cpu")) is a
        assert a.acc_mask.dtype == torch.bool and a.foot_force.shape == (2, 3) and a.qpos_j.dtype == torch.int64
    finally:
        env.close()
