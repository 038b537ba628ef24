"""The batched G1 TAGA environment: an rsl-rl ``VecEnv`` over a batched MuJoCo simulation.

The physics runs behind ``taga.envs.physics.PhysicsBackend`` (``EnvCfg.sim``): C MuJoCo's ``mujoco.batch.Batch``
on the CPU's threads by default, or MuJoCo Warp.

One policy step (50 Hz) is: actions -> [stage-2 delay] -> joint targets q0 + scale * a -> 4 physics
substeps of 5 ms for all envs in one call on all cores (PD at 200 Hz inside MuJoCo's position
actuators) -> batched state arrays viewed as tensors -> ``MdpState`` -> reward table, termination
table -> resets (curriculum, randomisation, commands) -> sensors (height scan lookup, depth
ray-march at 30 Hz) -> observation groups. Nothing in the step path loops over envs in Python.
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor

import gymnasium as gym
import mujoco
import mujoco.batch
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

import terrains
from taga.common import g1, layout
from taga.common.amp import AMP_DIM, amp_descriptor
from taga.common.math import quat_from_yaw, quat_rotate_inverse, wrap_to_pi, yaw_from_quat
from taga.envs.config import EnvCfg
from taga.envs.footholds import sole_points, sole_support
from taga.envs.mdp.rewards import BASELINE_TERMS, REWARD_TABLE, reward_weights, term_function
from taga.envs.mdp.state import MdpState
from taga.envs.mdp.terminations import TERMINATION_TABLE, TIME_OUT_TERMS
from taga.envs.physics import PhysicsBackend, make_backend
from taga.envs.robot import FOOT_BODIES, ILLEGAL_CONTACT_BODIES, OTHER_NONFOOT_BODIES, G1Indices, build_g1_spec, urdf_joint_limits
from taga.envs.scene import HFIELD_SAMPLES_PER_CELL, SceneTerrain, build_scene_terrain
from taga.envs.state_kernel import StateBuffers, StateIndex, derive_state
from taga.envs.state_torch import TorchStateIndex, derive_state_torch
from taga.envs.sensors import DepthCamera, DepthCameraCfg, DepthDegradeCfg, HeightScanCfg, degrade_depth, height_scan
from taga.envs.randomization import DomainRandomizer, ObservationNoise, add_ctrl_history


class G1TagaEnv(VecEnv):
    """rsl-rl VecEnv of Unitree G1s on a heightmap terrain (see the module docstring)."""

    def __init__(self, cfg: EnvCfg, num_envs: int, device: str = "cpu", seed: int = 0):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if cfg.stage not in (1, 2):
            raise ValueError(f"stage must be 1 or 2, got {cfg.stage}")
        self.cfg = cfg
        self.num_envs = num_envs
        self.num_actions = g1.NUM_JOINTS
        self.device = torch.device(device)
        self.dt = cfg.robot.timestep * cfg.decimation
        self.max_episode_length = int(round(cfg.terminations.episode_length_s / self.dt))
        self.rng = torch.Generator(device="cpu").manual_seed(seed)
        self.np_rng = np.random.default_rng(seed)

        # ---- terrain and model
        self.terrain: SceneTerrain = build_scene_terrain(cfg.terrain)
        spec = build_g1_spec(cfg.robot)
        if cfg.domain_rand.enabled:  # the motor delay reads each target from the actuators' control history
            add_ctrl_history(spec, cfg.domain_rand.motor_delay_substeps[1])
        self.terrain.add_to_spec(spec)
        self.model = spec.compile()
        self.idx = G1Indices.from_model(self.model)
        self.sim: PhysicsBackend = self._make_sim(cfg, num_envs)
        self.batch: mujoco.batch.Batch | None = getattr(self.sim, "batch", None)
        """The C backend's batch (None on Warp): the stage-2 randomisation writes its per-env model fields."""
        acc = [np.arange(a, a + n) for a, n, st in zip(self.model.sensor_adr, self.model.sensor_dim, self.model.sensor_needstage)
               if st == mujoco.mjtStage.mjSTAGE_ACC]
        self._acc_sensor_cols = torch.as_tensor(np.concatenate(acc) if acc else np.zeros(0, np.int64), device=self.device)
        """sensordata columns computed at the acceleration stage: after a reset's forward(VEL) they still hold the
        pre-reset robot's values (batch.reset would zero them), so _build_state reads them as 0 for reset envs."""
        self.terrain_t = self.terrain.to_torch(self.device)

        # ---- constants
        dev = self.device
        self.q0 = g1.default_joint_pos().to(dev)
        lim = urdf_joint_limits()
        self.q_limits = torch.tensor(lim["position"], dtype=torch.float32, device=dev)
        self.dq_max = torch.tensor(lim["velocity"], dtype=torch.float32, device=dev)
        self.tau_max = torch.tensor(lim["effort"], dtype=torch.float32, device=dev)
        self.action_scale = self._action_scale()
        self._col_type = torch.as_tensor(self.terrain.map.tile_type[0], dtype=torch.long, device=dev)
        """Terrain type index (into terrain.map.type_names) of each grid column (a column holds one type)."""
        """(29,) joint-target offset per unit action [rad]."""
        self._prior = self._prior_pattern()
        self.weights = cfg.reward_weights if cfg.reward_weights is not None else reward_weights(cfg.stage)
        unknown = set(self.weights) - set(REWARD_TABLE) - set(BASELINE_TERMS)
        if unknown:
            raise ValueError(f"unknown reward terms in reward_weights: {sorted(unknown)}")
        self.active_terms = [k for k, w in self.weights.items() if w != 0.0]
        self._term_funcs = [term_function(k) for k in self.active_terms]
        rp = cfg.rewards
        self._sole_points = (sole_points(rp.sole_half_length, rp.sole_half_width, self.device)
                             if "foot_edge" in self.active_terms else None)
        self._sensor_cols()

        # ---- sensors
        self.scan_cfg = HeightScanCfg()
        self.scan_offsets = self.scan_cfg.grid_offsets()
        r = np.linalg.norm(self.scan_offsets.astype(np.float64), axis=1)
        self._flat_gate_idx = torch.as_tensor(np.nonzero(r <= cfg.observations.flat_gate_radius)[0], device=dev)
        self._level = self.terrain.is_level
        self._ones = torch.ones(num_envs, device=dev)
        self._scan_on = cfg.observations.height_scan or not self._level
        """Whether the height scan runs: always unless it is switched off and the terrain is level."""
        if self._flat_gate_idx.numel() == 0:
            raise ValueError(f"flat_gate_radius {cfg.observations.flat_gate_radius} m covers no height-scan point")
        # the camera sees the surface the robot collides with: the scene's hfield, not the ideal cell walls
        cam_cfg = DepthCameraCfg(surface_samples_per_cell=HFIELD_SAMPLES_PER_CELL if cfg.observations.depth_sees_hfield else 0)
        self.depth_cam = DepthCamera(cam_cfg, self.terrain.heightmap) if cfg.observations.depth else None
        self.depth_degrade = DepthDegradeCfg()
        self.depth_period = 1.0 / cfg.observations.depth_rate_hz
        # Frames due by the camera clock are rendered on a worker thread while the main thread computes the
        # state, rewards, terminations and resets (the numba kernel releases the GIL; torch runs on one
        # thread in the step, so a core would otherwise idle): see _start_depth / _compute_sensors / _join_depth.
        self._render_pool = ThreadPoolExecutor(1, thread_name_prefix="taga-depth") if self.depth_cam is not None else None
        self._render_job = None
        self._depth_stage = self.depth_cam.alloc(num_envs) if self.depth_cam is not None else None
        """Frames the worker renders this step, before they go into the depth buffer."""
        self._depth_reset_stage = self.depth_cam.alloc(num_envs) if self.depth_cam is not None else None
        """Frames of the envs reset this step, rendered on the main thread while the worker runs."""
        self._reset_frames = None
        self._on_device = cfg.sim == "warp"
        """On the Warp backend the state pass (state_torch), the height scan (TorchHeightScan) and the depth camera
        (WarpDepthCamera) read the backend's device arrays and keep their outputs and history on its device: on a GPU
        the step's data stay there (docs/scale.md). Elsewhere numba kernels on the CPU."""
        self._sensor_device = torch.device("cpu")
        """Where the held scan and depth frames live (the Warp backend's torch device with device sensors)."""
        if self._on_device:
            self._setup_on_device(cam_cfg)

        # ---- buffers
        B = num_envs
        z = lambda *s: torch.zeros(*s, device=dev)  # noqa: E731
        self.episode_length_buf = torch.zeros(B, dtype=torch.long, device=dev)
        self.sim_steps = torch.zeros(B, dtype=torch.long, device=dev)
        """Policy steps since each env's physics was last reset (rsl-rl may randomise episode_length_buf)."""
        self.actions = z(B, 29)
        self.prev_actions = z(B, 29)
        self.commands = z(B, 3)
        self.target_heading = z(B)
        self.proprio_hist = z(B, layout.HISTORY, layout.FRAME)
        nb_ = self.model.nbody
        self._hist = tuple(np.zeros(shape, np.float32) for shape in ((B, nb_, 3), (B, nb_, 3), (B, nb_, 3), (B, 29), (B, 29)))
        """(last body positions, last body velocities, body accelerations, last dq, ddq): the finite-difference
        history derive_state advances in place (float32, CPU)."""
        self._state_buf = StateBuffers(B, nb_, self.n_nonfoot, self.n_illegal)
        self._state_views = self._state_buf.shared_tensors() if self.device.type == "cpu" else None
        self._ddq_view = torch.from_numpy(self._hist[4]) if self.device.type == "cpu" else None
        if self._on_device:  # the state pass in torch on the backend's device (taga/envs/state_torch.py)
            sd = self._sensor_device
            self._hist = tuple(torch.from_numpy(h).to(sd) for h in self._hist)
            self._support = torch.zeros(B, device=sd)
            """The support height the state pass carries (StateBuffers.support on the CPU path)."""
            self._heights_dev = torch.as_tensor(self.terrain.heightmap.heights, device=sd)
            self._torch_ix = TorchStateIndex.from_index(self._state_ix, sd)
            self._dof_adr_dev = torch.as_tensor(np.asarray(self.idx.dof_adr, np.int64), device=sd)
            self._state_views = None
            self._ddq_view = self._hist[4] if sd == self.device else None
        self.air_time = z(B, 2)
        self.contact_time = z(B, 2)
        self.last_air_time = z(B, 2)
        self.last_contact_time = z(B, 2)
        self.last_contact = torch.zeros(B, 2, dtype=torch.bool, device=dev)
        self.gait_log = z(B, 2)
        """Per running episode: touchdowns of both feet, and the summed air time of the swings they ended [s]
        (logged as Gait/* when the episode ends: what scripts/gait_probe.py measures, seen during training)."""
        # The sensors' latest outputs (numba kernels write them in place on the CPU; device sensors on their device);
        # depth frames are held between camera refreshes.
        self._depth_held = torch.ones(B, *layout.DEPTH_SHAPE, device=self._sensor_device)
        self._scan_held = torch.zeros(B, *layout.SCAN_SHAPE, device=self._sensor_device)
        self.depth_buf = self._depth_held.to(dev)
        self.scan_buf = self._scan_held.to(dev)
        self.depth_clock = torch.zeros(B, device=dev)
        self.spawn_pos = z(B, 3)
        self.stall_ref = z(B)
        """(B,) progress at the start of the running stall window (TerminationParams.stall_window_s) [m]."""
        self.tile_origin_height = z(B)
        self._term_scale = torch.tensor([self.weights[k] * self.dt for k in self.active_terms], device=dev)
        """(T,) weight x dt of each active reward term, in active_terms order."""
        self._episode_sums = z(len(self.active_terms), B)
        self.episode_sums = {k: self._episode_sums[i] for i, k in enumerate(self.active_terms)}
        """Per-term reward summed over the running episode (views of one (T, B) tensor)."""
        self._standing = torch.zeros(B, dtype=torch.bool, device=dev)
        self._fresh = torch.zeros(B, dtype=torch.bool, device=dev)
        self.levels = torch.zeros(B, dtype=torch.long, device=dev)
        self.cols = torch.zeros(B, dtype=torch.long, device=dev)
        self.unstable_count = 0
        # stage-2 randomisation (taga/envs/randomization.py): dynamics and pushes, observation noise
        self.dr = DomainRandomizer(cfg.domain_rand, self.model, self.batch, self.rng) if cfg.domain_rand.enabled else None
        self.obs_noise = ObservationNoise(cfg.observations, B, self.rng, dev) if cfg.observations.noise else None
        self.gait_phase = z(B)
        """Gait-clock phase of the left leg in [0, 1) (cfg.gait_period_s; stays 0 without a clock)."""
        if cfg.gait_period_from_reference:
            if not 0 < cfg.gait_period_s <= cfg.gait_period_max_s:
                raise ValueError(f"gait_period_from_reference needs 0 < gait_period_s <= gait_period_max_s, got "
                                 f"{cfg.gait_period_s} and {cfg.gait_period_max_s}")
            # the style reference's cadence (AMP's walk), so that the clock and the style reward step alike
            from taga.algorithms.reference_motion import step_frequency  # noqa: PLC0415
            self._step_frequency = step_frequency

        self._assign_tiles(torch.arange(B, device=dev), initial=True)
        self._reset_envs(torch.arange(B, device=dev))
        self._state = self._build_state(advance=False, reset_ids=torch.arange(B, device=dev))
        self._update_commands()
        self._compute_sensors(torch.arange(B, device=dev))
        self._obs = self._compute_obs()
        self._build_spaces()

    # ------------------------------------------------------------------------------ setup helpers

    def _make_sim(self, cfg: EnvCfg, num_envs: int) -> PhysicsBackend:
        if cfg.sim == "c":
            return make_backend("c", self.model, num_envs, cfg.decimation, nthread=cfg.nthread)
        if cfg.sim == "warp" and cfg.domain_rand.enabled:
            raise ValueError("the Warp physics backend runs stage 1 only: the stage-2 randomisation writes per-env model "
                             "fields through mujoco.batch and delays the motors through MuJoCo's control history, which "
                             "mujoco_warp does not reset (use sim='c' for stage 2; docs/scale.md)")
        return make_backend(cfg.sim, self.model, num_envs, cfg.decimation, device=cfg.sim_device)

    def _setup_on_device(self, cam_cfg: DepthCameraCfg) -> None:
        import warp as wp  # noqa: PLC0415  (the warp extra; the Warp backend imported it already)

        from taga.envs.sensors.torch_scan import TorchHeightScan  # noqa: PLC0415
        from taga.envs.sensors.warp_depth import WarpDepthCamera  # noqa: PLC0415

        hm = self.terrain.heightmap
        self._sensor_device = torch.device(wp.device_to_torch(self.sim.device))
        self._torch_scan = TorchHeightScan(hm.heights, hm.cell_size, hm.origin, self.scan_offsets,
                                           samples_per_cell=HFIELD_SAMPLES_PER_CELL, device=self._sensor_device)
        self._warp_cam = WarpDepthCamera(cam_cfg, hm, device=self.sim.device) if self.depth_cam is not None else None
        if self._render_pool is not None:  # device frames are rendered in the step's order, no worker thread
            self._render_pool.shutdown(wait=True)
            self._render_pool = None

    def _device_cameras(self, ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(n, 3) positions and (n, 3, 3) rotations of the ``ids`` envs' cameras, read on the backend's device."""
        rows = ids.to(self._sensor_device)
        pos = self.sim.array("cam_xpos")[rows, 0]
        return pos, self.sim.array("cam_xmat")[rows, 0].reshape(-1, 3, 3)

    # The state arrays on the host, read through the backend at every access: live views on the C backend, mirrors
    # the Warp backend brings up to date when read (its step path reads only the device arrays, copying nothing).
    np_qpos = property(lambda self: self.sim.host("qpos"))
    np_qvel = property(lambda self: self.sim.host("qvel"))
    np_ctrl = property(lambda self: self.sim.host("ctrl"))
    np_sensor = property(lambda self: self.sim.host("sensordata"))
    np_xpos = property(lambda self: self.sim.host("xpos"))
    np_xquat = property(lambda self: self.sim.host("xquat"))
    np_force = property(lambda self: self.sim.host("actuator_force"))
    np_cam_pos = property(lambda self: self.sim.host("cam_xpos"))
    np_cam_mat = property(lambda self: self.sim.host("cam_xmat"))
    np_time = property(lambda self: self.sim.host("time"))
    np_site_xpos = property(lambda self: self.sim.host("site_xpos"))

    def _action_scale(self) -> torch.Tensor:
        scale = torch.full((g1.NUM_JOINTS,), self.cfg.action_scale, device=self.device)
        if self.cfg.action_scale_by_effort:
            kp = torch.tensor([self.cfg.robot.kp(j) for j in g1.JOINT_NAMES], dtype=torch.float32, device=self.device)
            scale = scale * self.tau_max / kp
        return scale

    def _sensor_cols(self) -> None:
        s = self.idx.sensor
        self.n_illegal = len(ILLEGAL_CONTACT_BODIES)
        self.n_nonfoot = len(ILLEGAL_CONTACT_BODIES) + len(OTHER_NONFOOT_BODIES)
        self.qpos_j = torch.as_tensor(self.idx.qpos_adr, device=self.device)
        site = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
        self.foot_site_ids = [site("left_foot"), site("right_foot")]
        cols3 = lambda names: np.stack([np.arange(s[n].start, s[n].stop) for n in names]).astype(np.int64)  # noqa: E731
        acc_mask = np.zeros(self.model.nsensordata, np.bool_)
        acc_mask[self._acc_sensor_cols.cpu().numpy()] = True
        if self.model.nu != g1.NUM_JOINTS:
            raise RuntimeError(f"the model has {self.model.nu} actuators, expected one per joint ({g1.NUM_JOINTS})")
        self._state_ix = StateIndex(
            qpos_j=np.asarray(self.idx.qpos_adr, np.int64), dof_j=np.asarray(self.idx.dof_adr, np.int64),
            gyro=np.arange(s["torso_gyro"].start, s["torso_gyro"].stop), torso_quat=np.arange(s["torso_quat"].start, s["torso_quat"].stop),
            torso_linvel=np.arange(s["torso_linvel"].start, s["torso_linvel"].stop),
            hip_acc=cols3(["left_hip_pitch_acc", "right_hip_pitch_acc"]), foot_vel=cols3(["left_foot_linvel", "right_foot_linvel"]),
            foot_force=cols3(["left_foot_contact", "right_foot_contact"]),
            nonfoot=cols3([f"contact_{n}" for n in ILLEGAL_CONTACT_BODIES + OTHER_NONFOOT_BODIES]),
            illegal=cols3([f"contact_{n}" for n in ILLEGAL_CONTACT_BODIES]), acc_mask=acc_mask,
            foot_sites=np.asarray(self.foot_site_ids, np.int64), foot_bodies=np.asarray(self.idx.feet, np.int64),
        )

    def _build_spaces(self) -> None:
        inf = np.inf
        spaces = {k: gym.spaces.Box(-inf, inf, shape=tuple(v.shape[1:]), dtype=np.float32) for k, v in self._obs.items()}
        if "depth" in spaces:
            spaces["depth"] = gym.spaces.Box(0.0, 1.0, shape=layout.DEPTH_SHAPE, dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        c = self.cfg.action_clip
        self.action_space = gym.spaces.Box(-c, c, shape=(self.num_actions,), dtype=np.float32)

    # ------------------------------------------------------------------------------ state reading

    def _build_state(self, advance: bool = True, reset_ids: torch.Tensor | None = None) -> MdpState:
        """Read the batched arrays once and derive every quantity the MDP terms use.

        ``advance`` moves the step-to-step history (gait timers, finite differences) forward; it is
        False when the state is re-read after resets within the same policy step, ``reset_ids`` the envs
        reset since physics last ran (their acceleration-stage sensors read 0, see ``_acc_sensor_cols``).
        """
        B = self.num_envs
        hm = self.terrain.heightmap
        if self._on_device:
            d = self._derive_on_device(advance, reset_ids)
            return self._state_from(d, advance)
        reset_mask = np.zeros(B, np.bool_)
        if reset_ids is not None:
            reset_mask[reset_ids.cpu().numpy()] = True
        derive_state((self.np_qpos, self.np_qvel, self.np_sensor, self.np_xpos, self.np_xquat, self.np_site_xpos, self.np_force),
                     reset_mask, self._state_ix, hm.heights, hm.cell_size, hm.origin, self.cfg.terminations.foot_contact_force,
                     self.dt, advance, self._hist, self._state_buf)
        # On the CPU the state is read through views of the kernel's buffers (made once): the next build rewrites
        # them, and nothing reads a step's state after the next build (the observations are new tensors, the gait
        # timers keep their own); elsewhere one copy moves it to the device.
        d = self._state_views if self._state_views is not None else self._state_buf.tensors(self.device)
        return self._state_from(d, advance)

    _STATE_ARRAYS = ("qpos", "qvel", "sensordata", "xpos", "xquat", "site_xpos", "actuator_force")
    """The backend arrays the state pass reads, in derive_state's order."""

    def _derive_on_device(self, advance: bool, reset_ids: torch.Tensor | None) -> dict:
        """The state pass on the Warp backend's device, reading its arrays (no host copy), as tensors on the env's
        device."""
        sd = self._sensor_device
        mask = torch.zeros(self.num_envs, dtype=torch.bool, device=sd)
        if reset_ids is not None:
            mask[reset_ids.to(sd)] = True
        hm = self.terrain.heightmap
        d = derive_state_torch(tuple(self.sim.array(n) for n in self._STATE_ARRAYS), mask, self._torch_ix,
                               self._heights_dev, hm.cell_size, hm.origin, self.cfg.terminations.foot_contact_force,
                               self.dt, advance, self._hist, self._support)
        return d if sd == self.device else {k: v.to(self.device) for k, v in d.items()}

    def _state_from(self, d: dict, advance: bool) -> MdpState:
        """The MdpState (and the tensors beside it) from the state pass's fields ``d``."""
        contact = d["contact"] > 0.5
        if advance:
            self._update_gait_timers(contact)
        ddq = self._ddq_view if self._ddq_view is not None else torch.as_tensor(self._hist[4]).to(self.device)
        grav, pen = d["grav"], d["pen"]
        pelvis_pos = d["pelvis_pos"]
        state = MdpState(
            command=self.commands,
            torso_lin_vel=d["torso_lin_vel"],
            torso_ang_vel=d["torso_ang_vel"],
            torso_gravity=grav[:, 0],
            pelvis_gravity=grav[:, 1],
            q=d["q"], dq=d["dq"], ddq=ddq,
            tau=d["tau"],
            action=self.actions, prev_action=self.prev_actions,
            link_acc=d["link_acc"],
            nonfoot_force=d["nonfoot_force"],
            illegal_force=d["illegal_force"],
            foot_force=d["foot_force"], foot_contact=contact,
            foot_air_time=self.air_time, foot_contact_time=self.contact_time,
            foot_last_air_time=self.last_air_time, foot_last_contact_time=self.last_contact_time,
            foot_vel=d["foot_vel"],
            foot_gravity=grav[:, 2:],
            foot_pos=d["foot_pos"],
            foot_height=-pen[:, -2:],
            gait_phase=self._leg_phases(),
            hip_pitch_acc=d["hip_acc"],
            flat_gate=self._flat_gate(),
            root_height_terrain=pelvis_pos[:, 2] - d["ground"],
            root_height_origin=pelvis_pos[:, 2] - self.tile_origin_height,
            out_of_bounds=self.terrain_t.out_of_bounds(pelvis_pos[:, :2]),
            penetration=pen, penetration_speed=d["pts_speed"],
            q0=self.q0, q_limits=self.q_limits, dq_max=self.dq_max, tau_max=self.tau_max,
            episode_time=self.episode_length_buf.float() * self.dt,
            heading_error=self._heading_error(d["pelvis_quat"]),
            stalled=self._stalled(pelvis_pos[:, :2]) if advance else None,
            foot_support=self._foot_support(d["foot_pos"], d["pelvis_quat"]) if self._sole_points is not None else None,
        )
        self._pelvis_quat, self._pelvis_pos = d["pelvis_quat"], pelvis_pos
        # AMP root height: above the surface the feet stand on (held in flight), not the terrain under the
        # pelvis, which is the pit floor over gaps and stones (docs/sensors.md, "AMP root height reference")
        self._amp_root_height = pelvis_pos[:, 2] - d["support"]
        self._pelvis_lin_vel_w = d["lin_vel_w"]
        self._pelvis_ang_vel_w = d["ang_vel_w"]
        return state

    def _foot_support(self, foot_pos: torch.Tensor, pelvis_quat: torch.Tensor) -> torch.Tensor:
        """(B, 2) share of each sole's footprint with ground under it (taga.envs.footholds), the soles turned by
        the pelvis's heading (the feet's own yaw is not in the state pass; in a walk they stay within ~15 deg of
        it, a ~2 cm error at the toe)."""
        yaw = yaw_from_quat(pelvis_quat)[:, None].expand(-1, 2)
        return sole_support(foot_pos, yaw, self.terrain_t.height_at, self._sole_points, self.cfg.rewards.foot_edge_drop)

    _PRIOR_JOINTS = ((0, 3, 4), (6, 9, 10))
    """(hip pitch, knee, ankle pitch) of the left and the right leg in g1.JOINT_NAMES order."""

    def _prior_pattern(self) -> torch.Tensor:
        """(2, 29): each leg's joint-target offsets per unit swing bump (hip pitch -A, knee +2A, ankle pitch -A)."""
        pattern = torch.zeros(2, g1.NUM_JOINTS, device=self.device)
        for leg, (hip, knee, ankle) in enumerate(self._PRIOR_JOINTS):
            pattern[leg, [hip, knee, ankle]] = torch.tensor([-1.0, 2.0, -1.0], device=self.device)
        return pattern * self.cfg.gait_swing_amplitude

    def _gait_prior(self) -> torch.Tensor:
        """(B, 29) joint-target offsets of the gait prior at the current clock phase (cfg.gait_swing_amplitude)."""
        stance = self.cfg.rewards.stance_fraction
        phase = self._leg_phases()
        bump = torch.sin(math.pi * ((phase - stance) / (1.0 - stance)).clamp(0.0, 1.0)) * (phase >= stance)
        return bump @ self._prior

    def gait_period(self) -> torch.Tensor | float:
        """The gait clock's period [s]: cfg.gait_period_s, or with cfg.gait_period_from_reference a (B,) tensor of two
        steps at the style reference's cadence for each env's commanded |v_x|, clamped to
        [gait_period_s, gait_period_max_s]."""
        if not self.cfg.gait_period_from_reference:
            return self.cfg.gait_period_s
        period = 2.0 / self._step_frequency(self.commands[:, 0].abs())
        return period.clamp(self.cfg.gait_period_s, self.cfg.gait_period_max_s)

    def _leg_phases(self) -> torch.Tensor:
        """(B, 2) phase of the left and the right leg; the right runs half a period behind."""
        return torch.stack([self.gait_phase, torch.remainder(self.gait_phase + 0.5, 1.0)], dim=1)

    def _update_gait_timers(self, contact: torch.Tensor) -> None:
        dt = self.dt
        first_contact = contact & ~self.last_contact
        first_air = ~contact & self.last_contact
        self.last_air_time = torch.where(first_contact, self.air_time + dt, self.last_air_time)
        self.last_contact_time = torch.where(first_air, self.contact_time + dt, self.last_contact_time)
        swings = torch.where(first_contact, self.air_time + dt, torch.zeros_like(self.air_time))
        self.gait_log = self.gait_log + torch.stack([first_contact.sum(-1).float(), swings.sum(-1)], dim=-1)
        self.air_time = torch.where(contact, torch.zeros_like(self.air_time), self.air_time + dt)
        self.contact_time = torch.where(contact, self.contact_time + dt, torch.zeros_like(self.contact_time))
        self.last_contact = contact

    def _flat_gate(self) -> torch.Tensor:
        """G_flat from the last height scan: 1 where its heights within flat_gate_radius span < flat_gate_range.

        The scan's x, y channels are its fixed grid offsets, so the points within the radius are fixed too
        (``_flat_gate_idx``, chosen once); only their heights are read here. On a level terrain every scan height
        is the same, so G_flat is 1 without reading them.
        """
        if self._level:
            return self._ones
        z = self.scan_buf[:, 2].reshape(self.num_envs, -1)[:, self._flat_gate_idx]
        return ((z.amax(dim=1) - z.amin(dim=1)) < self.cfg.observations.flat_gate_range).float()

    # ------------------------------------------------------------------------------ VecEnv API

    def get_observations(self) -> TensorDict:
        return self._obs

    def set_commands(self, commands: torch.Tensor) -> None:
        """Fix every env's (v_x, v_y, yaw rate) command for its current episode (evaluation protocols).

        Only right after construction or a reset of every env (no physics step since): the observation is
        rebuilt with the new command in every history frame. Later resets sample commands as configured.
        """
        commands = torch.as_tensor(commands, dtype=torch.float32, device=self.device)
        if commands.shape != (self.num_envs, 3):
            raise ValueError(f"commands must be ({self.num_envs}, 3), got {tuple(commands.shape)}")
        if bool((self.sim_steps != 0).any()):
            raise RuntimeError("set_commands needs fresh episodes (call it before the first step)")
        self.commands = commands.clone()
        self._standing = commands.abs().sum(-1) == 0
        self._fresh = torch.ones_like(self._fresh)
        self._state = self._build_state(advance=False, reset_ids=torch.arange(self.num_envs, device=self.device))
        self._obs = self._compute_obs()

    def step(self, actions: torch.Tensor):
        # The step path's tensors are small (B x 29): torch's intra-op threads would only fight MuJoCo's
        # physics threads for the cores, so the step runs torch on one thread (restored afterwards).
        threads = torch.get_num_threads()
        if threads != 1 and self.device.type == "cpu":
            torch.set_num_threads(1)
        try:
            return self._step(actions)
        finally:
            if threads != 1 and self.device.type == "cpu":
                torch.set_num_threads(threads)

    def _step(self, actions: torch.Tensor):
        actions = actions.to(self.device, torch.float32)
        if actions.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must be ({self.num_envs}, {self.num_actions}), got {tuple(actions.shape)}")
        self.prev_actions = self.actions
        self.actions = actions.clamp(-self.cfg.action_clip, self.cfg.action_clip)
        targets = self.q0 + self.action_scale * self.actions  # stage 2: MuJoCo delays them per env (randomization.py)
        if self.cfg.gait_swing_amplitude > 0 and self.cfg.gait_period_s > 0:
            targets = targets + self._gait_prior()
        if self.dr is not None:
            self.dr.push(self.dt)
        # the targets go to the backend as they are on Warp (no host round trip), as float64 numpy to C MuJoCo
        self.sim.step(targets if self._on_device else targets.to("cpu", torch.float64).numpy())
        self.episode_length_buf += 1
        self.sim_steps += 1
        if self.cfg.gait_period_s > 0:
            self.gait_phase = torch.remainder(self.gait_phase + self.dt / self.gait_period(), 1.0)

        unstable = self._unstable()
        self._start_depth(self._depth_clock_tick() & ~unstable)
        s = self._build_state()

        # The step is scored against the command the policy observed when it acted; heading control then
        # updates the yaw command for the next observation (a new tensor: s.command keeps the observed one).
        terms_rew = torch.stack([f(s, self.cfg.rewards) for f in self._term_funcs])
        terms_rew *= self._term_scale[:, None]
        self._episode_sums += terms_rew
        rew = terms_rew.sum(dim=0)
        if self.cfg.only_positive_rewards:
            rew = rew.clamp(min=0.0)
        terms = {k: f(s, self.cfg.terminations) for k, f in TERMINATION_TABLE.items()}
        time_outs = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        failed = unstable.clone()
        for k, v in terms.items():
            if k in TIME_OUT_TERMS:
                time_outs |= v
            else:
                failed |= v
        dones = time_outs | failed
        time_outs &= ~failed
        rew = torch.where(unstable, torch.zeros_like(rew), rew)
        self._state = s

        # Every tensor handed out here is new: rsl-rl keeps references to them (and to the observations) until
        # its update, so nothing below may write into a returned tensor (tests/test_data_path.py checks it).
        extras = {"time_outs": time_outs, "unstable": unstable, "log": {}}
        reset_ids = dones.nonzero(as_tuple=False).flatten()
        terminal_amp = self._amp_obs() if self.cfg.observations.amp else None
        if terminal_amp is not None:
            extras["terminal_amp"] = terminal_amp
        if reset_ids.numel() > 0:
            self._log_episodes(reset_ids, terms, unstable, extras["log"])
            self._curriculum(reset_ids)
            self._reset_envs(reset_ids)
            self._state = self._build_state(advance=False, reset_ids=reset_ids)
        self._update_commands()  # after the rewards (scored on the observed command) and the resets
        self._compute_sensors(reset_ids)
        # without resets the state did not change since terminal_amp was computed: reuse it
        self._obs = self._compute_obs(amp=terminal_amp if reset_ids.numel() == 0 else None)
        return self._obs, rew, dones.float(), extras

    # ------------------------------------------------------------------------------ actions

    def _unstable(self) -> torch.Tensor:
        if self._on_device:  # read on the backend's device: only the per-env flags come to the host
            q, v = self.sim.array("qpos"), self.sim.array("qvel")
            bad_t = ~torch.isfinite(q).all(dim=1) | ~torch.isfinite(v).all(dim=1)
            bad = (bad_t | (v.abs().amax(dim=1) > self.cfg.max_joint_vel_sane)).cpu().numpy()
        else:
            qpos, qvel = self.np_qpos, self.np_qvel
            bad = ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(qvel).all(axis=1)
            bad |= np.abs(qvel).max(axis=1) > self.cfg.max_joint_vel_sane
        if self.sim.restarts_unstable:
            # C MuJoCo resets a sim whose state blew up (its 'simulation is unstable' warning) and restarts its
            # clock: a sim clock behind the env's episode clock gives that away.
            expected = self.sim_steps.cpu().numpy() * self.dt
            bad |= self.np_time < expected - 0.5 * self.cfg.robot.timestep
        if bad.any():
            ids = np.nonzero(bad)[0]
            self.unstable_count += len(ids)
            # Contain the damage before anything reads the state: reset to the standing keyframe now.
            self.sim.reset_keyframe(ids)
        return torch.from_numpy(bad).to(self.device)

    # ------------------------------------------------------------------------------ commands

    def _sample_commands(self, ids: torch.Tensor) -> None:
        cc = self.cfg.commands
        n = ids.numel()
        u = torch.rand(n, 3, generator=self.rng).to(self.device)
        lo = torch.tensor([cc.lin_vel_x[0], cc.lin_vel_y[0], cc.yaw_rate[0]], device=self.device)
        hi = torch.tensor([cc.lin_vel_x[1], cc.lin_vel_y[1], cc.yaw_rate[1]], device=self.device)
        cmd = lo + (hi - lo) * u
        stand = torch.rand(n, generator=self.rng).to(self.device) < cc.standing_fraction
        cmd[stand] = 0.0
        commands = self.commands.clone()  # never write into a tensor an MdpState or an observation may hold
        commands[ids] = cmd
        self.commands = commands
        self._standing[ids] = stand

    def _heading_error(self, pelvis_quat: torch.Tensor) -> torch.Tensor:
        """(B,) wrap(yaw - target heading) on terrain that steers, zeros elsewhere."""
        if not self.terrain.steer:
            return torch.zeros(self.num_envs, device=self.device)
        return wrap_to_pi(yaw_from_quat(pelvis_quat) - self.target_heading)

    def _update_commands(self) -> None:
        """Heading control (the next yaw-rate command steers toward the tile's heading) and, with
        ``CommandCfg.lane_gain``, lane control (the next v_y steers back to the tile's centre line); a new
        commands tensor."""
        cc = self.cfg.commands
        if not self.terrain.steer or not (cc.heading_control or cc.lane_gain is not None):
            return
        vy_cmd, yaw_cmd = self.commands[:, 1], self.commands[:, 2]
        if cc.heading_control:
            err = wrap_to_pi(self.target_heading - yaw_from_quat(self._pelvis_quat))
            yaw_cmd = torch.where(self._standing, 0.0, (cc.heading_gain * err).clamp(cc.yaw_rate[0], cc.yaw_rate[1]))
        if cc.lane_gain is not None:
            vy_lane = (-cc.lane_gain * self._lane_offset()).clamp(-cc.lane_max_vy, cc.lane_max_vy)
            vy_cmd = torch.where(self._standing, 0.0, vy_lane)
        self.commands = torch.stack([self.commands[:, 0], vy_cmd, yaw_cmd], dim=1)

    def _lane_offset(self) -> torch.Tensor:
        """(B,) signed lateral offset [m] of the pelvis from its tile's centre line (the spawn point's line along
        the heading; positive to the left of the heading)."""
        delta = self._pelvis_pos[:, :2] - self.spawn_pos[:, :2]
        h = self.target_heading
        return -delta[:, 0] * torch.sin(h) + delta[:, 1] * torch.cos(h)

    # ------------------------------------------------------------------------------ resets

    def _assign_tiles(self, ids: torch.Tensor, initial: bool = False) -> None:
        t = self.terrain
        n = ids.numel()
        if initial:
            self.levels[ids] = self._initial_levels(n)
            self.cols[ids] = torch.randint(0, t.num_cols, (n,), generator=self.rng).to(self.device)

    def _initial_levels(self, n: int) -> torch.Tensor:
        """(n,) levels drawn as at the first reset: uniform in [0, max_init_level] under the curriculum, else any."""
        t = self.terrain
        max_lvl = min(self.cfg.terrain.max_init_level, t.num_rows - 1) if t.curriculum else t.num_rows - 1
        return torch.randint(0, max_lvl + 1, (n,), generator=self.rng).to(self.device)

    def _episode_distances(self, ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(distance walked, |commanded planar velocity| x episode duration) [m] of the ``ids`` envs' running
        episodes: what the curriculum rule compares. Walked is the progress along the tile's heading where the
        terrain steers and ``TerrainCfg.progress_along_heading``, else the planar distance from the spawn point."""
        walked = self._progress(self._pelvis_pos[ids, :2], ids)
        if self._along_heading:
            walked = walked.clamp(min=0.0)
        # sim_steps, not episode_length_buf: rsl-rl randomises the latter at every learn() (init_at_random_ep_len)
        commanded = self.commands[ids, :2].norm(dim=-1) * self.sim_steps[ids].float() * self.dt
        return walked, commanded

    @property
    def _along_heading(self) -> bool:
        return bool(self.terrain.steer and self.cfg.terrain.progress_along_heading)

    def _progress(self, xy: torch.Tensor, ids: torch.Tensor | slice = slice(None)) -> torch.Tensor:
        """Signed progress along the tile's heading of the planar positions ``xy`` of the ``ids`` envs from their
        spawn points where the terrain steers and ``TerrainCfg.progress_along_heading``, else the planar
        distance from them [m]."""
        delta = xy - self.spawn_pos[ids, :2]
        if self._along_heading:
            h = self.target_heading[ids]
            return delta[:, 0] * torch.cos(h) + delta[:, 1] * torch.sin(h)
        return delta.norm(dim=-1)

    def _stalled(self, pelvis_xy: torch.Tensor) -> torch.Tensor | None:
        """(B,) envs closing a stall window short of its required progress (``TerminationParams.stall_window_s``);
        moves each closing env's reference to its current progress. None when the window is off."""
        p = self.cfg.terminations
        if p.stall_window_s is None:
            return None
        window = max(1, round(p.stall_window_s / self.dt))
        progress = self._progress(pelvis_xy)
        closing = (self.sim_steps > 0) & (self.sim_steps % window == 0)
        speed = self.commands[:, 0].clamp(min=0.0) if self._along_heading else self.commands[:, :2].norm(dim=-1)
        short = progress - self.stall_ref < p.stall_min_progress * speed * (window * self.dt)
        self.stall_ref = torch.where(closing, progress, self.stall_ref)
        return closing & short & (speed >= p.stall_min_command)

    def _curriculum(self, ids: torch.Tensor) -> None:
        t = self.terrain
        if not t.curriculum:
            # Without a curriculum, envs move to a random tile at every reset.
            n = ids.numel()
            self.levels[ids] = torch.randint(0, t.num_rows, (n,), generator=self.rng).to(self.device)
            self.cols[ids] = torch.randint(0, t.num_cols, (n,), generator=self.rng).to(self.device)
            return
        walked, commanded = self._episode_distances(ids)
        new = t.update_levels(self.levels[ids].cpu().numpy(), walked.cpu().numpy(), commanded.cpu().numpy(), self.np_rng)
        self.levels[ids] = torch.as_tensor(new, device=self.device, dtype=torch.long)

    def _reset_envs(self, ids: torch.Tensor) -> None:
        n = ids.numel()
        dev = self.device
        spawn, heading, origin_h = self.terrain_t.tile_info(self.levels[ids], self.cols[ids])
        yaw = heading + (torch.rand(n, generator=self.rng).to(dev) * 2 - 1) * self.cfg.init_yaw_noise
        self.spawn_pos[ids] = spawn
        self.target_heading[ids] = heading
        self.tile_origin_height[ids] = origin_h
        qpos = torch.zeros(n, self.model.nq, device=dev)
        qpos[:, :3] = spawn
        qpos[:, 2] += self.cfg.robot.init_height
        qpos[:, 3:7] = quat_from_yaw(yaw)
        noise = (torch.rand(n, 29, generator=self.rng).to(dev) * 2 - 1) * self.cfg.init_joint_noise
        qpos[:, self.qpos_j] = self.q0 + noise
        np_ids = ids.cpu().numpy()
        # the keyframe's integration state with these qpos / zero qvel / ctrl rows, then (stage 2) the new dynamics
        # before the forward pass, which then sees them
        self.sim.reset(np_ids, qpos.cpu().double().numpy(), np.zeros((n, self.model.nv)),
                       (self.q0 + noise).cpu().double().numpy(), before_forward=self.dr.reset if self.dr is not None else None)

        self.episode_length_buf[ids] = 0
        self.sim_steps[ids] = 0
        self.stall_ref[ids] = 0.0
        self.actions[ids] = 0.0
        self.prev_actions[ids] = 0.0
        self.air_time[ids] = 0.0
        self.contact_time[ids] = 0.0
        self.last_air_time[ids] = 0.0
        self.last_contact_time[ids] = 0.0
        self.last_contact[ids] = False
        self.gait_log[ids] = 0.0
        gait_phase = self.gait_phase.clone()
        if self.cfg.gait_mirror_start:  # left or right leg first, 1/2 each (EnvCfg.gait_mirror_start)
            gait_phase[ids] = 0.5 * (torch.rand(n, generator=self.rng) < 0.5).to(dev, gait_phase.dtype)
        else:
            gait_phase[ids] = 0.0
        self.gait_phase = gait_phase
        # A reset renders a fresh frame, then the camera runs at a random phase of its frame period (cameras are
        # not synchronised to the episode): every step then renders ~60 % of the envs, which the worker thread
        # overlaps with the reward pass, rather than all envs on 3 steps of 5 and none on the other 2.
        self.depth_clock[ids] = (torch.rand(n, generator=self.rng) * self.depth_period).to(dev)
        last_pos, last_vel, body_acc, last_dq, ddq = self._hist
        if self._on_device:  # the history lives on the backend's device: fill it from the backend's arrays
            rows = ids.to(self._sensor_device)
            last_pos[rows] = self.sim.array("xpos")[rows].float()
            last_dq[rows] = self.sim.array("qvel")[rows][:, self._dof_adr_dev].float()
            last_vel[rows], body_acc[rows], ddq[rows] = 0.0, 0.0, 0.0
        else:
            last_pos[np_ids] = self.np_xpos[np_ids]
            last_vel[np_ids] = 0.0
            body_acc[np_ids] = 0.0
            ddq[np_ids] = 0.0
            last_dq[np_ids] = self.np_qvel[np_ids][:, self.idx.dof_adr]
        # proprio_hist is not cleared here: the last observation handed out is a view of it (rsl-rl still holds
        # it); _compute_obs builds a new history and fills the reset envs' rows with their first frame.
        self._fresh[ids] = True
        self._sample_commands(ids)
        if self.obs_noise is not None:
            self.obs_noise.reset(ids)

    # ------------------------------------------------------------------------------ sensors, obs

    def _depth_clock_tick(self) -> torch.Tensor:
        """Advance every env's camera clock by one policy step; True where a new frame is due."""
        self.depth_clock += self.dt
        due = self.depth_clock >= self.depth_period - 1e-9
        self.depth_clock = torch.where(due, self.depth_clock - self.depth_period, self.depth_clock)
        return due

    def _start_depth(self, due: torch.Tensor) -> None:
        """Start rendering the frames of the ``due`` envs at their current camera poses on the worker thread.

        The poses are copied here: resets later in the step rewrite MuJoCo's bound camera arrays. Envs that
        reset in this step are rendered again at their new pose in ``_compute_sensors``; ``_join_depth`` collects.
        """
        if self._render_job is not None:  # a step that raised left its job behind: never run two kernels at once
            self._render_job[1].result()
            self._render_job = None
        if self.depth_cam is None or not bool(due.any()):
            return
        ids = due.cpu().nonzero(as_tuple=False).flatten()
        if self._on_device:  # rendered now, on the device (the poses are read before the resets move them)
            done = Future()
            done.set_result(self._warp_cam.render(*self._device_cameras(ids)))
            self._render_job = (ids, done)
            return
        np_ids = ids.numpy()
        pos = np.ascontiguousarray(self.np_cam_pos[np_ids, 0], np.float64)
        rot = np.ascontiguousarray(self.np_cam_mat[np_ids, 0].reshape(-1, 3, 3), np.float64)
        out = self._depth_stage[:len(np_ids)]
        self._render_job = (ids, self._render_pool.submit(self.depth_cam.render, pos, rot, out))

    def _compute_sensors(self, reset_ids: torch.Tensor) -> None:
        """Height scan of every env and depth frames of the reset envs at their new poses, then the worker's.

        The scan and the reset envs' frames run on the main thread with numba's serial kernels while the worker
        may still render (a serial kernel can run beside the worker's parallel one; two parallel kernels at
        once would abort numba's workqueue layer); the worker is joined last (``_join_depth``).
        """
        hm = self.terrain.heightmap
        busy = self._render_job is not None
        if self._scan_on and self._on_device:
            q = self.sim.array("qpos")
            drift = self.obs_noise.scan_xy_drift() if self.obs_noise is not None else None
            self._scan_held.copy_(self._torch_scan(q[:, :3], yaw_from_quat(q[:, 3:7].double()), drift=drift))
            self.scan_buf = self._scan_held.to(self.device, copy=True)
        elif self._scan_on:
            yaw = yaw_from_quat(torch.from_numpy(self.np_qpos[:, 3:7])).numpy()
            drift = self.obs_noise.scan_xy_drift() if self.obs_noise is not None else None
            height_scan(hm.heights, hm.cell_size, hm.origin, self.np_qpos[:, :3], yaw, self.scan_offsets,
                        self._scan_held.numpy(), drift=drift, parallel=False if busy else None)
            self.scan_buf = self._scan_held.to(self.device, copy=True)
        self._reset_frames = None
        if self.depth_cam is None or reset_ids.numel() == 0:
            return
        ids = reset_ids.cpu()
        if self._on_device:
            self._reset_frames = (ids, self._warp_cam.render(*self._device_cameras(ids)))
            return
        np_ids = ids.numpy()
        out = self._depth_reset_stage[:len(np_ids)]
        self.depth_cam.render(self.np_cam_pos[np_ids, 0], self.np_cam_mat[np_ids, 0].reshape(-1, 3, 3), out,
                              parallel=False if busy else None)
        self._reset_frames = (ids, out)

    def _join_depth(self) -> None:
        """Wait for the worker's frames and write them into the depth buffer, the reset envs' frames over them."""
        if self.depth_cam is None:
            return
        job, self._render_job = self._render_job, None
        rendered = []
        if job is not None:
            frames = job[1].result()  # a device render returns its frames, the numba one fills _depth_stage
            rendered.append(job[0])
            self._depth_held[job[0]] = frames if self._on_device else torch.from_numpy(self._depth_stage[:len(job[0])])
        if self._reset_frames is not None:  # after the worker's: a reset env's frame is the one at its new pose
            ids, frames = self._reset_frames
            self._depth_held[ids] = torch.as_tensor(frames, device=self._sensor_device)
            rendered.append(ids)
            self._reset_frames = None
        if not rendered:
            return
        if self.cfg.domain_rand.enabled:
            ids = torch.cat(rendered).unique()
            self._depth_held[ids] = degrade_depth(self._depth_held[ids], self.rng, self.depth_degrade)
        self.depth_buf = self._depth_held.to(self.device, copy=True)

    def close(self) -> None:
        """Stop the depth worker thread (the env is unusable afterwards)."""
        if self._render_pool is not None:
            if self._render_job is not None:
                self._render_job[1].result()
                self._render_job = None
            self._render_pool.shutdown(wait=True)
            self._render_pool = None

    def _frame(self) -> torch.Tensor:
        s = self._state
        ang, grav = s.torso_ang_vel, s.torso_gravity
        q, dq = s.q - self.q0, s.dq
        if self.obs_noise is not None:
            ang, grav, q, dq = self.obs_noise.proprio(ang, grav, q, dq)
        return torch.cat([ang, grav, q, dq, self.actions, self.commands], dim=-1)

    def _amp_obs(self) -> torch.Tensor:
        s = self._state
        return amp_descriptor(self._amp_root_height, self._pelvis_quat, self._pelvis_lin_vel_w, self._pelvis_ang_vel_w, s.q, s.dq, self.q0)

    def _compute_obs(self, amp: torch.Tensor | None = None) -> TensorDict:
        frame = self._frame()
        hist = torch.roll(self.proprio_hist, -1, dims=1)
        hist[:, -1] = frame
        fresh = self._fresh
        hist[fresh] = frame[fresh].unsqueeze(1).expand(-1, layout.HISTORY, -1)
        self._fresh[:] = False
        self.proprio_hist = hist
        s = self._state
        scan = self.scan_buf
        oc = self.cfg.observations
        if self.obs_noise is not None and self._scan_on:
            scan = self.obs_noise.scan(scan)
        priv = torch.cat(
            [quat_rotate_inverse(self._pelvis_quat, self._pelvis_lin_vel_w), s.root_height_terrain.unsqueeze(-1), s.foot_contact.float()],
            dim=-1,
        )
        obs = {"proprio": hist.reshape(self.num_envs, -1), "privileged": priv}
        if self._scan_on:
            obs["height_scan"] = scan
        if oc.amp:
            obs["amp"] = self._amp_obs() if amp is None else amp
        if self.cfg.gait_period_s > 0:
            phase = 2.0 * math.pi * self._leg_phases()
            obs["gait"] = torch.cat([torch.sin(phase), torch.cos(phase)], dim=-1)
        self._join_depth()  # the other groups were built while the worker rendered
        if self.depth_cam is not None:
            obs["depth"] = self.depth_buf
        return TensorDict(obs, batch_size=[self.num_envs], device=self.device)

    # ------------------------------------------------------------------------------ logging

    def _log_episodes(self, ids, terms, unstable, log) -> None:
        ep_s = self.sim_steps[ids].float().clamp(min=1) * self.dt
        means = (self._episode_sums[:, ids] / ep_s).mean(dim=1)
        self._episode_sums[:, ids] = 0.0
        for i, k in enumerate(self.active_terms):
            log[f"Episode_Reward/{k}"] = means[i]
        for k, v in terms.items():
            log[f"Episode_Termination/{k}"] = v[ids].float().mean()
        log["Episode_Termination/unstable_physics"] = unstable[ids].float().mean()
        log["Physics/unstable_resets_total"] = torch.tensor(float(self.unstable_count))
        # how far the ended episodes got against their commands: a policy that survives standing still shows here
        # (walked ~0) long before the curriculum does (docs/results.md, "the stall, diagnosed")
        walked, commanded = self._episode_distances(ids)
        log["Episode_Distance/walked_m"] = walked.mean()
        log["Episode_Distance/commanded_m"] = commanded.mean()
        # the step the policy takes (a shuffle survives and tracks, but spans no gap: docs/results.md 2i)
        touchdowns, swing_s = self.gait_log[ids].sum(dim=0)
        log["Gait/touchdowns_per_s"] = (self.gait_log[ids, 0] / ep_s).mean()
        log["Gait/swing_s"] = swing_s / touchdowns.clamp(min=1.0)
        log["Gait/step_length_m"] = walked.sum() / touchdowns.clamp(min=1.0)
        if self.terrain.curriculum:
            log["Curriculum/terrain_level"] = self.levels.float().mean()
            hist = torch.bincount(self.levels, minlength=self.terrain.num_rows).float() / self.num_envs
            for lvl in range(self.terrain.num_rows):
                log[f"Curriculum/level_{lvl}_fraction"] = hist[lvl]
            types = self._col_type[self.cols]
            for t in torch.unique(types).tolist():  # mean level of the envs on each terrain type's columns
                log[f"Curriculum/level_{self.terrain.map.type_names[t]}"] = self.levels[types == t].float().mean()

    # ------------------------------------------------------------------------------ checkpoint state

    STATE_FORMAT = 1
    """Version of the dict ``state_dict`` returns."""

    _EPISODE_TENSORS = (
        "episode_length_buf", "sim_steps", "actions", "prev_actions", "commands", "target_heading", "proprio_hist",
        "air_time", "contact_time", "last_air_time", "last_contact_time", "last_contact", "depth_clock", "spawn_pos",
        "tile_origin_height", "_standing", "_fresh", "gait_phase", "gait_log", "stall_ref",
    )  # fmt: skip
    """Per-env tensors that carry a running episode from one step to the next (restored by assignment)."""

    _LATER_EPISODE_TENSORS = ("gait_log", "stall_ref")
    """Episode tensors added after STATE_FORMAT 1 checkpoints were shipped: loading one without them zeroes them."""

    _BUILD_OUTPUTS = ("_pelvis_quat", "_pelvis_pos", "_pelvis_lin_vel_w", "_pelvis_ang_vel_w", "_amp_root_height")
    """Tensors ``_build_state`` sets beside the MdpState (saved with it when the env has them)."""

    _MDP_CONSTANTS = ("q0", "q_limits", "dq_max", "tau_max")
    """MdpState fields that are the env's constants (not saved: the loading env's own are used)."""

    def state_dict(self, episodes: bool = True) -> dict:
        """Everything a resumed run needs to continue this env exactly, as tensors and plain types (CPU copies).

        Always: the curriculum (every env's level and column), the env's torch and numpy generators and the
        unstable-reset count. With ``episodes`` (the default) also the running episodes: MuJoCo's integration
        state of every env (time, qpos, qvel, warm start, controls and their delay history, ...) and its per-env
        model fields (stage-2 dynamics and delays), the stage-2 draws and push clocks (``dr``) and scan drifts
        (``obs_noise``), the episode clocks (``episode_length_buf``, ``sim_steps``, which the curriculum reads),
        commands, headings, spawn points, gait timers and clock, camera clocks, the height scan and depth frames
        held between refreshes, the finite-difference history, the last MDP state and the observation handed out.
        Only call it between steps (``episodes=False`` is safe at any time, e.g. after an interrupt inside a step).
        """
        cpu = lambda t: t.detach().to("cpu", copy=True)  # noqa: E731
        state = {
            "format": self.STATE_FORMAT,
            "num_envs": self.num_envs,
            "curriculum": {"levels": cpu(self.levels), "cols": cpu(self.cols),
                           "grid": [int(self.terrain.num_rows), int(self.terrain.num_cols)],
                           "column_types": self._column_types()},
            "rng": {"torch": self.rng.get_state(), "numpy": self.np_rng.bit_generator.state},
            "unstable_count": int(self.unstable_count),
        }
        if not episodes:
            return state
        if self._render_job is not None or self._reset_frames is not None:
            raise RuntimeError("state_dict(episodes=True) needs the env between steps (a depth job is pending)")
        import dataclasses  # noqa: PLC0415

        ep = {name: cpu(getattr(self, name)) for name in self._EPISODE_TENSORS}
        ep["episode_sums"] = {k: cpu(v) for k, v in self.episode_sums.items()}
        for part in ("dr", "obs_noise"):
            if getattr(self, part, None) is not None:
                ep[part] = getattr(self, part).state_dict()
        ep["scan"] = cpu(self._scan_held)
        if self.depth_cam is not None:
            ep["depth"] = cpu(self._depth_held)
        ep["fd_history"] = [torch.as_tensor(a).detach().to("cpu", copy=True) for a in self._hist]
        if self._on_device:  # the carried support height lives on the device; the other fields are rebuilt
            self._state_buf.support[:] = self._support.cpu().numpy()
        ep["state_buffers"] = torch.from_numpy(self._state_buf.flat.copy())
        ep["mj_state"] = torch.from_numpy(self.sim.get_rows())
        ep["model_fields"] = {} if self.batch is None else {
            name: torch.from_numpy(np.array(self.batch.expanded(name), copy=True))
            for name in mujoco.batch.MODEL_FIELDS if self.batch.expanded(name) is not None}
        # observation groups that are views of a buffer saved above are stored once (as the buffer)
        ep["obs"] = {k: cpu(v) for k, v in self._obs.items() if self._obs_alias(k, v) is None}
        ep["obs_aliases"] = sorted(k for k, v in self._obs.items() if self._obs_alias(k, v) is not None)
        ep["mdp_state"] = {f.name: cpu(getattr(self._state, f.name)) for f in dataclasses.fields(self._state)
                           if f.name not in self._MDP_CONSTANTS and getattr(self._state, f.name) is not None}
        ep["build_outputs"] = {name: cpu(getattr(self, name)) for name in self._BUILD_OUTPUTS if hasattr(self, name)}
        state["episodes"] = ep
        return state

    _OBS_ALIASES = {
        "proprio": ("proprio_hist", lambda env: env.proprio_hist.reshape(env.num_envs, -1)),
        "height_scan": ("scan_buf", lambda env: env.scan_buf),
        "depth": ("depth_buf", lambda env: env.depth_buf),
    }
    """Observation groups that may be a view of an env buffer, by group: (buffer, the group rebuilt from it)."""

    def _obs_alias(self, key: str, value: torch.Tensor) -> str | None:
        """The buffer observation group ``key`` is a view of (same storage and values), or None."""
        if key not in self._OBS_ALIASES:
            return None
        buf = getattr(self, self._OBS_ALIASES[key][0])
        same = value.untyped_storage().data_ptr() == buf.untyped_storage().data_ptr() and value.numel() == buf.numel()
        return self._OBS_ALIASES[key][0] if same and torch.equal(value.reshape(buf.shape), buf) else None

    def _column_types(self) -> list[str]:
        """The terrain type name of each grid column."""
        names = self.terrain.map.type_names
        return [names[int(t)] for t in self.terrain.map.column_type]

    def _retype_columns(self, saved: list[str] | None) -> list[str]:
        """After a restored curriculum: the envs on columns whose terrain type differs from ``saved`` (the state's
        column types; None, a state saved before they were recorded, means the default shares on a grid, the only
        ones such a run could have had) start on a level drawn as at the first reset, since a level earned on
        another type says nothing of this one. Returns a note per change (none when the types match)."""
        own = self._column_types()
        if saved is None:
            saved = (terrains.allocate_columns(terrains.DEFAULT_PROPORTIONS, self.terrain.num_cols)
                     if self.cfg.terrain.kind == "grid" else own)
        if list(saved) == own:
            return []
        changed = torch.tensor([a != b for a, b in zip(saved, own)], device=self.device)
        ids = changed[self.cols].nonzero().squeeze(-1)
        self.levels[ids] = self._initial_levels(ids.numel())  # the columns stay: the new shares hold for these envs
        moved = ", ".join(f"{c}: {a} -> {b}" for c, (a, b) in enumerate(zip(saved, own)) if a != b)
        return [f"the curriculum levels of the {ids.numel()} envs on re-typed columns ({moved}): drawn as at the "
                f"first reset"]

    def _check_state(self, cur: dict, ep: dict | None) -> None:
        """Raise ValueError where a state_dict's curriculum or episodes do not fit this env."""
        def check(what: str, value, current) -> None:
            if tuple(value.shape) != tuple(current.shape) or (isinstance(current, torch.Tensor) and value.dtype != current.dtype):
                raise ValueError(f"env state {what}: {tuple(value.shape)} {value.dtype}, this env has "
                                 f"{tuple(current.shape)} {current.dtype} (another config?)")

        check("levels", cur["levels"], self.levels)
        check("cols", cur["cols"], self.cols)
        if ep is None:
            return
        for name in self._EPISODE_TENSORS:
            if name in ep or name not in self._LATER_EPISODE_TENSORS:
                check(name, ep[name], getattr(self, name))
        check("MuJoCo state", ep["mj_state"], self.sim.get_rows())
        if ep["model_fields"] and self.batch is None:
            raise ValueError("env state has per-env model fields (a stage-2 C-backend run); this env's backend has none")
        for name, value in ep["model_fields"].items():
            if name not in mujoco.batch.MODEL_FIELDS:
                raise ValueError(f"env state model field {name!r} is no MuJoCo model field")
            per_env = self.batch.expand(name)  # expanding keeps the values: the shared model's, per env
            if tuple(value.shape) != per_env.shape:
                raise ValueError(f"env state model field {name}: {tuple(value.shape)}, this env has {per_env.shape}")
        for part in ("dr", "obs_noise"):
            if (getattr(self, part, None) is None) != (part not in ep):
                raise ValueError(f"env state {'has' if part in ep else 'lacks'} the {part} state this env "
                                 f"{'lacks' if part in ep else 'has'} (stage-2 randomisation or noise switched)")
        groups = set(ep["obs"]) | set(ep["obs_aliases"])
        if groups != set(self._obs.keys()):
            raise ValueError(f"env state observation groups {sorted(groups)}, this env has {sorted(self._obs.keys())}")
        for k, v in ep["obs"].items():
            check(f"observation {k}", v, self._obs[k])

    def load_state_dict(self, state: dict) -> list[str]:
        """Restore what ``state_dict`` saved into this env (built with the same config and env count).

        Without running episodes in ``state`` (``episodes=False``) every env starts a new episode on its restored
        tile. Returns notes on what could not be restored (reward terms this env's config does not have, or lacks).
        Raises ValueError, before changing anything, if the state does not fit this env (env count, terrain grid,
        buffer shapes, stage-2 parts, observation groups).
        """
        if state.get("format") != self.STATE_FORMAT:
            raise ValueError(f"env state format {state.get('format')!r}, this env reads {self.STATE_FORMAT}")
        if state["num_envs"] != self.num_envs:
            raise ValueError(f"env state of {state['num_envs']} envs, this env has {self.num_envs}")
        cur = state["curriculum"]
        grid = [int(self.terrain.num_rows), int(self.terrain.num_cols)]
        if list(cur["grid"]) != grid:
            raise ValueError(f"env state of a {cur['grid'][0]} x {cur['grid'][1]} terrain grid, this env has {grid[0]} x {grid[1]}")
        ep = state.get("episodes")
        self._check_state(cur, ep)
        notes: list[str] = []
        dev = self.device

        def put(name: str, value: torch.Tensor) -> None:
            setattr(self, name, value.to(dev, copy=True))

        put("levels", cur["levels"])
        put("cols", cur["cols"])
        self.rng.set_state(state["rng"]["torch"].cpu())
        self.np_rng.bit_generator.state = state["rng"]["numpy"]
        self.unstable_count = int(state["unstable_count"])
        retyped = self._retype_columns(cur.get("column_types"))
        if ep is None or retyped:
            all_ids = torch.arange(self.num_envs, device=dev)
            with torch.inference_mode():  # as in a step: the buffers may be inference tensors of earlier steps
                self._reset_envs(all_ids)
                self._state = self._build_state(advance=False, reset_ids=all_ids)
                self._update_commands()
                self._compute_sensors(all_ids)
                self._obs = self._compute_obs()
            return retyped + ["running episodes (every env starts a new episode on its restored tile)"]

        import dataclasses  # noqa: PLC0415

        # MuJoCo first: per-env model fields (then their derived constants), then the integration state and the
        # position / velocity stages, as a step(stage=VEL) leaves them (the next step recomputes the rest).
        for name, value in ep["model_fields"].items():
            self.batch.expand(name)[...] = value.cpu().numpy()
        if ep["model_fields"]:
            self.batch.set_const()
        self.sim.set_rows(ep["mj_state"].cpu().numpy())

        for name in self._EPISODE_TENSORS:
            if name in self._LATER_EPISODE_TENSORS and name not in ep:
                notes.append(f"{name} (the checkpoint predates it: its running episodes start at 0)")
                getattr(self, name).zero_()
                continue
            put(name, ep[name])
        for part in ("dr", "obs_noise"):
            if part in ep:  # their state lives on the CPU
                getattr(self, part).load_state_dict({k: v.cpu() if isinstance(v, torch.Tensor) else v for k, v in ep[part].items()})
        for k, v in ep["episode_sums"].items():
            if k in self.episode_sums:
                self.episode_sums[k].copy_(v.to(dev))  # views of _episode_sums: written in place
        missing = sorted(set(self.episode_sums) - set(ep["episode_sums"]))
        extra = sorted(set(ep["episode_sums"]) - set(self.episode_sums))
        if missing:
            notes.append(f"episode reward sums of {missing} (terms the checkpoint lacks: they start at 0)")
        if extra:
            notes.append(f"the checkpoint's episode reward sums of {extra} (terms not active here)")
        self._scan_held.copy_(ep["scan"])
        self.scan_buf = self._scan_held.to(dev, copy=True)
        if self.depth_cam is not None:
            self._depth_held.copy_(ep["depth"])
            self.depth_buf = self._depth_held.to(dev, copy=True)
        for arr, value in zip(self._hist, ep["fd_history"], strict=True):
            if isinstance(arr, torch.Tensor):
                arr.copy_(value)
            else:
                np.copyto(arr, value.cpu().numpy())
        np.copyto(self._state_buf.flat, ep["state_buffers"].cpu().numpy())
        if self._on_device:
            self._support.copy_(torch.from_numpy(self._state_buf.support.copy()))
        obs = {k: v.to(dev, copy=True) for k, v in ep["obs"].items()}
        for k in ep["obs_aliases"]:
            obs[k] = self._OBS_ALIASES[k][1](self)
        self._obs = TensorDict(obs, batch_size=[self.num_envs], device=dev)
        fields = {f.name for f in dataclasses.fields(MdpState)} - set(self._MDP_CONSTANTS)
        required = {f.name for f in dataclasses.fields(MdpState) if f.default is dataclasses.MISSING} - set(self._MDP_CONSTANTS)
        if required <= set(ep["mdp_state"]) <= fields:  # the optional fields (None by default) are saved when set
            consts = {name: getattr(self, name) for name in self._MDP_CONSTANTS}
            self._state = MdpState(**{k: v.to(dev) for k, v in ep["mdp_state"].items()}, **consts)
        else:
            notes.append("the last MDP state (its fields changed; the next step rebuilds it)")
        if set(ep["build_outputs"]) == {name for name in self._BUILD_OUTPUTS if hasattr(self, name)}:
            for name, value in ep["build_outputs"].items():
                setattr(self, name, value.to(dev, copy=True))
        else:
            notes.append("the last state's pelvis pose and AMP height (the next step rebuilds them)")
        return notes
