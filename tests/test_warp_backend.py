"""The physics interface (taga/envs/physics.py) and the warp / torch sensor kernels against the numba ones.

* the C backend adapter steps the env's own state rows bit for bit as the env's batch does;
* the warp depth kernel (taga/envs/sensors/warp_depth.py) on warp's CPU device equals the numba depth image
  to float32 rounding, on camera poses of robots spawned on the training grid and tilted / turned copies, for
  the hfield surface the env uses and for the ideal cells;
* the torch height scan (taga/envs/sensors/torch_scan.py) equals the numba scan, hfield and cells, with drift;
* the MuJoCo Warp backend on warp's CPU device agrees with the C backend for a policy step from the same
  states (float32 vs float64 and a different solver implementation: tolerances below), and without CUDA an
  implicit device choice raises a clear error;
* G1TagaEnv steps through the Warp backend (sim="warp"): its first observations equal the C env's, its steps
  stay near them, its resume is exact, stage 2 is refused, and train.py --sim warp runs an iteration.

Tests needing warp skip without it (CI installs the warp extra, so they run there). Warp compiles kernels into ``~/.cache/taga/warp``:
the first run of this file compiles mujoco_warp for the CPU (measured about 45 s on 2 cores; about 3 s for the
depth kernels), later runs load them from the cache.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest
import torch

from taga.envs.g1_env import G1TagaEnv
from taga.envs.physics import CBatchBackend, make_backend, warp_available
from taga.envs.sensors.depth import DepthCamera, DepthCameraCfg
from taga.envs.sensors.height_scan import HeightScanCfg, height_scan
from taga.envs.sensors.torch_scan import TorchHeightScan
from taga.tasks import get_task

HAVE_WARP, WHY = warp_available()
needs_warp = pytest.mark.skipif(not HAVE_WARP, reason=f"warp not installed: {WHY}")


def _init_warp():
    import warp as wp

    wp.config.kernel_cache_dir = os.path.join(os.path.expanduser("~"), ".cache", "taga", "warp")
    wp.config.quiet = True
    wp.init()
    return wp


@pytest.fixture(scope="module")
def env():
    task = get_task("g1_taga", stage=1)
    task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 6
    e = G1TagaEnv(task.env, 6, seed=3)
    yield e
    e.close()


def _poses(env):
    """The spawned robots' camera poses plus turned and pitched copies of them (world-from-camera)."""
    pos = env.np_cam_pos[:, 0].astype(np.float64)
    rot = env.np_cam_mat[:, 0].reshape(-1, 3, 3).astype(np.float64)
    g = np.random.default_rng(0)
    out_p, out_r = [pos], [rot]
    for _ in range(2):
        yaw, pitch = g.uniform(-np.pi, np.pi, len(pos)), g.uniform(-0.4, 0.4, len(pos))
        cz, sz, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        rz = np.stack([np.stack([cz, -sz, 0 * cz], -1), np.stack([sz, cz, 0 * cz], -1),
                       np.stack([0 * cz, 0 * cz, 1 + 0 * cz], -1)], 1)
        rx = np.stack([np.stack([1 + 0 * cp, 0 * cp, 0 * cp], -1), np.stack([0 * cp, cp, -sp], -1),
                       np.stack([0 * cp, sp, cp], -1)], 1)
        out_r.append(rz @ rot @ rx)
        out_p.append(pos + g.normal(0, [0.3, 0.3, 0.1], pos.shape))
    # looking straight down from 0.3 m above the local terrain: everything nearer than `near` (clipped to 0)
    low = pos.copy()
    low[:, 2] = env.terrain.heightmap.height_at(low[:, :2]) + 0.3
    out_p.append(low)
    out_r.append(np.broadcast_to(np.eye(3), rot.shape))
    return np.concatenate(out_p), np.concatenate(out_r)


