"""DAgger over thousands of parallel walls: behaviour cloning, then expert-relabelled rollouts.

Phase 1 (behaviour cloning): the expert drives every world (beta = 1) until `bc_episodes`
episodes have ended, in total across worlds; every visited observation is stored with the
expert's action. Phase 2 (DAgger): the student drives (beta decays linearly from `beta_start`
to 0 over the phase; the paper's schedule, pure student, is `beta_start = 0`), the expert
labels every visited state, and the data are aggregated, until `dagger_episodes` more
episodes have ended. A phase ends at the first chunk boundary where its count is reached.

One jitted `iteration` = COLLECT `chunk_steps` control steps of all worlds into the on-device
dataset (images as uint8), then UPDATE `updates_per_chunk` minibatch Adam steps of the MSE
between the policy's joint step and the expert's (`bc_loss`). The Python loop around it only
logs, writes metrics.csv and checkpoints.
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

from bricklax import checkpoint, config, run, runtime
from bricklax.learn import augment, curves, networks, parallel, replay
from bricklax.sim import designs, rollout
from bricklax.sim import env as E

Teacher = Callable[[object], jax.Array]  # batched State -> expert actions (n_worlds, 6)

METRIC_FIELDS = (
    "episodes", "phase", "beta", "mean_return", "success_rate", "strict_success_rate",
    "collision_rate", "timeout_rate", "loss", "dataset_size", "nonfinite", "iteration",
    "env_steps_per_s", "wall_s",
)


@dataclasses.dataclass(frozen=True)
class DaggerConfig:
    """Everything a DAgger run depends on, its env included; validated on construction."""

    # the training env (evaluation keeps the env's default physics: 8 x 5 ms Euler, physics
    # wall contacts); "analytic", "kinematic" wall contacts are cheaper
    env: E.EnvConfig = dataclasses.field(default_factory=run.train_env)
    n_worlds: int = 8
    bc_episodes: int = 1000
    dagger_episodes: int = 700
    beta_start: float = 0.0
    chunk_steps: int = 25
    updates_per_chunk: int = 64
    batch_size: int = 128
    learning_rate: float = 3e-4
    # the learning rate decays with the episodes done, on a cosine, from `learning_rate` to
    # this fraction of it at the end of the schedule (1: constant)
    lr_final_fraction: float = 1.0
    dataset_capacity: int = 65_536
    designs_per_template: int = 100
    seed: int = 0
    checkpoint_every_s: float = 180.0
    # DART-style noise on the teacher's executed steps (`demo_action`): std as a fraction of
    # networks.ACTION_STEP, only where the teacher moves at full speed; 0 = clean demonstrations
    demo_noise: float = 0.0
    # pixels of random shift applied to each training image (augment.random_shift); 0 = none
    augment_shift: int = 0
    # the tool features (the tcp's pose and error from forward kinematics) in the policy's
    # input; False leaves them out (the ablation); saved with the policy, which eval reads
    tool_features: bool = True

    def __post_init__(self):
        positive = ("n_worlds", "chunk_steps", "updates_per_chunk", "batch_size",
                    "dataset_capacity", "designs_per_template")
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"dagger.{name} = {getattr(self, name)} must be at least 1")
        run.check_train_env(self.env, "dagger")
        if self.bc_episodes < 0 or self.dagger_episodes < 0:
            raise ValueError("dagger.bc_episodes and dagger.dagger_episodes must be >= 0")
        if not 0.0 <= self.beta_start <= 1.0:
            raise ValueError(f"dagger.beta_start = {self.beta_start} is outside [0, 1]")
        if not 0 <= self.augment_shift <= self.image_size // 4:
            raise ValueError(
                f"dagger.augment_shift = {self.augment_shift} must be in [0, image_size / 4]"
            )
        if not 0.0 <= self.demo_noise <= 2.0:
            raise ValueError(f"dagger.demo_noise = {self.demo_noise} is outside [0, 2]")
        if self.learning_rate <= 0:
            raise ValueError(f"dagger.learning_rate = {self.learning_rate} must be positive")
        if not 0.0 < self.lr_final_fraction <= 1.0:
            raise ValueError(
                f"dagger.lr_final_fraction = {self.lr_final_fraction} is outside (0, 1]"
            )
        if self.dataset_capacity < self.n_worlds:
            raise ValueError("dagger.dataset_capacity must hold at least one step of all worlds")

    @property
    def image_size(self) -> int:
        """The side of the env's square images (the policy's input)."""
        return self.env.image_height

    @property
    def capacity(self) -> int:
        """Dataset rows, rounded down to whole steps of all worlds (the ring's unit)."""
        return (self.dataset_capacity // self.n_worlds) * self.n_worlds


PRESETS = {
    # a smoke run: every piece once in a few minutes, not a trained policy (tests, CI)
    "smoke": DaggerConfig(env=run.train_env(24), n_worlds=8, bc_episodes=24,
                          dagger_episodes=16, chunk_steps=20, updates_per_chunk=64,
                          batch_size=64, dataset_capacity=4096, demo_noise=0.5),
    # a trained policy on a 2-core CPU in under 30 minutes (the native engine; the gradient
    # steps take most of the time): the paper's 1000 behaviour-cloning episodes, 1500 DAgger
    # episodes over 64 worlds, about 14,500 updates, the strict end rule and a constant
    # learning rate (at this budget the cosine decay to a tenth placed fewer bricks within
    # 10 mm / 2 deg: benchmarks/RESULTS.md, the CPU lever table)
    "cpu": DaggerConfig(env=run.train_env(24, wall_contacts="kinematic"), n_worlds=64,
                        bc_episodes=1000, dagger_episodes=1500, chunk_steps=10,
                        updates_per_chunk=96, batch_size=256, dataset_capacity=65_536,
                        demo_noise=0.5),
    # the paper's 1000 + 700 episodes and its end rule, over 1,024 worlds on one GPU (10-step
    # chunks with 2,000 updates each: with this many worlds the episode budget is few env
    # steps, and the gradient steps between them decide; benchmarks/RESULTS.md)
    "paper": DaggerConfig(env=run.train_env(64, wall_contacts="kinematic", success="paper"),
                          n_worlds=1024, bc_episodes=1000, dagger_episodes=700,
                          chunk_steps=10, updates_per_chunk=2000, batch_size=512,
                          dataset_capacity=131_072, demo_noise=0.5),
    # placement to the millimetre: the strict end rule, more episodes and data, and the
    # learning rate decayed to a tenth for the fine regression at the end
    "gpu": DaggerConfig(env=run.train_env(64, wall_contacts="kinematic", success="strict"),
                        n_worlds=2048, bc_episodes=2000, dagger_episodes=4000,
                        chunk_steps=10, updates_per_chunk=1500, batch_size=512,
                        dataset_capacity=262_144, demo_noise=0.5, lr_final_fraction=0.1),
}


class Rows(NamedTuple):
    """One world's dataset entry; in the ring (`Dataset`) each field is (T, N, ...)."""

    image: jax.Array  # (H, W, 4) uint8
    state: jax.Array  # (17,) float32
    label: jax.Array  # (6,) float32: the expert's action


Dataset = replay.Ring  # of Rows: observations and expert labels, time-major on the device


class DaggerState(NamedTuple):
    params: dict
    opt_state: optax.OptState
    env_state: object
    episode_return: jax.Array
    data: Dataset
    key: jax.Array


def empty_dataset(cfg: DaggerConfig) -> Dataset:
    s, f32 = cfg.image_size, jnp.float32
    spec = Rows(
        image=jax.ShapeDtypeStruct((s, s, 4), jnp.uint8),
        state=jax.ShapeDtypeStruct((E.STATE_SIZE,), f32),
        label=jax.ShapeDtypeStruct((E.ACTION_SIZE,), f32),
    )
    return replay.Ring.zeros(cfg.capacity // cfg.n_worlds, cfg.n_worlds, spec)


def dataset_add(data: Dataset, obs, label, keep) -> Dataset:
    """Write one step of all worlds at `ptr`. Rows with keep == False (a non-finite state or
    label) are written as zeros, i.e. "stand still at the normalized joint centre", never as
    NaNs; the rollout counts and resets such worlds, so they are rare by construction."""
    return data.add(Rows(
        image=jnp.where(keep[:, None, None, None], obs["image"], 0),
        state=jnp.where(keep[:, None], jnp.nan_to_num(obs["state"]), 0.0),
        label=jnp.where(keep[:, None], jnp.nan_to_num(label), 0.0),
    ))


def bc_loss(params, module, obs, label):
    """Mean squared error between the policy's joint step and the expert's, both as unit
    steps in [-1, 1] (`networks.action_to_unit`: the expert's action seen from the current
    joints), so that the loss weighs what the env will execute."""
    pred = networks.apply_policy(params, obs, module, unit=True)
    target = networks.action_to_unit(obs["state"], label)
    return jnp.mean(jnp.sum((pred - target) ** 2, axis=-1))


FULL_SPEED_UNIT = 0.9  # a label with a joint's |unit| above this moves at (nearly) rated speed


def demo_action(state, label, key, noise: float):
    """The teacher's action as executed in a demonstration: `label` (..., 6) plus Gaussian
    joint noise of std `noise` x ACTION_STEP where the label moves at full speed (any joint's
    unit step above FULL_SPEED_UNIT), `label` itself elsewhere. The dataset keeps the clean
    label: the noise only widens the states demonstrated around the expert's path (DART, Laskey
    et al. 2017), while its slow, precise end (alignment, descent, rest) stays clean."""
    if noise <= 0.0:
        return label
    fast = jnp.max(jnp.abs(networks.action_to_unit(state, label)), axis=-1) > FULL_SPEED_UNIT
    eps = jax.random.normal(key, label.shape) * noise * jnp.asarray(networks.ACTION_STEP)
    return jnp.where(fast[..., None], jnp.clip(label + eps, -1.0, 1.0), label)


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
        data = dataset_add(ts.data, state.obs, label, keep)
        state = E.step_batch(env, state, action)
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
    image_shape = (cfg.image_size, cfg.image_size, 4)
    return networks.init_policy(_init_keys(cfg)[0], image_shape, module=module)


def init_state(env: E.BrickEnv, cfg: DaggerConfig, module, tx) -> DaggerState:
    _, k_env, key = _init_keys(cfg)
    params = init_params(cfg, module)
    env_state = jax.jit(lambda k: E.reset_batch(env, k, cfg.n_worlds))(k_env)
    return DaggerState(
        params=params,
        opt_state=tx.init(params),
        env_state=env_state,
        episode_return=jnp.zeros((cfg.n_worlds,), jnp.float32),
        data=empty_dataset(cfg),
        key=key,
    )


def beta_schedule(cfg: DaggerConfig, episodes_done: float) -> tuple[int, float]:
    """(phase, beta) after `episodes_done` episodes: expert in phase 1, decaying mix in 2."""
    if episodes_done < cfg.bc_episodes:
        return 1, 1.0
    frac = (episodes_done - cfg.bc_episodes) / max(cfg.dagger_episodes, 1)
    return 2, cfg.beta_start * max(0.0, 1.0 - frac)


def learning_rate_scale(cfg: DaggerConfig, episodes_done: float) -> float:
    """The learning rate's factor after `episodes_done` episodes: a cosine from 1 to
    `lr_final_fraction` over the whole schedule."""
    total = max(cfg.bc_episodes + cfg.dagger_episodes, 1)
    frac = min(max(episodes_done / total, 0.0), 1.0)
    return cfg.lr_final_fraction + (1.0 - cfg.lr_final_fraction) * 0.5 * (1 + np.cos(np.pi * frac))


def policy_fn(params, module):
    """The trained policy as a rollout policy (deterministic)."""
    return lambda key, state: networks.apply_policy(params, state.obs, module)


def train(cfg: DaggerConfig, teacher_factory, run_dir: Path, resume: bool = False,
          log: Callable[[str], None] = print, pool=None, stop_after: int | None = None,
          devices: int | None = None, on_row: Callable[[dict], None] | None = None,
          stop: Callable[[], bool] | None = None) -> dict:
    """Run both phases; returns a summary. `teacher_factory(env) -> Teacher`.

    `stop_after=N` returns after iteration N without the final save, as a kill would (tests).
    `devices=N` runs data-parallel over the first N devices (0: all; bricklax.learn.parallel);
    None (the default) is the plain single-device path. `on_row(row)` sees every metrics row
    (TensorBoard). When `stop()` turns true (Ctrl-C in train.py) the run saves a checkpoint
    after the current iteration and returns with `stopped` set; `--resume` continues it. The
    summary's `wall_s` counts every session of a resumed run (the elapsed time is kept in each
    checkpoint's metadata), `session_s` this one only.
    """
    mesh = run.check_devices(cfg.n_worlds, cfg.batch_size, devices)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = checkpoint.Checkpointer(
        run_dir / "checkpoints" / "dagger",
        hint=f"nothing to resume: run `{run.train_command('dagger', run_dir)}`",
    )
    if pool is None:
        pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    env = E.BrickEnv(pool, cfg.env)
    module = networks.PolicyNetwork(tool_features=cfg.tool_features)
    tx = optax.adam(cfg.learning_rate)
    teacher = teacher_factory(env)

    ts = init_state(env, cfg, module, tx)
    to_disk, from_disk = disk_layout(cfg, mesh)
    if mesh is None:
        iteration_fn = make_iteration(env, teacher, cfg, module, tx)
    else:
        ts = place_state(ts, cfg, mesh)
        iteration_fn = make_iteration(
            env, teacher, cfg, module, tx, mesh, parallel.shardings_of(ts)
        )
        log(f"[dagger] data-parallel over {mesh.devices.size} devices: "
            f"{cfg.n_worlds // mesh.devices.size} worlds each")
    it, episodes, wall_before = 0, 0.0, 0.0
    if resume:
        if ckpt.latest_step() is None:
            raise checkpoint.CheckpointError(
                f"no DAgger checkpoint in {ckpt.directory} to resume: run "
                f"`{run.train_command('dagger', run_dir)}` first"
            )
        ts, meta = run.restore_state(ckpt, to_disk(ts))
        ts = from_disk(ts)
        it, episodes = int(meta["iteration"]), float(meta["episodes"])
        wall_before = float(meta.get("wall_s", 0.0))
        log(f"[dagger] resumed from iteration {it} ({episodes:.0f} episodes, "
            f"{runtime.format_duration(wall_before)} of training before)")
    run.write_config(run_dir, "dagger", cfg)
    metrics = run.MetricsLog(run_dir / "metrics.csv", it if resume else None, METRIC_FIELDS)

    total = cfg.bc_episodes + cfg.dagger_episodes
    t_session = time.perf_counter()
    t_start = t_session - wall_before
    iteration_fn = runtime.compile_timed(
        iteration_fn, (ts, jnp.float32(beta_schedule(cfg, episodes)[1]),
                       jnp.float32(learning_rate_scale(cfg, episodes))),
        "the DAgger iteration", "1-2", log, "[dagger]", env.engine_name,
    )
    t_loop, episodes_at_loop, it_at_loop = time.perf_counter(), episodes, it
    last_ckpt = time.perf_counter()
    last_phase = beta_schedule(cfg, episodes)[0]
    stopped = False
    while episodes < total or it == 0:
        phase, beta = beta_schedule(cfg, episodes)
        if phase != last_phase:
            note = run.target_note("behaviour cloning", episodes, cfg.bc_episodes, cfg.n_worlds,
                               cfg.chunk_steps)
            log(f"[dagger] {note}; the student drives from here")
            last_phase = phase
        t0 = time.perf_counter()
        scale = jnp.float32(learning_rate_scale(cfg, episodes))
        ts, stats, loss = iteration_fn(ts, jnp.float32(beta), scale)
        loss = float(loss)
        dt = time.perf_counter() - t0
        it += 1
        rates = run.episode_rates(stats)
        episodes += rates["episodes"]
        row = {
            **rates, "episodes": episodes, "phase": phase, "beta": beta, "loss": loss,
            "dataset_size": int(ts.data.entries), "iteration": it,
            "env_steps_per_s": cfg.n_worlds * cfg.chunk_steps / dt,
            "wall_s": time.perf_counter() - t_start,
        }
        metrics.append(row)
        if on_row is not None:
            on_row(row)
        eta = runtime.training_eta(
            episodes - episodes_at_loop, total - episodes_at_loop, time.perf_counter() - t_loop,
            (it - it_at_loop) * cfg.chunk_steps, cfg.n_worlds, cfg.env.max_steps,
        )
        log(
            f"[dagger] it {it:4d} phase {phase} beta {beta:.2f} | episodes {episodes:6.0f}/{total}"
            f" | loss {loss:.4f} | return {run.fmt(rates['mean_return'], '7.3f', 7)} | success "
            f"{run.fmt(rates['success_rate'], '.2f', 4)} strict "
            f"{run.fmt(rates['strict_success_rate'], '.2f', 4)} | "
            f"{row['env_steps_per_s']:,.0f} env steps/s | {eta}"
        )
        if not np.isfinite(loss):
            raise FloatingPointError(f"DAgger loss is {loss} at iteration {it}: stopping")
        if time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            run.save_state(ckpt, to_disk(ts), it, episodes, cfg, time.perf_counter() - t_start)
            last_ckpt = time.perf_counter()
        if stop_after is not None and it >= stop_after:
            break
        if stop is not None and stop():
            run.save_state(ckpt, to_disk(ts), it, episodes, cfg, time.perf_counter() - t_start)
            stopped = True
            log(f"[dagger] stopped after iteration {it} ({episodes:.0f} episodes) as asked; "
                "the checkpoint is saved")
            break
    else:  # the schedule ran to its end: final checkpoint, policy and curve
        log(f"[dagger] {run.target_note('DAgger', episodes, total, cfg.n_worlds, cfg.chunk_steps)}")
        run.save_state(ckpt, to_disk(ts), it, episodes, cfg, time.perf_counter() - t_start)
        params = ts.params if mesh is None else parallel.to_host(ts.params)
        run.save_policy(run_dir, "dagger", params, cfg.image_size,
                        tool_features=cfg.tool_features)
        plot_learning_curve(metrics.rows, run_dir / "learning_curve.png", "DAgger")
    ckpt.close()
    now = time.perf_counter()
    return {"iterations": it, "episodes": episodes, "params": ts.params,
            "wall_s": now - t_start, "session_s": now - t_session, "target": total,
            "stopped": stopped}


def plot_learning_curve(rows, out: Path, title: str):
    """Reward, success and loss against episodes; the dashed line ends behaviour cloning.
    Iterations in which no episode ended have no reward or success and are left out there."""
    if not rows:
        return
    panels = [(label, *curves.points(rows, key)) for key, label in (
        ("mean_return", "mean episodic reward"), ("success_rate", "success rate (0.15 m / 7 deg)"),
        ("loss", "BC loss (MSE)"),
    )]
    bc_end = [float(r["episodes"]) for r in rows if int(float(r["phase"])) == 1]
    curves.plot_panels(panels, out, f"{title}: phase 1 (expert drives) | phase 2 (student drives)",
                       max(bc_end) if bc_end else None)


def config_from_args(preset: str, overrides: dict) -> DaggerConfig:
    """A preset with the dotted `overrides` (`config.override`) replaced."""
    return config.from_preset(PRESETS, preset, overrides, "DAgger")
