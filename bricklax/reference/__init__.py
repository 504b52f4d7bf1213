"""The PyBullet reference: the paper's simulator running the same task as `bricklax.sim.env`.

Importing it registers `PyBulletBrickEnv` with gymnasium as "bricklax/BrickLaying-v0"
(`gymnasium.make("bricklax/BrickLaying-v0", **ReferenceConfig fields)`; without the import,
`gymnasium.make("bricklax.reference:bricklax/BrickLaying-v0")` imports it first). Its settings,
`ReferenceConfig`, hold only what it reads; `reference_config(env_config)` builds them from the
MJX env's EnvConfig and refuses what it cannot honour."""

import gymnasium as gym

from bricklax.reference.config import ReferenceConfig, reference_config
from bricklax.reference.pybullet_env import (
    ENV_ID,
    PyBulletBrickEnv,
    Replay,
    replay_actions,
)

__all__ = ["ENV_ID", "PyBulletBrickEnv", "ReferenceConfig", "Replay", "reference_config",
           "replay_actions"]

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="bricklax.reference.pybullet_env:PyBulletBrickEnv")
