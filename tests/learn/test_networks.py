"""Networks: shapes, bounds, gradients, the DAgger -> SAC hand-over, tanh-Gaussian density."""

import flax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.learn import networks as N
from bricklax.learn.spec import PolicySpec

IMAGE = (24, 24, 4)

# Everything jitted once per shape (eager dispatch of a CNN is slow). Inits take an RBG key:
# on CPU, compiling threefry for every conv kernel's truncated normal costs seconds per init.
init_policy = jax.jit(N.init_policy, static_argnums=(1,), static_argnames=("module",))
init_actor = jax.jit(N.init_actor, static_argnums=(1,), static_argnames=("module",))
init_twin_q = jax.jit(N.init_twin_q, static_argnums=(1,), static_argnames=("module",))
apply_policy = jax.jit(N.apply_policy, static_argnames=("module", "pre_tanh", "unit"))
apply_actor = jax.jit(N.apply_actor, static_argnames=("module",))
apply_twin_q = jax.jit(N.apply_twin_q, static_argnames=("module",))


def init_key(seed):
    return jax.random.key(seed, impl="unsafe_rbg")


def _obs(seed, lead, image_shape=IMAGE):
    rng = np.random.default_rng(seed)
    return {
        "image": rng.integers(0, 256, (*lead, *image_shape), dtype=np.uint8),
        "state": rng.normal(size=(*lead, N.STATE_DIM)).astype(np.float32),
    }


@pytest.fixture(scope="module")
def params():
    k = jax.random.split(init_key(0), 3)
    return {
        "policy": init_policy(k[0], IMAGE),
        "actor": init_actor(k[1], IMAGE),
        "q": init_twin_q(k[2], IMAGE),
    }


@pytest.mark.parametrize("lead", [(3,), (2, 5)])
def test_output_shapes_and_bounds(params, lead):
    obs = _obs(1, lead)
    action = apply_policy(params["policy"], obs)
    mean, log_std = apply_actor(params["actor"], obs)
    q = apply_twin_q(params["q"], obs, action)
    assert action.shape == (*lead, 6) and action.dtype == jnp.float32
    assert mean.shape == log_std.shape == (*lead, 6)
    assert q.shape == (*lead, 2)
    assert bool(jnp.all(jnp.abs(action) <= 1.0))
    assert bool(jnp.all((log_std >= N.LOG_STD_MIN) & (log_std <= N.LOG_STD_MAX)))
    # Fresh log-std head: zero kernel, so exp(init_log_std) everywhere.
    np.testing.assert_allclose(log_std, -1.0, atol=1e-6)


def test_saturated_pre_tanh_still_bounded(params):
    obs = _obs(2, (4,))
    scaled = dict(params["policy"])
    scaled["mean"] = {
        "kernel": params["policy"]["mean"]["kernel"] * 1e4,
        "bias": params["policy"]["mean"]["bias"],
    }
    pre = apply_policy(scaled, obs, pre_tanh=True)
    action = apply_policy(scaled, obs)
    unit = apply_policy(scaled, obs, unit=True)
    assert float(jnp.max(jnp.abs(pre))) > 10.0
    assert bool(jnp.all(jnp.abs(action) <= 1.0))
    np.testing.assert_array_equal(unit, jnp.tanh(pre))
    # the env action is the unit step from the current joints, at most ACTION_STEP away
    joints = obs["state"][..., :6]
    np.testing.assert_allclose(
        action, jnp.clip(joints + N.ACTION_STEP * N.step_of_unit(unit), -1, 1), atol=1e-6
    )
    assert bool(jnp.all(jnp.abs(action - jnp.clip(joints, -1, 1)) <= N.ACTION_STEP + 1e-6))


