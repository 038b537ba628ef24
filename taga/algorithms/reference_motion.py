"""The default AMP reference set: kinematic walking clips generated from published human gait kinematics.

The paper's reference data (retargeted AMASS) cannot ship with the code, so TAGA trains out of the box on
clips generated here and written as LAFAN1-style CSV (30 fps), read back through the same loader as any other
motion file (taga.algorithms.motion).

Construction (see docs/objectives.md for its limits):

* Sagittal hip flexion, knee flexion and ankle dorsiflexion of one normal human gait cycle (heel strike at 0 %),
  approximated from the textbook curves of normal walking (e.g. Winter's normal-cadence data; values read off
  at 5 % steps, rounded to whole degrees) and smoothed by a truncated Fourier series (NUM_HARMONICS).
* Cadence and stride by dynamic similarity (equal Froude number v^2 / (g l)): a robot speed v maps to a human
  speed v sqrt(l_h / l_r), whose cadence comes from a linear cadence-speed fit of normal walking; the robot's
  cadence is that cadence times sqrt(l_h / l_r), its step length v / cadence. Knee flexion and foot pitch scale
  with the dimensionless step length relative to the curves' own (REFERENCE_HUMAN_SPEED). The hip excursion is
  scaled separately, by the factor (found by bisection) at which the stance foot does not slide at mid-stance
  (10-40 % of the cycle, foot flat): there the ankle moves backward relative to the pelvis at the walking speed.
* The curves are added to the G1 default (bent-knee) pose. The human hip angle is taken relative to a pelvis with
  PELVIC_TILT_DEG anterior tilt (the robot's pelvis stays upright) and the ankle is set so that the foot's pitch
  follows the human foot's pitch (flat at mid-stance). Right leg half a cycle after the left; arms swing in
  antiphase with the legs (elbow flexing on the forward swing); a small pelvis yaw follows the legs and the waist
  counter-rotates.
* Pelvis height from sagittal forward kinematics of the G1 leg (URDF offsets below): the lower of the two feet
  touches the ground, which gives the gait's vertical bob (smoothed by HEIGHT_HARMONICS harmonics). The root moves
  forward at the clip's speed.
"""

from __future__ import annotations

import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taga.common import g1
from taga.algorithms.motion import write_lafan_csv

# ------------------------------------------------------------------------------ human gait (degrees, 0..95 %)
GAIT_PERCENT = np.arange(0, 100, 5)
HIP_FLEXION_DEG = np.array(
    [30, 29, 27, 24, 20, 15, 11, 6, 2, -4, -8, -10, -6, 3, 14, 23, 29, 33, 34, 32], dtype=np.float64
)
KNEE_FLEXION_DEG = np.array(
    [3, 10, 15, 18, 16, 12, 8, 5, 4, 6, 11, 20, 33, 48, 60, 62, 55, 40, 22, 8], dtype=np.float64
)
ANKLE_DORSIFLEXION_DEG = np.array(
    [0, -5, -3, 1, 4, 6, 7, 8, 9, 10, 7, 0, -12, -18, -12, -5, -1, 1, 1, 0], dtype=np.float64
)
NUM_HARMONICS = 5
"""Fourier harmonics kept for each joint curve."""

PELVIC_TILT_DEG = 10.0
"""Anterior pelvic tilt of the human data's pelvis frame (the hip angle is thigh relative to pelvis)."""

HUMAN_LEG_LENGTH = 0.90
"""Hip height of the adult whose gait the curves describe [m]."""

REFERENCE_HUMAN_SPEED = 1.35
"""Walking speed of the key-point curves (normal cadence) [m/s]."""

ARM_SWING_GAIN = 0.5
"""Shoulder pitch swing per unit (scaled) hip flexion swing (about +-11 deg at unit excursion scale)."""

ELBOW_GAIN = 0.5
"""Extra elbow flexion per unit forward shoulder swing."""

PELVIS_YAW_GAIN = 0.15
"""Pelvis yaw per unit (scaled) left-right hip flexion difference (about +-3 deg at unit excursion scale)."""


def human_cadence(speed: float) -> float:
    """Steps per minute of normal human walking at ``speed`` [m/s] (linear fit, about 80 at 0.5 and 117 at 1.5)."""
    return 59.0 + 39.0 * speed


