"""Convert the bricklax URDFs into MJCF with MuJoCo's own URDF compiler, then add what URDF lacks.

    python models/build_mjcf.py

Reads models/urdf/{irb2600,onrobot_2fgp20,brick}.urdf (written by models/build_urdf.py), and
writes models/mjcf/{irb2600,onrobot_2fgp20,brick,scene}.xml. Each URDF goes through
`mujoco.MjSpec.from_file`; actuators, default classes, materials, sites, keyframes, contact
pairs and the rest of the cell are added through the MjSpec API and saved with `spec.to_xml()`.
The post_pick joint vector lives in bricklax/sim/cell.py (`Q_POST_PICK`); this script checks that it
still puts the tcp where the keyframe promises and, if not, prints the IK solution to paste there.
"""

from __future__ import annotations

import sys
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bricklax.sim import cell  # noqa: E402

URDF_DIR = ROOT / "models" / "urdf"
MJCF_DIR = ROOT / "models" / "mjcf"
MESHDIR = "../assets/irb2600/meshes"  # relative to models/mjcf/

# Arm drives: stiff position servos. Armature stands for the reflected rotor inertia of geared
# industrial drives (assumed) and keeps sqrt(kp / inertia) * timestep well below 1.
ARM_KP = (1.0e5, 1.0e5, 5.0e4, 1.0e4, 1.0e4, 5.0e3)  # N m / rad
ARM_ARMATURE = (5.0, 5.0, 3.0, 1.0, 1.0, 0.5)  # kg m^2
ARM_DAMPRATIO = 1.0  # kv from the joint-space inertia at qpos0: critically damped there

# Gripper: actuator length = total closing travel (gear 2 on the driving finger, the other mimics
# it), so the actuator force equals the squeeze force each fingertip applies to the brick.
GRIPPER_KP = 3000.0  # N / m of closing travel: saturates at GRIPPER_FORCE with the brick held
GRIPPER_KV = 60.0
FINGER_ARMATURE = 0.3  # kg, the finger drive's reflected inertia (assumed)
FINGER_DAMPING = 5.0

TIMESTEP = 0.005
FINGER_FRICTION = 0.4  # FACTS.md
BRICK_FRICTION = 0.6  # clay on clay and on the floor (assumed)
SETOUT_MARK_HALF = [0.12, 0.005, 0.001]  # m: a 240 x 10 x 2 mm strip

PILE_TOP_Z = cell.PILE_POSITION[2] + cell.PILE_LAYERS * cell.BRICK_SIZE[2]
# post_pick: tcp above the pile, tool0 z = world -z, tool0 x (brick length) = world +x
POST_PICK_TCP_POS = np.array(
    [cell.PILE_POSITION[0], cell.PILE_POSITION[1], PILE_TOP_Z + cell.POST_PICK_LIFT]
)
POST_PICK_TCP_MAT = np.diag([1.0, -1.0, -1.0])


def _set_geom_classes(spec: mujoco.MjSpec, visual: mujoco.MjsDefault, collision) -> None:
    """URDF visuals come out with contype 0 (group 1), collisions with contype 1 (group 0)."""
    for geom in spec.geoms:
        is_visual = geom.contype == 0 and geom.conaffinity == 0
        geom.classname = visual if is_visual else collision
        # Let the class decide: clear what the URDF compiler wrote per geom.
        geom.contype, geom.conaffinity = 0, 0
        geom.group = 2 if is_visual else 3
        if is_visual:
            geom.density = 0.0


def _materials_from_rgba(spec: mujoco.MjSpec, prefix: str) -> None:
    """Turn the URDF colours into named materials (mjx.ray needs at least one material)."""
    by_rgba: dict[tuple, str] = {}
    for geom in spec.geoms:
        if geom.group != 2:
            continue
        key = tuple(np.round(geom.rgba, 3))
        if key not in by_rgba:
            by_rgba[key] = f"{prefix}_{len(by_rgba)}"
            spec.add_material(name=by_rgba[key], rgba=geom.rgba)
        geom.material = by_rgba[key]
        geom.rgba = np.array([0.5, 0.5, 0.5, 1.0])  # MJCF default; the material gives the colour