def test_unit_steps_cover_every_command_the_env_executes():
    """ACTION_STEP exceeds the env's per-step joint limit, and action_to_unit inverts
    unit_to_action wherever the target is within reach."""
    from bricklax.sim import cell

    env_step = 2.0 * cell.JOINT_MAX_SPEED * N.CONTROL_DT / (cell.JOINT_UPPER - cell.JOINT_LOWER)
    assert np.all(N.ACTION_STEP > env_step)
    state = jnp.zeros((5, 17)).at[:, :6].set(jnp.linspace(-0.6, 0.6, 5)[:, None])
    unit = jnp.linspace(-1, 1, 30).reshape(5, 6)
    back = N.action_to_unit(state, N.unit_to_action(state, unit))
    np.testing.assert_allclose(back, unit, atol=1e-5)
    far = N.action_to_unit(state, jnp.ones((5, 6)))  # beyond one step: a full-speed step
    assert bool(jnp.all(far[:4] == 1.0))


def test_step_is_cubed_with_a_linear_knee_and_its_inverse_has_bounded_slope():
    u = jnp.array([-1.0, -0.5, -0.1, -0.05, 0.0, 0.02, 0.1, 0.3, 1.0])
    expected = jnp.array([-1.0, -0.125, -1e-3, -5e-4, 0.0, 2e-4, 1e-3, 0.027, 1.0])
    np.testing.assert_allclose(N.step_of_unit(u), expected, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(N.unit_of_step(N.step_of_unit(u)), u, atol=1e-6)
    # a float32 rounding of an at-rest target moves the label by at most 100x, not a cube root
    tiny = jnp.float32(6e-8)
    assert float(N.unit_of_step(tiny)) == pytest.approx(6e-6, rel=1e-4)
    assert float(N.unit_of_step(tiny)) < 1e-3 < float(jnp.cbrt(tiny))


def test_gradients_finite_and_nonzero(params):
    obs = _obs(3, (4,))
    target = jnp.full((4, 6), 0.3)

    def bc_loss(p):
        return jnp.mean((apply_policy(p, obs) - target) ** 2)

    def q_loss(p):
        return jnp.mean(apply_twin_q(p, obs, target) ** 2)

    for loss, p in [(bc_loss, params["policy"]), (q_loss, params["q"])]:
        grads = jax.jit(jax.grad(loss))(p)
        leaves = jax.tree.leaves(grads)
        assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves)
        conv = (
            grads["encoder"]["Conv_0"]["kernel"]
            if "encoder" in grads
            else grads["heads"]["encoder"]["Conv_0"]["kernel"]
        )
        assert float(jnp.abs(conv).sum()) > 0.0  # gradient reaches the first conv layer


def test_actor_gradients_through_tanh_gaussian_sample(params):
    obs = _obs(3, (4,))

    def sac_actor_loss(p):  # alpha * log_prob - Q stand-in, reparameterised
        mean, log_std = N.apply_actor(p, obs)
        action, log_prob = N.sample_tanh_gaussian(mean, log_std, jax.random.key(0))
        return jnp.mean(0.2 * log_prob - jnp.sum(action, axis=-1))

    grads = jax.jit(jax.grad(sac_actor_loss))(params["actor"])
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grads))
    assert float(jnp.abs(grads["log_std"]["kernel"]).sum()) > 0.0
    assert float(jnp.abs(grads["policy"]["encoder"]["Conv_0"]["kernel"]).sum()) > 0.0


def test_actor_mean_head_is_the_dagger_policy(params):
    obs = _obs(4, (2, 3))
    actor = init_actor(init_key(9), IMAGE, policy_params=params["policy"])
    assert jax.tree.structure(actor["policy"]) == jax.tree.structure(params["policy"])
    handed_over = N.actor_from_policy(params["actor"], params["policy"])
    assert handed_over["policy"] is params["policy"]  # the plain assignment is the mapping
    assert handed_over["log_std"] is params["actor"]["log_std"]
    mean, _ = apply_actor(actor, obs)
    np.testing.assert_array_equal(
        N.deterministic_action(mean), apply_policy(params["policy"], obs, unit=True)
    )
    np.testing.assert_array_equal(mean, apply_policy(params["policy"], obs, pre_tanh=True))
    # Equivalent hand-written mapping.
    by_hand = dict(params["actor"])
    by_hand["policy"] = params["policy"]
    np.testing.assert_array_equal(apply_actor(by_hand, obs)[0], mean)


