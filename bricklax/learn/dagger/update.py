"""DAgger's on-device dataset and its jitted iteration: COLLECT `chunk_steps` control steps of
all worlds (the teacher, the student or a mix driving, every visited state labelled by the
teacher) into the dataset, then UPDATE `updates_per_chunk` minibatch Adam steps of `bc_loss`;
the state the iteration carries, placed on a device mesh and laid out for checkpoints.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from bricklax.learn import augment, networks, parallel, replay
from bricklax.learn.dagger.config import DaggerConfig
from bricklax.learn.dagger.losses import (
    AUX_DIM,
    bc_aux_loss,
    bc_loss,
    demo_action,
    privileged_label,
)
from bricklax.sim import contract, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch

Teacher = Callable[[object], jax.Array]  # batched State -> expert actions (n_worlds, 6)


class Rows(NamedTuple):
    """One world's dataset entry; in the ring (`Dataset`) each field is (T, N, ...)."""

    image: jax.Array  # (H, W, 4 per camera) uint8
    state: jax.Array  # (17,) float32
    label: jax.Array  # (6,) float32: the expert's action
    # (AUX_DIM,) float32: the privileged label (`privileged_label`), kept only where
    # DaggerConfig.aux_weight > 0 (else None: no column)
    aux: jax.Array | None = None


Dataset = replay.Ring  # of Rows: observations and expert labels, time-major on the device


class DaggerState(NamedTuple):
    params: dict
    opt_state: optax.OptState
    env_state: object
    episode_return: jax.Array
    data: Dataset
    key: jax.Array


