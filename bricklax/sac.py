"""SAC fine-tuning of the DAgger policy over thousands of parallel walls; the from-scratch baseline.

The actor is a tanh-Gaussian whose mean head is the DAgger PolicyNetwork (networks.GaussianActor);
the critics are twin Q networks with their own CNNs, a Polyak-averaged target copy (`tau`), the
clipped double-Q target r + gamma * discount * (min Q_target(s', a') - alpha log pi(a'|s')), and
the temperature alpha tuned automatically towards `target_entropy` (-6: minus the action size).

Schedule (the paper's): the actor starts from the DAgger checkpoint; for the first
`critic_warmup_steps` gradient steps only the critics (and their targets) learn, the actor and
alpha are frozen (the paper: "only the critic learns"; alpha is the actor's temperature and a
frozen actor's entropy says nothing new); then normal SAC. The baseline (`policy_params=None`)
is plain SAC from a fresh actor with the same architecture, config and episode budget: no
warm-up (a random actor gains nothing from it) and no BC term.

Actions. The actor samples unit steps tanh(u) in [-1, 1]^6 (the PolicyNetwork's output space,
`networks.unit_to_action` turns them into the env's joint targets); the replay stores them and
the critics score them, so the tanh-Gaussian log-density is the policy's true one.

Counting. An *episode* is one world's episode that ended (success, collision or time limit;
non-finite resets are not counted), summed over worlds, as in DAgger; the run ends at the first
iteration boundary where `episodes` are done (worlds start together, so episodes end in waves
of about `n_worlds`: at 1024 worlds a budget of 1300 stops at about 2048). A *step* in
`critic_warmup_steps` is one gradient step (one minibatch update of critics, actor and alpha).
An env step is one control step of one world. One jitted iteration = COLLECT `chunk_steps`
control steps of all `n_worlds` worlds into the replay ring (actions sampled from the actor),
then UPDATE `updates_per_chunk` gradient steps of `batch_size` transitions: the update-to-data
ratio is updates_per_chunk * batch_size / (chunk_steps * n_worlds) samples per transition.

Collisions are absorbing. The per-step reward is negative (distance and orientation terms), so
with a plain terminal target ending an episode early by crashing beats placing slowly. With
`absorbing_collisions` the target at a collision is r / (1 - gamma), the value of staying at the
crash pose forever (the absorbing-state view of a failure), while success stays a true terminal
(r + 1, then nothing). benchmarks/RESULTS.md has the run that showed it.

Keeping the DAgger policy: fine-tuning adds `bc_weight` * mean|Q| * ||tanh(mean) - DAgger
action||^2 to the actor loss (the TD3+BC normalisation: dimensionless weight, scale of Q taken
out), the actor starts with a low std (`init_log_std`) and learns slowly
(`actor_learning_rate`), so that fine-tuning starts from the DAgger policy and stays near it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from bricklax import (
    checkpoint,
    config,
    curves,
    designs,
    networks,
    parallel,
    replay,
    rollout,
    run,
    runtime,
)
from bricklax import env as E

METRIC_FIELDS = (
    "episodes",
    "new_episodes",
    "phase",
    "mean_return",
    "success_rate",
    "strict_success_rate",
    "collision_rate",
    "timeout_rate",
    "critic_loss",
    "actor_loss",
    "alpha_loss",
    "alpha",
    "entropy",
    "q_mean",
    "bc_error",
    "grad_steps",
    "replay_size",
    "nonfinite",
    "nonfinite_updates",
    "iteration",
    "env_steps_per_s",
    "updates_per_s",
    "wall_s",
)


@dataclasses.dataclass(frozen=True)
class SacConfig:
    """Everything a SAC run depends on, its env included; validated on construction."""

    # the training env (run.train_env; the gpu preset: the cheapest wall contacts), with the
    # strict end rule and the precision reward: "paper" / "paper" is the paper's setup exactly
    env: E.EnvConfig = dataclasses.field(
        default_factory=lambda: run.train_env(reward="precision"))
    n_worlds: int = 8
    episodes: int = 1300
    critic_warmup_steps: int = 5000
    chunk_steps: int = 10
    updates_per_chunk: int = 40
    batch_size: int = 128
    replay_capacity: int = 65_536  # transitions (rounded down to whole steps of all worlds)
    actor_learning_rate: float = 3e-5
    critic_learning_rate: float = 3e-4
    alpha_learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    target_entropy: float = -6.0
    init_alpha: float = 0.01
    init_log_std: float = -4.0
    bc_weight: float = 2.0  # fine-tuning only; the baseline uses 0
    absorbing_collisions: bool = True
    designs_per_template: int = 100
    seed: int = 0
    checkpoint_every_s: float = 180.0

    def __post_init__(self):
        positive = (
            "n_worlds",
            "episodes",
            "updates_per_chunk",
            "batch_size",
            "replay_capacity",
            "designs_per_template",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"sac.{name} = {getattr(self, name)} must be at least 1")
        if self.chunk_steps < 2:
            raise ValueError(f"sac.chunk_steps = {self.chunk_steps} must be at least 2")
        run.check_train_env(self.env, "sac")
        if self.critic_warmup_steps < 0:
            raise ValueError("sac.critic_warmup_steps must be >= 0")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"sac.tau = {self.tau} must be in (0, 1], gamma in [0, 1)")
        rates = (
            self.actor_learning_rate,
            self.critic_learning_rate,
            self.alpha_learning_rate,
            self.init_alpha,
        )
        if min(rates) <= 0:
            raise ValueError("sac learning rates and init_alpha must be positive")
        if self.bc_weight < 0:
            raise ValueError(f"sac.bc_weight = {self.bc_weight} must be >= 0")
        if self.replay_capacity < 2 * self.n_worlds:
            raise ValueError("sac.replay_capacity must hold at least two steps of all worlds")

    @property
    def image_size(self) -> int:
        """The side of the env's square images (the actor's and critics' input)."""
        return self.env.image_height

    @property
    def replay_rows(self) -> int:
        return replay.rows_for(self.replay_capacity, self.n_worlds)


