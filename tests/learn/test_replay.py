from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bricklax.learn import replay

N, S, A, IMG = 3, 4, 2, (2, 2, 4)


def _obs(t):
    # world w at step t: state[0] = 10 t + w, image filled with the same number
    code = 10.0 * t + jnp.arange(N, dtype=jnp.float32)
    state = jnp.zeros((N, S)).at[:, 0].set(code)
    image = jnp.broadcast_to(code.astype(jnp.uint8)[:, None, None, None], (N, *IMG))
    return {"image": image, "state": state}


def _add(buf, t, done=(0, 0, 0), trunc=(0, 0, 0), invalid=(0, 0, 0), reward=None, absorb=None):
    reward = jnp.full((N,), float(t)) if reward is None else reward
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    absorb = None if absorb is None else f(absorb)
    action = jnp.full((N, A), 0.1 * t)
    return replay.add(buf, _obs(t), action, reward, f(done), f(trunc), f(invalid), absorb)


def test_round_trip_next_obs_is_the_next_row_of_the_same_world():
    buf = replay.init(4, N, IMG, S, A)
    assert replay.nbytes(buf) == 4 * N * (16 + 4 * (S + A + 4)) + 8
    for t in range(3):
        buf, bad = _add(buf, t)
        assert int(bad) == 0
    assert int(buf.size) == 3 and int(buf.ptr) == 3
    b = replay.sample(buf, jax.random.PRNGKey(0), 512)
    code = np.asarray(b.obs["state"][:, 0])
    step, world = code // 10, code % 10
    # only rows with a successor are drawn (steps 0 and 1, never the newest 2), all worlds
    assert set(step.astype(int)) == {0, 1} and set(world.astype(int)) == {0, 1, 2}
    np.testing.assert_array_equal(np.asarray(b.next_obs["state"][:, 0]), code + 10)
    np.testing.assert_array_equal(np.asarray(b.next_obs["image"][:, 0, 0, 0]), code + 10)
    np.testing.assert_array_equal(np.asarray(b.obs["image"][:, 1, 1, 3]), code)
    np.testing.assert_allclose(np.asarray(b.action[:, 0]), 0.1 * step, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(b.reward), step)
    np.testing.assert_array_equal(np.asarray(b.weight), 1.0)
    np.testing.assert_array_equal(np.asarray(b.discount), 1.0)


