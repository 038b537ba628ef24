"""Reference motion: the CSV / npz loaders, resampling, MotionLibrary pairs, and the default generated set."""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch

from taga.algorithms import reference_motion as ref
from taga.algorithms.motion import (
    MotionFormatError,
    MotionLibrary,
    build_clip,
    load_lafan_csv,
    load_motion,
    write_lafan_csv,
)
from taga.common import g1
from taga.common.amp import AMP_HEIGHT, AMP_JOINT_POS, AMP_LIN_VEL
from taga.common.math import quat_from_yaw, quat_rotate_inverse, yaw_from_quat


def _yaw_quat_np(yaw: np.ndarray) -> np.ndarray:
    return quat_from_yaw(torch.as_tensor(yaw, dtype=torch.float64)).numpy()


def _linear_clip(fps: float, seconds: float):
    """Root moving at (0.3, -0.2, 0) m/s and yawing at 0.6 rad/s; joint k = 0.01 k + 0.5 t, joint 0 = t^2."""
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    root = np.stack((0.1 + 0.3 * t, -0.2 * t, np.full_like(t, 0.75)), axis=-1)
    quat = _yaw_quat_np(0.6 * t)
    joints = 0.01 * np.arange(g1.NUM_JOINTS)[None, :] + 0.5 * t[:, None]
    joints[:, 0] = t**2
    return t, root, quat, joints


def test_csv_loader_resamples_to_50hz(tmp_path):
    _, root, quat, joints = _linear_clip(30.0, 1.0)
    path = write_lafan_csv(tmp_path / "lin.csv", root, quat, joints)
    assert np.loadtxt(path, delimiter=",").shape == (31, 36)
    clip = load_motion(path)
    assert clip.fps == 50.0 and clip.num_frames == 51 and clip.name == "lin"
    t = torch.arange(51, dtype=torch.float64) / 50.0
    tol = 2e-6  # the CSV keeps 6 decimals
    torch.testing.assert_close(clip.root_pos[:, 0], 0.1 + 0.3 * t, atol=tol, rtol=0)
    torch.testing.assert_close(clip.root_pos[:, 1], -0.2 * t, atol=tol, rtol=0)
    torch.testing.assert_close(yaw_from_quat(clip.root_quat), 0.6 * t, atol=1e-5, rtol=0)  # slerp is exact here
    torch.testing.assert_close(clip.root_lin_vel, torch.tensor([0.3, -0.2, 0.0]).expand(51, 3).double(), atol=1e-4, rtol=0)
    torch.testing.assert_close(clip.root_ang_vel, torch.tensor([0.0, 0.0, 0.6]).expand(51, 3).double(), atol=1e-4, rtol=0)
    torch.testing.assert_close(clip.joint_pos[:, 5], 0.05 + 0.5 * t, atol=tol, rtol=0)
    torch.testing.assert_close(clip.joint_vel[:, 5], torch.full((51,), 0.5, dtype=torch.float64), atol=1e-4, rtol=0)
    # Positions are interpolated linearly between source frames: t^2 at t = 0.04 s (source frame 1.2)
    assert clip.joint_pos[2, 0].item() == pytest.approx(0.8 * (1 / 30) ** 2 + 0.2 * (2 / 30) ** 2, abs=tol)
    assert clip.joint_pos[5, 0].item() == pytest.approx(0.1**2, abs=tol)  # source frame 3 exactly
    # The descriptor carries the root height and the velocity in the pelvis frame
    desc = clip.amp_descriptors()
    assert desc.shape == (51, 68)
    torch.testing.assert_close(desc[:, AMP_HEIGHT].squeeze(-1), torch.full((51,), 0.75), atol=1e-5, rtol=0)
    body_vel = quat_rotate_inverse(clip.root_quat, torch.tensor([0.3, -0.2, 0.0], dtype=torch.float64).expand(51, 3))
    torch.testing.assert_close(desc[:, AMP_LIN_VEL], body_vel.float(), atol=1e-4, rtol=0)
    torch.testing.assert_close(desc[:, AMP_JOINT_POS], (clip.joint_pos - g1.default_joint_pos().double()).float())


