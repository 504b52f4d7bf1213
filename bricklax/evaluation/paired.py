"""Paired comparisons of two evaluations on the same episodes.

A report keeps its per-episode outcomes beside it, `<stem>_episodes.npz`: each episode's key
(`KEY_FIELDS`: the design's index, template and parameters, the brick, the reset key its grasp
offset, camera jitter and wall are drawn from) and its outcomes (`OUTCOME_FIELDS`); the report
names the file (`"episodes_file"`) and sums up what drew the episodes (`"episode_key"`). Two
evaluations on the same keys (the same split, seed, designs and uncertainty) are then compared
episode by episode: the difference d = b - a of two rates has the paired standard error
std(d, ddof=1) / sqrt(n), far below the unpaired sqrt(se_a^2 + se_b^2) when the two policies
fail mostly on the same episodes (a fine-tuned policy against its parent).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from bricklax.evaluation.cases import episode_cases, episode_keys, wall_reset_keys
from bricklax.evaluation.config import EvalConfig
from bricklax.evaluation.episodes import Episodes
from bricklax.evaluation.report import find_report
from bricklax.sim import cell

KEY_FIELDS = ("design", "brick", "template", "design_params", "reset_key")


# settled_*: mjx only (PyBullet does not release and settle); errors in m and deg
OUTCOME_FIELDS = ("success", "strict_success", "settled_success", "settled_strict_success",
                  "position_error", "angle_error_deg")


# the rates paired by `pair_reports`: (name, outcome field)
PAIRED_RATES = (("success", "success"), ("strict", "strict_success"),
                ("settled strict", "settled_strict_success"))


def episodes_path(report_path: str | Path) -> Path:
    """Where a report's per-episode outcomes go: <stem>_episodes.npz beside it."""
    report_path = Path(report_path)
    return report_path.parent / f"{report_path.stem}_episodes.npz"


def episode_key(cfg: EvalConfig, design_list) -> dict:
    """What drew an evaluation's episodes, JSON-ready: two evaluations pair only where these
    match. `uncertainty` holds the ranges the episodes ran under (--offset-scale multiplied in:
    the config is resolved before the evaluation); whole walls draw their keys per chunk, so
    there `worlds` counts too."""
    key = {
        "split": cfg.split,
        "split_seed": cfg.split_seed,
        "seed": cfg.seed,
        "n_designs": len(design_list),
        "episodes_per_design": cell.N_WALL_BRICKS if cfg.full_wall else cfg.episodes_per_design,
        "full_wall": cfg.full_wall,
        "uncertainty": dataclasses.asdict(cfg.env.uncertainty),
    }
    if cfg.full_wall:
        key["worlds"] = min(cfg.worlds, len(design_list))
    return key


def episode_table(cfg: EvalConfig, design_list, ep: Episodes) -> dict[str, np.ndarray]:
    """Each episode's key and outcomes (`KEY_FIELDS`, `OUTCOME_FIELDS`; no settled fields off
    the mjx backend), in the order of `ep`. The reset key is the one the runner drew the episode
    from: `episode_keys` of its place among the (design, brick) cases, or a whole wall's."""
    design = np.asarray(ep.design, np.int64)
    brick = np.asarray(ep.brick, np.int64)
    n_b = cell.N_WALL_BRICKS
    if cfg.full_wall:
        chunk = min(cfg.worlds, len(design_list))
        keys = wall_reset_keys(cfg.seed, len(design_list), chunk)
        reset_key = keys[design // chunk, brick, design % chunk]
    else:
        d, b = episode_cases(len(design_list), cfg.episodes_per_design, cfg.seed)
        case = np.searchsorted(d * n_b + b, design * n_b + brick)  # cases are sorted, unique
        reset_key = episode_keys(cfg.seed, len(d))[case]
    table = {
        "design": design.astype(np.int32),
        "brick": brick.astype(np.int32),
        "template": np.array([design_list[i].template for i in design], dtype=str),
        "design_params": np.array([design_list[i].params for i in design],
                                  np.float64).reshape(len(design), -1),
        "reset_key": np.asarray(reset_key, np.uint32).reshape(len(design), 2),
    }
    settled = cfg.backend == "mjx"
    for f in OUTCOME_FIELDS:
        if settled or not f.startswith("settled_"):
            table[f] = np.asarray(ep.metrics[f], np.float64)
    return table


def write_episodes(path: str | Path, table: dict[str, np.ndarray]) -> Path:
    path = Path(path)
    np.savez_compressed(path, **table)
    return path


def load_episodes(path: str | Path) -> dict[str, np.ndarray]:
    """A per-episode file as {field: array}; ValueError naming the file if it is unreadable or
    lacks a key field or an outcome other than the settled ones."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            table = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path} is not a per-episode file ({exc})") from None
    needed = KEY_FIELDS + tuple(f for f in OUTCOME_FIELDS if not f.startswith("settled_"))
    missing = [k for k in needed if k not in table]
    if missing:
        raise ValueError(f"{path} is not a per-episode file (missing {', '.join(missing)})")
    return table


def paired_difference(a, b) -> dict:
    """b - a over the same episodes: {"mean", "se" (paired: std(d, ddof=1) / sqrt(n)),
    "unpaired_se" (sqrt(var(a) / n + var(b) / n), what two independent samples would give),
    "n", "flipped_to_fail" (a ok, b not), "flipped_to_ok" (b ok, a not)}, "ok" meaning > 0 (an
    outcome flag). Episodes where either is NaN are left out; None where n is too small."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired outcomes need two arrays over the same episodes (got shapes "
                         f"{a.shape} and {b.shape})")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    n = len(a)
    d = b - a
    return {
        "mean": float(d.mean()) if n else None,
        "se": float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else None,
        "unpaired_se": (float(math.sqrt((a.var(ddof=1) + b.var(ddof=1)) / n))
                        if n > 1 else None),
        "n": n,
        "flipped_to_fail": int(np.sum((a > 0) & ~(b > 0))),
        "flipped_to_ok": int(np.sum((b > 0) & ~(a > 0))),
    }


