"""The env's cameras: which ones its image holds, each one's rays and depth range, and what makes
them imperfect (`Uncertainty`): a pose jitter drawn per episode, and per image Gaussian depth and
RGB noise and depth dropout.

A camera's image is (H, W, 4) uint8, RGB and depth linear over its own depth range
(`render.to_uint8_image`); with `EnvConfig.cameras == "both"` the static camera's four channels
come first, then the wrist camera's. Depth byte 0 reads "no depth" (nearer than the range, or a
dropped-out pixel: a RealSense reports 0 there); 255 reads "at or beyond the far end".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell, render, render_kernel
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


# --- the env's images (`env` a BrickEnv: its ids, rays, scenes, render method, config) ------


def camera_pose(env, data, info, index: int):
    """(position, camera-to-world matrix) of `env`'s image camera `index`, its episode's jitter
    (info["camera_jitter"]) applied; data and info may carry batch axes."""
    name = env.camera_names[index]
    cam = env.ids.camera if name == "static" else env.ids.wrist_camera
    pos, xmat = data.cam_xpos[..., cam, :], data.cam_xmat[..., cam, :, :]
    if jitters(env.config.uncertainty):
        if info is None or "camera_jitter" not in info:
            raise ValueError("a jittered camera's pose needs the world's info (camera_jitter)")
        pos, xmat = jittered_pose(pos, xmat, info["camera_jitter"][..., index, :])
    return pos, xmat


def camera_image(env, data, info, index: int):
    """Camera `index`'s (H, W, 4) uint8 image: the static one composited over the world's static
    layer (info["static_layer"]), the wrist one drawn whole (it moves with the gripper); with
    its noise where the uncertainty has some."""
    name = env.camera_names[index]
    poses = (data.geom_xpos, data.geom_xmat, *camera_pose(env, data, info, index))
    if name == "static" and env.render_method == "pallas":
        image = render_kernel.composite(env.dynamic_scene, info["static_layer"], env.rays, *poses)
    elif name == "static":
        image = render.composite(env.dynamic_scene, info["static_layer"], env.rays, *poses,
                                 method=env.render_method)
    else:
        image = render_whole(env, env.wrist_rays, DEPTH_RANGES[name], *poses)
    u = env.config.uncertainty
    if noisy(u):
        key = noise_key(info["rng"], info["env_steps"], index)
        image = add_noise(image, key, u, DEPTH_RANGES[name])
    return image


def render_whole(env, rays, depth_range, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                 method: str | None = None):
    """The uint8 RGB-D image of every geom of `env`'s scene ray cast in one pass: through the
    Pallas kernel where the env renders with it (its static layer drawn over nothing), else
    `render.render_rgbd` by `method` (default: the env's)."""
    poses = (geom_xpos, geom_xmat, cam_pos, cam_xmat)
    method = env.render_method if method is None else method
    if method == "pallas":
        return render_kernel.static_layer(env.render_scene, rays, *poses,
                                          depth_range=depth_range).image
    rgb, depth = render.render_rgbd(env.render_scene, rays, *poses, method=method,
                                    depth_range=depth_range)
    return render.to_uint8_image(rgb, depth, depth_range)


def render_full(env, data, camera: str = "static"):
    """`camera`'s image at its mount (no jitter, no noise), every geom in one pass, by "scan"
    (or "stacked" where the env renders so): what `BrickEnv.render_full` returns."""
    cam = env.ids.camera if camera == "static" else env.ids.wrist_camera
    rays = env.rays if camera == "static" else env.wrist_rays
    method = "stacked" if env.render_method == "stacked" else "scan"
    return render_whole(env, rays, DEPTH_RANGES[camera], data.geom_xpos, data.geom_xmat,
                        data.cam_xpos[cam], data.cam_xmat[cam], method=method)
