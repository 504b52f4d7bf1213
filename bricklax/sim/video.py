"""Frames and videos for a person to watch: the RGB-D proxy from any viewpoint, and file writers.

A `View` is a pinhole camera placed by eye, look-at point and up vector; `VIEWS` names the
ones used by the demo and the evaluator ("cell": the D456 the policy sees through, "oblique": a
3/4 view of arm, pile and wall). `frame` turns geom poses (MJX Data or MuJoCo C MjData
`geom_xpos`/`geom_xmat`) into a uint8 RGB image with `render.render_rgbd`, a sky behind
everything, a checkered floor and optional distance fog; it is jit-able with the view static.

Writers: `write_gif` (PIL), `write_strip` (one PNG contact sheet), `write_pngs` (a folder of
numbered PNGs) and `write_video`, which picks one by the path (.gif, .png, a folder, or .mp4
when imageio with ffmpeg is importable).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax.sim import cell, model, render

_SKY = np.array([0.62, 0.74, 0.86])  # background where no geom is hit
_FLOOR = np.array([0.52, 0.52, 0.50])  # the floor's albedo in videos (the model's is white)
_CHECKER = 0.5  # m, floor tile size
_FOG = np.array([0.80, 0.82, 0.85])


@dataclasses.dataclass(frozen=True)
class View:
    """A pinhole camera for videos: hashable, so a jitted `frame` can take it as static."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fovy_deg: float = 45.0
    height: int = 120
    width: int = 160

    def __post_init__(self):
        if self.height < 1 or self.width < 1:
            raise ValueError(f"View size must be positive, got {self.height} x {self.width}")
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"View.fovy_deg = {self.fovy_deg} is not in (0, 180)")
        forward = np.subtract(self.target, self.eye)
        if np.linalg.norm(forward) < 1e-9:
            raise ValueError("View.eye and View.target coincide: the camera has no direction")
        if np.linalg.norm(np.cross(forward, self.up)) < 1e-9 * np.linalg.norm(forward):
            raise ValueError("View.up is parallel to the viewing direction: pick another up")

    def resized(self, height: int, width: int | None = None) -> View:
        """The same view at another image size (width from the aspect ratio if not given)."""
        width = width if width is not None else round(height * self.width / self.height)
        return dataclasses.replace(self, height=int(height), width=int(width))

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(camera position (3,), rotation (3, 3) camera -> world), MuJoCo's convention: the
        camera looks along its -z axis, x to the right, y up."""
        eye = np.asarray(self.eye, float)
        z = eye - np.asarray(self.target, float)
        z /= np.linalg.norm(z)
        x = np.cross(self.up, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return eye, np.stack([x, y, z], axis=1)

    def project(self, points) -> np.ndarray:
        """Pixel (row, col) coordinates (..., 2), floats, of world points (..., 3) in front of
        the camera (the inverse of `render.camera_rays`: pixel centres at integer + 0.5)."""
        eye, rot = self.pose()
        p_cam = (np.asarray(points, float) - eye) @ rot
        focal = 0.5 * self.height / np.tan(0.5 * np.deg2rad(self.fovy_deg))
        depth = -p_cam[..., 2]
        col = 0.5 * self.width + focal * p_cam[..., 0] / depth
        row = 0.5 * self.height - focal * p_cam[..., 1] / depth
        return np.stack([row, col], axis=-1)


VIEWS = {
    # the cell's D456, straight down over the wall area (same pose and fovy as the MJCF camera)
    "cell": View(
        eye=tuple(cell.CAMERA_POSITION),
        target=(cell.CAMERA_POSITION[0], 0.0, 0.0),
        up=(0.0, 1.0, 0.0),
        fovy_deg=cell.CAMERA_FOVY_DEG,
        height=120,
        width=160,
    ),
    # 3/4 view from the front right: arm, pile (behind, at -y) and the wall all in frame
    "oblique": View(eye=(2.3, -2.0, 1.7), target=(0.4, -0.15, 0.55), fovy_deg=38.0),
    # close-up of the pile, for the scripted pick
    "pile": View(eye=(1.3, -2.1, 1.1), target=(0.0, -0.9, 0.35), fovy_deg=40.0),
}


def get_view(name: str, size: int | None = None) -> View:
    """A named view from `VIEWS`, optionally resized to `size` pixels high."""
    if name not in VIEWS:
        raise ValueError(f"unknown view {name!r}; choose one of {sorted(VIEWS)}")
    view = VIEWS[name]
    return view.resized(size) if size is not None else view


def video_scene(mj_model: mujoco.MjModel, geom_ids=None) -> render.RenderScene:
    """The render scene for videos: every visible primitive geom, the floor in grey."""
    scene = render.build_render_scene(mj_model, geom_ids)
    floor = model.scene_ids(mj_model).floor_geom
    is_floor = (scene.geom_ids == floor)[:, None]
    return scene.replace(rgb=jnp.where(is_floor, jnp.asarray(_FLOOR, jnp.float32), scene.rgb))


def _frame(scene: render.RenderScene, geom_xpos, geom_xmat, view: View, fog: bool = False):
    eye, rot = view.pose()
    rays = render.camera_rays(view.height, view.width, view.fovy_deg)
    geom_xpos = jnp.asarray(geom_xpos, jnp.float32)
    geom_xmat = jnp.asarray(geom_xmat, jnp.float32).reshape(-1, 3, 3)
    cam_pos, cam_mat = jnp.asarray(eye, jnp.float32), jnp.asarray(rot, jnp.float32)
    rgb, depth = render.render_rgbd(scene, rays, geom_xpos, geom_xmat, cam_pos, cam_mat)
    hit = jnp.any(rgb > 0.0, axis=-1, keepdims=True)  # shaded geoms are never exactly black

    # checker the floor where the pixel shows it: the floor plane's z-depth equals the image's
    d_world = rays.dirs @ cam_mat.T
    t_floor = -cam_pos[2] / jnp.where(d_world[..., 2] < -1e-9, d_world[..., 2], -1e-9)
    z_floor = jnp.clip(t_floor * (-rays.dirs[..., 2]), cell.DEPTH_MIN, cell.DEPTH_MAX)
    # ...and the colour is the floor's (beyond the depth clip every far pixel matches in depth)
    floor_lit = _FLOOR * (render.AMBIENT + render.DIFFUSE * max(0.0, -render.LIGHT_DIR[2]))
    is_floor_colour = jnp.all(jnp.abs(rgb - jnp.asarray(floor_lit, jnp.float32)) < 1e-3, axis=-1)
    on_floor = (jnp.abs(z_floor - depth) < 2e-3) & (d_world[..., 2] < 0) & is_floor_colour
    p = cam_pos[:2] + t_floor[..., None] * d_world[..., :2]
    tile = jnp.sum(jnp.floor(p / _CHECKER).astype(jnp.int32), axis=-1) % 2
    rgb = jnp.where((on_floor & (tile == 1))[..., None], rgb * 0.85, rgb)

    rgb = jnp.where(hit, rgb, jnp.asarray(_SKY, jnp.float32))
    if fog:  # distance cue: farther pixels fade toward a light grey
        w = ((depth - cell.DEPTH_MIN) / (cell.DEPTH_MAX - cell.DEPTH_MIN))[..., None] * 0.5
        rgb = jnp.where(hit, (1.0 - w) * rgb + w * jnp.asarray(_FOG, jnp.float32), rgb)
    return jnp.round(jnp.clip(rgb, 0.0, 1.0) * 255.0).astype(jnp.uint8)


@functools.partial(jax.jit, static_argnames=("view", "fog"))
def frame(scene: render.RenderScene, geom_xpos, geom_xmat, view: View, fog: bool = False):
    """uint8 (H, W, 3) image of the geoms at `geom_xpos` (ngeom, 3) and `geom_xmat` (ngeom, 9
    or 3 x 3) seen from `view`; jitted with `view` and `fog` static (one compile per view)."""
    return _frame(scene, geom_xpos, geom_xmat, view, fog)


def frames_batch(scene: render.RenderScene, geom_xpos, geom_xmat, view: View, fog: bool = False):
    """Frames of many poses at once: `geom_xpos` (T, ngeom, 3), `geom_xmat` (T, ngeom, 9)."""
    return _frames_batch(scene, jnp.asarray(geom_xpos), jnp.asarray(geom_xmat), view, fog)


@functools.partial(jax.jit, static_argnames=("view", "fog"))
def _frames_batch(scene, geom_xpos, geom_xmat, view, fog):
    return jax.lax.map(lambda pm: _frame(scene, pm[0], pm[1], view, fog), (geom_xpos, geom_xmat))


# --- writers ---------------------------------------------------------------------------------
def _as_frames(frames) -> list[np.ndarray]:
    frames = [np.asarray(f) for f in frames]
    if not frames:
        raise ValueError("no frames to write")
    shape = frames[0].shape
    for f in frames:
        if f.shape != shape or f.ndim != 3 or f.shape[-1] != 3:
            raise ValueError(f"frames must all be (H, W, 3), got {f.shape} and {shape}")
    return [f if f.dtype == np.uint8 else np.clip(f, 0, 255).astype(np.uint8) for f in frames]


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 12.5) -> Path:
    """Animated GIF, looping; fps is rounded to GIF's 10 ms delay units."""
    from PIL import Image

    frames = _as_frames(frames)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    duration = max(20, int(round(1000.0 / fps / 10.0)) * 10)
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=0,
        optimize=False,
        disposal=1,
    )
    return path


