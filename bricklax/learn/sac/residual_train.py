"""Residual fine-tuning (`SacConfig.method = "residual"`, `--phase sac`'s default): SAC trains a
bounded residual on the frozen DAgger policy (bricklax.learn.residual), with privileged twin
critics, a ring of the base policy's own transitions sampled beside the online ones, and the
residual's bound ramped up over the first gradient steps.

One jitted iteration = COLLECT `chunk_steps` control steps of all worlds (the frozen base's
features and action, a residual sampled from the actor, the composed step executed) into the
online ring, then UPDATE `updates_per_chunk` gradient steps on minibatches of which a share
`demo_fraction` comes from the demonstration ring: `demo_rows` steps of all worlds driven by the
base policy alone, collected once before the first iteration (RLPD's symmetric sampling: the
base's successes stay in every batch however far the online ring has moved on). The replay holds
the base's features, not images, so an update is three small MLPs.

Schedule: the bound is `residual_bound * min(1, grad_steps / residual_ramp_steps)` (the
exploration and the correction grow together, Policy Decorator's progressive schedule), and for
the first `critic_warmup_steps` the actor and alpha stay frozen while the critics learn.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from bricklax.learn import loop, networks, replay, residual, rundir, spec
from bricklax.learn.sac.config import METRIC_FIELDS, SacConfig
from bricklax.learn.sac.curve import plot_learning_curve
from bricklax.learn.sac.losses import polyak, weighted_mean
from bricklax.learn.sac.update import gated_step
from bricklax.sim import designs, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch

# the metrics csv's columns: SAC's, the residual's size (rms of bound * tanh(mean), the
# correction of the unit step) in place of the BC error, and the bound of the iteration
FIELDS = tuple(f for f in METRIC_FIELDS if f != "bc_error") + ("residual_rms", "bound")


class Transition(NamedTuple):
    """One world's stored step; in the ring each field is (T, N, ...)."""

    features: jax.Array  # (FEATURE_DIM,) the frozen base's features of the observation
    priv: jax.Array  # (PRIVILEGED_DIM,) what the critics alone see
    step: jax.Array  # (6,) the composed unit step executed
    reward: jax.Array
    discount: jax.Array
    weight: jax.Array
    absorbing: jax.Array


class Batch(NamedTuple):
    features: jax.Array
    priv: jax.Array
    step: jax.Array
    reward: jax.Array
    discount: jax.Array
    next_features: jax.Array
    next_priv: jax.Array
    weight: jax.Array
    absorbing: jax.Array


class Learner(NamedTuple):
    actor: dict  # the ResidualHead
    critic: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    grad_steps: jax.Array


class ResidualState(NamedTuple):
    learner: Learner
    env_state: object
    episode_return: jax.Array
    buffer: replay.Ring
    demos: replay.Ring
    key: jax.Array


def ring(rows: int, n_worlds: int) -> replay.Ring:
    def z(*shape):
        return jax.ShapeDtypeStruct(shape, jnp.float32)

    return replay.Ring.zeros(rows, n_worlds, Transition(
        features=z(residual.FEATURE_DIM), priv=z(residual.PRIVILEGED_DIM),
        step=z(networks.ACTION_DIM), reward=z(), discount=z(), weight=z(), absorbing=z()))


def add(buf: replay.Ring, features, priv, step, reward, nxt,
        absorbing) -> tuple[replay.Ring, jax.Array]:
    """Write one step of all worlds (`reward` for it, the env's `nxt` state after it); (ring,
    non-finite rows)."""
    finite = (jnp.all(jnp.isfinite(features), -1) & jnp.all(jnp.isfinite(priv), -1)
              & jnp.isfinite(reward))
    discount, weight, absorbing = replay.flags(nxt.done, nxt.info["truncation"],
                                               nxt.info["invalid"], absorbing)
    clean = lambda x: jnp.where(jnp.isfinite(x), x, 0.0)  # noqa: E731
    row = Transition(clean(features), clean(priv), clean(step), clean(reward), discount,
                     weight * finite, absorbing)
    return buf.add(row), jnp.sum(~finite)


def sample(buf: replay.Ring, key, batch_size: int) -> Batch:
    now, nxt, usable = replay.successor_rows(buf, key, batch_size)
    return Batch(now.features, now.priv, now.step, now.reward, now.discount, nxt.features,
                 nxt.priv, now.weight * usable, now.absorbing)


def mixed_sample(buf, demos, key, cfg: SacConfig) -> Batch:
    """`batch_size` transitions, `demo_fraction` of them from the demonstration ring."""
    n_demo = int(round(cfg.batch_size * cfg.demo_fraction)) if cfg.demo_rows else 0
    k_on, k_demo = jax.random.split(key)
    online = sample(buf, k_on, cfg.batch_size - n_demo)
    if n_demo == 0:
        return online
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), online,
                        sample(demos, k_demo, n_demo))


