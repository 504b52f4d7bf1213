"""The PyBullet scene of the reference env, built once per env: the floor, the cell's arm (its
URDF meshes, or the MJX proxy's boxes and capsules), the held brick on the tcp by the MJCF
`grasp` weld's fixed constraint, the wall and pile bricks; and, in a second client, the arm with
the brick fixed on its tcp, which the matched servo reads its dynamics terms from.

Only the held brick collides (with the floor and the wall bricks), as in scene.xml's contact
pairs; placed bricks are static bodies, moved to their targets at each reset.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pybullet as pb

from bricklax.sim import cell, model

TIMESTEP = 0.005  # s, scene.xml option/timestep
GRAVITY = np.array([0.0, 0.0, -9.81])
_FLOOR_RGBA = (0.39, 0.39, 0.37, 1.0)
_CLAY_RGBA = (0.7, 0.33, 0.22, 1.0)


class Scene(NamedTuple):
    """The PyBullet ids of what the reference env moves and reads."""

    floor: int
    robot: int
    arm_joints: list[int]  # joint_1..joint_6
    finger_joints: list[int]
    tcp_link: int
    tool0_link: int
    brick: int  # the held brick
    brick_mass: float
    brick_inertia: np.ndarray  # (3, 3), diagonal
    grasp: int  # the fixed constraint that holds the brick at the tcp
    wall: list[int]  # the 18 wall bricks, parked until placed
    pile: list[int]  # visible only
    obstacles: set[int]  # what the held brick may collide with
    dynamics_client: int  # the arm with the brick fixed on it, for the matched servo
    dynamics_robot: int


def parked_positions() -> np.ndarray:
    """Where unplaced wall bricks wait (`bricklax.sim.world.parked_positions`)."""
    x = np.arange(cell.N_WALL_BRICKS) * 0.5 - 4.0
    return np.stack([x, np.full_like(x, 6.0), np.full_like(x, -2.0)], axis=-1)


def build(c: int, arm_visual: str) -> Scene:
    """The scene in the connected client `c`, the arm drawn as `arm_visual` ("proxy" or
    "mesh"); connects the dynamics client too."""
    pb.setGravity(*GRAVITY, physicsClientId=c)
    pb.setTimeStep(TIMESTEP, physicsClientId=c)
    plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
    floor_vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=[10, 10, 0.01], visualFramePosition=[0, 0, -0.01],
        rgbaColor=_FLOOR_RGBA, physicsClientId=c,
    )
    floor = pb.createMultiBody(0, plane, floor_vis, physicsClientId=c)
    pb.changeDynamics(floor, -1, lateralFriction=1.0, physicsClientId=c)

    with tempfile.TemporaryDirectory() as tmp:
        urdf = model.cell_urdf_path()
        if arm_visual == "proxy":
            urdf = Path(tmp) / "cell_proxy_visuals.urdf"
            urdf.write_text(_cell_with_proxy_visuals_urdf())
        robot = pb.loadURDF(
            str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
    index = {}
    for j in range(pb.getNumJoints(robot, physicsClientId=c)):
        info = pb.getJointInfo(robot, j, physicsClientId=c)
        index[info[1].decode()] = j
        index[info[12].decode()] = j  # child link name -> link index
        pb.setCollisionFilterGroupMask(robot, j, 0, 0, physicsClientId=c)
    pb.setCollisionFilterGroupMask(robot, -1, 0, 0, physicsClientId=c)
    arm_joints = [index[n] for n in cell.JOINT_NAMES]
    finger_joints = [index[n] for n in model.FINGER_JOINTS]
    tcp_link = index["tcp"]
    movable = [
        j for j in range(pb.getNumJoints(robot, physicsClientId=c))
        if pb.getJointInfo(robot, j, physicsClientId=c)[2] != pb.JOINT_FIXED
    ]
    if movable != arm_joints + finger_joints:
        raise ValueError(f"cell.urdf: unexpected movable joints {movable}")

    brick_urdf = model.MODELS_DIR / "urdf" / "brick.urdf"
    brick = pb.loadURDF(str(brick_urdf), flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
    pb.changeDynamics(brick, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
    dyn = pb.getDynamicsInfo(brick, -1, physicsClientId=c)
    brick_mass = float(dyn[0])
    brick_inertia = np.diag(dyn[2])
    # the MJCF weld `grasp`: brick centre at the tcp, brick axes = tcp axes
    grasp = pb.createConstraint(
        robot, tcp_link, brick, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 0],
        physicsClientId=c,
    )
    pb.changeConstraint(grasp, maxForce=1e6, physicsClientId=c)

    half = cell.BRICK_HALF.tolist()
    box = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=_CLAY_RGBA,
                               physicsClientId=c)
    wall = [
        pb.createMultiBody(0, box, vis, basePosition=p.tolist(), physicsClientId=c)
        for p in parked_positions()
    ]
    for b in wall:
        pb.changeDynamics(b, -1, lateralFriction=1.0, physicsClientId=c)  # x 0.6 = 0.6
    # the pile: visible only (scene.xml gives it no contacts)
    top = cell.PILE_POSITION.copy()
    pile = []
    for i in range(cell.PILE_LAYERS):
        pos = top + [0.0, 0.0, cell.BRICK_HALF[2] * (2 * i + 1)]
        pile.append(pb.createMultiBody(0, -1, vis, basePosition=pos.tolist(), physicsClientId=c))

    # the arm with the brick rigidly on its tcp, for the matched servo's dynamics terms
    dynamics_client = pb.connect(pb.DIRECT)
    pb.setGravity(*GRAVITY, physicsClientId=dynamics_client)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cell_with_brick.urdf"
        path.write_text(_cell_with_brick_urdf(brick_mass, np.diag(brick_inertia)))
        dynamics_robot = pb.loadURDF(
            str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=dynamics_client,
        )
    return Scene(floor, robot, arm_joints, finger_joints, tcp_link, index["tool0"], brick,
                 brick_mass, brick_inertia, grasp, wall, pile, {floor, *wall}, dynamics_client,
                 dynamics_robot)


def hold_at(c: int, scene: Scene, offset) -> Scene:
    """The held brick hung on the tcp at `offset` (the brick's pose in the tcp frame, (7,):
    position, quaternion w first; None: at the tcp, the MJCF weld's pose), the grasp offset of
    `bricklax.sim.grasp`: the fixed constraint's child frame is the offset's inverse, and the
    dynamics client's arm is reloaded with the brick's inertia there. Returns the scene with
    the new dynamics arm. Where the brick's body is put is the caller's move."""
    pos, orn = offset_pose(offset)
    inv_pos, inv_orn = pb.invertTransform(pos, orn)
    pb.changeConstraint(scene.grasp, jointChildPivot=inv_pos, jointChildFrameOrientation=inv_orn,
                        maxForce=1e6, physicsClientId=c)
    dc = scene.dynamics_client
    pb.removeBody(scene.dynamics_robot, physicsClientId=dc)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cell_with_brick.urdf"
        path.write_text(_cell_with_brick_urdf(scene.brick_mass, np.diag(scene.brick_inertia),
                                              pos, orn))
        robot = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                            physicsClientId=dc)
    return scene._replace(dynamics_robot=robot)


def offset_pose(offset) -> tuple[list[float], list[float]]:
    """A grasp offset (7,) w-first (None: none) as PyBullet's position and x, y, z, w
    quaternion."""
    if offset is None:
        return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]
    o = np.asarray(offset, np.float64)
    return o[:3].tolist(), [float(o[4]), float(o[5]), float(o[6]), float(o[3])]


def checked_offset(offset) -> np.ndarray:
    """A grasp offset as float64 (7,), its quaternion normalised; a ValueError if it is not
    a position and a unit quaternion."""
    o = np.asarray(offset, np.float64)
    if o.shape != (7,) or not np.isclose(np.linalg.norm(o[3:]), 1.0, atol=1e-4):
        raise ValueError(f"grasp_offset must be (7,): position, unit quaternion (w first); got "
                         f"{o.tolist() if o.size <= 7 else o.shape}")
    return np.concatenate([o[:3], o[3:] / np.linalg.norm(o[3:])])


def same_offset(a, b) -> bool:
    """Whether two grasp offsets (or None) are the same: the constraint need not change."""
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def _cell_with_proxy_visuals_urdf() -> str:
    """cell.urdf drawn as the MJX proxy draws it: every mesh visual replaced by the link's
    collision shapes (boxes and capsules, the geoms the proxy renders) in the mesh's material.
    (A link left with no visual would not vanish: PyBullet then draws its collision shape in a
    default grey.) Mesh paths are made absolute: the text is loaded from a temporary folder."""
    src = model.cell_urdf_path()
    root = ET.parse(src).getroot()
    for mesh in root.iter("mesh"):
        mesh.set("filename", str((src.parent / mesh.get("filename")).resolve()))
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            if visual.find("geometry/mesh") is None:
                continue
            link.remove(visual)
            for collision in link.findall("collision"):
                if collision.find("geometry/mesh") is not None:
                    continue
                drawn = ET.SubElement(link, "visual", name=f"{link.get('name')}_proxy")
                drawn.append(collision.find("origin"))
                drawn.append(collision.find("geometry"))
                if visual.find("material") is not None:
                    drawn.append(visual.find("material"))
    return ET.tostring(root, encoding="unicode")


def _cell_with_brick_urdf(mass: float, inertia, pos=(0.0, 0.0, 0.0),
                          orn=(0.0, 0.0, 0.0, 1.0)) -> str:
    """cell.urdf without visuals or collisions, plus the held brick fixed at the tcp (at the
    pose `pos`, `orn` (x, y, z, w) in the tcp frame: a grasp offset)."""
    root = ET.parse(model.cell_urdf_path()).getroot()
    for link in root.iter("link"):
        for child in [*link.findall("visual"), *link.findall("collision")]:
            link.remove(child)
    brick = ET.SubElement(root, "link", name="held_brick")
    inertial = ET.SubElement(brick, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(mass))
    ixx, iyy, izz = (repr(float(i)) for i in inertia)
    ET.SubElement(inertial, "inertia", ixx=ixx, iyy=iyy, izz=izz, ixy="0", ixz="0", iyz="0")
    joint = ET.SubElement(root, "joint", name="tcp-held_brick", type="fixed")
    if tuple(pos) == (0.0, 0.0, 0.0) and tuple(orn) == (0.0, 0.0, 0.0, 1.0):
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")  # the exact cell's text
    else:
        rpy = pb.getEulerFromQuaternion(orn)  # URDF's fixed-axis roll, pitch, yaw, as Bullet's
        ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in pos),
                      rpy=" ".join(repr(float(v)) for v in rpy))
    ET.SubElement(joint, "parent", link="tcp")
    ET.SubElement(joint, "child", link="held_brick")
    return ET.tostring(root, encoding="unicode")