def _fourier_fit(values: np.ndarray, num_harmonics: int, phase: np.ndarray | None = None) -> np.ndarray:
    """Least-squares coefficients [a0, a1, b1, ..., an, bn] of a periodic curve sampled at ``phase`` in [0, 1)
    (default: GAIT_PERCENT / 100)."""
    phase = GAIT_PERCENT / 100.0 if phase is None else phase
    return np.linalg.lstsq(_fourier_basis(phase, num_harmonics), values, rcond=None)[0]


def _fourier_basis(phase: np.ndarray, num_harmonics: int) -> np.ndarray:
    cols = [np.ones_like(phase)]
    for k in range(1, num_harmonics + 1):
        cols += [np.cos(2 * np.pi * k * phase), np.sin(2 * np.pi * k * phase)]
    return np.stack(cols, axis=-1)


_COEFFS = {
    "hip": _fourier_fit(HIP_FLEXION_DEG, NUM_HARMONICS),
    "knee": _fourier_fit(KNEE_FLEXION_DEG, NUM_HARMONICS),
    "ankle": _fourier_fit(ANKLE_DORSIFLEXION_DEG, NUM_HARMONICS),
}


def human_gait_angles(phase: np.ndarray) -> dict[str, np.ndarray]:
    """Smoothed hip flexion, knee flexion, ankle dorsiflexion [rad] at gait phases in [0, 1) (heel strike at 0)."""
    basis = _fourier_basis(np.asarray(phase, dtype=np.float64) % 1.0, NUM_HARMONICS)
    return {name: np.deg2rad(basis @ c) for name, c in _COEFFS.items()}


# ------------------------------------------------------------------ G1 sagittal leg (g1_29dof_rev_1_0.urdf)
HIP_PITCH_OFFSET_Z = -0.1027
"""Pelvis origin -> hip pitch joint, z [m]."""
_HIP_ROLL_PITCH = -0.1749  # the hip roll/yaw links are pitched by this in the URDF; the knee undoes it


