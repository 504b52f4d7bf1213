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
    d = data0.replace(mocap_pos=mocap_pos, mocap_quat=mocap_quat)
    return move_mocap(mj_model, d, ids.wall_bodies, ids.wall_mocap, ids.wall_geoms, wall_geom_rot)


def move_mocap(mj_model, data, bodies, rows, geoms, geom_rot):
    """`data` with the frames of the mocap root `bodies` (and their one geom each, `geom_rot`
    its fixed rotation) set from their rows of `data.mocap_pos` / `mocap_quat`."""
    pos, quat = data.mocap_pos[rows], data.mocap_quat[rows]
    rot = quat_to_matrix(quat)
    return data.replace(
        xpos=data.xpos.at[bodies].set(pos),
        xquat=data.xquat.at[bodies].set(quat),
        xmat=data.xmat.at[bodies].set(rot),
        geom_xpos=data.geom_xpos.at[geoms].set(
            pos + jnp.einsum("bij,bj->bi", rot, jnp.asarray(mj_model.geom_pos[geoms]))
        ),
        geom_xmat=data.geom_xmat.at[geoms].set(rot @ jnp.asarray(geom_rot)),
    )


def parked_positions() -> np.ndarray:
    """Where unplaced wall bricks wait (N_WALL_BRICKS, 3): `cell.WALL_PARK`, below the floor,
    spread out, never seen or touched (a copy)."""
    return cell.WALL_PARK.copy()