def test_csv_quaternion_order_is_xyzw(tmp_path):
    _, root, quat, joints = _linear_clip(30.0, 0.5)
    raw = np.loadtxt(write_lafan_csv(tmp_path / "q.csv", root, quat, joints), delimiter=",")
    np.testing.assert_allclose(raw[:, 3:7], quat[:, [1, 2, 3, 0]], atol=1e-6)
    clip = load_lafan_csv(tmp_path / "q.csv")
    assert clip.root_quat[:, 0].min() > 0.9  # w leads after loading (small yaw)


def _npz_arrays(fps: float = 25.0, seconds: float = 2.0):
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    n, nb = t.size, 3
    joint_pos = 0.02 * np.arange(g1.NUM_JOINTS)[None, :] + np.sin(t)[:, None] * 0.1
    body_pos = np.zeros((n, nb, 3))
    body_pos[:, 0] = np.stack((0.5 * t, np.zeros_like(t), 0.7 + 0.01 * np.cos(4 * t)), axis=-1)
    body_pos[:, 1:] = 5.0  # other bodies are ignored
    body_quat = np.zeros((n, nb, 4))
    body_quat[:, :, 0] = 1.0
    body_quat[:, 0] = _yaw_quat_np(0.2 * t)
    return t, {"fps": np.array(fps), "joint_pos": joint_pos, "body_pos_w": body_pos, "body_quat_w": body_quat}