def _rot_y(theta: np.ndarray | float, x: np.ndarray | float, z: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate sagittal (x, z) vectors about +y by theta (URDF / MuJoCo convention: +theta swings -z toward -x)."""
    c, s = np.cos(theta), np.sin(theta)
    return c * x + s * z, -s * x + c * z


# hip pitch joint -> knee joint at zero hip angles, in the hip pitch frame: hip roll origin, then hip yaw and knee
# origins in the pitched roll frame.
_tx, _tz = _rot_y(_HIP_ROLL_PITCH, 0.025001 - 0.078273, -0.12412 - 0.17734)
THIGH_VECTOR = (float(_tx), float(_tz - 0.030465))
SHANK_VECTOR = (0.0, -0.30001)
"""Knee joint -> ankle pitch joint [m]."""
ANKLE_ROLL_OFFSET_Z = -0.017558
"""Ankle pitch joint -> ankle roll joint [m]."""
SOLE_POINTS = ((-0.05, -0.035), (0.12, -0.035))
"""Heel and toe contact points in the ankle roll frame (sphere centres at z -0.03, radius 0.005) [m]."""

_L = g1.JOINT_NAMES.index
LEGS = {
    side: (_L(f"{side}_hip_pitch_joint"), _L(f"{side}_knee_joint"), _L(f"{side}_ankle_pitch_joint"))
    for side in ("left", "right")
}


def sole_depth(joint_pos: np.ndarray) -> dict[str, np.ndarray]:
    """Per leg, the depth below the pelvis origin of its lowest sole point [m] (pelvis upright, hip roll/yaw 0)."""
    joint_pos = np.asarray(joint_pos, dtype=np.float64)
    out = {}
    for side, (ih, ik, ia) in LEGS.items():
        qh, qk, qa = joint_pos[..., ih], joint_pos[..., ik], joint_pos[..., ia]
        _, z_knee = _rot_y(qh, *THIGH_VECTOR)
        _, z_ankle = _rot_y(qh + qk, *SHANK_VECTOR)
        foot = qh + qk + qa
        _, z_roll = _rot_y(foot, 0.0, ANKLE_ROLL_OFFSET_Z)
        z_sole = np.minimum(*(_rot_y(foot, px, pz)[1] for px, pz in SOLE_POINTS))
        out[side] = -(HIP_PITCH_OFFSET_Z + z_knee + z_ankle + z_roll + z_sole)
    return out


def pelvis_height(joint_pos: np.ndarray) -> np.ndarray:
    """Pelvis height above flat ground with the lower foot on it [m]."""
    depth = sole_depth(joint_pos)
    return np.maximum(depth["left"], depth["right"])


# ------------------------------------------------------------------------------------------------- gaits
ROBOT_LEG_LENGTH = float(pelvis_height(g1.default_joint_pos().numpy()) + HIP_PITCH_OFFSET_Z)
"""Hip joint height of the G1 in its default pose [m] (about 0.65)."""


@dataclass(frozen=True)
class GaitParams:
    """Timing and size of a generated walk."""

    speed: float
    """Forward speed of the root [m/s]."""
    step_frequency: float
    """Steps per second (two steps per gait cycle)."""
    step_length: float
    """speed / step_frequency [m]."""
    amplitude: float
    """Scale of the human knee flexion and foot pitch excursions (dimensionless step length ratio)."""
    hip_amplitude: float
    """Scale of the human hip flexion excursion (no slip at mid-stance); arm swing and pelvis yaw follow it."""

    @property
    def stride_frequency(self) -> float:
        """Gait cycles per second (the frequency of one joint's oscillation)."""
        return 0.5 * self.step_frequency


def leg_angles(phase: np.ndarray, amplitude: float, hip_amplitude: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """G1 (hip pitch, knee, ankle pitch) of one leg at gait phases: the default pose plus scaled human curves."""
    ang = human_gait_angles(phase)
    q0 = g1.DEFAULT_JOINT_POS
    thigh = ang["hip"] - math.radians(PELVIC_TILT_DEG)  # thigh angle from vertical, forward > 0
    foot = -thigh + ang["knee"] - ang["ankle"]  # human foot pitch, toe down > 0
    hip = q0["left_hip_pitch_joint"] - hip_amplitude * thigh  # G1 hip pitch > 0 swings the leg back
    knee = q0["left_knee_joint"] + amplitude * ang["knee"]  # knee > 0 flexes
    foot0 = q0["left_hip_pitch_joint"] + q0["left_knee_joint"] + q0["left_ankle_pitch_joint"]
    ankle = foot0 + amplitude * foot - hip - knee  # G1 foot pitch = hip + knee + ankle pitch
    return hip, knee, ankle


def ankle_x(hip: np.ndarray, knee: np.ndarray) -> np.ndarray:
    """Forward position of the ankle pitch joint relative to the hip pitch joint [m]."""
    x_knee, _ = _rot_y(hip, *THIGH_VECTOR)
    x_ankle, _ = _rot_y(hip + knee, *SHANK_VECTOR)
    return x_knee + x_ankle


MID_STANCE = (0.10, 0.40)
"""Gait phases of foot flat, over which the stance foot must not slide."""


def _no_slip_hip_amplitude(speed: float, stride_frequency: float, amplitude: float) -> float:
    """Hip excursion scale at which the mid-stance ankle moves backward relative to the pelvis at ``speed``."""
    phases = np.array(MID_STANCE)
    window = (phases[1] - phases[0]) / stride_frequency

    def backward_speed(hip_amplitude: float) -> float:
        hip, knee, _ = leg_angles(phases, amplitude, hip_amplitude)
        x = ankle_x(hip, knee)
        return float(x[0] - x[1]) / window

    lo, hi = 0.0, 3.0
    if backward_speed(hi) < speed:
        raise ValueError(f"no hip excursion up to {hi}x the human one walks at {speed} m/s without slipping")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if backward_speed(mid) < speed else (lo, mid)
    return 0.5 * (lo + hi)


def step_frequency(speed):
    """Steps per second of a G1 walk at ``speed`` [m/s] by dynamic similarity (see the module docstring); a float or
    a tensor of speeds. The gait clock's period can follow it (EnvCfg.gait_period_from_reference)."""
    ratio = math.sqrt(HUMAN_LEG_LENGTH / ROBOT_LEG_LENGTH)
    return human_cadence(speed * ratio) / 60.0 * ratio


def gait_params(speed: float) -> GaitParams:
    """Cadence, step length and excursion scales of a G1 walk at ``speed`` (see the module docstring)."""
    if speed <= 0:
        raise ValueError(f"walking speed must be positive, got {speed}")
    frequency = step_frequency(speed)
    step_length = speed / frequency
    ref_step = REFERENCE_HUMAN_SPEED / (human_cadence(REFERENCE_HUMAN_SPEED) / 60.0)
    amplitude = (step_length / ROBOT_LEG_LENGTH) / (ref_step / HUMAN_LEG_LENGTH)
    return GaitParams(
        speed=speed,
        step_frequency=frequency,
        step_length=step_length,
        amplitude=amplitude,
        hip_amplitude=_no_slip_hip_amplitude(speed, 0.5 * frequency, amplitude),
    )


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    zeros = np.zeros_like(yaw)
    return np.stack((np.cos(0.5 * yaw), zeros, zeros, np.sin(0.5 * yaw)), axis=-1)


HEIGHT_HARMONICS = 6
"""Harmonics (of the stride frequency) kept of the pelvis height over a cycle: a smooth bob without the kinks of
the max over two legs (the lower foot stays within about 1 cm of the ground)."""


def _walk_pose(p: GaitParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (T, 29) and pelvis yaw (T,) of a walk at times t."""
    hip_mean = math.radians(_COEFFS["hip"][0])
    q = np.tile(g1.default_joint_pos().numpy().astype(np.float64), (t.size, 1))
    hip_flex = {}
    for side, offset in (("left", 0.0), ("right", 0.5)):
        phase = p.stride_frequency * t + offset
        hip_flex[side] = human_gait_angles(phase)["hip"]
        q[:, list(LEGS[side])] = np.stack(leg_angles(phase, p.amplitude, p.hip_amplitude), axis=-1)
        shoulder = ARM_SWING_GAIN * p.hip_amplitude * (hip_flex[side] - hip_mean)  # arm back (> 0), leg forward
        q[:, _L(f"{side}_shoulder_pitch_joint")] += shoulder
        q[:, _L(f"{side}_elbow_joint")] -= ELBOW_GAIN * shoulder  # more flexion on the forward swing
    yaw = -PELVIS_YAW_GAIN * p.hip_amplitude * 0.5 * (hip_flex["left"] - hip_flex["right"])  # left leg fwd: yaw right
    q[:, _L("waist_yaw_joint")] -= yaw  # the torso keeps facing forward
    return q, yaw


def walk_clip(speed: float, duration: float, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A straight walk: (root_pos (T, 3), root_quat wxyz (T, 4), joint_pos (T, 29)) sampled at ``fps``."""
    p = gait_params(speed)
    t = np.arange(int(round(duration * fps)) + 1) / fps
    q, yaw = _walk_pose(p, t)
    grid = np.arange(512) / 512.0  # one gait cycle
    height = _fourier_fit(pelvis_height(_walk_pose(p, grid / p.stride_frequency)[0]), HEIGHT_HARMONICS, grid)
    z = _fourier_basis((p.stride_frequency * t) % 1.0, HEIGHT_HARMONICS) @ height
    root = np.stack((speed * t, np.zeros_like(t), z), axis=-1)
    return root, _yaw_quat(yaw), q


def stand_clip(duration: float, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standing still in the default pose."""
    n = int(round(duration * fps)) + 1
    q = np.tile(g1.default_joint_pos().numpy().astype(np.float64), (n, 1))
    root = np.zeros((n, 3))
    root[:, 2] = pelvis_height(q)
    return root, _yaw_quat(np.zeros(n)), q


DEFAULT_WALK_SPEEDS = (0.5, 1.0, 1.5)
"""Speeds of the default walking clips [m/s]."""
WALK_DURATION = 8.0
STAND_DURATION = 4.0
CSV_FPS = 30.0


def default_clip_names() -> list[str]:
    """File stems of the default set."""
    return [f"walk_{v:.1f}".replace(".", "p") for v in DEFAULT_WALK_SPEEDS] + ["stand"]


def generate_default_motions(out_dir: str | Path) -> list[Path]:
    """Write the default reference set as LAFAN1-style CSV (30 fps) into ``out_dir``; returns the files."""
    out_dir = Path(out_dir)
    names = default_clip_names()
    clips = [walk_clip(v, WALK_DURATION, CSV_FPS) for v in DEFAULT_WALK_SPEEDS] + [stand_clip(STAND_DURATION, CSV_FPS)]
    return [write_lafan_csv(out_dir / f"{name}.csv", *clip) for name, clip in zip(names, clips)]


SHIPPED_MOTION_DIR = Path(__file__).resolve().parents[1] / "resources" / "motions"
"""Where the repository keeps the generated default set (taga/resources/motions)."""


def default_motion_dir() -> Path:
    """The shipped default set, or, where it is missing (e.g. a package install without it), a copy generated now
    into a temporary folder (rewritten on every call, atomically, so it never goes stale)."""
    if all((SHIPPED_MOTION_DIR / f"{n}.csv").is_file() for n in default_clip_names()):
        return SHIPPED_MOTION_DIR
    cache = Path(tempfile.gettempdir()) / "taga_default_motions"
    generate_default_motions(cache)
    return cache


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else SHIPPED_MOTION_DIR
    for f in generate_default_motions(target):
        print(f)
