"""A training run's directory: its one config.json (each phase's config tree), checkpoints of
the training state, the policy directories, the metrics csv, what a SAC run inherits from the
DAgger run before it, and moving an earlier run aside instead of replacing it.

A run directory holds, per phase, metrics, checkpoints, a policy and a learning curve, and one
`config.json` with each phase's whole config tree (the nested EnvConfig included) under the
phase's name: {"dagger": {...}, "sac": {..., "baseline": false}}. A SAC run fine-tuning the
DAgger policy of another directory (`--from`) copies that run's "dagger" entry, so that its
training pool and env are known where the SAC run lives. Directories written before config.json
(dagger_config.json / sac_config.json, the env's fields flat) are read too.

A policy directory (policy_dagger, policy_sac) holds the network's parameters and, in its
metadata, the policy's spec (bricklax.learn.spec.PolicySpec), written by `save_policy` and read
back by `load_policy` alone; a policy saved before the spec takes what its metadata lacks from
its run's config.json.

A phase started without `--resume` on a directory that already holds that phase's run would
silently replace it; train.py refuses instead, and with `--overwrite` moves its files into a
timestamped sibling folder, <run_dir>.<phase>-<YYYYmmdd-HHMMSS>. A DAgger run's files include
the SAC files and evaluation reports built on its policy (a new DAgger policy makes them stale,
and eval.py would prefer the old policy_sac).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shutil
import time
from pathlib import Path
from typing import Any

import jax

from bricklax import checkpoint, config
from bricklax.checkpoint import CheckpointError
from bricklax.learn import spec as spec_module
from bricklax.learn.spec import PolicySpec
from bricklax.sim import contract

CONFIG_FILE = "config.json"
LEGACY_CONFIG_FILES = {"dagger": "dagger_config.json", "sac": "sac_config.json"}
POLICY_DIRS = {"dagger": "policy_dagger", "sac": "policy_sac"}
PREFERRED_POLICY_DIRS = ("policy_sac", "policy_dagger")  # eval.py's choice in a run directory
METRICS_FILES = {"dagger": "metrics.csv", "sac": "metrics_sac.csv"}
CURVE_FILES = {"dagger": "learning_curve.png", "sac": "learning_curve_sac.png"}


def checkpoint_dir(phase: str) -> str:
    """The folder of a phase's training-state checkpoints, relative to the run directory."""
    return f"checkpoints/{phase}"


# what makes a directory hold a phase's run (the rest is moved along with it)
PHASE_MARKERS = {phase: (METRICS_FILES[phase], checkpoint_dir(phase), POLICY_DIRS[phase])
                 for phase in POLICY_DIRS}
PHASE_FILES = {
    "dagger": (*PHASE_MARKERS["dagger"], CURVE_FILES["dagger"], CONFIG_FILE,
               LEGACY_CONFIG_FILES["dagger"], "tensorboard/dagger"),
    "sac": (*PHASE_MARKERS["sac"], CURVE_FILES["sac"], LEGACY_CONFIG_FILES["sac"],
            "tensorboard/sac"),
}
DOWNSTREAM = {"dagger": ("sac", "eval"), "sac": ()}


def train_command(phase: str, run_dir, *flags: str) -> str:
    """The train.py command that runs `phase` in `run_dir` (with `flags`, e.g. "--baseline")."""
    return " ".join(("python train.py --phase", phase, *flags, "--run-dir", str(run_dir)))


# ----- the run directory's config.json ---------------------------------------------------------

# the EnvConfig fields a pre-config.json phase config held flat (image_size: both sides)
_LEGACY_ENV_KEYS = ("max_steps", "wall_contacts", "integrator", "substeps", "success", "reward")


def nest_legacy(flat: dict) -> dict:
    """A dagger_config.json / sac_config.json (the env's fields flat, physics_dt implied by
    substeps) as the nested tree of config.json."""
    out = {k: v for k, v in flat.items() if k != "image_size" and k not in _LEGACY_ENV_KEYS}
    env = {k: flat[k] for k in _LEGACY_ENV_KEYS if k in flat}
    if "image_size" in flat:
        env["image_height"] = env["image_width"] = flat["image_size"]
    if "substeps" in env:
        env["physics_dt"] = contract.CONTROL_DT / env["substeps"]
    return {**out, "env": env}


