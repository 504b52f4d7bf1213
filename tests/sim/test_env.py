import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.sim import cell, contract, designs, held_brick, render
from bricklax.sim import env as E
from bricklax.sim.batch import episode_summary, reset_batch, reset_capacity, step_batch
from bricklax.sim.env_config import EnvConfig

N_WORLDS = 4
MAX_STEPS = 6


@pytest.fixture(scope="module")
def setup():
    pool = designs.training_pool(3).designs
    # the scan renderer on every backend: these tests compare images byte for byte, which the
    # GPU kernel ("auto" there) matches only up to edge pixels (tests/sim/test_render_kernel.py)
    env = E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, max_steps=MAX_STEPS,
                                     render_method="scan"))
    reset = jax.jit(lambda key: reset_batch(env, key, N_WORLDS))
    step = jax.jit(lambda s, a: step_batch(env, s, a))
    return pool, env, reset, step


def _hold(state):
    """Actions that command the current joint targets: the arm holds still."""
    return jax.vmap(contract.normalize_joints)(state.info["q_cmd"])


def test_targets_are_the_designs_brick_poses(setup):
    pool, env, reset, step = setup
    state = reset(jax.random.PRNGKey(1))
    params = np.asarray(state.info["design"])
    assert len({tuple(p) for p in params.round(6)}) > 1  # worlds carry different designs
    ids = env.ids
    for w in range(N_WORLDS):
        pos, quat = designs.brick_targets(params[w].astype(np.float64))
        k = int(state.info["brick_index"][w])
        np.testing.assert_allclose(state.info["target_pos"][w], pos[k], atol=1e-5)
        np.testing.assert_allclose(state.info["target_quat"][w], quat[k], atol=1e-5)
        mocap = np.asarray(state.pipeline_state.mocap_pos[w][ids.wall_mocap])
        np.testing.assert_allclose(mocap[:k], pos[:k], atol=1e-5)  # bricks 0..k-1 are laid
        assert np.all(mocap[k:, 2] < -1.0)  # the rest wait below the floor
        # the 17-d state: joints, target position + rpy, normalized design
        obs = np.asarray(state.obs["state"][w])
        assert obs.shape == (contract.STATE_DIM,)
        np.testing.assert_allclose(obs[6:9], pos[k], atol=1e-5)
        np.testing.assert_allclose(obs[12:], designs.normalize_params(params[w]), atol=1e-5)


def test_start_pose_holds_the_brick_at_the_post_pick_pose(setup):
    pool, env, reset, step = setup
    state = reset(jax.random.PRNGKey(2))
    q = np.asarray(state.pipeline_state.qpos[:, env.ids.arm_qpos])
    np.testing.assert_allclose(q, np.tile(cell.Q_POST_PICK, (N_WORLDS, 1)), atol=1e-5)
    brick = np.asarray(state.pipeline_state.xpos[:, env.ids.brick_held_body])
    tcp = np.asarray(state.pipeline_state.site_xpos[:, env.ids.tcp_site])
    np.testing.assert_allclose(brick, tcp, atol=2e-3)


def test_rollout_is_finite_deterministic_and_resets(setup):
    pool, env, reset, step = setup

    def rollout(seed):
        state = reset(jax.random.PRNGKey(seed))
        dones, rewards = [], []
        for _ in range(MAX_STEPS + 2):
            state = step(state, _hold(state))
            dones.append(np.asarray(state.done))
            rewards.append(np.asarray(state.reward))
        return state, np.array(dones), np.array(rewards)

    s1, d1, r1 = rollout(3)
    s2, d2, r2 = rollout(3)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(np.asarray(s1.obs["image"]), np.asarray(s2.obs["image"]))
    assert np.all(np.isfinite(r1))
    assert np.all(np.isfinite(np.asarray(s1.pipeline_state.qpos)))
    # holding still at the pile never succeeds: every world times out at MAX_STEPS, then restarts
    assert d1[: MAX_STEPS - 1].sum() == 0
    assert d1[MAX_STEPS - 1].all()
    assert np.asarray(s1.info["env_steps"]).tolist() == [2] * N_WORLDS
    assert r1.max() < 0  # far from the wall the shaped reward is negative


