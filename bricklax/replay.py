"""On-device replay buffer for SAC over batched worlds: a time-major ring of (T, n_worlds) rows.

Each `add` writes one control step of every world as one row: the observation the action was
taken in (image uint8, state float32), the action, and the step's reward / done / truncation /
invalid flags. The next observation of row t is row t + 1 of the same world, so no image is
stored twice (a 64 x 64 RGB-D transition costs 16 KiB + 112 bytes).

Auto-reset boundaries (brax convention: after a `done` step the env already returns the next
episode's first observation, which is what row t + 1 holds):
- terminal end (success, collision): the target must not bootstrap, so `discount` = 0 and row
  t + 1 (the new episode's first observation) only fills the unused `next_obs` slot; `absorbing`
  marks the terminal ends whose cost goes on (the caller passes collisions: see sac.py);
- truncation (time limit) and non-finite physics (`invalid`): the terminal observation is not
  stored, and bootstrapping from the new episode's observation would be wrong while a zero
  discount would teach the critic that the (unobserved) time limit ends the task; such rows get
  `weight` = 0: they stay in the ring as the next observation of row t - 1, but are never trained
  on as transitions (about 1 in `max_steps` rows for timeouts, rare for invalid ones);
- the newest row has no successor yet and is never sampled.
Non-finite values are stored as zeros and their row gets weight 0 (nothing non-finite reaches a
loss; the finite parts of the row still serve as row t - 1's next observation).

Pure functions over a NamedTuple pytree: `init`, `add`, `sample`, `nbytes`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class ReplayBuffer(NamedTuple):
    image: jax.Array  # (T, N, H, W, 4) uint8
    state: jax.Array  # (T, N, S) float32
    action: jax.Array  # (T, N, A) float32
    reward: jax.Array  # (T, N) float32
    discount: jax.Array  # (T, N) float32: 0 where the episode ended terminally at this step
    weight: jax.Array  # (T, N) float32: 1 for a trainable transition, 0 for truncation/invalid
    absorbing: jax.Array  # (T, N) float32: 1 where a terminal end's last reward repeats forever
    size: jax.Array  # rows filled, <= T
    ptr: jax.Array  # next row to write


class Batch(NamedTuple):
    """Transitions sampled from the ring; every array has a leading batch axis."""

    obs: dict
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    next_obs: dict
    weight: jax.Array
    absorbing: jax.Array


def rows_for(capacity: int, n_worlds: int) -> int:
    """Ring rows for a capacity in transitions (at least 2: a row needs a successor)."""
    return max(capacity // n_worlds, 2)


def init(rows: int, n_worlds: int, image_shape, state_dim: int, action_dim: int) -> ReplayBuffer:
    def z(*shape, dtype=jnp.float32):
        return jnp.zeros((rows, n_worlds, *shape), dtype)

    return ReplayBuffer(
        image=z(*image_shape, dtype=jnp.uint8),
        state=z(state_dim),
        action=z(action_dim),
        reward=z(),
        discount=z(),
        weight=z(),
        absorbing=z(),
        size=jnp.zeros((), jnp.int32),
        ptr=jnp.zeros((), jnp.int32),
    )


def nbytes(buf: ReplayBuffer) -> int:
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(buf))


def _finite_or_zero(x):
    return jnp.where(jnp.isfinite(x), x, 0.0)


def add(buf: ReplayBuffer, obs, action, reward, done, truncation, invalid, absorbing=None):
    """Write one step of all worlds at `ptr`: `obs` is the observation the action was taken in,
    the rest is what `step` returned for it (`absorbing`: terminal ends whose last reward repeats,
    default none). Returns (buffer, non-finite rows in this step)."""
    finite = (
        jnp.all(jnp.isfinite(obs["state"]), -1)
        & jnp.all(jnp.isfinite(action), -1)
        & jnp.isfinite(reward)
    )
    ended = done > 0
    cut = (truncation > 0) | (invalid > 0)
    row = {
        "image": obs["image"].astype(jnp.uint8),
        "state": _finite_or_zero(obs["state"]),
        "action": _finite_or_zero(action),
        "reward": _finite_or_zero(reward),
        "discount": jnp.where(ended & ~cut, 0.0, 1.0),
        "weight": (finite & ~cut).astype(jnp.float32),
        "absorbing": ended & ~cut & (jnp.zeros_like(ended) if absorbing is None else absorbing > 0),
    }
    ptr = buf.ptr
    new = {k: getattr(buf, k).at[ptr].set(v.astype(getattr(buf, k).dtype)) for k, v in row.items()}
    rows = buf.reward.shape[0]
    buf = buf._replace(**new, size=jnp.minimum(buf.size + 1, rows), ptr=(ptr + 1) % rows)
    return buf, jnp.sum(~finite)


def sample(buf: ReplayBuffer, key: jax.Array, batch_size: int) -> Batch:
    """Uniform over the stored transitions that have a successor row (weight 0 until two rows
    are filled)."""
    rows, n_worlds = buf.reward.shape
    k_t, k_w = jax.random.split(key)
    oldest = (buf.ptr - buf.size) % rows
    offset = jax.random.randint(k_t, (batch_size,), 0, jnp.maximum(buf.size - 1, 1))
    t = (oldest + offset) % rows
    t1 = (t + 1) % rows
    w = jax.random.randint(k_w, (batch_size,), 0, n_worlds)
    usable = (buf.size >= 2).astype(jnp.float32)
    return Batch(
        obs={"image": buf.image[t, w], "state": buf.state[t, w]},
        action=buf.action[t, w],
        reward=buf.reward[t, w],
        discount=buf.discount[t, w],
        next_obs={"image": buf.image[t1, w], "state": buf.state[t1, w]},
        weight=buf.weight[t, w] * usable,
        absorbing=buf.absorbing[t, w],
    )
