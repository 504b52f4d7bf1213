"""Env steps per second of the batched environment, physics only and with the RGB-D image.

    python benchmarks/env_throughput.py --worlds 64 256 1024 --steps 20
    python benchmarks/env_throughput.py --worlds 64 --engine mjx native --threads 1 2  # CPU
    python benchmarks/env_throughput.py --worlds 64 --engine native --variants physics+image \
        --image 24 32 48 64 --cameras static wrist both        # the cameras' cost
    python benchmarks/env_throughput.py --worlds 1024 4096 16384 --steps 50   # on a GPU
    python benchmarks/env_throughput.py --worlds 16384 --variants kinematic+image --profile DIR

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

Each row records `compile_s` (lowering, compiling and the warm-up run), `peak_gib` (the
device's peak bytes in use so far in this process, null where the backend keeps no count,
as on the CPU: run one row per process for a row's own peak) and `program_gib` (the compiled
program's arguments, outputs and temporaries).

With `--profile DIR`, each variant at the largest world count is also profiled: one env step,
jitted alone, compiled and run once, is traced with `jax.profiler.trace` into
DIR/<worlds>-<variant>/, and the trace's top ten operations by time are tabled
(`benchmarks/trace_summary.py`: the GPU's kernels, or on the CPU the XLA runtime's thunks on the
host threads), each with the jax op and source line it came from. The summary goes into the
row ("profile") and DIR/<worlds>-<variant>/summary.{json,md}.

`--engine mjx native` times both physics engines (bricklax.sim.engine) in one run and prints
native / mjx for each row; `--threads` gives the native engine's thread counts, and its rows
split the time into MuJoCo's C step and the host copies around it.

`--tables FILE ...` prints the tables of earlier `--out` files (rows of several runs merged)
and runs nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.common import (
    annotate,
    device_header,
    find_trace,
    hlo_sources,
    load_trace,
    markdown,
    measure_reference,
    print_table,
    reach_actions,
    run_variants,
    summarize_trace,
)
from bricklax.learn import networks
from bricklax.learn.spec import PolicySpec
from bricklax.sim import contract, designs
from bricklax.sim import engine as engine_lib
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import CAMERAS, EnvConfig

# A variant is its wall-contact mode, then "+"-joined options, then an optional
# "/render_method" (EnvConfig.render_method; none: "auto", the fused kernel on a GPU):
#   image        render the 64 x 64 RGB-D observation every step (else it is all zeros)
#   policy       run the policy CNN on every observation (float32); policy-bf16: in bfloat16
#   s2d          the policy's first convolution as space to depth (ImageEncoder.first_conv
#                "space_to_depth", conv.space_to_depth; else as it is written, "plain")
#   fused        EnvConfig(fuse_static=True), the default: the scene compiled with fusestatic;
#   unfused      EnvConfig(fuse_static=False)
#   solverN      EnvConfig(solver_iterations=N): the constraint solver capped at N iterations
#   implicit     EnvConfig(integrator="implicitfast") (else the MJCF's Euler)
#   subN         N physics steps per control step, each 40 ms / N long (the MJCF: 8 x 5 ms)
#   reach        the arm swings to each world's placement pose (common.reach_actions) instead of
#                holding the post-pick pose, over the pile and mostly out of the camera's view
CONTACTS = ("physics", "analytic", "kinematic", "rigid")
OPTIONS = ("image", "policy", "policy-bf16", "s2d", "fused", "unfused", "reach",
           "implicit")
METHODS = ("scan", "stacked", "pallas")
VARIANTS = (
    "physics", "physics+image", "analytic", "analytic+image", "analytic+image+policy",
    "kinematic", "kinematic+image", "kinematic+image+policy",
    "kinematic+image/scan", "kinematic+image/pallas", "kinematic+image+policy-bf16",
    "kinematic+unfused", "kinematic+image+unfused", "kinematic+image+solver2",
    "kinematic+image+reach", "kinematic+image+policy+reach", "kinematic+image+policy-bf16+reach",
    "kinematic+image+implicit+sub4+reach", "kinematic+image+policy-bf16+implicit+sub4+reach",
    "rigid+image+policy-bf16+reach", "rigid+image+policy-bf16+implicit+sub4+reach",
    "rigid+image+policy-bf16+s2d+implicit+sub4+reach",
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
        "first_conv": "space_to_depth" if "s2d" in options else "plain",
        "reach": "reach" in options,
    }


def _variant(name: str) -> str:
    try:
        parse_variant(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name


def measure(pool, n_worlds: int, n_steps: int, image: int, variant: str,
            profile: Path | None = None, engine: str = "auto", threads: int = 0,
            cameras: str = "static") -> dict:
    """One row: `n_steps` env steps of `n_worlds` worlds of `variant` on `engine` (native:
    on `threads` threads, 0 all), the image of `cameras` (EnvConfig.cameras), timed (see the
    module); with `profile` a directory, one more step traced there and summarized
    ("profile")."""
    spec = parse_variant(variant)
    policy, render = spec["policy"], spec["env"]["render"]
    env = E.BrickEnv(pool, EnvConfig(image_height=image, image_width=image, engine=engine,
                                     native_threads=threads, cameras=cameras, **spec["env"]))
    module = networks.policy_module(PolicySpec(first_conv=spec["first_conv"]),
                                    dtype=jnp.bfloat16 if policy == "bfloat16" else jnp.float32)
    params = networks.init_policy(jax.random.PRNGKey(0), env.observation_size["image"],
                                  module=module)

    def act(s, reach):
        hold = reach if spec["reach"] else jax.vmap(contract.normalize_joints)(s.info["q_cmd"])
        if not policy:
            return hold
        # the CNN runs on every observation; its output is mixed in at zero weight so that the
        # arm still holds its pose or its swing (every world keeps running the full physics)
        return hold + 0.0 * networks.apply_policy(params, s.obs, module)

    def start(key):
        state = reset_batch(env, key, n_worlds)
        reach = reach_actions(env, state) if spec["reach"] else None
        # episodes at staggered ages, so that about 1 / max_steps of the worlds time out and
        # are reset in every step (as in training) instead of none or all at once
        age = jax.random.randint(jax.random.fold_in(key, 1), (n_worlds,), 0,
                                 env.config.max_steps)
        return state.replace(info={**state.info, "env_steps": age}), reach

    def step(s, reach):
        return step_batch(env, s, act(s, reach))

    @jax.jit
    def run(key):
        state, reach = start(key)

        def body(s, _):
            s = step(s, reach)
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
    timing = getattr(env.engine, "timing", None)
    if timing is not None:
        timing.clear()
    t0 = time.perf_counter()
    _, resets = jax.block_until_ready(compiled(jax.random.PRNGKey(1)))
    run_s = time.perf_counter() - t0
    row = {
        "worlds": n_worlds,
        "variant": variant,
        "engine": engine_label(env),
        "image": f"{image}x{image}" if render else "none",
        "cameras": cameras,
        "steps": n_steps,
        "compile_s": round(compile_s, 1),
        "run_s": round(run_s, 3),
        "env_steps_per_s": round(n_worlds * n_steps / run_s, 1),
        "physics_steps_per_s": round(n_worlds * n_steps * env.config.substeps / run_s, 1),
        "render": env.sensor.render_method if render else "",
        "peak_gib": peak_gib(jax.devices()[0].memory_stats()),
        "program_gib": round(xla_bytes / 2**30, 2),
        "resets_per_step": round(float(resets) / n_steps, 1),
    }
    if timing:  # the native engine's host side: MuJoCo's C step, and the copies around it
        row["native_step_s"] = round(timing["step_s"], 3)
        row["native_copy_s"] = round(timing["call_s"] - timing["step_s"], 3)
    if profile is not None:
        try:
            row["profile"] = profile_step(jax.jit(start), jax.jit(step), profile,
                                          f"one env step of {n_worlds:,} worlds, {variant}")
        except Exception as exc:  # noqa: BLE001 - the timed row stands without its profile
            row["profile"] = {"error": str(exc).splitlines()[0][:160]}
    return row


def engine_label(env) -> str:
    """"mjx", or "native/Nt" with the native engine's thread count."""
    if env.engine_name == "mjx":
        return "mjx"
    return f"native/{env.engine.nthread}t"


