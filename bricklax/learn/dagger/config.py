"""DAgger's settings (`DaggerConfig`), its presets and the metrics a run logs."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from bricklax import config
from bricklax.learn.spec import ENCODER_NAMES
from bricklax.learn.train_config import TrainConfig, in_cell, train_env

METRIC_FIELDS = (
    "episodes", "phase", "beta", "mean_return", "success_rate", "strict_success_rate",
    "collision_rate", "timeout_rate", "loss", "dataset_size", "nonfinite", "iteration",
    "env_steps_per_s", "wall_s",
)


@dataclasses.dataclass(frozen=True)
class DaggerConfig(TrainConfig):
    """Everything a DAgger run depends on, its env included (the fields both phases hold:
    `TrainConfig`); validated on construction."""

    PHASE: ClassVar[str] = "dagger"
    MINIMUMS: ClassVar[dict[str, int]] = {**TrainConfig.MINIMUMS, "dataset_capacity": 1}

    bc_episodes: int = 1000
    dagger_episodes: int = 700
    beta_start: float = 0.0
    learning_rate: float = 3e-4
    # the learning rate decays with the episodes done, on a cosine, from `learning_rate` to
    # this fraction of it at the end of the schedule (1: constant)
    lr_final_fraction: float = 1.0
    dataset_capacity: int = 65_536
    # DART-style noise on the teacher's executed steps (`demo_action`): std as a fraction of
    # networks.ACTION_STEP, only where the teacher moves at full speed; 0 = clean demonstrations
    demo_noise: float = 0.0
    # pixels of random shift applied to each training image (augment.random_shift); 0 = none
    augment_shift: int = 0
    # the tool features (the tcp's pose and error from forward kinematics) in the policy's
    # input; False leaves them out (the ablation); saved with the policy, which eval reads
    tool_features: bool = True
    # the policy's image encoder (networks.ENCODERS): "cnn5", or "cnn3" without the two stride-1
    # convolutions, a third of an update's cost on a CPU; saved with the policy
    encoder: str = "cnn5"
    # > 0: an auxiliary loss of this weight on a head that predicts, from the images alone,
    # what the state does not show (the true target's offset from the design's, the brick's
    # offset in the jaws: losses.privileged_label), a dense signal for the encoder
    aux_weight: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        if self.encoder not in ENCODER_NAMES:
            raise ValueError(f"dagger.encoder = {self.encoder!r}: one of {ENCODER_NAMES}")
        if self.aux_weight < 0:
            raise ValueError(f"dagger.aux_weight = {self.aux_weight} must be >= 0")
        if self.bc_episodes < 0 or self.dagger_episodes < 0:
            raise ValueError("dagger.bc_episodes and dagger.dagger_episodes must be >= 0")
        if not 0.0 <= self.beta_start <= 1.0:
            raise ValueError(f"dagger.beta_start = {self.beta_start} is outside [0, 1]")
        if not 0 <= self.augment_shift <= self.image_size // 4:
            raise ValueError(
                f"dagger.augment_shift = {self.augment_shift} must be in [0, image_size / 4]"
            )
        if not 0.0 <= self.demo_noise <= 2.0:
            raise ValueError(f"dagger.demo_noise = {self.demo_noise} is outside [0, 2]")
        if self.learning_rate <= 0:
            raise ValueError(f"dagger.learning_rate = {self.learning_rate} must be positive")
        if not 0.0 < self.lr_final_fraction <= 1.0:
            raise ValueError(
                f"dagger.lr_final_fraction = {self.lr_final_fraction} is outside (0, 1]"
            )
        if self.dataset_capacity < self.n_worlds:
            raise ValueError("dagger.dataset_capacity must hold at least one step of all worlds")

    @property
    def capacity(self) -> int:
        """Dataset rows, rounded down to whole steps of all worlds (the ring's unit)."""
        return (self.dataset_capacity // self.n_worlds) * self.n_worlds


PRESETS = {
    # a smoke run: every piece once in a few minutes, not a trained policy (tests, CI)
    "smoke": DaggerConfig(env=train_env(24), n_worlds=8, bc_episodes=24,
                          dagger_episodes=16, chunk_steps=20, updates_per_chunk=64,
                          batch_size=64, dataset_capacity=4096, demo_noise=0.5),
    # the paper's 1000 + 700 episodes and its end rule, over 1,024 worlds on one GPU (10-step
    # chunks with 2,000 updates each: with this many worlds the episode budget is few env
    # steps, and the gradient steps between them decide; benchmarks/RESULTS.md)
    "paper": DaggerConfig(env=train_env(64, wall_contacts="kinematic", success="paper"),
                          n_worlds=1024, bc_episodes=1000, dagger_episodes=700,
                          chunk_steps=10, updates_per_chunk=2000, batch_size=512,
                          dataset_capacity=131_072, demo_noise=0.5),
    # placement to the millimetre on one GPU in under 5 minutes: the strict end rule, more
    # episodes and data, a constant learning rate (chosen on the validation split: 99.4% strict
    # against 96.9% with the cosine decay to a tenth; benchmarks/RESULTS.md)
    "gpu": DaggerConfig(env=train_env(64, wall_contacts="kinematic", success="strict"),
                        n_worlds=2048, bc_episodes=2000, dagger_episodes=4000,
                        chunk_steps=10, updates_per_chunk=1500, batch_size=512,
                        dataset_capacity=262_144, demo_noise=0.5),
}
# the exact cell (the brick welded at the tool centre, perfect cameras, the exact target) on a
# 2-core CPU as `pretrained/dagger_exact` was trained: the paper's 1000 behaviour-cloning
# episodes, 1500 DAgger episodes over 64 worlds, 24 px, the five-layer encoder, about 14,500
# updates, the strict end rule and a constant learning rate (at this budget the cosine decay to
# a tenth placed fewer bricks within 10 mm / 2 deg: benchmarks/RESULTS.md, the CPU lever table)
_EXACT_CNN5 = DaggerConfig(env=train_env(24, wall_contacts="kinematic"), n_worlds=64,
                           bc_episodes=1000, dagger_episodes=1500, chunk_steps=10,
                           updates_per_chunk=96, batch_size=256, dataset_capacity=65_536,
                           demo_noise=0.5)
# the exact cell in under 5 minutes on a 2-core CPU: the three-layer encoder on 16 px and half
# the updates (the state and its tool features place the brick; the image has little to add):
# 155 s of training and 100.0% strict on the validation split (benchmarks/RESULTS.md, "The
# default preset")
PRESETS["exact"] = dataclasses.replace(
    _EXACT_CNN5, encoder="cnn3", updates_per_chunk=48,
    env=dataclasses.replace(_EXACT_CNN5.env, image_height=16, image_width=16))
# vision that matters: the exact cell's five-layer recipe and the gpu preset under the grasp
# offset and the cameras' noise (env_config.DEFAULT_UNCERTAINTY), which the state does not show,
# with the wrist camera that sees where the brick sits in the jaws; the expert is privileged (it
# reads the offset). At that recipe's 2,500 episodes the vision policy placed 83.6% strict on
# the validation split (79.3% at 64 px); at 2,000 + 4,000 episodes 96.7%: the budget, not the
# image size, was the lever (benchmarks/RESULTS.md, "Vision under uncertainty")
VISION_IMAGE = 32
PRESETS["vision"] = dataclasses.replace(
    _EXACT_CNN5, bc_episodes=2000, dagger_episodes=4000, env=in_cell(
        _EXACT_CNN5.env, "vision", image_height=VISION_IMAGE, image_width=VISION_IMAGE))
# the default: the vision cell on a 2-core CPU in under 30 minutes, the vision preset with the
# three-layer encoder on 24 px images (an iteration a fifth of the vision preset's on a CPU:
# benchmarks/RESULTS.md, "The default preset"); `pretrained/dagger_cpu`
PRESETS["cpu"] = dataclasses.replace(
    PRESETS["vision"], encoder="cnn3",
    env=dataclasses.replace(PRESETS["vision"].env, image_height=24, image_width=24))
PRESETS["vision_gpu"] = dataclasses.replace(
    PRESETS["gpu"], env=in_cell(PRESETS["gpu"].env, "vision"))
# the wall as built: the vision presets with the wall set out and laid off its design, which
# only the cameras see (the state holds the design as drawn)
PRESETS["as_built"] = dataclasses.replace(
    PRESETS["vision"], env=in_cell(PRESETS["vision"].env, "as_built"))
PRESETS["as_built_gpu"] = dataclasses.replace(
    PRESETS["vision_gpu"], env=in_cell(PRESETS["vision_gpu"].env, "as_built"))


def config_from_args(preset: str, overrides: dict) -> DaggerConfig:
    """A preset with the dotted `overrides` (`config.override`) replaced."""
    return config.from_preset(PRESETS, preset, overrides, "DAgger")
