"""The D456-like RGB-D proxy: analytic ray casting against the scene's primitive geoms, in JAX.

Hand-written rather than `mjx.ray` per pixel because the cell is made of boxes, capsules and a
plane only: one closed-form test per (ray, geom) pair, vectorised over all pixels and geoms at
once, with the winning geom's normal recovered from the hit point for Lambertian shading.
`render_depth_mjx` is the `mjx.ray` version of the same depth image, kept for cross-checks and
the throughput benchmark.

Camera convention (MuJoCo's): the camera looks along its -z axis, x to the right, y up. Depth is
z-depth (distance along the optical axis, as a RealSense reports it), clipped to the camera's
depth range: `depth_range`, (cell.DEPTH_MIN, cell.DEPTH_MAX) for the static D456 unless given
(the wrist D405's is WRIST_DEPTH); the uint8 encoding is linear over the same range.
"""

from __future__ import annotations

from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax.sim import cell

PLANE, BOX, CAPSULE, SPHERE = 0, 1, 2, 3
_KINDS = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): PLANE,
    int(mujoco.mjtGeom.mjGEOM_BOX): BOX,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): CAPSULE,
    int(mujoco.mjtGeom.mjGEOM_SPHERE): SPHERE,
}
# shading: ambient + diffuse * max(0, n . -LIGHT_DIR); the PyBullet reference uses the same light
LIGHT_DIR = np.array([0.3, 0.2, -1.0]) / np.linalg.norm([0.3, 0.2, -1.0])  # travelling direction
AMBIENT, DIFFUSE = 0.35, 0.65
_FAR = 1e6
STATIC_DEPTH = (cell.DEPTH_MIN, cell.DEPTH_MAX)  # the D456 above the wall
WRIST_DEPTH = (cell.WRIST_DEPTH_MIN, cell.WRIST_DEPTH_MAX)  # the D405 on the gripper


@flax.struct.dataclass
class RenderScene:
    """The geoms the proxy sees: ids into Data.geom_xpos/xmat, kind, size and colour, sorted by
    kind; `counts` (static, not traced) says how many of each of PLANE, BOX, CAPSULE, SPHERE,
    so that each geom runs its own kind's ray test only."""

    geom_ids: jnp.ndarray  # (G,) int32
    kind: jnp.ndarray  # (G,) int32, PLANE/BOX/CAPSULE/SPHERE, non-decreasing
    size: jnp.ndarray  # (G, 3) MuJoCo geom_size
    rgb: jnp.ndarray  # (G, 3) albedo in [0, 1]
    counts: tuple = flax.struct.field(pytree_node=False, default=())


class CameraRays(NamedTuple):
    """Unit ray directions in the camera frame, one per pixel, from the top-left pixel."""

    dirs: jnp.ndarray  # (H, W, 3); the image size is the (static) shape

    @property
    def height(self) -> int:
        return self.dirs.shape[0]

    @property
    def width(self) -> int:
        return self.dirs.shape[1]

    @property
    def flat(self):
        return self.dirs.reshape(-1, 3)


def build_render_scene(mj_model: mujoco.MjModel, geom_ids=None) -> RenderScene:
    """Collect the plane/box/capsule/sphere geoms (all visible ones, each shape once, unless
    `geom_ids` is given)."""
    if geom_ids is None:
        geom_ids = [
            g for g in range(mj_model.ngeom)
            if int(mj_model.geom_type[g]) in _KINDS and _geom_rgba(mj_model, g)[3] > 0
        ]
        # a geom identical in shape and place to an earlier one (the gripper's visual and
        # collision boxes) can never be the nearest hit (ties keep the first): test it once
        seen, unique = set(), []
        for g in geom_ids:
            shape = (int(mj_model.geom_bodyid[g]), int(mj_model.geom_type[g]),
                     *np.round(mj_model.geom_size[g], 9), *np.round(mj_model.geom_pos[g], 9),
                     *np.round(mj_model.geom_quat[g], 9))
            if shape not in seen:
                seen.add(shape)
                unique.append(g)
        geom_ids = unique
    geom_ids = [int(g) for g in geom_ids]
    for g in geom_ids:
        if int(mj_model.geom_type[g]) not in _KINDS:
            name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
            raise ValueError(
                f"geom {name!r} has type {mujoco.mjtGeom(mj_model.geom_type[g]).name}; the RGB-D "
                "proxy renders planes, boxes, capsules and spheres only"
            )
    if not geom_ids:
        raise ValueError("the model has no plane, box, capsule or sphere geom to render")
    kinds = [_KINDS[int(mj_model.geom_type[g])] for g in geom_ids]
    order = sorted(range(len(geom_ids)), key=lambda i: kinds[i])  # stable: model order per kind
    geom_ids, kinds = [geom_ids[i] for i in order], [kinds[i] for i in order]
    return RenderScene(
        geom_ids=jnp.asarray(geom_ids, dtype=jnp.int32),
        kind=jnp.asarray(kinds, dtype=jnp.int32),
        counts=tuple(kinds.count(k) for k in (PLANE, BOX, CAPSULE, SPHERE)),
        size=jnp.asarray(mj_model.geom_size[geom_ids], dtype=jnp.float32),
        rgb=jnp.asarray([_geom_rgba(mj_model, g)[:3] for g in geom_ids], dtype=jnp.float32),
    )


