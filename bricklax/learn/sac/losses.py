"""SAC's losses, pure functions of parameters and a replay.Batch: the twin-Q critic, the actor
(with the BC term towards the DAgger policy), the temperature, and the Polyak average of the
target critics.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from bricklax.learn import networks, replay

ActorApply = Callable[[dict, dict], tuple[jax.Array, jax.Array]]  # -> (mean_pre_tanh, log_std)
QApply = Callable[[dict, dict, jax.Array], jax.Array]  # -> (..., 2)


def weighted_mean(x, weight):
    return jnp.sum(x * weight) / jnp.maximum(jnp.sum(weight), 1.0)


def critic_loss(
    critic_params,
    target_params,
    actor_params,
    alpha,
    batch: replay.Batch,
    key,
    actor_apply: ActorApply,
    q_apply: QApply,
    gamma: float,
):
    """0.5 * sum over both heads of (Q(s, a) - y)^2, weighted mean over the batch, with
    y = r + gamma * discount * (min_i Q_target_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s'),
    and y = r / (1 - gamma) where the batch marks an absorbing end."""
    mean, log_std = actor_apply(actor_params, batch.next_obs)
    next_action, next_log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    next_q = jnp.min(q_apply(target_params, batch.next_obs, next_action), axis=-1)
    target = batch.reward + gamma * batch.discount * (next_q - alpha * next_log_prob)
    target = jnp.where(batch.absorbing > 0, batch.reward / (1.0 - gamma), target)
    target = jax.lax.stop_gradient(target)
    q = q_apply(critic_params, batch.obs, batch.action)
    loss = weighted_mean(0.5 * jnp.sum((q - target[..., None]) ** 2, axis=-1), batch.weight)
    return loss, {"q_mean": weighted_mean(q.mean(-1), batch.weight)}


def actor_loss(
    actor_params,
    critic_params,
    alpha,
    batch: replay.Batch,
    key,
    actor_apply: ActorApply,
    q_apply: QApply,
    prior_action=None,
    bc_weight=0.0,
):
    """alpha log pi(a|s) - min_i Q_i(s, a), a ~ pi(s) reparameterised, weighted mean; plus
    bc_weight * mean|Q| * ||tanh(mean) - prior_action||^2 when a prior action is given."""
    mean, log_std = actor_apply(actor_params, batch.obs)
    action, log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    q = jnp.min(q_apply(critic_params, batch.obs, action), axis=-1)
    loss = weighted_mean(alpha * log_prob - q, batch.weight)
    bc = jnp.zeros(())
    if prior_action is not None:
        err = jnp.sum((networks.deterministic_action(mean) - prior_action) ** 2, axis=-1)
        bc = weighted_mean(err, batch.weight)
        scale = jax.lax.stop_gradient(weighted_mean(jnp.abs(q), batch.weight))
        loss = loss + bc_weight * scale * bc
    return loss, {"log_prob": log_prob, "bc_error": bc}


def alpha_loss(log_alpha, log_prob, weight, target_entropy: float):
    """alpha * (-log pi - target_entropy), weighted mean: alpha grows while the policy's entropy
    is below the target and shrinks above it (log pi is held fixed)."""
    entropy_gap = jax.lax.stop_gradient(-log_prob - target_entropy)
    return weighted_mean(jnp.exp(log_alpha) * entropy_gap, weight)


def polyak(target, online, tau: float):
    """target <- (1 - tau) target + tau online."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)