def test_c_backend_steps_the_env_rows_bit_for_bit(env):
    """The adapter, started from the env's state rows, reproduces the env's own batch step exactly."""
    dec = env.cfg.decimation
    c = CBatchBackend(env.model, env.num_envs, dec, nthread=1)
    c.batch.state[...] = env.batch.state
    c.batch.forward(None, stage=mujoco.mjtStage.mjSTAGE_VEL)  # where the env's reset left its rows
    ctrl = env.np_ctrl.copy() + 0.05
    env.np_ctrl[:] = ctrl
    env.batch.step(nstep=dec, stage=mujoco.mjtStage.mjSTAGE_VEL)
    c.step(ctrl)
    for name in ("qpos", "qvel", "sensordata", "xpos", "xquat", "site_xpos", "cam_xpos", "actuator_force"):
        assert np.array_equal(c.array(name), env.batch.bind(name)), name
    assert not np.array_equal(c.array("qpos"), env.np_qpos * 0)  # the comparison saw a moved state
    with pytest.raises(ValueError, match="qpos must be"):
        c.reset([0, 1], np.zeros((1, env.model.nq)), np.zeros((2, env.model.nv)), np.zeros((2, env.model.nu)))
    with pytest.raises(ValueError, match="unknown physics backend"):
        make_backend("gpu", env.model, 1, 1)


@needs_warp
@pytest.mark.parametrize("k", [2, 0], ids=["hfield", "cells"])
def test_warp_depth_equals_numba(env, k):
    _init_warp()
    from taga.envs.sensors.warp_depth import WarpDepthCamera

    cfg = DepthCameraCfg(surface_samples_per_cell=k)
    hm = env.terrain.heightmap
    pos, rot = _poses(env)
    ref = DepthCamera(cfg, hm).render(pos, rot, parallel=False)
    cam = WarpDepthCamera(cfg, hm, device="cpu")
    got = cam.render(pos, rot).numpy()
    assert got.shape == ref.shape == (len(pos), 1, cfg.height, cfg.width)
    hit = ref < 1.0
    assert hit.mean() > 0.3 and ref[hit].std() > 0.05  # frames see terrain at many depths, clipped near and far
    assert (ref == 0.0).sum() > 1000  # the low downward cameras see the ground nearer than `near`
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-7)
    ref_m = DepthCamera(cfg, hm).render(pos, rot, metric=True, parallel=False)
    got_m = cam.render(pos, rot, metric=True).numpy()
    assert np.array_equal(np.isfinite(got_m), np.isfinite(ref_m))
    fin = np.isfinite(ref_m)
    np.testing.assert_allclose(got_m[fin], ref_m[fin], rtol=1e-6, atol=0)


@pytest.mark.parametrize("k", [2, 0], ids=["hfield", "cells"])
def test_torch_height_scan_equals_numba(env, k):
    hm = env.terrain.heightmap
    cfg = HeightScanCfg()
    off = cfg.grid_offsets()
    pos, _ = _poses(env)
    pos[:, 2] -= 0.5  # pelvis height-ish
    g = np.random.default_rng(1)
    yaw = g.uniform(-np.pi, np.pi, len(pos))
    drift = g.normal(0, 0.03, (len(pos), 2)).astype(np.float32)
    scan = TorchHeightScan(hm.heights, hm.cell_size, hm.origin, off, samples_per_cell=k)
    for d in (None, drift):
        ref = height_scan(hm.heights, hm.cell_size, hm.origin, pos, yaw, off, cfg.alloc(len(pos)), drift=d,
                          parallel=False, samples_per_cell=k)
        got = scan(torch.from_numpy(pos), torch.from_numpy(yaw), None if d is None else torch.from_numpy(d)).numpy()
        assert ref[:, 2].std() > 0.05  # the scans cross terrain features
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def sphere_env():
    """The env fixture's terrain and robots with the URDF's sole spheres (G1RobotCfg.sole_capsules off)."""
    task = get_task("g1_taga", stage=1)
    task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 6
    task.env.robot.sole_capsules = False
    e = G1TagaEnv(task.env, 6, seed=3)
    yield e
    e.close()