def read_config(run_dir: str | Path | None) -> dict[str, dict]:
    """Each phase's config tree (as dicts) that `run_dir` holds: its config.json, else the
    older dagger_config.json / sac_config.json; {} for none (or no `run_dir`)."""
    if run_dir is None:
        return {}
    run_dir = Path(run_dir)
    path = run_dir / CONFIG_FILE
    if path.is_file():
        return dict(checkpoint.load_json(path))
    found = {}
    for phase, name in LEGACY_CONFIG_FILES.items():
        if (run_dir / name).is_file():
            found[phase] = nest_legacy(checkpoint.load_json(run_dir / name))
    return found


def phase_config(run_dir, phase: str, cls):
    """The `phase`'s config of `run_dir` rebuilt as `cls` (None when it holds none)."""
    tree = read_config(run_dir).get(phase)
    return None if tree is None else config.from_dict(cls, tree)


def write_config(run_dir: str | Path, phase: str, cfg, **extra) -> Path:
    """Put `phase`'s whole config tree (and `extra` entries) into run_dir/config.json, keeping
    the other phases' entries."""
    return _put_entry(run_dir, phase, {**config.to_dict(cfg), **extra})


def _put_entry(run_dir: str | Path, phase: str, entry: dict) -> Path:
    """run_dir/config.json with its `phase` entry set to `entry`, the other phases' kept."""
    path = Path(run_dir) / CONFIG_FILE
    tree = dict(checkpoint.load_json(path)) if path.is_file() else {}
    tree[phase] = entry
    checkpoint.save_json(path, tree)
    return path


def training_split(run_dir) -> dict[str, int]:
    """The training pool a run used ({"seed", "designs_per_template"}), from its DAgger config,
    else its SAC config (a baseline); {} when the directory holds neither."""
    trees = read_config(run_dir)
    for phase in ("dagger", "sac"):
        tree = trees.get(phase)
        if tree is not None and "seed" in tree and "designs_per_template" in tree:
            return {"seed": int(tree["seed"]), "designs_per_template":
                    int(tree["designs_per_template"])}
    return {}


def training_env(run_dir) -> dict[str, Any]:
    """The env tree a run trained in (its DAgger config's, else its SAC config's); {} when the
    directory holds neither."""
    trees = read_config(run_dir)
    for phase in ("dagger", "sac"):
        tree = trees.get(phase)
        if tree is not None and isinstance(tree.get("env"), dict):
            return tree["env"]
    return {}


# ----- what a run inherits from the run before it ----------------------------------------------


def dagger_policy(source: str | Path) -> tuple[Any, PolicySpec]:
    """(params, spec) of `source`'s DAgger policy (a run directory's policy_dagger, or a
    policy directory shipping its run's config.json, such as pretrained/dagger_vision): the
    one check that there is one, whose one-line error names the command that makes it."""
    source = Path(source)
    path = source / POLICY_DIRS["dagger"]
    hint = (f"run `{train_command('dagger', source)}` first (or pass --baseline for SAC from "
            "scratch)")
    if not has_steps(path) and has_steps(source) and (source / CONFIG_FILE).exists():
        path = source
    if not has_steps(path):
        raise CheckpointError(f"no DAgger policy in {path}: {hint}")
    return load_policy(path, hint, source)


