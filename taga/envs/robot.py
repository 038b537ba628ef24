"""The Unitree G1 (29 DoF) as a MuJoCo model.

Built with ``MjSpec`` from the ``g1_29dof_rev_1_0.urdf`` that the ``example-robot-data`` package ships,
found through the installed distribution's file list (no hard-coded site-packages path), plus the
project's own overlay ``resources/robots/g1/g1_overlay.xml`` (IMU sites, the D435 camera, foot sites,
sensors). In code: a free joint on the pelvis, position actuators with per-joint PD gains (PD runs
inside MuJoCo at every 5 ms physics step = 200 Hz), the URDF's effort limits as actuator force
limits, robot-vs-terrain-only collision, and a standing keyframe.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from taga.common import g1

URDF_NAME = "g1_29dof_rev_1_0.urdf"
OVERLAY_PATH = os.path.join(
    os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
    "resources", "robots", "g1", "g1_overlay.xml",
)

# Reflected rotor inertia of the G1's motor types [kg m^2] (Unitree's published actuator data).
ARMATURE_7520_14 = 0.010177520
ARMATURE_7520_22 = 0.025101925
ARMATURE_5020 = 0.003609725
ARMATURE_4010 = 0.00425
ARMATURE_2X5020 = 2.0 * ARMATURE_5020


def _default_armature() -> dict[str, float]:
    a = {}
    for side in ("left", "right"):
        a[f"{side}_hip_pitch_joint"] = ARMATURE_7520_14
        a[f"{side}_hip_roll_joint"] = ARMATURE_7520_22
        a[f"{side}_hip_yaw_joint"] = ARMATURE_7520_14
        a[f"{side}_knee_joint"] = ARMATURE_7520_22
        a[f"{side}_ankle_pitch_joint"] = ARMATURE_2X5020
        a[f"{side}_ankle_roll_joint"] = ARMATURE_2X5020
        for j in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll"):
            a[f"{side}_{j}_joint"] = ARMATURE_5020
        a[f"{side}_wrist_pitch_joint"] = ARMATURE_4010
        a[f"{side}_wrist_yaw_joint"] = ARMATURE_4010
    a["waist_yaw_joint"] = ARMATURE_7520_14
    a["waist_roll_joint"] = ARMATURE_2X5020
    a["waist_pitch_joint"] = ARMATURE_2X5020
    return a


ILLEGAL_CONTACT_BODIES: tuple[str, ...] = (
    "pelvis", "torso_link", "waist_yaw_link", "waist_roll_link",
    "left_shoulder_pitch_link", "left_shoulder_roll_link", "left_shoulder_yaw_link", "left_elbow_link",
    "right_shoulder_pitch_link", "right_shoulder_roll_link", "right_shoulder_yaw_link", "right_elbow_link",
    "left_hip_pitch_link", "left_hip_roll_link", "left_hip_yaw_link", "left_knee_link",
    "right_hip_pitch_link", "right_hip_roll_link", "right_hip_yaw_link", "right_knee_link",
)
"""Links whose contact ends an episode (paper Appendix C.3: torso, pelvis, waist, shoulder, elbow, hip, knee)."""

OTHER_NONFOOT_BODIES: tuple[str, ...] = (
    "left_wrist_roll_link", "left_wrist_pitch_link", "left_wrist_yaw_link",
    "right_wrist_roll_link", "right_wrist_pitch_link", "right_wrist_yaw_link",
    "left_ankle_pitch_link", "right_ankle_pitch_link",
)
"""Non-foot links that are not terminal on contact but count in the 'undesired contact' penalty."""

FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")


@dataclass(kw_only=True)
class G1RobotCfg:
    """How the G1 is turned into a MuJoCo model."""

    timestep: float = 0.005
    """Physics step [s]; the PD loop runs at 1 / timestep = 200 Hz (paper Sec. 5)."""
    pd_natural_freq_hz: float = 10.0
    """Closed-loop natural frequency of each joint's PD: kp = armature * (2 pi f)^2."""
    pd_damping_ratio: float = 2.0
    """Damping ratio of each joint's PD: kd = 2 * zeta * armature * 2 pi f."""
    armature: dict[str, float] = field(default_factory=_default_armature)
    """Reflected rotor inertia per joint [kg m^2]; sets the joint's armature and its PD gains."""
    joint_damping: float = 0.0
    """Passive viscous damping on every actuated joint [N m s / rad] (the PD's kd is separate)."""
    foot_friction: float = 1.0
    """Sliding friction of the sole colliders (randomised in stage 2)."""
    sole_capsules: bool = True
    """Join each foot's four URDF sole spheres (heel and toe, each side; 5 mm radius) into two heel-to-toe capsules
    of the same radius, one per side. On flat ground they touch where the spheres did (a capsule on a plane
    contacts at both ends). With the spheres alone, an edge under the middle of the sole (a riser, a gap's far
    edge, a stone's rim) met no collider between heel and toe until the shin's collision hull, 3 cm above the
    sole, struck it: every such step ended the episode as an illegal knee contact (docs/results.md 2p). Ours, a
    departure from the URDF (docs/paper_map.md); False: the URDF's spheres."""
    integrator: str = "implicitfast"
    """MuJoCo integrator; implicitfast treats the actuators' velocity gain implicitly (stable PD at 5 ms)."""
    init_height: float = 0.76
    """Pelvis height of the standing keyframe above the ground [m]: at the default pose the soles are then 3 mm above it."""

    def kp(self, joint: str) -> float:
        return self.armature[joint] * (2.0 * math.pi * self.pd_natural_freq_hz) ** 2

    def kd(self, joint: str) -> float:
        return 2.0 * self.pd_damping_ratio * self.armature[joint] * 2.0 * math.pi * self.pd_natural_freq_hz


