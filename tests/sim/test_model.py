"""The cell models: kinematics against PyBullet, limits, drives, grip, keyframes, MJX, ids."""

from __future__ import annotations

import math
from pathlib import Path
from xml.etree import ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pybullet
import pytest
from mujoco import mjx

from bricklax.sim import cell, model

TOOL_DOWN = np.diag([1.0, -1.0, -1.0])  # tool0 z = world -z, tool0 x (brick length) = world x
PILE_TOP_Z = cell.PILE_POSITION[2] + cell.PILE_LAYERS * cell.BRICK_SIZE[2]


@pytest.fixture(scope="module")
def mj_model() -> mujoco.MjModel:
    return model.load_model()


@pytest.fixture(scope="module")
def ids(mj_model) -> model.SceneIds:
    return model.scene_ids(mj_model)


def _at_key(mj_model, key: int) -> mujoco.MjData:
    data = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, data, key)
    mujoco.mj_forward(mj_model, data)
    return data


def _site_pose(data, site: int) -> tuple[np.ndarray, np.ndarray]:
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def _angle_deg(rot_a: np.ndarray, rot_b: np.ndarray) -> float:
    cos = (np.trace(rot_a.T @ rot_b) - 1.0) / 2.0
    return math.degrees(math.acos(np.clip(cos, -1.0, 1.0)))


def _tcp_ik(mj_model, ids, q_seed, target_pos, target_mat=TOOL_DOWN) -> np.ndarray:
    """Damped least squares on the tcp site pose; converges in a few dozen steps here."""
    data = mujoco.MjData(mj_model)
    data.qpos[ids.arm_qpos] = q_seed
    jacp, jacr = np.zeros((3, mj_model.nv)), np.zeros((3, mj_model.nv))
    for _ in range(100):
        mujoco.mj_kinematics(mj_model, data)
        mujoco.mj_comPos(mj_model, data)
        pos, mat = _site_pose(data, ids.tcp_site)
        quat_err, rot_err = np.zeros(4), np.zeros(3)
        mujoco.mju_mat2Quat(quat_err, (target_mat @ mat.T).ravel())
        mujoco.mju_quat2Vel(rot_err, quat_err, 1.0)
        err = np.concatenate([target_pos - pos, rot_err])
        mujoco.mj_jacSite(mj_model, data, jacp, jacr, ids.tcp_site)
        jac = np.vstack([jacp, jacr])[:, ids.arm_dofs]
        data.qpos[ids.arm_qpos] += jac.T @ np.linalg.solve(jac @ jac.T + 1e-8 * np.eye(6), err)
    assert np.linalg.norm(err) < 1e-8, "IK did not converge"
    return data.qpos[ids.arm_qpos].copy()


# --- kinematics and limits --------------------------------------------------------------


def test_forward_kinematics_matches_pybullet(mj_model, ids):
    client = pybullet.connect(pybullet.DIRECT)
    try:
        robot = pybullet.loadURDF(
            str(model.cell_urdf_path()), useFixedBase=True, physicsClientId=client
        )
        joints = {}
        for j in range(pybullet.getNumJoints(robot, physicsClientId=client)):
            info = pybullet.getJointInfo(robot, j, physicsClientId=client)
            joints[info[1].decode()] = j
            joints[info[12].decode()] = j  # child link name -> its index
        data = mujoco.MjData(mj_model)
        rng = np.random.default_rng(0)
        qs = np.vstack([np.zeros(6), rng.uniform(cell.JOINT_LOWER, cell.JOINT_UPPER, (199, 6))])
        pos_err, rot_err = [], []
        for q in qs:
            data.qpos[ids.arm_qpos] = q
            mujoco.mj_kinematics(mj_model, data)
            for name, j in zip(cell.JOINT_NAMES, range(6), strict=True):
                pybullet.resetJointState(robot, joints[name], q[j], physicsClientId=client)
            for site, link in ((ids.attachment_site, "tool0"), (ids.tcp_site, "tcp")):
                state = pybullet.getLinkState(
                    robot, joints[link], computeForwardKinematics=True, physicsClientId=client
                )
                pb_mat = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                pos, mat = _site_pose(data, site)
                pos_err.append(np.linalg.norm(pos - np.array(state[4])))
                rot_err.append(_angle_deg(mat, pb_mat))
            if not q.any():
                tool0 = data.site_xpos[ids.attachment_site]
                np.testing.assert_allclose(tool0, [1.030, 0.0, 1.260], atol=1e-9)
                tcp_at_zero = cell.TOOL0_AT_ZERO + [cell.TCP_OFFSET, 0.0, 0.0]  # tool0 z = x
                np.testing.assert_allclose(state[4], tcp_at_zero, atol=1e-6)
    finally:
        pybullet.disconnect(client)
    assert max(pos_err) < 1e-3, f"tool0/tcp position differs by {max(pos_err):.2e} m"
    assert max(rot_err) < 0.1, f"tool0/tcp orientation differs by {max(rot_err):.3f} deg"


