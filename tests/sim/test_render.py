import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from bricklax.sim import cell, render

YAW = 0.4
BRICK_POS = np.array([0.25, -0.1, cell.BRICK_HALF[2]])
SCENE = f"""
<mujoco>
  <compiler angle="radian"/>
  <asset><material name="grey" rgba="0.5 0.5 0.5 1"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" material="grey"/>
    <camera name="top" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="{cell.CAMERA_FOVY_DEG}"/>
    <body name="brick" pos="{BRICK_POS[0]} {BRICK_POS[1]} {BRICK_POS[2]}" euler="0 0 {YAW}">
      <geom type="box" size="{cell.BRICK_HALF[0]} {cell.BRICK_HALF[1]} {cell.BRICK_HALF[2]}"
            rgba="0.8 0.2 0.1 1"/>
    </body>
    <body name="bar" pos="-0.4 0.3 0.5" euler="0 1.5708 0">
      <geom type="capsule" size="0.05 0.2" rgba="0.1 0.3 0.9 1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    m = mujoco.MjModel.from_xml_string(SCENE)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rays = render.camera_rays(96, 96)
    rs = render.build_render_scene(m)
    rgb, depth = jax.jit(render.render_rgbd)(
        rs, rays, jnp.asarray(d.geom_xpos), jnp.asarray(d.geom_xmat.reshape(-1, 3, 3)),
        jnp.asarray(d.cam_xpos[0]), jnp.asarray(d.cam_xmat[0].reshape(3, 3)),
    )
    return m, d, rays, np.asarray(rgb), np.asarray(depth)


def _inside_brick_footprint(p):
    c, s = np.cos(YAW), np.sin(YAW)
    local = (p[..., :2] - BRICK_POS[:2]) @ np.array([[c, -s], [s, c]])
    return np.all(np.abs(local) <= cell.BRICK_HALF[:2], axis=-1)


def test_depth_matches_analytic_planes(scene):
    m, d, rays, rgb, depth = scene
    dirs = np.asarray(rays.dirs)  # camera axes equal world axes here
    cam = np.array([0.0, 0.0, 2.0])
    top_z = 2 * cell.BRICK_HALF[2]
    at_top = cam + dirs * ((top_z - 2.0) / dirs[..., 2])[..., None]
    at_floor = cam + dirs * ((0.0 - 2.0) / dirs[..., 2])[..., None]
    on_top = _inside_brick_footprint(at_top)
    on_floor = ~_inside_brick_footprint(at_floor) & ~on_top
    capsule_shadow = np.linalg.norm(at_floor[..., :2] - np.array([-0.4, 0.3]), axis=-1) < 0.6
    assert on_top.sum() > 20
    np.testing.assert_allclose(depth[on_top], 2.0 - top_z, atol=1e-3)
    floor_px = on_floor & ~capsule_shadow
    np.testing.assert_allclose(depth[floor_px], 2.0, atol=1e-3)
    # the capsule (horizontal, radius 5 cm, top at z = 0.55) is seen at depth 1.45 at its crest
    assert depth[capsule_shadow].min() == pytest.approx(1.45, abs=5e-3)


def test_rgb_shows_brick_colour_where_the_brick_is(scene):
    m, d, rays, rgb, depth = scene
    brick_px = depth < 1.95
    brick_px &= depth > 1.9
    red = rgb[brick_px]
    assert red.shape[0] > 20
    assert np.all(red[:, 0] > 2 * red[:, 2])  # the brick's red dominates its blue
    floor_px = np.abs(depth - 2.0) < 1e-3
    grey = rgb[floor_px]
    np.testing.assert_allclose(grey[:, 0], grey[:, 2], atol=1e-6)  # floor stays grey


def test_agrees_with_mjx_ray(scene):
    m, d, rays, rgb, depth = scene
    mx = mjx.put_model(m, impl="jax")
    dx = mjx.put_data(m, d, impl="jax")
    depth_mjx = jax.jit(render.render_depth_mjx)(
        mx, dx, rays, jnp.asarray(d.cam_xpos[0]), jnp.asarray(d.cam_xmat[0].reshape(3, 3))
    )
    close = np.abs(np.asarray(depth_mjx) - depth) < 1e-3
    assert close.mean() > 0.99


def test_uint8_packing_round_trips_depth():
    rgb = jnp.full((4, 4, 3), 0.5)
    depth = jnp.linspace(cell.DEPTH_MIN, cell.DEPTH_MAX, 16).reshape(4, 4)
    img = render.to_uint8_image(rgb, depth)
    assert img.dtype == jnp.uint8 and img.shape == (4, 4, 4)
    step = (cell.DEPTH_MAX - cell.DEPTH_MIN) / 255
    np.testing.assert_allclose(np.asarray(render.depth_from_uint8(img[..., 3])), depth, atol=step)


def test_unsupported_geom_is_named():
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom name="can" type="cylinder" size="0.1 0.1"/></worldbody></mujoco>'
    )
    with pytest.raises(ValueError, match="can"):
        render.build_render_scene(m, geom_ids=[0])


def test_layered_render_equals_one_pass(scene):
    """The floor as the static layer, the brick and the bar drawn over it: the same image,
    byte for byte, as one pass over all three, with either ray-casting method."""
    m, d, rays, rgb, depth = scene
    rs = render.build_render_scene(m)
    is_static = np.asarray(rs.kind) == render.PLANE
    static, moving = render.split_scene(rs, is_static)
    assert static.counts == (1, 0, 0, 0) and moving.counts == (0, 1, 1, 0)
    poses = (jnp.asarray(d.geom_xpos), jnp.asarray(d.geom_xmat.reshape(-1, 3, 3)),
             jnp.asarray(d.cam_xpos[0]), jnp.asarray(d.cam_xmat[0].reshape(3, 3)))
    layer = render.static_layer(static, rays, *poses)
    np.testing.assert_array_equal(  # the layer alone: the floor everywhere
        np.asarray(layer.image[..., 3]), np.asarray(layer.image[:1, :1, 3]).repeat(96, 0)
        .repeat(96, 1)
    )
    want = np.asarray(render.to_uint8_image(jnp.asarray(rgb), jnp.asarray(depth)))
    for method in render.NEAREST_METHODS:
        got = np.asarray(render.composite(moving, layer, rays, *poses, method=method))
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="at least one geom"):
        render.split_scene(rs, np.ones(3, bool))
    with pytest.raises(ValueError, match="shape"):
        render.split_scene(rs, np.ones(2, bool))
