"""What both training phases' configs share: the training env's defaults (`train_env`), the
checks a phase makes of its env (`check_train_env`), and `TrainConfig`, the fields DaggerConfig
and SacConfig both hold, declared and validated once.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from bricklax.sim import contract
from bricklax.sim.env_config import AS_BUILT_UNCERTAINTY, DEFAULT_UNCERTAINTY, EnvConfig

# the cells the presets train in besides the exact one, declared once for both phases: the
# vision cell (the grasp offset and the cameras' noise, which the state does not show, seen by
# both cameras) and the wall as built (that, with the wall set out and laid off its design)
CELLS = {
    "vision": {"cameras": "both", "uncertainty": DEFAULT_UNCERTAINTY},
    "as_built": {"cameras": "both", "uncertainty": AS_BUILT_UNCERTAINTY},
}


def in_cell(env: EnvConfig, cell: str, **fields) -> EnvConfig:
    """`env` moved into one of `CELLS` (and `fields` replaced)."""
    return dataclasses.replace(env, **CELLS[cell], **fields)


def train_env(image_size: int = 24, **fields) -> EnvConfig:
    """The training env's defaults (both phases): square `image_size` images, 8 physics steps
    of 5 ms per 40 ms control step, and the strict end rule ("strict" places a brick only at
    rest within 10 mm / 2 deg, so a student that stops above its mark keeps being labelled
    there; "paper", the paper's 0.15 m / 7 deg, ends such an episode as a success)."""
    return EnvConfig(**{"image_height": image_size, "image_width": image_size,
                        "physics_dt": contract.CONTROL_DT / 8, "success": "strict", **fields})


def check_train_env(env: EnvConfig, phase: str) -> None:
    """What a phase needs of its env beyond the env's own checks: square images the network
    takes (at least 16 px) and physics steps that add up to the 40 ms control step."""
    if env.image_height != env.image_width or env.image_height < 16:
        raise ValueError(
            f"{phase}.env.image_height x image_width = {env.image_height} x {env.image_width}: "
            "the policy needs square images of at least 16 pixels (--image-size N sets both)"
        )
    if abs(env.substeps * env.physics_dt - contract.CONTROL_DT) > 1e-9:
        raise ValueError(
            f"{phase}.env.substeps x env.physics_dt = {env.substeps} x {env.physics_dt} s is not "
            f"the {contract.CONTROL_DT} s control step (--substeps N sets both)"
        )


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The fields of a training phase's config that both phases hold (a phase's config
    subclasses it, and may give a field its own default): the training env, the worlds, the
    shape of one iteration, the training pool, the seed and the checkpoint period. Validated
    on construction: each of `MINIMUMS` at least its value, then the env (`check_train_env`)."""

    PHASE: ClassVar[str] = "train"  # the config's name in error messages and config.json
    # the integer fields and their least values; a phase adds its own or raises one
    MINIMUMS: ClassVar[dict[str, int]] = {"n_worlds": 1, "chunk_steps": 1,
                                          "updates_per_chunk": 1, "batch_size": 1,
                                          "designs_per_template": 1}

    # the training env (evaluation keeps the env's default physics: 8 x 5 ms Euler, physics
    # wall contacts); "analytic", "kinematic" wall contacts are cheaper
    env: EnvConfig = dataclasses.field(default_factory=train_env)
    n_worlds: int = 8
    # one iteration: `chunk_steps` control steps of all worlds collected, then
    # `updates_per_chunk` gradient steps on minibatches of `batch_size`
    chunk_steps: int = 25
    updates_per_chunk: int = 64
    batch_size: int = 128
    designs_per_template: int = 100  # the training pool (designs.training_pool), drawn by `seed`
    seed: int = 0
    checkpoint_every_s: float = 180.0

    def __post_init__(self):
        for name, least in self.MINIMUMS.items():
            if getattr(self, name) < least:
                raise ValueError(
                    f"{self.PHASE}.{name} = {getattr(self, name)} must be at least {least}"
                )
        check_train_env(self.env, self.PHASE)

    @property
    def image_size(self) -> int:
        """The side of the env's square images (the networks' input)."""
        return self.env.image_height

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """The env's observation image (H, W, 4 per camera): the networks' input."""
        return self.env.image_shape