def test_joint_limits_and_sizes(mj_model, ids):
    np.testing.assert_allclose(mj_model.jnt_range[ids.arm_joints, 0], cell.JOINT_LOWER)
    np.testing.assert_allclose(mj_model.jnt_range[ids.arm_joints, 1], cell.JOINT_UPPER)
    np.testing.assert_allclose(mj_model.actuator_ctrlrange[ids.arm_actuators, 0], cell.JOINT_LOWER)
    np.testing.assert_allclose(mj_model.actuator_ctrlrange[ids.arm_actuators, 1], cell.JOINT_UPPER)
    for urdf in ("irb2600.urdf", "cell.urdf"):
        root = ET.parse(model.MODELS_DIR / "urdf" / urdf).getroot()
        joints = {j.get("name"): j for j in root.iter("joint")}
        for i, name in enumerate(cell.JOINT_NAMES):
            limit = joints[name].find("limit")
            assert float(limit.get("velocity")) == pytest.approx(cell.JOINT_MAX_SPEED[i])
            assert float(limit.get("lower")) == pytest.approx(cell.JOINT_LOWER[i])
            assert float(limit.get("upper")) == pytest.approx(cell.JOINT_UPPER[i])
    for geom in (ids.brick_held_geom, *ids.wall_geoms):
        np.testing.assert_allclose(mj_model.geom_size[geom], [0.115, 0.0565, 0.0295])
    assert mj_model.body_mass[ids.brick_held_body] == pytest.approx(cell.BRICK_MASS)
    assert mj_model.cam_fovy[ids.camera] == pytest.approx(cell.CAMERA_FOVY_DEG)
    np.testing.assert_allclose(mj_model.cam_pos[ids.camera], cell.CAMERA_POSITION)


def test_gripper_aperture_and_fingertip_height(mj_model, ids):
    data = _at_key(mj_model, ids.home_key)
    _, tool = _site_pose(data, ids.tcp_site)

    def inner_faces() -> tuple[float, float]:
        """Inner faces of the two pads along tool0 y, relative to the tcp."""
        mujoco.mj_kinematics(mj_model, data)
        faces = []
        for geom in ids.pad_geoms:
            centre = tool.T @ (data.geom_xpos[geom] - data.site_xpos[ids.tcp_site])
            faces.append(abs(centre[1]) - mj_model.geom_size[geom][1])
        return faces[0], faces[1]

    data.qpos[ids.finger_qpos] = 0.0
    assert sum(inner_faces()) == pytest.approx(cell.GRIPPER_MAX_APERTURE)  # fully open
    data.qpos[ids.finger_qpos] = cell.GRIPPER_CTRL_ON_BRICK / 2
    assert sum(inner_faces()) == pytest.approx(cell.BRICK_SIZE[1])  # touching the brick
    for geom in ids.pad_geoms:  # pads centred on the brick's mid-height, none below its bottom
        centre = tool.T @ (data.geom_xpos[geom] - data.site_xpos[ids.tcp_site])
        assert centre[2] == pytest.approx(0.0, abs=1e-9)
        assert centre[2] + mj_model.geom_size[geom][2] < cell.BRICK_HALF[2]
    assert mj_model.actuator_forcerange[ids.gripper_actuator, 1] == pytest.approx(150.0)


# --- drives, grip, keyframes (C engine) -------------------------------------------------


def test_arm_tracks_a_step_command(mj_model, ids):
    data = _at_key(mj_model, ids.post_pick_key)
    step = 0.1  # rad on every joint at once
    data.ctrl[ids.arm_actuators] += step
    errors = []
    for _ in range(int(1.0 / mj_model.opt.timestep)):
        mujoco.mj_step(mj_model, data)
        errors.append(data.qpos[ids.arm_qpos] - data.ctrl[ids.arm_actuators])
    errors = np.array(errors)
    settled = int(0.3 / mj_model.opt.timestep)
    assert np.abs(errors[settled:]).max() < 1e-3, "not settled within 1 mrad after 0.3 s"
    assert errors.max() < 0.1 * step, "overshoot above 10 %"
    assert np.isfinite(data.qacc).all()


