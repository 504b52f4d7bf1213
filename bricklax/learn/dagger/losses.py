"""DAgger's pure pieces: the behaviour-cloning loss (`bc_loss`) and the teacher's executed
action in a demonstration (`demo_action`, DART-style noise)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bricklax.learn import networks

FULL_SPEED_UNIT = 0.9  # a label with a joint's |unit| above this moves at (nearly) rated speed


def bc_loss(params, module, obs, label):
    """Mean squared error between the policy's joint step and the expert's, both as unit
    steps in [-1, 1] (`networks.action_to_unit`: the expert's action seen from the current
    joints), so that the loss weighs what the env will execute."""
    pred = networks.apply_policy(params, obs, module, unit=True)
    target = networks.action_to_unit(obs["state"], label)
    return jnp.mean(jnp.sum((pred - target) ** 2, axis=-1))


def demo_action(state, label, key, noise: float):
    """The teacher's action as executed in a demonstration: `label` (..., 6) plus Gaussian
    joint noise of std `noise` x ACTION_STEP where the label moves at full speed (any joint's
    unit step above FULL_SPEED_UNIT), `label` itself elsewhere. The dataset keeps the clean
    label: the noise only widens the states demonstrated around the expert's path (DART, Laskey
    et al. 2017), while its slow, precise end (alignment, descent, rest) stays clean."""
    if noise <= 0.0:
        return label
    fast = jnp.max(jnp.abs(networks.action_to_unit(state, label)), axis=-1) > FULL_SPEED_UNIT
    eps = jax.random.normal(key, label.shape) * noise * jnp.asarray(networks.ACTION_STEP)
    return jnp.where(fast[..., None], jnp.clip(label + eps, -1.0, 1.0), label)
