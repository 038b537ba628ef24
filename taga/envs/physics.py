"""A small physics interface over the batched G1 simulation, with a C MuJoCo and a MuJoCo Warp implementation.

``PhysicsBackend`` is what a batched env needs from its simulator: advance all envs by the env's substeps
under one control row per env, reset rows to a state, and read the state arrays the MDP uses (qpos, qvel,
sensordata with the contact-force sensors, body xpos / xquat, site_xpos, cam_xpos / cam_xmat, actuator_force)
plus per-env model fields for domain randomisation.

``G1TagaEnv`` steps its physics through this interface (``EnvCfg.sim``, train.py ``--sim``):

* ``CBatchBackend`` wraps ``mujoco.batch.Batch`` (``step(nstep=decimation, stage=mjSTAGE_VEL)``, keyframe state
  rows written directly, ``forward(ids, stage=mjSTAGE_VEL)``); ``array`` and ``host`` are the batch's live numpy
  views. The default on CPU; the stage-2 randomisation reaches its per-env model fields through ``batch``.
* ``WarpBackend`` runs ``mujoco_warp`` (``put_model`` / ``put_data(nworld=num_envs)`` / ``step``) on a warp
  device, ``"cuda:N"`` or ``"cpu"`` (mujoco_warp 4.0 runs on warp's CPU device too: slowly, but enough for
  the agreement tests). ``array`` gives torch tensors sharing the warp arrays' memory (``wp.to_torch``), on the
  warp device; ``host`` gives float64 numpy mirrors in the C backend's shapes, refreshed by ``host`` itself
  after a step or reset (so a caller that reads only the device arrays, as G1TagaEnv's step does on Warp, copies
  nothing to the host). ``mujoco_warp`` and ``warp`` are imported when a WarpBackend is
  built (``pip install .[warp]``).

Stage semantics, identical in both: after ``step`` the position- and velocity-dependent fields and sensors
describe the new state (MuJoCo's ``mj_step1`` stages), acceleration-stage sensors the state before the last
substep (as ``mj_step`` leaves them). ``reset`` writes the keyframe's integration state, then the given qpos,
qvel and ctrl rows, and computes the position and velocity stages of the reset rows.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import mujoco
import mujoco.batch
import numpy as np
import torch

#: the state arrays every backend exposes, (num_envs, ...) each; names as in MjData
STATE_FIELDS = ("qpos", "qvel", "ctrl", "sensordata", "xpos", "xquat", "site_xpos", "cam_xpos", "cam_xmat",
                "actuator_force", "time")

#: backends ``make_backend`` knows ("c" is the CPU default; train.py --sim)
BACKENDS = ("c", "warp")


class PhysicsBackend(ABC):
    """Batched physics of ``num_envs`` copies of one MjModel, each advanced by ``nstep`` substeps per ``step``."""

    model: mujoco.MjModel
    num_envs: int
    nstep: int

    @abstractmethod
    def step(self, ctrl) -> None:
        """Set every env's control row from ``ctrl`` (num_envs, nu) and advance all envs by ``nstep`` substeps."""

    restarts_unstable: bool = False
    """Whether the simulator itself resets a world whose state blew up and restarts its clock (C MuJoCo does, with
    its 'simulation is unstable' warning; mujoco_warp does not: its state turns non-finite instead)."""

    @abstractmethod
    def reset(self, ids: np.ndarray, qpos, qvel, ctrl, before_forward=None) -> None:
        """Rows ``ids``: the keyframe-0 integration state with these qpos (n, nq), qvel (n, nv), ctrl (n, nu);
        then ``before_forward(ids)`` if given (writes to the rows' model fields, which the stages then see), then
        their position and velocity stages."""

    def reset_keyframe(self, ids: np.ndarray) -> None:
        """Rows ``ids`` back to keyframe 0 exactly (qpos, qvel and ctrl of the keyframe)."""
        ids = np.asarray(ids, np.int64).reshape(-1)
        key = _keyframe_data(self.model)
        n = ids.size
        self.reset(ids, np.tile(key.qpos, (n, 1)), np.tile(key.qvel, (n, 1)), np.tile(key.ctrl, (n, 1)))

    @abstractmethod
    def host(self, name: str) -> np.ndarray:
        """The (num_envs, ...) float64 numpy array of state field ``name`` on the host, in ``mujoco.batch.Batch.bind``'s
        shapes: live (C), or a mirror brought up to date by this call (Warp: read it through ``host`` after every step
        or reset, do not keep it). Writing it changes the simulation only in the C backend: use ``step`` /
        ``reset`` / ``set_rows``."""

    @abstractmethod
    def get_rows(self) -> np.ndarray:
        """(num_envs, n) float64 copy of every env's integration state (what ``set_rows`` restores exactly)."""

    @abstractmethod
    def set_rows(self, rows: np.ndarray) -> None:
        """Restore ``get_rows``' output into every env, then their position and velocity stages."""

    @abstractmethod
    def array(self, name: str):
        """The live (num_envs, ...) state array ``name`` (one of STATE_FIELDS): numpy (C) or torch (Warp)."""

    @abstractmethod
    def model_field(self, name: str):
        """The live per-env (num_envs, ...) values of model field ``name``; writing them changes that env's model."""

    @abstractmethod
    def set_const(self) -> None:
        """Recompute the constants derived from mass / inertia fields after writing them."""

    def numpy(self, name: str) -> np.ndarray:
        """A float64 numpy copy of state array ``name`` (for comparisons across backends)."""
        a = self.array(name)
        if hasattr(a, "detach"):
            a = a.detach().cpu().numpy()
        return np.array(a, np.float64, copy=True)

    def close(self) -> None:
        """Release resources (nothing by default)."""


