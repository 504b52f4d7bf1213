"""The robot cell model: where scene.xml lives, how to load it (MuJoCo and MJX), and its ids.

Every index into MjModel/MjData arrays that the rest of bricklax needs is looked up here, by
name, once; this is the only module that calls `mujoco.mj_name2id`.
"""

from __future__ import annotations

import copy
import dataclasses
import weakref
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import mjx

from bricklax.sim import cell

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
HOME_KEY = "home"
POST_PICK_KEY = "post_pick"
GRASP_EQUALITY = "grasp"
CAMERA = "d456"
WRIST_CAMERA = "d405"
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")
FINGER_PADS = ("left_pad_collision", "right_pad_collision")
HELD_BRICK_GEOM = "brick_held"
WALL_BRICK_NAMES = tuple(f"wall_brick_{i:02d}" for i in range(cell.N_WALL_BRICKS))
FLOOR_GEOM = "floor"
# the setting-out marks on the slab (bricklax.sim.as_built.mark_poses): visual mocap strips
SETOUT_MARK_NAMES = tuple(f"setout_mark_{i:02d}" for i in range(cell.N_SETOUT_MARKS))
# the contact sensors `load_model(contact_sensors=True)` adds: the held brick against each
# obstacle it has a contact pair with (what the native engine reports of the contacts)
CONTACT_SENSOR_PREFIX = "held_contact_"

# Which file each loaded model came from, so a missing name can be reported against it.
_SOURCES: weakref.WeakKeyDictionary[mujoco.MjModel, Path] = weakref.WeakKeyDictionary()


def scene_path() -> Path:
    """models/mjcf/scene.xml: the cell bricklax simulates."""
    return MODELS_DIR / "mjcf" / "scene.xml"


def cell_urdf_path() -> Path:
    """models/urdf/cell.urdf: the same arm and gripper, for the PyBullet reference."""
    return MODELS_DIR / "urdf" / "cell.urdf"


def load_model(path: str | Path | None = None, wall_pairs: bool = True,
               held_pairs: bool = True, fuse_static: bool = False,
               rigid_grasp: bool = False, contact_sensors: bool = False) -> mujoco.MjModel:
    """Compile an MJCF file (default: the scene) into an MjModel.

    `wall_pairs=False` drops the contact pairs between the held brick and the wall bricks (the
    environment then detects those collisions analytically, `bricklax.sim.contact`); the held
    brick keeps its floor and finger-pad contacts. `held_pairs=False` drops every pair of the
    held brick (floor and pads too): the grasp weld alone carries it. `fuse_static=True` compiles
    with MuJoCo's `fusestatic`: the bodies without joints that nothing refers to (base_link,
    flange, tool0) are merged into their parents, their geoms and sites kept. The dynamics are
    the same (tests/sim/test_model.py: 1e-12 apart after 2 s of simulation), and MJX's tree passes,
    which loop over the tree's levels, have three fewer (benchmarks/physics_throughput.py times
    the gain). The env compiles the scene so by default
    (`EnvConfig.fuse_static`); this function's default stays the plain compile.

    `rigid_grasp=True` (needs `held_pairs=False`) makes the held brick a part of the gripper
    (`rigid_grasp_spec`): no free joint, no weld, the fingers fixed where the post-pick
    keyframe closes them and the arm's joint limits off, so the model has no constraint
    rows at all and MJX skips its solver.

    `contact_sensors=True` adds one contact sensor (data "found dist", reduce "mindist") for each
    contact pair of the held brick with the floor or a wall brick (`CONTACT_SENSOR_PREFIX`):
    sensors change no dynamics, and they are how the native engine (`bricklax.sim.engine`)
    reports the contacts the env's collision test reads."""
    path = Path(path) if path is not None else scene_path()
    if not path.is_file():
        raise FileNotFoundError(
            f"no MuJoCo model at {path}; regenerate it with `python models/build_mjcf.py`"
        )
    if rigid_grasp and held_pairs:
        raise ValueError("rigid_grasp=True needs held_pairs=False: a rigid brick has no contacts")
    if wall_pairs and held_pairs and not fuse_static and not contact_sensors:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    else:
        drop = (set() if wall_pairs else set(WALL_BRICK_NAMES)) | (
            set() if held_pairs else {HELD_BRICK_GEOM}
        )
        spec = mujoco.MjSpec.from_file(str(path))
        spec.compiler.fusestatic = fuse_static
        for pair in list(spec.pairs):
            if pair.geomname1 in drop or pair.geomname2 in drop:
                spec.delete(pair)
        if rigid_grasp:
            rigid_grasp_spec(spec)
        if contact_sensors:
            add_contact_sensors(spec)
        mj_model = spec.compile()
    _SOURCES[mj_model] = path
    return mj_model


