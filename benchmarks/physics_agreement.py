"""How far the fast training physics strays from the default, along the same expert actions.

    python benchmarks/physics_agreement.py --worlds 32 --image 64
    python benchmarks/physics_agreement.py --fast rigid implicitfast 4 --out agreement.json

World k of both envs gets the same design, brick and reset key. Each control step the expert
acts on the default env (A: `EnvConfig`'s wall contacts "kinematic", the MJCF's Euler at
8 x 5 ms) and the same action goes to the fast env (B, open loop); what DAgger would store from
each is compared until either world's episode ends: the 17-d state, the RGB-D image (per-pixel
levels out of 255), the held brick's position and the expert's label for each env's own state.
A small label and image gap says a dataset collected on B teaches what one from A does; the
success of B on A's actions says the two reach the same placements.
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
from bricklax.learn import networks  # noqa: E402
from bricklax.sim import designs  # noqa: E402
from bricklax.sim import env as E  # noqa: E402


def compare(fast: E.EnvConfig, n_worlds: int, image: int, seed: int = 0) -> dict:
    pool = designs.training_pool(16, seed=seed).designs
    params, bricks = episode_cases(pool, n_worlds, seed=seed + 1)
    base = E.EnvConfig(image_height=image, image_width=image, auto_reset=False,
                       wall_contacts="kinematic")
    fast = dataclasses.replace(fast, image_height=image, image_width=image, auto_reset=False)
    envs = [E.BrickEnv(pool, c) for c in (base, fast)]
    experts = [BatchedExpert(e) for e in envs]
    keys = jax.random.split(jax.random.PRNGKey(seed), n_worlds)
    p, k = jnp.asarray(params, jnp.float32), jnp.asarray(bricks, jnp.int32)
    states = [jax.jit(jax.vmap(e.reset_to))(keys, p, k) for e in envs]
    steps = [jax.jit(lambda s, a, e=e: E.step_batch(e, s, a)) for e in envs]
    poses = [jax.jit(jax.vmap(e.held_brick_pose)) for e in envs]
    gaps = {k: [] for k in ("state", "rgb_levels", "depth_levels", "pixels_off_by_8",
                            "brick_mm", "label")}
    done = np.zeros((2, n_worlds), bool)
    success = np.zeros((2, n_worlds))
    live = np.ones(n_worlds, bool)
    for _ in range(base.max_steps):
        labels = [np.asarray(x(s)) for x, s in zip(experts, states, strict=True)]
        img = [np.asarray(s.obs["image"], np.float64) for s in states]
        st = [np.asarray(s.obs["state"]) for s in states]
        brick = [np.asarray(f(s.pipeline_state)[0]) for f, s in zip(poses, states, strict=True)]
        gaps["state"].append(np.abs(st[0] - st[1]).max(-1)[live])
        gaps["rgb_levels"].append(np.abs(img[0] - img[1])[..., :3].mean((1, 2, 3))[live])
        gaps["depth_levels"].append(np.abs(img[0] - img[1])[..., 3].mean((1, 2))[live])
        gaps["pixels_off_by_8"].append(
            (np.abs(img[0] - img[1]).max(-1) > 8).mean((1, 2))[live])
        gaps["brick_mm"].append(1e3 * np.linalg.norm(brick[0] - brick[1], axis=-1)[live])
        gaps["label"].append(np.abs(labels[0] - labels[1]).max(-1)[live])
        action = jnp.asarray(labels[0])
        states = [f(s, action) for f, s in zip(steps, states, strict=True)]
        for j, s in enumerate(states):
            ended = (np.asarray(s.done) > 0) & ~done[j]
            success[j, ended] = np.asarray(s.metrics["success"])[ended]
            done[j] |= ended
        live = ~done[0] & ~done[1]
        if not live.any():
            break
    row = {"worlds": n_worlds, "image": image, "fast": f"{fast.wall_contacts}, "
           f"{fast.integrator or 'euler'} {fast.substeps} x {1e3 * fast.physics_dt:g} ms",
           "world_steps": int(sum(len(g) for g in gaps["label"])),
           "success_default": float(success[0].mean()),
           "success_fast_on_default_actions": float(success[1].mean())}
    for name, g in gaps.items():
        g = np.concatenate(g)
        row[name] = {"median": float(np.median(g)), "p95": float(np.percentile(g, 95)),
                     "max": float(g.max())}
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--image", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fast", nargs=3, metavar=("CONTACTS", "INTEGRATOR", "SUBSTEPS"),
                   default=["rigid", "implicitfast", "4"])
    p.add_argument("--out", type=Path, help="write the row as JSON here")
    args = p.parse_args(argv)
    contacts, integrator, substeps = args.fast
    try:
        fast = E.EnvConfig(wall_contacts=contacts, integrator=integrator,
                           substeps=int(substeps),
                           physics_dt=networks.CONTROL_DT / int(substeps))
    except ValueError as err:
        p.error(f"--fast: {err}")
    print(device_header())
    row = compare(fast, args.worlds, args.image, args.seed)
    print(json.dumps(row, indent=1))
    if args.out:
        args.out.write_text(json.dumps(row, indent=1))
    print(f"\n| gap (default - {row['fast']}) | median | p95 | max |\n|---|---:|---:|---:|")
    for name in ("label", "state", "rgb_levels", "depth_levels", "pixels_off_by_8", "brick_mm"):
        g = row[name]
        print(f"| {name} | {g['median']:.4g} | {g['p95']:.4g} | {g['max']:.4g} |")
    print(f"success: default {row['success_default']:.3f}, fast on the default's actions "
          f"{row['success_fast_on_default_actions']:.3f} ({row['worlds']} worlds, "
          f"{row['world_steps']} world-steps compared)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