def empty_dataset(cfg: DaggerConfig) -> Dataset:
    f32 = jnp.float32
    spec = Rows(
        image=jax.ShapeDtypeStruct(cfg.image_shape, jnp.uint8),
        state=jax.ShapeDtypeStruct((contract.STATE_DIM,), f32),
        label=jax.ShapeDtypeStruct((contract.ACTION_DIM,), f32),
        aux=jax.ShapeDtypeStruct((AUX_DIM,), f32) if cfg.aux_weight else None,
    )
    return replay.Ring.zeros(cfg.capacity // cfg.n_worlds, cfg.n_worlds, spec)


def dataset_add(data: Dataset, obs, label, keep, aux=None) -> Dataset:
    """Write one step of all worlds at `ptr`. Rows with keep == False (a non-finite state or
    label) are written as zeros, i.e. "stand still at the normalized joint centre", never as
    NaNs; the rollout counts and resets such worlds, so they are rare by construction."""
    return data.add(Rows(
        image=jnp.where(keep[:, None, None, None], obs["image"], 0),
        state=jnp.where(keep[:, None], jnp.nan_to_num(obs["state"]), 0.0),
        label=jnp.where(keep[:, None], jnp.nan_to_num(label), 0.0),
        aux=None if aux is None else jnp.where(keep[:, None], jnp.nan_to_num(aux), 0.0),
    ))


def make_iteration(env: E.BrickEnv, teacher: Teacher, cfg: DaggerConfig, module, tx,
                   mesh=None, shardings=None):
    """The jitted COLLECT + UPDATE step: (DaggerState, beta) -> (DaggerState, stats, loss).

    With a `mesh` (bricklax.learn.parallel) and the placed state's `shardings` the carry keeps them,
    minibatches are split over the mesh and the outputs are pinned to the inputs' shardings."""

    def collect_step(carry, key):
        ts, stats, beta = carry
        state = ts.env_state
        k_mix, k_noise = jax.random.split(key)
        label = jnp.clip(teacher(state), -1.0, 1.0)
        student = networks.apply_policy(ts.params, state.obs, module)
        use_teacher = jax.random.uniform(k_mix, (cfg.n_worlds,)) < beta
        shown = demo_action(state.obs["state"], label, k_noise, cfg.demo_noise)
        action = jnp.where(use_teacher[:, None], shown, student)
        keep = jnp.all(jnp.isfinite(label), -1) & jnp.all(jnp.isfinite(state.obs["state"]), -1)
        aux = privileged_label(state.info) if cfg.aux_weight else None
        data = dataset_add(ts.data, state.obs, label, keep, aux)
        state = step_batch(env, state, action, mesh)
        s, ret = rollout.step_stats(state, ts.episode_return)
        ts = ts._replace(env_state=state, episode_return=ret, data=data)
        if shardings is not None:
            ts = parallel.constrain(ts, shardings)
        return (ts, stats.add(s), beta), None

    def update_step(carry, key, lr_scale):
        params, opt_state, data = carry
        rows = data.sample(key, cfg.batch_size)
        obs, label = {"image": rows.image, "state": rows.state}, rows.label
        if mesh is not None:  # a data-parallel loss, whose gradient mean becomes an all-reduce
            obs, label = parallel.constrain_batch((obs, label), mesh)
        if cfg.augment_shift:  # its own stream, so the rows drawn do not depend on it
            k_aug = jax.random.fold_in(key, 1)
            obs = {**obs, "image": augment.random_shift(k_aug, obs["image"], cfg.augment_shift)}
        if cfg.aux_weight:
            loss, grads = jax.value_and_grad(bc_aux_loss)(params, module, obs, label, rows.aux,
                                                          cfg.aux_weight)
        else:
            loss, grads = jax.value_and_grad(bc_loss)(params, module, obs, label)
        updates, opt_state = tx.update(grads, opt_state, params)
        # Adam's step is proportional to the learning rate: scaling it is the schedule
        updates = jax.tree.map(lambda u: u * lr_scale, updates)
        return (optax.apply_updates(params, updates), opt_state, data), loss

    def iteration(ts: DaggerState, beta, lr_scale=1.0):
        key, k_collect, k_update = jax.random.split(ts.key, 3)
        (ts, stats, _), _ = jax.lax.scan(
            collect_step, (ts, rollout.EpisodeStats.zeros(), beta),
            jax.random.split(k_collect, cfg.chunk_steps),
        )
        scale = jnp.asarray(lr_scale, jnp.float32)
        (params, opt_state, _), losses = jax.lax.scan(
            lambda carry, key: update_step(carry, key, scale), (ts.params, ts.opt_state, ts.data),
            jax.random.split(k_update, cfg.updates_per_chunk),
        )
        ts = ts._replace(params=params, opt_state=opt_state, key=key)
        return ts, stats, losses.mean()

    if shardings is None:
        return jax.jit(iteration)
    rep = parallel.replicated(mesh)
    return jax.jit(iteration, out_shardings=(shardings, rep, rep))


def place_state(ts: DaggerState, cfg: DaggerConfig, mesh) -> DaggerState:
    """Worlds, episode returns and the dataset's world axis (axis 1 of the time-major ring)
    sharded over the mesh; params, optimizer state and key replicated."""
    return DaggerState(
        params=parallel.replicate(ts.params, mesh),
        opt_state=parallel.replicate(ts.opt_state, mesh),
        env_state=parallel.shard(ts.env_state, mesh, cfg.n_worlds),
        episode_return=parallel.shard(ts.episode_return, mesh, cfg.n_worlds),
        data=parallel.shard(ts.data, mesh, cfg.n_worlds, axis=1),
        key=parallel.replicate(ts.key, mesh),
    )


def disk_layout(cfg: DaggerConfig, mesh):
    """(to_disk, from_disk) for a (placed) DaggerState: checkpoints hold the dataset flat,
    (C, ...) with its counters in entries (`replay.FlatRing`; sharded along C under a mesh),
    so they restore on any device count."""
    n = cfg.n_worlds

    def relayout(fn, data, size, axis):
        if mesh is None:
            return fn(data)
        out = parallel.tree_shardings(jax.eval_shape(fn, data), mesh, size, axis)
        return jax.jit(fn, out_shardings=out)(data)

    def to_disk(ts):
        return ts._replace(data=relayout(replay.to_flat, ts.data, cfg.capacity, 0))

    def from_disk(ts):
        return ts._replace(data=relayout(lambda d: replay.from_flat(d, n), ts.data, n, 1))

    return to_disk, from_disk


def _init_keys(cfg: DaggerConfig):
    return jax.random.split(jax.random.PRNGKey(cfg.seed), 3)  # params, env, the rest


def init_params(cfg: DaggerConfig, module):
    """The student's parameters before training (a function of the seed alone)."""
    return networks.init_policy(_init_keys(cfg)[0], cfg.image_shape, module=module)


def init_state(env: E.BrickEnv, cfg: DaggerConfig, module, tx) -> DaggerState:
    _, k_env, key = _init_keys(cfg)
    params = init_params(cfg, module)
    env_state = jax.jit(lambda k: reset_batch(env, k, cfg.n_worlds))(k_env)
    return DaggerState(
        params=params,
        opt_state=tx.init(params),
        env_state=env_state,
        episode_return=jnp.zeros((cfg.n_worlds,), jnp.float32),
        data=empty_dataset(cfg),
        key=key,
    )
