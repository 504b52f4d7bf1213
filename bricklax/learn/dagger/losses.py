"""DAgger's pure pieces: the behaviour-cloning loss (`bc_loss`) and the teacher's executed
action in a demonstration (`demo_action`, DART-style noise)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bricklax.learn import networks
from bricklax.sim import rotations

FULL_SPEED_UNIT = 0.9  # a label with a joint's |unit| above this moves at (nearly) rated speed


def bc_loss(params, module, obs, label):
    """Mean squared error between the policy's joint step and the expert's, both as unit
    steps in [-1, 1] (`networks.action_to_unit`: the expert's action seen from the current
    joints), so that the loss weighs what the env will execute."""
    pred = networks.apply_policy(params, obs, module, unit=True)
    target = networks.action_to_unit(obs["state"], label)
    return jnp.mean(jnp.sum((pred - target) ** 2, axis=-1))


def bc_aux_loss(params, module, obs, label, aux, weight: float):
    """`bc_loss` plus `weight` times the mean squared error of the privileged head's
    prediction of `aux` (`privileged_label`), from the same forward pass."""
    unit, pred = module.apply({"params": params}, obs, method=module.unit_and_privileged)
    target = networks.action_to_unit(obs["state"], label)
    bc = jnp.mean(jnp.sum((unit - target) ** 2, axis=-1))
    return bc + weight * jnp.mean(jnp.sum((pred - aux) ** 2, axis=-1))


# the privileged label's scale: 10 mm and 1 deg read 1
AUX_POSITION_M = 0.01
AUX_ANGLE_DEG = 1.0
AUX_DIM = 6


def privileged_label(info) -> jax.Array:
    """(..., AUX_DIM) what the simulator knows and the state does not show, scaled to order
    one: the true target's offset from the design's (x, y in the world, m / AUX_POSITION_M,
    and yaw, deg / AUX_ANGLE_DEG; zero without the wall as built) and the brick's offset in
    the jaws (along, across, yaw in the tool frame; zero without a grasp offset)."""
    def yaw(q):
        return jnp.rad2deg(rotations.z_quat_yaw(q))

    lead = info["target_pos"].shape[:-1]
    if "plan_pos" in info:
        d_xy = (info["target_pos"] - info["plan_pos"])[..., :2] / AUX_POSITION_M
        d_yaw = (yaw(info["target_quat"]) - yaw(info["plan_quat"]))[..., None] / AUX_ANGLE_DEG
    else:
        d_xy, d_yaw = jnp.zeros(lead + (2,)), jnp.zeros(lead + (1,))
    if "grasp" in info:
        g = info["grasp"]
        g_xy = g[..., :2] / AUX_POSITION_M
        g_yaw = yaw(g[..., 3:7])[..., None] / AUX_ANGLE_DEG
    else:
        g_xy, g_yaw = jnp.zeros(lead + (2,)), jnp.zeros(lead + (1,))
    return jnp.concatenate([d_xy, d_yaw, g_xy, g_yaw], axis=-1).astype(jnp.float32)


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