BACKEND_BOUNDS = {
    "spheres": ({"qpos": 0.1, "qvel": 6.0, "xpos": 4e-3, "foot": 60.0}, {"qpos": 1e-2, "qvel": 0.5, "xpos": 1e-3, "foot": 25.0}),
    "capsules": ({"qpos": 0.1, "qvel": 8.0, "xpos": 8e-3, "foot": 400.0}, {"qpos": 5e-2, "qvel": 4.0, "xpos": 5e-3, "foot": 350.0}),
}
"""(worst, typical) bounds per sole model (test_warp_backend_agrees_with_c_backend's docstring)."""


@needs_warp
@pytest.mark.parametrize("soles", ["spheres", "capsules"])
def test_warp_backend_agrees_with_c_backend(request, soles):
    """From the same states (qpos, qvel, ctrl, warm start copied each step), a policy step (decimation
    substeps) of mujoco_warp on warp's CPU device lands near C MuJoCo's, over 8 steps of standing robots.

    Measured on these 6 envs with the URDF's sole spheres (per-env maxima over the 8 steps): bodies 0.07-1.1 mm
    apart, joint angles 1.0e-3-2.9e-2 rad, velocities 0.06-1.9 rad/s, foot contact forces 2.5-24 N of ~200 N. The
    outlier is an env whose foot rests on an hfield step edge: there C MuJoCo makes three sphere-hfield contacts
    where mujoco_warp makes one (different contact sets at hfield walls; float32 and a different solver build do
    the rest). With the sole capsules (G1RobotCfg.sole_capsules, the default) the two pipelines part much further:
    bodies 1.9-3.6 mm, joint angles 1.6e-2-4.1e-2 rad, velocities 1.2-3.3 rad/s, foot contact forces 154-209 N,
    i.e. the feet's loads are distributed differently (mujoco_warp collides capsules with hfields as general
    convex pairs); a known gap of ``--sim warp`` with the capsule soles (docs/results.md 2p). Bounds: every env
    within a few times the worst measured, the median env within a few times the typical one (for the capsules,
    about 1.5-2x)."""
    env = request.getfixturevalue("sphere_env" if soles == "spheres" else "env")
    worst, typical = BACKEND_BOUNDS[soles]
    _init_warp()
    from taga.envs.physics import WarpBackend

    n, dec, m = env.num_envs, env.cfg.decimation, env.model
    c = CBatchBackend(m, n, dec, nthread=1)
    w = WarpBackend(m, n, dec, device="cpu")
    ids = np.arange(n)
    ctrl = env.np_ctrl.copy()
    qpos0 = env.np_qpos.copy()
    c.reset(ids, qpos0, np.zeros((n, m.nv)), ctrl)
    w.reset(ids, qpos0, np.zeros((n, m.nv)), ctrl)
    np.testing.assert_allclose(w.numpy("xpos"), c.numpy("xpos"), atol=1e-5)
    np.testing.assert_allclose(w.numpy("site_xpos"), c.numpy("site_xpos"), atol=1e-5)
    np.testing.assert_allclose(w.numpy("cam_xmat").reshape(n, -1), c.numpy("cam_xmat").reshape(n, -1), atol=1e-5)
    foot = np.concatenate([np.arange(env.idx.sensor[s].start, env.idx.sensor[s].stop)
                           for s in ("left_foot_contact", "right_foot_contact")])
    ws = c.batch.bind("qacc_warmstart")
    err = {k: np.zeros(n) for k in ("qpos", "qvel", "xpos", "foot")}
    force = 0.0
    for _ in range(8):
        w.reset(ids, c.numpy("qpos"), c.numpy("qvel"), c.numpy("ctrl"))
        w._warmstart[:] = torch.as_tensor(ws.copy(), dtype=w._warmstart.dtype)
        c.step(ctrl)
        w.step(ctrl)
        for k in ("qpos", "qvel", "xpos"):
            err[k] = np.maximum(err[k], np.abs(w.numpy(k) - c.numpy(k)).reshape(n, -1).max(1))
        err["foot"] = np.maximum(err["foot"], np.abs(w.numpy("sensordata")[:, foot] - c.numpy("sensordata")[:, foot]).max(1))
        force = max(force, np.abs(c.numpy("sensordata")[:, foot]).max())
    assert force > 100.0  # the feet carry the robot's weight: contacts were compared
    assert np.abs(c.numpy("qpos") - qpos0).max() > 1e-2  # the robots moved: these are not the start states
    for k in err:
        assert err[k].max() < worst[k], (k, err[k])
        assert np.median(err[k]) < typical[k], (k, err[k])
    assert (err["xpos"] > 0).all()  # float32 physics: not bit-identical, so the test compares two simulators