def test_actor_from_policy_rejects_mismatched_tree(params):
    small = jax.eval_shape(
        lambda k: N.init_policy(k, IMAGE, module=N.PolicyNetwork(hidden=(64,))), init_key(0)
    )
    with pytest.raises(ValueError, match="same hidden sizes"):
        N.actor_from_policy(params["actor"], small)


def test_tanh_gaussian_log_prob_matches_independent_formula():
    mean = jnp.array([[0.3, -1.2, 2.0], [0.0, 0.5, -0.1]])
    log_std = jnp.array([[-0.5, 0.2, -2.0], [1.0, -5.0, 0.0]])
    action, log_prob = N.sample_tanh_gaussian(mean, log_std, jax.random.key(5))
    assert action.shape == mean.shape and log_prob.shape == (2,)
    a = np.asarray(action, np.float64)
    u = np.arctanh(a)
    std = np.exp(np.asarray(log_std, np.float64))
    normal = -0.5 * ((u - np.asarray(mean)) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi))
    expected = np.sum(normal - np.log(1.0 - a**2), axis=-1)
    np.testing.assert_allclose(log_prob, expected, rtol=1e-4, atol=1e-3)


def test_tanh_gaussian_density_integrates_to_histogram():
    # 1-d: Monte-Carlo histogram of tanh(u) against exp(log_prob) at the bin centres.
    mean, log_std = jnp.array([0.4]), jnp.array([-0.3])
    keys = jax.random.split(jax.random.key(6), 200_000)
    actions, _ = jax.jit(jax.vmap(lambda k: N.sample_tanh_gaussian(mean, log_std, k)))(keys)
    hist, edges = np.histogram(np.asarray(actions[:, 0]), bins=40, range=(-0.95, 0.95))
    density = hist / (len(keys) * (edges[1] - edges[0]))
    centres = 0.5 * (edges[:-1] + edges[1:])
    u = jnp.arctanh(jnp.asarray(centres))[:, None]
    predicted = np.exp(N.tanh_gaussian_log_prob(u, mean, log_std))
    np.testing.assert_allclose(density, predicted, rtol=0.08, atol=0.02)
    # Total mass of the density over (-1, 1) is 1 (trapezoid in u-space = change of variables).
    grid = jnp.linspace(-8, 8, 20001)[:, None]
    mass = np.trapezoid(
        np.exp(N.tanh_gaussian_log_prob(grid, mean, log_std))
        * (1 - np.tanh(np.asarray(grid[:, 0])) ** 2),
        np.asarray(grid[:, 0]),
    )
    np.testing.assert_allclose(mass, 1.0, atol=1e-4)


def test_log_prob_stable_when_saturated():
    u = jnp.array([[30.0, -30.0]])
    lp = N.tanh_gaussian_log_prob(u, jnp.zeros((1, 2)), jnp.zeros((1, 2)))
    assert bool(jnp.isfinite(lp).all())


def test_twin_q_heads_have_separate_params(params):
    q = params["q"]
    for leaf in jax.tree.leaves(q):
        assert leaf.shape[0] == 2
    kernel = q["heads"]["encoder"]["Conv_0"]["kernel"]
    assert not np.allclose(kernel[0], kernel[1])
    values = apply_twin_q(q, _obs(7, (5,)), jnp.zeros((5, 6)))
    assert not np.allclose(values[:, 0], values[:, 1])
    # Each head alone is one QNetwork.
    head0 = jax.tree.map(lambda x: x[0], q["heads"])
    single = jax.jit(N.QNetwork().apply)({"params": head0}, _obs(7, (5,)), jnp.zeros((5, 6)))
    np.testing.assert_allclose(single, values[:, 0], rtol=1e-5, atol=1e-6)


