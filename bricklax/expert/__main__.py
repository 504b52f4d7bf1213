"""CLI of the expert.

python -m bricklax.expert measure --worlds 32      success on training and unseen designs
python -m bricklax.expert agree --cases 500                      JAX vs mink joint goals
python -m bricklax.expert demo --designs walls.json --out runs/demo.gif     a whole wall, on video
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from bricklax.expert import pick
from bricklax.expert.core import BatchedExpert, ExpertConfig
from bricklax.sim import cell, designs, video
from bricklax.sim import env as envlib
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import EnvConfig


def measure(
    env: envlib.BrickEnv, params, bricks, seed: int = 0, expert_config: ExpertConfig | None = None
):
    """One expert episode per world, world k placing brick bricks[k] of design params[k];
    returns the per-world episode metrics (list of dicts, world order) and the wall time."""
    expert = BatchedExpert(env, expert_config or ExpertConfig())
    step = jax.jit(lambda s, a: step_batch(env, s, a))
    n = len(bricks)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    states = jax.jit(jax.vmap(env.reset_to))(
        keys, jnp.asarray(params, jnp.float32), jnp.asarray(bricks, jnp.int32)
    )
    episodes: list[dict | None] = [None] * n
    start = time.time()
    for _ in range(env.config.max_steps + env.config.settle_steps + 1):
        states = step(states, expert(states))
        done = np.asarray(states.done) > 0
        metrics = {k: np.asarray(v) for k, v in states.metrics.items()}
        for j in np.where(done)[0]:
            if episodes[j] is None:
                episodes[j] = {k: float(v[j]) for k, v in metrics.items()}
        if all(e is not None for e in episodes):
            break
    return episodes, time.time() - start


def episode_cases(pool, n: int, seed: int = 0):
    """n (design params, brick index) pairs: designs cycled through the pool, bricks random."""
    rng = np.random.default_rng(seed)
    params = np.stack([pool[k % len(pool)].params for k in range(n)])
    return params, rng.integers(0, 18, n)


def summarize(episodes) -> str:
    n = len(episodes)
    get = lambda k: np.array([e[k] for e in episodes])  # noqa: E731
    pos = 1e3 * get("position_error")
    return (
        f"{n} episodes: success {get('success').sum():.0f}/{n}, strict "
        f"{get('strict_success').sum():.0f}/{n}, collision {get('collision').sum():.0f}, "
        f"timeout {get('timeout').sum():.0f}; position error mean "
        f"{pos.mean():.2f} mm (max {pos.max():.2f}),"
        f" angle error max {get('angle_error_deg').max():.2f} deg; steps mean "
        f"{get('episode_steps').mean():.1f} (max {get('episode_steps').max():.0f})"
    )


def agreement(n_cases: int, seed: int = 0):
    """|q_goal difference| (rad) between the JAX and mink experts on n random cases
    (`mink.agreement_states`), and mink's time per state."""
    from bricklax.expert.mink import MinkExpert, agreement_states

    pool = designs.training_pool(8, seed=seed).designs
    env = envlib.BrickEnv(pool, EnvConfig(image_height=16, image_width=16, render=False))
    expert, reference = BatchedExpert(env), MinkExpert(env)
    base = jax.jit(lambda key: reset_batch(env, key, 1))(jax.random.PRNGKey(seed))
    states = agreement_states(env, base, pool, n_cases, seed)
    plan = expert.plan(states)
    diffs, t_ref = [], 0.0
    for k in range(n_cases):
        one = jax.tree.map(lambda x, k=k: np.asarray(x[k]), states)
        t0 = time.time()
        ref = reference.plan(one.pipeline_state, one.info)
        t_ref += time.time() - t0
        diffs.append(np.max(np.abs(np.asarray(plan.q_goal[k]) - ref.q_goal)))
    return np.array(diffs), t_ref / n_cases


@dataclasses.dataclass
class BrickReport:
    """One brick of a demo: the pick's hand-over error and the placement's episode metrics."""

    index: int
    pick_steps: int
    pick_error_mm: float  # friction-held brick after the pick vs the env's welded start pose
    place_steps: int
    success: bool
    strict_success: bool
    settled_success: bool  # still within the paper's tolerance after release and settling
    collision: bool
    timeout: bool
    position_error_mm: float  # at the success step (or the end)
    angle_error_deg: float
    settled_position_error_mm: float  # after release and settling
    settled_angle_error_deg: float