def _geom_rgba(mj_model: mujoco.MjModel, g: int) -> np.ndarray:
    """The geom's albedo: its material's rgba, times the mean colour of the material's texture
    if it has one (the floor's checker: the proxy draws no texture, and a white floor would be
    an image no camera of this scene sees; PyBullet's floor is that mean colour)."""
    mat = int(mj_model.geom_matid[g])
    if mat < 0:
        return np.asarray(mj_model.geom_rgba[g])
    rgba = np.array(mj_model.mat_rgba[mat], dtype=np.float64)
    tex = next((int(t) for t in np.atleast_1d(mj_model.mat_texid[mat]) if t >= 0), -1)
    if tex >= 0:
        n = int(mj_model.tex_width[tex] * mj_model.tex_height[tex])
        ch = int(mj_model.tex_nchannel[tex])
        adr = int(mj_model.tex_adr[tex])
        texels = np.asarray(mj_model.tex_data[adr:adr + n * ch]).reshape(n, ch)[:, :3]
        rgba[:3] *= texels.mean(axis=0) / 255.0
    return rgba


def camera_rays(height: int, width: int, fovy_deg: float = cell.CAMERA_FOVY_DEG,
                fovx_deg: float | None = None) -> CameraRays:
    """Pinhole rays with MuJoCo's intrinsics: focal length from the vertical field of view, and
    square pixels; `fovx_deg` gives the horizontal field of view its own focal length instead
    (a sensor's whole 87 x 58 deg resized into any H x W, as the wrist D405's)."""
    if height < 1 or width < 1:
        raise ValueError(f"image size must be positive, got {height} x {width}")
    focal = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
    focal_x = focal if fovx_deg is None else 0.5 * width / np.tan(0.5 * np.deg2rad(fovx_deg))
    cols = (np.arange(width) + 0.5 - 0.5 * width) / focal_x
    rows = -(np.arange(height) + 0.5 - 0.5 * height) / focal
    x, y = np.meshgrid(cols, rows)
    dirs = np.stack([x, y, -np.ones_like(x)], axis=-1)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return CameraRays(jnp.asarray(dirs, dtype=jnp.float32))


def _safe(v):
    return jnp.where(jnp.abs(v) < 1e-12, jnp.where(v < 0, -1e-12, 1e-12), v)


# The ray tests take the ray origin o and unit direction d in the geom's frame, and the geom's
# size, as (x, y, z) tuples of arrays that broadcast together: (R,) rays against one geom (the
# scan), or (R, G) rays against G geoms of one kind at once (stacked). Written out per
# component, so that every test is elementwise and XLA fuses it whole. Each returns the
# distance along d to the first hit in front of the ray, _FAR on a miss.


def _t_box(size, o, d):
    """Slab test."""
    t_near = t_far = None
    for c in range(3):
        inv = 1.0 / _safe(d[c])
        t1, t2 = (-size[c] - o[c]) * inv, (size[c] - o[c]) * inv
        lo, hi = jnp.minimum(t1, t2), jnp.maximum(t1, t2)
        t_near = lo if t_near is None else jnp.maximum(t_near, lo)
        t_far = hi if t_far is None else jnp.minimum(t_far, hi)
    return jnp.where((t_near <= t_far) & (t_near > 0), t_near, _FAR)


