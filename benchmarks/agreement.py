"""How far two setups of the env drift apart along the same actions from the same states.

    python benchmarks/agreement.py physics --worlds 32 --image 64
    python benchmarks/agreement.py physics --fast rigid implicitfast 4 --out agreement.json
    python benchmarks/agreement.py engine --worlds 64 --modes kinematic rigid physics
    python benchmarks/agreement.py engine --worlds 64 --out agreement.json

The method: world k of both envs gets the same design, brick and reset key (`reset_to`, no
auto-reset); each control step the batched expert acts on the first env (A) and the same
action goes to the second (B, open loop).

`physics`: the fast training physics against the default. A is the default physics
(`EnvConfig`'s wall contacts "kinematic", the MJCF's Euler at 8 x 5 ms), B the `--fast` one.
What DAgger would store from each is compared until either world's episode ends: the 17-d
state, the RGB-D image (per-pixel levels out of 255), the held brick's position and the
expert's label for each env's own state. A small label and image gap says a dataset collected
on B teaches what one from A does; the success of B on A's actions says the two reach the
same placements.

`engine`: native MuJoCo (B) against MJX (A), for each `--modes` wall-contact mode, in two
drives of `--steps` control steps:
- "expert": after the last step the held brick's pose is compared (position mm, angle deg);
- "collide": the expert aims 8 cm below each target, so that the brick is driven into the
  course below it or the floor; each world's first collision step (or none) is compared: the
  collision decisions of the two engines.
The physics differ in precision (MuJoCo float64, MJX float32) and in contact detection
(MuJoCo's own box-box collider against MJX's); derived fields lag one substep behind qpos in
both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import device_header
from bricklax.expert.__main__ import episode_cases
from bricklax.expert.core import BatchedExpert
from bricklax.learn import networks
from bricklax.sim import designs, reward
from bricklax.sim import env as E
from bricklax.sim.batch import step_batch
from bricklax.sim.env_config import EnvConfig

MODES = ("kinematic", "rigid", "analytic", "physics")
SINK = 0.08  # m: how far below its target the "collide" drive aims each brick
GAPS = ("label", "state", "rgb_levels", "depth_levels", "pixels_off_by_8", "brick_mm")


@dataclasses.dataclass(frozen=True)
class PairedEnvs:
    """Two envs over one training pool, reset to the same worlds and stepped by one action."""

    envs: tuple[E.BrickEnv, E.BrickEnv]
    reset: Callable[[], list]  # () -> both envs' states at the same (design, brick, key)
    steps: tuple[Callable, Callable]  # jitted (states, actions) -> states, one per env
    poses: tuple[Callable, Callable]  # jitted pipeline_state -> the held brick's (pos, quat)

    def step(self, states: list, action: jax.Array) -> list:
        """Both envs one control step on, with the same action."""
        return [f(s, action) for f, s in zip(self.steps, states, strict=True)]

    def held_bricks(self, states: list) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each env's held brick as (position, wxyz quaternion), per world."""
        return [tuple(np.asarray(x) for x in f(s.pipeline_state))
                for f, s in zip(self.poses, states, strict=True)]


def paired_envs(configs: tuple[EnvConfig, EnvConfig], n_worlds: int,
                seed: int = 0) -> PairedEnvs:
    """The two envs of `configs`, each compiled once, with `n_worlds` shared episode cases."""
    pool = designs.training_pool(16, seed=seed).designs
    params, bricks = episode_cases(pool, n_worlds, seed=seed + 1)
    envs = tuple(E.BrickEnv(pool, c) for c in configs)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_worlds)
    p, k = jnp.asarray(params, jnp.float32), jnp.asarray(bricks, jnp.int32)
    resets = [jax.jit(jax.vmap(e.reset_to)) for e in envs]
    return PairedEnvs(
        envs=envs,
        reset=lambda: [r(keys, p, k) for r in resets],
        steps=tuple(jax.jit(lambda s, a, e=e: step_batch(e, s, a)) for e in envs),
        poses=tuple(jax.jit(jax.vmap(e.held_brick_pose)) for e in envs))


def spread(values) -> dict:
    """Median, 95th percentile and maximum of the gaps gathered step by step."""
    g = np.concatenate(values)
    return {"median": float(np.median(g)), "p95": float(np.percentile(g, 95)),
            "max": float(g.max())}


def compare_physics(fast: EnvConfig, n_worlds: int, image: int, seed: int = 0) -> dict:
    """The default physics (A) against `fast` (B) until either world's episode ends."""
    base = EnvConfig(image_height=image, image_width=image, auto_reset=False,
                     wall_contacts="kinematic")
    fast = dataclasses.replace(fast, image_height=image, image_width=image, auto_reset=False)
    pair = paired_envs((base, fast), n_worlds, seed)
    experts = [BatchedExpert(e) for e in pair.envs]
    states = pair.reset()
    gaps = {k: [] for k in ("state", "rgb_levels", "depth_levels", "pixels_off_by_8",
                            "brick_mm", "label")}
    done = np.zeros((2, n_worlds), bool)
    success = np.zeros((2, n_worlds))
    live = np.ones(n_worlds, bool)
    for _ in range(base.max_steps):
        labels = [np.asarray(x(s)) for x, s in zip(experts, states, strict=True)]
        img = [np.asarray(s.obs["image"], np.float64) for s in states]
        st = [np.asarray(s.obs["state"]) for s in states]
        brick = [pos for pos, _ in pair.held_bricks(states)]
        gaps["state"].append(np.abs(st[0] - st[1]).max(-1)[live])
        gaps["rgb_levels"].append(np.abs(img[0] - img[1])[..., :3].mean((1, 2, 3))[live])
        gaps["depth_levels"].append(np.abs(img[0] - img[1])[..., 3].mean((1, 2))[live])
        gaps["pixels_off_by_8"].append(
            (np.abs(img[0] - img[1]).max(-1) > 8).mean((1, 2))[live])
        gaps["brick_mm"].append(1e3 * np.linalg.norm(brick[0] - brick[1], axis=-1)[live])
        gaps["label"].append(np.abs(labels[0] - labels[1]).max(-1)[live])
        states = pair.step(states, jnp.asarray(labels[0]))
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
    return {**row, **{name: spread(g) for name, g in gaps.items()}}


