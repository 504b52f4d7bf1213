"""The residual policy's pieces against known values: it starts as its base exactly, its
correction is bounded, the critics' privileged input reads the simulator's errors at their
scales, the bound ramps, the placement reward is the placing bonus alone, and the residual
spec survives its JSON round trip into the evaluation's network."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.learn import networks, residual, sac
from bricklax.learn.sac import residual_train
from bricklax.learn.spec import PolicySpec
from bricklax.sim import reward, rotations

SPEC = PolicySpec(image_size=16, cameras="both")
IMAGE = SPEC.image_shape


def _obs(key, n=5):
    k1, k2 = jax.random.split(key)
    return {"image": jax.random.randint(k1, (n, *IMAGE), 0, 255).astype(jnp.uint8),
            "state": jax.random.uniform(k2, (n, networks.STATE_DIM), minval=-1.0, maxval=1.0)}


def _params(key):
    k_base, k_head = jax.random.split(key)
    base = networks.init_policy(k_base, IMAGE, module=networks.policy_module(SPEC))
    return base, residual.init_head(k_head)


def test_a_fresh_residual_policy_acts_as_its_base_exactly():
    base, head = _params(jax.random.PRNGKey(0))
    obs = _obs(jax.random.PRNGKey(1))
    res_spec = dataclasses.replace(SPEC, residual_bound=0.25)
    module = residual.policy_module(res_spec)
    assert isinstance(module, residual.ResidualPolicy)
    assert isinstance(residual.policy_module(SPEC), networks.PolicyNetwork)
    params = residual.residual_params(base, head)
    got = networks.apply_policy(params, obs, module)
    want = networks.apply_policy(base, obs, networks.policy_module(SPEC))
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    unit = networks.apply_policy(params, obs, module, unit=True)
    want_unit = networks.apply_policy(base, obs, networks.policy_module(SPEC), unit=True)
    np.testing.assert_array_equal(np.asarray(unit), np.asarray(want_unit))


def test_the_correction_is_bounded_and_clipped_to_the_unit_range():
    base = jnp.array([0.0, 0.9, -0.95])[:, None].repeat(6, axis=1)  # three worlds' base units
    z = jnp.zeros((3, residual.FEATURE_DIM)).at[:, -6:].set(base)
    np.testing.assert_array_equal(np.asarray(residual.base_unit(z)), np.asarray(base))
    r = jnp.array([[1.0] * 6, [1.0] * 6, [0.5] * 6])
    c = np.asarray(residual.compose(z, r, 0.25))
    np.testing.assert_allclose(c[0], 0.25)  # 0 + 0.25
    np.testing.assert_allclose(c[1], 1.0)  # 0.9 + 0.25, clipped
    np.testing.assert_allclose(c[2], -0.825)  # -0.95 + 0.125
    assert np.abs(c - np.asarray(base)).max() <= 0.25 + 1e-7


def test_a_trained_head_moves_the_action_by_at_most_the_bound():
    base, head = _params(jax.random.PRNGKey(2))
    head = jax.tree.map(lambda x: x + 3.0, head)  # a saturated residual
    obs = _obs(jax.random.PRNGKey(3))
    module = residual.policy_module(dataclasses.replace(SPEC, residual_bound=0.1))
    unit = networks.apply_policy(residual.residual_params(base, head), obs, module, unit=True)
    base_unit = networks.apply_policy(base, obs, networks.policy_module(SPEC), unit=True)
    gap = np.abs(np.asarray(unit) - np.asarray(base_unit))
    assert gap.max() <= 0.1 + 1e-6 and gap.max() > 0.05


def test_privileged_reads_the_errors_at_their_scales():
    target_quat = rotations.quat_from_yaw(jnp.float32(0.3))
    info = {"target_pos": jnp.array([1.0, 0.5, 0.2]), "target_quat": target_quat,
            "plan_pos": jnp.array([0.99, 0.5, 0.2]), "plan_quat": target_quat,
            "grasp": jnp.array([0.004, -0.002, 0.0, 1.0, 0.0, 0.0, 0.0])}
    # the brick 3 mm east, 2 mm low and turned 1.5 deg, then a half turn (the same box)
    brick_quat = rotations.quat_from_yaw(jnp.float32(0.3 + np.deg2rad(1.5) + np.pi))
    p = residual.privileged(info, jnp.array([1.003, 0.5, 0.198]), brick_quat)
    assert p.shape == (residual.PRIVILEGED_DIM,)
    np.testing.assert_allclose(np.asarray(p[:2]), [1.0, 0.0], atol=1e-4)  # target 10 mm off plan
    np.testing.assert_allclose(np.asarray(p[3:5]), [0.4, -0.2], atol=1e-5)  # in the jaws
    np.testing.assert_allclose(np.asarray(p[6:9]), [0.3, 0.0, -0.2], atol=1e-4)
    np.testing.assert_allclose(float(p[9]), 1.5, atol=1e-3)


def test_the_bound_ramps_over_the_gradient_steps():
    cfg = dataclasses.replace(sac.PRESETS["smoke"], residual_bound=0.2, residual_ramp_steps=100)
    assert float(residual_train.bound_at(cfg, 0)) == 0.0
    assert float(residual_train.bound_at(cfg, 50)) == pytest.approx(0.1)
    assert float(residual_train.bound_at(cfg, 500)) == pytest.approx(0.2)
    flat = dataclasses.replace(cfg, residual_ramp_steps=0)
    assert float(residual_train.bound_at(flat, 0)) == pytest.approx(0.2)


def test_the_placement_reward_is_the_placing_bonus_alone():
    err = reward.PlacementError(jnp.array([0.004, 0.3]), jnp.zeros((2, 3)))
    r = reward.step_reward(err, jnp.array([True, False]), "placement")
    np.testing.assert_array_equal(np.asarray(r), [1.0, 0.0])
    assert float(reward.step_reward(err, jnp.array([True, False]), "paper")[1]) < 0


def test_residual_settings_are_checked_and_the_spec_keeps_the_bound():
    assert sac.SacConfig().method == "residual" and sac.PRESETS["paper"].method == "full"
    assert sac.SacConfig().env.reward == "placement"
    for bad in ({"method": "partial"}, {"residual_bound": 0.0}, {"residual_bound": 1.5},
                {"demo_fraction": 1.0}, {"demo_rows": -1}):
        with pytest.raises(ValueError, match="sac."):
            sac.SacConfig(**bad)
    spec = residual_train.policy_spec(sac.PRESETS["smoke"], SPEC)
    assert spec.residual_bound == sac.PRESETS["smoke"].residual_bound and spec.trained_by == "sac"
    assert PolicySpec.from_json(spec.to_json()) == spec
    assert residual.base_spec(spec) == dataclasses.replace(SPEC, trained_by="sac")
    with pytest.raises(ValueError, match="residual_bound"):
        PolicySpec(residual_bound=-0.1)


def test_the_potential_reads_the_brick_error():
    priv = jnp.zeros((3, residual.PRIVILEGED_DIM))
    priv = priv.at[1, 6].set(2.0)  # 20 mm east of its target
    priv = priv.at[2, 9].set(-2.0)  # turned 2 deg
    phi = np.asarray(residual.potential(priv))
    np.testing.assert_allclose(phi, [0.0, -(1 - np.exp(-1.0)), -0.5 * (1 - np.exp(-1.0))],
                               rtol=1e-6)
    with pytest.raises(ValueError, match="shaping"):
        sac.SacConfig(shaping=-1.0)


def test_a_shipped_policy_directory_is_a_dagger_policy_to_fine_tune():
    from pathlib import Path

    from bricklax.learn import rundir

    shipped = Path(__file__).parents[2] / "pretrained" / "dagger_vision"
    params, spec = rundir.dagger_policy(shipped)
    assert (spec.image_size, spec.cameras, spec.trained_by) == (32, "both", "dagger")
    settings = rundir.inherited_settings(shipped, spec)
    assert settings["env.uncertainty.grasp_along"] == pytest.approx(0.02)