def find_g1_urdf() -> str:
    """Path of the G1 URDF inside the installed example-robot-data distribution."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise RuntimeError("example-robot-data is not installed; `pip install example-robot-data`") from e
    for f in dist.files or []:
        if str(f).endswith("/" + URDF_NAME):
            path = str(dist.locate_file(f))
            if os.path.exists(path):
                return path
    raise RuntimeError(f"{URDF_NAME} not found among example-robot-data's installed files")


@functools.lru_cache(maxsize=1)
def _urdf_text() -> str:
    path = find_g1_urdf()
    share = path.split(os.sep + "robots" + os.sep)[0]
    with open(path) as f:
        text = f.read()
    # Mesh URIs are package://example-robot-data/robots/...: map the package to its share folder.
    return text.replace("package://example-robot-data/", share + "/")


def _merge_overlay(robot_xml: str, overlay_path: str) -> str:
    """Merge the overlay's bodies (by name) and sensors into the robot MJCF text."""
    robot = ET.fromstring(robot_xml)
    overlay = ET.parse(overlay_path).getroot()
    bodies = {b.get("name"): b for b in robot.iter("body")}
    for ob in overlay.find("worldbody").iter("body"):
        name = ob.get("name")
        if name not in bodies:
            raise ValueError(f"overlay body '{name}' is not a body of the G1 model")
        # Sites and cameras go first among the body's children so MJCF element order stays valid.
        for i, child in enumerate(list(ob)):
            if child.tag != "body":
                bodies[name].insert(i, child)
    sensor = robot.find("sensor")
    if sensor is None:
        sensor = ET.SubElement(robot, "sensor")
    for s in overlay.find("sensor"):
        sensor.append(s)
    for b in ILLEGAL_CONTACT_BODIES + OTHER_NONFOOT_BODIES:
        ET.SubElement(sensor, "contact", name=f"contact_{b}", body1=b, data="force", reduce="netforce")
    return ET.tostring(robot, encoding="unicode")


ROBOT_CONTYPE = 2
"""Collision bits: robot geoms collide with terrain (TERRAIN_CONTYPE) only, not with each other."""
TERRAIN_CONTYPE = 1


SOLE_GEOM_TYPES = (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE)
"""Geom types of the sole colliders (the robot's only spheres and capsules)."""


