"""Images per second of the RGB-D proxy: one pass over every geom against the layered render.

    python benchmarks/render_throughput.py --worlds 64 --repeats 3           # CPU
    python benchmarks/render_throughput.py --worlds 1024 4096 16384          # on a GPU

For each world count the worlds are reset (random designs and bricks of the training pool) and,
with `--pose reach` (the default), stepped 15 control steps into a swing of the arm from the
pile to its placement pose (`benchmarks.common.reach_states`), where the moving geoms cover the
most of the image; `--pose post-pick` keeps them just reset, the arm over the pile and mostly
out of view.
Each render variant is jitted over the whole batch, run once to compile, then timed over
`repeats` calls:

- `full`: every visible geom ray cast per pixel (`render.render_rgbd`, scans over geoms),
- `full-stacked`: the same with all geoms of a kind tested at once (`method="stacked"`),
- `static-layer`: the floor, pile, robot base and placed bricks alone (what a reset draws),
- `composite`: the moving geoms drawn over a cached static layer (what every env step draws),
  `composite-stacked` with the stacked tests,
- `static-layer-pallas`, `composite-pallas`: the same two through the fused Pallas kernel
  (`bricklax.sim.render_kernel`), with how many pixels differ from the scan's image;
  `composite-pallas-nocull` without the kernel's per-block culling, `composite-pallas-b1024`
  with 1,024-ray blocks instead of 256,
- `mjx.ray-depth`: depth only, through `mjx.ray` per pixel (the library's caster, for scale;
  `--mjx-ray-max` worlds at most, it is slow).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.common import device_header, print_table, reach_states, run_variants
from bricklax.sim import designs, render, render_kernel
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch
from bricklax.sim.env_config import EnvConfig

VARIANTS = ("full", "full-stacked", "static-layer", "static-layer-pallas", "composite",
            "composite-stacked", "composite-pallas", "composite-pallas-nocull",
            "composite-pallas-b1024", "mjx.ray-depth")
# a kernel variant and the scan variant whose image it must reproduce
_CHECKED = {"static-layer-pallas": "static-layer", "composite-pallas": "composite",
            "composite-pallas-nocull": "composite", "composite-pallas-b1024": "composite"}


def _renderers(env: E.BrickEnv):
    cam, sensor = env.ids.camera, env.sensor

    def poses(d):
        return d.geom_xpos, d.geom_xmat, d.cam_xpos[cam], d.cam_xmat[cam]

    def full(d, method):
        return render.to_uint8_image(
            *render.render_rgbd(sensor.render_scene, sensor.rays, *poses(d), method=method)
        )

    return {
        "full": lambda d, info: full(d, "scan"),
        "full-stacked": lambda d, info: full(d, "stacked"),
        "static-layer": lambda d, info: render.static_layer(
            sensor.static_scene, sensor.rays, *poses(d)).image,
        "static-layer-pallas": lambda d, info: render_kernel.static_layer(
            sensor.static_scene, sensor.rays, *poses(d)).image,
        "composite": lambda d, info: render.composite(
            sensor.dynamic_scene, info["static_layer"], sensor.rays, *poses(d)
        ),
        "composite-stacked": lambda d, info: render.composite(
            sensor.dynamic_scene, info["static_layer"], sensor.rays, *poses(d), method="stacked"
        ),
        "composite-pallas": lambda d, info: render_kernel.composite(
            sensor.dynamic_scene, info["static_layer"], sensor.rays, *poses(d)
        ),
        "composite-pallas-nocull": lambda d, info: render_kernel.composite(
            sensor.dynamic_scene, info["static_layer"], sensor.rays, *poses(d), cull=False
        ),
        "composite-pallas-b1024": lambda d, info: render_kernel.composite(
            sensor.dynamic_scene, info["static_layer"], sensor.rays, *poses(d), block_rays=1024
        ),
        "mjx.ray-depth": lambda d, info: render.render_depth_mjx(
            env.mjx_model, d, sensor.rays, *poses(d)[2:]
        ),
    }


POSES = ("reach", "post-pick")
_STATES = {}  # (n_worlds, pose) -> states, drawn once per sweep


def states_for(env: E.BrickEnv, n_worlds: int, pose: str):
    """The worlds to draw: 15 steps into the swing to the wall (`reach_states`), or just reset
    (the arm at the post-pick pose, over the pile, mostly out of view)."""
    if (n_worlds, pose) not in _STATES:
        key = jax.random.PRNGKey(0)
        _STATES[n_worlds, pose] = (
            reach_states(env, key, n_worlds) if pose == "reach"
            else jax.jit(lambda k: reset_batch(env, k, n_worlds))(key))
    return _STATES[n_worlds, pose]


def measure(env: E.BrickEnv, n_worlds: int, variant: str, repeats: int,
            pose: str = "reach") -> dict:
    state = states_for(env, n_worlds, pose)
    fn = _renderers(env)[variant]

    @jax.jit
    def draw(data, info, shift):
        # a different camera height per call, so no call can reuse the last one's result
        data = data.replace(cam_xpos=data.cam_xpos.at[..., 2].add(shift))
        img = jax.vmap(fn)(data, info)
        return jnp.sum(img.astype(jnp.float32))

    data, info = state.pipeline_state, state.info
    t0 = time.perf_counter()
    jax.block_until_ready(draw(data, info, 0.0))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(repeats):
        out = draw(data, info, 1e-4 * (i + 1))
    jax.block_until_ready(out)
    run_s = (time.perf_counter() - t0) / repeats
    # the geoms a variant draws follow from its name's first word
    scenes = {"full": env.sensor.render_scene, "static-layer": env.sensor.static_scene,
              "composite": env.sensor.dynamic_scene}
    scene = next((sc for prefix, sc in scenes.items() if variant.startswith(prefix)), None)
    agreement = {}
    if variant in _CHECKED:  # the kernel's image against the scan's, every pixel and channel
        want = _renderers(env)[_CHECKED[variant]]
        diff = jax.jit(lambda d, i: jnp.abs(jax.vmap(fn)(d, i).astype(jnp.int32)
                                            - jax.vmap(want)(d, i).astype(jnp.int32)))
        diff = diff(data, info)
        agreement = {"max_abs_diff": int(diff.max()),
                     "pixels_differing": round(float((diff.max(-1) > 0).mean()), 6)}
    return {
        "worlds": n_worlds,
        "variant": variant,
        "pose": pose,
        "image": f"{env.sensor.rays.height}x{env.sensor.rays.width}",
        "geoms": int(scene.geom_ids.shape[0]) if scene is not None else None,
        "ms_per_batch": round(1e3 * run_s, 2),
        "images_per_s": round(n_worlds / run_s, 1),
        "compile_s": round(compile_s, 1),
        **agreement,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, nargs="+", default=[64])
    p.add_argument("--image", type=int, default=64)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--mjx-ray-max", type=int, default=1024,
                   help="largest world count mjx.ray-depth is run at")
    p.add_argument("--pose", choices=POSES, default="reach",
                   help="where the arms are: swung over the wall (default) or at the pile")
    p.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = p.parse_args(argv)

    header = device_header() + f", arm pose: {args.pose}"
    print(header, flush=True)
    env = E.BrickEnv(designs.training_pool(100).designs,
                     EnvConfig(image_height=args.image, image_width=args.image,
                               wall_contacts="kinematic"))
    rows = run_variants(args.worlds, args.variants,
                        lambda n, v: measure(env, n, v, args.repeats, args.pose),
                        skip=lambda n, v: v == "mjx.ray-depth" and n > args.mjx_ray_max)
    print_table(header, rows, [
        ("geoms", lambda r: str(r["geoms"] or "")),
        ("images/s", lambda r: f"{r['images_per_s']:,.0f}"),
        ("ms per batch", lambda r: str(r["ms_per_batch"])),
        ("compile s", lambda r: str(r["compile_s"])),
        ("vs scan: max diff, pixels differing", lambda r: (
            f"{r['max_abs_diff']} / 255, {100 * r['pixels_differing']:.4f}%"
            if "max_abs_diff" in r else "")),
    ])
    if args.out:
        args.out.write_text(json.dumps({"header": header, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
