"""The arm's forward kinematics and the tool features against MuJoCo's own kinematics."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.learn import networks
from bricklax.sim import cell, designs, model
from bricklax.sim import env as E
from bricklax.sim import kinematics as K
from bricklax.sim.env_config import EnvConfig


@pytest.fixture(scope="module")
def scene():
    m = model.load_model()
    return m, model.scene_ids(m), mujoco.MjData(m)


def test_tcp_pose_matches_mujoco_site_within_1e_5(scene):
    m, ids, d = scene
    rng = np.random.default_rng(0)
    qs = rng.uniform(cell.JOINT_LOWER, cell.JOINT_UPPER, size=(50, 6))
    pos, rot = K.tcp_pose(jnp.asarray(qs))  # batched call
    for q, p, r in zip(qs, np.asarray(pos), np.asarray(rot), strict=True):
        d.qpos[ids.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(p, d.site_xpos[ids.tcp_site], atol=1e-5)
        np.testing.assert_allclose(r.ravel(), d.site_xmat[ids.tcp_site], atol=1e-5)


def test_held_brick_frame_is_the_tcp_frame(scene):
    m, ids, d = scene
    mujoco.mj_resetDataKeyframe(m, d, m.key(model.POST_PICK_KEY).id)
    mujoco.mj_forward(m, d)
    pos, rot = K.tcp_pose(jnp.asarray(d.qpos[ids.arm_qpos]))
    np.testing.assert_allclose(np.asarray(pos), d.xpos[ids.brick_held_body], atol=1e-5)
    np.testing.assert_allclose(np.asarray(rot).ravel(), d.xmat[ids.brick_held_body], atol=1e-5)


def test_tool_features_read_the_error_to_the_target(scene):
    m, ids, d = scene
    mujoco.mj_resetDataKeyframe(m, d, m.key(model.POST_PICK_KEY).id)
    mujoco.mj_forward(m, d)
    q = d.qpos[ids.arm_qpos].copy()
    tcp = d.site_xpos[ids.tcp_site]
    xmat = d.site_xmat[ids.tcp_site].reshape(3, 3)
    target = tcp + np.array([0.003, -0.002, -0.05])
    yaw = np.arctan2(xmat[1, 0], xmat[0, 0]) + 0.1
    f = np.asarray(K.tool_features(jnp.asarray(q), jnp.asarray(target), jnp.float32(yaw)))
    assert f.shape == (K.TOOL_FEATURES,)
    np.testing.assert_allclose(f[0:3], tcp, atol=1e-5)
    np.testing.assert_allclose(f[3:6], target - tcp, atol=1e-5)
    np.testing.assert_allclose(f[6:9], xmat.T @ (target - tcp), atol=1e-5)
    np.testing.assert_allclose(f[9:12], np.tanh((target - tcp) / K.FINE_SCALE), atol=1e-4)
    np.testing.assert_allclose(f[12:15], xmat[:, 2], atol=1e-5)  # tool z: down at post-pick
    np.testing.assert_allclose(f[15:19], [np.sin(0.1), np.cos(0.1), np.sin(0.2), np.cos(0.2)],
                               atol=1e-5)


def test_network_features_from_the_env_state_match_the_brick(scene):
    """What the policy reads from the 17-d state: the held brick's error to its target, as the
    env measures it from MuJoCo's pose of the brick."""
    pool = designs.training_pool(2, seed=0).designs
    env = E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, render=False))
    import jax

    state = env.reset(jax.random.PRNGKey(3))
    f = np.asarray(networks.state_features(state.obs["state"]))
    tool = f[networks.STATE_FEATURES - K.TOOL_FEATURES:]
    brick, _ = env.held_brick_pose(state.pipeline_state)
    target = np.asarray(state.info["target_pos"])
    np.testing.assert_allclose(tool[3:6], target - np.asarray(brick), atol=1e-4)