def peak_gib(stats: dict | None) -> float | None:
    """The device's peak bytes in use in GiB, or None where the backend reports none (CPU)."""
    if not stats or "peak_bytes_in_use" not in stats:
        return None
    return round(stats["peak_bytes_in_use"] / 2**30, 2)


def profile_step(start, step, out_dir: Path, what: str) -> dict:
    """Trace one call of `step(state, reach)` on `start(key)`'s output into `out_dir`, after
    compiling it and running it once untraced, and summarize the trace: the top ten ops with
    their jax ops and source lines, the traced call's wall time (`step_ms`, the profiler's
    overhead included) and `compile_s` (the start state built, the step compiled and run
    once). The summary is also written to
    `out_dir`/summary.json and its table to `out_dir`/summary.md."""
    t0 = time.perf_counter()
    state, reach = jax.block_until_ready(start(jax.random.PRNGKey(2)))
    compiled = step.lower(state, reach).compile()
    state = jax.block_until_ready(compiled(state, reach))
    compile_s = time.perf_counter() - t0
    out_dir.mkdir(parents=True, exist_ok=True)
    with jax.profiler.trace(str(out_dir), create_perfetto_trace=True):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(state, reach))
        step_s = time.perf_counter() - t0
    trace = find_trace(out_dir)
    summary = annotate(summarize_trace(load_trace(trace)), hlo_sources(compiled.as_text()))
    summary = {"what": what, "step_ms": round(1e3 * step_s, 3), "compile_s": round(compile_s, 1),
               "trace": str(trace), **summary}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    (out_dir / "summary.md").write_text(markdown(summary, what) + "\n")
    return {k: v for k, v in summary.items() if k != "threads"}


