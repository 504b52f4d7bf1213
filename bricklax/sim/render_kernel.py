"""The RGB-D proxy's ray cast as one fused GPU kernel (Pallas, Triton backend).

`render.composite` written with `jax.lax.scan` runs one XLA kernel per geom, each reading and
writing every ray's nearest hit from GPU memory; that traffic, not the arithmetic, is its cost
(benchmarks/RESULTS.md). XLA does not fuse the loop over geoms (unrolled, it was slower), so this
kernel does by hand what no library does for this scene: each program keeps a block of one
world's rays in registers, tests them against every geom in turn (the closed-form tests of
`render`, shared), shades the winner as it goes, and writes one packed RGBA-depth word per ray.

Same images as `render.composite` / `render.static_layer` up to float rounding (the hit normals
are dotted with the light in the geom's frame here, in the world frame there): in Pallas'
interpreter on the CPU byte for byte (tests/sim/test_render_kernel.py); compiled on a GPU, a small
fraction of the pixels differ at silhouette edges, where the kernel's fused multiply-adds decide
differently which geom a grazing ray hits (benchmarks/render_throughput.py counts them). Off
the GPU the kernel runs interpreted (correct, slow), so the env picks it only on a GPU
(`EnvConfig.render_method = "auto"`).
One program per block of 256 rays per world, skipping the geoms whose bounding sphere none of
its rays can meet (`cull_mask`); vmapped over worlds, the worlds become CUDA's
second grid axis, so one call can draw at most 65,535 worlds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pl_triton

from bricklax.sim import render

BLOCK_RAYS = 256  # rays per program (a power of two, as Triton's blocks must be): 4 rows of
# a 64-wide image, so that a block's culling (below) is fine-grained
NUM_WARPS = 4
# a geom's bounding sphere, grown by this much (relative, then metres) before the culling test,
# so that float rounding in the bound can never drop a ray that the exact test would hit
_CULL_GROW, _CULL_PAD = 1.01, 1e-3
_N_PARAMS = 16  # per geom: camera-to-geom rotation (9), camera origin in the geom frame (3),
# the light direction in the geom frame (3), one spare
_MISS = np.int32(np.uint32(255 << 24).view(np.int32))  # a ray that hits nothing: black, far


def _pow2(n: int) -> int:
    return 1 << max(0, int(n) - 1).bit_length()


def _concrete(scene: render.RenderScene):
    """The scene's kinds, sizes and colours as Python constants (baked into the kernel)."""
    try:
        kind = np.asarray(scene.kind)
        size = np.asarray(scene.size, np.float64)
        rgb = np.asarray(scene.rgb, np.float64)
    except jax.errors.TracerArrayConversionError:
        raise ValueError(
            "render_kernel needs a RenderScene of concrete arrays (close over it, do not pass it "
            "through jit as an argument)"
        ) from None
    return [(int(k), tuple(map(float, s)), tuple(map(float, c)))
            for k, s, c in zip(kind, size, rgb, strict=True)]


def _light(kind, size, p, m_light):
    """-n . L for the outward normal n at the hit point p (geom frame), L in the geom frame."""
    if kind == render.PLANE:
        return -m_light[2]
    if kind == render.BOX:
        a = [jnp.abs(p[c]) / max(size[c], 1e-9) for c in range(3)]
        a_max = jnp.maximum(jnp.maximum(a[0], a[1]), a[2])
        n = [jnp.where(a[c] >= a_max, jnp.where(p[c] > 0, 1.0, jnp.where(p[c] < 0, -1.0, 0.0)),
                       0.0) for c in range(3)]
    elif kind == render.CAPSULE:
        half = size[1]
        n = [p[0], p[1], p[2] - jnp.clip(p[2], -half, half)]
    else:  # sphere
        n = list(p)
    norm = jnp.maximum(jnp.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-9)
    return -(n[0] * m_light[0] + n[1] * m_light[1] + n[2] * m_light[2]) / norm


def _to_byte(x):
    """round(clip(x, 0, 1) * 255) with round-half-to-even, as `render.to_uint8_image`."""
    v = jnp.clip(x, 0.0, 1.0) * 255.0
    f = jnp.floor(v)
    frac = v - f
    odd = f - 2.0 * jnp.floor(0.5 * f)
    r = jnp.where(frac > 0.5, f + 1.0, jnp.where(frac < 0.5, f, f + odd))
    return r.astype(jnp.int32)


