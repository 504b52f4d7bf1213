"""Batched rollouts: a policy driving every world of a BrickEnv for a fixed number of steps.

Shared by DAgger, SAC and evaluation. A policy is `fn(key, state) -> actions (n_worlds, 6)`
over the batched brax State (observations, physics and info), so a learned network, the
expert and a random policy plug in alike. Episode statistics are accumulated on the device.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from bricklax.sim import contract
from bricklax.sim import env as E
from bricklax.sim.batch import step_batch

Policy = Callable[[jax.Array, object], jax.Array]


class EpisodeStats(NamedTuple):
    """Sums over the episodes that ended (done and not invalid) during a rollout."""

    episodes: jax.Array
    returns: jax.Array  # sum of episode returns
    success: jax.Array
    strict_success: jax.Array
    settled_success: jax.Array
    collision: jax.Array
    timeout: jax.Array
    nonfinite: jax.Array  # worlds reset after non-finite physics (not counted as episodes)

    @staticmethod
    def zeros() -> EpisodeStats:
        return EpisodeStats(*[jnp.zeros((), jnp.float32) for _ in EpisodeStats._fields])

    def add(self, other: EpisodeStats) -> EpisodeStats:
        return EpisodeStats(*[a + b for a, b in zip(self, other, strict=True)])

    def rates(self) -> dict[str, float]:
        n = max(float(self.episodes), 1.0)
        return {
            "episodes": float(self.episodes),
            "mean_return": float(self.returns) / n,
            "success_rate": float(self.success) / n,
            "strict_success_rate": float(self.strict_success) / n,
            "collision_rate": float(self.collision) / n,
            "timeout_rate": float(self.timeout) / n,
            "nonfinite": float(self.nonfinite),
        }


def step_stats(state, episode_return) -> tuple[EpisodeStats, jax.Array]:
    """Stats of the episodes that ended on this step; the running returns with those cleared."""
    done = state.done > 0
    invalid = state.info["invalid"] > 0
    ended = done & ~invalid
    ret = episode_return + state.reward
    m = state.metrics
    f = ended.astype(jnp.float32)
    stats = EpisodeStats(
        episodes=f.sum(),
        returns=(ret * f).sum(),
        success=(m["success"] * f).sum(),
        strict_success=(m["strict_success"] * f).sum(),
        settled_success=(m["settled_success"] * f).sum(),
        collision=(m["collision"] * f).sum(),
        timeout=(m["timeout"] * f).sum(),
        nonfinite=invalid.astype(jnp.float32).sum(),
    )
    return stats, jnp.where(done, 0.0, ret)


def rollout(env: E.BrickEnv, policy: Policy, state, episode_return, key, n_steps: int):
    """`n_steps` control steps of every world under `policy` (jit this, or call it inside jit).

    Returns the final state, the running episode returns and the EpisodeStats of the episodes
    that ended.
    """

    def body(carry, key):
        state, ret, stats = carry
        action = policy(key, state)
        state = step_batch(env, state, action)
        s, ret = step_stats(state, ret)
        return (state, ret, stats.add(s)), None

    keys = jax.random.split(key, n_steps)
    (state, episode_return, stats), _ = jax.lax.scan(
        body, (state, episode_return, EpisodeStats.zeros()), keys
    )
    return state, episode_return, stats


def random_policy(key, state):
    """Uniform joint targets in [-1, 1] (the env's rate limit makes this a random walk)."""
    n = state.obs["state"].shape[0]
    return jax.random.uniform(key, (n, contract.ACTION_DIM), minval=-1.0, maxval=1.0)
