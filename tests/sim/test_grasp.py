"""The grasp offset: drawn within its ranges, held by the weld in both engines, inverted by the
privileged expert, and absent (bit for bit) when the uncertainty is zero."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.expert.core import BatchedExpert
from bricklax.sim import contract, grasp
from bricklax.sim import env as E
from bricklax.sim.env_config import EnvConfig, Uncertainty
from bricklax.sim.rotations import quat_to_rpy

U = Uncertainty(grasp_along=0.02, grasp_across=0.003, grasp_yaw_deg=3.0)


def _offset_now(env, states):
    """The held brick's pose in the tcp frame, read off the data (tcp site, brick free joint)."""
    d = states.pipeline_state
    tcp_pos, tcp_mat = d.site_xpos[:, env.ids.tcp_site], d.site_xmat[:, env.ids.tcp_site]
    pos, quat = jax.vmap(env.held_brick_pose)(d)
    rel = jnp.einsum("bji,bj->bi", tcp_mat, pos - tcp_pos)
    return np.asarray(rel), np.asarray(quat)


def test_draw_is_within_the_ranges_and_spreads():
    offsets = np.asarray(jax.vmap(lambda k: grasp.draw(k, U))(
        jax.random.split(jax.random.PRNGKey(0), 2000)))
    yaw = np.rad2deg(np.asarray(quat_to_rpy(offsets[:, 3:]))[:, 2])
    for values, half in ((offsets[:, 0], 0.02), (offsets[:, 1], 0.003), (yaw, 3.0)):
        assert np.max(np.abs(values)) <= half * (1 + 1e-5)
        assert np.std(values) == pytest.approx(half / np.sqrt(3), rel=0.08)  # uniform
    assert np.all(offsets[:, 2] == 0.0)


def test_brick_and_tcp_poses_invert():
    offset = grasp.draw(jax.random.PRNGKey(3), U)
    tcp_pos, tcp_quat = jnp.array([0.4, -0.2, 0.7]), jnp.array([0.0, 1.0, 0.0, 0.0])
    pos, quat = grasp.brick_at(tcp_pos, tcp_quat, offset)
    back_pos, back_quat = grasp.tcp_for_brick(pos, quat, offset)
    np.testing.assert_allclose(back_pos, tcp_pos, atol=1e-6)
    np.testing.assert_allclose(np.abs(back_quat @ tcp_quat), 1.0, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["native", "mjx"])
def test_weld_holds_the_drawn_offset_while_the_arm_moves(engine):
    env = E.make_env(config=EnvConfig(render=False, wall_contacts="kinematic", engine=engine,
                                      uncertainty=U, auto_reset=False))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4))
    drawn = np.asarray(states.info["grasp"][:, :3])
    assert np.all(np.abs(drawn[:, 0]) > 1e-4)
    rel, _ = _offset_now(env, states)
    np.testing.assert_allclose(rel, drawn, atol=1e-5)  # the reset puts the brick there
    step = jax.jit(jax.vmap(env.step))
    q = states.pipeline_state.qpos[:, env.ids.arm_qpos]
    action = contract.normalize_joints(q + jnp.array([0.3, 0.2, -0.2, 0.5, 0.3, 0.8]))
    for _ in range(15):
        states = step(states, action)
    rel, _ = _offset_now(env, states)
    # the weld is soft: within 0.3 mm of the draw after a fast move of every joint
    np.testing.assert_allclose(rel, drawn, atol=3e-4)


def test_zero_uncertainty_adds_nothing():
    env = E.make_env(config=EnvConfig(render=False, wall_contacts="kinematic"))
    state = env.reset(jax.random.PRNGKey(0))
    assert "grasp" not in state.info
    rel, _ = _offset_now(env, jax.tree.map(lambda x: x[None], state))
    np.testing.assert_allclose(rel, 0.0, atol=1e-5)  # the keyframe: float32 of the tcp


def test_privileged_expert_places_the_offset_brick():
    cfg = EnvConfig(render=False, wall_contacts="kinematic", uncertainty=U, auto_reset=False,
                    success="strict")
    env = E.make_env(config=cfg)
    expert = BatchedExpert(env)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 6))
    step = jax.jit(jax.vmap(env.step))
    done = np.zeros(6, bool)
    strict = np.zeros(6, bool)
    for _ in range(cfg.max_steps):
        states = step(states, expert(states))
        strict |= ~done & np.asarray(states.info["strict"]) & (np.asarray(states.done) > 0)
        done |= np.asarray(states.done) > 0
        if done.all():
            break
    assert strict.all(), (states.info["final_pos_err"], states.info["final_ang_err"])


def test_in_jaws_reads_the_drawn_offset_back_at_reset():
    cfg = EnvConfig(render=False, wall_contacts="kinematic", uncertainty=U, auto_reset=False)
    env = E.make_env(config=cfg)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 4))
    now = jax.vmap(lambda d: grasp.in_jaws(env.ids, d))(states.pipeline_state)
    drawn = np.asarray(states.info["grasp"])
    np.testing.assert_allclose(now[:, :3], drawn[:, :3], atol=1e-5)
    # the same rotation (a quaternion and its negative are one)
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(now[:, 3:]) * drawn[:, 3:], -1)), 1.0,
                               atol=1e-5)