@needs_warp
def test_warp_graph_replay_resets_and_per_env_model_fields(env):
    """A captured-graph step equals launching the kernels one by one, bit for bit, across a reset of some rows;
    a per-env body mass changes only that env's motion."""
    _init_warp()
    from taga.envs.physics import WarpBackend

    n, dec, m = env.num_envs, env.cfg.decimation, env.model
    pelvis = 1
    eager = WarpBackend(m, n, dec, device="cpu", graph=False)
    graph = WarpBackend(m, n, dec, device="cpu", graph=True, batched_fields=("body_mass",))
    ids = np.arange(n)
    q = np.repeat(env.np_qpos[:1], n, 0)  # every env the same robot on the same spot
    ctrl = np.repeat(env.np_ctrl[:1], n, 0)
    for b in (eager, graph):
        b.reset(ids, q, np.zeros((n, m.nv)), ctrl)
    for step in range(3):
        if step == 2:
            for b in (eager, graph):
                b.reset([1, 3], q[:2] + 0.01, np.zeros((2, m.nv)), ctrl[:2])
        eager.step(ctrl)
        graph.step(ctrl)
        for name in ("qpos", "qvel", "sensordata", "xpos"):
            assert np.array_equal(eager.numpy(name), graph.numpy(name)), (step, name)
    mass = graph.model_field("body_mass")
    assert tuple(mass.shape) == (n, m.nbody)
    for b in (eager, graph):
        b.reset(ids, q, np.zeros((n, m.nv)), ctrl)
    mass[0, pelvis] *= 3.0
    graph.set_const()
    for _ in range(3):
        eager.step(ctrl)
        graph.step(ctrl)
    z_e, z_g = eager.numpy("qpos")[:, 2], graph.numpy("qpos")[:, 2]
    assert np.all(z_g[1:] == z_g[1])  # the other envs kept the shared model's mass: still identical robots
    # (mujoco_warp's set_const recomputes the derived constants in float32: tiny drift against the compiled ones)
    np.testing.assert_allclose(z_g[1:], z_e[1:], atol=5e-5)
    assert z_g[0] < z_g[1] - 1e-4  # the heavier pelvis sinks further into the stance
    with pytest.raises(KeyError, match="batched_fields"):
        eager.model_field("body_mass")


@needs_warp
def test_warp_backend_needs_cuda_unless_cpu_is_asked_for(env):
    wp = _init_warp()
    from taga.envs.physics import resolve_warp_device

    if wp.is_cuda_available():
        assert resolve_warp_device(None) == "cuda"
    else:
        with pytest.raises(RuntimeError, match="no CUDA device"):
            make_backend("warp", env.model, 2, env.cfg.decimation)
        with pytest.raises(RuntimeError, match="sees no CUDA device"):
            resolve_warp_device("cuda:0")
    assert resolve_warp_device("cpu") == "cpu"


@pytest.fixture(scope="module")
def env_pair():
    """The same g1_taga env (4 envs, 3 x 6 grid, seed 3) on the C backend and on Warp's CPU device."""
    if not HAVE_WARP:
        pytest.skip(f"warp not installed: {WHY}")
    _init_warp()
    envs = {}
    for sim in ("c", "warp"):
        task = get_task("g1_taga", stage=1)
        task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 6
        task.env.sim, task.env.sim_device = sim, "cpu"
        envs[sim] = G1TagaEnv(task.env, 4, seed=3)
    yield envs["c"], envs["warp"]
    for e in envs.values():
        e.close()


def _obs_err(a, b) -> dict:
    return {k: float((a[k] - b[k]).abs().max()) for k in a.keys()}


