"""Reference motion for AMP: file loaders, resampling to the policy rate, and the MotionLibrary.

Formats read (design decision 7):

* Unitree's LAFAN1-retarget CSV (``.csv``): no header, one row per frame at ``csv_fps`` (30 by default),
  36 columns = root position xyz [m], root quaternion **xyzw**, 29 joint angles [rad] in g1.JOINT_NAMES order.
* mjlab / BeyondMimic ``.npz``: ``fps``, ``joint_pos`` (T, J), ``body_pos_w`` (T, nb, 3), ``body_quat_w``
  (T, nb, 4) **wxyz**, and optionally ``joint_vel`` (T, J), ``body_lin_vel_w`` / ``body_ang_vel_w`` (T, nb, 3)
  and ``joint_names`` (J,). Body 0 is the root (pelvis). With ``joint_names`` the joints are picked and reordered
  by name into g1.JOINT_NAMES order (extra joints are dropped); without it J must be 29, already in that order.

Every clip is resampled to 50 Hz (the policy rate): positions and velocities linearly, the root orientation by
slerp. Velocities a file does not give come from central finite differences at the file's own rate (root linear
and angular velocity in the world frame). A broken file raises MotionFormatError naming the file and the problem.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch

from taga.common import g1
from taga.common.amp import AMP_DIM, amp_descriptor
from taga.common.math import quat_conj, quat_mul

POLICY_FPS = 50.0
"""Rate every clip is resampled to: the policy step (4 substeps of 5 ms)."""

CSV_COLUMNS = 3 + 4 + g1.NUM_JOINTS
MOTION_EXTENSIONS = (".csv", ".npz")


class MotionFormatError(ValueError):
    """A motion file that cannot be read: the message names the file and the problem."""

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


@dataclass
class MotionClip:
    """One reference clip at a fixed rate (float64 tensors, world frame, quaternions wxyz, joints in g1 order)."""

    name: str
    fps: float
    root_pos: torch.Tensor
    """(T, 3) root (pelvis) position; z is the height above the (flat) ground."""
    root_quat: torch.Tensor
    """(T, 4) root orientation, wxyz."""
    root_lin_vel: torch.Tensor
    """(T, 3) root linear velocity, world frame."""
    root_ang_vel: torch.Tensor
    """(T, 3) root angular velocity, world frame."""
    joint_pos: torch.Tensor
    """(T, 29) joint positions."""
    joint_vel: torch.Tensor
    """(T, 29) joint velocities."""

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    def amp_descriptors(self, default_joint_pos: torch.Tensor | None = None) -> torch.Tensor:
        """(T, 68) float32 AMP descriptors; the root height is the root z (reference clips are on flat ground)."""
        q0 = g1.default_joint_pos() if default_joint_pos is None else default_joint_pos
        return amp_descriptor(
            self.root_pos[:, 2],
            self.root_quat,
            self.root_lin_vel,
            self.root_ang_vel,
            self.joint_pos,
            self.joint_vel,
            q0.to(torch.float64),
        ).float()


# ------------------------------------------------------------------------------------------------- numerics
def _finite_difference(x: torch.Tensor, dt: float) -> torch.Tensor:
    """d/dt of (T, ...) samples: central differences inside, one-sided at the ends."""
    out = torch.empty_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / (2 * dt)
    out[0] = (x[1] - x[0]) / dt
    out[-1] = (x[-1] - x[-2]) / dt
    return out


def _quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (axis * angle) of (..., 4) unit quaternions wxyz (shortest rotation)."""
    q = torch.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = v.norm(dim=-1, keepdim=True)
    w = q[..., :1]
    angle = 2.0 * torch.atan2(s, w)
    factor = torch.where(s > 1e-12, angle / s.clamp_min(1e-12), 2.0 / w.clamp_min(1e-12))
    return v * factor