def with_options(mj_model: mujoco.MjModel, integrator=None, timestep: float = 0.0,
                 iterations: int = 0) -> mujoco.MjModel:
    """`mj_model` with these options (a `mujoco.mjtIntegrator`, the physics step in s, the
    solver's and its line search's iterations; None or 0 keeps the model's own), edited in a
    copy: a caller's model is never edited in place, and with no option set it is returned."""
    if integrator is None and not timestep and not iterations:
        return mj_model
    mj_model = copy.deepcopy(mj_model)
    if integrator is not None:
        mj_model.opt.integrator = integrator
    if timestep:
        mj_model.opt.timestep = timestep
    if iterations:
        mj_model.opt.iterations = iterations
        mj_model.opt.ls_iterations = iterations
    return mj_model


def add_contact_sensors(spec: mujoco.MjSpec) -> None:
    """Edit `spec`: a "found dist" / "mindist" contact sensor for each contact pair of the held
    brick with an obstacle (the floor, a wall brick), named `CONTACT_SENSOR_PREFIX` + obstacle."""
    obstacles = (FLOOR_GEOM, *WALL_BRICK_NAMES)
    for pair in list(spec.pairs):
        names = {pair.geomname1, pair.geomname2}
        if HELD_BRICK_GEOM not in names:
            continue
        other = (names - {HELD_BRICK_GEOM}).pop()
        if other not in obstacles:
            continue
        sensor = spec.add_sensor(
            name=CONTACT_SENSOR_PREFIX + other, type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=HELD_BRICK_GEOM,
            reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=other)
        sensor.intprm[0] = 1 | 8  # data: found, dist (mjtConDataField bits)
        sensor.intprm[1] = 1  # reduce: mindist
        sensor.intprm[2] = 1  # one contact: the deepest


def rigid_grasp_spec(spec: mujoco.MjSpec) -> None:
    """Edit `spec` (the scene, its held-brick pairs dropped) so that the held brick is rigidly
    part of the gripper, as the grasp weld holds it (at the tcp, 0.16 m along gripper_base's
    z): the brick's free joint and the weld go, the two finger joints, their coupling and the
    gripper actuator go (each finger body moved to where its joint stands in the post-pick
    keyframe), and the arm's joint limits are switched off (the env clamps every command to
    the joint ranges; MJX allocates a constraint row per limited joint whether it is active or
    not). The keyframes keep the arm's qpos, qvel and ctrl. What is left has 6 dofs and no
    constraint rows: the cheapest physics that still integrates the arm's servo dynamics."""
    full = spec.copy().compile()
    arm = [full.joint(n) for n in cell.JOINT_NAMES]
    arm_qpos = np.array([j.qposadr[0] for j in arm])
    arm_dofs = np.array([j.dofadr[0] for j in arm])
    keep_ctrl = np.array([i for i in range(full.nu) if full.actuator(i).name != "gripper"])
    post_pick = full.key(POST_PICK_KEY)
    keys = [(k.name, full.key(k.name)) for k in spec.keys]
    for key in list(spec.keys):  # re-added at the end, sized for the edited model
        spec.delete(key)
    for name in FINGER_JOINTS:
        joint = spec.joint(name)
        body = joint.parent
        q = post_pick.qpos[full.joint(name).qposadr[0]]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(body.quat, float))
        body.pos = np.asarray(body.pos, float) + rot.reshape(3, 3) @ (np.asarray(joint.axis) * q)
        spec.delete(joint)
    spec.delete(spec.equality("finger_coupling"))
    spec.delete(spec.equality(GRASP_EQUALITY))
    spec.delete(spec.actuator("gripper"))
    held = spec.geom(HELD_BRICK_GEOM)
    size, mass, material = np.array(held.size), held.mass, held.material
    spec.delete(spec.body(HELD_BRICK_GEOM))
    brick = spec.body("gripper_base").add_body(name=HELD_BRICK_GEOM, pos=[0.0, 0.0, 0.16])
    brick.add_geom(name=HELD_BRICK_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=size, mass=mass,
                   material=material, contype=0, conaffinity=0)
    for name in cell.JOINT_NAMES:
        spec.joint(name).limited = mujoco.mjtLimited.mjLIMITED_FALSE
    for name, source in keys:
        spec.add_key(name=name, time=float(source.time[0]), qpos=source.qpos[arm_qpos],
                     qvel=source.qvel[arm_dofs], ctrl=source.ctrl[keep_ctrl],
                     mpos=source.mpos.ravel(), mquat=source.mquat.ravel())


