"""Env steps per second of the batched MJX environment, physics only and with the RGB-D image.

    python benchmarks/env_throughput.py --worlds 64 256 1024 --steps 20
    python benchmarks/env_throughput.py --worlds 1024 4096 16384 --steps 50   # on a GPU

Each (world count, variant) compiles one jitted `lax.scan` of `steps` control steps (the arm
holding its pose, so every world runs the full physics, contacts, reset logic and render each
step), runs it once to warm up, then times a second run. The worlds start at staggered episode
ages, so that about 1 / max_steps of them time out and are reset (a new static image layer
drawn) in every step, as in training. Variants: wall contacts as MJX
pairs ("physics") or by the analytic box test ("analytic"), with or without the image, and
with the policy CNN run on every observation ("+policy"). With `--reference`, the PyBullet
reference env (when installed) is timed in the same run on this machine's CPU, and the ratio
printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.sweep import device_header, print_table, run_variants  # noqa: E402
from bricklax import designs, networks  # noqa: E402
from bricklax import env as E  # noqa: E402

VARIANTS = {
    # name: (wall contacts, render the image, run the policy CNN on it)
    "physics": ("physics", False, False),
    "physics+image": ("physics", True, False),
    "analytic": ("analytic", False, False),
    "analytic+image": ("analytic", True, False),
    "analytic+image+policy": ("analytic", True, True),
    "kinematic": ("kinematic", False, False),
    "kinematic+image": ("kinematic", True, False),
    "kinematic+image+policy": ("kinematic", True, True),
    # a suffix names EnvConfig.render_method (none: "auto", the fused kernel on a GPU): the
    # geoms one at a time, all of a kind at once, or the fused Pallas kernel
    "kinematic+image/scan": ("kinematic", True, False),
    "kinematic+image+policy/scan": ("kinematic", True, True),
    "kinematic+image/stacked": ("kinematic", True, False),
    "kinematic+image+policy/stacked": ("kinematic", True, True),
    "kinematic+image/pallas": ("kinematic", True, False),
    "kinematic+image+policy/pallas": ("kinematic", True, True),
    # the CNN's convolutions and dense layers computed in bfloat16 (networks' `dtype`)
    "kinematic+image+policy-bf16": ("kinematic", True, "bfloat16"),
}


def measure(pool, n_worlds: int, n_steps: int, image: int, variant: str) -> dict:
    contacts, render, policy = VARIANTS[variant]
    method = variant.split("/")[1] if "/" in variant else "auto"
    env = E.BrickEnv(pool, E.EnvConfig(image_height=image, image_width=image, render=render,
                                       wall_contacts=contacts, render_method=method))
    module = networks.PolicyNetwork(dtype=jnp.bfloat16 if policy == "bfloat16" else jnp.float32)
    params = networks.init_policy(jax.random.PRNGKey(0), (image, image, 4), module=module)

    def act(s):
        hold = jax.vmap(E.normalize_joints)(s.info["q_cmd"])
        if not policy:
            return hold
        # the CNN runs on every observation; its output is mixed in at zero weight so that the
        # arm still holds its pose (every world keeps running the full physics)
        return hold + 0.0 * networks.apply_policy(params, s.obs, module)

    @jax.jit
    def run(key):
        state = E.reset_batch(env, key, n_worlds)
        # episodes at staggered ages, so that about 1 / max_steps of the worlds time out and
        # are reset in every step (as in training) instead of none or all at once
        age = jax.random.randint(jax.random.fold_in(key, 1), (n_worlds,), 0,
                                 env.config.max_steps)
        state = state.replace(info={**state.info, "steps": age})

        def body(s, _):
            s = E.step_batch(env, s, act(s))
            return s, s.done.sum()

        state, dones = jax.lax.scan(body, state, None, length=n_steps)
        return state.obs["image"].sum(), dones.sum()

    t0 = time.perf_counter()
    compiled = run.lower(jax.random.PRNGKey(0)).compile()
    jax.block_until_ready(compiled(jax.random.PRNGKey(0)))
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()  # this program's own footprint (the peak is per process)
    xla_bytes = (mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
                 if mem is not None else 0)
    t0 = time.perf_counter()
    _, resets = jax.block_until_ready(compiled(jax.random.PRNGKey(1)))
    run_s = time.perf_counter() - t0
    stats = jax.devices()[0].memory_stats() or {}
    return {
        "worlds": n_worlds,
        "variant": variant,
        "image": f"{image}x{image}" if render else "none",
        "steps": n_steps,
        "compile_s": round(compile_s, 1),
        "run_s": round(run_s, 3),
        "env_steps_per_s": round(n_worlds * n_steps / run_s, 1),
        "physics_steps_per_s": round(n_worlds * n_steps * env.config.substeps / run_s, 1),
        "render": env.render_method if render else "",
        "peak_gib": round(stats.get("peak_bytes_in_use", 0) / 2**30, 2),
        "program_gib": round(xla_bytes / 2**30, 2),
        "resets_per_step": round(float(resets) / n_steps, 1),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--image", type=int, default=64)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--reference", action="store_true", help="also time the PyBullet env")
    parser.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = parser.parse_args(argv)

    pool = designs.training_pool(100).designs
    header = device_header()
    print(header, flush=True)
    rows = run_variants(args.worlds, args.variants,
                        lambda n, v: measure(pool, n, args.steps, args.image, v))
    ref = None
    if args.reference:
        try:
            from benchmarks.reference_throughput import measure_reference
        except ImportError as exc:
            print(f"reference env not available ({exc})", file=sys.stderr)
        else:
            ref = {cam: measure_reference(200, render_camera=cam) for cam in (False, True)}

    print_table(header, rows, [
        ("render", lambda r: r["render"]),
        ("env steps/s", lambda r: f"{r['env_steps_per_s']:,.0f}"),
        ("physics steps/s", lambda r: f"{r['physics_steps_per_s']:,.0f}"),
        ("ms per step", lambda r: f"{1e3 * r['run_s'] / r['steps']:.1f}"),
        ("program GiB", lambda r: str(r["program_gib"])),
        ("peak GiB", lambda r: str(r["peak_gib"])),
        ("compile s", lambda r: str(r["compile_s"])),
        ("resets/step", lambda r: str(r["resets_per_step"])),
    ])
    rows = [r for r in rows if "error" not in r]
    if ref is not None:
        best = {img: max(r["env_steps_per_s"] for r in rows if (r["image"] != "none") == img)
                for img in (False, True)}
        for cam in (False, True):
            print(f"PyBullet reference, 1 process, camera={cam}: {ref[cam]:,.0f} steps/s; "
                  f"MJX best / reference = {best[cam] / ref[cam]:.3g}x")
    if args.out:
        report = {"header": header, "rows": rows, "reference": ref}
        args.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
