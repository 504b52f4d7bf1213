"""Env steps per second of the batched MJX environment, physics only and with the RGB-D image.

    python benchmarks/env_throughput.py --worlds 64 256 1024 --steps 20
    python benchmarks/env_throughput.py --worlds 1024 4096 16384 --steps 50   # on a GPU

Each (world count, variant) compiles one jitted `lax.scan` of `steps` control steps (the arm
holding its pose, so every world runs the full physics, contacts, reset logic and render each
step), runs it once to warm up, then times a second run. The worlds start at staggered episode
ages, so that about 1 / max_steps of them time out and are reset (a new static image layer
drawn) in every step, as in training. Variants (see
`parse_variant`): wall contacts as MJX pairs ("physics"), by the analytic box test
("analytic"), with no contact pairs at all ("kinematic") or with the brick a rigid part of
the gripper ("rigid": no constraints, no solver), with or without the image, with
the policy CNN run on every observation ("+policy"), the physics levers "+unfused" (the
scene without fusestatic), "+solverN" (the solver capped at N iterations), "+implicit" and
"+subN" (implicitfast, N physics steps per 40 ms control step), and "+reach":
the arm swung over the wall, in view, instead of held at the pile. With `--reference`, the PyBullet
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

from benchmarks import poses  # noqa: E402
from benchmarks.sweep import device_header, print_table, run_variants  # noqa: E402
from bricklax import designs, networks  # noqa: E402
from bricklax import env as E  # noqa: E402

# A variant is its wall-contact mode, then "+"-joined options, then an optional
# "/render_method" (EnvConfig.render_method; none: "auto", the fused kernel on a GPU):
#   image        render the 64 x 64 RGB-D observation every step (else it is all zeros)
#   policy       run the policy CNN on every observation (float32); policy-bf16: in bfloat16
#   fused        EnvConfig(fuse_static=True), the default: the scene compiled with fusestatic;
#   unfused      EnvConfig(fuse_static=False)
#   solverN      EnvConfig(solver_iterations=N): the constraint solver capped at N iterations
#   implicit     EnvConfig(integrator="implicitfast") (else the MJCF's Euler)
#   subN         N physics steps per control step, each 40 ms / N long (the MJCF: 8 x 5 ms)
#   reach        the arm swings to each world's placement pose (benchmarks.poses) instead of
#                holding the post-pick pose, over the pile and mostly out of the camera's view
CONTACTS = ("physics", "analytic", "kinematic", "rigid")
OPTIONS = ("image", "policy", "policy-bf16", "fused", "unfused", "reach", "implicit")
METHODS = ("scan", "stacked", "pallas")
VARIANTS = (
    "physics", "physics+image", "analytic", "analytic+image", "analytic+image+policy",
    "kinematic", "kinematic+image", "kinematic+image+policy",
    "kinematic+image/scan", "kinematic+image/pallas", "kinematic+image+policy-bf16",
    "kinematic+unfused", "kinematic+image+unfused", "kinematic+image+solver2",
    "kinematic+image+reach", "kinematic+image+policy+reach", "kinematic+image+policy-bf16+reach",
    "kinematic+image+implicit+sub4+reach", "kinematic+image+policy-bf16+implicit+sub4+reach",
    "rigid+image+policy-bf16+reach", "rigid+image+policy-bf16+implicit+sub4+reach",
)


def parse_variant(name: str) -> dict:
    """A variant's name as EnvConfig overrides plus the policy setting; a one-line
    ValueError for a name that does not parse."""
    head, _, method = name.partition("/")
    contacts, *options = head.split("+")
    problems = []
    if contacts not in CONTACTS:
        problems.append(f"contacts {contacts!r} (one of {CONTACTS})")
    if method and method not in METHODS:
        problems.append(f"render method {method!r} (one of {METHODS})")
    solver = substeps = 0
    for opt in options:
        if opt.startswith("solver") and opt[6:].isdigit() and int(opt[6:]) > 0:
            solver = int(opt[6:])
        elif opt.startswith("sub") and opt[3:].isdigit() and int(opt[3:]) > 0:
            substeps = int(opt[3:])
        elif opt not in OPTIONS:
            problems.append(f"option {opt!r} (one of {OPTIONS}, solverN or subN)")
    if "fused" in options and "unfused" in options:
        problems.append("option pair 'fused' and 'unfused'")
    if problems:
        raise ValueError(f"variant {name!r}: unknown " + ", ".join(problems))
    env = {"wall_contacts": contacts, "render": "image" in options,
           "render_method": method or "auto", "solver_iterations": solver}
    if "fused" in options or "unfused" in options:
        env["fuse_static"] = "fused" in options
    if "implicit" in options:
        env["integrator"] = "implicitfast"
    if substeps:
        env["substeps"], env["physics_dt"] = substeps, networks.CONTROL_DT / substeps
    return {
        "env": env,
        "policy": "bfloat16" if "policy-bf16" in options else "policy" in options,
        "reach": "reach" in options,
    }


def _variant(name: str) -> str:
    try:
        parse_variant(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name


def measure(pool, n_worlds: int, n_steps: int, image: int, variant: str) -> dict:
    spec = parse_variant(variant)
    policy, render = spec["policy"], spec["env"]["render"]
    env = E.BrickEnv(pool, E.EnvConfig(image_height=image, image_width=image, **spec["env"]))
    module = networks.PolicyNetwork(dtype=jnp.bfloat16 if policy == "bfloat16" else jnp.float32)
    params = networks.init_policy(jax.random.PRNGKey(0), (image, image, 4), module=module)

    def act(s, reach):
        hold = reach if spec["reach"] else jax.vmap(E.normalize_joints)(s.info["q_cmd"])
        if not policy:
            return hold
        # the CNN runs on every observation; its output is mixed in at zero weight so that the
        # arm still holds its pose or its swing (every world keeps running the full physics)
        return hold + 0.0 * networks.apply_policy(params, s.obs, module)

    @jax.jit
    def run(key):
        state = E.reset_batch(env, key, n_worlds)
        reach = poses.reach_actions(env, state) if spec["reach"] else None
        # episodes at staggered ages, so that about 1 / max_steps of the worlds time out and
        # are reset in every step (as in training) instead of none or all at once
        age = jax.random.randint(jax.random.fold_in(key, 1), (n_worlds,), 0,
                                 env.config.max_steps)
        state = state.replace(info={**state.info, "env_steps": age})

        def body(s, _):
            s = E.step_batch(env, s, act(s, reach))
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
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), type=_variant,
                        help="names as in VARIANTS: contacts+option+.../render_method")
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
