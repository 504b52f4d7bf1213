"""The env's image sensor (`ImageSensor`): which cameras its image holds, their rays, the scenes
the ray caster draws, the one render method, the per-episode static layer, and the image of an
observation.

The camera models themselves (rays, depth ranges, pose jitter, noise) are pure functions in
`bricklax.sim.cameras`; the ray caster is `render` ("scan", "stacked") or `render_kernel`
("pallas"). The floor, the pile, the robot base and the (mocap) wall bricks stand still within
an episode: the static camera's view of them is drawn once at reset into `info["static_layer"]`
and the moving geoms over it every step (`render.composite`); the wrist camera moves with the
gripper and is drawn whole.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax.sim import cameras, render, render_kernel
from bricklax.sim.env_config import EnvConfig


def resolve_render_method(method: str, backend: str | None = None) -> str:
    """The ray caster that `EnvConfig.render_method` means on `backend` (default: jax's):
    "auto" is the fused Pallas kernel on a GPU, else "scan"."""
    if method != "auto":
        return method
    return "pallas" if (backend or jax.default_backend()) == "gpu" else "scan"


class ImageSensor:
    """The cameras of an `EnvConfig` on one compiled model: built once by the env, pure
    functions of one world's `Data` and `info` (or of batches where they say so)."""

    def __init__(self, config: EnvConfig, mj_model: mujoco.MjModel, ids):
        # the image's cameras in channel order; the static layer serves the static D456 only
        self.camera_names = cameras.names(config.cameras)
        self.camera_ids = {"static": ids.camera, "wrist": ids.wrist_camera}
        self.rays = cameras.camera_rays("static", config.image_height, config.image_width)
        self.wrist_rays = cameras.camera_rays("wrist", config.image_height, config.image_width)
        self.renders = config.render
        self.image_shape = config.image_shape
        self.uncertainty = config.uncertainty
        self.uses_static_layer = config.render and "static" in self.camera_names
        self.render_scene = render.build_render_scene(mj_model)
        # what stands still in an episode: welded to the world, or a mocap body (the wall)
        bodies = mj_model.geom_bodyid[np.asarray(self.render_scene.geom_ids)]
        is_static = (mj_model.body_weldid[bodies] == 0) | (mj_model.body_mocapid[bodies] >= 0)
        self.static_scene, self.dynamic_scene = render.split_scene(self.render_scene, is_static)
        self.render_method = resolve_render_method(config.render_method)

    def draw_jitter(self, rng: jax.Array) -> dict[str, jax.Array]:
        """An episode's {"camera_jitter": (n_cameras, 6)} (`cameras.draw_jitter`) for its info
        where the cameras are jittered, else {}."""
        if not cameras.jitters(self.uncertainty):
            return {}
        return {"camera_jitter": cameras.draw_jitter(rng, len(self.camera_names),
                                                     self.uncertainty)}

    def camera_pose(self, data, info, index: int = 0):
        """(position, camera-to-world matrix) of image camera `index`, its episode's jitter
        (info["camera_jitter"]) applied; data and info may carry batch axes."""
        cam = self.camera_ids[self.camera_names[index]]
        pos, xmat = data.cam_xpos[..., cam, :], data.cam_xmat[..., cam, :, :]
        if cameras.jitters(self.uncertainty):
            if info is None or "camera_jitter" not in info:
                raise ValueError("a jittered camera's pose needs the world's info (camera_jitter)")
            pos, xmat = cameras.jittered_pose(pos, xmat, info["camera_jitter"][..., index, :])
        return pos, xmat

    def image(self, data, info) -> jax.Array:
        """The observation's (H, W, 4 per camera) uint8 image, each camera's channels in turn;
        all zeros where the config does not render."""
        if not self.renders:
            return jnp.zeros(self.image_shape, jnp.uint8)
        images = [self.camera_image(data, info, i) for i in range(len(self.camera_names))]
        return images[0] if len(images) == 1 else jnp.concatenate(images, axis=-1)

    def camera_image(self, data, info, index: int) -> jax.Array:
        """Camera `index`'s (H, W, 4) uint8 image: the static one composited over the world's
        static layer (info["static_layer"]), the wrist one drawn whole (it moves with the
        gripper); with its noise where the uncertainty has some."""
        name = self.camera_names[index]
        poses = (data.geom_xpos, data.geom_xmat, *self.camera_pose(data, info, index))
        if name == "static" and self.render_method == "pallas":
            image = render_kernel.composite(self.dynamic_scene, info["static_layer"], self.rays,
                                            *poses)
        elif name == "static":
            image = render.composite(self.dynamic_scene, info["static_layer"], self.rays, *poses,
                                     method=self.render_method)
        else:
            image = self._render_whole(self.wrist_rays, cameras.DEPTH_RANGES[name], *poses)
        u = self.uncertainty
        if cameras.noisy(u):
            key = cameras.noise_key(info["rng"], info["env_steps"], index)
            image = cameras.add_noise(image, key, u, cameras.DEPTH_RANGES[name])
        return image

    def static_layer(self, data, info=None) -> render.StaticLayer:
        """The image of what stands still in this world's episode (floor, pile, robot base,
        placed bricks) and each ray's distance to it, seen by the static camera (its jitter
        read from `info`)."""
        return self.static_layer_from(data.geom_xpos, data.geom_xmat,
                                      *self.camera_pose(data, info, 0))

    def static_layer_from(self, geom_xpos, geom_xmat, cam_pos, cam_xmat) -> render.StaticLayer:
        """`static_layer` from the poses alone (what `batch.refresh_static_layers` gathers)."""
        poses = (geom_xpos, geom_xmat, cam_pos, cam_xmat)
        if self.render_method == "pallas":
            return render_kernel.static_layer(self.static_scene, self.rays, *poses)
        return render.static_layer(self.static_scene, self.rays, *poses,
                                   method=self.render_method)

    def with_static_layer(self, data, info) -> dict:
        """`info` with this world's `static_layer` where the image uses one."""
        if not self.uses_static_layer:
            return info
        return {**info, "static_layer": self.static_layer(data, info)}

    def render_full(self, data, camera: str = "static") -> jax.Array:
        """The uint8 RGB-D image of `camera` ("static" or "wrist", at its mount: no jitter, no
        noise) with every geom ray cast in one pass (no static layer), by "scan" (or "stacked"
        where the sensor renders so): what `image` composites, for tests and benchmarks."""
        cam = self.camera_ids[camera]
        rays = self.rays if camera == "static" else self.wrist_rays
        method = "stacked" if self.render_method == "stacked" else "scan"
        return self._render_whole(rays, cameras.DEPTH_RANGES[camera], data.geom_xpos,
                                  data.geom_xmat, data.cam_xpos[cam], data.cam_xmat[cam],
                                  method=method)

    def _render_whole(self, rays, depth_range, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                      method: str | None = None):
        """The uint8 RGB-D image of every geom ray cast in one pass: through the Pallas kernel
        where `method` (default: the sensor's) is "pallas" (its static layer drawn over
        nothing), else `render.render_rgbd`."""
        poses = (geom_xpos, geom_xmat, cam_pos, cam_xmat)
        method = self.render_method if method is None else method
        if method == "pallas":
            return render_kernel.static_layer(self.render_scene, rays, *poses,
                                              depth_range=depth_range).image
        rgb, depth = render.render_rgbd(self.render_scene, rays, *poses, method=method,
                                        depth_range=depth_range)
        return render.to_uint8_image(rgb, depth, depth_range)
