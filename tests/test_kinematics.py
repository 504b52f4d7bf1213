import jax
import mujoco
import numpy as np

from bricklax import cell, kinematics, model


def test_matches_mujoco_at_random_configurations():
    m = model.load_model()
    ids = model.scene_ids(m)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    fk = jax.jit(kinematics.tcp_pose)
    jac = jax.jit(kinematics.tcp_jacobian)
    for q in rng.uniform(cell.JOINT_LOWER, cell.JOINT_UPPER, size=(50, 6)):
        d.qpos[ids.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        pos, rot = fk(q.astype(np.float32))
        np.testing.assert_allclose(pos, d.site_xpos[ids.tcp_site], atol=2e-5)
        np.testing.assert_allclose(rot, d.site_xmat[ids.tcp_site].reshape(3, 3), atol=2e-5)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, ids.tcp_site)
        j = np.asarray(jac(q.astype(np.float32)))
        np.testing.assert_allclose(j[:3], jacp[:, ids.arm_dofs], atol=1e-4)
        np.testing.assert_allclose(j[3:], jacr[:, ids.arm_dofs], atol=1e-5)


def test_tool0_at_zero():
    pos, rot = kinematics.tcp_pose(np.zeros(6, np.float32))
    np.testing.assert_allclose(pos, cell.TOOL0_AT_ZERO + [cell.TCP_OFFSET, 0, 0], atol=1e-6)
    np.testing.assert_allclose(rot[:, 2], [1.0, 0.0, 0.0], atol=1e-6)  # tool z along world x