def test_gripper_lifts_and_holds_a_free_brick(mj_model, ids):
    """Weld off: the brick rests on the floor, the fingers close on it, the arm lifts it."""
    pick = np.array([1.0, 0.0, cell.BRICK_HALF[2]])  # brick centre on the floor
    q_pick = _tcp_ik(mj_model, ids, [0.0, 0.5, 0.3, 0.0, 0.8, 0.0], pick)
    q_lift = _tcp_ik(mj_model, ids, q_pick, pick + [0.0, 0.0, 0.3])
    data = mujoco.MjData(mj_model)
    data.eq_active[ids.grasp_eq] = 0
    data.qpos[ids.arm_qpos] = data.ctrl[ids.arm_actuators] = q_pick
    data.qpos[ids.brick_held_qpos : ids.brick_held_qpos + 7] = [*pick, 1.0, 0.0, 0.0, 0.0]
    data.ctrl[ids.gripper_actuator] = cell.GRIPPER_CTRL_OPEN
    dt = mj_model.opt.timestep

    def brick_in_tcp() -> np.ndarray:
        pos, mat = _site_pose(data, ids.tcp_site)
        return mat.T @ (data.xpos[ids.brick_held_body] - pos)

    for _ in range(int(0.3 / dt)):  # settle on the floor, fingers open
        mujoco.mj_step(mj_model, data)
    data.ctrl[ids.gripper_actuator] = cell.GRIPPER_CTRL_CLOSED
    for _ in range(int(1.0 / dt)):
        mujoco.mj_step(mj_model, data)
    assert data.actuator_force[ids.gripper_actuator] == pytest.approx(cell.GRIPPER_FORCE)
    grasped = brick_in_tcp()
    for i in range(int(1.0 / dt)):  # minimum-jerk lift by 0.3 m over 1 s
        s = (i + 1) * dt
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        data.ctrl[ids.arm_actuators] = q_pick + blend * (q_lift - q_pick)
        mujoco.mj_step(mj_model, data)
    for _ in range(int(2.0 / dt)):  # hold
        mujoco.mj_step(mj_model, data)
    slip = np.linalg.norm(brick_in_tcp() - grasped)
    assert data.xpos[ids.brick_held_body][2] > pick[2] + 0.29, "brick was not lifted"
    assert slip < 5e-3, f"brick slipped {slip * 1e3:.1f} mm in the grip"


def test_post_pick_keyframe(mj_model, ids):
    key = mj_model.key(ids.post_pick_key)
    np.testing.assert_allclose(key.qpos[ids.arm_qpos], cell.Q_POST_PICK, atol=1e-5)
    np.testing.assert_allclose(key.ctrl[ids.arm_actuators], cell.Q_POST_PICK, atol=1e-5)
    np.testing.assert_allclose(mj_model.key(ids.home_key).qpos[ids.arm_qpos], cell.Q_HOME)
    data = _at_key(mj_model, ids.post_pick_key)
    pos, mat = _site_pose(data, ids.tcp_site)
    expected = [cell.PILE_POSITION[0], cell.PILE_POSITION[1], PILE_TOP_Z + cell.POST_PICK_LIFT]
    np.testing.assert_allclose(pos, expected, atol=1e-3)
    assert _angle_deg(mat, TOOL_DOWN) < 0.1  # tool down, brick length along world x
    brick_mat = data.xmat[ids.brick_held_body].reshape(3, 3)
    assert np.linalg.norm(data.xpos[ids.brick_held_body] - pos) < 1e-4  # qpos agrees with weld
    assert _angle_deg(brick_mat, mat) < 0.01
    for _ in range(int(1.0 / mj_model.opt.timestep)):
        mujoco.mj_step(mj_model, data)
    pos, mat = _site_pose(data, ids.tcp_site)
    drift = np.linalg.norm(data.xpos[ids.brick_held_body] - pos)
    assert drift < 2e-3, f"welded brick drifted {drift * 1e3:.2f} mm from the tcp"
    assert np.linalg.norm(pos - expected) < 2e-3, "arm sagged away from post_pick"


# --- MJX --------------------------------------------------------------------------------


