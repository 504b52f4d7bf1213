"""The bricks released within 10 mm / 2 deg that end outside it after the gripper opens and
the brick settles: which bricks of the wall they are, and how they moved (twisted or slid in
place, tipped, fell, or thrown up), for the expert (default) or a trained policy.

    python benchmarks/diagnose/settle_failures.py [--checkpoint runs/x] [--unseen 200] [--out DIR]

Runs `eval.py`'s per-brick episodes (the evaluation env: physics wall contacts, settling), then
runs the failing (design, brick) cases again to read where each brick came to rest, and
prints two markdown tables: failures by position in the course, and one row per failure with
the settled pose relative to the target in the brick's own frame (x along its length). The
brick is symmetric under a half turn about its long axis, so roll is read modulo 180 deg.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np
from scipy.spatial.transform import Rotation

from bricklax import evaluation as ev
from bricklax.evaluation import mjx_runner
from bricklax.sim import cell

FELL_M = 0.01  # a settled brick this far below its target fell; this far above, it was thrown up


def relative_pose(target_pos, target_quat, pos, quat):
    """(offset (3,) in the target brick's frame [m], roll / pitch / yaw (3,) [deg]) of a
    settled pose against its target; quaternions wxyz; roll folded by the half-turn symmetry."""
    target = Rotation.from_quat(np.asarray(target_quat)[[1, 2, 3, 0]])
    rel = target.inv() * Rotation.from_quat(np.asarray(quat)[[1, 2, 3, 0]])
    if abs(rel.as_euler("xyz")[0]) > np.pi / 2:
        rel = rel * Rotation.from_euler("x", np.pi)
    offset = target.inv().apply(np.asarray(pos, np.float64) - np.asarray(target_pos))
    return offset, rel.as_euler("xyz", degrees=True)


def kind_of(offset, rpy) -> str:
    """fell (the centre more than FELL_M below its course height), thrown up (that much above
    it: the arm holds still while the brick settles, so a contact pushed it up), tipped (roll
    or pitch over 2 deg), or twisted / slid in place (yaw over 2 deg, or only in the plane)."""
    if offset[2] < -FELL_M:
        return "fell"
    if offset[2] > FELL_M:
        return "thrown up"
    if max(abs(rpy[0]), abs(rpy[1])) > 2.0:
        return "tipped"
    return "twisted in place" if abs(rpy[2]) > 2.0 else "slid in place"


def course_place(brick: int) -> str:
    i = brick % cell.BRICKS_PER_COURSE
    return "course end" if i in (0, cell.BRICKS_PER_COURSE - 1) else "inside"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="a trained policy (default: the expert)")
    p.add_argument("--unseen", type=int, default=200)
    p.add_argument("--worlds", type=int, default=256)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    policy = ev.load_policy(args.checkpoint) if args.checkpoint else ev.Policy("expert")
    source = "trained" if args.checkpoint else "expert"
    cfg = ev.EvalConfig(policy=source, n_designs=args.unseen, worlds=args.worlds, snapshots=0,
                        **(ev.split_of_policy(policy) if args.checkpoint else {}))
    design_list = ev.eval_designs(cfg)
    episodes, _, _ = mjx_runner.run_mjx(cfg, policy, design_list, log=lambda s: None)
    m = episodes.metrics
    released = m["strict_success"] > 0.5
    bad = np.flatnonzero(released & (m["settled_strict_success"] < 0.5))
    rows = []
    if len(bad):
        env, reset, run, branch, params = mjx_runner._mjx_setup(
            ev.EvalConfig(policy=source, worlds=len(bad)), policy, design_list)
        wall_pos, wall_quat, params5 = mjx_runner.wall_targets(design_list)
        d, b = episodes.design[bad], episodes.brick[bad]
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed), len(bad))
        states = reset(keys, params5[d], b, wall_pos[d], wall_quat[d])
        out = jax.device_get(run(branch, params, jax.random.PRNGKey(cfg.seed + 1), states))
        for j in range(len(bad)):
            offset, rpy = relative_pose(wall_pos[d[j], b[j]], wall_quat[d[j], b[j]],
                                        out.brick_pos[j], out.brick_quat[j])
            rows.append({"design": int(d[j]), "brick": int(b[j]), "place": course_place(b[j]),
                         "curvilinear": bool(params5[d[j], 3] > 0),
                         "offset_mm": (1000 * offset).round(1).tolist(),
                         "rpy_deg": rpy.round(1).tolist(), "kind": kind_of(offset, rpy),
                         "again": bool(out.metrics["settled_strict_success"][j] < 0.5)})
    n, n_rel = len(episodes.design), int(released.sum())
    lines = [f"### settling failures: {source}, {n} episodes, {n_rel} released strict, "
             f"{len(bad)} settled outside 10 mm / 2 deg ({100 * len(bad) / max(n_rel, 1):.2f}%)",
             "", "| place in the course | released strict | settled outside | share |",
             "|---|---:|---:|---:|"]
    places = np.array([course_place(k) for k in episodes.brick])
    for place in ("course end", "inside"):
        n_place = int((released & (places == place)).sum())
        n_bad = sum(r["place"] == place for r in rows)
        lines.append(f"| {place} | {n_place} | {n_bad} | {100 * n_bad / max(n_place, 1):.2f}% |")
    lines += ["", "| design | brick | wall | offset x / y / z [mm] | roll / pitch / yaw [deg] | "
              "what happened | again on a rerun |", "|---:|---:|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['design']} | {r['brick']} | "
                     f"{'curvilinear' if r['curvilinear'] else 'linear'} | "
                     f"{' / '.join(f'{v:.1f}' for v in r['offset_mm'])} | "
                     f"{' / '.join(f'{v:.1f}' for v in r['rpy_deg'])} | {r['kind']} | "
                     f"{'yes' if r['again'] else 'no'} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "settle_failures.md").write_text(text + "\n")
        (args.out / "settle_failures.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
