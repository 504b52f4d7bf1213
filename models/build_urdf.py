"""Write the bricklax URDFs (arm, gripper, brick, cell) from the kinematics in bricklax/sim/cell.py.

    python models/build_urdf.py

Writes models/urdf/{irb2600,onrobot_2fgp20,brick,cell}.urdf. Link inertias are those of the
link mesh filled uniformly at the link's (assumed) mass; collision shapes are a capsule or box
fitted to each mesh's oriented bounding box. See models/README.md.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from xml.dom import minidom
from xml.etree import ElementTree as ET

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bricklax.sim import cell  # noqa: E402

URDF_DIR = ROOT / "models" / "urdf"
MESH_DIR = ROOT / "models" / "assets" / "irb2600" / "meshes"
MESH_URI = "../assets/irb2600/meshes"  # relative to models/urdf/, resolved by PyBullet and MuJoCo

# Joint origins and axes from abb_irb2600_support/urdf/irb2600_12_165_macro.xacro (FACTS.md).
ARM_JOINTS = (
    # name, parent, child, origin xyz, axis
    ("joint_1", "base_link", "link_1", (0.0, 0.0, 0.445), (0, 0, 1)),
    ("joint_2", "link_1", "link_2", (0.15, 0.0, 0.0), (0, 1, 0)),
    ("joint_3", "link_2", "link_3", (0.0, 0.0, 0.7), (0, 1, 0)),
    ("joint_4", "link_3", "link_4", (0.0, 0.0, 0.115), (1, 0, 0)),
    ("joint_5", "link_4", "link_5", (0.795, 0.0, 0.0), (0, 1, 0)),
    ("joint_6", "link_5", "link_6", (0.085, 0.0, 0.0), (1, 0, 0)),
)
# Masses from RAMEL-ESPOL/IRB2600-ABB-ROS2 (assumed, FACTS.md).
LINK_MASS = {
    "base_link": 92.5,
    "link_1": 69.4,
    "link_2": 35.0,
    "link_3": 68.6,
    "link_4": 18.0,
    "link_5": 1.07,
    "link_6": 0.14,
}
# Joint torque limits: not published by ABB; assumed, sized to ~3x the static gravity torque
# of the stretched arm carrying its 20 kg payload.
JOINT_EFFORT = (3000.0, 3000.0, 1500.0, 400.0, 400.0, 200.0)

ARM_RGBA = {"base_link": (0.25, 0.25, 0.27, 1.0)}
ARM_DEFAULT_RGBA = (0.93, 0.93, 0.91, 1.0)  # ABB graphite white

# --- OnRobot 2FGP20-like gripper, all in the tool0 frame (z = approach axis) ---
GRIPPER_BASE_MASS = cell.GRIPPER_MASS - 2 * 0.1  # base + two 0.1 kg fingers = GRIPPER_MASS
FINGER_MASS = 0.1
FINGER_STROKE = cell.GRIPPER_STROKE  # per finger, from fully open
# Finger frame: on the inner face of the open fingertip, at the base's bottom face.
FINGER_ORIGIN_Z = cell.GRIPPER_BASE_SIZE[2]
PAD_HALF = np.array([0.025, 0.004, 0.018])  # x (along brick length), y (thickness), z (height)
PAD_CENTRE_Z = cell.TCP_OFFSET - FINGER_ORIGIN_Z  # pad centred on the brick's mid-height
PILLAR_HALF = np.array([0.020, 0.007, 0.035])  # links the pad to the finger carriage
PILLAR_CENTRE = np.array([0.0, 0.011, PAD_CENTRE_Z + PAD_HALF[2] - 0.035])
GRIPPER_RGBA = (0.15, 0.15, 0.17, 1.0)
PAD_RGBA = (0.55, 0.55, 0.6, 1.0)
FINGER_FRICTION = 0.4

BRICK_RGBA = (0.70, 0.33, 0.22, 1.0)
BRICK_FRICTION = 0.6  # clay on clay / concrete (assumed)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(values))


def _rpy(rotation: np.ndarray) -> np.ndarray:
    # URDF rpy is fixed-axis x-y-z: R = Rz(yaw) Ry(pitch) Rx(roll); at gimbal lock any split works
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_matrix(rotation).as_euler("xyz")


def _origin(parent: ET.Element, xyz=(0, 0, 0), rpy=(0, 0, 0)) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))


def _inertial(link: ET.Element, mass: float, com, inertia: np.ndarray) -> None:
    """Inertial in the principal frame: PyBullet ignores off-diagonal URDF products of inertia."""
    eigvals, eigvecs = np.linalg.eigh(inertia)
    if np.linalg.det(eigvecs) < 0:
        eigvecs[:, 0] *= -1.0
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, com, _rpy(eigvecs))
    ET.SubElement(inertial, "mass", value=f"{mass:.9g}")
    ET.SubElement(
        inertial,
        "inertia",
        ixx=f"{eigvals[0]:.9g}",
        iyy=f"{eigvals[1]:.9g}",
        izz=f"{eigvals[2]:.9g}",
        ixy="0",
        ixz="0",
        iyz="0",
    )


def _box_inertia(mass: float, size) -> np.ndarray:
    x, y, z = size
    return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def _frame_link(robot: ET.Element, name: str) -> None:
    # Massless frames would get 1 kg in PyBullet; a negligible mass keeps both engines honest.
    link = ET.SubElement(robot, "link", name=name)
    _inertial(link, 1e-6, (0, 0, 0), np.eye(3) * 1e-9)


def _material(parent: ET.Element, name: str, rgba) -> None:
    material = ET.SubElement(parent, "material", name=name)
    ET.SubElement(material, "color", rgba=_fmt(rgba))


def _geometry(parent: ET.Element, kind: str, **attrs) -> None:
    geometry = ET.SubElement(parent, "geometry")
    values = {k: v if isinstance(v, str) else _fmt(v) for k, v in attrs.items()}
    ET.SubElement(geometry, kind, **values)


def _box(link, name, size, xyz, rgba, collide=True, rpy=(0, 0, 0)) -> None:
    visual = ET.SubElement(link, "visual", name=f"{name}_visual")
    _origin(visual, xyz, rpy)
    _geometry(visual, "box", size=size)
    _material(visual, f"{name}_material", rgba)
    if collide:
        collision = ET.SubElement(link, "collision", name=f"{name}_collision")
        _origin(collision, xyz, rpy)
        _geometry(collision, "box", size=size)


def _contact(link: ET.Element, friction: float) -> None:
    contact = ET.SubElement(link, "contact")  # PyBullet's friction tag; MuJoCo sets it per pair
    ET.SubElement(contact, "lateral_friction", value=f"{friction:.9g}")


def _collision_primitive(link: ET.Element, name: str, mesh: trimesh.Trimesh) -> None:
    """A capsule along the longest axis of the mesh's oriented bounding box, or that box."""
    to_origin, extents = trimesh.bounds.oriented_bounds(mesh)
    pose = np.linalg.inv(to_origin)
    order = np.argsort(extents)[::-1]  # longest first
    collision = ET.SubElement(link, "collision", name=f"{name}_collision")
    if extents[order[0]] > 1.5 * extents[order[1]]:
        radius = 0.25 * (extents[order[1]] + extents[order[2]])
        length = max(extents[order[0]] - 2.0 * radius, 0.0)
        axes = pose[:3, :3][:, [order[1], order[2], order[0]]]  # URDF capsules lie along z
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1.0
        _origin(collision, pose[:3, 3], _rpy(axes))
        _geometry(collision, "capsule", radius=f"{radius:.6g}", length=f"{length:.6g}")
    else:
        _origin(collision, pose[:3, 3], _rpy(pose[:3, :3]))
        _geometry(collision, "box", size=extents)


