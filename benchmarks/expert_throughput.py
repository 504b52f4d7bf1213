"""Labelling throughput of the experts: the batched JAX expert (states/s) and mink (ms/state).

python benchmarks/expert_throughput.py [--worlds 4096] [--mink-states 50] [--repeats 5]

The JAX expert labels env states from `reset_batch` (arm at the post-pick pose, approach phase:
three IK solves of `ExpertConfig.ik_iterations` DLS iterations each); the mink expert labels the
same states one at a time. Prints one table.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import platform
import time

import jax
import mujoco
import numpy as np

from bricklax.expert import BatchedExpert, ExpertConfig
from bricklax.expert.mink import MinkExpert
from bricklax.sim import designs
from bricklax.sim import env as envlib
from bricklax.sim.batch import reset_batch
from bricklax.sim.env_config import EnvConfig


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--worlds", type=int, nargs="+", default=[64, 1024, 4096])
    parser.add_argument("--mink-states", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    pool = designs.training_pool(16).designs
    config = EnvConfig(image_height=16, image_width=16, render=False)
    env = envlib.BrickEnv(pool, config)
    expert = BatchedExpert(env)
    device = jax.devices()[0]
    rows = []
    for n in args.worlds:
        states = reset_batch(env, jax.random.PRNGKey(0), n)
        t0 = time.time()
        jax.block_until_ready(expert(states))
        compile_s = time.time() - t0
        t0 = time.time()
        for _ in range(args.repeats):
            jax.block_until_ready(expert(states))
        per_call = (time.time() - t0) / args.repeats
        rows.append((f"jax DLS ({ExpertConfig().ik_iterations} it x 3 IK)", n,
                     n / per_call, 1e3 * per_call, compile_s))

    reference = MinkExpert(env)
    states = reset_batch(env, jax.random.PRNGKey(1), args.mink_states)
    singles = [jax.tree.map(lambda x, k=k: np.asarray(x[k]), states)
               for k in range(args.mink_states)]
    reference.plan(singles[0].pipeline_state, singles[0].info)  # warm-up (jit of waypoints)
    t0 = time.time()
    for s in singles:
        reference.plan(s.pipeline_state, s.info)
    per_state = (time.time() - t0) / args.mink_states
    rows.append(("mink daqp (2 IK to 1e-7)", 1, 1.0 / per_state, 1e3 * per_state, 0.0))

    print(f"device: {device.platform} ({device.device_kind}), {platform.processor() or 'cpu'}; "
          f"jax {jax.__version__}, mujoco {mujoco.__version__}, "
          f"mujoco-mjx {importlib.metadata.version('mujoco-mjx')}, "
          f"mink {importlib.metadata.version('mink')} (daqp)")
    print(f"{'expert':32s} {'batch':>6s} {'states/s':>12s} {'ms/call':>10s} {'compile s':>10s}")
    for name, n, rate, ms, comp in rows:
        print(f"{name:32s} {n:6d} {rate:12.0f} {ms:10.2f} {comp:10.1f}")


if __name__ == "__main__":
    main()
