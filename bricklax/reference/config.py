"""The PyBullet reference's settings (`ReferenceConfig`): what it reads and nothing else, and
`reference_config`, the one way from the MJX env's `EnvConfig` to them, which refuses a setting
the reference cannot honour instead of ignoring it.

The reference shares nine of the env's settings (the image size, the control step's substeps,
the time limit, the collision depth, the rest thresholds, the brick-index range and the grasp
offset's ranges), with the env's defaults, and adds its own three (whether it renders, the
servo, how the camera sees the arm). The rest of EnvConfig has no counterpart in PyBullet: the
reward and end rule are the paper's (bricklax.sim.reward), the physics step scene.xml's 5 ms
with PyBullet's solver, the camera the static one, no settling after a success.
"""

from __future__ import annotations

import dataclasses

from bricklax.reference.scene import TIMESTEP
from bricklax.sim import cell
from bricklax.sim.env_config import EnvConfig, Uncertainty

_ENV = EnvConfig()  # the env's defaults, which the shared fields keep

# the EnvConfig fields the reference reads as the env does
SHARED = ("image_height", "image_width", "substeps", "max_steps", "collision_depth",
          "rest_speed", "rest_rate", "curriculum_max_brick", "uncertainty")
SERVOS = ("matched", "position")
ARM_VISUALS = ("proxy", "mesh")


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """The PyBullet reference's settings; validated on construction."""

    image_height: int = _ENV.image_height
    image_width: int = _ENV.image_width
    substeps: int = _ENV.substeps  # physics steps of scene.TIMESTEP (5 ms) per control step
    max_steps: int = _ENV.max_steps  # control steps before truncation
    collision_depth: float = _ENV.collision_depth  # m of penetration that counts as a collision
    rest_speed: float = _ENV.rest_speed  # m/s: below this (and rest_rate) the brick is at rest
    rest_rate: float = _ENV.rest_rate  # rad/s
    curriculum_max_brick: int = _ENV.curriculum_max_brick  # reset draws k in [0, this)
    # the grasp offset's ranges (the reference models no camera noise and no wall as built)
    uncertainty: Uncertainty = _ENV.uncertainty
    render_camera: bool = True  # False: the image is all zeros (speed baseline without camera)
    servo: str = "matched"  # or "position"; see bricklax.reference.pybullet_env
    # how the camera sees the arm: "proxy" draws what the MJX proxy draws (each link as its
    # collision boxes and capsules in its mesh's colour; the gripper is boxes either way),
    # "mesh" the URDF's meshes, the paper's look, which no MJX-trained CNN has seen
    arm_visual: str = "proxy"

    def __post_init__(self):
        checks = {
            "image_height": self.image_height >= 8,
            "image_width": self.image_width >= 8,
            "substeps": self.substeps >= 1,
            "max_steps": self.max_steps >= 1,
            "collision_depth": self.collision_depth > 0,
            "rest_speed": self.rest_speed > 0,
            "rest_rate": self.rest_rate > 0,
            "curriculum_max_brick": 1 <= self.curriculum_max_brick <= cell.N_WALL_BRICKS,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"ReferenceConfig.{name} = {getattr(self, name)!r} is invalid")
        if self.servo not in SERVOS:
            raise ValueError(f"ReferenceConfig.servo = {self.servo!r} is not matched/position")
        if self.arm_visual not in ARM_VISUALS:
            raise ValueError(f"ReferenceConfig.arm_visual = {self.arm_visual!r} is not proxy/mesh")
        if self.uncertainty.camera or self.uncertainty.wall:
            raise ValueError("ReferenceConfig.uncertainty: the reference models the grasp "
                             "offset only, not the cameras' noise and jitter or the wall as built")


FIELDS = tuple(f.name for f in dataclasses.fields(ReferenceConfig))
OWN = tuple(name for name in FIELDS if name not in SHARED)  # the reference's own three


def reference_config(env: EnvConfig, **own) -> ReferenceConfig:
    """The reference's settings for the env's `env`: its shared fields (`SHARED`), whether it
    renders (`env.render`, unless `own` sets render_camera) and the reference's own fields
    `own` (render_camera, servo, arm_visual). A field of `env` the reference cannot honour set
    off its default is a one-line ValueError; `auto_reset` is not one (a gymnasium env ends its
    episode and its caller resets it, whichever the env would do), nor `physics_dt` at the
    reference's own 5 ms."""
    if unknown := sorted(set(own) - set(OWN)):
        raise ValueError(f"reference_config: {', '.join(unknown)}: not among the reference's "
                         f"own fields ({', '.join(OWN)}); the env gives the others")
    for field in dataclasses.fields(EnvConfig):
        name = field.name
        if name in SHARED or name in ("render", "auto_reset"):
            continue
        value, default = getattr(env, name), getattr(_ENV, name)
        if name == "physics_dt" and value in (default, TIMESTEP):
            continue
        if value != default:
            raise ValueError(f"the PyBullet reference cannot honour env.{name} = {value!r} "
                             f"(it runs {default!r} only)")
    shared = {name: getattr(env, name) for name in SHARED}
    return ReferenceConfig(**{**shared, "render_camera": env.render, **own})


def with_overrides(config: ReferenceConfig | None, overrides: dict) -> ReferenceConfig:
    """`config` (default ReferenceConfig()) with the fields `overrides` replaced; a field the
    reference does not hold (an EnvConfig field it cannot honour) is a one-line ValueError."""
    if unknown := sorted(set(overrides) - set(FIELDS)):
        raise ValueError(f"ReferenceConfig has no {', '.join(unknown)}: the PyBullet reference "
                         "does not read it (reference_config(env) refuses what it cannot honour)")
    return dataclasses.replace(config if config is not None else ReferenceConfig(), **overrides)