def _sole_capsules(spec: mujoco.MjSpec) -> None:
    """Replace each foot's sole spheres by one heel-to-toe capsule per side (G1RobotCfg.sole_capsules)."""
    for foot in FOOT_BODIES:
        body = spec.body(foot)
        spheres = [g for g in body.geoms if g.type == mujoco.mjtGeom.mjGEOM_SPHERE]
        if len(spheres) != 4:
            raise ValueError(f"{foot}: expected the URDF's 4 sole spheres, found {len(spheres)}")
        radius = float(spheres[0].size[0])
        for side in (1.0, -1.0):
            pair = sorted((g for g in spheres if np.sign(g.pos[1]) == side), key=lambda g: g.pos[0])
            heel, toe = np.array(pair[0].pos, float), np.array(pair[-1].pos, float)
            body.add_geom(name=f"{foot}_sole_{'left' if side > 0 else 'right'}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          fromto=np.concatenate([heel, toe]), size=[radius, 0.0, 0.0])
        for g in spheres:
            spec.delete(g)


def build_g1_spec(cfg: G1RobotCfg | None = None) -> mujoco.MjSpec:
    """The G1 as an MjSpec (no terrain), ready for the env to add terrain and compile."""
    cfg = cfg or G1RobotCfg()
    spec = mujoco.MjSpec.from_string(_urdf_text())
    spec.body("pelvis").add_freejoint(name="floating_base")
    # Let MuJoCo fuse the URDF's fixed frames, then apply the overlay on the resulting MJCF.
    spec = mujoco.MjSpec.from_string(_merge_overlay(spec.to_xml(), OVERLAY_PATH))
    spec.modelname = "g1_taga"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{cfg.integrator.upper()}")
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.compiler.autolimits = True

    if cfg.sole_capsules:
        _sole_capsules(spec)
    for geom in spec.geoms:
        geom.contype = ROBOT_CONTYPE
        geom.conaffinity = TERRAIN_CONTYPE
        geom.condim = 3
        if geom.type in SOLE_GEOM_TYPES:  # the URDF's sole spheres, or the capsules joining them
            geom.friction[0] = cfg.foot_friction

    for name in g1.JOINT_NAMES:
        j = spec.joint(name)
        j.armature = cfg.armature[name]
        j.damping = [cfg.joint_damping, 0.0, 0.0]
        kp, kd = cfg.kp(name), cfg.kd(name)
        lim = float(j.actfrcrange[1])
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = kp
        act.biasprm[0:3] = [0.0, -kp, -kd]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-lim, lim]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = list(j.range)

    q0 = g1.default_joint_pos().numpy().astype(np.float64)
    key = spec.add_key(name="stand")
    key.qpos = np.concatenate([[0.0, 0.0, cfg.init_height, 1.0, 0.0, 0.0, 0.0], q0])
    key.ctrl = q0
    return spec


@dataclass
class G1Indices:
    """Ids into a compiled model, resolved once by name."""

    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    pelvis: int
    torso: int
    feet: np.ndarray
    hip_pitch: np.ndarray
    sensor: dict[str, slice]

    @staticmethod
    def from_model(m: mujoco.MjModel) -> "G1Indices":
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in g1.JOINT_NAMES]
        for n, i in zip(g1.JOINT_NAMES, jid):
            if i < 0:
                raise ValueError(f"joint {n} missing from the model")
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        sensor = {}
        for i in range(m.nsensor):
            adr, dim = int(m.sensor_adr[i]), int(m.sensor_dim[i])
            sensor[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i)] = slice(adr, adr + dim)
        return G1Indices(
            qpos_adr=np.array([m.jnt_qposadr[i] for i in jid]),
            dof_adr=np.array([m.jnt_dofadr[i] for i in jid]),
            pelvis=body("pelvis"),
            torso=body("torso_link"),
            feet=np.array([body(n) for n in FOOT_BODIES]),
            hip_pitch=np.array([body("left_hip_pitch_link"), body("right_hip_pitch_link")]),
            sensor=sensor,
        )


def urdf_joint_limits() -> dict[str, np.ndarray]:
    """Per-joint limits from the URDF in g1.JOINT_NAMES order: position (29, 2), velocity (29,), effort (29,)."""
    root = ET.fromstring(_urdf_text())
    by_name = {j.get("name"): j.find("limit") for j in root.iter("joint")}
    pos, vel, eff = [], [], []
    for n in g1.JOINT_NAMES:
        lim = by_name[n]
        pos.append((float(lim.get("lower")), float(lim.get("upper"))))
        vel.append(float(lim.get("velocity")))
        eff.append(float(lim.get("effort")))
    return {"position": np.array(pos), "velocity": np.array(vel), "effort": np.array(eff)}
