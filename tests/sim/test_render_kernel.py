"""The fused Pallas ray cast (interpreted on the CPU) against the scan renderer it replaces."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.sim import designs, render, render_kernel
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import EnvConfig
from tests.sim.test_render import SCENE


def _close(got, want, max_differing=1e-3):
    """Equal up to float rounding: at most 1 / 255 apart, on at most 0.1% of the pixels."""
    diff = np.abs(np.asarray(got, int) - np.asarray(want, int))
    assert diff.max() <= 1
    assert (diff.max(-1) > 0).mean() <= max_differing


@pytest.mark.parametrize("size", [96, 20])  # 20 x 20 = 400 rays: padded to a 512-ray block
def test_kernel_draws_the_scan_renderers_image(size):
    m = mujoco.MjModel.from_xml_string(SCENE)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rays = render.camera_rays(size, size)
    rs = render.build_render_scene(m)
    static, moving = render.split_scene(rs, np.asarray(rs.kind) == render.PLANE)
    poses = (jnp.asarray(d.geom_xpos), jnp.asarray(d.geom_xmat.reshape(-1, 3, 3)),
             jnp.asarray(d.cam_xpos[0]), jnp.asarray(d.cam_xmat[0].reshape(3, 3)))
    want_layer = render.static_layer(static, rays, *poses)
    layer = render_kernel.static_layer(static, rays, *poses)
    np.testing.assert_allclose(np.asarray(layer.t), np.asarray(want_layer.t), rtol=1e-6)
    _close(layer.image, want_layer.image)
    want = render.composite(moving, want_layer, rays, *poses)
    got = render_kernel.composite(moving, want_layer, rays, *poses)
    _close(got, want)
    # the brick and the bar are in view, so the moving geoms were drawn, not just the floor
    assert (np.asarray(got) != np.asarray(want_layer.image)).any(axis=-1).mean() > 0.01
    # packing round-trips
    np.testing.assert_array_equal(
        render_kernel.unpack_image(render_kernel.pack_image(got), size, size), got)


def test_a_traced_scene_is_a_clear_error():
    m = mujoco.MjModel.from_xml_string(SCENE)
    rs = render.build_render_scene(m)
    rays = render.camera_rays(8, 8)
    n = rays.height * rays.width

    def f(scene):
        return render_kernel.cast(scene, rays, jnp.zeros((m.ngeom, 3)),
                                  jnp.tile(jnp.eye(3), (m.ngeom, 1, 1)), jnp.zeros(3), jnp.eye(3),
                                  jnp.full((n,), 1e6), jnp.zeros((n,), jnp.int32))

    with pytest.raises(ValueError, match="concrete"):
        jax.jit(f)(rs)


@pytest.mark.slow
def test_env_with_the_kernel_sees_what_the_scan_env_sees():
    """Reset and two steps of 6 worlds (one of them at its time limit, so its static layer is
    drawn again by the batched refresh), both renderers, the same images."""
    pool = designs.training_pool(3).designs
    envs = {method: E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, max_steps=4,
                                               render_method=method))
            for method in ("scan", "pallas")}
    assert E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16,
                                      render_method="auto")).sensor.render_method == (
        "pallas" if jax.default_backend() == "gpu" else "scan")
    images = {}
    for method, env in envs.items():
        # jitted: op by op, a batched reset takes tens of seconds on a CPU
        state = jax.jit(lambda k, env=env: reset_batch(env, k, 6))(jax.random.PRNGKey(2))
        state = state.replace(info={**state.info, "env_steps": jnp.asarray([3, 0, 0, 0, 0, 0])})
        shots = [state.obs["image"]]
        step = jax.jit(lambda s, a, env=env: step_batch(env, s, a))
        for _ in range(2):
            state = step(state, jnp.full((6, 6), 0.3))
            shots.append(state.obs["image"])
        assert np.asarray(state.info["env_steps"])[0] == 1  # world 0 timed out and restarted
        images[method] = shots
    for got, want in zip(images["pallas"], images["scan"], strict=True):
        _close(got, want)
    with pytest.raises(ValueError, match="render_method"):
        EnvConfig(render_method="raster")


@pytest.mark.slow
def test_culling_skips_only_geoms_that_no_ray_of_the_block_hits():
    """Random poses of the brick and the bar (some out of view, some near the camera): every
    (block, geom) the mask skips is missed by every ray of the block, the mask does skip some,
    and the culled image equals the unculled one byte for byte."""
    m = mujoco.MjModel.from_xml_string(SCENE)
    d = mujoco.MjData(m)
    rays = render.camera_rays(32, 32)
    rs = render.build_render_scene(m)
    _, moving = render.split_scene(rs, np.asarray(rs.kind) == render.PLANE)
    rng = np.random.default_rng(0)
    flat = np.asarray(rays.flat)
    block = 64  # 2 rows of the 32-wide image: 16 blocks
    skipped = kept = 0
    for _ in range(6):
        mujoco.mj_forward(m, d)
        xpos = d.geom_xpos.copy()
        xmat = d.geom_xmat.reshape(-1, 3, 3).copy()
        for g in np.asarray(moving.geom_ids):
            xpos[g] = rng.uniform([-2.0, -2.0, 0.0], [2.0, 2.0, 1.95])
            q = rng.normal(size=4)
            mujoco.mju_quat2Mat(xmat[g].reshape(-1), q / np.linalg.norm(q))
        cam_pos, cam_mat = d.cam_xpos[0], d.cam_xmat[0].reshape(3, 3)
        mask = np.asarray(render_kernel.cull_mask(
            moving, render_kernel.block_bounds(rays, block), jnp.asarray(xpos), cam_pos, cam_mat))
        for j, g in enumerate(np.asarray(moving.geom_ids)):
            kind = int(moving.kind[j])
            size = tuple(float(v) for v in moving.size[j])
            # the ray test in the geom frame, as the renderer runs it
            o = xmat[g].T @ (cam_pos - xpos[g])
            dirs = flat @ cam_mat.T @ xmat[g]
            t = np.asarray(render._TESTS[kind](size, tuple(o), tuple(dirs.T)))
            hit = (t < render._FAR).reshape(-1, block).any(axis=1)
            assert not (hit & (mask[:, j] == 0)).any()
            skipped += int((mask[:, j] == 0).sum())
            kept += int(mask[:, j].sum())
        layer = render_kernel.static_layer(
            render.split_scene(rs, np.asarray(rs.kind) == render.PLANE)[0], rays, jnp.asarray(xpos),
            jnp.asarray(xmat), cam_pos, cam_mat)
        args = (moving, layer, rays, jnp.asarray(xpos), jnp.asarray(xmat), cam_pos, cam_mat)
        np.testing.assert_array_equal(
            np.asarray(render_kernel.composite(*args, block_rays=block)),
            np.asarray(render_kernel.composite(*args, block_rays=block, cull=False)))
    assert skipped > 0 and kept > 0