def _add_classes(spec: mujoco.MjSpec, root: str):
    main = spec.add_default(root, spec.default)
    visual = spec.add_default("visual", main)
    visual.geom.contype, visual.geom.conaffinity, visual.geom.group = 0, 0, 2
    visual.geom.density = 0.0
    collision = spec.add_default("collision", main)
    collision.geom.contype, collision.geom.conaffinity, collision.geom.group = 0, 0, 3
    return main, visual, collision


def _strip_frame_inertia(spec: mujoco.MjSpec, names) -> None:
    # The URDFs give frame links 1e-6 kg so PyBullet does not invent 1 kg; MuJoCo needs none.
    for name in names:
        body = spec.body(name)
        body.explicitinertial = False
        body.mass, body.inertia = 0.0, np.zeros(3)


def _set_option(spec: mujoco.MjSpec) -> None:
    spec.option.timestep = TIMESTEP
    # Euler, not implicitfast: with the servos at their force limits (every fast move starts
    # there) MuJoCo C drops the clamped actuators' damping derivative and MJX keeps it, so
    # implicitfast trajectories differ by centimetres; with Euler they agree to 1e-4 rad.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = 20
    spec.option.ls_iterations = 10
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.impratio = 10.0  # stiff friction: a squeezed brick creeps < 1 mm instead of ~10


def build_arm() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(URDF_DIR / "irb2600.urdf"))
    spec.modelname = "irb2600"
    spec.compiler.degree = False
    spec.meshdir = MESHDIR
    for mesh in spec.meshes:
        mesh.file = Path(mesh.file).name
    main, visual, collision = _add_classes(spec, "irb2600")
    _set_geom_classes(spec, visual, collision)
    _materials_from_rgba(spec, "irb2600")
    _strip_frame_inertia(spec, ("flange", "tool0"))
    for body in spec.bodies:
        if body.name != "world":
            body.childclass = main.name
            body.gravcomp = 1.0  # the robot controller's gravity feedforward
    for i, name in enumerate(cell.JOINT_NAMES):
        joint = spec.joint(name)
        joint.armature = ARM_ARMATURE[i]
        actuator = spec.add_actuator(name=name, target=name)
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        actuator.set_to_position(kp=ARM_KP[i], dampratio=ARM_DAMPRATIO)
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = np.array([cell.JOINT_LOWER[i], cell.JOINT_UPPER[i]])
    spec.body("tool0").add_site(name="attachment_site", group=5)
    _set_option(spec)
    spec.add_key(name="home", qpos=cell.Q_HOME, ctrl=cell.Q_HOME)
    return spec


def build_gripper() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(URDF_DIR / "onrobot_2fgp20.urdf"))
    spec.modelname = "onrobot_2fgp20"
    spec.compiler.degree = False
    main, visual, collision = _add_classes(spec, "2fgp20")
    _set_geom_classes(spec, visual, collision)
    _materials_from_rgba(spec, "2fgp20")
    for body in spec.bodies:
        if body.name != "world":
            body.childclass = main.name
            body.gravcomp = 1.0
    for side in ("left", "right"):
        joint = spec.joint(f"{side}_finger_joint")
        joint.armature, joint.damping = FINGER_ARMATURE, [FINGER_DAMPING, 0.0, 0.0]
        # the squeeze limit is the actuator's forcerange; the URDF effort would halve it
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    coupling = spec.equalities[0]  # the URDF mimic: right finger = left finger
    coupling.name = "finger_coupling"
    coupling.solref = np.array([2 * TIMESTEP, 1.0])
    coupling.solimp = np.array([0.99, 0.999, 0.001, 0.5, 2.0])  # fingers stay within 0.5 mm
    actuator = spec.add_actuator(name="gripper", target="left_finger_joint")
    actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
    actuator.gear[0] = 2.0
    actuator.set_to_position(kp=GRIPPER_KP, kv=GRIPPER_KV)
    actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.ctrlrange = np.array([cell.GRIPPER_CTRL_OPEN, cell.GRIPPER_CTRL_CLOSED])
    actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.forcerange = np.array([-cell.GRIPPER_FORCE, cell.GRIPPER_FORCE])
    spec.body("gripper_base").add_site(name="tcp", pos=[0.0, 0.0, cell.TCP_OFFSET], group=5)
    _add_wrist_camera(spec.body("gripper_base"))
    _set_option(spec)
    return spec


