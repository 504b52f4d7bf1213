"""Pictures of what the two cameras see (docs/cameras.png): the expert places a few bricks of one
design, and the static D456's and the wrist D405's RGB and depth are drawn at the start (over
the pile), halfway and at the placement; a last column draws the placement again with the held
brick moved 2 cm along its length (its geom moved, as a grasp offset would put it).

    python benchmarks/diagnose/camera_views.py [--size 64] [--bricks 3 14] [--out docs/cameras.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bricklax.expert.core import BatchedExpert  # noqa: E402
from bricklax.sim import designs, render  # noqa: E402
from bricklax.sim import env as E  # noqa: E402
from bricklax.sim.batch import step_batch  # noqa: E402
from bricklax.sim.env_config import EnvConfig  # noqa: E402

OFFSET_M = 0.02  # the held brick moved this far along its length in the last column


def rollout(env, design, bricks):
    """Every step's (images (T, n, H, W, 8), data) of the expert placing `bricks` of `design`."""
    n = len(bricks)
    state = jax.jit(jax.vmap(env.reset_to))(
        jax.random.split(jax.random.PRNGKey(0), n), jnp.tile(jnp.asarray(design.params), (n, 1)),
        jnp.asarray(bricks))
    expert = BatchedExpert(env)
    step = jax.jit(lambda s, a: step_batch(env, s, a))
    states = [state]
    for _ in range(env.config.max_steps):
        state = step(state, expert(state))
        states.append(state)
        if bool(np.all(np.asarray(state.done))):
            break
    return states


def offset_images(env, state, along):
    """The "both" images of `state`'s worlds with each held brick's geom moved `along` m along
    its length (the static layer as it is: the held brick is a moving geom)."""
    g = env.ids.brick_held_geom

    def one(data, info):
        data = data.replace(geom_xpos=data.geom_xpos.at[g].add(data.geom_xmat[g][:, 0] * along))
        return env.observe(data, info)["image"]

    return np.asarray(jax.jit(jax.vmap(one))(state.pipeline_state, state.info))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--bricks", type=int, nargs="+", default=[3, 14])
    parser.add_argument("--out", type=Path, default=Path("docs/cameras.png"))
    args = parser.parse_args(argv)
    design = designs.Design("linear", 0.85, 0.0, 0.02)
    env = E.BrickEnv([design], EnvConfig(image_height=args.size, image_width=args.size,
                                         cameras="both", auto_reset=False))
    states = rollout(env, design, args.bricks)
    picks = {"start": states[0], "halfway": states[len(states) // 2], "placed": states[-1]}
    columns = [(name, np.asarray(s.obs["image"])) for name, s in picks.items()]
    columns.append((f"placed, brick {OFFSET_M * 100:.0f} cm along",
                    offset_images(env, states[-1], OFFSET_M)))
    rows = [("static RGB", lambda im: im[..., :3]),
            ("static depth", lambda im: render.depth_from_uint8(im[..., 3])),
            ("wrist RGB", lambda im: im[..., 4:7]),
            ("wrist depth", lambda im: render.depth_from_uint8(im[..., 7], render.WRIST_DEPTH))]
    n = len(args.bricks)
    fig, axes = plt.subplots(len(rows) * n, len(columns), figsize=(2.0 * len(columns), 2.0 * 4 * n))
    for b, brick in enumerate(args.bricks):
        for r, (label, channel) in enumerate(rows):
            for c, (title, images) in enumerate(columns):
                ax = axes[b * len(rows) + r, c]
                ax.imshow(np.asarray(channel(images[b])), cmap="viridis_r" if "depth" in label
                          else None, interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0 and b == 0:
                    ax.set_title(title, fontsize=8)
                if c == 0:
                    ax.set_ylabel(f"brick {brick}\n{label}", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
