"""A run directory's files per training phase, and moving an old run aside instead of losing it.

A phase started without `--resume` on a directory that already holds that phase's metrics,
checkpoints or policy would silently replace them; train.py refuses instead, and with
`--overwrite` moves them into a timestamped sibling folder, <run_dir>.<phase>-<YYYYmmdd-HHMMSS>.
A DAgger run's files include the SAC files and evaluation reports built on its policy (a new
DAgger policy makes them stale, and eval.py would prefer the old policy_sac).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

PHASE_FILES = {
    "dagger": ("metrics.csv", "checkpoints/dagger", "policy_dagger", "learning_curve.png",
               "dagger_config.json", "tensorboard/dagger"),
    "sac": ("metrics_sac.csv", "checkpoints/sac", "policy_sac", "learning_curve_sac.png",
            "sac_config.json", "tensorboard/sac"),
}
# what makes a directory hold a phase's run (the rest is moved along with it)
PHASE_MARKERS = {
    "dagger": ("metrics.csv", "checkpoints/dagger", "policy_dagger"),
    "sac": ("metrics_sac.csv", "checkpoints/sac", "policy_sac"),
}
DOWNSTREAM = {"dagger": ("sac", "eval"), "sac": ()}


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