def _make_kernel(geoms, depth_range):
    near, far = depth_range
    depth_span = far - near

    def kernel(p_ref, m_ref, dx_ref, dy_ref, dz_ref, zf_ref, base_t_ref, base_px_ref, t_ref,
               px_ref):
        dc = (dx_ref[...], dy_ref[...], dz_ref[...])
        base_t = base_t_ref[...]
        zero = jnp.zeros_like(base_t)
        carry = (base_t, zero, zero, zero)  # nearest distance, red, green, blue
        for g, (kind, size, rgb) in enumerate(geoms):

            def draw(carry, g=g, kind=kind, size=size, rgb=rgb):
                t_best, red, green, blue = carry
                rot = [[p_ref[g, 3 * a + c] for c in range(3)] for a in range(3)]
                o = tuple(p_ref[g, 9 + a] for a in range(3))
                m_light = tuple(p_ref[g, 12 + a] for a in range(3))
                d = tuple(rot[a][0] * dc[0] + rot[a][1] * dc[1] + rot[a][2] * dc[2]
                          for a in range(3))
                t = render._TESTS[kind](size, o, d)
                closer = t < t_best
                hit_point = tuple(o[a] + t * d[a] for a in range(3))
                bright = render.AMBIENT + render.DIFFUSE * jnp.maximum(
                    0.0, _light(kind, size, hit_point, m_light))
                return (jnp.where(closer, t, t_best), jnp.where(closer, rgb[0] * bright, red),
                        jnp.where(closer, rgb[1] * bright, green),
                        jnp.where(closer, rgb[2] * bright, blue))

            # the block's rays all miss this geom's bounding sphere: skip its test
            carry = jax.lax.cond(m_ref[0, g] != 0, draw, lambda c: c, carry)
        t_best, red, green, blue = carry
        depth = jnp.clip(t_best * zf_ref[...], near, far)
        px = (_to_byte(red) | (_to_byte(green) << 8) | (_to_byte(blue) << 16)
              | (_to_byte((depth - near) / depth_span) << 24))
        t_ref[...] = t_best
        px_ref[...] = jnp.where(t_best < base_t, px, base_px_ref[...])

    return kernel


def geom_params(scene: render.RenderScene, geom_xpos, geom_xmat, cam_pos, cam_xmat):
    """(G_pad, 16) per-geom rows the kernel reads: the rotation from camera to geom frame, the
    camera origin and the light direction in the geom frame; rows past G are zero."""
    centers = geom_xpos[scene.geom_ids]
    mats = geom_xmat[scene.geom_ids]  # (G, 3, 3) local -> world
    rot = jnp.einsum("gji,jk->gik", mats, cam_xmat)  # d_local = rot @ d_camera
    origin = jnp.einsum("gji,gj->gi", mats, cam_pos[None] - centers)
    light = jnp.einsum("gji,j->gi", mats, jnp.asarray(render.LIGHT_DIR, jnp.float32))
    n = centers.shape[0]
    rows = jnp.concatenate(
        [rot.reshape(n, 9), origin, light, jnp.zeros((n, _N_PARAMS - 15), rot.dtype)], axis=1)
    return jnp.pad(rows.astype(jnp.float32), ((0, _pow2(max(n, 2)) - n), (0, 0)))


def _radius(kind: int, size) -> float:
    """A bounding-sphere radius about the geom's centre (inf for a plane)."""
    if kind == render.BOX:
        return float(np.linalg.norm(size))
    if kind == render.CAPSULE:
        return float(size[0] + size[1])
    if kind == render.SPHERE:
        return float(size[0])
    return float("inf")


def block_bounds(rays: render.CameraRays, block: int):
    """(n_blocks, 4) image-plane bounds (u_lo, u_hi, v_lo, v_hi) of each block's rays,
    u = x / -z and v = y / -z in the camera frame (the kernel's blocks of the flat ray order;
    the last block's padding repeats its last ray)."""
    flat = rays.flat
    uv = flat[:, :2] / -flat[:, 2:3]
    n_blocks = -(-uv.shape[0] // block)
    uv = jnp.pad(uv, ((0, n_blocks * block - uv.shape[0]), (0, 0)), mode="edge")
    uv = uv.reshape(n_blocks, block, 2)
    lo, hi = uv.min(axis=1), uv.max(axis=1)
    return jnp.stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]], axis=1)


def cull_mask(scene: render.RenderScene, bounds, geom_xpos, cam_pos, cam_xmat):
    """(n_blocks, G_pad) int32: 1 where some ray of the block may hit the geom, i.e. where the
    image-plane box of the geom's bounding sphere overlaps the block's; 0 where every ray of
    the block misses that sphere, so the geom's test can be skipped without changing a pixel.
    Hand-written: a cull this specific to a pinhole camera and a few dozen geoms is in no
    library."""
    geoms = _concrete(scene)
    radius = jnp.asarray([_radius(k, s) * _CULL_GROW + _CULL_PAD for k, s, _ in geoms],
                         jnp.float32)
    c = (geom_xpos[scene.geom_ids] - cam_pos[None]) @ cam_xmat  # centres, camera frame
    depth = -c[:, 2]
    near, far = depth - radius, depth + radius

    def extent(x):  # the range of x / depth over the sphere's bounding box (near > 0)
        hi = jnp.where(x + radius >= 0, (x + radius) / near, (x + radius) / far)
        lo = jnp.where(x - radius >= 0, (x - radius) / far, (x - radius) / near)
        return lo, hi

    (u_lo, u_hi), (v_lo, v_hi) = extent(c[:, 0]), extent(c[:, 1])
    b = bounds[:, None, :]
    overlap = ((u_hi >= b[..., 0]) & (u_lo <= b[..., 1]) & (v_hi >= b[..., 2])
               & (v_lo <= b[..., 3]))
    always = (near <= 1e-3) | ~jnp.isfinite(radius)  # at / behind the camera, or a plane
    mask = (overlap | always).astype(jnp.int32)
    n = len(geoms)
    return jnp.pad(mask, ((0, 0), (0, _pow2(max(n, 2)) - n)))


