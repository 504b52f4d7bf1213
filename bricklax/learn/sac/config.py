"""SAC's settings (`SacConfig`), its presets and the metrics a run logs."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from bricklax import config
from bricklax.learn import replay
from bricklax.learn.train_config import TrainConfig, in_cell, train_env
from bricklax.sim.env_config import EnvConfig

METHODS = ("residual", "full")
METRIC_FIELDS = (
    "episodes",
    "new_episodes",
    "phase",
    "mean_return",
    "success_rate",
    "strict_success_rate",
    "collision_rate",
    "timeout_rate",
    "critic_loss",
    "actor_loss",
    "alpha_loss",
    "alpha",
    "entropy",
    "q_mean",
    "bc_error",
    "grad_steps",
    "replay_size",
    "nonfinite",
    "nonfinite_updates",
    "iteration",
    "env_steps_per_s",
    "updates_per_s",
    "wall_s",
)


@dataclasses.dataclass(frozen=True)
class SacConfig(TrainConfig):
    """Everything a SAC run depends on, its env included (the fields both phases hold:
    `TrainConfig`); validated on construction."""

    PHASE: ClassVar[str] = "sac"
    MINIMUMS: ClassVar[dict[str, int]] = {**TrainConfig.MINIMUMS, "chunk_steps": 2,
                                          "episodes": 1, "replay_capacity": 1}

    # SAC's own defaults of shared fields: the training env under the evaluation's end rule
    # and release with the placement reward (`sac_env`; the gpu preset: the cheapest wall
    # contacts; "paper" / "paper" is the paper's setup exactly), and a shorter iteration
    env: EnvConfig = dataclasses.field(default_factory=lambda: sac_env(24))
    chunk_steps: int = 10
    updates_per_chunk: int = 40
    episodes: int = 1300
    critic_warmup_steps: int = 5000
    replay_capacity: int = 65_536  # transitions (rounded down to whole steps of all worlds)
    actor_learning_rate: float = 3e-5
    critic_learning_rate: float = 3e-4
    alpha_learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    target_entropy: float = -6.0
    init_alpha: float = 0.01
    init_log_std: float = -4.0
    # the BC anchor's weight: "full" pulls the actor's action towards the DAgger policy's,
    # "residual" the residual towards zero (the same thing); the baseline uses 0
    bc_weight: float = 2.0
    absorbing_collisions: bool = True
    # how a DAgger policy is fine-tuned: "residual" (a bounded residual on the frozen policy,
    # privileged critics: sac/residual_train.py) or "full" (the paper's: the whole actor, from
    # the DAgger policy, with the critic warm-up and the BC anchor); the baseline is full SAC
    method: str = "residual"
    residual_bound: float = 0.25  # the residual's largest change of the unit step
    residual_ramp_steps: int = 2000  # gradient steps over which the bound grows from 0
    residual_log_std: float = -2.3  # the residual's exploration std, fixed: 0.1 of the bound
    demo_rows: int = 64  # steps of all worlds by the DAgger policy alone, kept in a ring
    demo_fraction: float = 0.5  # of each minibatch drawn from them (RLPD's symmetric sampling)
    # the residual's potential-based shaping weight (residual.potential: the held brick's error
    # to its true target); 0: the env's reward alone
    shaping: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        if self.critic_warmup_steps < 0:
            raise ValueError("sac.critic_warmup_steps must be >= 0")
        if not 0.0 < self.tau <= 1.0 or not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"sac.tau = {self.tau} must be in (0, 1], gamma in [0, 1)")
        rates = (
            self.actor_learning_rate,
            self.critic_learning_rate,
            self.alpha_learning_rate,
            self.init_alpha,
        )
        if min(rates) <= 0:
            raise ValueError("sac learning rates and init_alpha must be positive")
        if self.bc_weight < 0:
            raise ValueError(f"sac.bc_weight = {self.bc_weight} must be >= 0")
        if self.method not in METHODS:
            raise ValueError(f"sac.method = {self.method!r}: one of {METHODS}")
        if not 0.0 < self.residual_bound <= 1.0:
            raise ValueError(f"sac.residual_bound = {self.residual_bound} must be in (0, 1]")
        if self.residual_ramp_steps < 0 or self.demo_rows < 0 or self.shaping < 0:
            raise ValueError("sac.residual_ramp_steps, demo_rows and shaping must be >= 0")
        if not 0.0 <= self.demo_fraction < 1.0:
            raise ValueError(f"sac.demo_fraction = {self.demo_fraction} must be in [0, 1)")
        if self.replay_capacity < 2 * self.n_worlds:
            raise ValueError("sac.replay_capacity must hold at least two steps of all worlds")

    @property
    def replay_rows(self) -> int:
        return replay.rows_for(self.replay_capacity, self.n_worlds)


def sac_env(image_size: int, **fields) -> EnvConfig:
    """The SAC presets' env: the training env (`train_env`) under the evaluation's end rule
    (the first rest within the paper's tolerance places the brick) with the placement reward
    (+1 where that placement is strict): what eval.py's strict counts. The settled outcome
    (+1 more for a strict settled brick, `settle_steps` > 0) needs the physics wall contacts
    (`wall_contacts="physics"`), which the presets' kinematic walls are not."""
    return train_env(image_size, **{"reward": "placement", "success": "paper", **fields})


_GPU_ENV = sac_env(64, wall_contacts="kinematic")


PRESETS = {
    # a smoke run: every piece once in a few minutes (tests, CI)
    "smoke": SacConfig(
        env=sac_env(24),
        n_worlds=8,
        episodes=24,
        critic_warmup_steps=100,
        chunk_steps=10,
        updates_per_chunk=25,
        batch_size=64,
        replay_capacity=4096,
    ),
    # fine-tuning in the exact cell on a 2-core CPU in under 30 minutes: the paper's 1300
    # episodes over 64 worlds, the critic warmed up for its first 800 updates, the DAgger
    # preset's physics
    "exact": SacConfig(
        env=sac_env(24, wall_contacts="kinematic"),
        n_worlds=64,
        episodes=1300,
        critic_warmup_steps=800,
        chunk_steps=5,
        updates_per_chunk=32,
        batch_size=128,
        replay_capacity=65_536,
    ),
    # the paper's 1300 episodes over 1024 worlds (about 65 control steps of all worlds), with
    # the paper's 5000-step critic warm-up scaled to the gradient steps that budget affords
    "gpu": SacConfig(
        env=_GPU_ENV,
        n_worlds=1024,
        episodes=1300,
        critic_warmup_steps=1000,
        chunk_steps=5,
        updates_per_chunk=250,
        batch_size=256,
        replay_capacity=131_072,
    ),
}
# under the vision presets' uncertainty and camera (a fine-tuning run inherits them, and the
# image size, from its DAgger run: rundir.inherited_settings)
# the vision cells' residual runs 5,000 episodes (about 7.5 minutes on a 2-core CPU)
PRESETS["vision"] = dataclasses.replace(
    PRESETS["exact"], env=in_cell(PRESETS["exact"].env, "vision"), episodes=5000)
# the default fine-tunes the default DAgger policy, in the vision cell
PRESETS["cpu"] = PRESETS["vision"]
PRESETS["vision_gpu"] = dataclasses.replace(PRESETS["gpu"], env=in_cell(_GPU_ENV, "vision"))
PRESETS["as_built"] = dataclasses.replace(PRESETS["exact"], episodes=5000,
                                          env=in_cell(PRESETS["exact"].env, "as_built"))
PRESETS["as_built_gpu"] = dataclasses.replace(PRESETS["gpu"], env=in_cell(_GPU_ENV, "as_built"))
# the paper's end rule and reward exactly, with the gpu preset's budget
PRESETS["paper"] = dataclasses.replace(
    PRESETS["gpu"], env=dataclasses.replace(_GPU_ENV, success="paper", reward="paper"),
    method="full")


def config_from_args(preset: str, overrides: dict) -> SacConfig:
    """A preset with the dotted `overrides` (`config.override`) replaced."""
    return config.from_preset(PRESETS, preset, overrides, "SAC")
