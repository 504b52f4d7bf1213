"""The wall-shift check: does a policy lay each brick to the wall as it stands, or to the
design's coordinates in its state?

    python benchmarks/diagnose/wall_shift.py [--checkpoint runs/x] [--unseen 20] [--shift 0.012]
        [--split val] [--out DIR]

The whole wall (every brick already laid and the setting-out marks) is moved by known amounts,
`--shift` times -1, -1/2, 0, 1/2 and 1, along world x and then along world y, with no other
wall error; the state still holds the design as drawn. Each (design, brick, shift) is one
episode of the evaluation env (physics wall contacts, settling); the brick's settled position
minus its design target, along the shift's axis, is regressed on the shift. A slope of 1 lays
to the wall as built (the privileged expert's), 0 to the drawing. Prints a markdown table and
writes wall_shift.json under --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bricklax import evaluation as ev
from bricklax.evaluation import mjx_runner
from bricklax.sim import designs
from bricklax.sim.env_config import AS_BUILT_UNCERTAINTY

FRACTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)


def shifted_env(cfg: ev.EvalConfig) -> ev.EvalConfig:
    """`cfg` (its uncertainty resolved) with the wall as built switched on and its own errors
    off: the set-out error is what each episode is given, and the laid bricks sit exactly on it."""
    u = cfg.env.uncertainty
    u = dataclasses.replace(u, wall_setout=u.wall_setout or AS_BUILT_UNCERTAINTY.wall_setout,
                            laid_error=0.0, laid_height=0.0, laid_error_deg=0.0)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, uncertainty=u))


def slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y on x, and its standard error."""
    x = x - x.mean()
    b = float(np.sum(x * (y - y.mean())) / np.sum(x * x))
    resid = y - y.mean() - b * x
    se = float(np.sqrt(np.sum(resid**2) / max(len(x) - 2, 1) / np.sum(x * x)))
    return b, se


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="a trained policy (default: the expert)")
    p.add_argument("--unseen", type=int, default=20, help="designs")
    p.add_argument("--episodes-per-design", type=int, default=3)
    p.add_argument("--shift", type=float, default=0.012, help="the largest shift, m")
    p.add_argument("--split", choices=("test", "val", "fresh"), default="val")
    p.add_argument("--worlds", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    if not 0.0 < args.shift <= 0.05:
        p.error(f"--shift {args.shift} is outside (0, 0.05] m")
    policy = ev.load_policy(args.checkpoint) if args.checkpoint else ev.Policy("expert")
    source = "trained" if args.checkpoint else "expert"
    cfg = ev.EvalConfig(policy=source, n_designs=args.unseen, worlds=args.worlds, snapshots=0,
                        split=args.split, episodes_per_design=args.episodes_per_design,
                        seed=args.seed, uncertainty="policy" if args.checkpoint else "as_built",
                        **(ev.split_of_policy(policy) if args.checkpoint else {}))
    design_list = ev.eval_designs(cfg)
    trained = (ev.uncertainty_of_policy(policy) if args.checkpoint else AS_BUILT_UNCERTAINTY)
    cfg = shifted_env(ev.resolve_engine(ev.resolve_uncertainty(cfg, trained)))
    env, _, run, branch, params = mjx_runner._mjx_setup(cfg, policy, design_list)
    reset = jax.jit(jax.vmap(lambda key, p5, k, so: env.reset_to(key, p5, k, None, so)))

    d_idx, b_idx = ev.episode_cases(len(design_list), cfg.episodes_per_design, cfg.seed)
    shifts = []
    for axis in (0, 1):
        for f in FRACTIONS:
            s = np.zeros(3, np.float32)
            s[axis] = f * args.shift
            shifts.append((axis, s))
    cases = [(d, b, a, s) for a, s in shifts for d, b in zip(d_idx, b_idx, strict=True)]
    params5 = np.stack([d.params for d in design_list]).astype(np.float32)
    plan = np.stack([designs.brick_targets(d)[0] for d in design_list])  # (D, 18, 3)
    rows = []
    for start in range(0, len(cases), cfg.worlds):
        part = cases[start:start + cfg.worlds]
        n = len(part)
        pad = cfg.worlds - n
        d = np.array([c[0] for c in part] + [part[0][0]] * pad)
        b = np.array([c[1] for c in part] + [part[0][1]] * pad, np.int32)
        so = np.stack([c[3] for c in part] + [part[0][3]] * pad)
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed + start), cfg.worlds)
        states = reset(keys, jnp.asarray(params5[d]), jnp.asarray(b), jnp.asarray(so))
        out = jax.device_get(run(branch, params, jax.random.PRNGKey(cfg.seed + 1), states))
        for j in range(n):
            axis, s = part[j][2], part[j][3]
            moved = float(out.brick_pos[j][axis] - plan[d[j], b[j], axis])
            rows.append({"axis": "xy"[axis], "shift_m": float(s[axis]), "moved_m": moved,
                         "success": float(out.metrics["success"][j]),
                         "settled_strict": float(out.metrics["settled_strict_success"][j])})
    lines = [f"### wall shift: {source} {args.checkpoint or ''}, {len(design_list)} "
             f"{args.split} designs x {cfg.episodes_per_design} bricks x "
             f"{len(FRACTIONS)} shifts per axis (largest {1000 * args.shift:.0f} mm)", "",
             "| axis | slope (SE) | settled strict at 0 | at the largest shifts | episodes |",
             "|---|---:|---:|---:|---:|"]
    summary = {}
    for axis in "xy":
        r = [x for x in rows if x["axis"] == axis and x["success"] > 0]
        x = np.array([v["shift_m"] for v in r])
        y = np.array([v["moved_m"] for v in r])
        b_, se = slope(x, y) if len(r) > 2 else (float("nan"), float("nan"))
        at0 = [v["settled_strict"] for v in rows if v["axis"] == axis and v["shift_m"] == 0.0]
        far = [v["settled_strict"] for v in rows
               if v["axis"] == axis and abs(v["shift_m"]) >= args.shift - 1e-9]
        summary[axis] = {"slope": b_, "slope_se": se, "settled_strict_at_0": float(np.mean(at0)),
                         "settled_strict_at_max": float(np.mean(far)), "episodes": len(r)}
        lines.append(f"| {axis} | {b_:.3f} ({se:.3f}) | {100 * np.mean(at0):.1f}% | "
                     f"{100 * np.mean(far):.1f}% | {len(r)} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "wall_shift.md").write_text(text + "\n")
        (args.out / "wall_shift.json").write_text(
            json.dumps({"summary": summary, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
