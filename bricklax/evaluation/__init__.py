"""Evaluation on walls never seen in training: reports, plots, snapshots and videos.

An evaluation is a list of designs (the unseen split, or a user's JSON file) and, per design,
`episodes_per_design` brick targets: all 18 (the default: every brick once) or a fixed sample
of that many distinct brick indices per design, drawn with `np.random.default_rng(seed)` design
by design and sorted. Each (design, brick) pair is one episode from the post-pick pose with the
bricks before it standing at their targets; with `full_wall` every design is built brick by
brick in order instead, each brick's episode seeing the earlier bricks where they settled, and a
wall stops at its first brick that does not settle within the paper's tolerance.

Modules, each importing only from the ones above it:
- `config`: `EvalConfig` and the evaluation env;
- `policy`: the policy under evaluation (trained, expert, random) and the training split it
  must not be tested on;
- `cases`: the designs and the (design, brick) episodes;
- `episodes`: the per-episode table the runners return, chunk sizes and progress lines;
- `mjx_runner`, `pybullet_runner`: the two backends (one episode per world in MJX; one at a
  time on the CPU in PyBullet), and whole walls brick by brick in MJX;
- `report`: the report and its console tables;
- `paired`: the per-episode outcomes kept beside a report, and two evaluations on the same
  episodes compared episode by episode (the paired difference and its standard error);
- `pictures`: error plots, the snapshot grid, videos, and the files written beside a report;
- `core`: `evaluate()`, the thin function on top, and the report of an interrupted run.
"""

from __future__ import annotations

from bricklax.evaluation.cases import episode_cases, episode_keys, eval_designs
from bricklax.evaluation.config import (
    BACKENDS,
    DEFAULT_RUN_DIR,
    ENGINE_NAMES,
    EVAL_ENV,
    POLICIES,
    EvalConfig,
    engine_label,
    engine_of,
    resolve_engine,
    resolve_uncertainty,
)
from bricklax.evaluation.core import default_out, evaluate, partial_report
from bricklax.evaluation.episodes import (
    CPU_WORLD_STEPS_PER_S,
    EPISODE_FIELDS,
    Episodes,
    Evaluation,
    Progress,
    cpu_time_hint,
    default_worlds,
)
from bricklax.evaluation.paired import (
    episode_key,
    episode_table,
    episodes_path,
    format_paired,
    load_episodes,
    pair_reports,
    paired_block,
    paired_difference,
)
from bricklax.evaluation.pictures import settled_label, snapshot_frames, write_outputs
from bricklax.evaluation.policy import (
    Policy,
    find_policy_dir,
    load_policy,
    split_of_policy,
    split_of_run,
    trained_blind,
    uncertainty_of_policy,
)
from bricklax.evaluation.report import (
    FULL_WALL_KEYS,
    METRIC_KEYS,
    PAIRING_KEYS,
    REPORT_KEYS,
    build_report,
    format_compare,
    format_report,
    load_report,
    strict_bricks_per_wall,
)

__all__ = [
    "BACKENDS",
    "CPU_WORLD_STEPS_PER_S",
    "DEFAULT_RUN_DIR",
    "ENGINE_NAMES",
    "EPISODE_FIELDS",
    "EVAL_ENV",
    "Episodes",
    "EvalConfig",
    "Evaluation",
    "FULL_WALL_KEYS",
    "METRIC_KEYS",
    "PAIRING_KEYS",
    "POLICIES",
    "Policy",
    "Progress",
    "REPORT_KEYS",
    "build_report",
    "cpu_time_hint",
    "default_out",
    "default_worlds",
    "engine_label",
    "episode_key",
    "episode_table",
    "episodes_path",
    "engine_of",
    "episode_cases",
    "episode_keys",
    "eval_designs",
    "evaluate",
    "find_policy_dir",
    "format_compare",
    "format_paired",
    "format_report",
    "load_episodes",
    "load_policy",
    "load_report",
    "pair_reports",
    "paired_block",
    "paired_difference",
    "partial_report",
    "resolve_engine",
    "resolve_uncertainty",
    "settled_label",
    "snapshot_frames",
    "split_of_policy",
    "trained_blind",
    "uncertainty_of_policy",
    "split_of_run",
    "strict_bricks_per_wall",
    "write_outputs",
]