def inherited_settings(source: str | Path, spec: PolicySpec) -> dict[str, Any]:
    """The dotted overrides a SAC run takes from the DAgger run in `source`: its policy's image
    size and cameras and the pool it trained on (the spec's: `spec.split`, the seed that
    draws the pool included), and the run's time limit and uncertainty (the grasp offset and
    the cameras' noise the policy learnt under: the keys its config.json lists, so that a key
    an older run predates keeps the SAC preset's value)."""
    out: dict[str, Any] = {"env.image_height": spec.image_size,
                           "env.image_width": spec.image_size, "env.cameras": spec.cameras}
    tree = read_config(source).get("dagger")
    if tree is not None:
        env = tree.get("env", {})
        if "max_steps" in env:
            out["env.max_steps"] = env["max_steps"]
        for key, value in env.get("uncertainty", {}).items():
            out[f"env.uncertainty.{key}"] = value
    if spec.split is not None:
        out.update(designs_per_template=spec.split.designs_per_template, seed=spec.split.seed)
    return out


def carry_config(source: str | Path, run_dir: str | Path, phase: str = "dagger") -> None:
    """Copy `source`'s `phase` config into run_dir/config.json (a run built on another
    directory's policy keeps where its policy came from); nothing when they are the same."""
    source, run_dir = Path(source), Path(run_dir)
    if source.resolve() == run_dir.resolve():
        return
    tree = read_config(source).get(phase)
    if tree is None:
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    _put_entry(run_dir, phase, {**tree, "run_dir": str(source)})


# ----- checkpoints of the training state -------------------------------------------------------


def save_state(ckpt: checkpoint.Checkpointer, state, it: int, episodes: float, cfg,
               wall_s: float = 0.0):
    """The whole training state (any pytree) as a flat leaf list; empty arrays (MJX keeps some
    for unused features) are rebuilt from the template instead. `wall_s`, the run's training
    time so far, lets a resume keep counting it."""
    leaves = [x for x in jax.tree.leaves(state) if x.size > 0]
    ckpt.save(it, {"leaves": leaves}, {"iteration": it, "episodes": episodes, "wall_s": wall_s,
                                       "config": config.to_dict(cfg)})


def restore_state(ckpt: checkpoint.Checkpointer, like, step: int | None = None):
    """Restore a state saved by `save_state` (at `step`, default the latest) into the
    structure of `like`."""
    leaves, treedef = jax.tree.flatten(like)
    stored = [x for x in leaves if x.size > 0]
    restored, meta = ckpt.restore(step, like={"leaves": stored})
    it = iter(restored["leaves"])
    full = [next(it) if x.size > 0 else x for x in leaves]
    return jax.tree.unflatten(treedef, full), meta


# ----- policies --------------------------------------------------------------------------------