def _t_plane(size, o, d):
    """Local z is the normal; seen from its front only; size 0 means infinite."""
    t_pl = -o[2] / _safe(d[2])
    inside = None
    for c in range(2):
        ok = (size[c] <= 0) | (jnp.abs(o[c] + t_pl * d[c]) <= size[c])
        inside = ok if inside is None else inside & ok
    return jnp.where((d[2] < 0) & (t_pl > 0) & inside, t_pl, _FAR)


def _t_sphere(radius, center_z, o, d):
    oc = (o[0], o[1], o[2] - center_z)
    bb = oc[0] * d[0] + oc[1] * d[1] + oc[2] * d[2]
    cc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - radius**2
    dd = bb * bb - cc
    t = -bb - jnp.sqrt(jnp.maximum(dd, 0.0))
    return jnp.where((dd >= 0) & (t > 0), t, _FAR)


def _t_capsule(size, o, d):
    """Cylinder wall along local z, then the two end spheres."""
    radius, half = size[0], size[1]
    a = d[0] ** 2 + d[1] ** 2
    b = o[0] * d[0] + o[1] * d[1]
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b * b - a * c
    t_cyl = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.maximum(a, 1e-12)
    z_cyl = o[2] + t_cyl * d[2]
    cyl_ok = (disc >= 0) & (a > 1e-12) & (t_cyl > 0) & (jnp.abs(z_cyl) <= half)
    t_cyl = jnp.where(cyl_ok, t_cyl, _FAR)
    return jnp.minimum(t_cyl, jnp.minimum(_t_sphere(radius, half, o, d),
                                          _t_sphere(radius, -half, o, d)))


_TESTS = {
    PLANE: _t_plane,
    BOX: _t_box,
    CAPSULE: _t_capsule,
    SPHERE: lambda size, o, d: _t_sphere(size[0], 0.0, o, d),
}


def _local_normal(kind, size, p_l):
    """Outward normal in the geom frame at a hit point p_l (vectors of the winning geoms)."""
    n_box = jnp.where(
        jnp.abs(p_l / jnp.maximum(size, 1e-9))
        >= jnp.max(jnp.abs(p_l / jnp.maximum(size, 1e-9)), axis=-1, keepdims=True),
        jnp.sign(p_l), 0.0,
    )
    n_plane = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), p_l.shape)
    axis_pt = jnp.stack(
        [jnp.zeros_like(p_l[..., 0])] * 2 + [jnp.clip(p_l[..., 2], -size[..., 1], size[..., 1])], -1
    )
    n_caps = p_l - axis_pt
    n = jnp.select(
        [kind[..., None] == PLANE, kind[..., None] == BOX, kind[..., None] == CAPSULE],
        [n_plane, n_box, n_caps], p_l,
    )
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)


NEAREST_METHODS = ("scan", "stacked")


