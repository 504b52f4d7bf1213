"""The SAC run: the jitted iteration (collect `chunk_steps` control steps of all worlds into the
replay ring, then `updates_per_chunk` gradient steps), its state, `train()` on the outer loop
(learn/loop.py) and the learning curve.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bricklax.learn import loop, networks, parallel, replay, rundir, spec
from bricklax.learn.sac import residual_train
from bricklax.learn.sac.config import METRIC_FIELDS, SacConfig
from bricklax.learn.sac.curve import plot_learning_curve
from bricklax.learn.sac.update import Learner, init_learner, make_optimizers, make_update
from bricklax.sim import contract, designs, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch


class SacState(NamedTuple):
    learner: Learner
    env_state: object
    episode_return: jax.Array
    buffer: replay.ReplayBuffer
    key: jax.Array


def policy_spec(cfg: SacConfig, parent: spec.PolicySpec | None = None) -> spec.PolicySpec:
    """The contract of the policy a SAC run of `cfg` trains. Fine-tuning (`parent`, the DAgger
    policy's spec): the DAgger policy's network, uncertainty, render flag and training split
    (what it learnt under first; the SAC run inherits them: train.py,
    `rundir.inherited_settings`), on the SAC env's image and cameras, without a privileged
    head (SAC trains none); the baseline: the SAC run's own."""
    if parent is None:
        return spec.of_training(cfg, "sac")
    return dataclasses.replace(parent, image_size=cfg.image_size, cameras=cfg.env.cameras,
                               aux_dim=0, trained_by="sac")


def modules(cfg: SacConfig, policy: spec.PolicySpec):
    """(actor, twin critic) of the policy `policy` (its spec)."""
    return (networks.actor_module(policy, cfg.init_log_std), networks.critic_module(policy))


def make_iteration(env: E.BrickEnv, cfg: SacConfig, policy: spec.PolicySpec, mesh=None,
                   shardings=None):
    """The jitted COLLECT + UPDATE step of the policy `policy` (its spec): (SacState,
    warmup_steps, bc_weight) -> (SacState, EpisodeStats, mean update metrics, non-finite
    replay rows).

    With a `mesh` (bricklax.learn.parallel) and the placed state's `shardings` the carry keeps them,
    minibatches are split over the mesh and the outputs are pinned to the inputs' shardings."""
    actor_m, q_m = modules(cfg, policy)
    policy_m = networks.policy_module(policy)
    actor_apply = lambda p, obs: networks.apply_actor(p, obs, actor_m)  # noqa: E731
    q_apply = lambda p, obs, a: networks.apply_twin_q(p, obs, a, q_m)  # noqa: E731
    prior_apply = lambda p, obs: networks.apply_policy(p, obs, policy_m, unit=True)  # noqa: E731
    update = make_update(actor_apply, q_apply, prior_apply, cfg, make_optimizers(cfg))

    def collect_step(carry, key):
        ts, stats, bad = carry
        state = ts.env_state
        mean, log_std = actor_apply(ts.learner.actor, state.obs)
        action, _ = networks.sample_tanh_gaussian(mean, log_std, key)  # a unit step
        nxt = step_batch(env, state, networks.unit_to_action(state.obs["state"], action), mesh)
        absorbing = nxt.metrics["collision"] if cfg.absorbing_collisions else None
        buf, n_bad = replay.add(
            ts.buffer,
            state.obs,
            action,
            nxt.reward,
            nxt.done,
            nxt.info["truncation"],
            nxt.info["invalid"],
            absorbing,
        )
        s, ret = rollout.step_stats(nxt, ts.episode_return)
        ts = ts._replace(env_state=nxt, episode_return=ret, buffer=buf)
        if shardings is not None:
            ts = parallel.constrain(ts, shardings)
        return (ts, stats.add(s), bad + n_bad), None

    def update_step(carry, key):
        ln, buf, warmup, bc_weight = carry
        k_sample, k_update = jax.random.split(key)
        batch = replay.sample(buf, k_sample, cfg.batch_size)
        if mesh is not None:  # data-parallel losses: the gradient means become all-reduces
            batch = parallel.constrain_batch(batch, mesh)
        ln, metrics = update(ln, batch, k_update, warmup, bc_weight)
        return (ln, buf, warmup, bc_weight), metrics

    def iteration(ts: SacState, warmup_steps, bc_weight):
        key, k_collect, k_update = jax.random.split(ts.key, 3)
        (ts, stats, bad), _ = jax.lax.scan(
            collect_step,
            (ts, rollout.EpisodeStats.zeros(), jnp.zeros((), jnp.int32)),
            jax.random.split(k_collect, cfg.chunk_steps),
        )
        (ln, _, _, _), metrics = jax.lax.scan(
            update_step,
            (ts.learner, ts.buffer, warmup_steps, bc_weight),
            jax.random.split(k_update, cfg.updates_per_chunk),
        )
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics["nonfinite_updates"] = metrics["nonfinite_updates"] * cfg.updates_per_chunk
        return ts._replace(learner=ln, key=key), stats, metrics, bad

    if shardings is None:
        return jax.jit(iteration)
    rep = parallel.replicated(mesh)
    return jax.jit(iteration, out_shardings=(shardings, rep, rep, rep))


def place_state(ts: SacState, cfg: SacConfig, mesh) -> SacState:
    """Worlds, episode returns and the replay's world axis (axis 1 of the time-major ring)
    sharded over the mesh; the learner and the key replicated."""
    return SacState(
        learner=parallel.replicate(ts.learner, mesh),
        env_state=parallel.shard(ts.env_state, mesh, cfg.n_worlds),
        episode_return=parallel.shard(ts.episode_return, mesh, cfg.n_worlds),
        buffer=parallel.shard(ts.buffer, mesh, cfg.n_worlds, axis=1),
        key=parallel.replicate(ts.key, mesh),
    )


def init_state(env: E.BrickEnv, cfg: SacConfig, policy: spec.PolicySpec,
               policy_params=None) -> SacState:
    """Fresh SAC state of the policy `policy` (its spec); the actor's mean head is
    `policy_params` (DAgger) when given."""
    key = jax.random.PRNGKey(cfg.seed)
    k_actor, k_critic, k_env, key = jax.random.split(key, 4)
    actor_m, q_m = modules(cfg, policy)
    image_shape = cfg.image_shape
    actor = networks.init_actor(k_actor, image_shape, module=actor_m, policy_params=policy_params)
    critic = networks.init_twin_q(k_critic, image_shape, module=q_m)
    learner = init_learner(actor, critic, cfg, make_optimizers(cfg))
    env_state = jax.jit(lambda k: reset_batch(env, k, cfg.n_worlds))(k_env)
    buf = replay.init(cfg.replay_rows, cfg.n_worlds, image_shape, contract.STATE_DIM,
                      contract.ACTION_DIM)
    return SacState(learner, env_state, jnp.zeros((cfg.n_worlds,), jnp.float32), buf, key)


def phase_of(cfg: SacConfig, engine: str, mesh, baseline: bool,
             contract: spec.PolicySpec) -> loop.Phase:
    """What the outer loop needs of a SAC run: the iteration's fixed inputs (the critic
    warm-up and the BC weight), the row (losses, alpha, gradient steps, replay size), the log
    line, the policy saved (the actor's mean head, with its spec `contract`) and the curve."""
    # the baseline is plain SAC: no DAgger anchor, no critic warm-up in front of a random actor
    bc_weight = jnp.float32(0.0 if baseline else cfg.bc_weight)
    warmup = jnp.int32(0 if baseline else cfg.critic_warmup_steps)

    def row(ts, outputs, rates, before, dt):
        metrics, bad = outputs
        grad_steps = int(ts.learner.grad_steps)
        phase = "warmup" if grad_steps - cfg.updates_per_chunk < int(warmup) else "sac"
        return {
            **{k: float(v) for k, v in metrics.items()},
            "new_episodes": rates["episodes"],
            "phase": phase,
            "grad_steps": grad_steps,
            "replay_size": int(ts.buffer.size) * cfg.n_worlds,
            "nonfinite": rates["nonfinite"] + int(bad),
            "updates_per_s": cfg.updates_per_chunk / dt,
        }

    def line(row):
        return (
            f"{row['phase']:6s} | episodes {row['episodes']:6.0f}/{cfg.episodes} | "
            f"{loop.rates_text(row)} | critic {row['critic_loss']:.4f} "
            f"actor {row['actor_loss']:.4f} alpha {row['alpha']:.4f}"
        )

    def diverged(row):
        if np.isfinite(row["critic_loss"]):
            return None
        return f"SAC critic loss is {row['critic_loss']} at iteration {row['iteration']}"

    def policy(ts):
        # replicated arrays to host numpy: policy_sac then loads on any number of devices
        params = ts.learner.actor["policy"]
        return params if mesh is None else parallel.to_host(params)

    title = "SAC from scratch" if baseline else "DAgger + SAC"
    return loop.Phase(
        name="sac", title="SAC", cfg=cfg, target=cfg.episodes, fields=METRIC_FIELDS,
        engine=engine, compile_minutes="1", inputs=lambda episodes: (warmup, bc_weight),
        row=row, line=line, diverged=diverged, policy=policy, spec=contract,
        policy_meta={"baseline": baseline},
        plot=lambda rows, out: plot_learning_curve(rows, out, title, cfg),
        config_extra={"baseline": baseline},
    )


def train(
    cfg: SacConfig,
    run_dir: Path,
    policy_params=None,
    parent_spec: spec.PolicySpec | None = None,
    resume: bool = False,
    log: Callable[[str], None] = print,
    pool=None,
    stop_after: int | None = None,
    devices: int | None = None,
    on_row: Callable[[dict], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> dict:
    """SAC from `policy_params` (the DAgger policy, whose spec is `parent_spec`; None: the
    default network, the SAC run's own uncertainty and split), or from scratch (the baseline)
    when None.

    Writes metrics_sac.csv, learning_curve_sac.png, config.json's "sac" entry, checkpoints/sac
    and the final policy_sac into `run_dir`. `stop_after=N` returns after iteration N without
    the final save, as a kill would (tests). `devices=N` runs data-parallel over the first N
    devices (0: all; bricklax.learn.parallel); None (the default) is the plain single-device path.
    `on_row(row)` sees every metrics row (TensorBoard). When `stop()` turns true (Ctrl-C in
    train.py) the run saves a checkpoint after the current iteration and returns with `stopped`
    set. The summary's `wall_s` counts every session of a resumed run (the elapsed time is kept
    in each checkpoint's metadata), `session_s` this one."""
    baseline = policy_params is None
    if not baseline and cfg.method == "residual":
        if devices not in (None, 1):
            raise ValueError("residual fine-tuning runs on one device: leave out --devices, or "
                             "set sac.method=full")
        return residual_train.train(cfg, run_dir, policy_params, parent_spec, resume, log,
                                    pool, stop_after, on_row, stop)
    mesh = parallel.check_devices(cfg.n_worlds, cfg.batch_size, devices)
    run_dir = Path(run_dir)
    command = rundir.train_command("sac", run_dir, *(["--baseline"] if baseline else []))
    ckpt = loop.open_checkpoints(run_dir, "sac", "SAC", command, resume)
    if pool is None:
        pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    env = E.BrickEnv(pool, cfg.env)
    policy = policy_spec(cfg, None if baseline else parent_spec)

    ts = init_state(env, cfg, policy, policy_params)
    if mesh is None:
        iteration_fn = make_iteration(env, cfg, policy)
    else:
        ts = place_state(ts, cfg, mesh)
        iteration_fn = make_iteration(env, cfg, policy, mesh, parallel.shardings_of(ts))
        log(f"[sac] data-parallel over {mesh.devices.size} devices: "
            f"{cfg.n_worlds // mesh.devices.size} worlds each")
    mib = replay.nbytes(ts.buffer) / 2**20
    log(
        f"[sac] {'baseline (from scratch)' if baseline else 'fine-tuning the DAgger policy'}; "
        f"replay {cfg.replay_rows} rows x {cfg.n_worlds} worlds = "
        f"{cfg.replay_rows * cfg.n_worlds:,} transitions, {mib:,.1f} MiB on "
        f"{jax.devices()[0].platform}"
    )
    out = loop.run(phase_of(cfg, env.engine_name, mesh, baseline, policy), ckpt, ts,
                   iteration_fn, run_dir, resume, log, stop_after, on_row, stop)
    learner = out["state"].learner
    return {
        "iterations": out["iterations"],
        "episodes": out["episodes"],
        "actor": learner.actor,
        "params": learner.actor["policy"],
        "grad_steps": int(learner.grad_steps),
        "wall_s": out["wall_s"],
        "session_s": out["session_s"],
        "stopped": out["stopped"],
        "spec": policy,
    }