def _angular_velocity_world(quat: torch.Tensor, dt: float) -> torch.Tensor:
    """World-frame angular velocity of a (T, 4) wxyz quaternion track, by finite differences (q' = exp(w dt/2) q)."""
    out = torch.empty(quat.shape[0], 3, dtype=quat.dtype)
    out[1:-1] = _quat_to_rotvec(quat_mul(quat[2:], quat_conj(quat[:-2]))) / (2 * dt)
    out[0] = _quat_to_rotvec(quat_mul(quat[1], quat_conj(quat[0]))) / dt
    out[-1] = _quat_to_rotvec(quat_mul(quat[-1], quat_conj(quat[-2]))) / dt
    return out


def _make_continuous(quat: torch.Tensor) -> torch.Tensor:
    """Flip signs so consecutive quaternions lie in the same hemisphere (q and -q are the same rotation)."""
    step = torch.where((quat[1:] * quat[:-1]).sum(-1) < 0, -1.0, 1.0).to(quat.dtype)
    sign = torch.cat((torch.ones(1, dtype=quat.dtype), torch.cumprod(step, 0)))
    return quat * sign.unsqueeze(-1)


def _slerp(q0: torch.Tensor, q1: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation of (N, 4) unit quaternions (same hemisphere) at fractions a (N,)."""
    dot = (q0 * q1).sum(-1).clamp(-1.0, 1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    small = sin_theta < 1e-6
    w0 = torch.where(small, 1.0 - a, torch.sin((1.0 - a) * theta) / torch.where(small, 1.0, sin_theta))
    w1 = torch.where(small, a, torch.sin(a * theta) / torch.where(small, 1.0, sin_theta))
    q = w0.unsqueeze(-1) * q0 + w1.unsqueeze(-1) * q1
    return q / q.norm(dim=-1, keepdim=True)


def _resample_indices(num_frames: int, fps: float, out_fps: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each output time k / out_fps within the clip: source index i0, i0 + 1 and fraction a."""
    duration = (num_frames - 1) / fps
    n_out = int(math.floor(duration * out_fps + 1e-9)) + 1
    u = torch.arange(n_out, dtype=torch.float64) * (fps / out_fps)
    i0 = torch.floor(u + 1e-9).long().clamp(0, num_frames - 2)
    a = (u - i0.double()).clamp(0.0, 1.0)
    return i0, i0 + 1, a


def build_clip(
    name: str,
    fps: float,
    root_pos: np.ndarray | torch.Tensor,
    root_quat_wxyz: np.ndarray | torch.Tensor,
    joint_pos: np.ndarray | torch.Tensor,
    joint_vel: np.ndarray | torch.Tensor | None = None,
    root_lin_vel: np.ndarray | torch.Tensor | None = None,
    root_ang_vel: np.ndarray | torch.Tensor | None = None,
    out_fps: float = POLICY_FPS,
    source: str | os.PathLike | None = None,
) -> MotionClip:
    """Validate raw arrays at ``fps``, fill missing velocities by finite differences, resample to ``out_fps``."""
    where = source if source is not None else name
    t = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731
    arrays = {"root position": t(root_pos), "root quaternion": t(root_quat_wxyz), "joint positions": t(joint_pos)}
    optional = {"joint velocities": joint_vel, "root linear velocity": root_lin_vel, "root angular velocity": root_ang_vel}
    arrays.update({k: t(v) for k, v in optional.items() if v is not None})
    widths = {"root position": 3, "root quaternion": 4, "joint positions": g1.NUM_JOINTS, "joint velocities": g1.NUM_JOINTS,
              "root linear velocity": 3, "root angular velocity": 3}
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise MotionFormatError(where, f"frame rate must be a positive number, got {fps!r}")
    num_frames = arrays["root position"].shape[0] if arrays["root position"].dim() >= 1 else 0
    for key, arr in arrays.items():
        if arr.dim() != 2 or arr.shape[1] != widths[key]:
            raise MotionFormatError(where, f"{key} must have shape (T, {widths[key]}), got {tuple(arr.shape)}")
        if arr.shape[0] != num_frames:
            raise MotionFormatError(where, f"{key} has {arr.shape[0]} frames, the root position {num_frames}")
        bad = (~torch.isfinite(arr)).any(dim=1).nonzero().flatten()
        if bad.numel():
            raise MotionFormatError(where, f"{key} holds NaN or infinite values (first at frame {int(bad[0])})")
    if num_frames < 2:
        raise MotionFormatError(where, f"a clip needs at least 2 frames, got {num_frames}")
    quat = arrays["root quaternion"]
    norms = quat.norm(dim=-1)
    if (norms < 1e-6).any():
        raise MotionFormatError(where, f"zero root quaternion at frame {int((norms < 1e-6).nonzero()[0])}")
    quat = _make_continuous(quat / norms.unsqueeze(-1))

    dt = 1.0 / fps
    pos = arrays["root position"]
    jpos = arrays["joint positions"]
    jvel = arrays.get("joint velocities", None)
    lin = arrays.get("root linear velocity", None)
    ang = arrays.get("root angular velocity", None)
    jvel = _finite_difference(jpos, dt) if jvel is None else jvel
    lin = _finite_difference(pos, dt) if lin is None else lin
    ang = _angular_velocity_world(quat, dt) if ang is None else ang

    i0, i1, a = _resample_indices(num_frames, fps, out_fps)
    lerp = lambda x: x[i0] + a.unsqueeze(-1) * (x[i1] - x[i0])  # noqa: E731
    return MotionClip(
        name=name,
        fps=float(out_fps),
        root_pos=lerp(pos),
        root_quat=_slerp(quat[i0], quat[i1], a),
        root_lin_vel=lerp(lin),
        root_ang_vel=lerp(ang),
        joint_pos=lerp(jpos),
        joint_vel=lerp(jvel),
    )


# ------------------------------------------------------------------------------------------------ readers
def load_lafan_csv(path: str | os.PathLike, fps: float = 30.0, out_fps: float = POLICY_FPS) -> MotionClip:
    """Read a Unitree LAFAN1-retarget CSV (no header; root xyz, quaternion xyzw, 29 joints per row)."""
    path = Path(path)
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2, dtype=np.float64)
    except ValueError as err:
        raise MotionFormatError(path, f"not a numeric CSV with a constant column count ({err})") from None
    if data.shape[1] != CSV_COLUMNS:
        raise MotionFormatError(
            path,
            f"expected {CSV_COLUMNS} columns per row (root xyz 3, root quaternion xyzw 4, {g1.NUM_JOINTS} joint angles), "
            f"found {data.shape[1]}",
        )
    bad = (~np.isfinite(data)).any(axis=1).nonzero()[0]
    if bad.size:
        raise MotionFormatError(path, f"NaN or infinite values in row {int(bad[0])} (of {data.shape[0]})")
    quat_wxyz = data[:, [6, 3, 4, 5]]
    return build_clip(path.stem, fps, data[:, 0:3], quat_wxyz, data[:, 7:], out_fps=out_fps, source=path)


