"""BrickEnv under brax's own training wrappers and registry (CPU, 2 worlds, 16 x 16 image).

One wrapped env, compiled once: brax's evaluation stack (EvalWrapper over `training.wrap`,
which is VmapWrapper, EpisodeWrapper and AutoResetWrapper, what brax's agents train on), with
`episode_length` shorter than the env's `max_steps`, so that the wrapper's time limit and the
env's own (forced in one world) both end episodes in one rollout.
"""

import brax.envs
import jax
import numpy as np
import pytest
from brax.envs.wrappers import training

from bricklax.sim import contract, designs
from bricklax.sim import env as E
from bricklax.sim.env_config import EnvConfig
from bricklax.sim.episode import METRIC_NAMES

N_WORLDS = 2
MAX_STEPS = 6
EPISODE_LENGTH = 4
WRAPPER_INFO = ("steps", "truncation", "episode_done", "episode_metrics", "first_obs",
                "first_pipeline_state", "eval_metrics")


@pytest.fixture(scope="module")
def wrapped():
    env = brax.envs.get_environment(
        "bricklax", pool=designs.training_pool(3).designs, image_height=16, image_width=16,
        max_steps=MAX_STEPS, render_method="scan",
    )
    stack = training.EvalWrapper(training.wrap(env, episode_length=EPISODE_LENGTH))
    return env, jax.jit(stack.reset), jax.jit(stack.step), jax.jit(jax.vmap(env.sensor.render_full))


def _hold(state):
    """Actions that command the current joint targets: the arm holds still at the pile."""
    return jax.vmap(contract.normalize_joints)(state.info["q_cmd"])


def _world(tree, w):
    return jax.tree.map(lambda a: np.asarray(a[w]), tree)


def _assert_consistent(env, render_full, state):
    """Physics, observation and info describe one world: the state vector's target and design
    are `info`'s, the wall bricks laid are that design's, and the layered image equals a full
    render of the physics (so the static layer in `info` is this wall's too)."""
    obs = np.asarray(state.obs["state"])
    np.testing.assert_allclose(obs[:, 6:9], state.info["target_pos"], atol=1e-6)
    np.testing.assert_allclose(
        obs[:, 12:], designs.normalize_params(np.asarray(state.info["design"])), atol=1e-5
    )
    for w in range(N_WORLDS):
        pos, _ = designs.brick_targets(np.asarray(state.info["design"][w], float))
        k = int(state.info["brick_index"][w])
        mocap = np.asarray(state.pipeline_state.mocap_pos[w][env.ids.wall_mocap])
        np.testing.assert_allclose(mocap[:k], pos[:k], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(state.obs["image"]),
                                  np.asarray(render_full(state.pipeline_state)))


def test_registered_factory_builds_the_configured_env():
    pool = designs.training_pool(3).designs
    env = brax.envs.get_environment("bricklax", pool=pool, config=EnvConfig(max_steps=9),
                                    image_height=16, image_width=24)
    assert isinstance(env, E.BrickEnv)
    assert (env.config.max_steps, env.config.image_height, env.config.image_width) == (9, 16, 24)
    assert env.pool.shape == (len(pool), 5)
    default = E.make_env(render=False)
    assert default.pool.shape == (len(designs.training_pool().designs), 5)  # the training pool
    assert default.config == EnvConfig(render=False)
    with pytest.raises(TypeError):
        E.make_env(pool, image_size=16)  # not an EnvConfig field


@pytest.mark.slow
def test_training_wrappers_keep_their_keys_and_both_auto_resets_work(wrapped):
    env, reset, step, render_full = wrapped
    first = reset(jax.random.split(jax.random.PRNGKey(7), N_WORLDS))
    assert set(WRAPPER_INFO) <= set(first.info)
    state = step(first, _hold(first))

    # world 0 one step from the env's own time limit: the env ends it and resets it itself
    state = state.replace(info={**state.info, "env_steps": state.info["env_steps"].at[0].set(
        MAX_STEPS - 1)})
    state = step(state, _hold(state))
    np.testing.assert_array_equal(state.done, [1, 0])
    np.testing.assert_array_equal(state.metrics["timeout"], [1, 0])
    np.testing.assert_array_equal(state.info["truncation"], [0, 0])  # not the wrapper's limit
    np.testing.assert_array_equal(state.info["env_steps"], [0, 2])
    assert set(WRAPPER_INFO) <= set(state.info)
    assert set(METRIC_NAMES) | {"reward"} <= set(state.metrics)  # EvalWrapper's "reward"
    assert set(METRIC_NAMES) <= set(state.info["episode_metrics"])
    np.testing.assert_array_equal(state.info["episode_metrics"]["timeout"], [1, 0])
    np.testing.assert_array_equal(state.info["episode_metrics"]["length"], [2, 2])
    # world 0 is a new world (design or brick), and the wrapper's restore put back that one
    new = (np.any(np.asarray(state.info["design"][0]) != np.asarray(first.info["design"][0]))
           or int(state.info["brick_index"][0]) != int(first.info["brick_index"][0]))
    assert new
    _assert_consistent(env, render_full, state)
    np.testing.assert_array_equal(state.obs["image"][0], state.info["first_obs"]["image"][0])

    # world 1 reaches the wrapper's episode_length: the wrapper restores its first state
    for _ in range(2):
        state = step(state, _hold(state))
    np.testing.assert_array_equal(state.done, [0, 1])
    np.testing.assert_array_equal(state.info["truncation"], [0, 1])
    np.testing.assert_array_equal(state.metrics["timeout"], [0, 0])
    np.testing.assert_array_equal(_world(state.obs, 1)["image"], _world(first.obs, 1)["image"])
    np.testing.assert_array_equal(state.pipeline_state.qpos[1], first.pipeline_state.qpos[1])
    _assert_consistent(env, render_full, state)

    # the env's episode restarted with the restored world: its own limit is MAX_STEPS away
    state = step(state, _hold(state))
    np.testing.assert_array_equal(state.info["env_steps"], [3, 1])
    np.testing.assert_array_equal(state.info["steps"], [3, 1])
    state = step(state, _hold(state))
    np.testing.assert_array_equal(state.done, [1, 0])  # world 0 at the wrapper's limit
    np.testing.assert_array_equal(state.info["truncation"], [1, 0])
    np.testing.assert_array_equal(state.metrics["timeout"], [0, 0])
    assert np.all(np.isfinite(np.asarray(state.reward)))