def _add_wrist_camera(gripper_base) -> None:
    """The RealSense D405 on the gripper (cell.py: its mount and optics): it looks along
    gripper +z (MuJoCo cameras look along their -z), tilted WRIST_CAMERA_TILT_DEG towards -y,
    image x along gripper x (the brick's length); fovy is its 58 deg across the brick, and the
    renderer gives the image its 87 deg along it (render.camera_rays' fovx_deg)."""
    tilt = np.deg2rad(cell.WRIST_CAMERA_TILT_DEG)
    x_cam = np.array([1.0, 0.0, 0.0])
    z_cam = -np.array([0.0, -np.sin(tilt), np.cos(tilt)])  # minus the viewing direction
    y_cam = np.cross(z_cam, x_cam)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.stack([x_cam, y_cam, z_cam], axis=1).ravel())
    gripper_base.add_camera(name="d405", pos=cell.WRIST_CAMERA_POSITION, quat=quat,
                            fovy=cell.WRIST_CAMERA_FOVY_DEG)


def _brick_classes(spec: mujoco.MjSpec) -> None:
    brick = spec.add_default("brick", spec.default)
    brick.geom.type = mujoco.mjtGeom.mjGEOM_BOX
    brick.geom.size = cell.BRICK_HALF
    brick.geom.contype, brick.geom.conaffinity, brick.geom.group = 0, 0, 0
    brick.geom.material = "clay"
    spec.add_material(name="clay", rgba=[0.70, 0.33, 0.22, 1.0])


def build_brick() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(URDF_DIR / "brick.urdf"))
    spec.modelname = "brick"
    spec.compiler.degree = False
    _brick_classes(spec)
    body = spec.body("brick")
    body.add_freejoint(name="brick")
    for geom in list(body.geoms):
        if geom.contype == 0:  # the URDF visual: a box shape needs only one geom
            spec.delete(geom)
        else:
            geom.classname = spec.find_default("brick")
            geom.name = "brick"
            geom.contype, geom.conaffinity = 0, 0
            geom.material = "clay"
            geom.rgba = np.array([0.5, 0.5, 0.5, 1.0])  # MJCF default; the material colours it
    spec.body("brick").pos = [0.0, 0.0, cell.BRICK_HALF[2]]
    _set_option(spec)
    return spec


def _add_brick_body(parent, spec, name: str, pos, mocap=False, free=False):
    body = parent.add_body(name=name, pos=pos, mocap=mocap)
    geom = body.add_geom(default=spec.find_default("brick"), name=name)
    if free:
        body.add_freejoint(name=name)
        geom.mass = cell.BRICK_MASS  # uniform box inertia follows from the geom
    return body


def _tcp_pose(model: mujoco.MjModel, data: mujoco.MjData):
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)  # mj_jacSite needs the com-based dof axes
    site = model.site("tcp").id
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def solve_post_pick(model: mujoco.MjModel, seed) -> np.ndarray:
    """Damped-least-squares IK for the post_pick tcp pose (arm joints only)."""
    data = mujoco.MjData(model)
    arm_dofs = [model.joint(n).dofadr[0] for n in cell.JOINT_NAMES]
    arm_qpos = [model.joint(n).qposadr[0] for n in cell.JOINT_NAMES]
    data.qpos[arm_qpos] = seed
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(200):
        pos, mat = _tcp_pose(model, data)
        err_rot = np.zeros(3)
        quat_err = np.zeros(4)
        mujoco.mju_mat2Quat(quat_err, (POST_PICK_TCP_MAT @ mat.T).ravel())
        mujoco.mju_quat2Vel(err_rot, quat_err, 1.0)
        err = np.concatenate([POST_PICK_TCP_POS - pos, err_rot])
        if np.linalg.norm(err) < 1e-10:
            break
        mujoco.mj_jacSite(model, data, jacp, jacr, model.site("tcp").id)
        jac = np.vstack([jacp, jacr])[:, arm_dofs]
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(6), err)
        data.qpos[arm_qpos] = np.clip(
            data.qpos[arm_qpos] + step, cell.JOINT_LOWER, cell.JOINT_UPPER
        )
    return data.qpos[arm_qpos].copy()


