"""The MJX proxy image of a PyBullet state (`pybullet_runner.proxy_camera`): the wrist camera
rides the gripper, so its image follows the arm as the env's own does."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from bricklax.evaluation.pybullet_runner import proxy_camera
from bricklax.sim import designs
from bricklax.sim import env as E
from bricklax.sim.env_config import EnvConfig


@pytest.mark.slow
def test_the_proxy_wrist_image_is_the_envs_at_the_same_joints():
    design = designs.unseen_split(2).designs[:1]
    episode = proxy_camera(design, 16, "both")(0, 3)
    env = E.BrickEnv(design, EnvConfig(image_height=16, image_width=16, cameras="both",
                                       auto_reset=False))
    # jitted: op by op, MJX's reset and forward pass take a minute on a 2-core CPU; compiled,
    # they come from the persistent cache
    state = jax.jit(env.reset_to)(jax.random.PRNGKey(0),
                                  jnp.asarray(design[0].params, jnp.float32), 3)
    q = state.pipeline_state.qpos.at[env.ids.arm_qpos].add(
        jnp.array([0.3, -0.2, 0.2, 0.4, 0.3, 0.5]))
    # the env's image of the moved arm, its kinematics and camera poses brought up to date
    data = jax.jit(mjx.forward)(env.mjx_model, state.pipeline_state.replace(qpos=q))
    want = np.asarray(jax.jit(env.observe)(data, state.info)["image"])
    got = episode(np.asarray(q))
    start = episode(np.asarray(state.pipeline_state.qpos))
    assert got.shape == (16, 16, 8)
    wrist = slice(4, 8)
    assert np.mean(got[..., wrist] != start[..., wrist]) > 0.2  # the wrist view moved
    np.testing.assert_array_equal(got, want)
