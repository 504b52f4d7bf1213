"""The grasp offset in the PyBullet reference: the brick hangs at the episode's offset from the
tcp link, the offset is the MuJoCo env's for the same reset key, and the privileged expert
places offset bricks within the strict tolerance there."""

import jax
import numpy as np
import pytest

from bricklax import evaluation as ev
from bricklax.evaluation import pybullet_runner
from bricklax.reference import PyBulletBrickEnv, ReferenceConfig
from bricklax.sim import designs, grasp
from bricklax.sim import env as E
from bricklax.sim.env_config import DEFAULT_UNCERTAINTY, EnvConfig, Uncertainty

U = Uncertainty(grasp_along=0.02, grasp_across=0.003, grasp_yaw_deg=3.0)
N = 4
# where the fixed constraint keeps the brick while every joint moves fast: Bullet's constraint
# gives up to 0.6 mm and 0.23 deg at the peak acceleration, with or without an offset
HOLD_TOL, HOLD_TOL_DEG = 5e-4, 0.25


def _angle_deg(q1, q2) -> float:
    """The rotation angle between two quaternions (w first), from the vector part of
    conj(q1) q2 (arcsin: well conditioned near zero, where arccos of the dot is not)."""
    q1, q2 = np.asarray(q1, np.float64), np.asarray(q2, np.float64)
    vec = q1[0] * q2[1:] - q2[0] * q1[1:] - np.cross(q1[1:], q2[1:])
    return float(np.rad2deg(2 * np.arcsin(min(1.0, np.linalg.norm(vec)))))


@pytest.fixture(scope="module")
def pool():
    return designs.training_pool(2).designs


@pytest.fixture(scope="module")
def ref(pool):
    env = PyBulletBrickEnv(pool, ReferenceConfig(image_height=16, image_width=16,
                                                 render_camera=False, uncertainty=U))
    yield env
    env.close()


@pytest.fixture(scope="module")
def eval_cfg():
    env = EnvConfig(image_height=16, image_width=16, uncertainty=U)
    return ev.EvalConfig(policy="expert", backend="pybullet", n_designs=2, episodes_per_design=2,
                         env=env, seed=1, snapshots=0)


def test_brick_hangs_at_the_offset_after_reset_and_while_the_arm_moves(ref, pool):
    offsets = pybullet_runner.episode_offsets(
        ev.EvalConfig(env=EnvConfig(uncertainty=U)), N)
    assert np.all(np.abs(offsets[:, 0]) > 1e-4)
    for e, offset in enumerate(offsets):
        obs, info = ref.reset_to(pool[e % len(pool)].params, 3 + e, offset)
        np.testing.assert_allclose(info["grasp_offset"], offset)
        held = ref.held_offset()
        np.testing.assert_allclose(held[:3], offset[:3], atol=1e-6)
        assert _angle_deg(held[3:], offset[3:]) < 1e-3
        action = np.clip(obs["state"][:6] + [0.3, 0.2, -0.2, 0.5, 0.3, 0.8], -1.0, 1.0)
        for _ in range(15):
            ref.step(action)
        held = ref.held_offset()
        np.testing.assert_allclose(held[:3], offset[:3], atol=HOLD_TOL)
        assert _angle_deg(held[3:], offset[3:]) < HOLD_TOL_DEG


def test_offset_is_the_mujoco_envs_for_the_same_episode(ref, pool, eval_cfg):
    """The runner's offsets are the MuJoCo env's draws for the MJX runner's reset keys, and both
    engines hold the brick there: the same brick pose in the world after reset."""
    env = E.make_env(pool, EnvConfig(render=False, wall_contacts="kinematic", engine="native",
                                     uncertainty=U, auto_reset=False))
    n = 2 * len(pool)
    keys = ev.episode_keys(eval_cfg.seed, n)
    d, k = np.arange(n) % len(pool), np.arange(n) + 2
    params = np.stack([pool[i].params for i in d]).astype(np.float32)
    states = jax.jit(jax.vmap(env.reset_to))(keys, params, k)
    offsets = pybullet_runner.episode_offsets(eval_cfg, n)
    np.testing.assert_array_equal(offsets, np.asarray(states.info["grasp"], np.float64))
    mj_pos, mj_quat = jax.vmap(env.held_brick_pose)(states.pipeline_state)
    for e in range(n):
        _, info = ref.reset_to(pool[d[e]].params, int(k[e]), offsets[e])
        np.testing.assert_allclose(info["brick_pos"], mj_pos[e], atol=1e-4)
        assert _angle_deg(info["brick_quat"], np.asarray(mj_quat[e], np.float64)) < 0.01


def test_privileged_expert_places_offset_bricks_strict(eval_cfg):
    result = ev.evaluate(eval_cfg, ev.Policy("expert"), ev.eval_designs(eval_cfg))
    m = result.episodes.metrics
    assert np.all(m["strict_success"] == 1.0), (m["position_error"], m["angle_error_deg"])
    assert result.report["uncertainty"]["grasp_along"] == U.grasp_along


def test_without_uncertainty_the_brick_is_at_the_tcp(pool):
    env = PyBulletBrickEnv(pool, ReferenceConfig(image_height=16, image_width=16,
                                                 render_camera=False))
    try:
        _, info = env.reset_to(pool[0].params, 0)
        np.testing.assert_array_equal(info["grasp_offset"], np.asarray(grasp.IDENTITY))
        np.testing.assert_allclose(env.held_offset()[:3], 0.0, atol=1e-9)
        with pytest.raises(ValueError, match="grasp_offset"):
            env.reset_to(pool[0].params, 0, np.zeros(7))  # not a unit quaternion
    finally:
        env.close()
    with pytest.raises(ValueError, match="grasp offset only"):
        ReferenceConfig(uncertainty=DEFAULT_UNCERTAINTY)
    assert not pybullet_runner.grasp_part(DEFAULT_UNCERTAINTY).camera
    assert pybullet_runner.episode_offsets(ev.EvalConfig(), 3) is None