_GPU_ENV = run.train_env(64, reward="precision", wall_contacts="kinematic")
PRESETS = {
    # minutes on a 2-core CPU (MJX there: ~8 env steps/s); the warm-up scaled to the budget
    "cpu": SacConfig(
        env=run.train_env(24, reward="precision"),
        n_worlds=8,
        episodes=24,
        critic_warmup_steps=100,
        chunk_steps=10,
        updates_per_chunk=25,
        batch_size=64,
        replay_capacity=4096,
    ),
    # the paper's 1300 episodes over 1024 worlds (about 65 control steps of all worlds), with
    # the paper's 5000-step critic warm-up scaled to the gradient steps that budget affords
    "gpu": SacConfig(
        env=_GPU_ENV,
        n_worlds=1024,
        episodes=1300,
        critic_warmup_steps=1000,
        chunk_steps=5,
        updates_per_chunk=250,
        batch_size=256,
        replay_capacity=131_072,
    ),
}
# the paper's end rule and reward exactly, with the gpu preset's budget
PRESETS["paper"] = dataclasses.replace(
    PRESETS["gpu"], env=dataclasses.replace(_GPU_ENV, success="paper", reward="paper"))


class Learner(NamedTuple):
    actor: dict
    critic: dict
    target_critic: dict
    log_alpha: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    prior: dict  # the DAgger policy params (the BC anchor; the initial actor's for the baseline)
    grad_steps: jax.Array


class SacState(NamedTuple):
    learner: Learner
    env_state: object
    episode_return: jax.Array
    buffer: replay.ReplayBuffer
    key: jax.Array


ActorApply = Callable[[dict, dict], tuple[jax.Array, jax.Array]]  # -> (mean_pre_tanh, log_std)
QApply = Callable[[dict, dict, jax.Array], jax.Array]  # -> (..., 2)


def _weighted_mean(x, weight):
    return jnp.sum(x * weight) / jnp.maximum(jnp.sum(weight), 1.0)


# ----- losses: pure functions of params and a replay.Batch ------------------------------------


def critic_loss(
    critic_params,
    target_params,
    actor_params,
    alpha,
    batch: replay.Batch,
    key,
    actor_apply: ActorApply,
    q_apply: QApply,
    gamma: float,
):
    """0.5 * sum over both heads of (Q(s, a) - y)^2, weighted mean over the batch, with
    y = r + gamma * discount * (min_i Q_target_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s'),
    and y = r / (1 - gamma) where the batch marks an absorbing end."""
    mean, log_std = actor_apply(actor_params, batch.next_obs)
    next_action, next_log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    next_q = jnp.min(q_apply(target_params, batch.next_obs, next_action), axis=-1)
    target = batch.reward + gamma * batch.discount * (next_q - alpha * next_log_prob)
    target = jnp.where(batch.absorbing > 0, batch.reward / (1.0 - gamma), target)
    target = jax.lax.stop_gradient(target)
    q = q_apply(critic_params, batch.obs, batch.action)
    loss = _weighted_mean(0.5 * jnp.sum((q - target[..., None]) ** 2, axis=-1), batch.weight)
    return loss, {"q_mean": _weighted_mean(q.mean(-1), batch.weight)}