def compare_engines(mode: str, n_worlds: int, steps: int, seed: int = 0) -> list[dict]:
    """Both drives of one wall-contact mode, MJX (A) against native MuJoCo (B)."""
    cfg = EnvConfig(image_height=16, image_width=16, render=False, auto_reset=False,
                    wall_contacts=mode)
    pair = paired_envs(tuple(dataclasses.replace(cfg, engine=e) for e in ("mjx", "native")),
                       n_worlds, seed)
    expert = BatchedExpert(pair.envs[0])

    @jax.jit
    def act(state, sink):
        lower = jnp.stack([0.0, 0.0, sink]).astype(jnp.float32)
        aimed = state.replace(info={**state.info, "target_pos": state.info["target_pos"] - lower})
        return jnp.clip(expert(aimed), -1.0, 1.0)

    return [drive(mode, pair, act, sink, steps) for sink in (0.0, SINK)]


def drive(mode: str, pair: PairedEnvs, act, sink: float, steps: int) -> dict:
    """One engine drive: the expert aiming `sink` m below each target (0: the expert drive)."""
    states = pair.reset()
    n_worlds = int(states[0].done.shape[0])
    hit = np.full((2, n_worlds), -1)
    for t in range(steps):
        states = pair.step(states, act(states[0], jnp.float32(sink)))
        for j, s in enumerate(states):
            new = (np.asarray(s.metrics["collision"]) > 0) & (hit[j] < 0)
            hit[j, new] = t
    (pa, qa), (pb, qb) = pair.held_bricks(states)
    err = reward.placement_error(jnp.asarray(pb), jnp.asarray(qb), jnp.asarray(pa),
                                 jnp.asarray(qa))
    mm = 1e3 * np.asarray(err.position)
    deg = np.rad2deg(np.asarray(err.angles)).max(-1)
    return {"mode": mode, "drive": "collide" if sink else "expert", "worlds": n_worlds,
            "steps": steps,
            "brick_mm": {"median": float(np.median(mm)), "p95": float(np.percentile(mm, 95)),
                         "max": float(mm.max())},
            "brick_deg": {"median": float(np.median(deg)), "max": float(deg.max())},
            "collisions_mjx": int((hit[0] >= 0).sum()),
            "collisions_native": int((hit[1] >= 0).sum()),
            "collision_decisions_equal": int((hit[0] == hit[1]).sum()),
            "collided_either_not_both": int(((hit[0] >= 0) != (hit[1] >= 0)).sum())}


def fast_physics(contacts: str, integrator: str, substeps: str) -> EnvConfig:
    """`--fast`'s three words as an EnvConfig: SUBSTEPS physics steps per control step."""
    return EnvConfig(wall_contacts=contacts, integrator=integrator, substeps=int(substeps),
                     physics_dt=networks.CONTROL_DT / int(substeps))


def run_physics(args) -> int:
    print(device_header())
    row = compare_physics(args.fast, args.worlds, args.image, args.seed)
    print(json.dumps(row, indent=1))
    if args.out:
        args.out.write_text(json.dumps(row, indent=1))
    print(f"\n| gap (default - {row['fast']}) | median | p95 | max |\n|---|---:|---:|---:|")
    for name in GAPS:
        g = row[name]
        print(f"| {name} | {g['median']:.4g} | {g['p95']:.4g} | {g['max']:.4g} |")
    print(f"success: default {row['success_default']:.3f}, fast on the default's actions "
          f"{row['success_fast_on_default_actions']:.3f} ({row['worlds']} worlds, "
          f"{row['world_steps']} world-steps compared)")
    return 0


def run_engine(args) -> int:
    header = device_header()
    print(header, flush=True)
    rows = []
    for mode in args.modes:
        for row in compare_engines(mode, args.worlds, args.steps, args.seed):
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="comparison", required=True)
    physics = sub.add_parser("physics", help="the fast training physics against the default",
                             description="The fast training physics against the default.")
    physics.add_argument("--worlds", type=int, default=32)
    physics.add_argument("--image", type=int, default=64)
    physics.add_argument("--fast", nargs=3, metavar=("CONTACTS", "INTEGRATOR", "SUBSTEPS"),
                         default=["rigid", "implicitfast", "4"])
    engine = sub.add_parser("engine", help="native MuJoCo against MJX",
                            description="Native MuJoCo against MJX, per wall-contact mode.")
    engine.add_argument("--worlds", type=int, default=64)
    engine.add_argument("--steps", type=int, default=64)
    engine.add_argument("--modes", nargs="+", choices=MODES,
                        default=["kinematic", "rigid", "physics"])
    for p, run in ((physics, run_physics), (engine, run_engine)):
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", type=Path, help="write the rows as JSON here")
        p.set_defaults(run=run)
    args = parser.parse_args(argv)
    if args.comparison == "physics":
        try:
            args.fast = fast_physics(*args.fast)
        except ValueError as err:
            physics.error(f"--fast: {err}")
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