def test_timeout_metrics(setup):
    pool, env, reset, step = setup
    state = reset(jax.random.PRNGKey(4))
    for _ in range(MAX_STEPS):
        state = step(state, _hold(state))
    assert np.asarray(state.done).all()
    assert np.asarray(state.metrics["timeout"]).all()
    assert not np.asarray(state.metrics["success"]).any()
    # truncation describes the step that ended (what a learner bootstraps through), also
    # where the world was reset in it; the episode bookkeeping starts afresh
    assert np.asarray(state.info["truncation"]).all()
    assert np.asarray(state.info["env_steps"]).tolist() == [0] * N_WORLDS
    summary = episode_summary(state.metrics, state.done)
    assert summary["episodes"] == N_WORLDS and summary["timeout"] == 1.0


def test_collision_ends_the_episode(setup):
    pool, env, reset, step = setup
    state = reset(jax.random.PRNGKey(5))
    ids = env.ids
    data = state.pipeline_state
    # put a laid brick 3 cm inside the held brick: a deep contact on the next step
    brick = data.xpos[:, ids.brick_held_body]
    mocap = data.mocap_pos.at[:, ids.wall_mocap[0]].set(brick + jnp.array([0.0, 0.0, -0.03]))
    state = state.replace(pipeline_state=data.replace(mocap_pos=mocap))
    state = step(state, _hold(state))
    assert np.asarray(state.done).all()
    assert np.asarray(state.metrics["collision"]).all()
    assert np.asarray(state.info["env_steps"]).tolist() == [0] * N_WORLDS  # auto-reset


def test_image_sees_the_laid_bricks(setup):
    pool, env, reset, step = setup
    design = designs.Design("linear", 0.85, 0.0, 0.02)
    state = jax.jit(env.reset_to)(jax.random.PRNGKey(0), jnp.asarray(design.params), 12)
    img = np.asarray(state.obs["image"])
    assert img.shape == (16, 16, 4) and img.dtype == np.uint8
    depth = np.asarray(render.depth_from_uint8(img[..., 3]))
    # two courses laid: something stands above the floor (2 m below the camera) in view
    assert depth.min() < 2.0 - 0.1
    assert np.isclose(np.median(depth), 2.0, atol=0.02)  # most of the view is floor


def test_bad_input_is_an_error_before_compiling(setup):
    pool, env, reset, step = setup
    state = reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="shape"):
        step_batch(env, state, jnp.zeros((N_WORLDS, 5)))
    with pytest.raises(ValueError, match="angle"):
        E.BrickEnv([[0.85, 40.0, 0.02, 0.0, 0.0]])
    with pytest.raises(ValueError, match="start"):
        env.reset_to(jax.random.PRNGKey(0), np.array([2.0, 0.0, 0.02, 0.0, 0.0]), 0)
    with pytest.raises(ValueError, match="brick_index"):
        env.reset_to(jax.random.PRNGKey(0), designs.Design("linear", 0.85, 0.0, 0.02).params, 18)
    with pytest.raises(ValueError, match="image_height"):
        EnvConfig(image_height=2)
    with pytest.raises(ValueError, match="physics_dt"):
        EnvConfig(physics_dt=0.5)
    with pytest.raises(ValueError, match="solver_iterations"):
        EnvConfig(solver_iterations=-1)
    with pytest.raises(ValueError, match="integrator"):
        EnvConfig(integrator="rk5")


@pytest.mark.parametrize("field,bad,allowed", [
    ("wall_contacts", "glue", "'physics', 'analytic', 'kinematic', 'rigid'"),
    ("integrator", "rk4", "'', 'euler', 'implicitfast'"),
    ("engine", "warp", "'auto', 'mjx', 'native'"),
    ("success", "close", "'paper', 'strict'"),
    ("reward", "dense", "'paper', 'precision', 'placement'"),
    ("render_method", "gl", "'scan', 'stacked', 'pallas', 'auto'"),
    ("max_steps", 0, ">= 1"),
])
def test_a_bad_setting_says_what_it_got_and_what_is_allowed(field, bad, allowed):
    with pytest.raises(ValueError) as err:
        EnvConfig(**{field: bad})
    assert str(err.value) == f"EnvConfig.{field} = {bad!r} is invalid (allowed: {allowed})"


def test_physics_overrides_change_a_copy_of_the_model(setup):
    """physics_dt / solver_iterations set the env's own model; the caller's is left alone."""
    pool, env, _, _ = setup
    fast = E.BrickEnv(pool, EnvConfig(substeps=4, physics_dt=0.01, solver_iterations=3,
                                      integrator="implicitfast"))
    assert fast.control_dt == pytest.approx(env.control_dt)  # 4 x 10 ms = 8 x 5 ms
    assert fast.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert env.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert fast.mj_model.opt.timestep == pytest.approx(0.01)
    assert fast.mj_model.opt.iterations == 3 and fast.mj_model.opt.ls_iterations == 3
    shared = E.BrickEnv(pool, EnvConfig(solver_iterations=2), mj_model=env.mj_model)
    assert shared.mj_model.opt.iterations == 2
    assert env.mj_model.opt.iterations == 20 and env.mj_model.opt.timestep == pytest.approx(0.005)