def nearest_hit(scene: RenderScene, rays: CameraRays, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                method: str = "scan"):
    """Per ray, the distance to the nearest geom of `scene` and its index into the scene.

    Returns (t (R,) float32, _FAR on a miss; index (R,) int32; ties keep the earlier geom).
    Each geom runs only its own kind's test (the geoms are sorted by kind). `method`:
    "scan": one geom at a time, carrying the nearest hit (memory O(rays)); "stacked": all
    geoms of a kind at once as (rays, geoms) arrays reduced by min / argmin, which XLA can
    fuse into one pass over the rays (memory O(rays x geoms) where it does not)."""
    if method not in NEAREST_METHODS:
        raise ValueError(f"method must be one of {NEAREST_METHODS}, got {method!r}")
    if sum(scene.counts) != scene.geom_ids.shape[0]:
        raise ValueError("RenderScene.counts must count its geoms by kind (build_render_scene)")
    centers = geom_xpos[scene.geom_ids]  # (G, 3)
    mats = geom_xmat[scene.geom_ids]  # (G, 3, 3) local -> world
    d_world = rays.flat @ cam_xmat.T  # (R, 3)
    dw = (d_world[:, 0], d_world[:, 1], d_world[:, 2])
    n_rays = d_world.shape[0]
    t_best = jnp.full((n_rays,), _FAR, d_world.dtype)
    best = jnp.zeros((n_rays,), jnp.int32)

    def scan_kind(test):
        def nearest(carry, g):
            t_best, best = carry
            m = mats[g]
            o_l = m.T @ (cam_pos - centers[g])
            # the local directions d_world @ m written out, elementwise, so that they fuse
            # into the test instead of being materialised
            d_l = tuple(dw[0] * m[0, c] + dw[1] * m[1, c] + dw[2] * m[2, c] for c in range(3))
            t = test(tuple(scene.size[g]), tuple(o_l), d_l)
            closer = t < t_best
            return (jnp.where(closer, t, t_best), jnp.where(closer, g, best)), None

        return nearest

    start = 0
    for kind, count in zip((PLANE, BOX, CAPSULE, SPHERE), scene.counts, strict=True):
        if not count:
            continue
        if method == "scan":
            (t_best, best), _ = jax.lax.scan(
                scan_kind(_TESTS[kind]), (t_best, best), jnp.arange(start, start + count)
            )
        else:
            m = mats[start:start + count]  # (Gk, 3, 3)
            o_l = jnp.einsum("gji,gj->gi", m, cam_pos[None] - centers[start:start + count])
            d_l = tuple(dw[0][:, None] * m[:, 0, c] + dw[1][:, None] * m[:, 1, c]
                        + dw[2][:, None] * m[:, 2, c] for c in range(3))  # (R, Gk) each
            size = scene.size[start:start + count]
            t = _TESTS[kind](tuple(size[:, c] for c in range(3)),
                             tuple(o_l[:, c] for c in range(3)), d_l)
            t_kind = jnp.min(t, axis=1)
            closer = t_kind < t_best
            best = jnp.where(closer, start + jnp.argmin(t, axis=1).astype(jnp.int32), best)
            t_best = jnp.where(closer, t_kind, t_best)
        start += count
    return t_best, best


def shade(scene: RenderScene, rays: CameraRays, t_best, best, geom_xpos, geom_xmat, cam_pos,
          cam_xmat, depth_range=STATIC_DEPTH):
    """RGB (R, 3) in [0, 1] and z-depth (R,) clipped to `depth_range` of each ray's nearest hit
    (`nearest_hit`); a miss reads the range's far end."""
    centers = geom_xpos[scene.geom_ids][best]  # (R, 3)
    mats = geom_xmat[scene.geom_ids][best]  # (R, 3, 3)
    d_world = rays.flat @ cam_xmat.T
    hit = t_best < _FAR
    o_best = jnp.einsum("rji,rj->ri", mats, cam_pos[None] - centers)
    p_l = o_best + t_best[:, None] * jnp.einsum("rji,rj->ri", mats, d_world)
    n_local = _local_normal(scene.kind[best], scene.size[best], p_l)
    n_world = jnp.einsum("rij,rj->ri", mats, n_local)
    light = -n_world @ jnp.asarray(LIGHT_DIR, jnp.float32)
    brightness = AMBIENT + DIFFUSE * jnp.maximum(0.0, light)
    rgb = jnp.where(hit[:, None], scene.rgb[best] * brightness[:, None], 0.0)
    z_depth = t_best * (-rays.flat[:, 2])
    near, far = depth_range
    depth = jnp.clip(jnp.where(hit, z_depth, far), near, far)
    return rgb, depth


def render_rgbd(scene: RenderScene, rays: CameraRays, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                method: str = "scan", depth_range=STATIC_DEPTH):
    """One RGB-D image from geom poses (MJX Data.geom_xpos/xmat) and a camera pose.

    Returns (rgb (H, W, 3) float32 in [0, 1], depth (H, W) float32 metres, clipped to
    `depth_range`). `method`: as in `nearest_hit`.
    """
    t_best, best = nearest_hit(scene, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat, method)
    rgb, depth = shade(scene, rays, t_best, best, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                       depth_range)
    return rgb.reshape(rays.height, rays.width, 3), depth.reshape(rays.height, rays.width)


# --- layered rendering: what stands still is drawn once per episode ------------------------