def actor_loss(
    actor_params,
    critic_params,
    alpha,
    batch: replay.Batch,
    key,
    actor_apply: ActorApply,
    q_apply: QApply,
    prior_action=None,
    bc_weight=0.0,
):
    """alpha log pi(a|s) - min_i Q_i(s, a), a ~ pi(s) reparameterised, weighted mean; plus
    bc_weight * mean|Q| * ||tanh(mean) - prior_action||^2 when a prior action is given."""
    mean, log_std = actor_apply(actor_params, batch.obs)
    action, log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    q = jnp.min(q_apply(critic_params, batch.obs, action), axis=-1)
    loss = _weighted_mean(alpha * log_prob - q, batch.weight)
    bc = jnp.zeros(())
    if prior_action is not None:
        err = jnp.sum((networks.deterministic_action(mean) - prior_action) ** 2, axis=-1)
        bc = _weighted_mean(err, batch.weight)
        scale = jax.lax.stop_gradient(_weighted_mean(jnp.abs(q), batch.weight))
        loss = loss + bc_weight * scale * bc
    return loss, {"log_prob": log_prob, "bc_error": bc}


def alpha_loss(log_alpha, log_prob, weight, target_entropy: float):
    """alpha * (-log pi - target_entropy), weighted mean: alpha grows while the policy's entropy
    is below the target and shrinks above it (log pi is held fixed)."""
    entropy_gap = jax.lax.stop_gradient(-log_prob - target_entropy)
    return _weighted_mean(jnp.exp(log_alpha) * entropy_gap, weight)