def write_strip(
    frames: Sequence[np.ndarray], path: str | Path, ncols: int = 8, max_frames: int | None = None
) -> Path:
    """One PNG contact sheet, frames in rows of `ncols` (evenly subsampled to `max_frames`)."""
    from PIL import Image

    frames = _as_frames(frames)
    if max_frames is not None and len(frames) > max_frames:
        pick = np.linspace(0, len(frames) - 1, max_frames).round().astype(int)
        frames = [frames[i] for i in pick]
    if ncols < 1:
        raise ValueError(f"ncols must be positive, got {ncols}")
    h, w, _ = frames[0].shape
    ncols = min(ncols, len(frames))
    nrows = -(-len(frames) // ncols)
    sheet = np.zeros((nrows * h, ncols * w, 3), np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, ncols)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = f
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(sheet).save(path)
    return path


def write_pngs(frames: Sequence[np.ndarray], folder: str | Path) -> Path:
    """frame_00000.png, frame_00001.png, ... in `folder` (created)."""
    from PIL import Image

    frames = _as_frames(frames)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        Image.fromarray(f).save(folder / f"frame_{i:05d}.png")
    return folder


def mp4_available() -> bool:
    """True when imageio with an ffmpeg backend can be imported."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def write_video(
    frames: Sequence[np.ndarray], path: str | Path, fps: float = 12.5, ncols: int = 8
) -> Path:
    """Write frames by the path: .gif (animated), .png (contact sheet), .mp4 (imageio +
    ffmpeg, when installed), or a path without a suffix (a folder of numbered PNGs)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return write_gif(frames, path, fps)
    if suffix == ".png":
        return write_strip(frames, path, ncols)
    if suffix == ".mp4":
        if not mp4_available():
            raise RuntimeError(
                "writing .mp4 needs imageio and imageio-ffmpeg, which are not installed; "
                "write a .gif, a .png strip or a folder of PNGs instead"
            )
        import imageio.v2 as imageio

        path.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(path, _as_frames(frames), fps=fps, macro_block_size=1)
        return path
    if suffix == "" or path.is_dir():
        return write_pngs(frames, path)
    raise ValueError(
        f"cannot tell the video format of {str(path)!r}: use .gif, .png, .mp4 or a folder name"
    )
