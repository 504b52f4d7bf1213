"""Where the physics step's time goes: `mjx.step` of the env's kinematic-contact model, varied.

    python benchmarks/physics_throughput.py --worlds 64 --steps 4                   # CPU
    python benchmarks/physics_throughput.py --worlds 4096 16384 32768 --steps 40    # on a GPU

The env's cheapest physics (`wall_contacts="kinematic"`: no contact pairs; the grasp weld, the
finger coupling and the joint limits are the only constraints) runs 8 MJX steps of 5 ms per
control step. Each variant below changes one thing about that model and times a jitted
`lax.scan` of `steps` vmapped `mjx.step` calls from the post-pick pose (each world's joints
nudged a little, so that the worlds are not identical), servos holding:

- `default`: the model as the env uses it (Euler, Newton, 20 iterations / 10 line-search),
- `fusestatic`: compiled with MuJoCo's `fusestatic` (`model.load_model(fuse_static=True)`):
  base_link, flange and tool0, which have no joints, merged into their parents; the same
  dynamics, a tree 3 levels shallower (MJX's tree passes loop over levels),
- `solver-4`, `solver-2`, `solver-1`: the constraint solver capped at 4, 2 or 1 iterations (and
  line-search steps; on the CPU the expert places 16 of 16 unseen bricks exactly as with 20
  at 4 and 2, and 9 of 16 at 1, where the physics goes non-finite: benchmarks/RESULTS.md),
- `no-constraints`: the solver disabled altogether (not usable: the weld is what holds the
  brick; the lower bound on the solver's share),
- `no-wall-bodies`: the 18 mocap wall-brick bodies removed from the model (they only carry
  poses for the render and the analytic contact test; what the tree passes spend on them),
- `implicitfast-10ms`: implicitfast integration at 10 ms, so 4 steps make a control step
  (models/README.md: Euler at 10 ms rings),

and the table gives each as ms per physics step and as the env steps/s that its physics alone
would allow (control step = 40 ms of simulated time: 8 steps of 5 ms, or 4 of 10 ms).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks.common import device_header, print_table, run_variants
from bricklax.sim import model

CONTROL_DT = 0.04  # s of simulated time per env control step
VARIANTS = ("default", "fusestatic", "solver-4", "solver-2", "solver-1", "no-constraints",
            "no-wall-bodies", "implicitfast-10ms")


def _without_wall_bodies() -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(model.scene_path()))
    for pair in list(spec.pairs):
        spec.delete(pair)
    for body in [b for b in spec.bodies if b.name in model.WALL_BRICK_NAMES]:
        spec.delete(body)
    for key in list(spec.keys):  # their mocap poses no longer fit; qpos / ctrl are set below
        spec.delete(key)
    return spec.compile()


def build(variant: str) -> mujoco.MjModel:
    if variant == "no-wall-bodies":
        return _without_wall_bodies()
    m = copy.deepcopy(model.load_model(wall_pairs=False, held_pairs=False,
                                       fuse_static=variant == "fusestatic"))
    if variant.startswith("solver-"):
        m.opt.iterations = m.opt.ls_iterations = int(variant.split("-")[1])
    elif variant == "no-constraints":
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    elif variant == "implicitfast-10ms":
        m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        m.opt.timestep = 0.01
    elif variant not in ("default", "fusestatic"):
        raise ValueError(f"unknown variant {variant!r}")
    return m


def measure(variant: str, n_worlds: int, n_steps: int) -> dict:
    ref = model.load_model(wall_pairs=False, held_pairs=False)
    key = ref.key(model.POST_PICK_KEY)
    m = build(variant)
    d = mujoco.MjData(m)
    d.qpos[:] = key.qpos[: m.nq]
    d.ctrl[:] = key.ctrl[: m.nu]
    mujoco.mj_forward(m, d)
    mx = mjx.put_model(m, impl="jax")
    dx = mjx.put_data(m, d, impl="jax")
    noise = 0.01 * jax.random.normal(jax.random.PRNGKey(0), (n_worlds, 6))

    @jax.jit
    def run(noise):
        batch = jax.vmap(lambda e: dx.replace(qpos=dx.qpos.at[:6].add(e)))(noise)

        def body(b, _):
            return jax.vmap(lambda x: mjx.step(mx, x))(b), None

        batch, _ = jax.lax.scan(body, batch, None, length=n_steps)
        return batch.qpos.sum()

    t0 = time.perf_counter()
    jax.block_until_ready(run(noise))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(run(noise * 1.01))
    run_s = time.perf_counter() - t0
    ms = 1e3 * run_s / n_steps
    per_control = round(CONTROL_DT / float(m.opt.timestep))
    return {
        "worlds": n_worlds, "variant": variant, "steps": n_steps, "nbody": int(m.nbody),
        "dt_ms": 1e3 * float(m.opt.timestep), "finite": bool(np.isfinite(float(out))),
        "ms_per_physics_step": round(ms, 3),
        "physics_steps_per_s": round(n_worlds / (run_s / n_steps), 1),
        "env_steps_per_s_physics_only": round(n_worlds / (per_control * ms / 1e3), 1),
        "compile_s": round(compile_s, 1),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, nargs="+", default=[64])
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = p.parse_args(argv)
    header = device_header()
    print(header, flush=True)
    rows = run_variants(args.worlds, args.variants, lambda n, v: measure(v, n, args.steps))
    print_table(header, rows, [
        ("bodies", lambda r: str(r["nbody"])),
        ("dt ms", lambda r: f"{r['dt_ms']:g}"),
        ("ms per physics step", lambda r: str(r["ms_per_physics_step"])),
        ("physics steps/s", lambda r: f"{r['physics_steps_per_s']:,.0f}"),
        ("env steps/s (physics alone)", lambda r: f"{r['env_steps_per_s_physics_only']:,.0f}"),
        ("compile s", lambda r: str(r["compile_s"])),
    ])
    if args.out:
        args.out.write_text(json.dumps({"header": header, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