def bound_at(cfg: SacConfig, grad_steps) -> jax.Array:
    ramp = jnp.clip(grad_steps / max(cfg.residual_ramp_steps, 1), 0.0, 1.0)
    return jnp.float32(cfg.residual_bound) * (1.0 if cfg.residual_ramp_steps == 0 else ramp)


def make_functions(env: E.BrickEnv, cfg: SacConfig, parent: spec.PolicySpec):
    """(collect, update, base_apply): the collect step of all worlds (noise or none), the
    gradient step, the frozen base's features."""
    base_m = networks.policy_module(parent)
    head_m = residual.ResidualHead(log_std=cfg.residual_log_std)
    q_m = residual.PrivilegedTwinQ()
    opts = optimizers(cfg)

    def base_apply(base, obs):
        return base_m.apply({"params": base}, obs, method=lambda m, o: residual.base_features(m, o))

    def head(actor, z):
        return head_m.apply({"params": actor}, z)

    def q(critic, z, p, c):
        return q_m.apply({"params": critic}, z, p, c)

    def privileged_of(state):
        pos, quat = jax.vmap(env.held_brick_pose)(state.pipeline_state)
        return residual.privileged(state.info, pos, quat)

    def collect(carry, key, base, bound, explore: bool):
        state, actor, buf, stats, ret, bad = carry
        z = base_apply(base, state.obs)
        mean, log_std = head(actor, z)
        if explore:
            r, _ = networks.sample_tanh_gaussian(mean, log_std, key)
        else:  # the base policy alone: the demonstrations
            r = jnp.zeros_like(mean)
        c = residual.compose(z, r, bound)
        priv = privileged_of(state)
        nxt = step_batch(env, state, networks.unit_to_action(state.obs["state"], c))
        absorbing = nxt.metrics["collision"] if cfg.absorbing_collisions else None
        reward = nxt.reward
        if cfg.shaping:  # gamma Phi(s') - Phi(s); Phi = 0 past an episode's end
            after = jnp.where(nxt.done > 0, 0.0, residual.potential(privileged_of(nxt)))
            shaped = cfg.shaping * (cfg.gamma * after - residual.potential(priv))
            # not on a collision: its reward repeats forever (absorbing), and -Phi(s) > 0 would
            # make crashing pay
            crashed = nxt.metrics["collision"] > 0
            reward = reward + jnp.where(crashed, 0.0, shaped)
        buf, n_bad = add(buf, z, priv, c, reward, nxt, absorbing)
        s, ret = rollout.step_stats(nxt, ret)
        return (nxt, actor, buf, stats.add(s), ret, bad + n_bad), None

    def critic_loss(critic, target, actor, alpha, b: Batch, key, bound):
        mean, log_std = head(actor, b.next_features)
        r2, logp2 = networks.sample_tanh_gaussian(mean, log_std, key)
        c2 = residual.compose(b.next_features, r2, bound)
        next_q = jnp.min(q(target, b.next_features, b.next_priv, c2), axis=-1)
        y = b.reward + cfg.gamma * b.discount * (next_q - alpha * logp2)
        y = jax.lax.stop_gradient(jnp.where(b.absorbing > 0, b.reward / (1.0 - cfg.gamma), y))
        qs = q(critic, b.features, b.priv, b.step)
        loss = weighted_mean(0.5 * jnp.sum((qs - y[..., None]) ** 2, axis=-1), b.weight)
        return loss, weighted_mean(qs.mean(-1), b.weight)

    def actor_loss(actor, critic, alpha, b: Batch, key, bound):
        mean, log_std = head(actor, b.features)
        r, logp = networks.sample_tanh_gaussian(mean, log_std, key)
        c = residual.compose(b.features, r, bound)
        qs = jnp.min(q(critic, b.features, b.priv, c), axis=-1)
        # the BC anchor of the full method, here the residual itself (the composed unit's
        # distance from the DAgger policy's), scaled by mean |Q| (TD3+BC): it keeps the actor
        # where the critic has data instead of on the critic's extrapolation
        size = weighted_mean(jnp.sum((bound * jnp.tanh(mean)) ** 2, -1), b.weight)
        scale = jax.lax.stop_gradient(weighted_mean(jnp.abs(qs), b.weight))
        loss = weighted_mean(alpha * logp - qs, b.weight) + cfg.bc_weight * scale * size
        return loss, (logp, size)

    def update(ln: Learner, b: Batch, key, bound, warmup):
        k_c, k_a = jax.random.split(key)
        alpha = jnp.float32(0.0)  # a fixed std: no entropy term (ResidualHead)
        (c_loss, q_mean), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
            ln.critic, ln.target_critic, ln.actor, alpha, b, k_c, bound)
        (a_loss, (logp, size)), a_grads = jax.value_and_grad(actor_loss, has_aux=True)(
            ln.actor, ln.critic, alpha, b, k_a, bound)
        finite = jnp.isfinite(c_loss) & jnp.isfinite(a_loss)
        on_actor = finite & (ln.grad_steps >= warmup)

        critic, critic_opt = gated_step(opts.critic, c_grads, ln.critic_opt, ln.critic, finite)
        actor, actor_opt = gated_step(opts.actor, a_grads, ln.actor_opt, ln.actor, on_actor)
        target = polyak(ln.target_critic, critic, cfg.tau)
        target = jax.tree.map(lambda a, b: jnp.where(finite, a, b), target, ln.target_critic)
        ln = ln._replace(actor=actor, critic=critic, target_critic=target, actor_opt=actor_opt,
                         critic_opt=critic_opt, grad_steps=ln.grad_steps + finite.astype(jnp.int32))
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "alpha_loss": jnp.float32(0.0),
                   "alpha": alpha, "q_mean": q_mean,
                   "entropy": -weighted_mean(logp, b.weight), "residual_rms": jnp.sqrt(size),
                   "nonfinite_updates": 1.0 - finite.astype(jnp.float32)}
        return ln, metrics

    return collect, update, base_apply