def load_mjx_model(mj_model: mujoco.MjModel) -> mjx.Model:
    """The MJX (pure JAX backend) copy of `mj_model`, on this process's first device (MJX's
    own default, `jax.devices()[0]`, belongs to process 0 in a multi-process run)."""
    return mjx.put_model(mj_model, device=jax.local_devices()[0], impl="jax")


def _frozen(values) -> np.ndarray:
    array = np.asarray(values, dtype=np.int32)
    array.flags.writeable = False
    return array


@dataclasses.dataclass(frozen=True, eq=False)
class SceneIds:
    """Indices into the scene's MjModel/MjData (and mjx) arrays; arrays index NumPy and JAX."""

    arm_joints: np.ndarray  # (6,) joint ids of joint_1..joint_6
    arm_qpos: np.ndarray  # (6,) their qpos addresses
    arm_dofs: np.ndarray  # (6,) their dof (qvel) addresses
    arm_actuators: np.ndarray  # (6,) position actuators, same order
    gripper_actuator: int  # ctrl = total finger closing travel, metres
    finger_joints: np.ndarray  # (2,) left (driven), right (coupled)
    finger_qpos: np.ndarray  # (2,)
    tcp_site: int  # tool centre point: brick centre when held
    attachment_site: int  # tool0, where the gripper mounts
    camera: int  # d456, looking straight down
    wrist_camera: int  # d405 on gripper_base, looking at the held brick
    brick_held_body: int
    brick_held_geom: int
    brick_held_qpos: int  # first of the free joint's 7 qpos (xyz, quat wxyz); -1 if rigid
    brick_held_dof: int  # first of its 6 dofs; -1 if rigid
    wall_bodies: np.ndarray  # (N_WALL_BRICKS,) body ids of wall_brick_00..
    wall_mocap: np.ndarray  # (N_WALL_BRICKS,) rows of mocap_pos / mocap_quat
    wall_geoms: np.ndarray  # (N_WALL_BRICKS,)
    mark_bodies: np.ndarray  # (7,) the setting-out marks (SETOUT_MARK_NAMES), mocap bodies
    mark_mocap: np.ndarray  # (7,) their rows of mocap_pos / mocap_quat
    mark_geoms: np.ndarray  # (7,)
    floor_geom: int
    pad_geoms: np.ndarray  # (2,) the fingertips that touch the brick
    obstacle_geoms: np.ndarray  # what the held brick must not hit: floor, then wall bricks
    grasp_eq: int  # weld holding brick_held at the tcp; -1 if rigid
    home_key: int
    post_pick_key: int
    # load_model(rigid_grasp=True): the brick is part of the gripper, which has no finger
    # joints (finger_joints / finger_qpos empty) and no actuator (gripper_actuator -1)
    rigid_grasp: bool = False