NPZ_REQUIRED_KEYS = ("fps", "joint_pos", "body_pos_w", "body_quat_w")
NPZ_OPTIONAL_KEYS = ("joint_vel", "body_lin_vel_w", "body_ang_vel_w", "joint_names")


def load_motion_npz(path: str | os.PathLike, out_fps: float = POLICY_FPS) -> MotionClip:
    """Read an mjlab / BeyondMimic motion .npz (root = body 0; quaternions wxyz)."""
    path = Path(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except Exception as err:  # noqa: BLE001 - numpy raises several types for a corrupt archive
        raise MotionFormatError(path, f"cannot read as a .npz archive ({err})") from None
    with npz:
        missing = [k for k in NPZ_REQUIRED_KEYS if k not in npz.files]
        if missing:
            raise MotionFormatError(path, f"missing key(s) {missing}; the file has {sorted(npz.files)}")
        data = {k: npz[k] for k in NPZ_REQUIRED_KEYS + NPZ_OPTIONAL_KEYS if k in npz.files}
    fps_arr = np.asarray(data["fps"], dtype=np.float64).reshape(-1)
    if fps_arr.size != 1:
        raise MotionFormatError(path, f"'fps' must be a single number, got shape {data['fps'].shape}")
    fps = float(fps_arr[0])

    joint_pos = np.asarray(data["joint_pos"], dtype=np.float64)
    joint_vel = np.asarray(data["joint_vel"], dtype=np.float64) if "joint_vel" in data else None
    if joint_pos.ndim != 2:
        raise MotionFormatError(path, f"'joint_pos' must be (T, J), got shape {joint_pos.shape}")
    if joint_vel is not None and joint_vel.shape != joint_pos.shape:
        raise MotionFormatError(path, f"'joint_vel' has shape {joint_vel.shape}, 'joint_pos' {joint_pos.shape}")
    if "joint_names" in data:
        names = [str(n) for n in np.asarray(data["joint_names"]).reshape(-1)]
        if len(names) != joint_pos.shape[1]:
            raise MotionFormatError(path, f"{len(names)} joint_names for {joint_pos.shape[1]} joint_pos columns")
        absent = [n for n in g1.JOINT_NAMES if n not in names]
        if absent:
            raise MotionFormatError(path, f"joint_names lacks G1 joint(s) {absent}")
        order = [names.index(n) for n in g1.JOINT_NAMES]
        joint_pos = joint_pos[:, order]
        joint_vel = joint_vel[:, order] if joint_vel is not None else None
    elif joint_pos.shape[1] != g1.NUM_JOINTS:
        raise MotionFormatError(
            path, f"'joint_pos' has {joint_pos.shape[1]} joints, expected {g1.NUM_JOINTS} (or give 'joint_names')"
        )

    def root(key: str, width: int) -> np.ndarray | None:
        if key not in data:
            return None
        arr = np.asarray(data[key], dtype=np.float64)
        if arr.ndim != 3 or arr.shape[1] < 1 or arr.shape[2] != width:
            raise MotionFormatError(path, f"'{key}' must be (T, num_bodies, {width}), got shape {arr.shape}")
        return arr[:, 0]

    return build_clip(
        path.stem,
        fps,
        root("body_pos_w", 3),
        root("body_quat_w", 4),
        joint_pos,
        joint_vel=joint_vel,
        root_lin_vel=root("body_lin_vel_w", 3),
        root_ang_vel=root("body_ang_vel_w", 3),
        out_fps=out_fps,
        source=path,
    )


def load_motion(path: str | os.PathLike, csv_fps: float = 30.0, out_fps: float = POLICY_FPS) -> MotionClip:
    """Read one motion file, by extension (.csv: LAFAN1 retarget, .npz: mjlab / BeyondMimic)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"motion file not found: {path}")
    ext = path.suffix.lower()
    if ext == ".csv":
        return load_lafan_csv(path, fps=csv_fps, out_fps=out_fps)
    if ext == ".npz":
        return load_motion_npz(path, out_fps=out_fps)
    raise MotionFormatError(path, f"unknown motion file extension {path.suffix!r} (expected one of {MOTION_EXTENSIONS})")


def find_motion_files(paths: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """Expand directories (their .csv / .npz files, sorted) and keep files as given."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in MOTION_EXTENSIONS)
            if not found:
                raise MotionFormatError(p, f"directory holds no motion files ({', '.join(MOTION_EXTENSIONS)})")
            files += found
        elif p.exists():
            files.append(p)
        else:
            raise FileNotFoundError(f"motion path not found: {p}")
    return files


# ------------------------------------------------------------------------------------------------ writers
def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename: nothing half-written is left behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            write(f)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_lafan_csv(
    path: str | os.PathLike,
    root_pos: np.ndarray | torch.Tensor,
    root_quat_wxyz: np.ndarray | torch.Tensor,
    joint_pos: np.ndarray | torch.Tensor,
    decimals: int = 6,
) -> Path:
    """Write a LAFAN1-retarget style CSV (no header; root xyz, quaternion xyzw, 29 joints) atomically."""
    pos = np.asarray(root_pos, dtype=np.float64)
    quat = np.asarray(root_quat_wxyz, dtype=np.float64)
    joints = np.asarray(joint_pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or quat.shape != (pos.shape[0], 4) or joints.shape != (pos.shape[0], g1.NUM_JOINTS):
        raise ValueError(
            f"write_lafan_csv needs (T, 3), (T, 4), (T, {g1.NUM_JOINTS}) arrays, got {pos.shape}, {quat.shape}, {joints.shape}"
        )
    rows = np.concatenate([pos, quat[:, [1, 2, 3, 0]], joints], axis=1)
    path = Path(path)
    _atomic_write(path, lambda f: np.savetxt(f, rows, delimiter=",", fmt=f"%.{decimals}f"))
    return path


# ------------------------------------------------------------------------------------------------ library
class MotionLibrary:
    """All reference clips at 50 Hz, with their AMP descriptors, for sampling discriminator pairs."""

    def __init__(
        self,
        paths: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
        clips: Sequence[MotionClip] | None = None,
        csv_fps: float = 30.0,
        device: str | torch.device = "cpu",
    ) -> None:
        """Load clips from files / directories (``paths``) and / or take ready ``clips``."""
        self.device = torch.device(device)
        self.clips: list[MotionClip] = list(clips or [])
        if paths is not None:
            self.files = find_motion_files(paths)
            self.clips += [load_motion(f, csv_fps=csv_fps) for f in self.files]
        else:
            self.files = []
        if not self.clips:
            raise ValueError("MotionLibrary needs at least one clip")
        for clip in self.clips:
            if abs(clip.fps - POLICY_FPS) > 1e-9:
                raise ValueError(f"clip {clip.name!r} is at {clip.fps} fps, the library expects {POLICY_FPS}")
        descriptors = [c.amp_descriptors() for c in self.clips]
        self.descriptors = torch.cat(descriptors).to(self.device)
        """(sum T, 68) descriptors of all clips, back to back."""
        starts, offset = [], 0
        for d in descriptors:
            starts.append(torch.arange(offset, offset + d.shape[0] - 1))
            offset += d.shape[0]
        self.pair_starts = torch.cat(starts).to(self.device)
        """Rows t of ``descriptors`` whose t + 1 belongs to the same clip."""

    @property
    def num_clips(self) -> int:
        return len(self.clips)

    @property
    def total_duration(self) -> float:
        return sum(c.duration for c in self.clips)

    def sample_amp_pairs(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(n, 136) pairs (s_t, s_{t+1}) of consecutive 50 Hz frames of one clip, uniform over all such pairs."""
        gen_device = generator.device if generator is not None else self.device
        k = torch.randint(0, self.pair_starts.numel(), (n,), generator=generator, device=gen_device).to(self.device)
        t = self.pair_starts[k]
        return torch.cat((self.descriptors[t], self.descriptors[t + 1]), dim=-1)

    def animated_entries(self, min_std: float) -> torch.Tensor:
        """(AMP_DIM,) 1.0 where the descriptor entry varies over the library's frames (std > min_std), else 0.0."""
        return (self.descriptors.std(dim=0) > min_std).float()

    def __repr__(self) -> str:
        return f"MotionLibrary({self.num_clips} clips, {self.total_duration:.1f} s, {AMP_DIM}-dim descriptors)"
