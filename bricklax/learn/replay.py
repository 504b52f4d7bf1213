"""The on-device ring buffer of DAgger's dataset and SAC's replay: time-major, (T, n_worlds, ...).

`Ring` holds named fields (a NamedTuple of arrays, each (T, N, ...)); one `add` writes one control
step of all N worlds as row `ptr`. Entry (t, w) is also flat index t * N + w, the order of the
(T * N, ...) view (`flat`), so drawing flat indices over the `count` filled entries (`sample`)
is the same as drawing rows of a flat ring written N at a time. Under data parallelism the
world axis (axis 1) is sharded (bricklax.learn.parallel), so each world's rows stay on the
device that steps it; without a mesh it is the same layout on one device.

SAC's replay (`ReplayBuffer`, the rest of this module) is a `Ring` of transitions:
each `add` stores the observation the action was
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

SAC's functions: `init`, `add`, `sample`; `nbytes` of any ring.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp


class Ring(NamedTuple):
    """A time-major ring of named fields: `fields` is a NamedTuple of (T, N, ...) arrays."""

    fields: Any
    size: jax.Array  # rows (steps of all N worlds) filled, <= T
    ptr: jax.Array  # next row to write

    @classmethod
    def zeros(cls, rows: int, n_worlds: int, spec) -> Ring:
        """An empty ring; `spec` is a NamedTuple of jax.ShapeDtypeStruct, one world's entry."""
        return cls(
            fields=jax.tree.map(lambda s: jnp.zeros((rows, n_worlds, *s.shape), s.dtype), spec),
            size=jnp.zeros((), jnp.int32),
            ptr=jnp.zeros((), jnp.int32),
        )

    @property
    def rows(self) -> int:
        return jax.tree.leaves(self.fields)[0].shape[0]

    @property
    def n_worlds(self) -> int:
        return jax.tree.leaves(self.fields)[0].shape[1]

    @property
    def entries(self) -> jax.Array:
        """Entries filled (one per world per step)."""
        return self.size * self.n_worlds

    def add(self, row) -> Ring:
        """Write one step of all worlds (`row`: the fields' NamedTuple of (N, ...)) at `ptr`."""
        fields = jax.tree.map(lambda x, v: x.at[self.ptr].set(v.astype(x.dtype)), self.fields, row)
        rows = self.rows
        return Ring(fields, jnp.minimum(self.size + 1, rows), (self.ptr + 1) % rows)

    def at(self, t, w):
        """The entries of rows `t`, worlds `w` (index arrays of one shape)."""
        return jax.tree.map(lambda x: x[t, w], self.fields)

    def take(self, idx):
        """The entries at flat indices `idx` (t * N + w, the order of `to_flat`)."""
        return self.at(idx // self.n_worlds, idx % self.n_worlds)

    def sample(self, key: jax.Array, batch_size: int):
        """`batch_size` entries drawn uniformly (flat indices) over the filled ones."""
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(self.entries, 1))
        return self.take(idx)


class FlatRing(NamedTuple):
    """A `Ring` viewed as (T * N, ...) with its counters in entries: DAgger's checkpoint layout."""

    fields: Any
    size: jax.Array
    ptr: jax.Array


def to_flat(ring: Ring) -> FlatRing:
    n = ring.n_worlds
    fields = jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), ring.fields)
    return FlatRing(fields, ring.size * n, ring.ptr * n)


def from_flat(flat: FlatRing, n_worlds: int) -> Ring:
    """The inverse of `to_flat` (the flat ring was written `n_worlds` entries at a time)."""
    fields = jax.tree.map(lambda x: x.reshape(-1, n_worlds, *x.shape[1:]), flat.fields)
    return Ring(fields, flat.size // n_worlds, flat.ptr // n_worlds)


def nbytes(ring) -> int:
    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(ring))


# ----- SAC's replay: a ring of transitions -----------------------------------------------------


