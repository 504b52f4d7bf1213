"""The outer training loop both phases run (`run`), and the console and metrics text it writes.

A learner (learn/dagger/train.py, learn/sac/train.py) builds its env, its state and its jitted
iteration `(state, *inputs) -> (state, EpisodeStats, *outputs)`, and hands them over with a
`Phase`: what its iteration takes, what its metrics row and log line add, when it diverged,
and which policy it saves. The loop then resumes from the latest checkpoint, writes the
phase's config.json entry and metrics csv, compiles the iteration ahead of time, and runs it
until the phase's episode target: per iteration one metrics row, one log line with the ETA, a
stop on divergence, a checkpoint every `checkpoint_every_s`, `stop_after` and the stop request;
at the end the final checkpoint, the policy and the learning curve.

In a run of several processes (bricklax/distributed.py) every process runs the loop and saves
its part of each checkpoint into the one directory all of them reach; process 0 alone writes
config.json, the metrics csv, the learning curve and the log lines (the policy, replicated, is
written by orbax's primary process, process 0).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax

from bricklax import checkpoint, distributed, runtime
from bricklax.learn import rundir
from bricklax.learn.spec import PolicySpec
from bricklax.learn.train_config import TrainConfig
from bricklax.sim import rollout

EPISODE_RATES = ("mean_return", "success_rate", "strict_success_rate", "collision_rate",
                 "timeout_rate")


def _same(state):
    return state


def _no_milestone(before: float, after: float) -> None:
    return None


def _quiet(line: str) -> None:
    return None


@dataclasses.dataclass(frozen=True)
class Phase:
    """What one learner hands the loop besides its state and its jitted iteration."""

    name: str  # "dagger" or "sac": the log prefix, config.json entry, file and folder names
    title: str  # "DAgger" or "SAC", in messages
    cfg: TrainConfig
    target: int  # the episodes after which the phase ends (at the end of an iteration)
    fields: tuple[str, ...]  # the metrics csv's columns
    engine: str  # the env's engine name (the compile announcement says what it costs)
    compile_minutes: str  # the iteration's compile time on a CPU, as the announcement says it
    # the iteration's arguments after the state, given the episodes done before it
    inputs: Callable[[float], tuple]
    # (state, outputs, rates, episodes before, seconds) -> the phase's own metrics columns
    # (the loop adds the rates, episodes, iteration, env_steps_per_s and wall_s)
    row: Callable[[Any, list, dict, float, float], dict]
    line: Callable[[dict], str]  # the log line's middle: after "it N", before the throughput
    diverged: Callable[[dict], str | None]  # the error to stop on, given the row; None: go on
    policy: Callable[[Any], Any]  # the final state's policy params, on the host
    spec: PolicySpec  # the policy's contract, saved with it (save_policy)
    policy_meta: Mapping[str, Any]  # the phase's own metadata saved beside the spec
    plot: Callable[[list, Path], None]  # (metrics rows, png path): the learning curve
    config_extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    # (episodes before the last iteration, after it) -> a line to log when it crossed a stage
    milestone: Callable[[float, float], str | None] = _no_milestone
    # the state as checkpoints hold it, and back (a layout any device count restores)
    to_disk: Callable[[Any], Any] = _same
    from_disk: Callable[[Any], Any] = _same


def open_checkpoints(run_dir: Path, phase: str, title: str, command: str,
                     resume: bool) -> checkpoint.Checkpointer:
    """The checkpoints of `phase` in `run_dir` (created), checked before anything is built:
    with `resume`, a one-line error naming `command` (the run that makes one) when it holds
    none."""
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = checkpoint.Checkpointer(run_dir / rundir.checkpoint_dir(phase),
                                   hint=f"nothing to resume: run `{command}`")
    if resume and ckpt.latest_step() is None:
        raise checkpoint.CheckpointError(
            f"no {title} checkpoint in {ckpt.directory} to resume: run `{command}` first"
        )
    return ckpt


def run(phase: Phase, ckpt: checkpoint.Checkpointer, state, iteration, run_dir: Path,
        resume: bool, log: Callable[[str], None], stop_after: int | None,
        on_row: Callable[[dict], None] | None, stop: Callable[[], bool] | None) -> dict:
    """Run `iteration` from `state` (or from the latest checkpoint, with `resume`) until
    `phase.target` episodes; returns {"iterations", "episodes", "state", "wall_s",
    "session_s", "stopped"} and closes `ckpt`.

    `stop_after=N` returns after iteration N without the final save, as a kill would (tests).
    `on_row(row)` sees every metrics row (TensorBoard). When `stop()` turns true (Ctrl-C in
    train.py) the run saves a checkpoint after the current iteration and returns with
    `stopped` set. `wall_s` counts every session of a resumed run (each checkpoint keeps the
    elapsed time), `session_s` this one."""
    cfg, prefix = phase.cfg, f"[{phase.name}]"
    main = distributed.is_main()
    if not main:  # process 0 alone writes the run's files and log lines
        log, on_row = _quiet, None
    it, episodes, wall_before = 0, 0.0, 0.0
    if resume:
        state, meta = rundir.restore_state(ckpt, phase.to_disk(state))
        state = phase.from_disk(state)
        it, episodes = int(meta["iteration"]), float(meta["episodes"])
        wall_before = float(meta.get("wall_s", 0.0))
        log(f"{prefix} resumed from iteration {it} ({episodes:.0f} episodes, "
            f"{runtime.format_duration(wall_before)} of training before)")
    if main:
        rundir.write_config(run_dir, phase.name, cfg, **phase.config_extra)
    metrics = rundir.MetricsLog(run_dir / rundir.METRICS_FILES[phase.name] if main else None,
                                it if resume else None, phase.fields)

    t_session = time.perf_counter()
    t_start = t_session - wall_before
    iteration = runtime.compile_timed(
        iteration, (state, *phase.inputs(episodes)), f"the {phase.title} iteration",
        phase.compile_minutes, log, prefix, phase.engine,
    )
    # the first iteration's gradient all-reduce is the run's first gloo collective: every
    # process is there within its 30 s only if none is still compiling
    distributed.wait_for_all(f"{phase.name}: compiled")

    def save():
        rundir.save_state(ckpt, phase.to_disk(state), it, episodes, cfg,
                          time.perf_counter() - t_start)

    t_loop, episodes_at_loop, it_at_loop = time.perf_counter(), episodes, it
    last_ckpt = time.perf_counter()
    before = episodes
    stopped = False
    while episodes < phase.target or it == 0:
        if (note := phase.milestone(before, episodes)) is not None:
            log(f"{prefix} {note}")
        before = episodes
        t0 = time.perf_counter()
        state, stats, *outputs = iteration(state, *phase.inputs(episodes))
        outputs = jax.block_until_ready(outputs)
        dt = time.perf_counter() - t0
        it += 1
        rates = episode_rates(stats)
        episodes += rates["episodes"]
        row = {
            **rates, **phase.row(state, outputs, rates, before, dt), "episodes": episodes,
            "iteration": it, "env_steps_per_s": cfg.n_worlds * cfg.chunk_steps / dt,
            "wall_s": time.perf_counter() - t_start,
        }
        metrics.append(row)
        if on_row is not None:
            on_row(row)
        eta = runtime.training_eta(
            episodes - episodes_at_loop, phase.target - episodes_at_loop,
            time.perf_counter() - t_loop, (it - it_at_loop) * cfg.chunk_steps, cfg.n_worlds,
            cfg.env.max_steps,
        )
        log(f"{prefix} it {it:4d} {phase.line(row)} | {row['env_steps_per_s']:,.0f} env steps/s"
            f" | {eta}")
        if (error := phase.diverged(row)) is not None:
            raise FloatingPointError(error)
        if time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            save()
            last_ckpt = time.perf_counter()
        if stop_after is not None and it >= stop_after:
            break
        if stop is not None and stop():
            save()
            stopped = True
            log(f"{prefix} stopped after iteration {it} ({episodes:.0f} episodes) as asked; "
                "the checkpoint is saved")
            break
    else:  # the schedule ran to its end: final checkpoint, policy and curve
        note = target_note(phase.title, episodes, phase.target, cfg.n_worlds, cfg.chunk_steps)
        log(f"{prefix} {note}")
        save()
        rundir.save_policy(run_dir, phase.name, phase.policy(state), phase.spec,
                           **phase.policy_meta)
        if main:
            phase.plot(metrics.rows, run_dir / rundir.CURVE_FILES[phase.name])
    ckpt.close()
    now = time.perf_counter()
    return {"iterations": it, "episodes": episodes, "state": state, "wall_s": now - t_start,
            "session_s": now - t_session, "stopped": stopped}


# ----- what the rows and the console say -------------------------------------------------------


def episode_rates(stats: rollout.EpisodeStats) -> dict[str, float]:
    """`stats.rates()`, with the per-episode rates NaN when no episode ended in the iteration:
    nothing was measured, which a 0 would hide (the csv leaves those cells empty and the
    learning curves skip them)."""
    rates = stats.rates()
    if rates["episodes"] == 0:
        rates.update(dict.fromkeys(EPISODE_RATES, math.nan))
    return rates


def fmt(value, spec: str, width: int = 0) -> str:
    """`value` formatted with `spec`, or "-" (right-aligned to `width`) where it is NaN."""
    if isinstance(value, float) and math.isnan(value):
        return "-".rjust(width)
    return format(value, spec)


def rates_text(row: dict) -> str:
    """The log line's episode outcomes: return, success and strict success ("-": none ended)."""
    return (f"return {fmt(row['mean_return'], '7.3f', 7)} | success "
            f"{fmt(row['success_rate'], '.2f', 4)} strict "
            f"{fmt(row['strict_success_rate'], '.2f', 4)}")


def target_note(what: str, reached: float, target: int, n_worlds: int, chunk_steps: int) -> str:
    """What the log says when a phase passes its episode target: iterations are whole
    (`chunk_steps` steps of all `n_worlds` worlds), so the last one may end a few more."""
    extra = reached - target
    if extra <= 0:
        return f"{what} reached its {target} episodes"
    return (
        f"{what} reached {reached:.0f} episodes, {extra:.0f} past its target of {target}: a phase "
        f"stops at the end of the iteration that reaches it ({chunk_steps} steps of {n_worlds} "
        "worlds, whose episodes end together)"
    )