def _keyframe_data(model: mujoco.MjModel, key: int = 0) -> mujoco.MjData:
    """An MjData reset to keyframe ``key``."""
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, key)
    return d


def _keyframe_state(model: mujoco.MjModel, key: int = 0) -> np.ndarray:
    """Keyframe ``key``'s mjSTATE_INTEGRATION vector."""
    d = _keyframe_data(model, key)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state, spec)
    return state


def _check_rows(ids, arrays: dict, widths: dict) -> np.ndarray:
    ids = np.asarray(ids, np.int64).reshape(-1)
    for name, a in arrays.items():
        shape = tuple(np.shape(a))
        if shape != (ids.size, widths[name]):
            raise ValueError(f"reset: {name} must be ({ids.size}, {widths[name]}), got {shape}")
    return ids


class CBatchBackend(PhysicsBackend):
    """C MuJoCo on CPU threads through ``mujoco.batch.Batch`` (``batch``; G1TagaEnv's default backend)."""

    restarts_unstable = True

    def __init__(self, model: mujoco.MjModel, num_envs: int, nstep: int, nthread: int | None = None):
        if num_envs < 1 or nstep < 1:
            raise ValueError(f"num_envs and nstep must be >= 1, got {num_envs}, {nstep}")
        self.model, self.num_envs, self.nstep = model, num_envs, nstep
        self.batch = mujoco.batch.Batch(model, num_envs, nthread=nthread, persistent=True)
        self._arrays = {name: self.batch.bind(name) for name in STATE_FIELDS}
        self._key_state = _keyframe_state(model)
        self.batch.reset(None, keyframe=0)
        self.batch.forward(None, stage=mujoco.mjtStage.mjSTAGE_VEL)

    def step(self, ctrl) -> None:
        self._arrays["ctrl"][:] = np.asarray(ctrl, np.float64)
        self.batch.step(nstep=self.nstep, stage=mujoco.mjtStage.mjSTAGE_VEL)

    def reset(self, ids, qpos, qvel, ctrl, before_forward=None) -> None:
        m = self.model
        ids = _check_rows(ids, {"qpos": qpos, "qvel": qvel, "ctrl": ctrl}, {"qpos": m.nq, "qvel": m.nv, "ctrl": m.nu})
        # The keyframe's whole integration state row (time, qpos, qvel, act, warm start, ctrl, control history,
        # applied forces, ...) is written directly instead of calling batch.reset: the same trajectories bit for
        # bit (tested), without a call into the batch's thread pool, which beside the env's depth worker took
        # 0.3-0.9 ms (a row write: 0.01 ms).
        self.batch.state[ids] = self._key_state
        self._arrays["qpos"][ids] = np.asarray(qpos, np.float64)
        self._arrays["qvel"][ids] = np.asarray(qvel, np.float64)
        self._arrays["ctrl"][ids] = np.asarray(ctrl, np.float64)
        if before_forward is not None:
            before_forward(ids)
        self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_VEL)

    def reset_keyframe(self, ids) -> None:
        self.batch.reset(np.asarray(ids, np.int64).reshape(-1), keyframe=0)

    def array(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            raise KeyError(f"unknown state array {name!r}; one of {STATE_FIELDS}")
        return self._arrays[name]

    host = array

    def get_rows(self) -> np.ndarray:
        return np.array(self.batch.state, copy=True)

    def set_rows(self, rows) -> None:
        rows = np.asarray(rows, np.float64)
        if rows.shape != self.batch.state.shape:
            raise ValueError(f"state rows {rows.shape}, this backend has {self.batch.state.shape}")
        self.batch.state[...] = rows
        self.batch.forward(None, stage=mujoco.mjtStage.mjSTAGE_VEL)

    def model_field(self, name: str) -> np.ndarray:
        if name not in mujoco.batch.MODEL_FIELDS:
            raise KeyError(f"{name!r} is not a per-env model field of mujoco.batch")
        return self.batch.expand(name)

    def set_const(self) -> None:
        self.batch.set_const()


def warp_available() -> tuple[bool, str]:
    """(True, "") if warp and mujoco_warp import, else (False, why)."""
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except ImportError as e:
        return False, f"mujoco_warp / warp-lang are not installed ({e}); pip install .[warp]"
    return True, ""


def resolve_warp_device(device: str | None) -> str:
    """The warp device a WarpBackend runs on: ``device`` if given (``"cpu"``, ``"cuda"``, ``"cuda:N"``), else
    CUDA when warp sees a GPU. Without one a clear error: on CPU the C backend is the one to use."""
    ok, why = warp_available()
    if not ok:
        raise RuntimeError(f"the Warp physics backend needs {why}")
    import warp as wp

    wp.init()
    if device is None:
        if not wp.is_cuda_available():
            raise RuntimeError("the Warp physics backend found no CUDA device (warp sees only 'cpu'); use the C "
                               "backend (--sim c) on CPU, or pass device='cpu' explicitly to run mujoco_warp on "
                               "warp's CPU device (slow: for tests)")
        return "cuda"
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise RuntimeError(f"Warp physics backend: device {device!r} requested but warp sees no CUDA device")
    return device


class WarpBackend(PhysicsBackend):
    """MuJoCo Warp: all envs as ``nworld`` worlds of one ``mujoco_warp`` Data on a warp device.

    Per-env model fields are the ones named in ``batched_fields`` (``put_model(batch_sizes=...)``); ``model_field``
    of any other raises. Every substep runs mujoco_warp's ``step2`` then the position and velocity stages
    (``fwd_position``, ``sensor_pos``, ``fwd_velocity``, ``sensor_vel``) at the new state, which is ``mj_step``
    reordered: the stages ``step1`` would compute at the start of the next substep are current after ``step``,
    as in the C backend, and acceleration-stage sensors keep the last substep's values.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, nstep: int, device: str | None = None,
                 batched_fields: tuple[str, ...] = (), nconmax: int | None = None, njmax: int | None = None,
                 graph: bool = True):
        if num_envs < 1 or nstep < 1:
            raise ValueError(f"num_envs and nstep must be >= 1, got {num_envs}, {nstep}")
        if model.na > 0 or model.nhistory > 0:
            # reset() writes qpos, qvel, ctrl, time and the warm start only; activations and the control history
            # (the stage-2 motor delay) would keep the previous episode's values
            raise NotImplementedError(f"WarpBackend resets no activations (na={model.na}) or control history "
                                      f"(nhistory={model.nhistory}): build the model without them (stage 1)")
        self.device = resolve_warp_device(device)
        import mujoco_warp as mjw
        import warp as wp

        self._wp, self._mjw = wp, mjw
        self.model, self.num_envs, self.nstep = model, num_envs, nstep
        self._key = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, self._key, 0)
        mujoco.mj_forward(model, self._key)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(model, batch_sizes={f: num_envs for f in batched_fields})
            self.d = mjw.put_data(model, self._key, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        self._batched = tuple(batched_fields)
        self._t = {name: wp.to_torch(getattr(self.d, name)) for name in STATE_FIELDS}
        self._warmstart = wp.to_torch(self.d.qacc_warmstart)
        self._host = {name: np.zeros((num_envs, *np.shape(getattr(self._key, name))), np.float64) for name in STATE_FIELDS}
        """float64 host mirrors of the state arrays in mujoco.batch's shapes (``host``), refreshed by ``_pull``."""
        self.graph = bool(graph)
        """Replay the substeps as one captured warp graph (default; bit-identical to launching them one by one,
        tested, and without the per-kernel launch cost: 5x faster per step on warp's CPU device, measured)."""
        self._graph = None
        self._vel_stages()
        self._stale = True

    def _pull(self) -> None:
        """Copy the state arrays into the host mirrors (on CUDA one device-to-host copy per array). Done lazily, by
        ``host`` after a step or reset made them stale: a caller that reads only the device arrays copies nothing."""
        self._stale = False
        for name, t in self._t.items():
            h = self._host[name]
            h[...] = t.detach().reshape(h.shape).cpu().numpy()

    def _vel_stages(self) -> None:
        mjw = self._mjw
        with self._wp.ScopedDevice(self.device):
            mjw.fwd_position(self.m, self.d)
            mjw.sensor_pos(self.m, self.d)
            mjw.fwd_velocity(self.m, self.d)
            mjw.sensor_vel(self.m, self.d)

    def step(self, ctrl) -> None:
        self._t["ctrl"][:] = torch.as_tensor(ctrl, dtype=self._t["ctrl"].dtype).to(self._t["ctrl"].device)
        wp = self._wp
        if not self.graph:
            self._substeps()
            self._stale = True
            return
        if self._graph is None:  # captured once: the graph reads and writes the same arrays every replay
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                self._substeps()
            self._graph = cap.graph
        wp.capture_launch(self._graph)
        self._stale = True

    def _substeps(self) -> None:
        with self._wp.ScopedDevice(self.device):
            for _ in range(self.nstep):
                self._mjw.step2(self.m, self.d)
                self._vel_stages()

    def synchronize(self) -> None:
        """Wait for the device's queued work (for timing)."""
        self._wp.synchronize_device(self.device)

    def reset(self, ids, qpos, qvel, ctrl, before_forward=None) -> None:
        if before_forward is not None:
            raise NotImplementedError("WarpBackend.reset writes no per-env model fields (before_forward): the stage-2 "
                                      "randomisation runs on the C backend")
        m = self.model
        ids = _check_rows(ids, {"qpos": qpos, "qvel": qvel, "ctrl": ctrl}, {"qpos": m.nq, "qvel": m.nv, "ctrl": m.nu})
        dev = self._t["qpos"].device
        tid = torch.as_tensor(ids, device=dev)
        as_t = lambda a, name: torch.as_tensor(np.asarray(a), dtype=self._t[name].dtype).to(dev)  # noqa: E731
        self._t["qpos"][tid] = as_t(qpos, "qpos")
        self._t["qvel"][tid] = as_t(qvel, "qvel")
        self._t["ctrl"][tid] = as_t(ctrl, "ctrl")
        self._t["time"][tid] = float(self._key.time)
        self._warmstart[tid] = torch.as_tensor(self._key.qacc_warmstart, dtype=self._warmstart.dtype).to(dev)
        # the position / velocity stages are pure functions of (qpos, qvel, model): recomputing them for the
        # other worlds leaves their values as they were
        self._vel_stages()
        self._stale = True

    _ROWS = ("time", "qpos", "qvel", "ctrl")
    """The integration state ``get_rows`` saves, followed by the solver's warm start (no act: na = 0)."""

    def get_rows(self) -> np.ndarray:
        cols = [self._t[n].detach().reshape(self.num_envs, -1) for n in self._ROWS] + [self._warmstart.detach()]
        return torch.cat([c.double() for c in cols], dim=1).cpu().numpy()

    def set_rows(self, rows) -> None:
        widths = [1, self.model.nq, self.model.nv, self.model.nu, self.model.nv]
        rows = np.asarray(rows, np.float64)
        if rows.shape != (self.num_envs, sum(widths)):
            raise ValueError(f"state rows {rows.shape}, this backend has {(self.num_envs, sum(widths))}")
        parts = np.split(rows, np.cumsum(widths)[:-1], axis=1)
        for t, p in zip([self._t[n] for n in self._ROWS] + [self._warmstart], parts):
            t[...] = torch.as_tensor(p, dtype=t.dtype).reshape(t.shape).to(t.device)
        self._vel_stages()
        self._stale = True

    def host(self, name: str) -> np.ndarray:
        if name not in self._host:
            raise KeyError(f"unknown state array {name!r}; one of {STATE_FIELDS}")
        if self._stale:
            self._pull()
        return self._host[name]

    def array(self, name: str):
        if name not in self._t:
            raise KeyError(f"unknown state array {name!r}; one of {STATE_FIELDS}")
        return self._t[name]

    def model_field(self, name: str):
        if name not in self._batched:
            raise KeyError(f"model field {name!r} is not per-env in this WarpBackend: pass it in batched_fields "
                           f"(now {self._batched})")
        return self._wp.to_torch(getattr(self.m, name))

    def set_const(self) -> None:
        with self._wp.ScopedDevice(self.device):
            self._mjw.set_const(self.m, self.d)


def check_sim(name: str, device: str | None = None, stage: int = 1) -> None:
    """train.py --sim / --sim_device: raise SystemExit with the reason where the backend cannot train (unknown name,
    warp not installed, no CUDA for an implicit or CUDA device, stage 2 on Warp)."""
    if name not in BACKENDS:
        raise SystemExit(f"--sim must be one of {BACKENDS}, got {name!r}")
    if name == "c":
        if device is not None:
            raise SystemExit("--sim_device applies to --sim warp only")
        return
    if stage != 1:
        raise SystemExit("--sim warp trains stage 1 only: the stage-2 randomisation writes per-env model fields through "
                         "mujoco.batch and the motor delay uses MuJoCo's control history (use --sim c; docs/scale.md)")
    try:
        resolve_warp_device(device)
    except RuntimeError as e:
        raise SystemExit(f"--sim warp: {e}") from None


def make_backend(name: str, model: mujoco.MjModel, num_envs: int, nstep: int, **kwargs) -> PhysicsBackend:
    """Build backend ``name`` ("c" or "warp"; train.py --sim)."""
    if name == "c":
        return CBatchBackend(model, num_envs, nstep, **kwargs)
    if name == "warp":
        return WarpBackend(model, num_envs, nstep, **kwargs)
    raise ValueError(f"unknown physics backend {name!r}; one of {BACKENDS}")


__all__ = ["BACKENDS", "STATE_FIELDS", "CBatchBackend", "PhysicsBackend", "WarpBackend", "check_sim", "make_backend",
           "resolve_warp_device", "warp_available"]