def _attach_keeping_names(parent: mujoco.MjSpec, child: mujoco.MjSpec, site: str, prefix: str):
    """Attach under a prefix (needed to save the XML), then give elements back their bare names;
    default classes and assets keep the prefix, so `visual`/`collision` exist once per robot."""
    parent.attach(child.copy(), site=parent.site(site), prefix=prefix)

    def strip(name: str) -> str:
        return name[len(prefix) :] if name.startswith(prefix) else name

    for elements in (
        parent.bodies,
        parent.geoms,
        parent.joints,
        parent.actuators,
        parent.sites,
        parent.equalities,
        parent.cameras,
    ):
        for element in elements:
            element.name = strip(element.name)
    for equality in parent.equalities:
        equality.name1, equality.name2 = strip(equality.name1), strip(equality.name2)
    for actuator in parent.actuators:
        actuator.target = strip(actuator.target)


def build_scene(arm: mujoco.MjSpec, gripper: mujoco.MjSpec, brick: mujoco.MjSpec) -> mujoco.MjSpec:
    spec = arm.copy()
    spec.modelname = "bricklax_scene"
    for key in list(spec.keys):
        spec.delete(key)  # re-made below for the whole scene
    _attach_keeping_names(spec, gripper, "attachment_site", "2fgp20/")
    _brick_classes(spec)

    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=300,
        height=300,
        rgb1=[0.42, 0.42, 0.40],
        rgb2=[0.36, 0.36, 0.34],
    )
    floor_material = spec.add_material(name="floor", texrepeat=[5.0, 5.0], reflectance=0.0)
    floor_material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.add_texture(
        name="skybox",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=512,
        height=3072,
        rgb1=[0.3, 0.5, 0.7],
        rgb2=[0.0, 0.0, 0.0],
    )
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.global_.azimuth, spec.visual.global_.elevation = 150.0, -25.0

    world = spec.worldbody
    world.add_light(
        name="sun",
        pos=[0.5, 0.0, 4.0],
        dir=[0.0, 0.0, -1.0],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        material="floor",
        contype=0,
        conaffinity=0,
        group=0,
    )
    # RealSense D456 on a ceiling mount (not modelled), looking straight down (-z world).
    world.add_camera(name="d456", pos=cell.CAMERA_POSITION, fovy=cell.CAMERA_FOVY_DEG)

    _add_brick_body(world, spec, "brick_held", [0.0, 0.0, 0.0], free=True)
    for i in range(cell.N_WALL_BRICKS):
        _add_brick_body(world, spec, f"wall_brick_{i:02d}", cell.SCENE_WALL_PARK[i], mocap=True)
    for i in range(cell.PILE_LAYERS):
        pos = cell.PILE_POSITION + [0.0, 0.0, cell.BRICK_HALF[2] * (2 * i + 1)]
        world.add_geom(default=spec.find_default("brick"), name=f"pile_brick_{i}", pos=pos)
    # The setting-out marks (bricklax.sim.as_built): chalk strips on the slab, visual only, at
    # the wall's line and start; mocap bodies moved at reset, parked below the floor when unused
    spec.add_material(name="chalk", rgba=[0.95, 0.90, 0.35, 1.0])
    for i in range(cell.N_SETOUT_MARKS):
        mark = world.add_body(name=f"setout_mark_{i:02d}", pos=cell.SCENE_MARK_PARK[i], mocap=True)
        mark.add_geom(name=f"setout_mark_{i:02d}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=SETOUT_MARK_HALF, material="chalk", contype=0, conaffinity=0,
                      group=0, mass=0.0)

    # The grasp: brick centre at the tcp, brick axes = tool0 axes (gripper_base is tool0's frame).
    spec.add_equality(
        name="grasp",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="gripper_base",
        name2="brick_held",
        active=True,
        data=np.array([0, 0, 0, 0, 0, cell.TCP_OFFSET, 1, 0, 0, 0, 1.0, 0.0]),
        solref=np.array([2 * TIMESTEP, 1.0]),
    )

    def pair(geom1, geom2, friction, stiff=False):
        new = spec.add_pair(
            geomname1=geom1,
            geomname2=geom2,
            condim=3,
            friction=[friction, friction, 0.005, 0.0001, 0.0001],
        )
        if stiff:  # the grip: stiffest contact the timestep allows, little penetration
            new.solref = [2 * TIMESTEP, 1.0]
            new.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]

    pair("brick_held", "floor", BRICK_FRICTION)
    for i in range(cell.N_WALL_BRICKS):
        pair("brick_held", f"wall_brick_{i:02d}", BRICK_FRICTION)
    for side in ("left", "right"):
        pair(f"{side}_pad_collision", "brick_held", FINGER_FRICTION, stiff=True)
    return spec