def test_npz_loader_reorders_joints_by_name(tmp_path):
    t, arrays = _npz_arrays()
    names = list(g1.JOINT_NAMES)[::-1] + ["extra_joint"]
    shuffled = np.concatenate((arrays["joint_pos"][:, ::-1], np.full((t.size, 1), 9.0)), axis=1)
    n = t.size
    arrays.update(
        joint_pos=shuffled,
        joint_vel=np.full_like(shuffled, 7.0),  # given velocities are used as they are
        joint_names=np.array(names),
        body_lin_vel_w=np.full((n, 3, 3), 3.0),
        body_ang_vel_w=np.full((n, 3, 3), -2.0),
    )
    np.savez(tmp_path / "named.npz", **arrays)
    clip = load_motion(tmp_path / "named.npz")
    _, plain = _npz_arrays()
    assert clip.num_frames == 101  # 2 s at 50 Hz
    # 25 fps -> 50 fps: even output frames are source frames, odd ones the midpoints
    src = torch.as_tensor(plain["joint_pos"])
    torch.testing.assert_close(clip.joint_pos[0::2], src, atol=1e-12, rtol=0)
    torch.testing.assert_close(clip.joint_pos[1::2], 0.5 * (src[:-1] + src[1:]), atol=1e-12, rtol=0)
    assert torch.all(clip.joint_vel == 7.0)
    assert torch.all(clip.root_lin_vel == 3.0) and torch.all(clip.root_ang_vel == -2.0)
    torch.testing.assert_close(clip.root_pos[0::2], torch.as_tensor(plain["body_pos_w"][:, 0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(yaw_from_quat(clip.root_quat), 0.2 * torch.arange(101).double() / 50, atol=1e-9, rtol=0)


def test_npz_loader_fills_velocities_by_finite_differences(tmp_path):
    t, arrays = _npz_arrays(fps=50.0, seconds=2.0)
    np.savez(tmp_path / "plain.npz", **arrays)
    clip = load_motion(tmp_path / "plain.npz")
    inner = slice(1, -1)
    torch.testing.assert_close(clip.root_lin_vel[inner, 0], torch.full((99,), 0.5, dtype=torch.float64), atol=1e-9, rtol=0)
    torch.testing.assert_close(clip.root_ang_vel[inner, 2], torch.full((99,), 0.2, dtype=torch.float64), atol=1e-9, rtol=0)
    expected = torch.as_tensor(0.1 * np.cos(t))[inner]  # d/dt 0.1 sin t, central differences at 50 Hz
    assert (clip.joint_vel[inner, 3] - expected).abs().max() < 1e-4


def _write_rows(path: Path, rows: np.ndarray) -> Path:
    np.savetxt(path, rows, delimiter=",", fmt="%.6f")
    return path


@pytest.mark.parametrize(
    "case, fragment",
    [
        ("csv_columns", "expected 36 columns"),
        ("csv_nan", "NaN"),
        ("csv_ragged", "constant column count"),
        ("npz_missing_key", "missing key(s) ['body_quat_w']"),
        ("npz_joint_count", "has 28 joints, expected 29"),
        ("npz_nan", "NaN"),
        ("npz_names", "lacks G1 joint(s) ['waist_yaw_joint']"),
        ("extension", "unknown motion file extension '.bvh'"),
    ],
)
def test_broken_files_raise_motion_format_error(tmp_path, case, fragment):
    _, root, quat, joints = _linear_clip(30.0, 0.5)
    good = np.concatenate((root, quat[:, [1, 2, 3, 0]], joints), axis=1)
    _, arrays = _npz_arrays()
    if case == "csv_columns":
        path = _write_rows(tmp_path / f"{case}.csv", good[:, :35])
    elif case == "csv_nan":
        bad = good.copy()
        bad[4, 10] = np.nan
        path = _write_rows(tmp_path / f"{case}.csv", bad)
    elif case == "csv_ragged":
        path = tmp_path / f"{case}.csv"
        path.write_text("1,2,3\n1,2\n")
    elif case == "npz_missing_key":
        del arrays["body_quat_w"]
        np.savez(path := tmp_path / f"{case}.npz", **arrays)
    elif case == "npz_joint_count":
        arrays["joint_pos"] = arrays["joint_pos"][:, :28]
        np.savez(path := tmp_path / f"{case}.npz", **arrays)
    elif case == "npz_nan":
        arrays["joint_pos"][3, 3] = np.nan
        np.savez(path := tmp_path / f"{case}.npz", **arrays)
    elif case == "npz_names":
        names = [n if n != "waist_yaw_joint" else "torso_joint" for n in g1.JOINT_NAMES]
        np.savez(path := tmp_path / f"{case}.npz", joint_names=np.array(names), **arrays)
    else:
        path = tmp_path / "walk.bvh"
        path.write_text("HIERARCHY\n")
    with pytest.raises(MotionFormatError) as err:
        load_motion(path)
    assert fragment in str(err.value)
    assert path.name in str(err.value)


def test_empty_directory_and_short_clip_rejected(tmp_path):
    with pytest.raises(MotionFormatError, match="no motion files"):
        MotionLibrary(tmp_path)
    with pytest.raises(MotionFormatError, match="at least 2 frames"):
        build_clip("one", 30.0, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 29)))


def test_library_pairs_are_consecutive_frames_of_one_clip(tmp_path):
    for k, (height, seconds) in enumerate(((0.5, 1.0), (0.9, 3.0))):
        t = np.arange(int(seconds * 30) + 1) / 30
        root = np.stack((t, 0 * t, np.full_like(t, height)), axis=-1)
        joints = np.zeros((t.size, 29)) + g1.default_joint_pos().numpy()
        joints[:, 12] += t  # waist yaw grows by 1 rad/s
        write_lafan_csv(tmp_path / f"clip{k}.csv", root, _yaw_quat_np(0 * t), joints)
    lib = MotionLibrary(tmp_path)
    assert lib.num_clips == 2 and lib.total_duration == pytest.approx(4.0)
    pairs = lib.sample_amp_pairs(4000, generator=torch.Generator().manual_seed(0))
    assert pairs.shape == (4000, 136)
    s0, s1 = pairs[:, :68], pairs[:, 68:]
    torch.testing.assert_close(s0[:, 0], s1[:, 0])  # never across clips
    waist = AMP_JOINT_POS.start + 12
    torch.testing.assert_close(s1[:, waist] - s0[:, waist], torch.full((4000,), 0.02), atol=1e-5, rtol=0)
    share_long = (s0[:, 0] > 0.7).float().mean().item()
    assert share_long == pytest.approx(149 / 198, abs=0.03)  # uniform over all 49 + 149 pairs


# ----------------------------------------------------------------------------------------------- default set
def _urdf_limits() -> dict[str, tuple[float, float]]:
    rel = Path("cmeel.prefix/share/example-robot-data/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf")
    found = [Path(p) / rel for p in sys.path if (Path(p) / rel).is_file()]
    assert found, "example-robot-data (a declared dependency) must provide the G1 URDF"
    limits = {}
    for joint in ET.parse(found[0]).getroot().iter("joint"):
        lim = joint.find("limit")
        if lim is not None and joint.get("type") == "revolute":
            limits[joint.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return limits


def _crossing_period(x: np.ndarray, fps: float) -> float:
    """Mean period between upward crossings of the mean (linearly interpolated)."""
    x = x - x.mean()
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    times = (idx + (-x[idx]) / (x[idx + 1] - x[idx])) / fps
    return float(np.diff(times).mean())


def test_default_reference_set_is_plausible():
    lib = MotionLibrary(ref.default_motion_dir())
    clips = {c.name: c for c in lib.clips}
    assert sorted(clips) == sorted(ref.default_clip_names())
    limits = _urdf_limits()
    lower = torch.tensor([limits[n][0] for n in g1.JOINT_NAMES], dtype=torch.float64)
    upper = torch.tensor([limits[n][1] for n in g1.JOINT_NAMES], dtype=torch.float64)
    for clip in clips.values():
        assert torch.all(clip.joint_pos >= lower) and torch.all(clip.joint_pos <= upper), clip.name
        assert 0.6 < clip.root_pos[:, 2].min() and clip.root_pos[:, 2].max() < 0.8
        assert clip.joint_vel.abs().max() < 10.0
    stand = clips["stand"]
    torch.testing.assert_close(stand.joint_pos, g1.default_joint_pos().double().expand_as(stand.joint_pos))
    assert stand.root_lin_vel.abs().max() < 1e-9

    left, right = g1.JOINT_NAMES.index("left_hip_pitch_joint"), g1.JOINT_NAMES.index("right_hip_pitch_joint")
    for speed in ref.DEFAULT_WALK_SPEEDS:
        clip = clips[f"walk_{speed:.1f}".replace(".", "p")]
        params = ref.gait_params(speed)
        hip = clip.joint_pos[:, left].numpy()
        period = _crossing_period(hip, clip.fps)
        assert period == pytest.approx(1.0 / params.stride_frequency, rel=0.02), speed
        assert 0.7 < params.stride_frequency < 1.4  # 84 to 168 steps per minute
        assert hip.max() - hip.min() > 0.3  # the hip really swings
        half = int(round(0.5 * period * clip.fps))
        right_hip = clip.joint_pos[:, right].numpy()
        assert np.abs(hip[:-half] - right_hip[half:]).max() < 0.05  # right leg half a cycle behind
        shoulder = clip.joint_pos[:, g1.JOINT_NAMES.index("left_shoulder_pitch_joint")].numpy()
        assert np.corrcoef(shoulder, hip)[0, 1] < -0.9  # arm swings against the leg
        assert clip.root_lin_vel[:, 0].mean().item() == pytest.approx(speed, rel=0.01)
        z = clip.root_pos[:, 2]
        assert 0.005 < (z.max() - z.min()).item() < 0.1  # a vertical bob, centimetres


def test_generated_gait_does_not_slide_at_mid_stance():
    for speed in ref.DEFAULT_WALK_SPEEDS:
        p = ref.gait_params(speed)
        phase = np.linspace(*ref.MID_STANCE, 50)
        hip, knee, _ = ref.leg_angles(phase, p.amplitude, p.hip_amplitude)
        x = ref.ankle_x(hip, knee)
        backward = (x[0] - x[-1]) / ((ref.MID_STANCE[1] - ref.MID_STANCE[0]) / p.stride_frequency)
        assert backward == pytest.approx(speed, rel=1e-3)
        foot = hip + knee + ref.leg_angles(phase, p.amplitude, p.hip_amplitude)[2]
        assert np.abs(foot).max() < math.radians(5)  # the stance foot stays near flat


def test_shipped_default_set_matches_the_generator(tmp_path):
    generated = ref.generate_default_motions(tmp_path)
    for path in generated:
        shipped = ref.SHIPPED_MOTION_DIR / path.name
        assert shipped.is_file(), f"{shipped} missing: run python -m taga.algorithms.reference_motion"
        np.testing.assert_allclose(np.loadtxt(shipped, delimiter=","), np.loadtxt(path, delimiter=","), atol=2e-6)


def test_default_set_is_generated_where_not_shipped(tmp_path, monkeypatch):
    monkeypatch.setattr(ref, "SHIPPED_MOTION_DIR", tmp_path / "not_installed")
    monkeypatch.setattr(ref.tempfile, "tempdir", str(tmp_path))
    folder = ref.default_motion_dir()
    assert folder.parent == tmp_path
    lib = MotionLibrary(folder)
    assert sorted(c.name for c in lib.clips) == sorted(ref.default_clip_names())
    assert not list(folder.glob(".*.tmp"))  # nothing half-written left behind