def polyak(target, online, tau: float):
    """target <- (1 - tau) target + tau online."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


# ----- one gradient step -----------------------------------------------------------------------


class Optimizers(NamedTuple):
    actor: optax.GradientTransformation
    critic: optax.GradientTransformation
    alpha: optax.GradientTransformation


def make_optimizers(cfg: SacConfig) -> Optimizers:
    return Optimizers(
        optax.adam(cfg.actor_learning_rate),
        optax.adam(cfg.critic_learning_rate),
        optax.adam(cfg.alpha_learning_rate),
    )


def init_learner(actor, critic, cfg: SacConfig, opts: Optimizers, prior=None) -> Learner:
    log_alpha = jnp.log(jnp.float32(cfg.init_alpha))
    return Learner(
        actor=actor,
        critic=critic,
        target_critic=jax.tree.map(jnp.array, critic),
        log_alpha=log_alpha,
        actor_opt=opts.actor.init(actor),
        critic_opt=opts.critic.init(critic),
        alpha_opt=opts.alpha.init(log_alpha),
        prior=actor["policy"] if prior is None else prior,
        grad_steps=jnp.zeros((), jnp.int32),
    )


def make_update(
    actor_apply: ActorApply, q_apply: QApply, prior_apply, cfg: SacConfig, opts: Optimizers
):
    """(Learner, Batch, key, warmup_steps, bc_weight) -> (Learner, metrics): critic, actor and
    alpha steps, then the Polyak target. The actor and alpha stay exactly as they are while
    `grad_steps < warmup_steps`; a step with a non-finite loss changes nothing (counted)."""

    def update(ln: Learner, batch: replay.Batch, key, warmup_steps, bc_weight):
        k_critic, k_actor = jax.random.split(key)
        alpha = jnp.exp(ln.log_alpha)
        (c_loss, c_aux), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
            ln.critic,
            ln.target_critic,
            ln.actor,
            alpha,
            batch,
            k_critic,
            actor_apply,
            q_apply,
            cfg.gamma,
        )
        prior_action = jax.lax.stop_gradient(prior_apply(ln.prior, batch.obs))
        (a_loss, a_aux), a_grads = jax.value_and_grad(actor_loss, has_aux=True)(
            ln.actor,
            ln.critic,
            alpha,
            batch,
            k_actor,
            actor_apply,
            q_apply,
            prior_action,
            bc_weight,
        )
        al_loss, al_grad = jax.value_and_grad(alpha_loss)(
            ln.log_alpha, a_aux["log_prob"], batch.weight, cfg.target_entropy
        )
        finite = jnp.isfinite(c_loss) & jnp.isfinite(a_loss) & jnp.isfinite(al_loss)
        train_actor = finite & (ln.grad_steps >= warmup_steps)

        def step(tx, grads, opt_state, params, on):
            updates, new_opt = tx.update(grads, opt_state, params)
            new = optax.apply_updates(params, updates)
            keep = lambda a, b: jnp.where(on, a, b)  # noqa: E731
            return jax.tree.map(keep, new, params), jax.tree.map(keep, new_opt, opt_state)

        critic, critic_opt = step(opts.critic, c_grads, ln.critic_opt, ln.critic, finite)
        actor, actor_opt = step(opts.actor, a_grads, ln.actor_opt, ln.actor, train_actor)
        log_alpha, alpha_opt = step(opts.alpha, al_grad, ln.alpha_opt, ln.log_alpha, train_actor)
        target = polyak(ln.target_critic, critic, cfg.tau)
        target = jax.tree.map(lambda a, b: jnp.where(finite, a, b), target, ln.target_critic)
        ln = ln._replace(
            actor=actor,
            critic=critic,
            target_critic=target,
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
            grad_steps=ln.grad_steps + finite.astype(jnp.int32),
        )
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "alpha_loss": al_loss,
            "alpha": jnp.exp(log_alpha),
            "q_mean": c_aux["q_mean"],
            "entropy": -_weighted_mean(a_aux["log_prob"], batch.weight),
            "bc_error": a_aux["bc_error"],
            "nonfinite_updates": 1.0 - finite.astype(jnp.float32),
        }
        return ln, metrics

    return update


# ----- the jitted iteration --------------------------------------------------------------------


def modules(cfg: SacConfig):
    return networks.GaussianActor(init_log_std=cfg.init_log_std), networks.TwinQ()


def make_iteration(env: E.BrickEnv, cfg: SacConfig, mesh=None, shardings=None):
    """The jitted COLLECT + UPDATE step: (SacState, warmup_steps, bc_weight) ->
    (SacState, EpisodeStats, mean update metrics, non-finite replay rows).

    With a `mesh` (bricklax.parallel) and the placed state's `shardings` the carry keeps them,
    minibatches are split over the mesh and the outputs are pinned to the inputs' shardings."""
    actor_m, q_m = modules(cfg)
    policy_m = networks.PolicyNetwork()
    actor_apply = lambda p, obs: networks.apply_actor(p, obs, actor_m)  # noqa: E731
    q_apply = lambda p, obs, a: networks.apply_twin_q(p, obs, a, q_m)  # noqa: E731
    prior_apply = lambda p, obs: networks.apply_policy(p, obs, policy_m, unit=True)  # noqa: E731
    update = make_update(actor_apply, q_apply, prior_apply, cfg, make_optimizers(cfg))

    def collect_step(carry, key):
        ts, stats, bad = carry
        state = ts.env_state
        mean, log_std = actor_apply(ts.learner.actor, state.obs)
        action, _ = networks.sample_tanh_gaussian(mean, log_std, key)  # a unit step
        nxt = E.step_batch(env, state, networks.unit_to_action(state.obs["state"], action))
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


def init_state(env: E.BrickEnv, cfg: SacConfig, policy_params=None) -> SacState:
    """Fresh SAC state; the actor's mean head is `policy_params` (DAgger) when given."""
    key = jax.random.PRNGKey(cfg.seed)
    k_actor, k_critic, k_env, key = jax.random.split(key, 4)
    actor_m, q_m = modules(cfg)
    image_shape = (cfg.image_size, cfg.image_size, 4)
    actor = networks.init_actor(k_actor, image_shape, module=actor_m, policy_params=policy_params)
    critic = networks.init_twin_q(k_critic, image_shape, module=q_m)
    learner = init_learner(actor, critic, cfg, make_optimizers(cfg))
    env_state = jax.jit(lambda k: E.reset_batch(env, k, cfg.n_worlds))(k_env)
    buf = replay.init(cfg.replay_rows, cfg.n_worlds, image_shape, E.STATE_SIZE, E.ACTION_SIZE)
    return SacState(learner, env_state, jnp.zeros((cfg.n_worlds,), jnp.float32), buf, key)


# ----- the run ---------------------------------------------------------------------------------


