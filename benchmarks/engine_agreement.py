"""How far native MuJoCo strays from MJX along the same actions from the same states.

    python benchmarks/engine_agreement.py --worlds 64 --modes kinematic rigid physics
    python benchmarks/engine_agreement.py --worlds 64 --out agreement.json

World k of both envs gets the same design, brick and reset key (`reset_to`, no auto-reset).
Two drives, each `--steps` control steps:
- "expert": the batched expert acts on the MJX env and the same action goes to the native env
  (open loop); after the last step the held brick's pose is compared (position mm, angle deg).
- "collide": the same, but the expert aims 8 cm below each target, so that the brick is driven
  into the course below it or the floor; each world's first collision step (or none) is
  compared: the collision decisions of the two engines.
Every row names the wall-contact mode. The physics differ in precision (MuJoCo float64,
MJX float32) and in contact detection (MuJoCo's own box-box collider against MJX's); derived
fields lag one substep behind qpos in both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.sweep import device_header  # noqa: E402
from bricklax.expert.__main__ import episode_cases  # noqa: E402
from bricklax.expert.core import BatchedExpert  # noqa: E402
from bricklax.sim import designs, reward  # noqa: E402
from bricklax.sim import env as E  # noqa: E402

MODES = ("kinematic", "rigid", "analytic", "physics")
SINK = 0.08  # m: how far below its target the "collide" drive aims each brick


def compare_mode(mode: str, n_worlds: int, steps: int, seed: int = 0) -> list[dict]:
    """Both drives of one wall-contact mode (see the module), the envs compiled once."""
    pool = designs.training_pool(16, seed=seed).designs
    params, bricks = episode_cases(pool, n_worlds, seed=seed + 1)
    cfg = E.EnvConfig(image_height=16, image_width=16, render=False, auto_reset=False,
                      wall_contacts=mode)
    envs = [E.BrickEnv(pool, dataclasses.replace(cfg, engine=e)) for e in ("mjx", "native")]
    expert = BatchedExpert(envs[0])
    keys = jax.random.split(jax.random.PRNGKey(seed), n_worlds)
    p, k = jnp.asarray(params, jnp.float32), jnp.asarray(bricks, jnp.int32)
    resets = [jax.jit(jax.vmap(e.reset_to)) for e in envs]
    steps_fn = [jax.jit(lambda s, a, e=e: E.step_batch(e, s, a)) for e in envs]
    pose = [jax.jit(jax.vmap(e.held_brick_pose)) for e in envs]

    @jax.jit
    def act(state, sink):
        lower = jnp.stack([0.0, 0.0, sink]).astype(jnp.float32)
        aimed = state.replace(info={**state.info, "target_pos": state.info["target_pos"] - lower})
        return jnp.clip(expert(aimed), -1.0, 1.0)

    return [drive(mode, [r(keys, p, k) for r in resets], steps_fn, pose, act, sink, steps)
            for sink in (0.0, SINK)]


def drive(mode, states, steps_fn, pose, act, sink: float, steps: int) -> dict:
    """One drive: the expert aiming `sink` m below each target (0: the expert drive)."""
    n_worlds = int(states[0].done.shape[0])
    hit = np.full((2, n_worlds), -1)
    for t in range(steps):
        action = act(states[0], jnp.float32(sink))
        states = [f(s, action) for f, s in zip(steps_fn, states, strict=True)]
        for j, s in enumerate(states):
            new = (np.asarray(s.metrics["collision"]) > 0) & (hit[j] < 0)
            hit[j, new] = t
    (pa, qa), (pb, qb) = [[np.asarray(x) for x in f(s.pipeline_state)]
                          for f, s in zip(pose, states, strict=True)]
    err = reward.placement_error(jnp.asarray(pb), jnp.asarray(qb), jnp.asarray(pa),
                                 jnp.asarray(qa))
    mm = 1e3 * np.asarray(err.position)
    deg = np.rad2deg(np.asarray(err.angles)).max(-1)
    row = {"mode": mode, "drive": "collide" if sink else "expert", "worlds": n_worlds,
           "steps": steps,
           "brick_mm": {"median": float(np.median(mm)), "p95": float(np.percentile(mm, 95)),
                        "max": float(mm.max())},
           "brick_deg": {"median": float(np.median(deg)), "max": float(deg.max())},
           "collisions_mjx": int((hit[0] >= 0).sum()),
           "collisions_native": int((hit[1] >= 0).sum()),
           "collision_decisions_equal": int((hit[0] == hit[1]).sum()),
           "collided_either_not_both": int(((hit[0] >= 0) != (hit[1] >= 0)).sum())}
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=64)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--modes", nargs="+", choices=MODES, default=["kinematic", "rigid",
                                                                      "physics"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    header = device_header()
    print(header, flush=True)
    rows = []
    for mode in args.modes:
        for row in compare_mode(mode, args.worlds, args.steps, args.seed):
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"\n{header}\n| mode | drive | worlds x steps | brick gap median / p95 / max mm | "
          "angle gap median / max deg | collisions mjx / native | same first-collision step |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        b, a = r["brick_mm"], r["brick_deg"]
        print(f"| {r['mode']} | {r['drive']} | {r['worlds']} x {r['steps']} | "
              f"{b['median']:.3g} / {b['p95']:.3g} / {b['max']:.3g} | "
              f"{a['median']:.3g} / {a['max']:.3g} | {r['collisions_mjx']} / "
              f"{r['collisions_native']} | {r['collision_decisions_equal']} of {r['worlds']} |")
    if args.out:
        args.out.write_text(json.dumps({"header": header, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
