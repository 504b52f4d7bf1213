"""Where a DAgger run's time goes: its iteration taken apart, each part jitted and timed alone.

    python benchmarks/dagger_profile.py --preset vision [--set updates_per_chunk=48 ...]

Builds the env, the teacher, the policy and the state as `train.py --phase dagger` does, fills
the dataset with a few iterations, then times (median of `--repeats` calls, after a warm-up):
- the whole iteration as the preset runs it (COLLECT `chunk_steps` steps, UPDATE
  `updates_per_chunk` Adam steps), and the same iteration with one update: their difference
  is the UPDATE inside the loop, the rest the COLLECT;
- each part alone, outside the loops (a call's own overhead in it): one COLLECT step's env step
  (physics, then the image of every camera), its physics (`env.advance`), its images
  (`env.observe`), the teacher (the batched IK expert) and the student's forward pass over all
  worlds; one UPDATE step's rows drawn, the policy's forward pass and its forward and backward
  pass (the loss's gradient) at the preset's batch.
It prints a table with milliseconds per call, per iteration (times its count in an iteration)
and the share of the iteration, and the run's estimate at the preset's episode budget; `--out
FILE` writes the rows as JSON. Nothing else should run beside it (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.common import device_header, parse_overrides, teacher_factory
from bricklax import config
from bricklax.learn import dagger, networks
from bricklax.learn.dagger.losses import bc_loss
from bricklax.learn.dagger.train import build
from bricklax.learn.dagger.update import init_state, make_iteration
from bricklax.sim.batch import step_batch


def timed(fn, *args, repeats: int) -> float:
    """Median wall-clock seconds of `fn(*args)` (already compiled), outputs waited for."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def profile(cfg, repeats: int, fill: int, log=print) -> dict:
    """The timings of `cfg`'s iteration and of its parts (see the module docstring)."""
    env, module, tx, teacher = build(cfg, teacher_factory)
    ts = init_state(env, cfg, module, tx)
    iteration = make_iteration(env, teacher, cfg, module, tx)
    beta, scale = jnp.float32(1.0), jnp.float32(1.0)
    t0 = time.perf_counter()
    ts, _, _ = jax.block_until_ready(iteration(ts, beta, scale))
    log(f"compiled and ran the iteration once in {time.perf_counter() - t0:.1f} s")
    for _ in range(fill - 1):  # rows in the dataset, and worlds in mid-episode
        ts, _, _ = iteration(ts, beta, scale)
    ts = jax.block_until_ready(ts)

    state, obs = ts.env_state, ts.env_state.obs
    action = jnp.clip(teacher(state), -1.0, 1.0)
    rows = ts.data.sample(jax.random.key(1), cfg.batch_size)
    batch_obs = {"image": rows.image, "state": rows.state}

    one_update = dataclasses.replace(cfg, updates_per_chunk=1)
    whole = timed(jax.jit(iteration), ts, jnp.float32(0.0), scale, repeats=repeats)
    short = timed(jax.jit(make_iteration(env, teacher, one_update, module, tx)), ts,
                  jnp.float32(0.0), scale, repeats=repeats)
    # inside the iteration: its UPDATE from the difference of the two, its COLLECT the rest
    update_s = (whole - short) / max(cfg.updates_per_chunk - 1, 1)
    collect_s = short - update_s
    loop_rows = [
        {"part": "iteration (COLLECT + UPDATE)", "ms_per_call": 1e3 * whole, "per_iteration": 1},
        {"part": f"COLLECT: {cfg.chunk_steps} steps of {cfg.n_worlds} worlds",
         "ms_per_call": 1e3 * collect_s, "per_iteration": 1},
        {"part": f"UPDATE: one Adam step of {cfg.batch_size} rows",
         "ms_per_call": 1e3 * update_s, "per_iteration": cfg.updates_per_chunk},
    ]
    parts = {  # each alone, outside the iteration's loops (a call's own overhead included)
        "collect: env step (physics + images)": (
            jax.jit(lambda s, a: step_batch(env, s, a)), (state, action), cfg.chunk_steps),
        "collect: physics (env.advance)": (
            jax.jit(lambda s, a: jax.vmap(env.advance)(s, a)), (state, action), cfg.chunk_steps),
        "collect: images (env.observe)": (
            jax.jit(lambda d, i: jax.vmap(env.observe)(d, i)),
            (state.pipeline_state, state.info), cfg.chunk_steps),
        "collect: teacher (IK expert)": (jax.jit(teacher), (state,), cfg.chunk_steps),
        "collect: student forward": (
            jax.jit(lambda p, o: networks.apply_policy(p, o, module)), (ts.params, obs),
            cfg.chunk_steps),
        "update: rows drawn": (
            jax.jit(lambda d, k: d.sample(k, cfg.batch_size)), (ts.data, jax.random.key(2)),
            cfg.updates_per_chunk),
        "update: forward": (
            jax.jit(lambda p, o: networks.apply_policy(p, o, module)), (ts.params, batch_obs),
            cfg.updates_per_chunk),
        "update: forward + backward": (
            jax.jit(jax.value_and_grad(lambda p, o, lab: bc_loss(p, module, o, lab))),
            (ts.params, batch_obs, rows.label), cfg.updates_per_chunk),
    }
    part_rows = [{"part": name, "ms_per_call": 1e3 * timed(fn, *args, repeats=repeats),
                  "per_iteration": n} for name, (fn, args, n) in parts.items()]
    rows = loop_rows + part_rows
    for r in rows:
        r["ms_per_iteration"] = r["ms_per_call"] * r["per_iteration"]
        r["share"] = r["ms_per_iteration"] / (1e3 * whole)
        log(json.dumps(r))
    steps_per_episode = 40  # a placement's control steps, as the training runs log them
    episodes_per_iteration = cfg.n_worlds * cfg.chunk_steps / steps_per_episode
    iterations = (cfg.bc_episodes + cfg.dagger_episodes) / episodes_per_iteration
    return {"rows": rows, "in_loop": len(loop_rows), "iteration_s": whole,
            "iterations_estimate": iterations, "run_estimate_s": whole * iterations}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="vision")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="DaggerConfig overrides, e.g. --set updates_per_chunk=48")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--fill", type=int, default=4, help="iterations run before the timing")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    cfg = dagger.config_from_args(args.preset, parse_overrides(args.set))
    header = (f"{device_header()}, {os.cpu_count()} cores, preset {args.preset}: "
              f"{config.describe(cfg)}")
    print(header, flush=True)
    result = profile(cfg, args.repeats, args.fill)
    print("\n| part | ms per call | calls per iteration | ms per iteration | share |\n"
          "|---|---:|---:|---:|---:|")
    for i, r in enumerate(result["rows"]):
        if i == result["in_loop"]:
            print("| *each part alone, outside the loops:* | | | | |")
        print(f"| {r['part']} | {r['ms_per_call']:.1f} | {r['per_iteration']} | "
              f"{r['ms_per_iteration']:.0f} | {100 * r['share']:.0f}% |")
    print(f"\niteration {result['iteration_s']:.2f} s; about {result['iterations_estimate']:.0f} "
          f"iterations at 40 steps an episode: {result['run_estimate_s'] / 60:.1f} min")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"header": header, **result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