@needs_warp
def test_env_steps_through_the_warp_backend(env_pair):
    """G1TagaEnv with sim="warp" against sim="c", same seed and actions.

    * The first observation (resets, state kernel, height scan, depth on the keyframe poses) is the C env's
      to float32 rounding: the env reads the Warp backend's host arrays exactly as the C backend's.
    * Over 10 steps of random actions (robots dropped onto the grid and flailing) the two simulators drift apart
      as in test_warp_backend_agrees_with_c_backend: measured bodies 2.2-8.0 mm apart per env, per-step rewards
      within 0.013 of each other (rewards up to 0.064), the same terminations. Bounds a few times those.
    * Starting new episodes everywhere (load_state_dict without episodes) goes through the backend's reset:
      the observations agree to float32 rounding again.
    """
    c, w = env_pair
    assert c.batch is not None and w.batch is None and not w.sim.restarts_unstable
    err = _obs_err(c.get_observations(), w.get_observations())
    assert max(err.values()) < 1e-4, err
    g = torch.Generator().manual_seed(0)
    xpos, rew = 0.0, 0.0
    for _ in range(10):
        a = 0.3 * torch.randn(4, 29, generator=g)
        oc, rc, dc, _ = c.step(a)
        ow, rw, dw, _ = w.step(a)
        assert torch.equal(dc, dw)
        assert all(torch.isfinite(v).all() for v in ow.values())
        xpos = max(xpos, float(np.abs(c.np_xpos - w.np_xpos).max()))
        rew = max(rew, float((rc - rw).abs().max()))
    assert 0.0 < xpos < 0.03 and rew < 0.05, (xpos, rew)
    assert np.abs(w.np_qvel).max() > 0.1  # the robots moved: the comparison saw dynamics
    c.load_state_dict(c.state_dict(episodes=False))
    w.load_state_dict(w.state_dict(episodes=False))
    err = _obs_err(c.get_observations(), w.get_observations())
    assert max(err.values()) < 1e-4, err


@needs_warp
def test_warp_env_sensors_run_on_the_backend_device(env_pair):
    """On the Warp backend the env's height scan (TorchHeightScan) and depth frames (WarpDepthCamera) are computed
    from the backend's device arrays: after some steps they equal the numba kernels run on the same state (the
    backend's host mirrors) to float32 rounding."""
    _, w = env_pair
    assert w._on_device and w._render_pool is None and w._scan_held.device == w._sensor_device
    g = torch.Generator().manual_seed(2)
    for _ in range(3):
        w.step(0.3 * torch.randn(4, 29, generator=g))
    ids = torch.arange(4)
    w._compute_sensors(ids)  # as after resetting every env: each renders a fresh frame at its pose
    w._join_depth()
    hm = w.terrain.heightmap
    yaw = np.arctan2(2 * (w.np_qpos[:, 3] * w.np_qpos[:, 6] + w.np_qpos[:, 4] * w.np_qpos[:, 5]),
                     1 - 2 * (w.np_qpos[:, 5] ** 2 + w.np_qpos[:, 6] ** 2))
    scan = np.zeros(tuple(w.scan_buf.shape), np.float32)
    height_scan(hm.heights, hm.cell_size, hm.origin, w.np_qpos[:, :3], yaw, w.scan_offsets, scan)
    np.testing.assert_allclose(w.scan_buf.numpy(), scan, atol=2e-6)
    depth = w.depth_cam.render(w.np_cam_pos[:, 0], w.np_cam_mat[:, 0].reshape(-1, 3, 3))
    np.testing.assert_allclose(w.depth_buf.numpy(), depth, atol=1e-5)
    assert (depth < 1.0).mean() > 0.2  # the cameras see terrain: the comparison covered hits


