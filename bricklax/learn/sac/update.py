"""One SAC gradient step: the learner's state (actor, critics, target critics, temperature,
optimisers) and the jitted update over a sampled minibatch, with the critic warm-up that keeps
the actor and alpha frozen.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from bricklax.learn import replay
from bricklax.learn.sac.config import SacConfig
from bricklax.learn.sac.losses import (
    ActorApply,
    QApply,
    actor_loss,
    alpha_loss,
    critic_loss,
    polyak,
    weighted_mean,
)


class Learner(NamedTuple):
    actor: dict
    critic: dict
    target_critic: dict
    log_alpha: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    prior: dict  # the DAgger policy params (the BC anchor; the initial actor's for the baseline)
    grad_steps: jax.Array


class Optimizers(NamedTuple):
    actor: optax.GradientTransformation
    critic: optax.GradientTransformation
    alpha: optax.GradientTransformation


def make_optimizers(cfg: SacConfig) -> Optimizers:
    return Optimizers(
        optax.adam(cfg.actor_learning_rate),
        optax.adam(cfg.critic_learning_rate),
        optax.adam(cfg.alpha_learning_rate),
    )


def init_learner(actor, critic, cfg: SacConfig, opts: Optimizers, prior=None) -> Learner:
    log_alpha = jnp.log(jnp.float32(cfg.init_alpha))
    return Learner(
        actor=actor,
        critic=critic,
        target_critic=jax.tree.map(jnp.array, critic),
        log_alpha=log_alpha,
        actor_opt=opts.actor.init(actor),
        critic_opt=opts.critic.init(critic),
        alpha_opt=opts.alpha.init(log_alpha),
        prior=actor["policy"] if prior is None else prior,
        grad_steps=jnp.zeros((), jnp.int32),
    )


def gated_step(tx: optax.GradientTransformation, grads, opt_state, params, on):
    """One optimiser step of `params` where `on` (a traced bool), else params and optimiser
    state unchanged: (params, opt_state)."""
    updates, new_opt = tx.update(grads, opt_state, params)
    new = optax.apply_updates(params, updates)
    keep = lambda a, b: jnp.where(on, a, b)  # noqa: E731
    return jax.tree.map(keep, new, params), jax.tree.map(keep, new_opt, opt_state)


def make_update(
    actor_apply: ActorApply, q_apply: QApply, prior_apply, cfg: SacConfig, opts: Optimizers
):
    """(Learner, Batch, key, warmup_steps, bc_weight) -> (Learner, metrics): critic, actor and
    alpha steps, then the Polyak target. The actor and alpha stay exactly as they are while
    `grad_steps < warmup_steps`; a step with a non-finite loss changes nothing (counted)."""

    def update(ln: Learner, batch: replay.Batch, key, warmup_steps, bc_weight):
        k_critic, k_actor = jax.random.split(key)
        alpha = jnp.exp(ln.log_alpha)
        (c_loss, c_aux), c_grads = jax.value_and_grad(critic_loss, has_aux=True)(
            ln.critic,
            ln.target_critic,
            ln.actor,
            alpha,
            batch,
            k_critic,
            actor_apply,
            q_apply,
            cfg.gamma,
        )
        prior_action = jax.lax.stop_gradient(prior_apply(ln.prior, batch.obs))
        (a_loss, a_aux), a_grads = jax.value_and_grad(actor_loss, has_aux=True)(
            ln.actor,
            ln.critic,
            alpha,
            batch,
            k_actor,
            actor_apply,
            q_apply,
            prior_action,
            bc_weight,
        )
        al_loss, al_grad = jax.value_and_grad(alpha_loss)(
            ln.log_alpha, a_aux["log_prob"], batch.weight, cfg.target_entropy
        )
        finite = jnp.isfinite(c_loss) & jnp.isfinite(a_loss) & jnp.isfinite(al_loss)
        train_actor = finite & (ln.grad_steps >= warmup_steps)

        critic, critic_opt = gated_step(opts.critic, c_grads, ln.critic_opt, ln.critic, finite)
        actor, actor_opt = gated_step(opts.actor, a_grads, ln.actor_opt, ln.actor, train_actor)
        log_alpha, alpha_opt = gated_step(opts.alpha, al_grad, ln.alpha_opt, ln.log_alpha,
                                          train_actor)
        target = polyak(ln.target_critic, critic, cfg.tau)
        target = jax.tree.map(lambda a, b: jnp.where(finite, a, b), target, ln.target_critic)
        ln = ln._replace(
            actor=actor,
            critic=critic,
            target_critic=target,
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
            grad_steps=ln.grad_steps + finite.astype(jnp.int32),
        )
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "alpha_loss": al_loss,
            "alpha": jnp.exp(log_alpha),
            "q_mean": c_aux["q_mean"],
            "entropy": -weighted_mean(a_aux["log_prob"], batch.weight),
            "bc_error": a_aux["bc_error"],
            "nonfinite_updates": 1.0 - finite.astype(jnp.float32),
        }
        return ln, metrics

    return update
