"""The policy under evaluation: a trained network found in a run or policy directory (its params
and its spec, read once by `rundir.load_policy`), the expert or a random one, and what the spec
says an evaluation needs: the training split to keep out, the uncertainty it learnt under,
whether it learnt with no image.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from bricklax import checkpoint
from bricklax.learn import networks, residual, rundir
from bricklax.learn.spec import PolicySpec
from bricklax.sim.env_config import Uncertainty

POLICY_DIRS = rundir.PREFERRED_POLICY_DIRS  # a run directory's policies, preferred first


class Policy(NamedTuple):
    """What acts: `source` trained | expert | random; a trained one has its network params and
    its spec (the one record of what its network takes and what it learnt under)."""

    source: str
    params: Any = None  # PolicyNetwork params (trained only)
    spec: PolicySpec | None = None  # the policy's contract (trained only: rundir.load_policy)
    checkpoint: str | None = None  # the policy directory it was read from
    run_dir: Path | None = None  # where its run's outputs (and eval reports) live

    @property
    def image_size(self) -> int | None:
        """The camera side the network was trained on (trained only)."""
        return None if self.spec is None else self.spec.image_size

    @property
    def trained_by(self) -> str | None:
        """The phase that saved it: dagger | sac (trained only)."""
        return None if self.spec is None else self.spec.trained_by

    @property
    def tool_features(self) -> bool:
        """Whether its network takes the tool features."""
        return (self.spec or networks.DEFAULT_SPEC).tool_features

    @property
    def cameras(self) -> str:
        """The cameras its image holds (EnvConfig.cameras)."""
        return (self.spec or networks.DEFAULT_SPEC).cameras

    def module(self):
        """The network these params belong to (a ResidualPolicy for a residual policy)."""
        return residual.policy_module(self.spec or networks.DEFAULT_SPEC)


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
    """A trained policy from a run directory or a policy directory (`rundir.load_policy`: its
    params and spec; an old policy's spec completed from its run's config.json, else from one
    shipped in its policy directory)."""
    policy_dir = find_policy_dir(path)
    run_dir = outputs_dir(policy_dir)
    hint = f"run `{rundir.train_command('dagger', run_dir)}` first"
    params, spec = rundir.load_policy(policy_dir, hint, run_dir)
    return Policy("trained", jax.tree.map(jnp.asarray, params), spec, str(policy_dir), run_dir)


def split_of_run(run_dir: Path | None) -> dict[str, int]:
    """The training pool a run used (seed, designs per template), from its config.json (or an
    older dagger_config.json), so that the unseen split excludes exactly those designs; {}
    when unknown."""
    found = rundir.training_split(run_dir)
    if not found:
        return {}
    return {"split_seed": found["seed"],
            "train_designs_per_template": found["designs_per_template"]}


def _spec(policy: Policy) -> PolicySpec | None:
    """A trained policy's spec; None for the expert and the random policy."""
    return policy.spec if policy.source == "trained" else None


def split_of_policy(policy: Policy) -> dict[str, int]:
    """The training pool a trained policy saw (its spec's split), as EvalConfig's fields, so
    that the unseen split excludes exactly those designs; {} when unknown, and for the expert
    and the random policy."""
    spec = _spec(policy)
    if spec is None or spec.split is None:
        return {}
    return {"split_seed": spec.split.seed,
            "train_designs_per_template": spec.split.designs_per_template}


def uncertainty_of_policy(policy: Policy) -> Uncertainty:
    """The uncertainty a trained policy learnt under (its spec's); none (the exact cell) for
    the expert and the random policy."""
    spec = _spec(policy)
    return Uncertainty() if spec is None else spec.uncertainty


def trained_blind(policy: Policy) -> bool:
    """Whether a trained policy learnt with no image (its spec's render flag is false: a
    state-only policy, whose CNN never saw a non-zero pixel and so must be fed blank images)."""
    spec = _spec(policy)
    return spec is not None and not spec.render


def placeholder_params(image_shape):
    """Zero PolicyNetwork params of the right shapes (the network branch is compiled, unused)
    for an image of `image_shape` (H, W, C), or of one camera's (S, S, 4) for an int S."""
    if isinstance(image_shape, int):
        image_shape = (image_shape, image_shape, 4)
    shapes = jax.eval_shape(
        lambda k: networks.init_policy(k, tuple(image_shape)), jax.random.PRNGKey(0)
    )
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
