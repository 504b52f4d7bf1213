"""Time the DAgger phase end to end and measure the student on training and unseen designs.

    python benchmarks/dagger_pipeline.py --preset gpu --run-dir runs/bench_dagger

Trains with `train.py`'s code path (the batched expert as teacher), then rolls the trained
policy out on the training pool and on `--unseen` held-out designs (designs.unseen_split), every
world once per brick draw, and prints success rates with episode counts, wall-clock times and
samples/s. Until eval.py exists this is the DAgger number in benchmarks/RESULTS.md.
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

from bricklax import dagger, designs, networks
from bricklax import env as E


def teacher_factory(env):
    from bricklax.expert import expert_action

    one = lambda d, i: expert_action(env, d, i)  # noqa: E731
    return lambda state: jax.vmap(one)(state.pipeline_state, state.info)


def evaluate(cfg, params, pool, n_worlds, seed):
    """One episode per world (no auto-reset), design and brick drawn from `pool`."""
    env = E.BrickEnv(pool, dataclasses.replace(cfg.env_config(), auto_reset=False))
    module = networks.PolicyNetwork()

    @jax.jit
    def run(key):
        state = E.reset_batch(env, key, n_worlds)

        def body(carry, _):
            state, finished, acc = carry
            state = E.step_batch(env, state, networks.apply_policy(params, state.obs, module))
            first = (state.done > 0) & ~finished
            m = state.metrics
            acc = {k: acc[k] + jnp.sum(jnp.where(first, m[k], 0.0)) for k in acc}
            return (state, finished | first, acc), None

        acc = {k: jnp.zeros(()) for k in ("success", "strict_success", "collision", "timeout")}
        (_, finished, acc), _ = jax.lax.scan(
            body, (state, jnp.zeros(n_worlds, bool), acc), None, length=cfg.max_steps + 1
        )
        return finished.sum(), acc

    n, acc = run(jax.random.PRNGKey(seed))
    n = int(n)
    return {"episodes": n, **{f"{k}_rate": float(v) / max(n, 1) for k, v in acc.items()}}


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
    types = {f.name: f.type for f in dataclasses.fields(dagger.DaggerConfig)}
    overrides = {}
    for item in args.set:
        k, _, v = item.partition("=")
        overrides[k] = {"int": int, "float": float}.get(types.get(k, "int"), int)(v)
    cfg = dagger.config_from_args(args.preset, overrides)
    dev = jax.devices()[0]
    print(f"device {dev.device_kind}, jax {jax.__version__}, config {dagger.describe(cfg)}",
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
        "train_pool": evaluate(cfg, out["params"], train_pool, args.eval_worlds, 1),
        "unseen": evaluate(cfg, out["params"], unseen, args.eval_worlds, 2),
    }
    res["eval_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res, indent=1))
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