def scene_ids(mj_model: mujoco.MjModel) -> SceneIds:
    """Look every id bricklax needs up by name; a missing one raises KeyError naming it."""
    source = _SOURCES.get(mj_model, "the given MjModel")

    def find(kind: mujoco.mjtObj, name: str) -> int:
        index = mujoco.mj_name2id(mj_model, kind, name)
        if index < 0:
            label = kind.name.removeprefix("mjOBJ_").lower()
            raise KeyError(f"scene {source} has no {label} named {name!r}")
        return int(index)

    obj = mujoco.mjtObj
    arm_joints = [find(obj.mjOBJ_JOINT, n) for n in cell.JOINT_NAMES]
    rigid = mujoco.mj_name2id(mj_model, obj.mjOBJ_JOINT, "brick_held") < 0 and (
        mujoco.mj_name2id(mj_model, obj.mjOBJ_EQUALITY, GRASP_EQUALITY) < 0
    )

    def find_grasp(kind: mujoco.mjtObj, name: str) -> int:
        """What rigid_grasp_spec removes (the brick's joint, the gripper actuator, the weld):
        -1 in a rigid model, required in any other."""
        return -1 if rigid else find(kind, name)

    finger_joints = [] if rigid else [find(obj.mjOBJ_JOINT, n) for n in FINGER_JOINTS]
    wall_bodies = [find(obj.mjOBJ_BODY, n) for n in WALL_BRICK_NAMES]
    wall_geoms = [find(obj.mjOBJ_GEOM, n) for n in WALL_BRICK_NAMES]
    for name, body in zip(WALL_BRICK_NAMES, wall_bodies, strict=True):
        if mj_model.body_mocapid[body] < 0:
            raise KeyError(f"scene {source}: body {name!r} is not a mocap body")
    mark_bodies = [find(obj.mjOBJ_BODY, n) for n in SETOUT_MARK_NAMES]
    mark_geoms = [find(obj.mjOBJ_GEOM, n) for n in SETOUT_MARK_NAMES]
    brick_joint = find_grasp(obj.mjOBJ_JOINT, "brick_held")
    floor = find(obj.mjOBJ_GEOM, "floor")
    return SceneIds(
        arm_joints=_frozen(arm_joints),
        arm_qpos=_frozen(mj_model.jnt_qposadr[arm_joints]),
        arm_dofs=_frozen(mj_model.jnt_dofadr[arm_joints]),
        arm_actuators=_frozen([find(obj.mjOBJ_ACTUATOR, n) for n in cell.JOINT_NAMES]),
        gripper_actuator=find_grasp(obj.mjOBJ_ACTUATOR, "gripper"),
        finger_joints=_frozen(finger_joints),
        finger_qpos=_frozen(mj_model.jnt_qposadr[finger_joints]),
        tcp_site=find(obj.mjOBJ_SITE, "tcp"),
        attachment_site=find(obj.mjOBJ_SITE, "attachment_site"),
        camera=find(obj.mjOBJ_CAMERA, CAMERA),
        wrist_camera=find(obj.mjOBJ_CAMERA, WRIST_CAMERA),
        brick_held_body=find(obj.mjOBJ_BODY, "brick_held"),
        brick_held_geom=find(obj.mjOBJ_GEOM, "brick_held"),
        brick_held_qpos=int(mj_model.jnt_qposadr[brick_joint]) if brick_joint >= 0 else -1,
        brick_held_dof=int(mj_model.jnt_dofadr[brick_joint]) if brick_joint >= 0 else -1,
        wall_bodies=_frozen(wall_bodies),
        wall_mocap=_frozen(mj_model.body_mocapid[wall_bodies]),
        wall_geoms=_frozen(wall_geoms),
        mark_bodies=_frozen(mark_bodies),
        mark_mocap=_frozen(mj_model.body_mocapid[mark_bodies]),
        mark_geoms=_frozen(mark_geoms),
        floor_geom=floor,
        pad_geoms=_frozen([find(obj.mjOBJ_GEOM, n) for n in FINGER_PADS]),
        obstacle_geoms=_frozen([floor, *wall_geoms]),
        grasp_eq=find_grasp(obj.mjOBJ_EQUALITY, GRASP_EQUALITY),
        home_key=find(obj.mjOBJ_KEY, HOME_KEY),
        post_pick_key=find(obj.mjOBJ_KEY, POST_PICK_KEY),
        rigid_grasp=rigid,
    )