@pytest.mark.slow
def test_mjx_steps_and_depth_rays(mj_model, ids):
    mx = model.load_mjx_model(mj_model)
    data = _at_key(mj_model, ids.post_pick_key)
    dx = mjx.put_data(mj_model, data, impl="jax")

    @jax.jit
    def hundred_steps(d):
        return jax.lax.fori_loop(0, 100, lambda _, x: mjx.step(mx, x), d)

    out = hundred_steps(dx)
    assert np.isfinite(np.asarray(out.qpos)).all() and np.isfinite(np.asarray(out.qvel)).all()
    tcp = np.asarray(out.site_xpos[ids.tcp_site])
    assert np.linalg.norm(np.asarray(out.xpos[ids.brick_held_body]) - tcp) < 2e-3

    @jax.jit
    def depth_down(d, mocap_pos):
        d = mjx.kinematics(mx, d.replace(mocap_pos=mocap_pos))
        origin, axis_z = d.cam_xpos[ids.camera], d.cam_xmat[ids.camera][:, 2]
        return mjx.ray(mx, d, origin, -axis_z)  # MuJoCo cameras look along their -z

    dist, geom = depth_down(out, out.mocap_pos)
    assert int(geom) == ids.floor_geom
    assert float(dist) == pytest.approx(cell.CAMERA_POSITION[2], abs=1e-4)
    on_floor_under_camera = [cell.CAMERA_POSITION[0], cell.CAMERA_POSITION[1], cell.BRICK_HALF[2]]
    brick_under = out.mocap_pos.at[ids.wall_mocap[0]].set(jnp.array(on_floor_under_camera))
    dist, geom = depth_down(out, brick_under)
    assert int(geom) == ids.wall_geoms[0]
    assert float(dist) == pytest.approx(cell.CAMERA_POSITION[2] - cell.BRICK_SIZE[2], abs=1e-4)
    assert jnp.all(jnp.isfinite(out.qacc))


def test_fused_static_bodies_keep_the_dynamics():
    """`fuse_static` merges the joint-less bodies into their parents: three fewer bodies, the
    same geoms in the same order, and the same motion (with every contact pair) to 1e-9."""
    fused, plain = model.load_model(fuse_static=True), model.load_model()
    assert fused.nbody == plain.nbody - 3
    assert [fused.geom(i).name for i in range(fused.ngeom)] == [
        plain.geom(i).name for i in range(plain.ngeom)]
    datas = []
    for m in (fused, plain):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(model.POST_PICK_KEY).id)
        d.ctrl[:6] += [0.3, -0.2, 0.2, 0.5, -0.3, 0.4]  # a fast move of every joint
        for _ in range(400):  # 2 s
            mujoco.mj_step(m, d)
        datas.append(d)
    np.testing.assert_allclose(datas[0].qpos, datas[1].qpos, atol=1e-9)
    np.testing.assert_allclose(datas[0].geom_xpos, datas[1].geom_xpos, atol=1e-9)
    assert np.abs(datas[0].qpos[:6] - datas[0].ctrl[:6]).max() < 0.05  # it did move


def test_rigid_grasp_holds_the_brick_where_the_weld_does():
    """`rigid_grasp`: 6 dofs, no constraint rows (MJX then skips its solver), the arm's mass
    and keyframes kept, and at any arm pose the brick sits at the welded model's tcp (where the
    weld holds it), the fingers where the post-pick keyframe closes them."""
    rigid = model.load_model(wall_pairs=False, held_pairs=False, fuse_static=True,
                             rigid_grasp=True)
    welded = model.load_model(wall_pairs=False, held_pairs=False, fuse_static=True)
    ids, wids = model.scene_ids(rigid), model.scene_ids(welded)
    assert ids.rigid_grasp and not wids.rigid_grasp
    assert rigid.nv == 6 and rigid.nu == 6 and rigid.neq == 0 and ids.gripper_actuator == -1
    assert len(ids.finger_joints) == 0 and ids.brick_held_qpos == ids.grasp_eq == -1
    assert mjx.make_data(rigid)._impl.efc_J.shape[0] == 0
    assert rigid.body_subtreemass[0] == pytest.approx(welded.body_subtreemass[0])
    rng = np.random.default_rng(0)
    for k in range(4):
        d, w = mujoco.MjData(rigid), mujoco.MjData(welded)
        mujoco.mj_resetDataKeyframe(rigid, d, ids.post_pick_key)
        mujoco.mj_resetDataKeyframe(welded, w, wids.post_pick_key)
        if k:
            d.qpos[ids.arm_qpos] = w.qpos[wids.arm_qpos] = rng.uniform(-0.6, 0.6, 6)
        mujoco.mj_forward(rigid, d)
        mujoco.mj_forward(welded, w)
        np.testing.assert_allclose(d.xpos[ids.brick_held_body], w.site_xpos[wids.tcp_site],
                                   atol=1e-9)
        tcp_rot = w.site_xmat[wids.tcp_site].reshape(3, 3)
        np.testing.assert_allclose(d.xmat[ids.brick_held_body].reshape(3, 3), tcp_rot, atol=1e-9)
        for pad in model.FINGER_PADS:
            np.testing.assert_allclose(d.geom_xpos[rigid.geom(pad).id],
                                       w.geom_xpos[welded.geom(pad).id], atol=1e-9)