def train(
    cfg: SacConfig,
    run_dir: Path,
    policy_params=None,
    resume: bool = False,
    log: Callable[[str], None] = print,
    pool=None,
    stop_after: int | None = None,
    devices: int | None = None,
    on_row: Callable[[dict], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> dict:
    """SAC from `policy_params` (the DAgger policy), or from scratch (the baseline) when None.

    Writes metrics_sac.csv, learning_curve_sac.png, config.json's "sac" entry, checkpoints/sac
    and the final policy_sac into `run_dir`. `stop_after=N` returns after iteration N without
    the final save, as a kill would (tests). `devices=N` runs data-parallel over the first N
    devices (0: all; bricklax.parallel); None (the default) is the plain single-device path.
    `on_row(row)` sees every metrics row (TensorBoard). When `stop()` turns true (Ctrl-C in
    train.py) the run saves a checkpoint after the current iteration and returns with `stopped`
    set. The summary's `wall_s` counts every session of a resumed run (the elapsed time is kept
    in each checkpoint's metadata), `session_s` this one."""
    mesh = run.check_devices(cfg.n_worlds, cfg.batch_size, devices)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    baseline = policy_params is None
    flag = " --baseline" if baseline else ""
    hint = f"run `python train.py --phase sac{flag} --run-dir {run_dir}`"
    ckpt = checkpoint.Checkpointer(
        run_dir / "checkpoints" / "sac", hint=f"nothing to resume: {hint}"
    )
    if resume and ckpt.latest_step() is None:
        raise checkpoint.CheckpointError(
            f"no SAC checkpoint in {ckpt.directory} to resume: {hint} first"
        )
    if pool is None:
        pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    env = E.BrickEnv(pool, cfg.env)
    # the baseline is plain SAC: no DAgger anchor, no critic warm-up in front of a random actor
    bc_weight = jnp.float32(0.0 if baseline else cfg.bc_weight)
    warmup = jnp.int32(0 if baseline else cfg.critic_warmup_steps)

    ts = init_state(env, cfg, policy_params)
    if mesh is None:
        iteration_fn = make_iteration(env, cfg)
    else:
        ts = place_state(ts, cfg, mesh)
        iteration_fn = make_iteration(env, cfg, mesh, parallel.shardings_of(ts))
        log(f"[sac] data-parallel over {mesh.devices.size} devices: "
            f"{cfg.n_worlds // mesh.devices.size} worlds each")
    mib = replay.nbytes(ts.buffer) / 2**20
    log(
        f"[sac] {'baseline (from scratch)' if baseline else 'fine-tuning the DAgger policy'}; "
        f"replay {cfg.replay_rows} rows x {cfg.n_worlds} worlds = "
        f"{cfg.replay_rows * cfg.n_worlds:,} transitions, {mib:,.1f} MiB on "
        f"{jax.devices()[0].platform}"
    )
    it, episodes, wall_before = 0, 0.0, 0.0
    if resume:
        ts, meta = run.restore_state(ckpt, ts)
        it, episodes = int(meta["iteration"]), float(meta["episodes"])
        wall_before = float(meta.get("wall_s", 0.0))
        log(f"[sac] resumed from iteration {it} ({episodes:.0f} episodes, "
            f"{runtime.format_duration(wall_before)} of training before)")
    run.write_config(run_dir, "sac", cfg, baseline=baseline)
    metrics = run.MetricsLog(
        run_dir / "metrics_sac.csv", it if resume else None, fields=METRIC_FIELDS
    )

    t_session = time.perf_counter()
    t_start = t_session - wall_before
    iteration_fn = runtime.compile_timed(
        iteration_fn, (ts, warmup, bc_weight), "the SAC iteration", "1", log, "[sac]"
    )
    t_loop, episodes_at_loop, it_at_loop = time.perf_counter(), episodes, it
    last_ckpt = time.perf_counter()
    while episodes < cfg.episodes or it == 0:
        t0 = time.perf_counter()
        ts, stats, m, bad = iteration_fn(ts, warmup, bc_weight)
        m = {k: float(v) for k, v in m.items()}
        dt = time.perf_counter() - t0
        it += 1
        rates = run.episode_rates(stats)
        new_episodes = rates["episodes"]
        episodes += new_episodes
        grad_steps = int(ts.learner.grad_steps)
        phase = "warmup" if grad_steps - cfg.updates_per_chunk < int(warmup) else "sac"
        row = {
            **rates,
            **m,
            "episodes": episodes,
            "new_episodes": new_episodes,
            "phase": phase,
            "grad_steps": grad_steps,
            "replay_size": int(ts.buffer.size) * cfg.n_worlds,
            "nonfinite": rates["nonfinite"] + int(bad),
            "iteration": it,
            "env_steps_per_s": cfg.n_worlds * cfg.chunk_steps / dt,
            "updates_per_s": cfg.updates_per_chunk / dt,
            "wall_s": time.perf_counter() - t_start,
        }
        metrics.append(row)
        if on_row is not None:
            on_row(row)
        eta = runtime.training_eta(
            episodes - episodes_at_loop, cfg.episodes - episodes_at_loop,
            time.perf_counter() - t_loop, (it - it_at_loop) * cfg.chunk_steps, cfg.n_worlds,
            cfg.env.max_steps,
        )
        fmt = run.fmt
        log(
            f"[sac] it {it:4d} {phase:6s} | episodes {episodes:6.0f}/{cfg.episodes} | return "
            f"{fmt(rates['mean_return'], '7.3f', 7)} | success "
            f"{fmt(rates['success_rate'], '.2f', 4)} strict "
            f"{fmt(rates['strict_success_rate'], '.2f', 4)} | critic {m['critic_loss']:.4f} "
            f"actor {m['actor_loss']:.4f} alpha {m['alpha']:.4f} | "
            f"{row['env_steps_per_s']:,.0f} env steps/s | {eta}"
        )
        if not np.isfinite(m["critic_loss"]):
            raise FloatingPointError(f"SAC critic loss is {m['critic_loss']} at iteration {it}")
        if time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            run.save_state(ckpt, ts, it, episodes, cfg, time.perf_counter() - t_start)
            last_ckpt = time.perf_counter()
        if stop_after is not None and it >= stop_after:
            ckpt.close()
            return _summary(ts, it, episodes, t_start, t_session)
        if stop is not None and stop():
            run.save_state(ckpt, ts, it, episodes, cfg, time.perf_counter() - t_start)
            ckpt.close()
            log(f"[sac] stopped after iteration {it} ({episodes:.0f} episodes) as asked; the "
                "checkpoint is saved")
            return {**_summary(ts, it, episodes, t_start, t_session), "stopped": True}
    note = run.target_note("SAC", episodes, cfg.episodes, cfg.n_worlds, cfg.chunk_steps)
    log(f"[sac] {note}")
    run.save_state(ckpt, ts, it, episodes, cfg, time.perf_counter() - t_start)
    policy = ts.learner.actor["policy"]
    # replicated arrays to host numpy: policy_sac then loads on any number of devices
    run.save_policy(run_dir, "sac", policy if mesh is None else parallel.to_host(policy),
                    cfg.image_size, baseline=baseline)
    plot_learning_curve(
        metrics.rows,
        run_dir / "learning_curve_sac.png",
        "SAC from scratch" if baseline else "DAgger + SAC",
        cfg,
    )
    ckpt.close()
    return _summary(ts, it, episodes, t_start, t_session)


def _summary(ts: SacState, it, episodes, t_start, t_session) -> dict:
    now = time.perf_counter()
    return {
        "iterations": it,
        "episodes": episodes,
        "actor": ts.learner.actor,
        "params": ts.learner.actor["policy"],
        "grad_steps": int(ts.learner.grad_steps),
        "wall_s": now - t_start,
        "session_s": now - t_session,
        "stopped": False,
    }


def episode_rows(rows) -> list[dict]:
    """The metrics rows of iterations in which episodes ended (their return and success exist)."""
    return [r for r in rows if float(r.get("new_episodes", 1)) > 0]


def plot_learning_curve(rows, out: Path, title: str, cfg: SacConfig):
    """Reward and success per batch of ended episodes, critic loss and alpha per iteration;
    the dashed line ends the critic warm-up."""
    if not rows:
        return
    ended = episode_rows(rows)
    panels = []
    for key, label in (("mean_return", "mean episodic reward"), ("success_rate", "success rate"),
                       ("critic_loss", "critic loss"), ("alpha", "temperature alpha")):
        shown = ended if key in ("mean_return", "success_rate") else rows
        panels.append((label, *curves.points(shown, key)))
    warm = [float(r["episodes"]) for r in rows if r["phase"] == "warmup"]
    curves.plot_panels(
        panels, out, f"{title}: critic warm-up ({cfg.critic_warmup_steps} gradient steps) | SAC",
        max(warm) if warm else None,
    )


def config_from_args(preset: str, overrides: dict) -> SacConfig:
    """A preset with the dotted `overrides` (`config.override`) replaced."""
    return config.from_preset(PRESETS, preset, overrides, "SAC")
