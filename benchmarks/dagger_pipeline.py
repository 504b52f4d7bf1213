"""Time the DAgger phase end to end and measure the student on training and unseen designs.

    python benchmarks/dagger_pipeline.py --preset gpu --run-dir runs/bench_dagger

Trains with `train.py`'s code path (the batched expert as teacher), then rolls the trained
policy out on the training pool and on `--unseen` held-out designs (designs.unseen_split), every
world once per brick draw, and prints success rates with episode counts, wall-clock times and
samples/s (`eval.py` gives the full report of a saved policy).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bricklax import config
from bricklax.learn import dagger, networks
from bricklax.sim import designs
from bricklax.sim import env as E


def teacher_factory(env, expert_config=None):
    """The batched expert as DAgger's teacher (ExpertConfig defaults unless given)."""
    from bricklax.expert import ExpertConfig, make_expert_policy

    return make_expert_policy(env, expert_config or ExpertConfig())


def expert_config(overrides: dict):
    """An ExpertConfig with these fields replaced; unknown names are a ValueError."""
    from bricklax.expert import ExpertConfig

    known = {f.name for f in dataclasses.fields(ExpertConfig)}
    if unknown := sorted(set(overrides) - known):
        raise ValueError(f"unknown ExpertConfig setting(s) {unknown}")
    return ExpertConfig(**overrides)


def make_evaluator(cfg, pool, n_worlds: int, seed: int):
    """params -> rates of one deterministic episode per world on `pool` (one compile for any
    params of this shape): success, strict success, collision, timeout, mean return, and what
    the failures looked like: for time-outs the final position / angle error, the brick's
    speed and the share that sat inside the paper's tolerance (kept from success only by not
    coming to rest); for collisions the mean step at which they happened."""
    env = E.BrickEnv(pool, dataclasses.replace(cfg.env, auto_reset=False))
    module = networks.PolicyNetwork()
    names = ("success", "strict_success", "collision", "timeout")
    brick_speed = jax.vmap(lambda d: jnp.linalg.norm(env.held_brick_velocity(d)[0]))

    @jax.jit
    def run(params):
        state = E.reset_batch(env, jax.random.PRNGKey(seed), n_worlds)

        def body(carry, _):
            state, finished, ret, acc, last = carry
            state = E.step_batch(env, state, networks.apply_policy(params, state.obs, module))
            live = ~finished
            ret = ret + jnp.where(live, state.reward, 0.0)
            first = (state.done > 0) & live
            acc = {k: acc[k] + jnp.sum(jnp.where(first, state.metrics[k], 0.0)) for k in acc}
            speed = brick_speed(state.pipeline_state)
            now = {"pos": state.metrics["position_error"],
                   "ang": state.metrics["angle_error_deg"], "speed": speed,
                   "steps": state.metrics["episode_steps"],
                   "timeout": state.metrics["timeout"], "collision": state.metrics["collision"]}
            last = {k: jnp.where(first, now[k], last[k]) for k in last}
            return (state, finished | first, ret, acc, last), None

        zeros = jnp.zeros(n_worlds)
        init = (state, jnp.zeros(n_worlds, bool), zeros, {k: jnp.zeros(()) for k in names},
                {k: zeros for k in ("pos", "ang", "speed", "steps", "timeout", "collision")})
        (_, finished, ret, acc, last), _ = jax.lax.scan(body, init, None, length=cfg.env.max_steps)
        return finished.sum(), ret.mean(), acc, last

    def evaluate(params) -> dict:
        n, ret, acc, last = run(params)
        n = max(int(n), 1)
        out = {
            "episodes": int(n),
            "mean_return": float(ret),
            **{f"{k}_rate": float(v) / n for k, v in acc.items()},
        }
        return {**out, **failure_summary(last)}

    return evaluate


def failure_summary(last) -> dict:
    """Medians over the time-outs, and the mean collision step, of the terminal readings."""
    last = {k: np.asarray(v) for k, v in last.items()}
    out = {}
    timeouts = last["timeout"] > 0
    if timeouts.any():
        t = {k: v[timeouts] for k, v in last.items()}
        out["timeout_pos_err_m"] = float(np.median(t["pos"]))
        out["timeout_ang_err_deg"] = float(np.median(t["ang"]))
        out["timeout_speed_m_s"] = float(np.median(t["speed"]))
        out["timeout_in_tolerance"] = float(np.mean((t["pos"] < 0.15) & (t["ang"] < 7.0)))
    collisions = last["collision"] > 0
    if collisions.any():
        out["collision_mean_step"] = float(last["steps"][collisions].mean())
    return out


def parse_overrides(pairs) -> dict:
    """KEY=VALUE config overrides: VALUE read as JSON (numbers, true/false), else a string."""
    out = {}
    for pair in pairs or ():
        key, _, value = pair.partition("=")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="gpu")
    p.add_argument("--run-dir", type=Path, default=Path("runs/bench_dagger"))
    p.add_argument("--unseen", type=int, default=200)
    p.add_argument("--eval-worlds", type=int, default=2048)
    p.add_argument("--out", type=Path)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="DaggerConfig overrides, e.g. --set updates_per_chunk=1024")
    args = p.parse_args(argv)
    overrides = parse_overrides(args.set)
    cfg = dagger.config_from_args(args.preset, overrides)
    dev = jax.devices()[0]
    print(f"device {dev.device_kind}, jax {jax.__version__}, config {config.describe(cfg)}",
          flush=True)
    t0 = time.perf_counter()
    out = dagger.train(cfg, teacher_factory, args.run_dir, log=lambda s: print(s, flush=True))
    train_s = time.perf_counter() - t0
    train_pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    unseen = designs.unseen_split(args.unseen, seed=cfg.seed,
                                  n_train_per_template=cfg.designs_per_template).designs
    t0 = time.perf_counter()
    res = {
        "device": dev.device_kind, "train_s": round(train_s, 1),
        "iterations": out["iterations"], "episodes": out["episodes"],
        "train_pool": make_evaluator(cfg, train_pool, args.eval_worlds, 1)(out["params"]),
        "unseen": make_evaluator(cfg, unseen, args.eval_worlds, 2)(out["params"]),
    }
    res["eval_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res, indent=1))
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
