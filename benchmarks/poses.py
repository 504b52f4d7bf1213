"""Arm motions for the throughput benchmarks: where the arm is decides how much of the image
the moving geoms cover (and so what the render's culling saves), so a benchmark that only
holds the post-pick pose, over the pile and mostly out of view, would flatter it."""

from __future__ import annotations

import jax

from bricklax.expert.core import TcpIK, solve_placement
from bricklax.sim import env as E


def reach_actions(env: E.BrickEnv, states) -> jax.Array:
    """(n, 6) actions in [-1, 1]: each world's placement pose for its own target brick (the
    expert's IK from its current joints). Held as the command, the arm swings from the pile to
    the wall at the rated joint speeds and stays there (a world reset meanwhile keeps the old
    world's pose: what matters here is that the arm is over the wall, in view)."""
    ik = TcpIK(env)

    def one(data, info):
        q = data.qpos[env.ids.arm_qpos]
        _, q_place, _, _ = solve_placement(ik, q, info["target_pos"], info["target_quat"], data)
        return E.normalize_joints(q_place)

    return jax.vmap(one)(states.pipeline_state, states.info)


def reach_states(env: E.BrickEnv, key, n_worlds: int, steps: int = 15):
    """Batched env states `steps` control steps into `reach_actions`' swing (15: the arm
    over the wall, where the moving geoms cover the most of the image; benchmarks/RESULTS.md)."""

    @jax.jit
    def run(key):
        state = E.reset_batch(env, key, n_worlds)
        action = reach_actions(env, state)
        return jax.lax.fori_loop(0, steps, lambda _, s: E.step_batch(env, s, action), state)

    return run(key)
