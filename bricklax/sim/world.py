"""The reset data of a world: the post-pick data with the wall bricks moved to their poses, and
where the unplaced wall bricks wait. Pure functions of the compiled model and its ids, so that a
reset costs a few scatters instead of an `mjx.forward` (which the auto-reset would pay in every
world at every step)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell
from bricklax.sim.rotations import quat_to_matrix


def place_wall(mj_model, ids, data0, wall_geom_rot, mocap_pos, mocap_quat):
    """`data0` (the post-pick data) with the wall bricks moved: the wall bodies are mocap roots,
    so their body and geom frames are the mocap poses (composed with the geoms' fixed offsets,
    `wall_geom_rot` their rotations) and nothing else in the forward kinematics changes;
    contacts and constraint rows are recomputed by the next `mjx.step` (tests check that this
    equals an `mjx.forward`)."""
    rot = quat_to_matrix(mocap_quat[ids.wall_mocap])
    geom_rot = jnp.asarray(wall_geom_rot)
    d = data0
    return d.replace(
        mocap_pos=mocap_pos,
        mocap_quat=mocap_quat,
        xpos=d.xpos.at[ids.wall_bodies].set(mocap_pos[ids.wall_mocap]),
        xquat=d.xquat.at[ids.wall_bodies].set(mocap_quat[ids.wall_mocap]),
        xmat=d.xmat.at[ids.wall_bodies].set(rot),
        geom_xpos=d.geom_xpos.at[ids.wall_geoms].set(
            mocap_pos[ids.wall_mocap]
            + jnp.einsum("bij,bj->bi", rot, jnp.asarray(mj_model.geom_pos[ids.wall_geoms]))
        ),
        geom_xmat=d.geom_xmat.at[ids.wall_geoms].set(rot @ geom_rot),
    )


def parked_positions() -> np.ndarray:
    """Where unplaced wall bricks wait: below the floor, spread out, never seen or touched."""
    x = np.arange(cell.N_WALL_BRICKS) * 0.5 - 4.0
    return np.stack([x, np.full_like(x, 6.0), np.full_like(x, -2.0)], axis=-1)
