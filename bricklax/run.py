"""What both training phases share: a run directory's files, its one config.json, device
checks, checkpoints of the training state, metrics.csv, and the policy directories.

A run directory holds, per phase, metrics, checkpoints, a policy and a learning curve, and one
`config.json` with each phase's whole config tree (the nested EnvConfig included) under the
phase's name: {"dagger": {...}, "sac": {..., "baseline": false}}. A SAC run fine-tuning the
DAgger policy of another directory (`--from`) copies that run's "dagger" entry, so that its
training pool and env are known where the SAC run lives. Directories written before config.json
(dagger_config.json / sac_config.json, the env's fields flat) are read too.

A phase started without `--resume` on a directory that already holds that phase's run would
silently replace it; train.py refuses instead, and with `--overwrite` moves its files into a
timestamped sibling folder, <run_dir>.<phase>-<YYYYmmdd-HHMMSS>. A DAgger run's files include
the SAC files and evaluation reports built on its policy (a new DAgger policy makes them stale,
and eval.py would prefer the old policy_sac).
"""

from __future__ import annotations

import csv
import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax

from bricklax import checkpoint, config
from bricklax.checkpoint import CheckpointError
from bricklax.learn import parallel
from bricklax.sim import contract, rollout
from bricklax.sim import env as E

CONFIG_FILE = "config.json"
LEGACY_CONFIG_FILES = {"dagger": "dagger_config.json", "sac": "sac_config.json"}
POLICY_DIRS = {"dagger": "policy_dagger", "sac": "policy_sac"}
PREFERRED_POLICY_DIRS = ("policy_sac", "policy_dagger")  # eval.py's choice in a run directory

PHASE_FILES = {
    "dagger": ("metrics.csv", "checkpoints/dagger", "policy_dagger", "learning_curve.png",
               CONFIG_FILE, "dagger_config.json", "tensorboard/dagger"),
    "sac": ("metrics_sac.csv", "checkpoints/sac", "policy_sac", "learning_curve_sac.png",
            "sac_config.json", "tensorboard/sac"),
}
# what makes a directory hold a phase's run (the rest is moved along with it)
PHASE_MARKERS = {
    "dagger": ("metrics.csv", "checkpoints/dagger", "policy_dagger"),
    "sac": ("metrics_sac.csv", "checkpoints/sac", "policy_sac"),
}
DOWNSTREAM = {"dagger": ("sac", "eval"), "sac": ()}


def train_command(phase: str, run_dir) -> str:
    return f"python train.py --phase {phase} --run-dir {run_dir}"


# ----- the training env ------------------------------------------------------------------------


def train_env(image_size: int = 24, **fields) -> E.EnvConfig:
    """The training env's defaults (both phases): square `image_size` images, 8 physics steps
    of 5 ms per 40 ms control step, and the strict end rule ("strict" places a brick only at
    rest within 10 mm / 2 deg, so a student that stops above its mark keeps being labelled
    there; "paper", the paper's 0.15 m / 7 deg, ends such an episode as a success)."""
    return E.EnvConfig(**{"image_height": image_size, "image_width": image_size,
                          "physics_dt": contract.CONTROL_DT / 8, "success": "strict", **fields})


def check_train_env(env: E.EnvConfig, phase: str) -> None:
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


# ----- what a run inherits from the run before it ----------------------------------------------


def dagger_policy(source: str | Path):
    """(params, metadata) of `source`'s DAgger policy: the one check that there is one, whose
    one-line error names the command that makes it."""
    source = Path(source)
    path = source / POLICY_DIRS["dagger"]
    hint = (f"run `{train_command('dagger', source)}` first (or pass --baseline for SAC from "
            "scratch)")
    if not has_steps(path):
        raise CheckpointError(f"no DAgger policy in {path}: {hint}")
    return load_policy(path, hint)


def inherited_settings(source: str | Path, policy_meta: dict) -> dict[str, Any]:
    """The dotted overrides a SAC run takes from the DAgger run in `source`: the policy's image
    size, and the run's time limit, training pool and seed (the seed draws the pool)."""
    size = int(policy_meta["image_size"])
    out: dict[str, Any] = {"env.image_height": size, "env.image_width": size}
    tree = read_config(source).get("dagger")
    if tree is not None:
        if "max_steps" in tree.get("env", {}):
            out["env.max_steps"] = tree["env"]["max_steps"]
        out.update({k: tree[k] for k in ("designs_per_template", "seed") if k in tree})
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


# ----- devices ---------------------------------------------------------------------------------


def check_devices(n_worlds: int, batch_size: int, devices: int | None):
    """The mesh for `devices` (None: none) after one-line checks of the divisibility."""
    n = parallel.resolve(devices)
    if n is None:
        return None
    parallel.check_divisible("n_worlds", n_worlds, n)
    parallel.check_divisible("batch_size", batch_size, n)
    return parallel.make_mesh(n)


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


def save_policy(run_dir: str | Path, phase: str, params, image_size: int, **meta) -> Path:
    """The trained PolicyNetwork alone, for the next phase and evaluation: run_dir/policy_<phase>
    (tree {"params"}, metadata {"image_size", "source": phase, **meta})."""
    path = Path(run_dir) / POLICY_DIRS[phase]
    with checkpoint.Checkpointer(path, max_to_keep=1) as c:
        c.save(0, {"params": params}, {"image_size": int(image_size), "source": phase, **meta})
    return path


def load_policy(policy_dir: str | Path, hint: str):
    """(params, metadata) of a policy directory written by `save_policy`; a one-line error
    (finished by `hint`) when it is missing or is not a policy."""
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
    return tree["params"], meta


# ----- metrics.csv and the console -------------------------------------------------------------

EPISODE_RATES = ("mean_return", "success_rate", "strict_success_rate", "collision_rate",
                 "timeout_rate")


def episode_rates(stats: rollout.EpisodeStats) -> dict[str, float]:
    """`stats.rates()`, with the per-episode rates NaN when no episode ended in the iteration:
    nothing was measured, which a 0 would hide (the csv leaves those cells empty and the
    learning curves skip them)."""
    rates = stats.rates()
    if rates["episodes"] == 0:
        rates.update(dict.fromkeys(EPISODE_RATES, math.nan))
    return rates


def fmt(value, spec: str, width: int = 0) -> str:
    """`value` formatted with `spec`, or "-" (right-aligned to `width`) where it is NaN."""
    if isinstance(value, float) and math.isnan(value):
        return "-".rjust(width)
    return format(value, spec)


def _cell(value):
    return "" if isinstance(value, float) and math.isnan(value) else value


class MetricsLog:
    """A phase's metrics csv in the run directory: one row per iteration, rewritten on resume.
    A NaN (no episode ended: `episode_rates`) is written as an empty cell."""

    def __init__(self, path: Path, resume_iteration: int | None, fields):
        self.path = Path(path)
        self.fields = tuple(fields)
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
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields).writerow(row)
        self.rows.append(row)


def target_note(what: str, reached: float, target: int, n_worlds: int, chunk_steps: int) -> str:
    """What the log says when a phase passes its episode target: iterations are whole
    (`chunk_steps` steps of all `n_worlds` worlds), so the last one may end a few more."""
    extra = reached - target
    if extra <= 0:
        return f"{what} reached its {target} episodes"
    return (
        f"{what} reached {reached:.0f} episodes, {extra:.0f} past its target of {target}: a phase "
        f"stops at the end of the iteration that reaches it ({chunk_steps} steps of {n_worlds} "
        "worlds, whose episodes end together)"
    )


Log = Callable[[str], None]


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