class Optimizers(NamedTuple):
    actor: optax.GradientTransformation
    critic: optax.GradientTransformation


def optimizers(cfg: SacConfig) -> Optimizers:
    return Optimizers(optax.adam(cfg.actor_learning_rate), optax.adam(cfg.critic_learning_rate))


def make_iteration(env: E.BrickEnv, cfg: SacConfig, parent: spec.PolicySpec):
    """The jitted iteration: (ResidualState, base params) -> (state, EpisodeStats, mean update
    metrics (with the bound), non-finite rows)."""
    collect, update, _ = make_functions(env, cfg, parent)

    def iteration(ts: ResidualState, base):
        key, k_collect, k_update = jax.random.split(ts.key, 3)
        bound = bound_at(cfg, ts.learner.grad_steps)
        carry = (ts.env_state, ts.learner.actor, ts.buffer, rollout.EpisodeStats.zeros(),
                 ts.episode_return, jnp.zeros((), jnp.int32))
        (env_state, _, buf, stats, ret, bad), _ = jax.lax.scan(
            lambda c, k: collect(c, k, base, bound, True), carry,
            jax.random.split(k_collect, cfg.chunk_steps))

        def update_step(ln, k):
            k_s, k_u = jax.random.split(k)
            return update(ln, mixed_sample(buf, ts.demos, k_s, cfg), k_u, bound,
                          cfg.critic_warmup_steps)

        ln, metrics = jax.lax.scan(update_step, ts.learner,
                                   jax.random.split(k_update, cfg.updates_per_chunk))
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics["nonfinite_updates"] = metrics["nonfinite_updates"] * cfg.updates_per_chunk
        metrics["bound"] = bound
        return ResidualState(ln, env_state, ret, buf, ts.demos, key), stats, metrics, bad

    return jax.jit(iteration)


def collect_demos(env: E.BrickEnv, cfg: SacConfig, parent: spec.PolicySpec, ts: ResidualState,
                  base) -> tuple[ResidualState, rollout.EpisodeStats]:
    """`demo_rows` steps of all worlds driven by the base policy alone into `ts.demos` (the
    worlds go on from where the demonstrations leave them)."""
    collect, _, _ = make_functions(env, cfg, parent)

    @jax.jit
    def run(ts, base):
        carry = (ts.env_state, ts.learner.actor, ts.demos, rollout.EpisodeStats.zeros(),
                 ts.episode_return, jnp.zeros((), jnp.int32))
        (env_state, _, demos, stats, ret, _), _ = jax.lax.scan(
            lambda c, k: collect(c, k, base, jnp.float32(0.0), False), carry,
            jax.random.split(ts.key, cfg.demo_rows))
        return ts._replace(env_state=env_state, demos=demos, episode_return=ret), stats

    ts, stats = run(ts, base)
    return ts, stats


def init_state(env: E.BrickEnv, cfg: SacConfig) -> ResidualState:
    key = jax.random.PRNGKey(cfg.seed)
    k_actor, k_critic, k_env, key = jax.random.split(key, 4)
    actor = residual.init_head(k_actor)
    critic = residual.init_critic(k_critic)
    opts = optimizers(cfg)
    learner = Learner(actor, critic, jax.tree.map(jnp.array, critic), opts.actor.init(actor),
                      opts.critic.init(critic), jnp.zeros((), jnp.int32))
    env_state = jax.jit(lambda k: reset_batch(env, k, cfg.n_worlds))(k_env)
    return ResidualState(learner, env_state, jnp.zeros((cfg.n_worlds,), jnp.float32),
                         ring(cfg.replay_rows, cfg.n_worlds), ring(max(cfg.demo_rows, 2),
                                                                   cfg.n_worlds), key)


