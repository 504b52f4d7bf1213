"""One process against several on one machine: the same DAgger run through train.py, timed from
its metrics csv (env steps/s and seconds per iteration, the first iteration's median excluded
with the rest: the compile is outside the iteration's timer).

python benchmarks/multiprocess.py                       # 1 process of 1 device, 2 of 1 each
python benchmarks/multiprocess.py --iterations 8 --worlds 16

Arms: "1 process" (the plain path: one device, no mesh), "1 process, 2 devices" (--devices 2 on
2 forced host devices) and "2 processes" (jax.distributed over gloo, 1 device each, the
mesh spanning both). Every arm trains the same worlds, minibatch and updates per iteration.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def train_flags(args, run_dir: Path) -> list[str]:
    # a phase that never reaches its episode target within the iterations timed
    return ["train.py", "--phase", "dagger", "--preset", "smoke", "--worlds", str(args.worlds),
            "--image-size", "24", "--bc-episodes", "100000", "--dagger-episodes", "0",
            "--run-dir", str(run_dir), "--set", f"chunk_steps={args.chunk_steps}",
            "--set", f"updates_per_chunk={args.updates}", "--set", f"batch_size={args.batch}",
            "--set", "checkpoint_every_s=100000"]


def run_arm(name: str, args, processes: int, devices: int, work: Path) -> dict:
    run_dir = work / name.replace(" ", "_").replace(",", "")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
           "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    flags = train_flags(args, run_dir)
    if processes == 1 and devices > 1:
        flags += ["--devices", str(devices)]
    port = free_port()
    procs = []
    t0 = time.perf_counter()
    for i in range(processes):
        extra = [] if processes == 1 else ["--coordinator", f"localhost:{port}",
                                           "--num-processes", str(processes),
                                           "--process-id", str(i)]
        procs.append(subprocess.Popen([sys.executable, *flags, *extra], env=env, cwd=ROOT,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      text=True, start_new_session=True))
    metrics = run_dir / "metrics.csv"
    rows: list[dict] = []
    while len(rows) < args.iterations:
        if any(p.poll() is not None for p in procs):
            raise SystemExit(f"{name}: a process ended early: {procs[0].stderr.read()[-2000:]}")
        time.sleep(1.0)
        if metrics.is_file():
            with metrics.open() as f:
                rows = list(csv.DictReader(f))
    total = time.perf_counter() - t0
    for p in procs:
        p.kill()
        p.wait()
    rates = [float(r["env_steps_per_s"]) for r in rows[1:args.iterations]]
    rate = statistics.median(rates)
    return {"arm": name, "processes": processes, "devices": processes * max(devices, 1)
            if processes > 1 else devices, "env_steps_per_s": rate,
            "s_per_iteration": args.worlds * args.chunk_steps / rate, "wall_s": total}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=6, help="iterations timed per arm")
    p.add_argument("--worlds", type=int, default=8)
    p.add_argument("--chunk-steps", type=int, default=10)
    p.add_argument("--updates", type=int, default=16)
    p.add_argument("--batch", type=int, default=64)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rows = [run_arm("1 process", args, 1, 1, work),
                run_arm("1 process, 2 devices", args, 1, 2, work),
                run_arm("2 processes", args, 2, 1, work)]
    print(f"CPU {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"jax {version('jax')}, mujoco {version('mujoco')}, python {platform.python_version()}")
    print(f"DAgger, native engine: {args.worlds} worlds x {args.chunk_steps} control steps, "
          f"{args.updates} updates of batch {args.batch} per iteration; median of iterations "
          f"2..{args.iterations}")
    print(f"| {'arm':22s} | devices | env steps/s | s / iteration | wall s (with compile) |")
    print("|---|---|---|---|---|")
    base = rows[0]["env_steps_per_s"]
    for r in rows:
        print(f"| {r['arm']:22s} | {r['devices']} | {r['env_steps_per_s']:.0f} "
              f"({r['env_steps_per_s'] / base:.2f}x) | {r['s_per_iteration']:.2f} | "
              f"{r['wall_s']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
