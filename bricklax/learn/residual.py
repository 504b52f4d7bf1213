"""A residual policy: a frozen DAgger PolicyNetwork plus a bounded correction of its joint step,
the networks SAC trains it with (`--phase sac`'s default, bricklax.learn.sac.residual_train),
and the features they read.

    base           the DAgger PolicyNetwork, frozen: its unit step u0 and its penultimate
                   features h (256-d, from its own image encoder and state features)
    features       [h, state_features(state) 54, u0 6] = FEATURE_DIM (316)
                   floats: all the residual and the critics see of an observation, so the
                   replay stores them instead of images and the updates are small MLPs
    ResidualHead   features -> Dense 256 ReLU -> Dense 256 ReLU -> mean 6, its kernel and bias
                   zero at the start (the policy starts as its base); a fixed exploration std
    composed unit  c = clip(u0 + bound * tanh(mean), -1, 1), a unit step as the PolicyNetwork
                   outputs it (`compose`; the env action is `networks.unit_to_action`). The
                   residual lives in the cubed unit space, not in the linear joint step: near
                   rest the initial exploration (std 0.1 of a bound of 0.25) moves a joint by
                   0.025 * STEP_KNEE**2 = 2.5e-4 of ACTION_STEP a step, which lets a brick come
                   to rest, while exploring a linear step with a std of only 0.002-0.004 of
                   ACTION_STEP dropped the training episodes' success from 100% to under 20%
    PrivilegedQ    twin critics on [features, privileged 10, c 6] -> 256 -> 256 -> 1: the
                   asymmetric critic (Pinto et al. 2018) sees what the simulator knows and the
                   policy must infer (`privileged`): the true target's offset from the design,
                   the brick's offset in the jaws and the held brick's error to the target
    ResidualPolicy the policy an evaluation runs (`policy_module(spec)` with
                   spec.residual_bound > 0): params {"base": ..., "residual": ...}, its unit
                   output c

Why a residual (Policy Decorator, arXiv 2412.13630; ResiP, arXiv 2407.16677): fine-tuning the
whole DAgger actor with SAC moved a 97-99% policy by less than its noise or made it worse
(benchmarks/RESULTS.md); a bounded residual on a frozen base cannot unlearn the base, and an
exploration of a few millimetres leaves the episodes it explores in mostly successful.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from bricklax.learn import networks
from bricklax.learn.dagger.losses import privileged_label
from bricklax.learn.spec import PolicySpec
from bricklax.sim import rotations

ACTION_DIM = networks.ACTION_DIM
FEATURE_DIM = 256 + networks.STATE_FEATURES + ACTION_DIM  # base trunk, state features, base unit
PRIVILEGED_DIM = 10  # privileged_label (6), the brick's error to its target (x, y, z, yaw)
ERROR_POSITION_M = 0.01  # the privileged brick error's scale: 10 mm and 1 deg read 1
ERROR_ANGLE_DEG = 1.0


def base_features(base: networks.PolicyNetwork, obs: Mapping[str, jax.Array]) -> jax.Array:
    """(..., FEATURE_DIM) of `base` (bound, inside a module's apply) on `obs`."""
    h = base.trunk(obs)
    unit = jnp.tanh(base.head(h))
    return jnp.concatenate(
        [h, networks.state_features(obs["state"], base.tool_features), unit], axis=-1)


def base_unit(features: jax.Array) -> jax.Array:
    """The base policy's unit step inside `features`."""
    return features[..., -ACTION_DIM:]


def compose(features: jax.Array, residual: jax.Array, bound) -> jax.Array:
    """The composed unit step clip(base unit + bound * residual, -1, 1); `residual` in
    [-1, 1]^6 (a tanh output)."""
    return jnp.clip(base_unit(features) + bound * residual, -1.0, 1.0)


def privileged(info, brick_pos: jax.Array, brick_quat: jax.Array) -> jax.Array:
    """(..., PRIVILEGED_DIM): `privileged_label(info)` (the target's offset from the design and
    the brick's offset in the jaws) and the held brick's error to its true target (x, y, z in
    the world / ERROR_POSITION_M, yaw / ERROR_ANGLE_DEG, wrapped over the box's half turn)."""
    d = (brick_pos - info["target_pos"]) / ERROR_POSITION_M
    yaw = rotations.z_quat_yaw(brick_quat) - rotations.z_quat_yaw(info["target_quat"])
    yaw = (yaw + jnp.pi / 2) % jnp.pi - jnp.pi / 2  # a brick is the same after a half turn
    yaw = jnp.rad2deg(yaw)[..., None] / ERROR_ANGLE_DEG
    return jnp.concatenate([privileged_label(info), d, yaw], axis=-1).astype(jnp.float32)


def potential(priv: jax.Array) -> jax.Array:
    """Phi(s) in [-1.5, 0] of a privileged row: -(1 - exp(-d / 20 mm)) - 0.5 (1 - exp(-|yaw| /
    2 deg)), d the held brick's distance to its true target; the shaping F = gamma Phi(s') -
    Phi(s) (Ng et al. 1999) leaves the best policy as it is and pays each step for the
    millimetres it takes off the error, where the placement reward alone says nothing until
    the brick rests."""
    d = jnp.linalg.norm(priv[..., 6:9], axis=-1) * ERROR_POSITION_M
    yaw = jnp.abs(priv[..., 9]) * ERROR_ANGLE_DEG
    return -(1.0 - jnp.exp(-d / 0.02)) - 0.5 * (1.0 - jnp.exp(-yaw / 2.0))


class ResidualHead(nn.Module):
    """features -> (mean, log_std) of the residual's tanh-Gaussian, each (..., 6); the std is
    fixed (`log_std`): learnt, it grew from 0.1 to about half the bound within 500 gradient
    steps, pushed by the entropy bonus against a critic too flat to push back, and its noise
    kept the bricks from coming to rest."""

    hidden: tuple[int, ...] = (256, 256)
    log_std: float = -2.3

    @nn.compact
    def __call__(self, features: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = features
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"fc_{i}")(x))
        mean = nn.Dense(ACTION_DIM, kernel_init=nn.initializers.zeros, name="mean")(x)
        return mean, jnp.full_like(mean, self.log_std)


