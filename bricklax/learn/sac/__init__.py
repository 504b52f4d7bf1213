"""SAC fine-tuning of the DAgger policy over thousands of parallel walls; the from-scratch baseline.

The actor is a tanh-Gaussian whose mean head is the DAgger PolicyNetwork (networks.GaussianActor);
the critics are twin Q networks with their own CNNs, a Polyak-averaged target copy (`tau`), the
clipped double-Q target r + gamma * discount * (min Q_target(s', a') - alpha log pi(a'|s')), and
the temperature alpha tuned automatically towards `target_entropy` (-6: minus the action size).

Schedule (the paper's): the actor starts from the DAgger checkpoint; for the first
`critic_warmup_steps` gradient steps only the critics (and their targets) learn, the actor and
alpha are frozen (the paper: "only the critic learns"; alpha is the actor's temperature and a
frozen actor's entropy says nothing new); then normal SAC. The baseline (`policy_params=None`)
is plain SAC from a fresh actor with the same architecture, config and episode budget: no
warm-up (a random actor gains nothing from it) and no BC term.

Actions. The actor samples unit steps tanh(u) in [-1, 1]^6 (the PolicyNetwork's output space,
`networks.unit_to_action` turns them into the env's joint targets); the replay stores them and
the critics score them, so the tanh-Gaussian log-density is the policy's true one.

Counting. An *episode* is one world's episode that ended (success, collision or time limit;
non-finite resets are not counted), summed over worlds, as in DAgger; the run ends at the first
iteration boundary where `episodes` are done (worlds start together, so episodes end in waves
of about `n_worlds`: at 1024 worlds a budget of 1300 stops at about 2048). A *step* in
`critic_warmup_steps` is one gradient step (one minibatch update of critics, actor and alpha).
An env step is one control step of one world. One jitted iteration = COLLECT `chunk_steps`
control steps of all `n_worlds` worlds into the replay ring (actions sampled from the actor),
then UPDATE `updates_per_chunk` gradient steps of `batch_size` transitions: the update-to-data
ratio is updates_per_chunk * batch_size / (chunk_steps * n_worlds) samples per transition.

Collisions are absorbing. The per-step reward is negative (distance and orientation terms), so
with a plain terminal target ending an episode early by crashing beats placing slowly. With
`absorbing_collisions` the target at a collision is r / (1 - gamma), the value of staying at the
crash pose forever (the absorbing-state view of a failure), while success stays a true terminal
(r + 1, then nothing). benchmarks/RESULTS.md has the run that showed it.

Keeping the DAgger policy: fine-tuning adds `bc_weight` * mean|Q| * ||tanh(mean) - DAgger
action||^2 to the actor loss (the TD3+BC normalisation: dimensionless weight, scale of Q taken
out), the actor starts with a low std (`init_log_std`) and learns slowly
(`actor_learning_rate`), so that fine-tuning starts from the DAgger policy and stays near it.

Split as brax's `training/agents/sac/`, the networks being `bricklax.learn.networks`:
- `config`: `SacConfig`, its presets and the metrics a run logs;
- `losses`: the critic, actor and temperature losses and the target average, pure functions;
- `update`: the learner's state and one jitted gradient step;
- `train`: the jitted collect-and-update iteration and `train()`.
"""

from __future__ import annotations

from bricklax.learn.sac.config import METRIC_FIELDS, PRESETS, SacConfig, config_from_args
from bricklax.learn.sac.curve import episode_rows
from bricklax.learn.sac.losses import actor_loss, alpha_loss, critic_loss, polyak
from bricklax.learn.sac.train import SacState, policy_spec, train
from bricklax.learn.sac.update import Learner, init_learner, make_optimizers, make_update

__all__ = [
    "Learner",
    "METRIC_FIELDS",
    "PRESETS",
    "SacConfig",
    "SacState",
    "actor_loss",
    "alpha_loss",
    "config_from_args",
    "critic_loss",
    "episode_rows",
    "init_learner",
    "make_optimizers",
    "make_update",
    "policy_spec",
    "polyak",
    "train",
]