class Transition(NamedTuple):
    """One world's stored step; in the ring each field is (T, N, ...)."""

    image: jax.Array  # (H, W, 4) uint8
    state: jax.Array  # (S,) float32
    action: jax.Array  # (A,) float32
    reward: jax.Array  # () float32
    discount: jax.Array  # () float32: 0 where the episode ended terminally at this step
    weight: jax.Array  # () float32: 1 for a trainable transition, 0 for truncation/invalid
    absorbing: jax.Array  # () float32: 1 where a terminal end's last reward repeats forever


ReplayBuffer = Ring  # of Transition fields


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
        return jax.ShapeDtypeStruct(shape, dtype)

    spec = Transition(
        image=z(*image_shape, dtype=jnp.uint8), state=z(state_dim), action=z(action_dim),
        reward=z(), discount=z(), weight=z(), absorbing=z(),
    )
    return Ring.zeros(rows, n_worlds, spec)


def _finite_or_zero(x):
    return jnp.where(jnp.isfinite(x), x, 0.0)


def flags(done, truncation, invalid, absorbing=None):
    """(discount, weight, absorbing) of one step's rows from what `step` returned (the module's
    boundary rules): discount 0 at a terminal end, weight 0 at a truncation or an invalid step,
    absorbing where a terminal end's cost goes on (`absorbing`: default none)."""
    ended = done > 0
    cut = (truncation > 0) | (invalid > 0)
    absorbing = jnp.zeros_like(ended) if absorbing is None else absorbing > 0
    return (jnp.where(ended & ~cut, 0.0, 1.0), (~cut).astype(jnp.float32),
            (ended & ~cut & absorbing).astype(jnp.float32))


def add(buf: ReplayBuffer, obs, action, reward, done, truncation, invalid, absorbing=None):
    """Write one step of all worlds at `ptr`: `obs` is the observation the action was taken in,
    the rest is what `step` returned for it (`absorbing`: terminal ends whose last reward repeats,
    default none). Returns (buffer, non-finite rows in this step)."""
    finite = (
        jnp.all(jnp.isfinite(obs["state"]), -1)
        & jnp.all(jnp.isfinite(action), -1)
        & jnp.isfinite(reward)
    )
    discount, weight, absorbing = flags(done, truncation, invalid, absorbing)
    row = Transition(
        image=obs["image"].astype(jnp.uint8),
        state=_finite_or_zero(obs["state"]),
        action=_finite_or_zero(action),
        reward=_finite_or_zero(reward),
        discount=discount,
        weight=weight * finite,
        absorbing=absorbing,
    )
    return buf.add(row), jnp.sum(~finite)


def successor_rows(buf: Ring, key: jax.Array, batch_size: int):
    """(entries, their successors, usable): `batch_size` entries drawn uniformly over the
    stored ones that have a successor row, the entries of the next row of the same worlds,
    and 1.0 once two rows are filled (0.0 before: nothing to train on)."""
    rows, n_worlds = buf.rows, buf.n_worlds
    k_t, k_w = jax.random.split(key)
    oldest = (buf.ptr - buf.size) % rows
    offset = jax.random.randint(k_t, (batch_size,), 0, jnp.maximum(buf.size - 1, 1))
    t = (oldest + offset) % rows
    w = jax.random.randint(k_w, (batch_size,), 0, n_worlds)
    return buf.at(t, w), buf.at((t + 1) % rows, w), (buf.size >= 2).astype(jnp.float32)


def sample(buf: ReplayBuffer, key: jax.Array, batch_size: int) -> Batch:
    """Uniform over the stored transitions that have a successor row (weight 0 until two rows
    are filled)."""
    now, nxt, usable = successor_rows(buf, key, batch_size)
    return Batch(
        obs={"image": now.image, "state": now.state},
        action=now.action,
        reward=now.reward,
        discount=now.discount,
        next_obs={"image": nxt.image, "state": nxt.state},
        weight=now.weight * usable,
        absorbing=now.absorbing,
    )
