"""The env over a batch of worlds: vmapped reset and step, the static image layers of the
worlds a step reset, and the episode summaries. Callers import them from here."""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from bricklax.sim import contract

ACTION_SIZE = contract.ACTION_DIM


def reset_batch(env, rng: jax.Array, n_worlds: int) -> State:
    """`n_worlds` independent worlds (vmapped reset)."""
    return jax.vmap(env.reset)(jax.random.split(rng, n_worlds))


def step_batch(env, state: State, action: jax.Array, mesh: Mesh | None = None) -> State:
    """One control step of every world; `action` is (n_worlds, 6).

    With a `mesh` of several devices (worlds sharded along its one axis) and the native engine,
    the step runs under `shard_map`: each device steps its own worlds, so each device's host
    call gets only its shard, in its own process, instead of XLA gathering every world to one
    device for a callback it cannot partition. MJX steps partition without it."""
    if action.ndim != 2 or action.shape[1] != ACTION_SIZE:
        raise ValueError(f"actions must have shape (n_worlds, {ACTION_SIZE}), got {action.shape}")
    if mesh is not None and mesh.devices.size > 1 and env.engine_name == "native":
        spec = P(mesh.axis_names[0])
        return jax.shard_map(functools.partial(_step_local, env), mesh=mesh,
                             in_specs=(spec, spec), out_specs=spec, check_vma=False)(state, action)
    return _step_local(env, state, action)


def _step_local(env, state: State, action: jax.Array) -> State:
    """`step_batch` on the worlds at hand (all of them, or one device's shard)."""
    state, restarted = jax.vmap(env.advance)(state, action)
    info = state.info
    if env.sensor.uses_static_layer and env.config.auto_reset:  # else no world ever restarts
        info = {**info, "static_layer": refresh_static_layers(
            env.sensor, state.pipeline_state, info["static_layer"], restarted, info
        )}
    return state.replace(obs=jax.vmap(env.observe)(state.pipeline_state, info), info=info)


def refresh_static_layers(sensor, data, layers, restarted, info=None):
    """Draw the static layer again for the worlds reset in this step, and only for them
    (`info`: the worlds' info after the step, where the static camera's jitter is read; needed
    only where the sensor, the env's `ImageSensor`, jitters its cameras).

    Up to `reset_capacity(n)` reset worlds are gathered, drawn and scattered back (a few
    percent of the worlds end in any one step); when more end together (a batch that started
    together and times out together) every world is drawn, by a `lax.cond` at the batch level.
    The result equals drawing every reset world's layer."""
    n = restarted.shape[0]
    cap = reset_capacity(n)

    # only what the layer is drawn from, so that the gather moves a few KB per world
    poses = (data.geom_xpos, data.geom_xmat, *sensor.camera_pose(data, info, 0))

    def draw(poses):
        return jax.vmap(sensor.static_layer_from)(*poses)

    def gathered(layers):
        idx = jnp.nonzero(restarted, size=cap, fill_value=n)[0]
        fresh = draw(jax.tree.map(lambda a: a[jnp.minimum(idx, n - 1)], poses))
        return jax.tree.map(lambda old, new: old.at[idx].set(new, mode="drop"), layers, fresh)

    def every(layers):
        fresh = draw(poses)
        return jax.tree.map(
            lambda old, new: jnp.where(restarted.reshape((-1,) + (1,) * (old.ndim - 1)), new, old),
            layers, fresh,
        )

    if cap >= n:
        return every(layers)
    return jax.lax.cond(jnp.sum(restarted) > cap, every, gathered, layers)


def reset_capacity(n_worlds: int) -> int:
    """How many worlds' static layers `step_batch` draws per step without falling back to all:
    1/16 of the worlds (an episode lasts 20-64 steps, so about 1/30 end per step), at least 8."""
    return min(n_worlds, max(8, n_worlds // 16))


def episode_summary(metrics: dict[str, Any], done) -> dict[str, float]:
    """Mean of each episode metric over the episodes that ended (done == 1)."""
    done = np.asarray(done, bool)
    n = int(done.sum())
    out = {"episodes": float(n)}
    for k, v in metrics.items():
        v = np.asarray(v)
        out[k] = float(v[done].mean()) if n else float("nan")
    return out
