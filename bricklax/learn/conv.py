"""A 2-D convolution whose gradient stays fast inside XLA:CPU loops.

XLA's CPU backend runs the backward convolutions of a CNN about forty times slower inside a
while loop (a `lax.scan` of training steps) than in a program of their own (jax-ml/jax#12868;
benchmarks/RESULTS.md measures this policy's update: 15 ms alone, 600 ms per step in a scan).
`conv_general_dilated` here is a drop-in for `lax.conv_general_dilated` as flax's `nn.Conv`
calls it (NHWC input, HWIO kernel, no dilation, one feature group): its forward pass is
lax's own convolution, and its gradients are written as patch matrices and matrix products
(`dot_general`, `pad`, slices), which XLA:CPU runs at full speed in any loop. The parameters
and their layout are nn.Conv's, so policies move between it and the plain convolution.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

NHWC = ("NHWC", "HWIO", "NHWC")


def _pads(padding, in_hw, kernel_hw, strides):
    if isinstance(padding, str):
        return tuple(lax.padtype_to_pads(in_hw, kernel_hw, strides, padding))
    return tuple(tuple(p) for p in padding)


def _patches(xp, kernel_hw, strides, out_hw):
    """(B, Ho, Wo, KH * KW * C): each output pixel's receptive field, kernel order (kh, kw, c)."""
    (kh_n, kw_n), (sh, sw), (ho, wo) = kernel_hw, strides, out_hw
    cols = [lax.slice(xp, (0, kh, kw, 0),
                      (xp.shape[0], kh + sh * (ho - 1) + 1, kw + sw * (wo - 1) + 1, xp.shape[3]),
                      (1, sh, sw, 1))
            for kh in range(kh_n) for kw in range(kw_n)]
    return jnp.concatenate(cols, axis=-1)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def _conv(x, w, strides, pads, precision):
    return lax.conv_general_dilated(x, w, strides, pads, dimension_numbers=NHWC,
                                    precision=precision)


def _conv_fwd(x, w, strides, pads, precision):
    return _conv(x, w, strides, pads, precision), (x, w)


def _conv_bwd(strides, pads, precision, res, g):
    x, w = res
    kh_n, kw_n, c, o = w.shape
    ho, wo = g.shape[1], g.shape[2]
    xp = lax.pad(x, jnp.zeros((), x.dtype), ((0, 0, 0), (*pads[0], 0), (*pads[1], 0), (0, 0, 0)))
    patches = _patches(xp, (kh_n, kw_n), strides, (ho, wo))  # (B, Ho, Wo, K)
    g2 = g.reshape(-1, o)
    dw = jnp.dot(patches.reshape(-1, kh_n * kw_n * c).T, g2, precision=precision)
    dp = jnp.dot(g2, w.reshape(-1, o).T, precision=precision).reshape(
        g.shape[:3] + (kh_n, kw_n, c))
    (sh, sw), hp, wp = strides, xp.shape[1], xp.shape[2]
    zero = jnp.zeros((), g.dtype)
    dxp = jnp.zeros(xp.shape, g.dtype)
    for kh in range(kh_n):  # each kernel tap's gradient placed back on the padded input grid
        for kw in range(kw_n):
            high_h = hp - kh - (sh * (ho - 1) + 1)
            high_w = wp - kw - (sw * (wo - 1) + 1)
            dxp = dxp + lax.pad(dp[:, :, :, kh, kw, :], zero,
                                ((0, 0, 0), (kh, high_h, sh - 1), (kw, high_w, sw - 1),
                                 (0, 0, 0)))
    dx = dxp[:, pads[0][0]: pads[0][0] + x.shape[1], pads[1][0]: pads[1][0] + x.shape[2], :]
    return dx.astype(x.dtype), dw.reshape(w.shape).astype(w.dtype)


_conv.defvjp(_conv_fwd, _conv_bwd)


def _check_plain(lhs, rhs, strides, lhs_dilation, rhs_dilation, dimension_numbers,
                 feature_group_count, who):
    """A one-line ValueError unless the convolution is NHWC / HWIO without dilation or groups."""
    if any(d not in (None, 1) and tuple(d) != (1,) * len(strides)
           for d in (lhs_dilation, rhs_dilation)) or feature_group_count != 1:
        raise ValueError(f"{who} supports no dilation and one feature group")
    if dimension_numbers is not None and tuple(lax.conv_dimension_numbers(
            lhs.shape, rhs.shape, dimension_numbers)) != tuple(lax.conv_dimension_numbers(
            lhs.shape, rhs.shape, NHWC)):
        raise ValueError(f"{who} takes NHWC / HWIO, got {dimension_numbers}")


def conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation=None,
                         rhs_dilation=None, dimension_numbers=None, feature_group_count=1,
                         precision=None, preferred_element_type=None):
    """`lax.conv_general_dilated` for NHWC / HWIO convolutions without dilation or groups, with
    loop-safe gradients (see the module)."""
    strides = tuple(window_strides)
    _check_plain(lhs, rhs, strides, lhs_dilation, rhs_dilation, dimension_numbers,
                 feature_group_count, "conv.conv_general_dilated")
    if preferred_element_type is not None:
        raise ValueError("conv.conv_general_dilated takes no preferred_element_type")
    pads = _pads(padding, lhs.shape[1:3], rhs.shape[:2], strides)
    return _conv(lhs, rhs, strides, pads, precision)


def for_backend(backend: str | None = None):
    """The convolution for nn.Conv on `backend` (default: jax's): this module's on the CPU,
    lax's own (cuDNN's kernels) on an accelerator."""
    if (backend or jax.default_backend()) == "cpu":
        return conv_general_dilated
    return lax.conv_general_dilated


# Space to depth: a 3 x 3 stride-2 SAME convolution of an image of few channels written as a 2 x 2
# stride-1 convolution of its 2 x 2 pixel blocks. The same sums (up to their order), on a
# quarter of the pixels with four times the channels, for cuDNN, whose kernels use the tensor
# cores poorly on 4 input channels: the policy's first convolution led the fast-physics env
# step's profile at 16,384 worlds on an H100 (18% of the step, about 12 TFLOP/s). Not yet timed
# on a GPU, so the encoder's default stays "plain" (`benchmarks/env_throughput.py` +s2d is the
# A/B).
FIRST_LAYER_MODES = ("plain", "space_to_depth")


def space_to_depth_applies(in_shape, kernel_shape, strides, padding) -> bool:
    """Whether `space_to_depth` can rewrite this convolution: a 3 x 3 kernel, stride 2, SAME
    padding (or its explicit equivalent) on an even height and width, which pads one row and
    one column after the image and none before."""
    height, width = in_shape[-3], in_shape[-2]
    if tuple(kernel_shape[:2]) != (3, 3) or tuple(strides) != (2, 2):
        return False
    if height % 2 or width % 2:
        return False
    return _pads(padding, (height, width), (3, 3), (2, 2)) == ((0, 1), (0, 1))


def space_to_depth_kernel(w: jax.Array) -> jax.Array:
    """(3, 3, C, O) kernel -> (2, 2, 4 C, O): tap (2a + dh, 2b + dw) of the 3 x 3 kernel is tap
    (a, b) of the 2 x 2 one at input channel (dh, dw, c); the fourth row and column are zero."""
    c, o = w.shape[2], w.shape[3]
    w4 = jnp.pad(w, ((0, 1), (0, 1), (0, 0), (0, 0)))  # (4, 4, C, O)
    w4 = w4.reshape(2, 2, 2, 2, c, o).transpose(0, 2, 1, 3, 4, 5)  # (a, b, dh, dw, C, O)
    return w4.reshape(2, 2, 4 * c, o)


def space_to_depth_image(x: jax.Array) -> jax.Array:
    """(B, H, W, C) -> (B, H / 2, W / 2, 4 C): each 2 x 2 block's pixels as channels (dh, dw, c)."""
    b, h, w, c = x.shape
    x = x.reshape(b, h // 2, 2, w // 2, 2, c).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h // 2, w // 2, 4 * c)


def space_to_depth(inner=lax.conv_general_dilated):
    """A drop-in for `lax.conv_general_dilated` as nn.Conv calls it (NHWC / HWIO, no dilation,
    one feature group) that computes the convolutions `space_to_depth_applies` to through
    `inner` on the blocked image, and every other one through `inner` as it is. The kernel
    parameter keeps nn.Conv's (3, 3, C, O) shape, so a policy's parameters are the same
    whichever way its first convolution runs."""

    def conv_fn(lhs, rhs, window_strides, padding, lhs_dilation=None, rhs_dilation=None,
                dimension_numbers=None, feature_group_count=1, precision=None,
                preferred_element_type=None):
        _check_plain(lhs, rhs, tuple(window_strides), lhs_dilation, rhs_dilation,
                     dimension_numbers, feature_group_count, "conv.space_to_depth")
        if space_to_depth_applies(lhs.shape, rhs.shape, window_strides, padding):
            lhs, rhs = space_to_depth_image(lhs), space_to_depth_kernel(rhs)
            window_strides, padding = (1, 1), ((0, 1), (0, 1))
        return inner(lhs, rhs, window_strides, padding, dimension_numbers=NHWC,
                     precision=precision, preferred_element_type=preferred_element_type)

    return conv_fn


def first_layer(mode: str, backend: str | None = None):
    """The convolution for an encoder's first layer: `for_backend`'s, wrapped in
    `space_to_depth` for mode "space_to_depth"."""
    if mode not in FIRST_LAYER_MODES:
        raise ValueError(f"first convolution {mode!r}: one of {FIRST_LAYER_MODES}")
    base = for_backend(backend)
    return space_to_depth(base) if mode == "space_to_depth" else base
