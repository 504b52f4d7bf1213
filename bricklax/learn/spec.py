"""A trained policy's contract (`PolicySpec`): what its network takes and was built as, and what
it learnt under, saved with its parameters and read back in one place (`rundir.load_policy`).

The spec holds the image (its side and the cameras it stacks), the network's choices (the tool
features in its input, its image encoder, how its first convolution runs, the size of its
privileged head), the world it learnt in (the uncertainty, whether it had an image at all) and
the training split (the pool of designs it saw, which an evaluation keeps out).
`networks.policy_module(spec)`, `actor_module(spec)` and `critic_module(spec)` build the
networks from it; an evaluation builds its env from it (eval.py's "policy" uncertainty, the
blank image of a state-only policy).

In the policy directory's metadata the spec is flat JSON (`to_json`), beside what a phase adds
(SAC's "baseline"). A policy saved before a key existed reads it as such a policy was:
`from_json` takes what the metadata lacks from `fallback` (the run's config.json next to the
policy, for the uncertainty, the render flag and the split: `rundir.load_policy` finds it),
else from the defaults of an old policy: the tool features, the static camera, the plain first
convolution, the five-layer encoder, no privileged head, the exact cell, an image, no known split.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from bricklax import config
from bricklax.learn.conv import FIRST_LAYER_MODES
from bricklax.sim.env_config import CAMERAS, Uncertainty

# the image encoders a policy can be built with (networks.ENCODERS holds their layers)
ENCODER_NAMES = ("cnn5", "cnn3")
# the keys an old policy's metadata lacks that its run's config.json says (`from_json`)
RUN_KEYS = ("uncertainty", "render", "split")


@dataclasses.dataclass(frozen=True)
class TrainingSplit:
    """The training pool a policy saw: `designs.training_pool(designs_per_template, seed)`."""

    seed: int
    designs_per_template: int


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """What a policy's network takes, how it is built and what it learnt under."""

    image_size: int = 64  # the side of its square images (pixels)
    cameras: str = "static"  # EnvConfig.cameras: what its image stacks (4 channels a camera)
    tool_features: bool = True  # networks.state_features' tool features in its input
    first_conv: str = "plain"  # ImageEncoder.first_conv (the same parameters either way)
    encoder: str = "cnn5"  # ImageEncoder.encoder: its convolutions (networks.ENCODERS)
    # the privileged head's size (DaggerConfig.aux_weight > 0: losses.AUX_DIM); 0: none. The
    # action never reads it, so a policy acts the same built with or without it
    aux_dim: int = 0
    # > 0: a residual policy (bricklax.learn.residual): the network above, frozen, plus a
    # residual head whose correction of the joint step is bounded by this fraction of
    # ACTION_STEP; 0: the network alone
    residual_bound: float = 0.0
    uncertainty: Uncertainty = Uncertainty()  # what it learnt under (EnvConfig.uncertainty)
    render: bool = True  # False: it learnt with no image (EnvConfig.render), a state policy
    split: TrainingSplit | None = None  # its training pool; None: not known
    trained_by: str = ""  # the phase that saved it: "dagger" or "sac" (metadata "source")

    def __post_init__(self):
        if self.image_size < 16:
            raise ValueError(f"PolicySpec.image_size = {self.image_size}: at least 16 pixels")
        if self.cameras not in CAMERAS:
            raise ValueError(f"PolicySpec.cameras = {self.cameras!r}: one of {CAMERAS}")
        if self.first_conv not in FIRST_LAYER_MODES:
            raise ValueError(
                f"PolicySpec.first_conv = {self.first_conv!r}: one of {FIRST_LAYER_MODES}")
        if self.encoder not in ENCODER_NAMES:
            raise ValueError(f"PolicySpec.encoder = {self.encoder!r}: one of {ENCODER_NAMES}")
        if self.aux_dim < 0:
            raise ValueError(f"PolicySpec.aux_dim = {self.aux_dim} must be >= 0")
        if not 0.0 <= self.residual_bound <= 1.0:
            raise ValueError(
                f"PolicySpec.residual_bound = {self.residual_bound} must be in [0, 1]")

    @property
    def n_cameras(self) -> int:
        return 2 if self.cameras == "both" else 1

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """The network's image input (H, W, 4 per camera)."""
        return (self.image_size, self.image_size, 4 * self.n_cameras)

    def to_json(self) -> dict[str, Any]:
        """The spec as the policy directory's metadata holds it (flat; the phase as "source")."""
        return {
            "image_size": int(self.image_size),
            "source": self.trained_by,
            "cameras": self.cameras,
            "tool_features": bool(self.tool_features),
            "first_conv": self.first_conv,
            "encoder": self.encoder,
            "aux_dim": int(self.aux_dim),
            "residual_bound": float(self.residual_bound),
            "uncertainty": config.to_dict(self.uncertainty),
            "render": bool(self.render),
            "split": None if self.split is None else dataclasses.asdict(self.split),
        }

    @classmethod
    def from_json(cls, meta: Mapping[str, Any],
                  fallback: Mapping[str, Any] | None = None) -> PolicySpec:
        """The spec of a policy's metadata (`to_json`'s keys; others ignored); a key it lacks
        is taken from `fallback` (the same keys: what the policy's run says), else the
        default of a policy saved before the key existed."""
        data = {**(fallback or {}), **meta}
        split = data.get("split")
        return cls(
            image_size=int(data["image_size"]),
            cameras=str(data.get("cameras", "static")),
            tool_features=bool(data.get("tool_features", True)),
            first_conv=str(data.get("first_conv", "plain")),
            encoder=str(data.get("encoder", "cnn5")),
            aux_dim=int(data.get("aux_dim", 0)),
            residual_bound=float(data.get("residual_bound", 0.0)),
            uncertainty=config.from_dict(Uncertainty, data.get("uncertainty") or {}),
            render=data.get("render", True) is not False,
            split=None if not split else TrainingSplit(int(split["seed"]),
                                                       int(split["designs_per_template"])),
            trained_by=str(data.get("source", "")),
        )


def of_training(cfg, trained_by: str, **fields) -> PolicySpec:
    """The spec of a policy trained under the phase config `cfg` (a TrainConfig: its env's
    image, cameras, uncertainty and render flag, its pool and seed), with `fields` (the
    network's own: tool_features, first_conv, encoder, aux_dim) replaced."""
    return PolicySpec(
        image_size=cfg.image_size, cameras=cfg.env.cameras, uncertainty=cfg.env.uncertainty,
        render=cfg.env.render, split=TrainingSplit(cfg.seed, cfg.designs_per_template),
        trained_by=trained_by, **fields,
    )