def test_critic_encoder_is_separate_from_actor(params):
    actor_keys = set(params["actor"])
    assert actor_keys == {"policy", "log_std"}
    assert "encoder" in params["q"]["heads"]  # critic owns its encoder


def test_bfloat16_encoder_runs():
    module = N.policy_module(dtype=jnp.bfloat16)
    p = init_policy(init_key(0), IMAGE, module=module)
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(p))
    obs = _obs(1, (3,))
    action = apply_policy(p, obs, module=module)
    assert action.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(action)))
    reference = apply_policy(p, obs)  # same params in float32
    np.testing.assert_allclose(action, reference, atol=0.1)
    twin = N.critic_module(dtype=jnp.bfloat16)
    qp = jax.eval_shape(lambda k: N.init_twin_q(k, IMAGE, module=twin), jax.random.key(2))
    assert jax.eval_shape(lambda: N.apply_twin_q(qp, obs, action, module=twin)).dtype == jnp.float32


def test_jit_vmap_and_scan(params):
    obs = _obs(8, (4, 3))  # vmap over 4, batch of 3 inside
    policy = jax.jit(jax.vmap(N.apply_policy, in_axes=(None, 0)))
    batched = policy(params["policy"], obs)
    flat = apply_policy(params["policy"], jax.tree.map(lambda x: x.reshape(12, *x.shape[2:]), obs))
    np.testing.assert_allclose(batched.reshape(12, 6), flat, rtol=1e-5, atol=1e-6)

    def step(carry, o):
        mean, log_std = apply_actor(params["actor"], o)
        key, sub = jax.random.split(carry)
        action, log_prob = N.sample_tanh_gaussian(mean, log_std, sub)
        return key, (action, log_prob)

    _, (actions, log_probs) = jax.jit(lambda k: jax.lax.scan(step, k, obs))(jax.random.key(0))
    assert actions.shape == (4, 3, 6) and log_probs.shape == (4, 3)
    assert bool(jnp.all(jnp.abs(actions) <= 1.0))


@pytest.mark.parametrize("size", [16, 64, 128])
def test_image_sizes_and_parameter_counts(size):
    # eval_shape traces without compiling: shapes and counts at full size cost nothing.
    shape = (size, size, 4)
    key = jax.random.key(0)
    policy = jax.eval_shape(lambda k: N.init_policy(k, shape), key)
    actor = jax.eval_shape(lambda k: N.init_actor(k, shape), key)
    q = jax.eval_shape(lambda k: N.init_twin_q(k, shape), key)
    n_policy, n_actor, n_q = (N.count_params(p) for p in (policy, actor, q))
    print(f"{size}x{size}: policy {n_policy:,}  actor {n_actor:,}  twin Q {n_q:,}")
    assert n_actor - n_policy == 256 * 6 + 6  # the log-std head only
    # Per head: the policy's layers, plus the action input to fc_0, with a 1-way output.
    assert n_q == 2 * (n_policy + 6 * 256 - (256 * 6 + 6) + (256 + 1))
    if size == 64:
        assert n_policy == 741_638 and n_q == 1_483_778  # 54 state features into fc_0
        assert n_policy + n_actor + n_q < 5_000_000
    obs = _obs(1, (2,), shape)
    assert jax.eval_shape(N.apply_policy, policy, obs).shape == (2, 6)
    assert jax.eval_shape(N.apply_twin_q, q, obs, jnp.zeros((2, 6))).shape == (2, 2)