def profile_dir(root: Path, n_worlds: int, variant: str) -> Path:
    """Where one row's trace goes: root/<worlds>-<variant>, the variant's "/" as "@"."""
    return root / f"{n_worlds}-{variant.replace('/', '@')}"


def _gib(value) -> str:
    return "n/a" if value is None else str(value)


def _share(r, key) -> str:
    return f"{100 * r[key] / r['run_s']:.0f}%" if key in r else ""


COLUMNS = [
    ("engine", lambda r: r.get("engine", "mjx")),
    ("render", lambda r: r["render"]),
    ("env steps/s", lambda r: f"{r['env_steps_per_s']:,.0f}"),
    ("physics steps/s", lambda r: f"{r['physics_steps_per_s']:,.0f}"),
    ("ms per step", lambda r: f"{1e3 * r['run_s'] / r['steps']:.1f}"),
    ("program GiB", lambda r: _gib(r["program_gib"])),
    ("peak GiB", lambda r: _gib(r.get("peak_gib"))),
    ("compile s", lambda r: str(r["compile_s"])),
    ("resets/step", lambda r: str(r["resets_per_step"])),
    ("native C step", lambda r: _share(r, "native_step_s")),
    ("native copies", lambda r: _share(r, "native_copy_s")),
    ("image", lambda r: r.get("image", "")),
    ("cameras", lambda r: r.get("cameras", "static")),
]


def print_ratios(rows: list[dict]) -> None:
    """native / mjx env steps per second for each (worlds, variant) measured on both."""
    mjx = {(r["worlds"], r["variant"]): r["env_steps_per_s"] for r in rows
           if r.get("engine", "mjx") == "mjx" and "error" not in r}
    lines = [f"| {r['worlds']} | {r['variant']} | {r['engine']} | "
             f"{r['env_steps_per_s'] / mjx[r['worlds'], r['variant']]:.1f}x |"
             for r in rows if r.get("engine", "mjx") != "mjx" and "error" not in r
             and (r["worlds"], r["variant"]) in mjx]
    if lines:
        print("\n| worlds | variant | engine | native / mjx |\n|---:|---|---|---:|")
        print("\n".join(lines))


