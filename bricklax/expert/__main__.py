"""CLI of the expert.

python -m bricklax.expert measure --worlds 32      success on training and unseen designs
python -m bricklax.expert agree --cases 500                      JAX vs mink joint goals
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from bricklax import designs
from bricklax import env as envlib
from bricklax.expert.core import BatchedExpert, ExpertConfig


def measure(env: envlib.BrickEnv, params, bricks, seed: int = 0,
            expert_config: ExpertConfig | None = None):
    """One expert episode per world, world k placing brick bricks[k] of design params[k];
    returns the per-world episode metrics (list of dicts, world order) and the wall time."""
    expert = BatchedExpert(env, expert_config or ExpertConfig())
    step = jax.jit(lambda s, a: envlib.step_batch(env, s, a))
    n = len(bricks)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    states = jax.jit(jax.vmap(env.reset_to))(keys, jnp.asarray(params, jnp.float32),
                                             jnp.asarray(bricks, jnp.int32))
    episodes: list[dict | None] = [None] * n
    start = time.time()
    for _ in range(env.config.max_steps + env.config.settle_steps + 1):
        states = step(states, expert(states))
        done = np.asarray(states.done) > 0
        metrics = {k: np.asarray(v) for k, v in states.metrics.items()}
        for j in np.where(done)[0]:
            if episodes[j] is None:
                episodes[j] = {k: float(v[j]) for k, v in metrics.items()}
        if all(e is not None for e in episodes):
            break
    return episodes, time.time() - start


def episode_cases(pool, n: int, seed: int = 0):
    """n (design params, brick index) pairs: designs cycled through the pool, bricks random."""
    rng = np.random.default_rng(seed)
    params = np.stack([pool[k % len(pool)].params for k in range(n)])
    return params, rng.integers(0, 18, n)


def summarize(episodes) -> str:
    n = len(episodes)
    get = lambda k: np.array([e[k] for e in episodes])  # noqa: E731
    pos = 1e3 * get("position_error")
    return (
        f"{n} episodes: success {get('success').sum():.0f}/{n}, strict "
        f"{get('strict_success').sum():.0f}/{n}, collision {get('collision').sum():.0f}, "
        f"timeout {get('timeout').sum():.0f}; position error mean "
        f"{pos.mean():.2f} mm (max {pos.max():.2f}),"
        f" angle error max {get('angle_error_deg').max():.2f} deg; steps mean "
        f"{get('episode_steps').mean():.1f} (max {get('episode_steps').max():.0f})"
    )


def agreement(n_cases: int, seed: int = 0):
    """|q_goal difference| (rad) between the JAX and mink experts on n random cases
    (`reference.agreement_states`), and mink's time per state."""
    from bricklax.expert.reference import MinkExpert, agreement_states

    pool = designs.training_pool(8, seed=seed).designs
    env = envlib.BrickEnv(pool, envlib.EnvConfig(image_height=16, image_width=16, render=False))
    expert, reference = BatchedExpert(env), MinkExpert(env)
    base = jax.jit(lambda key: envlib.reset_batch(env, key, 1))(jax.random.PRNGKey(seed))
    states = agreement_states(env, base, pool, n_cases, seed)
    plan = expert.plan(states)
    diffs, t_ref = [], 0.0
    for k in range(n_cases):
        one = jax.tree.map(lambda x, k=k: np.asarray(x[k]), states)
        t0 = time.time()
        ref = reference.plan(one.pipeline_state, one.info)
        t_ref += time.time() - t0
        diffs.append(np.max(np.abs(np.asarray(plan.q_goal[k]) - ref.q_goal)))
    return np.array(diffs), t_ref / n_cases


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bricklax.expert")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("measure", help="expert success in the batched env")
    p.add_argument("--worlds", type=int, default=32, help="per split, one episode each")
    p.add_argument("--max-steps", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    a = sub.add_parser("agree", help="JAX vs mink agreement")
    a.add_argument("--cases", type=int, default=500)
    args = parser.parse_args(argv)
    if args.command == "measure":
        splits = {"train": designs.training_pool().designs,
                  "unseen": designs.unseen_split(100).designs}
        cases = [episode_cases(pool, args.worlds, args.seed + i)
                 for i, pool in enumerate(splits.values())]
        config = envlib.EnvConfig(image_height=16, image_width=16, render=False,
                                  max_steps=args.max_steps)
        env = envlib.BrickEnv(splits["train"], config)  # the pool only feeds auto-resets
        params = np.concatenate([c[0] for c in cases])
        bricks = np.concatenate([c[1] for c in cases])
        episodes, wall = measure(env, params, bricks, args.seed)
        print(f"EnvConfig(max_steps={config.max_steps}, substeps={config.substeps}); "
              f"{len(bricks)} worlds, {wall:.0f} s")
        for i, name in enumerate(splits):
            part = episodes[i * args.worlds:(i + 1) * args.worlds]
            print(f"{name}: {summarize([e for e in part if e is not None])}"
                  f" ({sum(e is None for e in part)} unfinished)")
    else:
        diffs, t_ref = agreement(args.cases)
        print(f"{len(diffs)} cases: max |dq| {diffs.max():.2e} rad, median {np.median(diffs):.2e},"
              f" {np.sum(diffs > 1e-3)} above 1e-3; mink plan {1e3 * t_ref:.1f} ms/state")
    return 0


if __name__ == "__main__":
    sys.exit(main())