def test_the_three_layer_encoder_has_its_layers_and_parameters():
    spec = PolicySpec(image_size=24, cameras="both", encoder="cnn3")
    module = N.policy_module(spec)
    params = jax.eval_shape(lambda k: N.init_policy(k, spec.image_shape, module=module),
                            jax.random.key(0))
    convs = sorted(k for k in params["encoder"] if k.startswith("Conv"))
    assert convs == ["Conv_0", "Conv_1", "Conv_2"]
    # 3 x 3 kernels 8 -> 32 -> 64 -> 64 at strides 2: 24 px -> 3 x 3 x 64 into the 128 feature
    encoder = (9 * 8 * 32 + 32) + (9 * 32 * 64 + 64) + (9 * 64 * 64 + 64) + (576 * 128 + 128) + 256
    head = (128 + N.STATE_FEATURES) * 256 + 256 + 256 * 256 + 256 + 256 * 6 + 6
    assert N.count_params(params) == encoder + head == 246_054
    obs = _obs(1, (2,), spec.image_shape)
    assert jax.eval_shape(lambda p: N.apply_policy(p, obs, module), params).shape == (2, 6)


def test_too_small_image_is_refused():
    with pytest.raises(ValueError, match="at least 16"):
        init_policy(init_key(0), (8, 8, 4))


def test_state_features_by_hand():
    state = np.zeros((N.STATE_DIM,), np.float32)
    state[0] = 0.5  # joint 1 over [-pi, pi]: pi / 2
    state[5] = -1.0  # joint 6 at its lower limit, -6.981 rad
    state[11] = np.pi / 6  # target yaw, radians
    f = np.asarray(N.state_features(jnp.asarray(state)))
    assert f.shape == (N.STATE_FEATURES,) == (54,)
    np.testing.assert_array_equal(f[:17], state)
    sin, cos = f[17:26], f[26:35]
    np.testing.assert_allclose(sin[0], 1.0, atol=1e-4)
    np.testing.assert_allclose(cos[0], 0.0, atol=1e-4)
    np.testing.assert_allclose(sin[5], np.sin(-6.981), atol=1e-5)
    np.testing.assert_allclose(sin[8], 0.5, atol=1e-6)
    np.testing.assert_allclose(cos[8], np.cos(np.pi / 6), atol=1e-6)
    # joint 2 at normalized 0 sits at the middle of its range, not at 0 rad
    mid = 0.5 * (-1.658 + 2.705)
    np.testing.assert_allclose(sin[1], np.sin(mid), atol=1e-5)
    # the wrist's 20 deg (0.05 of the normalized input's [-1, 1]) moves its sin / cos by ~0.35
    turned = state.copy()
    turned[5] += 2.0 * np.deg2rad(20.0) / (2 * 6.981)
    g = np.asarray(N.state_features(jnp.asarray(turned)))
    assert abs(turned[5] - state[5]) < 0.051
    assert np.hypot(g[22] - sin[5], g[31] - cos[5]) > 0.34


def test_without_tool_features_the_input_is_the_rest():
    """`tool_features=False` (the ablation) drops exactly the last TOOL_FEATURES columns, and the
    network's first layer is that much narrower; the full input is the default."""
    state = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (3, N.STATE_DIM)), jnp.float32)
    full = np.asarray(N.state_features(state))
    rest = np.asarray(N.state_features(state, tool_features=False))
    tool = N.kinematics.TOOL_FEATURES
    assert full.shape == (3, N.STATE_FEATURES) and rest.shape == (3, N.STATE_FEATURES - tool)
    np.testing.assert_array_equal(rest, full[:, :-tool])
    with_tool = init_policy(init_key(0), (16, 16, 4))
    no_tool = N.policy_module(PolicySpec(tool_features=False))
    without = init_policy(init_key(0), (16, 16, 4), module=no_tool)
    assert with_tool["fc_0"]["kernel"].shape == (N.FEATURE_DIM + N.STATE_FEATURES, 256)
    assert without["fc_0"]["kernel"].shape == (N.FEATURE_DIM + N.STATE_FEATURES - tool, 256)
    obs = N.dummy_observation((16, 16, 4))
    out = N.apply_policy(without, obs, no_tool)
    assert out.shape == (1, N.ACTION_DIM) and np.isfinite(np.asarray(out)).all()
    with pytest.raises(flax.errors.ScopeParamShapeError):  # one's params do not fit the other
        N.apply_policy(without, obs)
