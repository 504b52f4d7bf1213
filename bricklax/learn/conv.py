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


def conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation=None,
                         rhs_dilation=None, dimension_numbers=None, feature_group_count=1,
                         precision=None, preferred_element_type=None):
    """`lax.conv_general_dilated` for NHWC / HWIO convolutions without dilation or groups, with
    loop-safe gradients (see the module)."""
    strides = tuple(window_strides)
    if any(d not in (None, 1) and tuple(d) != (1,) * len(strides)
           for d in (lhs_dilation, rhs_dilation)) or feature_group_count != 1:
        raise ValueError("conv.conv_general_dilated supports no dilation and one feature group")
    if dimension_numbers is not None and tuple(lax.conv_dimension_numbers(
            lhs.shape, rhs.shape, dimension_numbers)) != tuple(lax.conv_dimension_numbers(
            lhs.shape, rhs.shape, NHWC)):
        raise ValueError(f"conv.conv_general_dilated takes NHWC / HWIO, got {dimension_numbers}")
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
