"""The physics engines: "auto" picks one, native MuJoCo agrees with MJX, divergence and host
errors surface, collisions are decided alike."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.sim import cell, contract, designs, model
from bricklax.sim import engine as engine_lib
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import EnvConfig

N_WORLDS = 4
STEPS = 24


@pytest.fixture(scope="module")
def pool():
    return designs.training_pool(3).designs


def _env(pool, engine, **fields):
    cfg = EnvConfig(image_height=16, image_width=16, render=False, auto_reset=False,
                    engine=engine, **fields)
    return E.BrickEnv(pool, cfg)


def _hold(state):
    return jax.vmap(contract.normalize_joints)(state.info["q_cmd"])


def test_auto_is_native_on_a_cpu_and_mjx_on_an_accelerator(pool):
    assert engine_lib.resolve("auto", "cpu") == "native"
    assert engine_lib.resolve("auto", "gpu") == "mjx"
    assert engine_lib.resolve("mjx", "cpu") == "mjx"
    assert engine_lib.resolve("native", "gpu") == "native"
    with pytest.raises(ValueError, match="engine"):
        EnvConfig(engine="warp")
    with pytest.raises(ValueError, match="native_threads"):
        EnvConfig(native_threads=-1)
    env = E.make_env(pool, engine="auto", render=False)
    assert jax.default_backend() == "cpu" and env.engine_name == "native"
    assert isinstance(env.engine, engine_lib.NativeEngine)
    assert env.engine.nthread == engine_lib.cpu_threads()
    assert isinstance(_env(pool, "mjx").engine, engine_lib.MjxEngine)


def test_native_model_reports_the_held_bricks_obstacle_pairs():
    """One contact sensor per held-brick pair with the floor or a wall brick; the sensors change
    no dynamics (the same trajectory with and without them)."""
    plain = model.load_model(fuse_static=True)
    sensed = model.load_model(fuse_static=True, contact_sensors=True)
    report = engine_lib.ContactReport.from_model(sensed, model.CONTACT_SENSOR_PREFIX)
    ids = model.scene_ids(sensed)
    assert report.size == 1 + cell.N_WALL_BRICKS
    assert set(report.geom1) == {ids.brick_held_geom}
    assert sorted(report.geom2) == sorted(ids.obstacle_geoms)
    assert engine_lib.ContactReport.from_model(
        model.load_model(wall_pairs=False, fuse_static=True, contact_sensors=True),
        model.CONTACT_SENSOR_PREFIX).size == 1  # analytic: the floor only
    qpos = []
    for m in (plain, sensed):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(model.POST_PICK_KEY).id)
        d.ctrl[:6] += 0.3
        mujoco.mj_step(m, d, 200)
        qpos.append(d.qpos.copy())
    np.testing.assert_array_equal(qpos[0], qpos[1])


def test_a_model_without_the_sensors_is_refused_by_the_native_engine(pool):
    with pytest.raises(ValueError, match="contact_sensors=True"):
        E.BrickEnv(pool, EnvConfig(engine="native"), mj_model=model.load_model(fuse_static=True))


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["kinematic", "rigid", "physics"])
def test_native_follows_mjx_along_the_same_actions(pool, mode):
    """The same swing toward the wall from the same states: the held brick stays within a
    millimetre of MJX's (float64 against float32 physics), and both read the same derived
    fields one substep behind qpos. Under physics contacts a brick pressed onto the floor or
    the wall below it may slide apart: there the median holds and the largest gap is bounded."""
    from benchmarks.common import reach_actions

    envs = [_env(pool, e, wall_contacts=mode) for e in ("mjx", "native")]
    key = jax.random.PRNGKey(7)
    # jitted (compiled once, then from the persistent cache): op by op, a batched reset and
    # the IK of reach_actions take tens of seconds on a CPU
    states = [jax.jit(lambda k, e=e: reset_batch(e, k, N_WORLDS))(key) for e in envs]
    start = np.asarray(states[0].pipeline_state.qpos)
    reach = jax.jit(lambda s: reach_actions(envs[0], s))(states[0])
    steps = [jax.jit(lambda s, a, e=e: step_batch(e, s, a)) for e in envs]
    pose = [jax.jit(jax.vmap(e.held_brick_pose)) for e in envs]
    for _ in range(STEPS):
        states = [f(s, reach) for f, s in zip(steps, states, strict=True)]
    pos = [np.asarray(p(s.pipeline_state)[0]) for p, s in zip(pose, states, strict=True)]
    assert np.abs(np.asarray(states[0].pipeline_state.qpos) - start).max() > 0.1  # it moved
    gap = np.linalg.norm(pos[1] - pos[0], axis=-1)
    if mode == "physics":
        assert np.median(gap) < 1e-3 and gap.max() < 0.05, gap
        return
    assert gap.max() < 1e-3, gap
    data = [s.pipeline_state for s in states]
    for field in ("xpos", "geom_xpos", "cam_xpos", "subtree_com"):
        np.testing.assert_allclose(getattr(data[1], field), getattr(data[0], field), atol=2e-3,
                                   err_msg=field)
    np.testing.assert_allclose(data[1].time, data[0].time, rtol=1e-6)
    np.testing.assert_allclose(states[1].reward, states[0].reward, atol=1e-2)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["physics", "analytic", "kinematic"])
def test_collision_decisions_agree(pool, mode):
    """A wall brick put 3 cm into the held one is a collision on both engines, one 1 cm below
    it is not; under physics contacts the native engine reads it from its contact sensors."""
    envs = [_env(pool, e, wall_contacts=mode) for e in ("mjx", "native")]
    decided = []
    for env in envs:
        state = env.reset_to(jax.random.PRNGKey(0), jnp.asarray(pool[0].params, jnp.float32), 3)
        data = state.pipeline_state
        brick = env.held_brick_pose(data)[0]
        hold = contract.normalize_joints(state.info["q_cmd"])
        one_step = jax.jit(env.step)
        row = [bool(one_step(state, hold).metrics["collision"])]
        for depth in (0.03, -0.01):
            below = brick - jnp.array([0.0, 0.0, cell.BRICK_SIZE[2] - depth])
            mocap = data.mocap_pos.at[env.ids.wall_mocap[0]].set(below)
            s = one_step(state.replace(pipeline_state=data.replace(mocap_pos=mocap)), hold)
            row.append(bool(s.metrics["collision"]))
        decided.append(row)
    assert decided[0] == decided[1] == [False, True, False]


def test_native_contacts_come_back_in_mjx_slots(pool):
    """Under physics contacts the held brick's pairs come back as (held, obstacle, distance)
    in the first contact slots; the others read far apart."""
    env = _env(pool, "native")
    state = env.reset_to(jax.random.PRNGKey(0), jnp.asarray(pool[0].params, jnp.float32), 3)
    data = state.pipeline_state
    brick = env.held_brick_pose(data)[0]
    below = brick - jnp.array([0.0, 0.0, cell.BRICK_SIZE[2] - 0.03])
    data = data.replace(mocap_pos=data.mocap_pos.at[env.ids.wall_mocap[0]].set(below))
    out = jax.jit(env.engine.step)(data)
    contact = engine_lib.contacts(out)
    n = env.engine.contacts.size
    assert n == 1 + cell.N_WALL_BRICKS
    np.testing.assert_array_equal(contact.geom1[:n], env.ids.brick_held_geom)
    wall0 = list(np.asarray(contact.geom2[:n])).index(env.ids.wall_geoms[0])
    # deep (MuJoCo's box-box contact puts its points on the faces, a shallower distance than
    # the 3 cm overlap), and past the env's collision depth
    assert -0.035 < float(contact.dist[wall0]) < -env.config.collision_depth
    others = np.delete(np.asarray(contact.dist), wall0)
    assert np.all(others == engine_lib.FAR)
    assert np.all(np.asarray(contact.geom1[n:]) == -1)


@pytest.mark.slow
def test_divergence_comes_back_nonfinite_and_is_counted_and_reset(pool):
    """Native MuJoCo would reset a diverging world by itself; the engine hands it back as NaN,
    and the env counts it as non-finite, flags the transition invalid and resets the world."""
    env = E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, render=False,
                                     engine="native"))
    state = reset_batch(env, jax.random.PRNGKey(1), N_WORLDS)
    data = state.pipeline_state
    state = state.replace(pipeline_state=data.replace(qvel=data.qvel.at[2].set(1e12)))
    raw = jax.jit(jax.vmap(env.engine.step))(state.pipeline_state)
    qpos = np.asarray(raw.qpos)
    assert not np.isfinite(qpos[2]).any()
    assert np.isfinite(qpos[[0, 1, 3]]).all()
    state = jax.jit(lambda s, a: step_batch(env, s, a))(state, _hold(state))
    np.testing.assert_array_equal(state.metrics["nonfinite"], [0, 0, 1, 0])
    np.testing.assert_array_equal(state.info["invalid"], [0, 0, 1, 0])
    assert np.asarray(state.done)[2] == 1 and int(state.info["env_steps"][2]) == 0  # reset
    assert np.isfinite(np.asarray(state.pipeline_state.qpos)).all()


@pytest.mark.slow
def test_a_host_error_names_the_world(pool, monkeypatch):
    env = _env(pool, "native")
    state = reset_batch(env, jax.random.PRNGKey(2), N_WORLDS)

    def failing_step(self, ids=None, nstep=1, stage=0):
        raise mujoco.batch.SimulationError(np.array([2, 3]), "mj_stackAlloc: out of memory")

    monkeypatch.setattr(mujoco.batch.Batch, "step", failing_step)
    monkeypatch.setattr(mujoco.batch.Batch, "error", lambda self, sim: f"out of memory in {sim}")
    with pytest.raises(Exception, match=r"2 of 4 worlds \(first: world 2\).*out of memory"):
        jax.block_until_ready(jax.jit(jax.vmap(env.engine.step))(state.pipeline_state))


@pytest.mark.slow
def test_one_world_unbatched_and_threads_agree(pool):
    """env.step on one world (no vmap) equals that world of a batch, and one thread equals
    two: the host batch is rebuilt from the pytree on every call."""
    envs = [_env(pool, "native", native_threads=t) for t in (1, 2)]
    key = jax.random.PRNGKey(3)
    batch = [reset_batch(e, key, N_WORLDS) for e in envs]
    moved = [jax.jit(lambda s, a, e=e: step_batch(e, s, a))(s, _hold(s) + 0.01)
             for e, s in zip(envs, batch, strict=True)]
    np.testing.assert_array_equal(moved[0].pipeline_state.qpos, moved[1].pipeline_state.qpos)
    one = jax.tree.map(lambda x: x[1], batch[0])
    alone = jax.jit(envs[0].step)(one, _hold(batch[0])[1] + 0.01)
    np.testing.assert_array_equal(alone.pipeline_state.qpos, moved[0].pipeline_state.qpos[1])


def test_config_json_and_train_env_carry_the_engine():
    from bricklax import config

    cfg = dataclasses.replace(EnvConfig(), engine="native", native_threads=1)
    back = config.from_dict(EnvConfig, config.to_dict(cfg))
    assert back.engine == "native" and back.native_threads == 1


@pytest.mark.slow
def test_the_first_call_of_a_fresh_engine_returns_the_derived_fields(pool):
    """A new host batch returns real poses from its very first call (MuJoCo's batch copies out
    only the fields bound before a call): the same geom and camera poses as MJX's first step,
    to the millimetres by which the fingers' contacts differ."""
    envs = [_env(pool, e) for e in ("mjx", "native")]
    state = reset_batch(envs[0], jax.random.PRNGKey(4), N_WORLDS)
    out = [jax.jit(jax.vmap(e.engine.step))(state.pipeline_state) for e in envs]
    for field in ("geom_xpos", "geom_xmat", "cam_xpos", "cam_xmat", "xpos", "cdof"):
        np.testing.assert_allclose(getattr(out[1], field), getattr(out[0], field), atol=5e-3,
                                   err_msg=field)
