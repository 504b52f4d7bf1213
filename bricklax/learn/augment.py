"""Image augmentation for the regression: random shifts of a batch of images (DrQ's "random
shift", Yarats et al. 2021), written here because none of the project's libraries has it for
JAX arrays. Pure function of (key, images); the labels are unchanged, so the policy learns an
answer that does not hang on the exact pixel an edge falls on (the MJX proxy's ray caster and
PyBullet's rasteriser disagree on 1.5-3% of the pixels, at object edges: RESULTS.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def random_shift(key: jax.Array, images: jax.Array, pad: int) -> jax.Array:
    """Each image of (B, H, W, C) shifted by its own integer offset in [-pad, pad] on both
    axes, the border pixels repeated into the gap; pad = 0 returns the batch unchanged."""
    if pad < 0:
        raise ValueError(f"random_shift pad = {pad} must be >= 0")
    if pad == 0:
        return images
    b, h, w, _ = images.shape
    padded = jnp.pad(images, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    offsets = jax.random.randint(key, (b, 2), 0, 2 * pad + 1)

    def crop(image, offset):
        return jax.lax.dynamic_slice(image, (offset[0], offset[1], 0), (h, w, image.shape[-1]))

    return jax.vmap(crop)(padded, offsets)
