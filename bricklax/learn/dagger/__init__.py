"""DAgger over thousands of parallel walls: behaviour cloning, then expert-relabelled rollouts.

Phase 1 (behaviour cloning): the expert drives every world (beta = 1) until `bc_episodes`
episodes have ended, in total across worlds; every visited observation is stored with the
expert's action. Phase 2 (DAgger): the student drives (beta decays linearly from `beta_start`
to 0 over the phase; the paper's schedule, pure student, is `beta_start = 0`), the expert
labels every visited state, and the data are aggregated, until `dagger_episodes` more
episodes have ended. A phase ends at the first chunk boundary where its count is reached.

One jitted `iteration` = COLLECT `chunk_steps` control steps of all worlds into the on-device
dataset (images as uint8), then UPDATE `updates_per_chunk` minibatch Adam steps of the MSE
between the policy's joint step and the expert's (`bc_loss`). The Python loop around it
(learn/loop.py) only logs, writes metrics.csv and checkpoints.

Split as learn/sac/ is, the networks being `bricklax.learn.networks`:
- `config`: `DaggerConfig`, its presets and the metrics a run logs;
- `losses`: the behaviour-cloning loss and the demonstration noise, pure functions;
- `update`: the on-device dataset, the state and the jitted collect-and-update iteration;
- `train`: the beta and learning-rate schedules and `train()`.
"""

from __future__ import annotations

from bricklax.learn.dagger.config import METRIC_FIELDS, PRESETS, DaggerConfig, config_from_args
from bricklax.learn.dagger.losses import bc_loss, demo_action
from bricklax.learn.dagger.train import (
    beta_schedule,
    learning_rate_scale,
    plot_learning_curve,
    policy_fn,
    policy_spec,
    train,
)
from bricklax.learn.dagger.update import DaggerState, dataset_add, empty_dataset, init_params

__all__ = [
    "METRIC_FIELDS",
    "PRESETS",
    "DaggerConfig",
    "DaggerState",
    "bc_loss",
    "beta_schedule",
    "config_from_args",
    "dataset_add",
    "demo_action",
    "empty_dataset",
    "init_params",
    "learning_rate_scale",
    "plot_learning_curve",
    "policy_fn",
    "policy_spec",
    "train",
]
