"""The policy under evaluation: a trained network found in a run or policy directory, the expert or
a random one, and the training split to keep out.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from bricklax import checkpoint, config
from bricklax.learn import networks, rundir
from bricklax.sim.env_config import Uncertainty

POLICY_DIRS = rundir.PREFERRED_POLICY_DIRS  # a run directory's policies, preferred first


class Policy(NamedTuple):
    """What acts: `source` trained | expert | random; a trained one has its network params."""

    source: str
    params: Any = None  # PolicyNetwork params (trained only)
    image_size: int | None = None  # the camera side the network was trained on
    checkpoint: str | None = None  # the policy directory it was read from
    run_dir: Path | None = None  # where its run's outputs (and eval reports) live
    trained_by: str | None = None  # the checkpoint's "source" metadata: dagger | sac
    tool_features: bool = True  # whether the network takes the tool features (its metadata)
    # the cameras its image holds (EnvConfig.cameras, its metadata; a policy saved before they
    # were recorded saw the static camera)
    cameras: str = "static"

    def module(self) -> networks.PolicyNetwork:
        """The network these params belong to."""
        return networks.PolicyNetwork(tool_features=self.tool_features)


def find_policy_dir(path: str | Path) -> Path:
    """The policy directory of `path`: a run directory's policy_sac if present, else its
    policy_dagger, or `path` itself when it is a policy (checkpoint) directory."""
    path = Path(path)
    for name in POLICY_DIRS:
        if rundir.has_steps(path / name):
            return path / name
    if rundir.has_steps(path):
        return path
    run_dir = path.parent if path.name in POLICY_DIRS else path
    raise checkpoint.CheckpointError(
        f"no policy in {path} (looked for {', '.join(POLICY_DIRS)} and checkpoint steps): run "
        f"`{rundir.train_command('dagger', run_dir)}` first"
    )


def _holds_config(path: Path) -> bool:
    names = (rundir.CONFIG_FILE, *rundir.LEGACY_CONFIG_FILES.values())
    return any((path / n).exists() for n in names)


def outputs_dir(policy_dir: Path) -> Path:
    """Where a policy's evaluation outputs go: its run directory (the parent of policy_sac or
    policy_dagger, or of a policy folder beside a run's config.json); for a policy directory
    anywhere else (a shipped pretrained/<name>), runs/<name>, so that nothing is written
    beside it."""
    policy_dir = Path(policy_dir)
    parent = policy_dir.parent
    if policy_dir.name in POLICY_DIRS or _holds_config(parent):
        return parent
    return Path("runs") / policy_dir.name


def load_policy(path: str | Path) -> Policy:
    """A trained policy from a run directory or a policy directory (`rundir.load_policy`)."""
    policy_dir = find_policy_dir(path)
    run_dir = outputs_dir(policy_dir)
    hint = f"run `{rundir.train_command('dagger', run_dir)}` first"
    params, meta = rundir.load_policy(policy_dir, hint)
    return Policy(
        "trained",
        jax.tree.map(jnp.asarray, params),
        int(meta["image_size"]),
        str(policy_dir),
        run_dir,
        str(meta.get("source", policy_dir.name.removeprefix("policy_"))),
        bool(meta.get("tool_features", True)),  # policies saved before the flag have them
        str(meta.get("cameras", "static")),
    )


def split_of_run(run_dir: Path | None) -> dict[str, int]:
    """The training pool a run used (seed, designs per template), from its config.json (or an
    older dagger_config.json), so that the unseen split excludes exactly those designs; {}
    when unknown."""
    found = rundir.training_split(run_dir)
    if not found:
        return {}
    return {"split_seed": found["seed"],
            "train_designs_per_template": found["designs_per_template"]}


def split_of_policy(policy: Policy) -> dict[str, int]:
    """`split_of_run` of the policy's run directory, else of a config.json shipped in the
    policy directory itself (a pretrained policy); {} when neither says."""
    found = split_of_run(policy.run_dir)
    if not found and policy.checkpoint is not None:
        found = split_of_run(Path(policy.checkpoint))
    return found


def _training_env(policy: Policy) -> dict:
    """The env tree a trained policy learnt in: its run's config.json, else one shipped in its
    policy directory; {} when neither holds one, and for the expert and the random policy."""
    if policy.source != "trained":
        return {}
    for place in (policy.run_dir, None if policy.checkpoint is None else Path(policy.checkpoint)):
        env = rundir.training_env(place)
        if env:
            return env
    return {}


def uncertainty_of_policy(policy: Policy) -> Uncertainty:
    """The uncertainty a trained policy learnt under, from its run's config.json (or one
    shipped in its policy directory); none (the exact cell) when neither says, or for the
    expert and the random policy."""
    return config.from_dict(Uncertainty, _training_env(policy).get("uncertainty", {}))


def trained_blind(policy: Policy) -> bool:
    """Whether a trained policy learnt with no image (its training env had render=false: a
    state-only policy, whose CNN never saw a non-zero pixel and so must be fed blank images)."""
    return _training_env(policy).get("render", True) is False


def placeholder_params(image_shape):
    """Zero PolicyNetwork params of the right shapes (the network branch is compiled, unused)
    for an image of `image_shape` (H, W, C), or of one camera's (S, S, 4) for an int S."""
    if isinstance(image_shape, int):
        image_shape = (image_shape, image_shape, 4)
    shapes = jax.eval_shape(
        lambda k: networks.init_policy(k, tuple(image_shape)), jax.random.PRNGKey(0)
    )
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
