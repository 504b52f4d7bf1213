"""The PyBullet reference under gymnasium's own checker and registry (CPU, 16 x 16 image)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from bricklax.reference import ENV_ID, PyBulletBrickEnv, ReferenceConfig
from bricklax.reference import pybullet_env as R
from bricklax.sim import cell, designs

SMALL = {"image_height": 16, "image_width": 16, "max_steps": 10}


@pytest.fixture(scope="module")
def made():
    env = gym.make(ENV_ID, **SMALL)
    yield env
    env.close()


def test_make_builds_the_configured_env(made):
    env = made.unwrapped
    assert isinstance(env, PyBulletBrickEnv) and made.spec.id == ENV_ID
    assert env.config == ReferenceConfig(**SMALL)
    assert env.metadata["render_fps"] == pytest.approx(25.0)  # 8 x 5 ms control steps
    state_space = env.observation_space["state"]
    assert np.all(np.isfinite(state_space.low)) and np.all(np.isfinite(state_space.high))
    obs, _ = made.reset(seed=0)
    assert obs in env.observation_space
    merged = gym.make(ENV_ID, config=ReferenceConfig(servo="position"), render_camera=False,
                      render_mode="rgb_array")
    try:
        assert merged.unwrapped.config == ReferenceConfig(servo="position", render_camera=False)
        merged.reset(seed=0)
        frame = merged.render()
        assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.any()
    finally:
        merged.close()
    with pytest.raises(ValueError, match="render_mode"):
        PyBulletBrickEnv(render_mode="human")


def test_check_env_passes_without_warnings(made):
    """Made with a spec, the render modes are checked too; constructed directly there is no spec
    to make them from, so the render check is skipped."""
    plain = PyBulletBrickEnv(designs.training_pool(2).designs, ReferenceConfig(**SMALL))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(made.unwrapped)
            check_env(plain, skip_render_check=True)
    finally:
        plain.close()


def test_state_stays_within_its_bounds():
    """Every target brick of designs at the corners of the design space, and the joints driven
    hard into their limits (PyBullet's soft limits let joint_5 overrun by about 3%)."""
    low, high = R.state_bounds()
    corners = [designs.Design("linear", s, a, g) for s in designs.RANGES["start"]
               for a in designs.RANGES["angle"] for g in designs.RANGES["spacing"]]
    corners += [designs.Design("curvilinear", s, a, g, amp, w)
                for s in designs.RANGES["start"] for a in designs.RANGES["angle"]
                for g in designs.RANGES["spacing"][:1] for amp in designs.RANGES["amplitude"]
                for w in designs.RANGES["wave"]]
    env = PyBulletBrickEnv(config=ReferenceConfig(image_height=16, image_width=16, max_steps=20,
                                                  render_camera=False))
    try:
        for design in corners:
            for k in range(cell.N_WALL_BRICKS):
                obs, _ = env.reset_to(design.params, k)
                assert np.all((obs["state"] >= low) & (obs["state"] <= high)), (design, k)
        env.reset(options={"design": corners[0], "brick_index": 0})
        overrun = 0.0
        for _ in range(20):
            obs, _, terminated, truncated, _ = env.step(np.ones(R.ACTION_SIZE))
            overrun = max(overrun, np.abs(R.normalize_joints(env.arm_state()[0])).max())
            assert np.all((obs["state"] >= low) & (obs["state"] <= high))
            if terminated or truncated:
                break
        assert overrun > 1.0  # a joint did go past its limit, and the state stayed in bounds
    finally:
        env.close()