@needs_warp
def test_warp_env_state_pass_runs_on_the_backend_device(env_pair):
    """On the Warp backend the MDP state comes from the torch state pass over the backend's device arrays
    (taga/envs/state_torch.py): equal, field for field, to the numba kernel run on the backend's host mirrors of
    the same state with the same history (tests/test_state_torch.py checks the pass itself bit for bit)."""
    from taga.envs.state_kernel import StateBuffers, derive_state

    _, w = env_pair
    assert isinstance(w._hist[0], torch.Tensor) and w._hist[0].device == w._sensor_device
    g = torch.Generator().manual_seed(3)
    for _ in range(3):
        w.step(0.3 * torch.randn(4, 29, generator=g))
    hist = tuple(h.numpy().copy() for h in w._hist)
    buf = StateBuffers(4, w.model.nbody, w.n_nonfoot, w.n_illegal)
    buf.support[:] = w._support.numpy()
    hm = w.terrain.heightmap
    derive_state((w.np_qpos, w.np_qvel, w.np_sensor, w.np_xpos, w.np_xquat, w.np_site_xpos, w.np_force), np.zeros(4, np.bool_),
                 w._state_ix, hm.heights, hm.cell_size, hm.origin, w.cfg.terminations.foot_contact_force, w.dt, True, hist, buf)
    d = w._derive_on_device(True, None)
    ref = buf.tensors("cpu")
    for k in ref:
        torch.testing.assert_close(d[k], ref[k], rtol=1e-6, atol=1e-5, msg=k)
    for a, b in zip(w._hist, hist):
        np.testing.assert_allclose(a.numpy(), b, rtol=1e-6, atol=1e-5)
    assert float(d["contact"].sum()) > 0 and float(d["q"].abs().sum()) > 0


@needs_warp
def test_warp_env_resumes_bit_for_bit(env_pair):
    """state_dict / load_state_dict of a Warp env (the integration state rows: time, qpos, qvel, ctrl, warm start)
    continues the same trajectory exactly: mujoco_warp on warp's CPU device is deterministic."""
    _, w = env_pair
    g = torch.Generator().manual_seed(1)
    acts = [0.3 * torch.randn(4, 29, generator=g) for _ in range(6)]
    for a in acts[:2]:
        w.step(a)
    saved = w.state_dict()
    runs = []
    for k in range(2):
        if k:
            assert w.load_state_dict(saved) == []
        runs.append([w.step(a)[:3] for a in acts[2:]])
    for (o1, r1, d1), (o2, r2, d2) in zip(*runs):
        assert torch.equal(r1, r2) and torch.equal(d1, d2)
        assert all(torch.equal(o1[k], o2[k]) for k in o1.keys())
    rows = w.sim.get_rows()
    assert rows.shape == (4, 1 + w.model.nq + 2 * w.model.nv + w.model.nu)
    with pytest.raises(ValueError, match="state rows"):
        w.sim.set_rows(rows[:, 1:])


@needs_warp
def test_warp_backend_refuses_stage_2():
    _init_warp()
    from taga.envs.physics import check_sim

    task = get_task("g1_taga", stage=2)
    task.env.terrain.num_rows, task.env.terrain.num_cols = 3, 6
    task.env.sim, task.env.sim_device = "warp", "cpu"
    with pytest.raises(ValueError, match="stage 1 only"):
        G1TagaEnv(task.env, 2, seed=0)
    with pytest.raises(SystemExit, match="stage 1 only"):
        check_sim("warp", "cpu", stage=2)
    with pytest.raises(SystemExit, match="--sim warp only"):
        check_sim("c", "cpu")
    check_sim("warp", "cpu")  # accepted: warp's CPU device asked for explicitly


@needs_warp
def test_train_py_runs_on_the_warp_backend(tmp_path):
    """train.py --sim warp --sim_device cpu: one PPO iteration of g1_taga (2 envs, the 3 x 6 grid) writes a checkpoint."""
    import train

    _init_warp()
    d = str(tmp_path / "run")
    train.main(["--task", "g1_taga", "--num_envs", "2", "--max_iterations", "1", "--device", "cpu", "--sim", "warp",
                "--sim_device", "cpu", "--log_dir", d, "--set", "env.terrain.num_rows=3", "--set", "env.terrain.num_cols=6"])
    assert os.path.exists(os.path.join(d, "model_0.pt"))