class PrivilegedQ(nn.Module):
    """One critic: [features, privileged, composed unit step] -> scalar Q (...)."""

    hidden: tuple[int, ...] = (256, 256)

    @nn.compact
    def __call__(self, features, priv, step) -> jax.Array:
        x = jnp.concatenate([features, priv, step], axis=-1)
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"fc_{i}")(x))
        return nn.Dense(1, name="q")(x)[..., 0]


class PrivilegedTwinQ(nn.Module):
    """Two PrivilegedQ with separate parameters (leading param axis 2): (..., 2)."""

    hidden: tuple[int, ...] = (256, 256)

    @nn.compact
    def __call__(self, features, priv, step) -> jax.Array:
        ensemble = nn.vmap(PrivilegedQ, variable_axes={"params": 0},
                           split_rngs={"params": True}, in_axes=None, out_axes=-1,
                           axis_size=2)
        return ensemble(self.hidden, name="heads")(features, priv, step)


class ResidualPolicy(nn.Module):
    """A frozen base PolicyNetwork plus its residual head, as one policy (evaluation)."""

    base_spec: PolicySpec
    bound: float

    def setup(self):
        self.base = networks.policy_module(self.base_spec)
        self.residual = ResidualHead()

    def features(self, obs) -> jax.Array:
        return base_features(self.base, obs)

    def __call__(self, obs, pre_tanh: bool = False, unit: bool = False) -> jax.Array:
        z = self.features(obs)
        mean, _ = self.residual(z)
        u = compose(z, jnp.tanh(mean), self.bound)
        if pre_tanh:
            return jnp.arctanh(jnp.clip(u, -1.0 + 1e-6, 1.0 - 1e-6))
        return u if unit else networks.unit_to_action(obs["state"], u)


def base_spec(spec: PolicySpec) -> PolicySpec:
    """The spec of a residual policy's base network (the same, without the residual)."""
    return dataclasses.replace(spec, residual_bound=0.0)


def policy_module(spec: PolicySpec) -> nn.Module:
    """The network of a policy's spec: a ResidualPolicy where `spec.residual_bound` > 0, else
    `networks.policy_module(spec)`."""
    if spec.residual_bound > 0:
        return ResidualPolicy(base_spec(spec), spec.residual_bound)
    return networks.policy_module(spec)


def residual_params(base_params: Mapping[str, Any], head_params: Mapping[str, Any]) -> dict:
    """A ResidualPolicy's parameter tree from its two parts."""
    return {"base": base_params, "residual": head_params}


def init_head(key: jax.Array) -> dict:
    return ResidualHead().init(
        key, jnp.zeros((1, FEATURE_DIM), jnp.float32))["params"]


def init_critic(key: jax.Array) -> dict:
    z = jnp.zeros((1, FEATURE_DIM), jnp.float32)
    return PrivilegedTwinQ().init(key, z, jnp.zeros((1, PRIVILEGED_DIM)),
                                  jnp.zeros((1, ACTION_DIM)))["params"]