def test_rigid_brick_velocity_is_its_bodys():
    """env.held_brick_velocity for a rigid grasp (qvel @ cdof) equals MuJoCo's own velocity of
    the brick's body frame."""
    from bricklax.sim import designs
    from bricklax.sim import env as E
    from bricklax.sim.env_config import EnvConfig

    env = E.BrickEnv(designs.training_pool(1).designs,
                     EnvConfig(wall_contacts="rigid", render=False))
    m = env.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, env.ids.post_pick_key)
    d.qvel[:] = np.random.default_rng(1).normal(size=m.nv)
    mujoco.mj_forward(m, d)
    lin, ang = env.held_brick_velocity(mjx.put_data(m, d, impl="jax"))
    expected = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, env.ids.brick_held_body,
                             expected, 0)
    np.testing.assert_allclose(np.asarray(ang), expected[:3], atol=1e-5)
    np.testing.assert_allclose(np.asarray(lin), expected[3:], atol=1e-5)
    with pytest.raises(ValueError, match="held_pairs=False"):
        model.load_model(rigid_grasp=True)


def test_rigid_brick_pose_keeps_up_with_the_arm():
    """After a step `xpos` is one substep old; env.held_brick_pose carries the rigid brick's
    pose forward by the joints' new velocities: during a swing of every joint at its rated
    speed (implicitfast, 10 ms; the servos close each 40 ms command step at up to 15 rad/s) it
    stays within 5 mm and 1 deg of the brick's true pose at the new joint angles (measured
    3.3 mm, 0.57 deg), where the stale body pose lags by 4.6 cm and 13.7 deg."""
    from bricklax.sim import designs
    from bricklax.sim import env as E
    from bricklax.sim.env_config import EnvConfig
    from bricklax.sim.rotations import quat_conjugate, quat_mul, quat_to_rotvec

    env = E.BrickEnv(designs.training_pool(1).designs,
                     EnvConfig(wall_contacts="rigid", render=False, integrator="implicitfast",
                               substeps=4, physics_dt=0.01))
    m, body = env.mj_model, env.ids.brick_held_body
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, env.ids.post_pick_key)
    goal = d.ctrl[:6] + [1.0, -0.5, 0.5, 1.0, -0.8, 1.0]  # a fast move of every joint
    step = np.asarray(env.max_joint_step)  # commanded at the rated joint speeds, as the env does
    pose = jax.jit(env.held_brick_pose)
    worst_pos = worst_ang = stale = 0.0
    for k in range(40):  # 0.4 s
        if k % 4 == 0:
            d.ctrl[:6] += np.clip(goal - d.ctrl[:6], -step, step)
        mujoco.mj_step(m, d)
        truth = mujoco.MjData(m)
        truth.qpos[:] = d.qpos
        mujoco.mj_kinematics(m, truth)
        pos, quat = pose(mjx.put_data(m, d, impl="jax"))
        worst_pos = max(worst_pos, float(np.linalg.norm(np.asarray(pos) - truth.xpos[body])))
        diff = quat_mul(quat_conjugate(jnp.asarray(truth.xquat[body])), quat)
        worst_ang = max(worst_ang, float(np.degrees(np.linalg.norm(quat_to_rotvec(diff)))))
        stale = max(stale, float(np.linalg.norm(d.xpos[body] - truth.xpos[body])))
    assert stale > 0.03, stale  # the arm did swing fast
    assert worst_pos < 5e-3 and worst_ang < 1.0, (worst_pos, worst_ang, stale)


# --- the API's errors -------------------------------------------------------------------


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "no_such_scene.xml"
    with pytest.raises(FileNotFoundError, match="no_such_scene.xml"):
        model.load_model(path)


def test_missing_name_is_named(tmp_path):
    spec = mujoco.MjSpec.from_file(str(model.scene_path()))
    spec.meshdir = str(model.MODELS_DIR / "assets" / "irb2600" / "meshes")  # file moves to tmp
    spec.delete(spec.site("tcp"))
    path = Path(tmp_path) / "scene_without_tcp.xml"
    path.write_text(spec.to_xml())
    broken = model.load_model(path)
    with pytest.raises(KeyError, match=r"scene_without_tcp\.xml has no site named 'tcp'"):
        model.scene_ids(broken)