def _mujoco_compiler(robot: ET.Element) -> None:
    # MuJoCo's URDF parser otherwise drops visuals and fuses the fixed frames (tool0, tcp) away.
    mujoco = ET.SubElement(robot, "mujoco")
    ET.SubElement(mujoco, "compiler", discardvisual="false", fusestatic="false", strippath="false")


def add_arm(robot: ET.Element) -> None:
    """IRB2600 links and joints, plus the fixed frames flange and tool0."""
    for name, mass in LINK_MASS.items():
        mesh = trimesh.load_mesh(MESH_DIR / f"{name}.stl")
        assert mesh.is_watertight, f"{name}.stl must be closed to give a volume"
        mesh.density = mass / mesh.volume
        link = ET.SubElement(robot, "link", name=name)
        _inertial(link, mass, mesh.center_mass, mesh.moment_inertia)
        visual = ET.SubElement(link, "visual", name=f"{name}_visual")
        _origin(visual)
        _geometry(visual, "mesh", filename=f"{MESH_URI}/{name}.stl")
        _material(visual, f"{name}_material", ARM_RGBA.get(name, ARM_DEFAULT_RGBA))
        _collision_primitive(link, name, mesh)
    for i, (name, parent, child, xyz, axis) in enumerate(ARM_JOINTS):
        joint = ET.SubElement(robot, "joint", name=name, type="revolute")
        _origin(joint, xyz)
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "axis", xyz=_fmt(axis))
        ET.SubElement(
            joint,
            "limit",
            lower=f"{cell.JOINT_LOWER[i]:.9g}",
            upper=f"{cell.JOINT_UPPER[i]:.9g}",
            effort=f"{JOINT_EFFORT[i]:.9g}",
            velocity=f"{cell.JOINT_MAX_SPEED[i]:.9g}",
        )
    _frame_link(robot, "flange")
    _fixed(robot, "joint_6-flange", "link_6", "flange")
    _frame_link(robot, "tool0")
    _fixed(robot, "flange-tool0", "flange", "tool0", rpy=(0.0, np.pi / 2, 0.0))


