"""What an evaluation depends on: its settings (`EvalConfig`) and the evaluation env."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from bricklax.sim import cell
from bricklax.sim import engine as engine_lib
from bricklax.sim.designs import splits
from bricklax.sim.env_config import (
    AS_BUILT_UNCERTAINTY,
    DEFAULT_UNCERTAINTY,
    EnvConfig,
    Uncertainty,
)

POLICIES = ("trained", "expert", "random")


BACKENDS = ("mjx", "pybullet")


PYBULLET_IMAGES = ("pybullet", "proxy")
IMAGES = ("rendered", "blank", "shuffled")
IMAGE_CAMERAS = ("static", "wrist")


def parse_image(spec: str) -> dict[str, str]:
    """`EvalConfig.image` as {camera: choice}: one choice for every camera ("shuffled"), or
    per camera ("wrist=shuffled", "static=blank,wrist=shuffled"; a camera not named is
    rendered). Raises ValueError naming what is wrong."""
    if "=" not in spec:
        if spec not in IMAGES:
            raise ValueError(f"image = {spec!r} is not one of {', '.join(IMAGES)} "
                             "(or CAMERA=CHOICE,...)")
        return dict.fromkeys(IMAGE_CAMERAS, spec)
    out = dict.fromkeys(IMAGE_CAMERAS, "rendered")
    for part in spec.split(","):
        camera, _, choice = part.partition("=")
        if camera not in IMAGE_CAMERAS or choice not in IMAGES:
            raise ValueError(f"image = {spec!r}: {part!r} is not CAMERA=CHOICE with CAMERA one "
                             f"of {', '.join(IMAGE_CAMERAS)} and CHOICE one of "
                             f"{', '.join(IMAGES)}")
        out[camera] = choice
    return out
# the uncertainty the episodes run under: "policy" what the trained policy learnt under (none
# for the expert and the random policy), "none" the exact cell, "default" the vision preset's
# (env_config.DEFAULT_UNCERTAINTY), "as_built" that and the wall as built
# (env_config.AS_BUILT_UNCERTAINTY), "env" env.uncertainty as set; then the grasp offset's and
# the wall's ranges times offset_scale
UNCERTAINTIES = ("policy", "none", "default", "as_built", "env")


DEFAULT_RUN_DIR = Path("runs/default")


EVAL_ENV = EnvConfig(max_steps=64, settle_steps=10, auto_reset=False, success="paper")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Everything an evaluation depends on; validated on construction."""

    policy: str = "trained"  # trained | expert | random
    backend: str = "mjx"  # mjx | pybullet
    n_designs: int = 200  # of the split (ignored when designs come from a file)
    # the designs evaluated (bricklax.sim.splits): "test" the unseen test, reported once per
    # policy; "val" the validation split, for choosing; "fresh" a second unseen test; "file"
    # a user's designs file
    split: str = "test"
    # the image a trained policy sees (an ablation): "rendered", "blank" (all zeros) or
    # "shuffled" (another world's image of the same chunk: mjx only)
    image: str = "rendered"
    uncertainty: str = "policy"  # UNCERTAINTIES
    offset_scale: float = 1.0  # the grasp offset's ranges times this (0: none)
    episodes_per_design: int = cell.N_WALL_BRICKS
    seed: int = 0
    worlds: int = 1024  # mjx: worlds per chunk
    # the evaluation env: the env's full physics, no auto-reset; its image size is the camera
    # side for expert/random (a trained policy sets its own); settle_steps (mjx): control
    # steps of release and settling after a success; success (mjx): the episode's end rule,
    # "paper" places a brick at its first rest within 0.15 m / 7 deg, "strict" only at a rest
    # within 10 mm / 2 deg
    env: EnvConfig = dataclasses.field(default_factory=lambda: EVAL_ENV)
    full_wall: bool = False
    video: int = 0  # episodes (walls with full_wall) recorded as GIF + PNG strip
    snapshots: int = 12  # final placements in the snapshot grid
    snapshot_size: int = 112  # pixels, snapshots and video frames
    split_seed: int = 0  # the training pool's seed: the unseen split excludes that pool
    train_designs_per_template: int = 100
    # pybullet: the camera image a trained policy sees, PyBullet's own (TinyRenderer: the arm's
    # meshes) or the MJX proxy's of the same PyBullet state ("proxy": the arm's capsules and
    # boxes as in training), which separates the render's part of a transfer gap from the rest
    pybullet_image: str = "pybullet"

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"policy = {self.policy!r} is not one of {', '.join(POLICIES)}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend = {self.backend!r} is not one of {', '.join(BACKENDS)}")
        if self.split not in (*splits.SPLITS, "file"):
            allowed = ", ".join((*splits.SPLITS, "file"))
            raise ValueError(f"split = {self.split!r} is not one of {allowed}")
        images = parse_image(self.image)
        if self.uncertainty not in UNCERTAINTIES:
            raise ValueError(f"uncertainty = {self.uncertainty!r} is not one of "
                             f"{', '.join(UNCERTAINTIES)}")
        if not 0.0 <= self.offset_scale <= 3.0:
            raise ValueError(f"offset_scale = {self.offset_scale} is outside [0, 3]")
        if "shuffled" in images.values() and self.backend != "mjx":
            raise ValueError("image = 'shuffled' needs the mjx backend (PyBullet runs one "
                             "world at a time: there is no other world's image)")
        if self.pybullet_image not in PYBULLET_IMAGES:
            raise ValueError(
                f"pybullet_image = {self.pybullet_image!r} is not one of "
                f"{', '.join(PYBULLET_IMAGES)}"
            )
        checks = {
            "n_designs": self.n_designs >= 1,
            "episodes_per_design": 1 <= self.episodes_per_design <= cell.N_WALL_BRICKS,
            "worlds": self.worlds >= 1,
            "env.image_height": self.env.image_height >= 16,
            "env.image_width": self.env.image_width == self.env.image_height,
            "video": self.video >= 0,
            "snapshots": self.snapshots >= 0,
            "snapshot_size": self.snapshot_size >= 16,
            "train_designs_per_template": self.train_designs_per_template >= 1,
        }
        for name, ok in checks.items():
            if not ok:
                value = getattr(self.env, name[4:]) if name.startswith("env.") else getattr(
                    self, name)
                raise ValueError(f"{name} = {value!r} is out of range")
        if self.full_wall and self.backend != "mjx":
            raise ValueError(
                "full-wall evaluation needs the mjx backend (the PyBullet reference stands "
                "earlier bricks at their targets only)"
            )

    @property
    def episode_steps(self) -> int:
        """Control steps that bound every episode: the time limit plus the settling."""
        return self.env.max_steps + (self.env.settle_steps if self.backend == "mjx" else 0)

    @property
    def image_size(self) -> int:
        """The camera side for expert and random policies (a trained one sets its own)."""
        return self.env.image_height


