"""`evaluate()`: run every episode of a list of designs under a policy and build the report; the
report of an interrupted run; where a report goes by default.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

from bricklax.evaluation.config import EvalConfig, engine_of, resolve_engine
from bricklax.evaluation.episodes import EPISODE_FIELDS, Episodes, Evaluation, Progress
from bricklax.evaluation.mjx_runner import run_mjx, run_mjx_full_wall
from bricklax.evaluation.policy import Policy
from bricklax.evaluation.pybullet_runner import proxy_image, run_pybullet
from bricklax.evaluation.report import build_report, device_name
from bricklax.sim import designs


def evaluate(
    cfg: EvalConfig,
    policy: Policy,
    design_list: Sequence[designs.Design],
    log: Callable[[str], None] = print,
    progress: Progress | None = None,
) -> Evaluation:
    """Run every episode of `design_list` under `policy` and build the report. `progress`
    collects the finished episodes as they come (for `partial_evaluation`)."""
    cfg = resolve_engine(cfg)
    if policy.source != cfg.policy:
        raise ValueError(
            f"policy {policy.source!r} does not match EvalConfig.policy {cfg.policy!r}"
        )
    design_list = list(design_list)
    if (cfg.backend == "pybullet" or cfg.full_wall) and jax.process_count() > 1:
        what = "--backend pybullet" if cfg.backend == "pybullet" else "--full-wall"
        raise ValueError(f"{what} runs in one process: leave out --coordinator, "
                         "--num-processes and --process-id (several processes split the "
                         "per-brick episodes of the mjx backend)")
    t0 = time.perf_counter()
    if cfg.backend == "pybullet":
        runner = run_pybullet
    else:
        runner = run_mjx_full_wall if cfg.full_wall else run_mjx
    ep, walls, placed = runner(cfg, policy, design_list, log, progress)
    wall = time.perf_counter() - t0
    report = build_report(cfg, policy, design_list, ep, placed, _device(cfg, policy), wall)
    return Evaluation(report, ep, design_list, walls, placed)


def _device(cfg: EvalConfig, policy: Policy) -> str:
    device = device_name(cfg.backend, engine_of(cfg))
    if cfg.backend == "pybullet" and policy.source == "trained":
        device += f", camera image: {cfg.pybullet_image}"
    return device


def partial_report(cfg: EvalConfig, policy: Policy, design_list, progress: Progress) -> dict:
    """The report of the episodes finished so far (an interrupted evaluation), marked
    `"partial": true` with `n_episodes_planned`; full walls count the bricks placed so far."""
    cfg = resolve_engine(cfg)
    design_list = list(design_list)
    ep = progress.episodes()
    if ep is None:
        ep = Episodes(np.zeros(0, int), np.zeros(0, np.int32),
                      {k: np.zeros(0) for k in EPISODE_FIELDS}, np.zeros((0, 1)), {})
    placed = None
    if cfg.full_wall:
        placed = np.zeros(len(design_list), np.int32)
        np.add.at(placed, ep.design, (ep.metrics["settled_success"] > 0).astype(np.int32))
        placed = placed[np.unique(ep.design)] if len(ep.design) else placed[:0]
        design_list = [design_list[d] for d in np.unique(ep.design)]
        ep = ep._replace(design=np.searchsorted(np.unique(ep.design), ep.design))
    wall = time.perf_counter() - progress.started
    report = build_report(cfg, policy, design_list, ep, placed, _device(cfg, policy), wall)
    report["partial"] = True
    report["n_episodes_planned"] = int(progress.planned)
    return report


def default_out(cfg: EvalConfig, policy: Policy, designs_file: str | Path | None) -> Path:
    """Where a report goes by default: <run_dir>/eval/report[_<designs> | _<split>][_image_<x>]
    [_uncertainty_<x>][_offset_<f>][_full_wall][_pybullet].json, run_dir being the checkpoint's
    run, or runs/<policy> for expert/random (`cfg` before `resolve_uncertainty`)."""
    run_dir = policy.run_dir if policy.run_dir is not None else Path("runs") / policy.source
    name = "report"
    if designs_file is not None:
        name += f"_{Path(designs_file).stem}"
    elif cfg.split != "test":
        name += f"_{cfg.split}"
    if cfg.image != "rendered":
        name += "_image_" + cfg.image.replace("=", "-").replace(",", "_")
    if cfg.uncertainty not in ("policy", "env"):
        name += f"_uncertainty_{cfg.uncertainty}"
    if cfg.offset_scale != 1.0:
        name += f"_offset_{cfg.offset_scale:g}"
    if cfg.full_wall:
        name += "_full_wall"
    if cfg.backend == "pybullet":
        name += "_pybullet"
        if proxy_image(cfg, policy):
            name += "_proxy_image"
    return Path(run_dir) / "eval" / f"{name}.json"
