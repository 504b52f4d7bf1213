"""Penetration depth of two oriented boxes by the separating-axis test, in jax.numpy.

Hand-written because MJX's box-box collision builds a full contact manifold (up to 8 points per
pair, every pair, every substep) when the environment only needs "how deep do these boxes
overlap": the 15-axis separating-axis test gives that depth exactly for boxes, for a few hundred
FLOPs per pair.
"""

from __future__ import annotations

import jax.numpy as jnp

_EPS = 1e-9


def box_penetration(pos_a, rot_a, half_a, pos_b, rot_b, half_b):
    """Overlap depth of boxes a and b (positive: they interpenetrate that deep, in metres;
    negative: a lower bound on their separation along the best separating axis).

    pos (..., 3) centres, rot (..., 3, 3) rotation matrices (columns are the box axes in the
    world), half (3,) half extents. The depth is the smallest overlap of the two boxes'
    projections over the 15 candidate axes (3 + 3 face normals, 9 edge-edge cross products);
    cross products of near-parallel edges are skipped (they never separate more than a face).
    """
    pos_a, rot_a, pos_b, rot_b = (jnp.asarray(x) for x in (pos_a, rot_a, pos_b, rot_b))
    batch = jnp.broadcast_shapes(
        pos_a.shape[:-1], rot_a.shape[:-2], pos_b.shape[:-1], rot_b.shape[:-2]
    )
    pos_a, pos_b = (jnp.broadcast_to(p, batch + (3,)) for p in (pos_a, pos_b))
    rot_a, rot_b = (jnp.broadcast_to(r, batch + (3, 3)) for r in (rot_a, rot_b))
    axes_a = jnp.swapaxes(rot_a, -1, -2)  # (..., 3, 3) rows = box a's axes
    axes_b = jnp.swapaxes(rot_b, -1, -2)
    cross = jnp.cross(axes_a[..., :, None, :], axes_b[..., None, :, :])  # (..., 3, 3, 3)
    cross = cross.reshape(cross.shape[:-3] + (9, 3))
    norm = jnp.linalg.norm(cross, axis=-1, keepdims=True)
    valid_cross = norm[..., 0] > 1e-6
    cross = cross / jnp.maximum(norm, _EPS)
    axes = jnp.concatenate([axes_a, axes_b, cross], axis=-2)  # (..., 15, 3)
    valid = jnp.concatenate(
        [jnp.ones(valid_cross.shape[:-1] + (6,), bool), valid_cross], axis=-1
    )

    def radius(box_axes, half):  # projection half-length of a box on every axis
        return jnp.sum(jnp.abs(axes @ jnp.swapaxes(box_axes, -1, -2)) * half, axis=-1)

    gap = jnp.abs(jnp.sum(axes * (pos_b - pos_a)[..., None, :], axis=-1))
    overlap = radius(axes_a, half_a) + radius(axes_b, half_b) - gap
    return jnp.min(jnp.where(valid, overlap, jnp.inf), axis=-1)
