"""The env's cameras: which ones its image holds, each one's rays and depth range, and what makes
them imperfect (`Uncertainty`): a pose jitter drawn per episode, and per image Gaussian depth and
RGB noise and depth dropout. Pure functions of arrays and settings; `sensor.ImageSensor` draws the
env's images with them.

A camera's image is (H, W, 4) uint8, RGB and depth linear over its own depth range
(`render.to_uint8_image`); with `EnvConfig.cameras == "both"` the static camera's four channels
come first, then the wrist camera's. Depth byte 0 reads "no depth" (nearer than the range, or a
dropped-out pixel: a RealSense reports 0 there); 255 reads "at or beyond the far end".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell, render
from bricklax.sim.env_config import Uncertainty
from bricklax.sim.rotations import quat_to_matrix, rpy_to_quat

CHANNELS = 4  # per camera: R, G, B, depth
# the cameras of each EnvConfig.cameras choice, in the order their channels are stacked
NAMES = {"static": ("static",), "wrist": ("wrist",), "both": ("static", "wrist")}
DEPTH_RANGES = {"static": render.STATIC_DEPTH, "wrist": render.WRIST_DEPTH}
NOISE_KEY = 3  # the per-image noise keys: fold_in(info["rng"], NOISE_KEY), then the step


def names(cameras: str) -> tuple[str, ...]:
    """The cameras `EnvConfig.cameras` puts into the image, in channel order."""
    if cameras not in NAMES:
        raise ValueError(f"cameras = {cameras!r} is not one of {', '.join(map(repr, NAMES))}")
    return NAMES[cameras]


def camera_rays(name: str, height: int, width: int) -> render.CameraRays:
    """The static D456's square-pixel rays (58 deg vertical), or the wrist D405's whole
    87 x 58 deg (cell.py) resized into H x W."""
    if name == "static":
        return render.camera_rays(height, width)
    return render.camera_rays(height, width, cell.WRIST_CAMERA_FOVY_DEG,
                              cell.WRIST_CAMERA_FOVX_DEG)


def jitters(u: Uncertainty) -> bool:
    """Whether the cameras' poses are jittered per episode."""
    return bool(u.camera_jitter or u.camera_jitter_deg)


def noisy(u: Uncertainty) -> bool:
    """Whether the images carry noise or dropout."""
    return bool(u.depth_noise or u.depth_dropout or u.rgb_noise)


def draw_jitter(rng: jax.Array, n_cameras: int, u: Uncertainty) -> jax.Array:
    """(n_cameras, 6) float32: each camera's position offset (m, world axes) and rotation (rad,
    roll-pitch-yaw about its own axes), uniform in +-camera_jitter, +-camera_jitter_deg."""
    scale = np.array([u.camera_jitter] * 3 + [np.deg2rad(u.camera_jitter_deg)] * 3, np.float32)
    return jax.random.uniform(rng, (n_cameras, 6), jnp.float32, -1.0, 1.0) * scale


def jittered_pose(pos, xmat, jitter):
    """A camera pose (pos (..., 3), xmat (..., 3, 3) camera -> world) moved by jitter (..., 6)
    (`draw_jitter`'s rows)."""
    turn = quat_to_matrix(rpy_to_quat(jitter[..., 3:]))
    return pos + jitter[..., :3], jnp.matmul(xmat, turn)


def noise_key(rng: jax.Array, step, index: int) -> jax.Array:
    """The key of camera `index`'s noise at an episode's `step`, derived from the world's key
    without consuming it."""
    key = jax.random.fold_in(jax.random.fold_in(rng, NOISE_KEY), step)
    return jax.random.fold_in(key, index)


def add_noise(image, key: jax.Array, u: Uncertainty, depth_range):
    """One camera's (H, W, 4) uint8 image with its noise: RGB plus Gaussian noise of std
    `rgb_noise`; each depth that reads something (0 < byte < 255) times 1 + N(0, depth_noise)
    (stereo depth error grows with the depth); then a `depth_dropout` fraction of the pixels
    read no depth (byte 0). Only the parts that `u` switches on are drawn."""
    k_rgb, k_depth, k_drop = jax.random.split(key, 3)
    rgb, depth_byte = image[..., :3], image[..., 3]
    if u.rgb_noise:
        noise = u.rgb_noise * jax.random.normal(k_rgb, rgb.shape, jnp.float32)
        rgb = _to_byte(rgb.astype(jnp.float32) / 255.0 + noise)
    if u.depth_noise:
        near, far = depth_range
        depth = render.depth_from_uint8(depth_byte, depth_range)
        depth = depth * (1.0 + u.depth_noise * jax.random.normal(k_depth, depth.shape))
        reads = (depth_byte > 0) & (depth_byte < 255)
        depth_byte = jnp.where(reads, _to_byte((depth - near) / (far - near)), depth_byte)
    if u.depth_dropout:
        dropped = jax.random.bernoulli(k_drop, u.depth_dropout, depth_byte.shape)
        depth_byte = jnp.where(dropped, jnp.uint8(0), depth_byte)
    return jnp.concatenate([rgb, depth_byte[..., None]], axis=-1)


def _to_byte(x01):
    """As `render.to_uint8_image` encodes a channel: round(clip(x, 0, 1) * 255)."""
    return jnp.round(jnp.clip(x01, 0.0, 1.0) * 255.0).astype(jnp.uint8)

