"""PyBullet reference env throughput: control steps/s, one process, with and without the camera.

    python benchmarks/reference_throughput.py [--steps 500] [--servo matched|position]

`measure_reference(n_steps, render_camera)` is importable (the MJX env benchmark prints it
beside its own numbers). Actions are random joint targets; episodes reset when they end, and
reset time is included, as in a training loop.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import pybullet

from bricklax.reference import PyBulletBrickEnv, ReferenceConfig
from bricklax.sim import designs


def measure_reference(
    n_steps: int = 500, render_camera: bool = True, servo: str = "matched", image_size: int = 64
) -> float:
    """Control steps per second of one reference env (random actions, auto-reset)."""
    config = ReferenceConfig(
        image_height=image_size, image_width=image_size, render_camera=render_camera, servo=servo
    )
    env = PyBulletBrickEnv(designs.training_pool(10).designs, config)
    try:
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        env.step(np.zeros(6))  # compiles the jitted reward once, outside the timing
        actions = rng.uniform(-1.0, 1.0, (n_steps, 6))
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return n_steps / (time.perf_counter() - start)
    finally:
        env.close()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--servo", choices=("matched", "position", "both"), default="both")
    args = parser.parse_args(argv)
    servos = ("matched", "position") if args.servo == "both" else (args.servo,)
    print(f"device: {platform.processor() or platform.machine()} (1 process), "
          f"python {platform.python_version()}, pybullet API {pybullet.getAPIVersion()}")
    print(f"{'servo':<10}{'camera':<12}{'steps/s':>10}")
    for servo in servos:
        for camera in (False, True):
            rate = measure_reference(args.steps, camera, servo)
            print(f"{servo:<10}{'64x64' if camera else 'none':<12}{rate:>10.0f}")


if __name__ == "__main__":
    main()