def _scene_keyframes(spec: mujoco.MjSpec) -> None:
    model = spec.compile()
    data = mujoco.MjData(model)
    arm_qpos = [model.joint(n).qposadr[0] for n in cell.JOINT_NAMES]
    finger_qpos = [model.joint(f"{s}_finger_joint").qposadr[0] for s in ("left", "right")]
    brick_qpos = model.joint("brick_held").qposadr[0]
    parked = np.concatenate([cell.SCENE_WALL_PARK, cell.SCENE_MARK_PARK])  # as the bodies wait
    keys = {
        "home": (cell.Q_HOME, cell.GRIPPER_CTRL_OPEN / 2, cell.GRIPPER_CTRL_OPEN),
        "post_pick": (cell.Q_POST_PICK, cell.GRIPPER_CTRL_ON_BRICK / 2, cell.GRIPPER_CTRL_CLOSED),
    }
    for name, (q_arm, finger, gripper_ctrl) in keys.items():
        data.qpos[:] = model.qpos0
        data.qpos[arm_qpos] = q_arm
        data.qpos[finger_qpos] = finger
        pos, mat = _tcp_pose(model, data)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, mat.ravel())
        data.qpos[brick_qpos : brick_qpos + 7] = np.concatenate([pos, quat])  # as the weld holds it
        ctrl = np.zeros(model.nu)
        ctrl[[model.actuator(n).id for n in cell.JOINT_NAMES]] = q_arm
        ctrl[model.actuator("gripper").id] = gripper_ctrl
        spec.add_key(
            name=name,
            qpos=data.qpos.copy(),
            ctrl=ctrl,
            mpos=parked.ravel(),
            mquat=np.tile([1.0, 0.0, 0.0, 0.0], cell.N_WALL_BRICKS + cell.N_SETOUT_MARKS),
        )


def check_post_pick(spec: mujoco.MjSpec) -> None:
    """Fail loudly if cell.Q_POST_PICK no longer reaches the post_pick tcp pose."""
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[[model.joint(n).qposadr[0] for n in cell.JOINT_NAMES]] = cell.Q_POST_PICK
    pos, mat = _tcp_pose(model, data)
    if (
        np.linalg.norm(pos - POST_PICK_TCP_POS) > 1e-6
        or np.abs(mat - POST_PICK_TCP_MAT).max() > 1e-6
    ):
        q = solve_post_pick(model, cell.Q_POST_PICK)
        raise SystemExit(
            "bricklax/sim/cell.py Q_POST_PICK no longer reaches the post_pick tcp pose; set it to\n"
            f"Q_POST_PICK = np.array({np.array2string(q, precision=10, separator=', ')})"
        )


def main() -> None:
    MJCF_DIR.mkdir(parents=True, exist_ok=True)
    arm, gripper, brick = build_arm(), build_gripper(), build_brick()
    scene = build_scene(arm, gripper, brick)
    check_post_pick(scene)
    _scene_keyframes(scene)
    for name, spec in (
        ("irb2600", arm),
        ("onrobot_2fgp20", gripper),
        ("brick", brick),
        ("scene", scene),
    ):
        spec.compile()  # fail here, not in a user's loader
        path = MJCF_DIR / f"{name}.xml"
        path.write_text(spec.to_xml())
        mujoco.MjModel.from_xml_path(str(path))  # the written file loads on its own
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
