"""The privileged auxiliary head: its label, its loss, and a policy that loads without it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.learn import networks
from bricklax.learn.dagger import losses
from bricklax.learn.spec import PolicySpec


def yaw_quat(deg):
    a = np.deg2rad(deg) / 2
    return jnp.asarray([np.cos(a), 0.0, 0.0, np.sin(a)], jnp.float32)


def test_privileged_label_scales_and_zeros():
    info = {"target_pos": jnp.asarray([0.805, 0.198, 0.03]),
            "target_quat": yaw_quat(11.0),
            "plan_pos": jnp.asarray([0.8, 0.2, 0.03]), "plan_quat": yaw_quat(10.0),
            "grasp": jnp.concatenate([jnp.asarray([0.01, -0.002, 0.0]), yaw_quat(-2.0)])}
    np.testing.assert_allclose(losses.privileged_label(info),
                               [0.5, -0.2, 1.0, 1.0, -0.2, -2.0], atol=1e-4)
    exact = {"target_pos": jnp.zeros((4, 3)), "target_quat": jnp.zeros((4, 4))}
    assert losses.privileged_label(exact).shape == (4, losses.AUX_DIM)
    assert not np.any(losses.privileged_label(exact))


@pytest.mark.slow
def test_aux_loss_reaches_the_encoder_and_the_policy_loads_without_the_head():
    module = networks.policy_module(PolicySpec(aux_dim=losses.AUX_DIM))
    shape = (16, 16, 4)
    params = networks.init_policy(jax.random.PRNGKey(0), shape, module=module)
    assert "aux_head" in params
    obs = {"image": jax.random.randint(jax.random.PRNGKey(1), (5, *shape), 0, 255).astype(
        jnp.uint8), "state": jnp.zeros((5, 17))}
    label = jnp.zeros((5, 6))
    aux = jnp.ones((5, losses.AUX_DIM))
    bc = losses.bc_loss(params, module, obs, label)
    assert losses.bc_aux_loss(params, module, obs, label, aux, 0.0) == pytest.approx(bc)
    assert losses.bc_aux_loss(params, module, obs, label, aux, 1.0) > bc
    # the auxiliary term alone moves the encoder's parameters
    grads = jax.grad(lambda p: losses.bc_aux_loss(p, module, obs, label, aux, 1.0)
                     - losses.bc_loss(p, module, obs, label))(params)
    assert float(jnp.abs(grads["encoder"]["Dense_0"]["kernel"]).max()) > 0
    # the plain network acts with the head's parameters present, as with the head
    plain = networks.apply_policy(params, obs, networks.policy_module())
    np.testing.assert_allclose(plain, networks.apply_policy(params, obs, module), atol=1e-6)