def test_joint_normalization_round_trips():
    q = np.random.default_rng(0).uniform(cell.JOINT_LOWER, cell.JOINT_UPPER, size=(16, 6))
    a = np.asarray(contract.normalize_joints(q))
    assert np.all(np.abs(a) <= 1.0)
    np.testing.assert_allclose(np.asarray(contract.denormalize_joints(a)), q, atol=1e-5)


def test_reset_to_places_the_wall_where_given(setup):
    pool, env, reset, step = setup
    params = jnp.asarray(pool[0].params, jnp.float32)
    pos, quat = designs.brick_targets(np.asarray(pool[0].params, float))
    built = pos + np.array([0.003, -0.002, 0.0])  # where bricks actually settled
    state = env.reset_to(jax.random.PRNGKey(0), params, 5, wall=(built, quat))
    mocap = np.asarray(state.pipeline_state.mocap_pos[env.ids.wall_mocap])
    np.testing.assert_allclose(mocap[:5], built[:5], atol=1e-6)
    assert np.all(mocap[5:, 2] < -1.0)
    np.testing.assert_allclose(state.info["target_pos"], pos[5], atol=1e-5)  # target unchanged
    with pytest.raises(ValueError, match="wall poses"):
        env.reset_to(jax.random.PRNGKey(0), params, 5, wall=(built[:3], quat))


def test_reset_kinematics_equal_a_forward_pass(setup):
    """The wall is placed without an mjx.forward; every frame it changes matches one."""
    pool, env, reset, step = setup
    from mujoco import mjx

    state = env.reset_to(jax.random.PRNGKey(0), jnp.asarray(pool[1].params, jnp.float32), 9)
    data = state.pipeline_state
    full = jax.jit(mjx.forward)(env.mjx_model, data)
    for name in ("xpos", "xquat", "xmat", "geom_xpos", "geom_xmat", "site_xpos", "cam_xpos"):
        np.testing.assert_allclose(
            getattr(data, name), getattr(full, name), atol=2e-5, err_msg=name
        )


@pytest.mark.slow
@pytest.mark.parametrize("mode, pairs", [("analytic", 3), ("kinematic", 0)])
def test_analytic_modes_detect_wall_collisions(setup, mode, pairs):
    """analytic keeps the floor and two finger-pad pairs, kinematic none (the weld carries the
    brick); both find a wall brick 3 cm inside the held one and none 1 cm below it."""
    pool, env, reset, step = setup
    cfg = EnvConfig(image_height=16, image_width=16, max_steps=MAX_STEPS, wall_contacts=mode)
    fast = E.BrickEnv(pool, cfg)
    assert fast.mj_model.npair == pairs
    state = fast.reset_to(jax.random.PRNGKey(0), jnp.asarray(pool[0].params, jnp.float32), 3)
    data = state.pipeline_state
    adr = fast.ids.brick_held_qpos
    brick = data.qpos[adr : adr + 3]
    hold = contract.normalize_joints(state.info["q_cmd"])
    one_step = jax.jit(fast.step)
    s = one_step(state, hold)  # holding still in the air: nothing touched
    assert not bool(s.metrics["collision"]) and not bool(s.done)
    for depth, hit in ((0.03, True), (-0.01, False)):
        below = brick - jnp.array([0.0, 0.0, cell.BRICK_SIZE[2] - depth])
        mocap = data.mocap_pos.at[fast.ids.wall_mocap[0]].set(below)
        s = one_step(state.replace(pipeline_state=data.replace(mocap_pos=mocap)), hold)
        assert bool(s.metrics["collision"]) is hit
    with pytest.raises(ValueError, match="settle_steps"):
        EnvConfig(wall_contacts=mode, settle_steps=5)
    if mode != "kinematic":
        return
    # the floor: the brick's lowest corner 2 cm below z = 0 is a collision, 1 cm above is not
    def floor_depth(d):
        return float(held_brick.floor_penetration(fast.mj_model, fast.ids, d))

    reach = floor_depth(data) + float(brick[2])  # centre to lowest corner
    assert 0.5 * cell.BRICK_SIZE[2] - 1e-6 <= reach <= 0.5 * np.linalg.norm(cell.BRICK_SIZE)
    for z, hit in ((reach - 0.02, True), (reach + 0.01, False)):
        lowered = data.replace(qpos=data.qpos.at[adr + 2].set(z))
        assert (floor_depth(lowered) > cfg.collision_depth) is hit