def demo(
    design: designs.Design,
    out: str | Path,
    n_bricks: int = 2,
    view: str = "oblique",
    size: int = 120,
    every: int = 2,
    settle_steps: int = 10,
    max_steps: int = 60,
    seed: int = 0,
    log=print,
) -> tuple[list[BrickReport], Path]:
    """Video of the expert building `n_bricks` of `design`: for each brick k the scripted pick
    (MuJoCo C, friction grasp, weld off), then the expert's placement in the env (one world,
    no auto-reset, settling on) on the wall of the poses where bricks 0..k-1 settled.
    Frames every `every` control steps; returns the per-brick reports and the video path."""
    if not 1 <= n_bricks <= cell.N_WALL_BRICKS:
        raise ValueError(f"n_bricks = {n_bricks} is outside [1, {cell.N_WALL_BRICKS}]")
    if every < 1:
        raise ValueError(f"every = {every} must be >= 1")
    config = EnvConfig(
        image_height=16,
        image_width=16,
        render=False,
        auto_reset=False,
        settle_steps=settle_steps,
        max_steps=max_steps,
    )
    env = envlib.BrickEnv([design], config)
    expert = BatchedExpert(env)
    step = jax.jit(lambda s, a: step_batch(env, s, a))
    reset = jax.jit(
        lambda key, k, wall: jax.vmap(env.reset_to, in_axes=(0, None, None, None))(
            key[None], jnp.asarray(design.params, jnp.float32), k, wall
        )
    )
    cam = video.get_view(view, size)
    scene = video.video_scene(env.mj_model)
    pick_m = pick.pick_model(env.mj_model)
    pick_config = pick.PickConfig(control_dt=env.control_dt)

    wall_pos, wall_quat = (np.asarray(a, np.float32) for a in designs.brick_targets(design))
    q_start = cell.Q_HOME
    frames, reports = [], []
    key = jax.random.PRNGKey(seed)
    t_start = time.time()
    for k in range(n_bricks):
        t0 = time.time()
        traj = pick.scripted_pick(q_start, pick_config, env.mj_model)
        roll = pick.simulate_pick(traj, pick_m, (wall_pos, wall_quat), k, record_geoms=True)
        sel = slice(every - 1, None, every)
        frames.extend(
            np.asarray(video.frames_batch(scene, roll.geom_xpos[sel], roll.geom_xmat[sel], cam))
        )

        key, sub = jax.random.split(key)
        states = reset(sub, jnp.asarray(k), (jnp.asarray(wall_pos), jnp.asarray(wall_quat)))
        start_pos, _ = env.held_brick_pose(jax.tree.map(lambda x: x[0], states.pipeline_state))
        pick_err = float(np.linalg.norm(roll.brick_pos[-1] - np.asarray(start_pos)))
        metrics, t = None, 0
        while metrics is None and t < max_steps + settle_steps + 1:
            states = step(states, expert(states))
            t += 1
            data = states.pipeline_state
            if t % every == 0:
                frames.append(
                    np.asarray(video.frame(scene, data.geom_xpos[0], data.geom_xmat[0], cam))
                )
            if float(states.done[0]) > 0:
                metrics = {n: float(v[0]) for n, v in states.metrics.items()}
        data = jax.tree.map(lambda x: x[0], states.pipeline_state)
        pos, quat = env.held_brick_pose(data)
        wall_pos[k], wall_quat[k] = np.asarray(pos), np.asarray(quat)  # where it settled
        q_start = np.asarray(data.qpos[env.ids.arm_qpos], float)
        finished = metrics is not None
        m = metrics if finished else {n: float("nan") for n in states.metrics}
        report = BrickReport(
            index=k,
            pick_steps=traj.steps,
            pick_error_mm=1e3 * pick_err,
            place_steps=t,
            success=m["success"] > 0,
            strict_success=m["strict_success"] > 0,
            settled_success=m["settled_success"] > 0,
            collision=m["collision"] > 0,
            timeout=m["timeout"] > 0 or not finished,
            position_error_mm=1e3 * m["position_error"],
            angle_error_deg=m["angle_error_deg"],
            settled_position_error_mm=1e3 * m["settled_position_error"],
            settled_angle_error_deg=m["settled_angle_error_deg"],
        )
        reports.append(report)
        moved_off = report.success and not report.settled_success
        log(
            f"brick {k:2d}: pick {traj.steps} steps (hand-over {report.pick_error_mm:.2f} mm), "
            f"place {t} steps: {'success' if report.success else 'FAILED'}"
            f"{' (strict)' if report.strict_success else ''}"
            f"{' but moved off after release' if moved_off else ''}"
            f"{' collision' if report.collision else ''}{' timeout' if report.timeout else ''}"
            f"; error {report.position_error_mm:.2f} mm {report.angle_error_deg:.2f} deg, settled"
            f" {report.settled_position_error_mm:.2f} mm {report.settled_angle_error_deg:.2f} deg"
            f" ({time.time() - t0:.0f} s)"
        )
    path = video.write_video(frames, out, fps=1.0 / (env.control_dt * every))
    log(
        f"{len(frames)} frames ({cam.height} x {cam.width}, {view} view) -> {path}; "
        f"{sum(r.success for r in reports)}/{n_bricks} placed "
        f"({sum(r.settled_success for r in reports)} still in tolerance after settling), "
        f"{time.time() - t_start:.0f} s"
    )
    return reports, path


