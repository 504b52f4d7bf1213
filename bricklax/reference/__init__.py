"""The PyBullet reference: the paper's simulator running the same task as `bricklax.env`."""

from bricklax.reference.pybullet_env import (
    PyBulletBrickEnv,
    ReferenceConfig,
    Replay,
    replay_actions,
)

__all__ = ["PyBulletBrickEnv", "ReferenceConfig", "Replay", "replay_actions"]
