"""The report (`REPORT_KEYS`, JSON) gives the paper's success (0.15 m / 7 deg), the strict one (10
mm / 2 deg, counted only where the episode succeeded: the env's strict flag also fires at a
timeout with the brick close but still moving), the settled one (the pose after release and
settling), the position and angle errors at the episode's end (success: the at-rest moment;
otherwise the last step) as median and 90th percentile over all episodes, the collision rate,
and the same per template; `full_wall` adds `walls_completed_rate` and `bricks_placed_per_wall`.
Beside it: a PNG of the error distributions and success per template, a snapshot grid of final
placements (the paper's Figure 5), rendered with the env's ray caster from an oblique view per
wall, and optional GIF videos with PNG strips (`bricklax.sim.video`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from bricklax.evaluation.config import ENGINE_NAMES, EvalConfig, engine_of
from bricklax.evaluation.episodes import Episodes, pct
from bricklax.evaluation.policy import Policy
from bricklax.sim import cell, designs
from bricklax.sim.designs import splits

METRIC_KEYS = (
    "n_designs",
    "n_episodes",
    "success_rate",
    "success_rate_strict",
    "settled_success_rate",
    "settled_success_rate_strict",
    "standard_error",
    "position_error_m",
    "orientation_error_deg",
    "release_height_m",
    "settle_rise_m",
    "still_moving_rate",
    "dropped_rate",
    "settled_placed_rate",
    "collision_rate",
    "timeout_rate",
)

# a brick let go more than this above its resting height falls onto the wall: dropped, not placed
DROP_HEIGHT_M = 0.005


RATE_KEYS = ("collision_rate", "timeout_rate")  # after per_template in a report


REPORT_KEYS = (
    *METRIC_KEYS[: -len(RATE_KEYS)],
    "per_template",
    *RATE_KEYS,
    "by_training_match",
    "policy",
    "checkpoint",
    "seed",
    "split",
    "image",
    "uncertainty",
    "success_rule",
    "engine",
    "device",
    "wall_clock_s",
)


# what a saved report (eval.py, `pictures.write_outputs`) adds for paired comparisons: the name of
# its per-episode file and what drew the episodes (`paired`); absent from reports written before
PAIRING_KEYS = ("episodes_file", "episode_key")


FULL_WALL_KEYS = ("walls_completed_rate", "walls_completed_rate_strict", "bricks_placed_per_wall")


def _rate(x: np.ndarray):
    x = x[~np.isnan(x)] if len(x) else x
    return float(np.mean(x)) if len(x) else None


def _spread(x: np.ndarray):
    x = x[~np.isnan(x)] if len(x) else x
    if not len(x):
        return {"median": None, "p90": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))}


def _max(x: np.ndarray):
    x = x[~np.isnan(x)] if len(x) else x
    return float(np.max(x)) if len(x) else None


def _standard_error(x: np.ndarray):
    """The binomial standard error of a rate over len(x) episodes."""
    if not len(x):
        return None
    p = float(np.mean(x))
    return math.sqrt(p * (1.0 - p) / len(x))


def metrics_block(ep: Episodes, mask: np.ndarray, settled: bool) -> dict:
    """The metrics of the episodes in `mask` (METRIC_KEYS)."""
    m = {k: v[mask] for k, v in ep.metrics.items()}
    placed = m["success"] > 0
    rates = {"success_rate": m["success"], "success_rate_strict": m["strict_success"]}
    if settled:
        rates["settled_success_rate"] = m["settled_success"]
        rates["settled_success_rate_strict"] = m["settled_strict_success"]
    return {
        "n_designs": int(len(np.unique(ep.design[mask]))),
        "n_episodes": int(mask.sum()),
        "success_rate": _rate(m["success"]),
        "success_rate_strict": _rate(m["strict_success"]),
        "settled_success_rate": _rate(m["settled_success"]) if settled else None,
        "settled_success_rate_strict": (
            _rate(m["settled_strict_success"]) if settled else None
        ),
        "standard_error": {k: _standard_error(v) for k, v in rates.items()},
        "position_error_m": _spread(m["position_error"]),
        "orientation_error_deg": _spread(m["angle_error_deg"]),
        # of the bricks placed: how high they were let go, how many fell from above the drop
        # height, and (with settling) how many were let go low enough and settled within tolerance
        "release_height_m": _spread(m["release_height"][placed]),  # NaN off MJX: None
        # of the bricks placed, with settling: how far they rose after the release (the
        # highest too: a brick thrown up by the release shows here), and how many were still
        # moving when the settling steps ran out
        "settle_rise_m": ({**_spread(m["settle_rise"][placed]),
                           "max": _max(m["settle_rise"][placed])} if settled else None),
        "still_moving_rate": _rate(m["still_moving"][placed]) if settled else None,
        "dropped_rate": _rate((placed & (m["release_height"] > DROP_HEIGHT_M)).astype(float))
        if settled else None,
        "settled_placed_rate": _rate(
            ((m["settled_success"] > 0) & (m["release_height"] <= DROP_HEIGHT_M)).astype(float))
        if settled else None,
        "collision_rate": _rate(m["collision"]),
        "timeout_rate": _rate(m["timeout"]),
    }


def strict_bricks_per_wall(ep: Episodes, n_designs: int) -> np.ndarray:
    """(n_designs,) bricks of each wall that settled within the strict tolerance."""
    counts = np.zeros(n_designs, np.int32)
    np.add.at(counts, ep.design.astype(int), (ep.metrics["settled_strict_success"] > 0))
    return counts


def placed_block(placed: np.ndarray, strict: np.ndarray) -> dict:
    """Full walls: `placed` bricks per wall (settled within the paper's tolerance before the
    wall's first failure), `strict` of them within 10 mm / 2 deg. A wall is complete when all
    18 settled; complete strict when all 18 settled within the strict tolerance."""
    if not len(placed):
        return {"walls_completed_rate": None, "walls_completed_rate_strict": None,
                "bricks_placed_per_wall": None}
    return {
        "walls_completed_rate": float(np.mean(placed == cell.N_WALL_BRICKS)),
        "walls_completed_rate_strict": float(np.mean(strict == cell.N_WALL_BRICKS)),
        "bricks_placed_per_wall": {
            "mean": float(np.mean(placed)),
            "median": float(np.median(placed)),
            "min": int(placed.min()),
            "max": int(placed.max()),
            "per_wall": [int(p) for p in placed],
        },
    }


def build_report(
    cfg: EvalConfig,
    policy: Policy,
    design_list,
    ep: Episodes,
    placed,
    device: str,
    wall_clock_s: float,
) -> dict:
    """The report dict: `REPORT_KEYS` (+ `FULL_WALL_KEYS` with full_wall), JSON-ready."""
    settled = cfg.backend == "mjx"
    templates = np.array([design_list[d].template for d in ep.design])
    overall = metrics_block(ep, np.ones(len(ep.design), bool), settled)
    per_template = {t: metrics_block(ep, templates == t, settled) for t in designs.TEMPLATES}
    if placed is not None:
        wall_t = np.array([d.template for d in design_list])
        strict = strict_bricks_per_wall(ep, len(design_list))
        for t in designs.TEMPLATES:
            per_template[t].update(placed_block(placed[wall_t == t], strict[wall_t == t]))
    report = {k: overall[k] for k in METRIC_KEYS if k not in RATE_KEYS}
    report["per_template"] = per_template
    report.update({k: overall[k] for k in RATE_KEYS})
    report["by_training_match"] = by_training_match(cfg, design_list, ep, settled)
    report.update(
        {
            "policy": policy.source
            if policy.trained_by is None
            else f"{policy.source} ({policy.trained_by})",
            "checkpoint": policy.checkpoint,
            "seed": cfg.seed,
            "split": cfg.split,
            "image": cfg.image,
            "uncertainty": dataclasses.asdict(cfg.env.uncertainty),
            "success_rule": cfg.env.success if cfg.backend == "mjx" else "paper",
            "engine": engine_of(cfg),
            "device": device,
            "wall_clock_s": float(wall_clock_s),
        }
    )
    if placed is not None:
        report.update(placed_block(placed, strict))
    return report


def by_training_match(cfg: EvalConfig, design_list, ep: Episodes, settled: bool) -> dict:
    """The metrics of the episodes whose brick target a training wall's target on the same
    course matches within 10 mm / 2 deg ("matched": the policy has placed a brick there in
    training, near enough) and of the others ("unmatched": the stricter test), with the
    matched share; the training pool is the one the split was drawn apart from."""
    pool = designs.training_pool(cfg.train_designs_per_template, seed=cfg.split_seed).designs
    matched = splits.target_matched(design_list, pool)[ep.design, ep.brick]
    return {"matched_share": _rate(matched.astype(float)),
            "matched": metrics_block(ep, matched, settled),
            "unmatched": metrics_block(ep, ~matched, settled)}


def device_name(backend: str, engine: str = "mjx") -> str:
    dev = jax.devices()[0]
    where = f"{dev.device_kind} ({dev.platform})"
    if backend == "pybullet":
        from importlib.metadata import version

        return f"PyBullet {version('pybullet')} on the CPU, policy on {where}"
    return f"{ENGINE_NAMES[engine]} on {where}"


def _num(x, scale=1.0, fmt="{:.2f}"):
    return "n/a" if x is None else fmt.format(scale * x)


_ROWS = (
    ("designs", lambda b: str(b["n_designs"])),
    ("episodes", lambda b: str(b["n_episodes"])),
    ("success (0.15 m, 7 deg)", lambda b: pct(b["success_rate"])),
    ("strict (10 mm, 2 deg)", lambda b: pct(b["success_rate_strict"])),
    ("settled success", lambda b: pct(b["settled_success_rate"])),
    ("settled strict", lambda b: pct(b.get("settled_success_rate_strict"))),
    ("placed: let go <= 5 mm up", lambda b: pct(b.get("settled_placed_rate"))),
    ("dropped: let go > 5 mm up", lambda b: pct(b.get("dropped_rate"))),
    ("release height median [mm]",
     lambda b: _num((b.get("release_height_m") or {}).get("median"), 1e3)),
    ("max rise after release [mm]",
     lambda b: _num((b.get("settle_rise_m") or {}).get("max"), 1e3)),
    ("still moving at the bound", lambda b: pct(b.get("still_moving_rate"))),
    ("collision", lambda b: pct(b["collision_rate"])),
    ("timeout", lambda b: pct(b.get("timeout_rate"))),
    ("position error median [mm]", lambda b: _num(b["position_error_m"]["median"], 1e3)),
    ("position error p90 [mm]", lambda b: _num(b["position_error_m"]["p90"], 1e3)),
    ("angle error median [deg]", lambda b: _num(b["orientation_error_deg"]["median"])),
    ("angle error p90 [deg]", lambda b: _num(b["orientation_error_deg"]["p90"])),
)


_WALL_ROWS = (
    ("walls completed", lambda b: pct(b.get("walls_completed_rate"))),
    ("walls completed, strict", lambda b: pct(b.get("walls_completed_rate_strict"))),
    (
        "bricks placed per wall",
        lambda b: _num((b.get("bricks_placed_per_wall") or {}).get("mean"), 1.0, "{:.1f}"),
    ),
)


def _rows(report: dict):
    return _ROWS + (_WALL_ROWS if "walls_completed_rate" in report else ())


def format_report(report: dict) -> str:
    """The report as a fixed-width table: all episodes, then each template."""
    cols = [report, report["per_template"]["linear"], report["per_template"]["curvilinear"]]
    lines = [
        f"policy {report['policy']}, checkpoint {report['checkpoint'] or '-'}, seed "
        f"{report['seed']}, {report['device']}, {report['wall_clock_s']:.0f} s",
        f"{'':28s}{'all':>12s}{'linear':>12s}{'curvilinear':>12s}",
    ]
    if report.get("partial"):
        lines.insert(
            1,
            f"PARTIAL: interrupted after {report['n_episodes']} of "
            f"{report.get('n_episodes_planned', '?')} episodes",
        )
    for name, get in _rows(report):
        lines.append(f"{name:28s}" + "".join(f"{get(c):>12s}" for c in cols))
    match = report.get("by_training_match")
    if match and match["matched_share"] is not None:
        new, old = match["unmatched"], match["matched"]
        lines.append(
            f"brick targets no training wall holds within 10 mm / 2 deg: {new['n_episodes']} "
            f"episodes, strict {pct(new['success_rate_strict'])}, settled strict "
            f"{pct(new['settled_success_rate_strict'])} (the other {old['n_episodes']}: "
            f"{pct(old['success_rate_strict'])}, {pct(old['settled_success_rate_strict'])})")
    return "\n".join(lines)


def format_compare(a: dict, b: dict, names: Sequence[str]) -> str:
    """Two reports side by side (all episodes, then success per template)."""
    lines = [
        f"A: {names[0]}: policy {a['policy']}, checkpoint {a['checkpoint'] or '-'}, "
        f"{a['n_episodes']} episodes, {a['device']}",
        f"B: {names[1]}: policy {b['policy']}, checkpoint {b['checkpoint'] or '-'}, "
        f"{b['n_episodes']} episodes, {b['device']}",
        f"{'':34s}{'A':>12s}{'B':>12s}",
    ]
    rows = list(_rows(a) if "walls_completed_rate" in a else _rows(b))
    for t in designs.TEMPLATES:
        rows.append((f"{t} success", lambda r, t=t: pct(r["per_template"][t]["success_rate"])))
        rows.append(
            (f"{t} strict", lambda r, t=t: pct(r["per_template"][t]["success_rate_strict"]))
        )
    for name, get in rows:
        cells = []
        for r in (a, b):
            try:
                cells.append(get(r))
            except (KeyError, TypeError):
                cells.append("n/a")
        lines.append(f"{name:34s}" + "".join(f"{c:>12s}" for c in cells))
    return "\n".join(lines)


def find_report(path: str | Path) -> Path:
    """A saved report: the file itself, or <dir>/eval/report.json, or <dir>/report.json."""
    path = Path(path)
    for p in (path, path / "eval" / "report.json", path / "report.json"):
        if p.is_file():
            return p
    raise ValueError(
        f"no report at {path} (looked for {path}/eval/report.json and {path}/report.json): "
        f"run `python eval.py --checkpoint {path}` first"
    )


def load_report(path: str | Path) -> dict:
    p = find_report(path)
    try:
        report = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p} is not valid JSON ({exc})") from None
    missing = [k for k in REPORT_KEYS if k not in report]
    if missing:
        raise ValueError(f"{p} is not an eval report (missing {', '.join(missing)})")
    return report