def policy_spec(cfg: SacConfig, parent: spec.PolicySpec) -> spec.PolicySpec:
    """The residual policy's contract: the parent's (its network, image, uncertainty and split)
    with the residual's bound, trained by SAC."""
    return dataclasses.replace(parent, residual_bound=cfg.residual_bound, trained_by="sac")


def train(cfg: SacConfig, run_dir: Path, policy_params, parent_spec: spec.PolicySpec,
          resume: bool = False, log: Callable[[str], None] = print, pool=None,
          stop_after: int | None = None, on_row=None, stop=None) -> dict:
    """Residual SAC on the frozen DAgger policy `policy_params` (its spec `parent_spec`); the
    outputs of `sac.train` (metrics_sac.csv, checkpoints/sac, policy_sac: the ResidualPolicy)."""
    run_dir = Path(run_dir)
    command = rundir.train_command("sac", run_dir)
    ckpt = loop.open_checkpoints(run_dir, "sac", "SAC", command, resume)
    if pool is None:
        pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    if parent_spec.residual_bound:
        raise ValueError("the policy to fine-tune is already a residual policy: fine-tune its "
                         "DAgger parent instead")
    env = E.BrickEnv(pool, cfg.env)
    base = jax.tree.map(jnp.asarray, policy_params)
    ts = init_state(env, cfg)
    if not resume and cfg.demo_rows:
        log(f"[sac] demonstrations: {cfg.demo_rows} steps of {cfg.n_worlds} worlds by the "
            "DAgger policy alone (compiling, then collecting)")
        ts, stats = collect_demos(env, cfg, parent_spec, ts, base)
        rates = stats.rates()
        log(f"[sac] demonstrations: {float(rates['episodes']):.0f} episodes, strict "
            f"{float(rates['strict_success_rate']):.1%}")
    iteration_fn = make_iteration(env, cfg, parent_spec)
    contract = policy_spec(cfg, parent_spec)
    log(f"[sac] residual fine-tuning of the frozen DAgger policy: bound "
        f"{cfg.residual_bound:g} of the unit step (ramped over {cfg.residual_ramp_steps} "
        f"gradient steps), replay {cfg.replay_rows} x {cfg.n_worlds} transitions of "
        f"{residual.FEATURE_DIM} features, demonstrations {cfg.demo_fraction:.0%} of each batch")
    out = loop.run(phase_of(cfg, env.engine_name, contract, base), ckpt, ts, iteration_fn,
                   run_dir, resume, log, stop_after, on_row, stop)
    ln = out["state"].learner
    params = residual.residual_params(policy_params, ln.actor)
    return {"iterations": out["iterations"], "episodes": out["episodes"], "actor": ln.actor,
            "params": params, "grad_steps": int(ln.grad_steps), "wall_s": out["wall_s"],
            "session_s": out["session_s"], "stopped": out["stopped"], "spec": contract}


def phase_of(cfg: SacConfig, engine: str, contract: spec.PolicySpec, base) -> loop.Phase:
    def row(ts, outputs, rates, before, dt):
        metrics, bad = outputs
        grad_steps = int(ts.learner.grad_steps)
        phase = "warmup" if grad_steps - cfg.updates_per_chunk < cfg.critic_warmup_steps else "sac"
        return {**{k: float(v) for k, v in metrics.items()},
                "new_episodes": rates["episodes"], "phase": phase, "grad_steps": grad_steps,
                "replay_size": int(ts.buffer.size) * cfg.n_worlds,
                "nonfinite": rates["nonfinite"] + int(bad),
                "updates_per_s": cfg.updates_per_chunk / dt}

    def line(row):
        return (f"{row['phase']:6s} | episodes {row['episodes']:6.0f}/{cfg.episodes} | "
                f"{loop.rates_text(row)} | critic {row['critic_loss']:.4f} q {row['q_mean']:.3f}"
                f" | bound {row['bound']:.3f} residual {row['residual_rms']:.4f}")

    def diverged(row):
        if np.isfinite(row["critic_loss"]):
            return None
        return f"SAC critic loss is {row['critic_loss']} at iteration {row['iteration']}"

    def policy(ts):
        return residual.residual_params(base, ts.learner.actor)

    return loop.Phase(
        name="sac", title="SAC", cfg=cfg, target=cfg.episodes, fields=FIELDS,
        engine=engine, compile_minutes="1", inputs=lambda episodes: (base,), row=row,
        line=line, diverged=diverged, policy=policy, spec=contract,
        policy_meta={"baseline": False},
        plot=lambda rows, out: plot_learning_curve(rows, out, "DAgger + residual SAC", cfg),
        config_extra={"baseline": False})
