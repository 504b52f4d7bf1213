"""The cameras of the image (EnvConfig.cameras): the wrist D405 sees the held brick, "both"
stacks the static and the wrist images, and the Uncertainty's camera noise and per-episode
jitter are what they say, and nothing where they are zero."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.sim import cameras, cell, contract, designs, render
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import CAMERAS, EnvConfig, Uncertainty

SIZE = 24
DESIGN = designs.Design("linear", 0.85, 0.0, 0.02)
BRICK = 8  # the course below holds bricks 0..5, and 6, 7 stand beside brick 8
EXACT = Uncertainty()
CAMERA_NOISE = Uncertainty(depth_noise=0.02, depth_dropout=0.1, rgb_noise=0.05,
                           camera_jitter=0.005, camera_jitter_deg=0.5)


def _env(cameras="static", uncertainty=EXACT, **fields):
    pool = designs.training_pool(2).designs
    return E.BrickEnv(pool, EnvConfig(image_height=SIZE, image_width=SIZE, cameras=cameras,
                                      uncertainty=uncertainty, render_method="scan",
                                      engine="native", **fields))


@pytest.fixture(scope="module")
def envs():
    return {c: _env(c) for c in CAMERAS}


def _start(env, seed=0):
    return jax.jit(env.reset_to)(jax.random.PRNGKey(seed), jnp.asarray(DESIGN.params), BRICK)


def _moved_brick(env, data, along):
    """`data` with the held brick's geom drawn `along` metres along its length (tcp x)."""
    g = env.ids.brick_held_geom
    offset = data.geom_xmat[g][:, 0] * along
    return data.replace(geom_xpos=data.geom_xpos.at[g].add(offset))


def _brick_mask(env, data):
    """The wrist image's pixels of the held brick: those that change when it is taken away."""
    gone = data.replace(geom_xpos=data.geom_xpos.at[env.ids.brick_held_geom].set(100.0))
    full = np.asarray(env.sensor.render_full(data, "wrist"))
    return np.any(full != np.asarray(env.sensor.render_full(gone, "wrist")), axis=-1), full


def test_the_image_shape_follows_the_cameras(envs):
    for name, channels in (("static", 4), ("wrist", 4), ("both", 8)):
        env = envs[name]
        assert env.observation_size["image"] == (SIZE, SIZE, channels)
        assert env.config.image_shape == (SIZE, SIZE, channels)
        assert _start(env).obs["image"].shape == (SIZE, SIZE, channels)
    assert envs["wrist"].sensor.uses_static_layer is False and envs["both"].sensor.uses_static_layer


def test_both_stacks_the_static_image_then_the_wrist_image(envs):
    both = np.asarray(_start(envs["both"]).obs["image"])
    np.testing.assert_array_equal(both[..., :4], np.asarray(_start(envs["static"]).obs["image"]))
    np.testing.assert_array_equal(both[..., 4:], np.asarray(_start(envs["wrist"]).obs["image"]))


def test_the_wrist_camera_sees_the_held_brick_both_ends_and_near(envs):
    env = envs["wrist"]
    state = _start(env)
    mask, full = _brick_mask(env, state.pipeline_state)
    np.testing.assert_array_equal(np.asarray(state.obs["image"]), full)  # drawn whole, as is
    assert mask.mean() > 0.2  # the brick fills a good part of the view (27% at 24 px)
    depth = np.asarray(render.depth_from_uint8(full[..., 3], render.WRIST_DEPTH))[mask]
    # the brick is 11 to 30 cm from the lens: within the D405's range, well short of 1 m
    assert np.all((depth > cell.WRIST_DEPTH_MIN) & (depth < 0.35))
    # its ends: both image edges hold brick pixels, but not every column (the ends are inside)
    cols = np.nonzero(mask.any(axis=0))[0]
    assert cols.min() <= 2 and cols.max() >= SIZE - 3


def test_moving_the_held_brick_along_its_length_moves_it_in_the_wrist_image(envs):
    env = envs["wrist"]
    data = _start(env).pipeline_state
    mask, _ = _brick_mask(env, data)
    moved, _ = _brick_mask(env, _moved_brick(env, data, 0.02))
    back, _ = _brick_mask(env, _moved_brick(env, data, -0.02))
    cols = np.arange(SIZE)
    centre = [float((m * cols).sum() / m.sum()) for m in (back, mask, moved)]
    # 2 cm at about 0.2 m, 24 px over 87 deg: about 1 px each way, the image x along tcp x
    assert centre[0] < centre[1] - 0.3 and centre[2] > centre[1] + 0.3, centre