def _fixed(robot, name, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0)) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type="fixed")
    _origin(joint, xyz, rpy)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)


def add_gripper(robot: ET.Element) -> None:
    """OnRobot 2FGP20-like: base box on tool0, two prismatic fingers closing along tool0 y."""
    base_size = cell.GRIPPER_BASE_SIZE
    base_centre = (0.0, 0.0, base_size[2] / 2.0)
    link = ET.SubElement(robot, "link", name="gripper_base")
    _inertial(link, GRIPPER_BASE_MASS, base_centre, _box_inertia(GRIPPER_BASE_MASS, base_size))
    _box(link, "gripper_base", base_size, base_centre, GRIPPER_RGBA)
    half_open = cell.GRIPPER_MAX_APERTURE / 2.0
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Both finger frames have local +y pointing outwards, so they share one geometry.
        name = f"{side}_finger"
        link = ET.SubElement(robot, "link", name=name)
        pad_centre = np.array([0.0, PAD_HALF[1], PAD_CENTRE_Z])
        com = (pad_centre + PILLAR_CENTRE) / 2.0
        _inertial(link, FINGER_MASS, com, _box_inertia(FINGER_MASS, 2 * (PAD_HALF + PILLAR_HALF)))
        _box(link, f"{side}_pillar", 2 * PILLAR_HALF, PILLAR_CENTRE, GRIPPER_RGBA)
        _box(link, f"{side}_pad", 2 * PAD_HALF, pad_centre, PAD_RGBA)
        _contact(link, FINGER_FRICTION)
        joint = ET.SubElement(robot, "joint", name=f"{name}_joint", type="prismatic")
        yaw = 0.0 if sign > 0 else np.pi
        _origin(joint, (0.0, sign * half_open, FINGER_ORIGIN_Z), (0.0, 0.0, yaw))
        ET.SubElement(joint, "parent", link="gripper_base")
        ET.SubElement(joint, "child", link=name)
        ET.SubElement(joint, "axis", xyz="0 -1 0")  # +q closes the finger
        ET.SubElement(
            joint,
            "limit",
            lower="0",
            upper=f"{FINGER_STROKE:.9g}",
            effort=f"{cell.GRIPPER_FORCE:.9g}",
            velocity="0.1",
        )
        if side == "right":
            ET.SubElement(joint, "mimic", joint="left_finger_joint", multiplier="1", offset="0")


def add_brick(robot: ET.Element, name: str = "brick") -> None:
    link = ET.SubElement(robot, "link", name=name)
    _inertial(link, cell.BRICK_MASS, (0, 0, 0), _box_inertia(cell.BRICK_MASS, cell.BRICK_SIZE))
    _box(link, name, cell.BRICK_SIZE, (0, 0, 0), BRICK_RGBA)
    _contact(link, BRICK_FRICTION)


def _robot(name: str) -> ET.Element:
    robot = ET.Element("robot", name=name)
    robot.append(ET.Comment(" Generated by models/build_urdf.py: edit that script, not this. "))
    _mujoco_compiler(robot)
    return robot


def build() -> dict[str, ET.Element]:
    arm = _robot("irb2600")
    add_arm(arm)
    gripper = _robot("onrobot_2fgp20")
    add_gripper(gripper)
    brick = _robot("brick")
    add_brick(brick)
    whole = _robot("irb2600_2fgp20_cell")
    add_arm(whole)
    add_gripper(whole)
    _fixed(whole, "tool0-gripper_base", "tool0", "gripper_base")
    _frame_link(whole, "tcp")
    _fixed(whole, "gripper_base-tcp", "gripper_base", "tcp", xyz=(0.0, 0.0, cell.TCP_OFFSET))
    return {"irb2600": arm, "onrobot_2fgp20": gripper, "brick": brick, "cell": whole}


def main() -> None:
    URDF_DIR.mkdir(parents=True, exist_ok=True)
    for name, robot in build().items():
        text = minidom.parseString(ET.tostring(robot)).toprettyxml(indent="  ")
        (URDF_DIR / f"{name}.urdf").write_text(text)
        print(f"wrote {URDF_DIR / f'{name}.urdf'}")


if __name__ == "__main__":
    main()