def _median(x: np.ndarray):
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else None


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """'seed 3 vs 4' for each entry of two episode_key dicts that differs (nested: dotted)."""
    out = []
    for k in sorted(set(a) | set(b), key=lambda k: (k not in a, k)):
        va, vb = a.get(k, "none"), b.get(k, "none")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k} {va} vs {vb}")
    return out


def _key_mismatch(ta: dict, tb: dict) -> str | None:
    """What makes two per-episode tables' keys differ, or None where they are the same."""
    na, nb = len(ta["design"]), len(tb["design"])
    if na != nb:
        return f"{na} vs {nb} episodes"
    what = {"design": "design indices", "template": "designs", "design_params": "designs",
            "brick": "bricks", "reset_key": "reset keys"}
    for field in KEY_FIELDS:
        x, y = ta[field], tb[field]
        if x.shape != y.shape:
            return f"the {what[field]} differ (shapes {x.shape} vs {y.shape})"
        diff = (x != y).reshape(na, -1).any(axis=1)
        if diff.any():
            return (f"the {what[field]} differ at {int(diff.sum())} of {na} episodes (first: "
                    f"episode {int(np.argmax(diff))})")
    return None


def _load(path: str | Path, name: str) -> tuple[dict, dict]:
    """(report, per-episode table) of a saved report; ValueError when it has no table."""
    report_path = find_report(path)
    try:
        report = json.loads(report_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{report_path} is not valid JSON ({exc})") from None
    if report.get("partial"):
        raise ValueError(f"{name} ({report_path}) is a partial report: re-run eval.py to pair")
    if not report.get("episodes_file"):
        raise ValueError(f"{name} ({report_path}) has no per-episode outcomes: re-run eval.py "
                         "to pair")
    sidecar = report_path.parent / report["episodes_file"]
    if not sidecar.is_file():
        raise ValueError(f"{name}'s per-episode file {sidecar} is missing: re-run eval.py to pair")
    return report, load_episodes(sidecar)


def pair_reports(report_a: str | Path, report_b: str | Path) -> dict:
    """Two saved reports (files or run dirs) compared episode by episode, B - A:
    {"n", "rates": {name: paired_difference} for success, strict and (both settled) settled
    strict, "medians": {"position_error_m" | "angle_error_deg": {"a", "b", "diff"}} (the
    medians of each, not paired)}. Raises ValueError naming what differs where the two are not
    on the same episodes (split, seed, designs, bricks, uncertainty), or where one kept none."""
    (ra, ta), (rb, tb) = _load(report_a, "A"), _load(report_b, "B")
    differs = _differences(ra.get("episode_key") or {}, rb.get("episode_key") or {})
    mismatch = ", ".join(differs) if differs else _key_mismatch(ta, tb)
    if mismatch:
        raise ValueError(f"A and B are not on the same episodes: {mismatch}")
    rates = {name: paired_difference(ta[f], tb[f])
             for name, f in PAIRED_RATES if f in ta and f in tb}
    medians = {}
    for key, f in (("position_error_m", "position_error"), ("angle_error_deg", "angle_error_deg")):
        ma, mb = _median(ta[f]), _median(tb[f])
        medians[key] = {"a": ma, "b": mb,
                        "diff": None if ma is None or mb is None else mb - ma}
    return {"n": int(len(ta["design"])), "rates": rates, "medians": medians}


def _rate_line(name: str, p: dict) -> str:
    if p["mean"] is None or p["se"] is None:
        return f"  {name:16s}n/a ({p['n']} episodes)"
    points, se = 100 * p["mean"], 100 * p["se"]
    if p["se"] == 0:
        spread = "SE 0: no episode flipped" if p["mean"] == 0 else "SE 0"
    else:
        spread = (f"SE {se:.2f}, {p['mean'] / p['se']:+.1f} SE; unpaired SE "
                  f"{100 * p['unpaired_se']:.2f}")
    return (f"  {name:16s}{points:+.2f} points ({spread}), flipped {p['flipped_to_fail']} -> "
            f"fail, {p['flipped_to_ok']} -> ok")


def format_paired(paired: dict) -> str:
    """The block under --compare's table: each rate's paired difference, then the medians."""
    lines = [f"paired, B - A over {paired['n']} episodes (the same keys):"]
    lines += [_rate_line(name, p) for name, p in paired["rates"].items()]
    for label, key, scale, unit in (("median position", "position_error_m", 1e3, "mm"),
                                    ("median angle", "angle_error_deg", 1.0, "deg")):
        m = paired["medians"][key]
        if m["diff"] is None:
            lines.append(f"  {label:16s}n/a")
            continue
        lines.append(f"  {label:16s}{scale * m['diff']:+.2f} {unit} (A {scale * m['a']:.2f}, "
                     f"B {scale * m['b']:.2f}; medians of each, not paired)")
    return "\n".join(lines)


def paired_block(report_a: str | Path, report_b: str | Path) -> str:
    """`format_paired` of two saved reports, or one line saying why they cannot be paired."""
    try:
        return format_paired(pair_reports(report_a, report_b))
    except ValueError as exc:
        return f"not paired: {str(exc).strip().splitlines()[0]}"
