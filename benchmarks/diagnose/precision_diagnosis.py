"""Where a learned policy's placement error comes from: the error's vertical and horizontal
parts, when and how high the student comes to rest, and its fit to the expert's labels by phase.

    python benchmarks/diagnose/precision_diagnosis.py --checkpoint runs/default --unseen 50 \
        --episodes-per-design 6 [--success paper|strict] [--driver student|expert] [--out DIR]

One episode per (design, brick) of the unseen split in the evaluation env (full physics, no
settling: the pose is read at the step the episode ends). Every step the batched expert labels
the state the driver visits, so the label fit is measured on the student's own states (DAgger's
distribution) or, with `--driver expert`, on the expert's (behaviour cloning's). Phases, by the
expert's own rule and the brick's height above its target:
transfer (approach, more than 5 cm off horizontally), alignment (approach, within 5 cm),
descent (descend, more than 5 mm above), at target (descend, within 5 mm).
Prints markdown tables and writes them with the raw numbers to `--out` (diagnosis.json/.md).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bricklax import evaluation as ev
from bricklax.evaluation import episodes, mjx_runner
from bricklax.expert import APPROACH, DESCEND, BatchedExpert
from bricklax.learn import networks
from bricklax.sim import designs
from bricklax.sim import env as E
from bricklax.sim.batch import step_batch
from bricklax.sim.env_config import SUCCESS_RULES, EnvConfig

PHASES = ("transfer", "alignment", "descent", "at target")
NEAR_HORIZONTAL_M = 0.05
NEAR_HEIGHT_M = 0.005


def make_runner(env: E.BrickEnv, expert: BatchedExpert, n_steps: int, driver: str,
                module: networks.PolicyNetwork | None = None):
    """Jitted (params, states) -> per-step and per-episode records over `n_steps` steps of
    the network `module` (default `networks.policy_module()`)."""
    module = module or networks.policy_module()

    def brick_terms(states):
        pos, _ = jax.vmap(env.held_brick_pose)(states.pipeline_state)
        lin, _ = jax.vmap(env.held_brick_velocity)(states.pipeline_state)
        off = pos - states.info["target_pos"]
        return jnp.linalg.norm(off[:, :2], axis=-1), off[:, 2], jnp.linalg.norm(lin, axis=-1)

    @jax.jit
    def run(params, states):
        n = states.done.shape[0]

        def body(carry, _):
            states, done, end = carry
            plan = expert.plan(states)
            obs_state = states.obs["state"]
            student = networks.apply_policy(params, states.obs, module, unit=True)
            label = networks.action_to_unit(obs_state, jnp.clip(plan.action, -1.0, 1.0))
            action = (networks.unit_to_action(obs_state, student) if driver == "student"
                      else plan.action)
            horiz, height, _ = brick_terms(states)
            new = step_batch(env, states, action)
            n_horiz, n_height, n_speed = brick_terms(new)
            ended = (new.done > 0) & ~done
            m = new.metrics
            end = jax.tree.map(
                lambda old, val: jnp.where(ended, val, old), end,
                {"step": m["episode_steps"], "success": m["success"],
                 "strict": m["strict_success"], "collision": m["collision"],
                 "timeout": m["timeout"], "horizontal": n_horiz, "vertical": n_height,
                 "speed": n_speed},
            )
            record = {
                "alive": ~done, "phase": plan.phase, "horizontal": horiz, "height": height,
                "speed_after": n_speed, "height_after": n_height, "horizontal_after": n_horiz,
                "fit": jnp.linalg.norm(student - label, axis=-1),
                "fit_max": jnp.max(jnp.abs(student - label), axis=-1),
                "label_norm": jnp.linalg.norm(label, axis=-1),
            }
            keep = lambda new_s, old_s: jnp.where(  # noqa: E731
                done.reshape(done.shape + (1,) * (new_s.ndim - 1)), old_s, new_s)
            states = jax.tree.map(keep, new, states)
            return (states, done | (new.done > 0), end), record

        zero = jnp.zeros((n,), jnp.float32)
        end0 = {k: zero for k in ("step", "success", "strict", "collision", "timeout",
                                  "horizontal", "vertical", "speed")}
        (_, done, end), steps = jax.lax.scan(
            body, (states, jnp.zeros((n,), bool), end0), None, length=n_steps)
        return done, end, steps

    return run


def phase_of(steps) -> np.ndarray:
    """(T, n) phase index into PHASES."""
    approach = steps["phase"] == APPROACH
    near = steps["horizontal"] <= NEAR_HORIZONTAL_M
    low = steps["height"] <= NEAR_HEIGHT_M
    return np.where(approach, np.where(near, 1, 0),
                    np.where(steps["phase"] == DESCEND, np.where(low, 3, 2), 0))


def first_rest(steps, rest_speed: float):
    """(n,) first step after which the brick is at rest (index, -1 if never) and its height."""
    rest = (steps["speed_after"] < rest_speed) & steps["alive"]
    any_rest = rest.any(axis=0)
    idx = np.where(any_rest, rest.argmax(axis=0), -1)
    cols = np.arange(rest.shape[1])
    height = np.where(any_rest, steps["height_after"][np.maximum(idx, 0), cols], np.nan)
    horiz = np.where(any_rest, steps["horizontal_after"][np.maximum(idx, 0), cols], np.nan)
    return idx, height, horiz


def _q(x, q):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else float("nan")


def summarize(end, steps, rest_speed: float) -> dict:
    success = end["success"] > 0
    out = {"n_episodes": int(len(success)), "success_rate": float(success.mean()),
           "strict_rate": float((end["strict"] > 0).mean()),
           "collision_rate": float((end["collision"] > 0).mean()),
           "timeout_rate": float((end["timeout"] > 0).mean())}
    groups = {"all": np.ones_like(success), "successes": success}
    out["at_end"] = {}
    for name, g in groups.items():
        vert, hor = np.abs(end["vertical"][g]), end["horizontal"][g]
        out["at_end"][name] = {
            "n": int(g.sum()),
            "vertical_mm": [1e3 * _q(vert, 50), 1e3 * _q(vert, 90)],
            "horizontal_mm": [1e3 * _q(hor, 50), 1e3 * _q(hor, 90)],
            "above_10mm": float(np.mean(end["vertical"][g] > 0.010)) if g.any() else None,
            "above_50mm": float(np.mean(end["vertical"][g] > 0.050)) if g.any() else None,
            "end_step": [_q(end["step"][g], 50), _q(end["step"][g], 90)],
        }
    idx, height, horiz = first_rest(steps, rest_speed)
    out["first_rest"] = {
        "share_ever_at_rest": float(np.mean(idx >= 0)),
        "step": [_q(idx[idx >= 0] + 1, 50), _q(idx[idx >= 0] + 1, 90)],
        "height_mm": [1e3 * _q(height, 50), 1e3 * _q(height, 90)],
        "horizontal_mm": [1e3 * _q(horiz, 50), 1e3 * _q(horiz, 90)],
        "share_above_50mm": float(np.nanmean(height > 0.05)) if (idx >= 0).any() else None,
    }
    phase = phase_of(steps)
    alive = steps["alive"]
    out["fit"] = {}
    for k, name in enumerate(PHASES):
        sel = alive & (phase == k)
        out["fit"][name] = {
            "states": int(sel.sum()),
            "fit_l2_median": _q(steps["fit"][sel], 50),
            "fit_l2_p90": _q(steps["fit"][sel], 90),
            "fit_max_joint_median": _q(steps["fit_max"][sel], 50),
            "label_l2_median": _q(steps["label_norm"][sel], 50),
        }
    return out


def markdown(d: dict, title: str) -> str:
    lines = [f"### {title}", "",
             f"{d['n_episodes']} episodes: success {100 * d['success_rate']:.1f}%, strict "
             f"{100 * d['strict_rate']:.1f}%, collisions {100 * d['collision_rate']:.1f}%, "
             f"time-outs {100 * d['timeout_rate']:.1f}%", "",
             "| at the episode's end | n | vertical median / p90 [mm] | horizontal median / p90 "
             "[mm] | > 10 mm high | > 50 mm high | end step median / p90 |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, g in d["at_end"].items():
        pct = lambda x: "n/a" if x is None else f"{100 * x:.1f}%"  # noqa: E731
        lines.append(
            f"| {name} | {g['n']} | {g['vertical_mm'][0]:.1f} / {g['vertical_mm'][1]:.1f} | "
            f"{g['horizontal_mm'][0]:.1f} / {g['horizontal_mm'][1]:.1f} | "
            f"{pct(g['above_10mm'])} | {pct(g['above_50mm'])} | "
            f"{g['end_step'][0]:.0f} / {g['end_step'][1]:.0f} |")
    r = d["first_rest"]
    lines += ["", "| first rest (brick below the rest speed) | value |", "|---|---:|",
              f"| episodes ever at rest | {100 * r['share_ever_at_rest']:.1f}% |",
              f"| step, median / p90 | {r['step'][0]:.0f} / {r['step'][1]:.0f} |",
              f"| height above target, median / p90 [mm] | {r['height_mm'][0]:.1f} / "
              f"{r['height_mm'][1]:.1f} |",
              f"| horizontal error then, median / p90 [mm] | {r['horizontal_mm'][0]:.1f} / "
              f"{r['horizontal_mm'][1]:.1f} |",
              "| share more than 50 mm above | "
              + ("n/a" if r["share_above_50mm"] is None else f"{100 * r['share_above_50mm']:.1f}%")
              + " |",
              "", "| phase | states | fit L2 median / p90 | worst joint median | label L2 median |",
              "|---|---:|---:|---:|---:|"]
    for name, f in d["fit"].items():
        lines.append(f"| {name} | {f['states']} | {f['fit_l2_median']:.4f} / "
                     f"{f['fit_l2_p90']:.4f} | {f['fit_max_joint_median']:.4f} | "
                     f"{f['label_l2_median']:.4f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, default=ev.DEFAULT_RUN_DIR)
    p.add_argument("--unseen", type=int, default=50)
    p.add_argument("--episodes-per-design", type=int, default=6)
    p.add_argument("--worlds", type=int, default=1024)
    p.add_argument("--success", choices=tuple(SUCCESS_RULES), default="paper")
    p.add_argument("--driver", choices=("student", "expert"), default="student")
    p.add_argument("--max-steps", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)

    policy = ev.load_policy(args.checkpoint)
    design_list = list(designs.unseen_split(args.unseen, seed=0).designs)
    d_idx, b_idx = ev.episode_cases(len(design_list), args.episodes_per_design, args.seed)
    size = policy.image_size
    env = E.BrickEnv(design_list, EnvConfig(
        image_height=size, image_width=size, max_steps=args.max_steps, auto_reset=False,
        success=args.success))
    expert = BatchedExpert(env)
    reset = mjx_runner.make_reset(env)
    run = make_runner(env, expert, args.max_steps, args.driver, policy.module())
    wall_pos, wall_quat, params5 = mjx_runner.wall_targets(design_list)

    t0 = time.perf_counter()
    chunk = min(args.worlds, len(d_idx))
    ends, steps_all = [], []
    for c in range(0, len(d_idx), chunk):
        ids = np.arange(c, min(c + chunk, len(d_idx)))
        d, b = episodes.pad(d_idx[ids], chunk), episodes.pad(b_idx[ids], chunk)
        key = jax.random.fold_in(jax.random.PRNGKey(args.seed), c)
        states = reset(jax.random.split(key, chunk), params5[d], b, wall_pos[d], wall_quat[d])
        _, end, steps = jax.device_get(run(policy.params, states))
        ends.append({k: np.asarray(v)[: len(ids)] for k, v in end.items()})
        steps_all.append({k: np.asarray(v)[:, : len(ids)] for k, v in steps.items()})
        print(f"[diagnosis] {ids[-1] + 1}/{len(d_idx)} episodes, "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    end = {k: np.concatenate([e[k] for e in ends]) for k in ends[0]}
    steps = {k: np.concatenate([s[k] for s in steps_all], axis=1) for k in steps_all[0]}
    summary = summarize(end, steps, env.config.rest_speed)
    title = (f"{policy.checkpoint}, {args.driver} driving, success rule {args.success}, "
             f"{jax.devices()[0].device_kind}")
    text = markdown(summary, title)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "diagnosis.json").write_text(json.dumps(
            {"title": title, "args": {k: str(v) for k, v in vars(args).items()}, **summary},
            indent=1))
        (args.out / "diagnosis.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