def _enable_compile_cache() -> None:
    """The tests' persistent compile cache, so a second demo skips most of the compile."""
    default = Path.home() / ".cache" / "bricklax" / "jax"
    jax.config.update(
        "jax_compilation_cache_dir", os.environ.get("BRICKLAX_JAX_CACHE", str(default))
    )
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bricklax.expert")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("measure", help="expert success in the batched env")
    p.add_argument("--worlds", type=int, default=32, help="per split, one episode each")
    p.add_argument("--max-steps", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    a = sub.add_parser("agree", help="JAX vs mink agreement")
    a.add_argument("--cases", type=int, default=500)
    d = sub.add_parser("demo", help="video of the expert building a wall, scripted picks included")
    d.add_argument(
        "--designs",
        required=True,
        help="designs JSON (python -m bricklax.sim.designs sample --out FILE)",
    )
    d.add_argument("--design-index", type=int, default=0)
    d.add_argument(
        "--out",
        default="runs/demo.gif",
        help=".gif, .png (contact sheet), .mp4 (needs imageio-ffmpeg) or a folder",
    )
    d.add_argument("--view", default="oblique", choices=sorted(video.VIEWS))
    d.add_argument("--size", type=int, default=120, help="frame height in pixels")
    d.add_argument("--bricks", type=int, default=3, help="bricks to build (18: the whole wall)")
    d.add_argument("--every", type=int, default=2, help="a frame every N control steps")
    d.add_argument("--settle-steps", type=int, default=10)
    d.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "demo":
        walls = designs.load_designs(args.designs)
        if not 0 <= args.design_index < len(walls):
            parser.error(
                f"--design-index {args.design_index}: {args.designs} holds {len(walls)} designs"
            )
        if not 1 <= args.bricks <= cell.N_WALL_BRICKS:
            parser.error(f"--bricks {args.bricks}: a wall has 1 to {cell.N_WALL_BRICKS} bricks")
        if args.every < 1 or args.size < 8:
            parser.error("--every must be >= 1 and --size >= 8")
        if Path(args.out).suffix.lower() == ".mp4" and not video.mp4_available():
            parser.error(
                "--out .mp4 needs imageio and imageio-ffmpeg (not installed); "
                "use .gif, .png or a folder"
            )
        _enable_compile_cache()
        demo(
            walls[args.design_index],
            args.out,
            args.bricks,
            args.view,
            args.size,
            args.every,
            args.settle_steps,
            seed=args.seed,
        )
        return 0
    if args.command == "measure":
        splits = {
            "train": designs.training_pool().designs,
            "unseen": designs.unseen_split(100).designs,
        }
        cases = [
            episode_cases(pool, args.worlds, args.seed + i)
            for i, pool in enumerate(splits.values())
        ]
        config = EnvConfig(
            image_height=16, image_width=16, render=False, max_steps=args.max_steps
        )
        env = envlib.BrickEnv(splits["train"], config)  # the pool only feeds auto-resets
        params = np.concatenate([c[0] for c in cases])
        bricks = np.concatenate([c[1] for c in cases])
        episodes, wall = measure(env, params, bricks, args.seed)
        print(
            f"EnvConfig(max_steps={config.max_steps}, substeps={config.substeps}); "
            f"{len(bricks)} worlds, {wall:.0f} s"
        )
        for i, name in enumerate(splits):
            part = episodes[i * args.worlds : (i + 1) * args.worlds]
            print(
                f"{name}: {summarize([e for e in part if e is not None])}"
                f" ({sum(e is None for e in part)} unfinished)"
            )
    else:
        diffs, t_ref = agreement(args.cases)
        print(
            f"{len(diffs)} cases: max |dq| {diffs.max():.2e} rad, median {np.median(diffs):.2e},"
            f" {np.sum(diffs > 1e-3)} above 1e-3; mink plan {1e3 * t_ref:.1f} ms/state"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