def test_ring_wraps_and_keeps_successors():
    buf = replay.init(3, N, IMG, S, A)
    for t in range(5):  # rows hold steps 3, 4, 2 after wrapping: oldest 2, newest 4
        buf, _ = _add(buf, t)
    assert int(buf.size) == 3 and int(buf.ptr) == 2
    b = replay.sample(buf, jax.random.PRNGKey(1), 512)
    code = np.asarray(b.obs["state"][:, 0])
    assert set((code // 10).astype(int)) == {2, 3}
    np.testing.assert_array_equal(np.asarray(b.next_obs["state"][:, 0]), code + 10)


def test_auto_reset_boundaries_and_nonfinite_rows():
    buf = replay.init(4, N, IMG, S, A)
    # step 0: world 0 ends terminally, world 1 is truncated, world 2 is invalid physics
    # (all three flagged as collisions: only the terminal one is absorbing)
    buf, bad = _add(buf, 0, done=(1, 1, 1), trunc=(0, 1, 0), invalid=(0, 0, 1), absorb=(1, 1, 1))
    assert int(bad) == 0
    # step 1: a NaN reward in world 1 is stored as zero with weight 0 and counted
    buf, bad = _add(buf, 1, reward=jnp.array([1.0, jnp.nan, 1.0]))
    assert int(bad) == 1
    buf, _ = _add(buf, 2)
    np.testing.assert_array_equal(np.asarray(buf.fields.discount[0]), [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(np.asarray(buf.fields.weight[0]), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(buf.fields.absorbing[0]), [1.0, 0.0, 0.0])
    assert float(buf.fields.absorbing[1:].sum()) == 0.0
    np.testing.assert_array_equal(np.asarray(buf.fields.weight[1]), [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(np.asarray(buf.fields.reward[1]), [1.0, 0.0, 1.0])
    for leaf in (buf.fields.state, buf.fields.action, buf.fields.reward):
        assert np.all(np.isfinite(np.asarray(leaf)))
    b = replay.sample(buf, jax.random.PRNGKey(2), 512)
    code = np.asarray(b.obs["state"][:, 0]).astype(int)
    terminal = code == 0  # world 0's terminal step: the stored successor is the new episode's
    assert terminal.any() and np.all(np.asarray(b.discount)[terminal] == 0.0)
    assert np.all(np.asarray(b.discount)[~terminal] == 1.0)
    np.testing.assert_array_equal(np.asarray(b.absorbing), terminal)
    dropped = np.isin(code, [1, 2, 11])  # truncated, invalid, NaN reward: never trained on
    assert dropped.any() and np.all(np.asarray(b.weight)[dropped] == 0.0)
    assert np.all(np.asarray(b.weight)[~dropped] == 1.0)


def test_one_row_is_not_enough_to_sample():
    buf = replay.init(4, N, IMG, S, A)
    buf, _ = _add(buf, 0)
    assert float(replay.sample(buf, jax.random.PRNGKey(0), 8).weight.sum()) == 0.0
    assert replay.rows_for(10, 4) == 2 and replay.rows_for(4096, 8) == 512


# ----- the shared ring (DAgger's dataset, SAC's replay) ----------------------------------------


class _Entry(NamedTuple):
    x: jax.Array  # (2,) float32
    tag: jax.Array  # () uint8


_SPEC = _Entry(jax.ShapeDtypeStruct((2,), jnp.float32), jax.ShapeDtypeStruct((), jnp.uint8))


def _step(t):
    x = jnp.stack([10.0 * t + jnp.arange(N), -jnp.ones(N)], -1)
    return _Entry(x=x, tag=jnp.full((N,), t + 1))


def test_ring_add_wraps_around_time_major():
    ring = replay.Ring.zeros(3, N, _SPEC)
    assert ring.fields.x.shape == (3, N, 2) and ring.fields.tag.dtype == jnp.uint8
    assert (ring.rows, ring.n_worlds, int(ring.entries)) == (3, N, 0)
    for t in range(5):  # rows hold steps 3, 4, 2
        ring = ring.add(_step(t))
    assert int(ring.size) == 3 and int(ring.ptr) == 2 and int(ring.entries) == 3 * N
    np.testing.assert_array_equal(np.asarray(ring.fields.tag[:, 0]), [4, 5, 3])
    np.testing.assert_array_equal(np.asarray(ring.fields.x[1, :, 0]), 40.0 + np.arange(N))
    at = ring.at(jnp.array([2, 0]), jnp.array([1, 2]))
    np.testing.assert_array_equal(np.asarray(at.x[:, 0]), [21.0, 32.0])


def test_ring_sampled_by_flat_index_is_the_flat_ring():
    """Entry (t, w) is flat index t * N + w: drawing flat indices over the filled entries picks
    the rows a flat (C, ...) ring written N at a time holds there (DAgger's sampling)."""
    rows = 4
    ring = replay.Ring.zeros(rows, N, _SPEC)
    flat_x, size, ptr = np.zeros((rows * N, 2), np.float32), 0, 0  # the flat reference
    key = jax.random.PRNGKey(0)
    for t in range(6):  # partly filled, full, wrapped
        step = _step(t)
        ring = ring.add(step)
        flat_x[ptr:ptr + N] = np.asarray(step.x)
        size, ptr = min(size + N, rows * N), (ptr + N) % (rows * N)
        key, k = jax.random.split(key)
        idx = jax.random.randint(k, (64,), 0, max(size, 1))
        np.testing.assert_array_equal(np.asarray(ring.sample(k, 64).x), flat_x[np.asarray(idx)])
        np.testing.assert_array_equal(np.asarray(ring.take(idx).x), flat_x[np.asarray(idx)])
        flat = replay.to_flat(ring)
        assert (int(flat.size), int(flat.ptr)) == (size, ptr)
        np.testing.assert_array_equal(np.asarray(flat.fields.x), flat_x)
        back = replay.from_flat(flat, N)
        for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(ring), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_replay_is_a_ring_of_transitions_in_the_checkpoint_order():
    """SAC's checkpoints hold the replay's leaves in this order: it must not change."""
    buf = replay.init(4, N, IMG, S, A)
    assert isinstance(buf, replay.Ring) and isinstance(buf.fields, replay.Transition)
    shapes = [x.shape for x in jax.tree.leaves(buf)]
    assert shapes == [(4, N, *IMG), (4, N, S), (4, N, A)] + [(4, N)] * 4 + [(), ()]
