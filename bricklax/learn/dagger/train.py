"""The DAgger run: its schedules (beta, the learning rate), `train()` on the outer loop
(learn/loop.py), the trained policy as a rollout policy and the learning curve."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import optax

from bricklax.learn import curves, loop, networks, parallel, rundir, spec
from bricklax.learn.dagger.config import METRIC_FIELDS, DaggerConfig
from bricklax.learn.dagger.losses import AUX_DIM
from bricklax.learn.dagger.update import disk_layout, init_state, make_iteration, place_state
from bricklax.sim import designs
from bricklax.sim import env as E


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


def policy_spec(cfg: DaggerConfig) -> spec.PolicySpec:
    """The contract of the policy a DAgger run of `cfg` trains: its env's image, cameras,
    uncertainty and render flag, its pool, the tool features, the encoder and the privileged
    head."""
    return spec.of_training(cfg, "dagger", tool_features=cfg.tool_features, encoder=cfg.encoder,
                            aux_dim=AUX_DIM if cfg.aux_weight else 0)


def policy_fn(params, module):
    """The trained policy as a rollout policy (deterministic)."""
    return lambda key, state: networks.apply_policy(params, state.obs, module)


def phase_of(cfg: DaggerConfig, engine: str, mesh) -> loop.Phase:
    """What the outer loop needs of a DAgger run: the schedules' inputs, the row (phase, beta,
    loss, dataset size), the log line, the policy saved and the curve."""
    total = cfg.bc_episodes + cfg.dagger_episodes

    def inputs(episodes):
        return (jnp.float32(beta_schedule(cfg, episodes)[1]),
                jnp.float32(learning_rate_scale(cfg, episodes)))

    def row(ts, outputs, rates, before, dt):
        phase, beta = beta_schedule(cfg, before)
        return {"phase": phase, "beta": beta, "loss": float(outputs[0]),
                "dataset_size": int(ts.data.entries)}

    def line(row):
        return (f"phase {row['phase']} beta {row['beta']:.2f} | episodes "
                f"{row['episodes']:6.0f}/{total} | loss {row['loss']:.4f} | {loop.rates_text(row)}")

    def diverged(row):
        if np.isfinite(row["loss"]):
            return None
        return f"DAgger loss is {row['loss']} at iteration {row['iteration']}: stopping"

    def milestone(before, after):
        if beta_schedule(cfg, before)[0] == beta_schedule(cfg, after)[0]:
            return None
        note = loop.target_note("behaviour cloning", after, cfg.bc_episodes, cfg.n_worlds,
                                cfg.chunk_steps)
        return f"{note}; the student drives from here"

    to_disk, from_disk = disk_layout(cfg, mesh)
    return loop.Phase(
        name="dagger", title="DAgger", cfg=cfg, target=total, fields=METRIC_FIELDS,
        engine=engine, compile_minutes="1-2", inputs=inputs, row=row, line=line,
        diverged=diverged,
        policy=lambda ts: ts.params if mesh is None else parallel.to_host(ts.params),
        spec=policy_spec(cfg), policy_meta={},
        plot=lambda rows, out: plot_learning_curve(rows, out, "DAgger"),
        milestone=milestone, to_disk=to_disk, from_disk=from_disk,
    )


def build(cfg: DaggerConfig, teacher_factory, pool=None):
    """What a DAgger run of `cfg` is made of: (env over `pool`, default the training pool of
    `cfg`'s seed; the policy module of its spec; the optimiser; `teacher_factory(env)`)."""
    if pool is None:
        pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    env = E.BrickEnv(pool, cfg.env)
    return (env, networks.policy_module(policy_spec(cfg)), optax.adam(cfg.learning_rate),
            teacher_factory(env))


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
    mesh = parallel.check_devices(cfg.n_worlds, cfg.batch_size, devices)
    run_dir = Path(run_dir)
    ckpt = loop.open_checkpoints(run_dir, "dagger", "DAgger",
                                 rundir.train_command("dagger", run_dir), resume)
    env, module, tx, teacher = build(cfg, teacher_factory, pool)
    ts = init_state(env, cfg, module, tx)
    if mesh is None:
        iteration_fn = make_iteration(env, teacher, cfg, module, tx)
    else:
        ts = place_state(ts, cfg, mesh)
        iteration_fn = make_iteration(
            env, teacher, cfg, module, tx, mesh, parallel.shardings_of(ts)
        )
        log(f"[dagger] data-parallel over {mesh.devices.size} devices: "
            f"{cfg.n_worlds // mesh.devices.size} worlds each")
    out = loop.run(phase_of(cfg, env.engine_name, mesh), ckpt, ts, iteration_fn, run_dir,
                   resume, log, stop_after, on_row, stop)
    return {"iterations": out["iterations"], "episodes": out["episodes"],
            "params": out["state"].params, "wall_s": out["wall_s"],
            "session_s": out["session_s"], "target": cfg.bc_episodes + cfg.dagger_episodes,
            "stopped": out["stopped"], "spec": policy_spec(cfg)}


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