def split_scene(scene: RenderScene, is_static) -> tuple[RenderScene, RenderScene]:
    """(static, dynamic) sub-scenes: `is_static` (G,) bool says which of `scene`'s geoms do not
    move within an episode (the floor, the pile, the robot base, the placed wall bricks). Each
    part stays sorted by kind, in the scene's order, so ties resolve as in the whole scene."""
    is_static = np.asarray(is_static, bool)
    kinds = np.asarray(scene.kind)
    if is_static.shape != kinds.shape:
        raise ValueError(f"is_static must have shape {kinds.shape}, got {is_static.shape}")

    def part(mask):
        if not mask.any():
            raise ValueError("both layers need at least one geom")
        k = kinds[mask]
        return RenderScene(
            geom_ids=scene.geom_ids[mask], kind=scene.kind[mask], size=scene.size[mask],
            rgb=scene.rgb[mask],
            counts=tuple(int((k == kind).sum()) for kind in (PLANE, BOX, CAPSULE, SPHERE)),
        )

    return part(is_static), part(~is_static)


class StaticLayer(NamedTuple):
    """The image of the static geoms alone, and each ray's distance to it: what `composite`
    draws the moving geoms over."""

    t: jnp.ndarray  # (R,) float32, ray distance to the nearest static hit (_FAR: none)
    image: jnp.ndarray  # (H, W, 4) uint8, as to_uint8_image


def static_layer(scene: RenderScene, rays: CameraRays, geom_xpos, geom_xmat, cam_pos,
                 cam_xmat, method: str = "scan", depth_range=STATIC_DEPTH) -> StaticLayer:
    t, best = nearest_hit(scene, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat, method)
    rgb, depth = shade(scene, rays, t, best, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                       depth_range)
    image = to_uint8_image(rgb.reshape(rays.height, rays.width, 3),
                           depth.reshape(rays.height, rays.width), depth_range)
    return StaticLayer(t, image)


def composite(dynamic: RenderScene, layer: StaticLayer, rays: CameraRays, geom_xpos, geom_xmat,
              cam_pos, cam_xmat, method: str = "scan", depth_range=STATIC_DEPTH):
    """The uint8 RGB-D image of the whole scene: the moving geoms ray cast and drawn where they
    are nearer than the static layer. Equal to `to_uint8_image(render_rgbd(whole scene))`
    except where a moving and a static geom are hit at exactly the same distance (there the
    static one is drawn). `method`: as in `nearest_hit`."""
    t, best = nearest_hit(dynamic, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat, method=method)
    rgb, depth = shade(dynamic, rays, t, best, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                       depth_range)
    moving = to_uint8_image(rgb.reshape(rays.height, rays.width, 3),
                            depth.reshape(rays.height, rays.width), depth_range)
    nearer = (t < layer.t).reshape(rays.height, rays.width, 1)
    return jnp.where(nearer, moving, layer.image)


def render_depth_mjx(mjx_model, mjx_data, rays: CameraRays, cam_pos, cam_xmat, geomgroup=()):
    """The same z-depth image through `mjx.ray`, one call per pixel (vmapped)."""
    from mujoco import mjx

    d_world = rays.flat @ cam_xmat.T
    dist, _ = jax.vmap(lambda v: mjx.ray(mjx_model, mjx_data, cam_pos, v, geomgroup))(d_world)
    z_depth = jnp.where(dist >= 0, dist * (-rays.flat[:, 2]), cell.DEPTH_MAX)
    return jnp.clip(z_depth, cell.DEPTH_MIN, cell.DEPTH_MAX).reshape(rays.height, rays.width)


def to_uint8_image(rgb, depth, depth_range=STATIC_DEPTH):
    """Pack RGB and depth into one (H, W, 4) uint8 image, depth linear over the clip range."""
    near, far = depth_range
    depth01 = (depth - near) / (far - near)
    img = jnp.concatenate([rgb, depth01[..., None]], axis=-1)
    return jnp.round(jnp.clip(img, 0.0, 1.0) * 255.0).astype(jnp.uint8)


def depth_from_uint8(channel, depth_range=STATIC_DEPTH):
    """Invert `to_uint8_image`'s depth channel to metres (1 / 255 of the clip range resolution)."""
    near, far = depth_range
    return near + channel.astype(jnp.float32) / 255.0 * (far - near)
