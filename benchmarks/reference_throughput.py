"""PyBullet reference env throughput: control steps/s, one process, with and without the camera.

    python benchmarks/reference_throughput.py [--steps 500] [--servo matched|position]

The measurement is `benchmarks.common.measure_reference`, which `env_throughput.py
--reference` prints beside its own numbers. Actions are random joint targets; episodes reset
when they end, and reset time is included, as in a training loop.
"""

from __future__ import annotations

import argparse
import platform

import pybullet

from benchmarks.common import measure_reference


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