def cast(scene: render.RenderScene, rays: render.CameraRays, geom_xpos, geom_xmat, cam_pos,
         cam_xmat, base_t, base_px, interpret: bool | None = None, block_rays: int = BLOCK_RAYS,
         cull: bool = True, depth_range=render.STATIC_DEPTH):
    """One world: the geoms of `scene` drawn over a base layer (`base_t` (R,) ray distances,
    `base_px` (R,) int32 packed pixels) where they are nearer. Returns (t (R,), px (R,) int32):
    each ray's nearest distance and its pixel, R, G, B, depth as the bytes of the int32
    (little-endian, as `render.to_uint8_image`'s channels). vmap over worlds. A program draws
    `block_rays` rays; with `cull` it skips the geoms whose bounding sphere none of its rays
    can meet (`cull_mask`: the same image, less work when the arm is partly out of view).
    `depth_range`: the camera's depth clip and encoding, as `render.to_uint8_image`'s."""
    geoms = _concrete(scene)
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    n_rays = rays.height * rays.width
    block = min(_pow2(block_rays), _pow2(n_rays))
    padded = -(-n_rays // block) * block
    flat = rays.flat
    pad = padded - n_rays
    ray_inputs = [jnp.pad(flat[:, c], (0, pad)) for c in range(3)]
    ray_inputs.append(jnp.pad(-flat[:, 2], (0, pad)))  # z-depth per unit of ray distance
    base_t = jnp.pad(base_t, (0, pad), constant_values=render._FAR)
    base_px = jnp.pad(base_px, (0, pad), constant_values=_MISS)
    params = geom_params(scene, geom_xpos, geom_xmat, cam_pos, cam_xmat)
    mask = cull_mask(scene, block_bounds(rays, block), geom_xpos, cam_pos, cam_xmat)
    if not cull:
        mask = jnp.ones_like(mask)
    ray_spec = pl.BlockSpec((block,), lambda i: (i,))
    t, px = pl.pallas_call(
        _make_kernel(geoms, tuple(map(float, depth_range))),
        out_shape=(jax.ShapeDtypeStruct((padded,), jnp.float32),
                   jax.ShapeDtypeStruct((padded,), jnp.int32)),
        grid=(padded // block,),
        in_specs=[pl.BlockSpec(params.shape, lambda i: (0, 0)),
                  pl.BlockSpec((1, mask.shape[1]), lambda i: (i, 0))] + [ray_spec] * 6,
        out_specs=(ray_spec, ray_spec),
        interpret=interpret,
        compiler_params=pl_triton.CompilerParams(num_warps=NUM_WARPS),
        name="bricklax_raycast",
    )(params, mask, *ray_inputs, base_t, base_px)
    return t[:n_rays], px[:n_rays]


def pack_image(image):
    """(H, W, 4) uint8 -> (H * W,) int32 packed pixels, the kernel's layout."""
    return jax.lax.bitcast_convert_type(image.reshape(-1, 4), jnp.int32)


def unpack_image(px, height: int, width: int):
    """(H * W,) int32 packed pixels -> (H, W, 4) uint8."""
    return jax.lax.bitcast_convert_type(px, jnp.uint8).reshape(height, width, 4)


def static_layer(scene, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat, interpret=None,
                 **options) -> render.StaticLayer:
    """`render.static_layer` through the kernel (drawn over nothing); `options` as `cast`'s."""
    n = rays.height * rays.width
    t, px = cast(scene, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat,
                 jnp.full((n,), render._FAR, jnp.float32), jnp.full((n,), _MISS, jnp.int32),
                 interpret, **options)
    return render.StaticLayer(t, unpack_image(px, rays.height, rays.width))


def composite(dynamic, layer: render.StaticLayer, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat,
              interpret=None, **options):
    """`render.composite` through the kernel: the moving geoms over the static layer;
    `options` as `cast`'s (block_rays, cull)."""
    _, px = cast(dynamic, rays, geom_xpos, geom_xmat, cam_pos, cam_xmat, layer.t,
                 pack_image(layer.image), interpret, **options)
    return unpack_image(px, rays.height, rays.width)