def test_zero_uncertainty_adds_nothing(envs):
    env = envs["both"]
    state = _start(env)
    assert "camera_jitter" not in state.info
    assert not cameras.noisy(env.config.uncertainty)
    data = state.pipeline_state
    np.testing.assert_array_equal(np.asarray(state.obs["image"][..., :4]),
                                  np.asarray(env.sensor.render_full(data, "static")))


def test_noise_has_the_configured_statistics():
    near, far = render.WRIST_DEPTH
    depth = jnp.full((200, 200), 0.4)
    image = render.to_uint8_image(jnp.full((200, 200, 3), 0.5), depth, render.WRIST_DEPTH)
    noisy = np.asarray(cameras.add_noise(image, jax.random.PRNGKey(3), CAMERA_NOISE,
                                         render.WRIST_DEPTH))
    read = noisy[..., 3] > 0
    assert abs((~read).mean() - CAMERA_NOISE.depth_dropout) < 0.01
    got = np.asarray(render.depth_from_uint8(noisy[..., 3], render.WRIST_DEPTH))[read]
    # std 2% of 0.4 m = 8 mm, over a quantisation of 3.7 mm per byte (adds about 1 mm)
    assert np.std(got) / 0.4 == pytest.approx(CAMERA_NOISE.depth_noise, rel=0.1)
    assert np.mean(got) == pytest.approx(0.4, abs=0.002)
    rgb = noisy[..., :3].astype(float) / 255.0
    assert np.std(rgb) == pytest.approx(CAMERA_NOISE.rgb_noise, rel=0.1)
    # what reads nothing (byte 0) or the far end (255) is not noised into a reading
    edge = image.at[:2, :, 3].set(0).at[2:4, :, 3].set(255)
    only_noise = dataclasses.replace(CAMERA_NOISE, depth_dropout=0.0)
    out = np.asarray(cameras.add_noise(edge, jax.random.PRNGKey(4), only_noise,
                                       render.WRIST_DEPTH))
    assert np.all(out[:2, :, 3] == 0) and np.all(out[2:4, :, 3] == 255)


@pytest.mark.slow
def test_jitter_is_drawn_per_episode_and_held_within_it():
    env = _env("both", CAMERA_NOISE, auto_reset=False)
    quiet = _env("both", auto_reset=False)
    state = _start(env)
    jitter = np.asarray(state.info["camera_jitter"])
    assert jitter.shape == (2, 6)
    assert np.all(np.abs(jitter[:, :3]) <= CAMERA_NOISE.camera_jitter)
    assert np.all(np.abs(jitter[:, 3:]) <= np.deg2rad(CAMERA_NOISE.camera_jitter_deg))
    assert np.any(jitter != np.asarray(_start(env, seed=1).info["camera_jitter"]))
    # the jitter and the noise draw nothing from the world's key stream
    plain = _start(quiet)
    np.testing.assert_array_equal(np.asarray(state.info["rng"]), np.asarray(plain.info["rng"]))
    # the static layer is drawn from the jittered pose: the static image is not the plain one
    assert np.any(np.asarray(state.info["static_layer"].image)
                  != np.asarray(plain.info["static_layer"].image))
    step = jax.jit(env.step)
    hold = contract.normalize_joints(state.info["q_cmd"])
    images = [np.asarray(state.obs["image"])]
    for _ in range(2):
        state = step(state, hold)
        np.testing.assert_array_equal(np.asarray(state.info["camera_jitter"]), jitter)
        images.append(np.asarray(state.obs["image"]))
    assert np.any(images[1] != images[2])  # fresh noise each step


@pytest.mark.slow
def test_a_step_batch_resets_worlds_with_their_new_jitter():
    """Under the auto-reset, a world that restarts draws a new jitter and its static layer from
    it (what `refresh_static_layers` gathers), equal to the per-world `step`."""
    env = _env("static", dataclasses.replace(CAMERA_NOISE, depth_noise=0.0, depth_dropout=0.0,
                                             rgb_noise=0.0), max_steps=2)
    state = jax.jit(lambda k: reset_batch(env, k, 3))(jax.random.PRNGKey(2))
    hold = jax.vmap(contract.normalize_joints)(state.info["q_cmd"])
    batch = jax.jit(lambda s, a: step_batch(env, s, a))
    per_world = jax.jit(jax.vmap(env.step))
    for _ in range(2):
        nxt = batch(state, hold)
        ref = per_world(state, hold)
        np.testing.assert_array_equal(np.asarray(nxt.obs["image"]), np.asarray(ref.obs["image"]))
        state = nxt
    assert np.all(np.asarray(state.done) > 0)  # every world restarted, with a new jitter
    assert np.any(np.asarray(state.info["camera_jitter"])
                  != np.asarray(jax.jit(lambda k: reset_batch(env, k, 3))(
                      jax.random.PRNGKey(2)).info["camera_jitter"]))