@pytest.mark.slow
def test_static_layers_are_redrawn_for_reset_worlds_only(setup):
    """The layered image equals one pass over every geom, for worlds that just reset (their
    wall changed) and the rest, on both paths of `refresh_static_layers`: the gathered one (a
    few worlds reset) and the fallback (more than `reset_capacity` at once)."""
    pool, env, reset, step = setup
    n = 20  # reset_capacity(20) = 8
    assert reset_capacity(n) == 8
    state = jax.jit(lambda k: reset_batch(env, k, n))(jax.random.PRNGKey(5))
    full = jax.jit(jax.vmap(env.sensor.render_full))
    per_world = jax.jit(jax.vmap(env.step))
    np.testing.assert_array_equal(np.asarray(state.obs["image"]), full(state.pipeline_state))
    # 3 worlds one step from the time limit, then all 20 together
    hold_step = jax.jit(lambda s: step_batch(env, s, _hold(s)))  # one compile for both
    for ages in ([MAX_STEPS - 1] * 3 + [0] * 17, [MAX_STEPS - 1] * n):
        s = state.replace(info={**state.info, "env_steps": jnp.asarray(ages, jnp.int32)})
        nxt = hold_step(s)
        done = np.asarray(nxt.done) > 0
        assert done.sum() == sum(a == MAX_STEPS - 1 for a in ages)
        # the reset worlds carry new walls, so their old layer would be wrong
        changed = np.any(np.asarray(nxt.pipeline_state.mocap_pos)
                         != np.asarray(s.pipeline_state.mocap_pos), axis=(1, 2))
        assert changed[done].any() and not changed[~done].any()
        np.testing.assert_array_equal(np.asarray(nxt.obs["image"]), full(nxt.pipeline_state))
        ref = per_world(s, _hold(s))  # brax's per-world step: the same images
        np.testing.assert_array_equal(np.asarray(ref.obs["image"]), np.asarray(nxt.obs["image"]))


@pytest.mark.slow
@pytest.mark.parametrize("rule, ends", [("paper", True), ("strict", False)])
def test_success_rule_decides_whether_a_hover_above_the_mark_is_a_placement(rule, ends):
    """The arm holding still at the expert's pre-place pose, 12 cm above the target: at rest
    inside the paper's 0.15 m, so the paper's rule ends the episode as placed; the strict rule
    keeps it going (the brick is not within 10 mm)."""
    from bricklax.expert.core import TcpIK, solve_placement

    pool = designs.training_pool(2).designs
    env = E.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, render=False,
                                     wall_contacts="rigid", success=rule, auto_reset=False))
    # jitted: op by op, the reset, the IK and the forward pass take half a minute on a CPU
    state = jax.jit(env.reset_to)(jax.random.PRNGKey(0),
                                  jnp.asarray(pool[0].params, jnp.float32), 3)
    ik = TcpIK(env)
    q_pre, _, pos_err, _ = jax.jit(lambda s: solve_placement(
        ik, s.pipeline_state.qpos[env.ids.arm_qpos], s.info["target_pos"],
        s.info["target_quat"], s.pipeline_state))(state)
    assert float(pos_err) < 1e-3
    data = state.pipeline_state
    qpos = data.qpos.at[env.ids.arm_qpos].set(q_pre)
    ctrl = data.ctrl.at[env.ids.arm_actuators].set(q_pre)
    data = mjx_forward(env, data.replace(qpos=qpos, ctrl=ctrl, qvel=jnp.zeros_like(data.qvel)))
    state = state.replace(pipeline_state=data, info={**state.info, "q_cmd": q_pre})
    step = jax.jit(env.step)
    for _ in range(3):
        state = step(state, contract.normalize_joints(q_pre))
        if float(state.done):
            break
    pos, _ = env.held_brick_pose(state.pipeline_state)
    height = float(pos[2] - state.info["target_pos"][2])
    assert 0.10 < height < 0.14
    assert bool(state.done) == ends
    assert float(state.metrics["success"]) == float(ends)
    assert float(state.metrics["strict_success"]) == 0.0


def mjx_forward(env, data):
    from mujoco import mjx

    return jax.jit(mjx.forward)(env.mjx_model, data)
