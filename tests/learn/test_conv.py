"""The first convolution as space to depth (`conv.space_to_depth`) against the plain one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from bricklax.learn import conv, networks
from bricklax.learn.spec import PolicySpec


@pytest.mark.parametrize("size,channels", [(24, 4), (32, 8), (64, 4), (16, 3)])
def test_space_to_depth_equals_the_strided_convolution(size, channels):
    kx, kw = jax.random.split(jax.random.PRNGKey(size + channels))
    x = jax.random.uniform(kx, (3, size, size, channels))
    w = jax.random.normal(kw, (3, 3, channels, 32))
    plain = lax.conv_general_dilated(x, w, (2, 2), "SAME", dimension_numbers=conv.NHWC,
                                     precision=lax.Precision.HIGHEST)
    blocked = conv.space_to_depth()(x, w, (2, 2), "SAME", dimension_numbers=conv.NHWC,
                                    precision=lax.Precision.HIGHEST)
    assert blocked.shape == plain.shape == (3, size // 2, size // 2, 32)
    np.testing.assert_allclose(blocked, plain, rtol=1e-5, atol=1e-5)
    # the kernel's gradient too, through the loop-safe CPU convolution
    g = jax.random.normal(jax.random.PRNGKey(7), plain.shape)

    def loss(conv_fn, w):
        return (conv_fn(x, w, (2, 2), "SAME", dimension_numbers=conv.NHWC,
                        precision=lax.Precision.HIGHEST) * g).sum()

    dw_plain = jax.grad(lambda w: loss(lax.conv_general_dilated, w))(w)
    dw_blocked = jax.grad(lambda w: loss(conv.space_to_depth(conv.conv_general_dilated), w))(w)
    np.testing.assert_allclose(dw_blocked, dw_plain, rtol=1e-4, atol=1e-4)


def test_space_to_depth_passes_other_convolutions_through():
    x = jnp.ones((1, 15, 15, 4))  # odd: SAME pads one row before the image, no rewrite
    assert not conv.space_to_depth_applies(x.shape, (3, 3, 4, 8), (2, 2), "SAME")
    assert not conv.space_to_depth_applies((1, 16, 16, 4), (3, 3, 4, 8), (1, 1), "SAME")
    assert conv.space_to_depth_applies((1, 16, 16, 4), (3, 3, 4, 8), (2, 2), "SAME")
    assert conv.space_to_depth_applies((1, 16, 16, 4), (3, 3, 4, 8), (2, 2), ((0, 1), (0, 1)))
    w = jax.random.normal(jax.random.PRNGKey(0), (3, 3, 4, 8))
    out = conv.space_to_depth()(x, w, (2, 2), "SAME", dimension_numbers=conv.NHWC)
    ref = lax.conv_general_dilated(x, w, (2, 2), "SAME", dimension_numbers=conv.NHWC)
    np.testing.assert_array_equal(out, ref)


def test_first_layer_modes():
    assert conv.first_layer("plain", backend="cpu") is conv.conv_general_dilated
    assert conv.first_layer("plain", backend="gpu") is lax.conv_general_dilated
    assert conv.first_layer("space_to_depth", backend="gpu") is not lax.conv_general_dilated
    with pytest.raises(ValueError, match="first convolution 'auto'"):
        conv.first_layer("auto")
    with pytest.raises(ValueError, match="no dilation"):
        conv.space_to_depth()(jnp.ones((1, 8, 8, 4)), jnp.ones((3, 3, 4, 8)), (2, 2), "SAME",
                              rhs_dilation=(2, 2), dimension_numbers=conv.NHWC)


def test_policy_outputs_and_parameters_do_not_depend_on_the_first_convolution():
    obs = {"image": jax.random.randint(jax.random.PRNGKey(1), (5, 32, 32, 4), 0, 256
                                       ).astype(jnp.uint8),
           "state": jax.random.uniform(jax.random.PRNGKey(2), (5, networks.STATE_DIM),
                                       minval=-1.0, maxval=1.0)}
    plain = networks.policy_module(PolicySpec(first_conv="plain"))
    blocked = networks.policy_module(PolicySpec(first_conv="space_to_depth"))
    params = networks.init_policy(jax.random.PRNGKey(0), (32, 32, 4), module=plain)
    params_b = networks.init_policy(jax.random.PRNGKey(0), (32, 32, 4), module=blocked)
    assert jax.tree.structure(params) == jax.tree.structure(params_b)
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(params_b), strict=True):
        np.testing.assert_array_equal(a, b)
    out = networks.apply_policy(params, obs, plain)
    out_b = networks.apply_policy(params, obs, blocked)
    np.testing.assert_allclose(out_b, out, rtol=1e-5, atol=1e-5)