def resolve_uncertainty(cfg: EvalConfig, trained: Uncertainty) -> EvalConfig:
    """`cfg` with its env's uncertainty as `cfg.uncertainty` says (`trained`: what the policy
    learnt under), its grasp ranges scaled by `cfg.offset_scale`; then marked "env", so that a
    second call changes nothing."""
    base = {"policy": trained, "none": Uncertainty(), "default": DEFAULT_UNCERTAINTY,
            "as_built": AS_BUILT_UNCERTAINTY, "env": cfg.env.uncertainty}[cfg.uncertainty]
    # the scaled ranges are validated where they are made (Uncertainty's own checks)
    env = dataclasses.replace(cfg.env, uncertainty=base.scaled(cfg.offset_scale))
    return dataclasses.replace(cfg, env=env, uncertainty="env", offset_scale=1.0)


ENGINE_NAMES = {"mjx": "MJX", "native": "MuJoCo (native)", "pybullet": "PyBullet"}


def resolve_engine(cfg: EvalConfig) -> EvalConfig:
    """`cfg` with its env's engine resolved on this machine ("auto": native MuJoCo where jax
    computes on the CPU, MJX on an accelerator), once, where the evaluation starts."""
    engine = engine_lib.resolve(cfg.env.engine)
    if engine == cfg.env.engine:
        return cfg
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, engine=engine))


def engine_of(cfg: EvalConfig) -> str:
    """What steps the evaluation's physics: "pybullet" on that backend, else the env's engine
    ("mjx" or "native"; `resolve_engine` has resolved "auto")."""
    if cfg.backend == "pybullet":
        return "pybullet"
    if cfg.env.engine == "auto":
        raise ValueError(f"env.engine = {cfg.env.engine!r} is not resolved: pass the config "
                         "through resolve_engine first")
    return cfg.env.engine


def engine_label(cfg: EvalConfig) -> str:
    return ENGINE_NAMES[engine_of(cfg)]