def has_steps(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and any(p.is_dir() and p.name.isdigit() for p in path.iterdir())


def save_policy(run_dir: str | Path, phase: str, params, spec: PolicySpec, **meta) -> Path:
    """The trained PolicyNetwork alone, for the next phase and evaluation: run_dir/policy_<phase>
    (tree {"params"}, metadata: the policy's spec (`PolicySpec.to_json`, its "source" the
    `phase`) and the phase's `meta`, e.g. SAC's "baseline")."""
    path = Path(run_dir) / POLICY_DIRS[phase]
    spec = dataclasses.replace(spec, trained_by=phase)
    with checkpoint.Checkpointer(path, max_to_keep=1) as c:
        c.save(0, {"params": params}, {**spec.to_json(), **meta})
    return path


def load_policy(policy_dir: str | Path, hint: str,
                run_dir: str | Path | None = None) -> tuple[Any, PolicySpec]:
    """(params, spec) of a policy directory written by `save_policy`: the one place a policy's
    contract is read back. A policy saved before its metadata held the whole spec takes what
    it lacks from its run (`run_fallback`: `run_dir`, default the policy directory's parent,
    else the policy directory itself) and the rest from an old policy's defaults
    (`PolicySpec.from_json`). A one-line error (finished by `hint`) when the directory is
    missing or is not a policy."""
    policy_dir = Path(policy_dir)
    with checkpoint.Checkpointer(policy_dir, hint=hint) as c:
        if c.latest_step() is None:
            raise CheckpointError(f"no policy in {policy_dir}: {hint}")
        tree, meta = c.restore()
    if not isinstance(tree, dict) or "params" not in tree or "image_size" not in meta:
        raise CheckpointError(
            f"{policy_dir} is not a policy checkpoint (needs params and image_size metadata): "
            f"{hint}"
        )
    fallback = {"source": policy_dir.name.removeprefix("policy_")}
    if not all(key in meta for key in spec_module.RUN_KEYS):
        places = (policy_dir.parent if run_dir is None else Path(run_dir), policy_dir)
        fallback.update(run_fallback(places))
    return tree["params"], PolicySpec.from_json(meta, fallback)


def run_fallback(places) -> dict[str, Any]:
    """What an old policy's run says of its spec (`spec.RUN_KEYS`, as `PolicySpec.to_json`
    writes them): the uncertainty and the render flag of the env it trained in and its training
    split, each from the first of `places` (run directories, or a policy directory shipping
    its run's config.json) whose config holds it; absent when none does."""
    found: dict[str, Any] = {}
    env = next((e for e in map(training_env, places) if e), {})
    if env:
        found["uncertainty"] = env.get("uncertainty", {})
        found["render"] = env.get("render", True) is not False
    split = next((s for s in map(training_split, places) if s), None)
    if split:
        found["split"] = split
    return found


# ----- the metrics csv -------------------------------------------------------------------------


def _cell(value):
    return "" if isinstance(value, float) and math.isnan(value) else value


class MetricsLog:
    """A phase's metrics csv in the run directory: one row per iteration, rewritten on resume.
    A NaN (no episode ended: `loop.episode_rates`) is written as an empty cell. `path=None`
    keeps the rows in memory only (the processes other than 0 of a multi-process run)."""

    def __init__(self, path: Path | None, resume_iteration: int | None, fields):
        self.path = None if path is None else Path(path)
        self.fields = tuple(fields)
        self.rows = []
        if self.path is None:
            return
        rows = []
        if resume_iteration is not None and self.path.exists():
            with self.path.open() as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= resume_iteration]
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields)
            writer.writeheader()
            writer.writerows(rows)
        self.rows = rows

    def append(self, row: dict):
        row = {k: _cell(row[k]) for k in self.fields}
        if self.path is None:
            self.rows.append(row)
            return
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields).writerow(row)
        self.rows.append(row)


# ----- refusing to replace a run, and moving one aside -----------------------------------------


def existing(run_dir: Path, phase: str) -> list[str]:
    """The files and folders of `run_dir` that show a `phase` run was started there."""
    return [name for name in PHASE_MARKERS[phase] if (Path(run_dir) / name).exists()]


def files_to_move(run_dir: Path, phase: str) -> list[str]:
    """Every existing file of `phase` in `run_dir`, and of what was built on it."""
    names = list(PHASE_FILES[phase])
    for later in DOWNSTREAM[phase]:
        names += PHASE_FILES.get(later, (later,))
    return [n for n in names if (Path(run_dir) / n).exists()]


def backup_dir(run_dir: Path, phase: str, now: float | None = None) -> Path:
    """<run_dir>.<phase>-<timestamp>, beside `run_dir`, a name not yet taken."""
    run_dir = Path(run_dir)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if now is None else now))
    base = run_dir.parent / f"{run_dir.name}.{phase}-{stamp}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def move_aside(run_dir: Path, phase: str, now: float | None = None) -> Path | None:
    """Move `files_to_move` into `backup_dir`, keeping their relative paths; returns the
    backup folder, or None when there was nothing to move."""
    run_dir = Path(run_dir)
    names = files_to_move(run_dir, phase)
    if not names:
        return None
    dest = backup_dir(run_dir, phase, now)
    for name in names:
        target = dest / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(run_dir / name), str(target))
    for parent in ("checkpoints", "tensorboard"):
        folder = run_dir / parent
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    return dest


def refusal(run_dir: Path, phase: str, found: list[str]) -> str:
    """The one line train.py prints when a phase would replace an earlier run."""
    return (
        f"{run_dir} already holds a {phase} run ({', '.join(found)}): pass --resume to continue "
        f"it, or --overwrite to move its files aside into {run_dir}.{phase}-<timestamp>/ and "
        "start afresh (or choose another --run-dir)"
    )