def print_profiles(rows: list[dict]) -> None:
    """Each profiled row's top-ten table (or its profiling error), after the throughput table."""
    for r in rows:
        prof = r.get("profile")
        if prof is None:
            continue
        print()
        if "error" in prof:
            print(f"profile of {r['worlds']} worlds, {r['variant']}: failed ({prof['error']})")
        else:
            print(f"traced call: {prof['step_ms']:.1f} ms wall (profiler on), "
                  f"step compiled in {prof['compile_s']} s; trace {prof['trace']}")
            print(markdown(prof, prof["what"]))


def merge_reports(reports: list[dict]) -> tuple[str, list[dict]]:
    """The rows of several `--out` reports as one list, each variant's rows together in the
    order the variants first appear and by world count within one, under the reports'
    distinct device lines joined by "; "."""
    headers = list(dict.fromkeys(r["header"] for r in reports))
    rows = [row for r in reports for row in r["rows"]]
    order = {v: i for i, v in enumerate(dict.fromkeys(row["variant"] for row in rows))}
    rows.sort(key=lambda row: (order[row["variant"]], row["worlds"]))
    return "; ".join(headers), rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--image", type=int, nargs="+", default=[64],
                        help="image sides to time (each a row)")
    parser.add_argument("--cameras", nargs="+", default=["static"], choices=CAMERAS,
                        help="EnvConfig.cameras to time: static, wrist (the D405 on the "
                             "gripper, drawn whole each step), both")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), type=_variant,
                        help="names as in VARIANTS: contacts+option+.../render_method")
    parser.add_argument("--engine", nargs="+", default=["auto"], choices=engine_lib.ENGINES,
                        help="the physics engines to time (several: the ratio is printed)")
    parser.add_argument("--threads", type=int, nargs="+", default=[0],
                        help="the native engine's thread counts (0: every core)")
    parser.add_argument("--reference", action="store_true", help="also time the PyBullet env")
    parser.add_argument("--profile", type=Path, metavar="DIR",
                        help="trace one env step of each variant at the largest world count here")
    parser.add_argument("--tables", type=Path, nargs="+", metavar="FILE",
                        help="print the tables of these --out files, run nothing")
    parser.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = parser.parse_args(argv)

    if args.tables:
        header, rows = merge_reports([json.loads(p.read_text()) for p in args.tables])
        print_table(header, rows, COLUMNS)
        print_ratios(rows)
        print_profiles(rows)
        if args.out:
            args.out.write_text(json.dumps({"header": header, "rows": rows}, indent=1))
        return 0

    pool = designs.training_pool(100).designs
    header = device_header()
    print(header, flush=True)
    largest = max(args.worlds)

    engines = [(e, t) for e in dict.fromkeys(engine_lib.resolve(e) for e in args.engine)
               for t in (args.threads if e == "native" else [0])]
    rows = []
    for eng, threads in engines:
        def row(n, cell, eng=eng, threads=threads):
            size, cams, v = cell.split("|")
            prof = (profile_dir(args.profile, n, v) if args.profile and n == largest
                    and eng == engines[0][0] else None)
            return measure(pool, n, args.steps, int(size), v, prof, eng, threads, cams)

        # one row per image side and cameras too, carried in the variant's name for the loop
        grid = [f"{size}|{cams}|{v}" for size in args.image for cams in args.cameras
                for v in args.variants]
        rows += run_variants(args.worlds, grid, row)
    ref = None
    if args.reference:
        try:
            ref = {cam: measure_reference(200, render_camera=cam) for cam in (False, True)}
        except ImportError as exc:
            print(f"reference env not available ({exc})", file=sys.stderr)

    print_table(header, rows, COLUMNS)
    print_ratios(rows)
    print_profiles(rows)
    done = [r for r in rows if "error" not in r]
    if ref is not None:
        best = {img: max(r["env_steps_per_s"] for r in done if (r["image"] != "none") == img)
                for img in (False, True)}
        for cam in (False, True):
            print(f"PyBullet reference, 1 process, camera={cam}: {ref[cam]:,.0f} steps/s; "
                  f"MJX best / reference = {best[cam] / ref[cam]:.3g}x")
    if args.out:  # failed rows too: an out-of-memory at a size is a result
        report = {"header": header, "rows": rows, "reference": ref}
        args.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
