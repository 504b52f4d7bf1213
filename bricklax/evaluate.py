"""Evaluation on walls never seen in training: reports, plots, snapshots and videos.

An evaluation is a list of designs (the unseen split, or a user's JSON file) and, per design,
`episodes_per_design` brick targets: all 18 (the default: every brick once) or a fixed sample
of that many distinct brick indices per design, drawn with `np.random.default_rng(seed)` design
by design and sorted. Each (design, brick) pair is one episode from the post-pick pose with the
bricks before it standing at their targets; with `full_wall` every design is built brick by
brick in order instead, each brick's episode seeing the earlier bricks where they settled, and a
wall stops at its first brick that does not settle within the paper's tolerance.

Backends:
* mjx: the batched env with `EnvConfig(auto_reset=False, settle_steps=...)`, episodes in chunks
  of `worlds` worlds (the last one padded to the same shape). One jitted `lax.while_loop` over
  control steps runs a chunk until every world is done; a world's state is frozen at its first
  `done`, so its metrics are those of its episode. The policy is picked inside the program by
  `lax.switch` (expert | random | network), so all three sources run the same compiled program
  (the env step is what costs compile time: 60-100 s on a CPU). The arm and brick joint positions
  of every step are recorded too (5 MB at 1,024 worlds): videos are rendered from them afterwards.
* pybullet: the PyBullet reference (`bricklax.reference`), one episode at a time on the CPU.
  The reference does not release and settle the brick, so `settled_success_rate` is None there.
  The expert there is the batched JAX expert on one mirrored state: it reads only the arm joints
  and the held brick's pose (its IK runs on the arm chain), which are copied from PyBullet into
  an MJX Data of the scene; mink (`expert.reference.MinkExpert`) agrees with it on 498 of 500
  cases and costs 12 ms a state instead of about 1.

The report (`REPORT_KEYS`, JSON) gives the paper's success (0.15 m / 7 deg), the strict one
(10 mm / 2 deg, counted only where the episode succeeded: the env's strict flag also fires at
a timeout with the brick close but still moving), the settled one (the pose after release and
settling), the position and angle errors at the episode's end (success: the at-rest moment;
otherwise the last step) as median and 90th percentile over all episodes, the collision rate,
and the same per template; `full_wall` adds `walls_completed_rate` and
`bricks_placed_per_wall`. Beside it: a PNG of the error distributions and success per template,
a snapshot grid of final placements (the paper's Figure 5), rendered with the env's ray caster
from an oblique view per wall, and optional GIF videos with PNG strips (`bricklax.video`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax import (
    cell,
    checkpoint,
    contract,
    designs,
    model,
    networks,
    render,
    reward,
    rollout,
    run,
    runtime,
    video,
)
from bricklax import env as E
from bricklax.expert import BatchedExpert

POLICIES = ("trained", "expert", "random")
BACKENDS = ("mjx", "pybullet")
PYBULLET_IMAGES = ("pybullet", "proxy")
POLICY_DIRS = run.PREFERRED_POLICY_DIRS  # a run directory's policies, preferred first
DEFAULT_RUN_DIR = Path("runs/default")
_BRANCH = {"expert": 0, "random": 1, "trained": 2}  # lax.switch index of each policy source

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
    "collision_rate",
    "timeout_rate",
)
RATE_KEYS = ("collision_rate", "timeout_rate")  # after per_template in a report
REPORT_KEYS = (
    *METRIC_KEYS[: -len(RATE_KEYS)],
    "per_template",
    *RATE_KEYS,
    "policy",
    "checkpoint",
    "seed",
    "success_rule",
    "device",
    "wall_clock_s",
)
FULL_WALL_KEYS = ("walls_completed_rate", "walls_completed_rate_strict", "bricks_placed_per_wall")
EPISODE_FIELDS = (
    "success",
    "strict_success",
    "settled_success",
    "settled_strict_success",
    "collision",
    "timeout",
    "nonfinite",
    "position_error",
    "angle_error_deg",
    "settled_position_error",
    "settled_angle_error_deg",
    "episode_steps",
)


def train_command(run_dir) -> str:
    return f"python train.py --phase dagger --run-dir {run_dir}"


EVAL_ENV = E.EnvConfig(max_steps=64, settle_steps=10, auto_reset=False, success="paper")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Everything an evaluation depends on; validated on construction."""

    policy: str = "trained"  # trained | expert | random
    backend: str = "mjx"  # mjx | pybullet
    n_designs: int = 200  # of the unseen split (ignored when designs come from a file)
    episodes_per_design: int = cell.N_WALL_BRICKS
    seed: int = 0
    worlds: int = 1024  # mjx: worlds per chunk
    # the evaluation env: the env's full physics, no auto-reset; its image size is the camera
    # side for expert/random (a trained policy sets its own); settle_steps (mjx): control
    # steps of release and settling after a success; success (mjx): the episode's end rule,
    # "paper" places a brick at its first rest within 0.15 m / 7 deg, "strict" only at a rest
    # within 10 mm / 2 deg
    env: E.EnvConfig = dataclasses.field(default_factory=lambda: EVAL_ENV)
    full_wall: bool = False
    video: int = 0  # episodes (walls with full_wall) recorded as GIF + PNG strip
    snapshots: int = 12  # final placements in the snapshot grid
    snapshot_size: int = 112  # pixels, snapshots and video frames
    split_seed: int = 0  # the training pool's seed: the unseen split excludes that pool
    train_designs_per_template: int = 100
    # pybullet: the camera image a trained policy sees, PyBullet's own (TinyRenderer: the arm's
    # meshes) or the MJX proxy's of the same PyBullet state ("proxy": the arm's capsules and
    # boxes as in training), which separates the render's part of a transfer gap from the rest
    pybullet_image: str = "pybullet"

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"policy = {self.policy!r} is not one of {', '.join(POLICIES)}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend = {self.backend!r} is not one of {', '.join(BACKENDS)}")
        if self.pybullet_image not in PYBULLET_IMAGES:
            raise ValueError(
                f"pybullet_image = {self.pybullet_image!r} is not one of "
                f"{', '.join(PYBULLET_IMAGES)}"
            )
        checks = {
            "n_designs": self.n_designs >= 1,
            "episodes_per_design": 1 <= self.episodes_per_design <= cell.N_WALL_BRICKS,
            "worlds": self.worlds >= 1,
            "env.image_height": self.env.image_height >= 16,
            "env.image_width": self.env.image_width == self.env.image_height,
            "video": self.video >= 0,
            "snapshots": self.snapshots >= 0,
            "snapshot_size": self.snapshot_size >= 16,
            "train_designs_per_template": self.train_designs_per_template >= 1,
        }
        for name, ok in checks.items():
            if not ok:
                value = getattr(self.env, name[4:]) if name.startswith("env.") else getattr(
                    self, name)
                raise ValueError(f"{name} = {value!r} is out of range")
        if self.full_wall and self.backend != "mjx":
            raise ValueError(
                "full-wall evaluation needs the mjx backend (the PyBullet reference stands "
                "earlier bricks at their targets only)"
            )

    @property
    def episode_steps(self) -> int:
        """Control steps that bound every episode: the time limit plus the settling."""
        return self.env.max_steps + (self.env.settle_steps if self.backend == "mjx" else 0)

    @property
    def image_size(self) -> int:
        """The camera side for expert and random policies (a trained one sets its own)."""
        return self.env.image_height


# --- Policies --------------------------------------------------------------------------------
class Policy(NamedTuple):
    """What acts: `source` trained | expert | random; a trained one has its network params."""

    source: str
    params: Any = None  # PolicyNetwork params (trained only)
    image_size: int | None = None  # the camera side the network was trained on
    checkpoint: str | None = None  # the policy directory it was read from
    run_dir: Path | None = None  # where its run's outputs (and eval reports) live
    trained_by: str | None = None  # the checkpoint's "source" metadata: dagger | sac


def find_policy_dir(path: str | Path) -> Path:
    """The policy directory of `path`: a run directory's policy_sac if present, else its
    policy_dagger, or `path` itself when it is a policy (checkpoint) directory."""
    path = Path(path)
    for name in POLICY_DIRS:
        if run.has_steps(path / name):
            return path / name
    if run.has_steps(path):
        return path
    run_dir = path.parent if path.name in POLICY_DIRS else path
    raise checkpoint.CheckpointError(
        f"no policy in {path} (looked for {', '.join(POLICY_DIRS)} and checkpoint steps): run "
        f"`{train_command(run_dir)}` first"
    )


def _holds_config(path: Path) -> bool:
    return any((path / n).exists() for n in (run.CONFIG_FILE, *run.LEGACY_CONFIG_FILES.values()))


def outputs_dir(policy_dir: Path) -> Path:
    """Where a policy's evaluation outputs go: its run directory (the parent of policy_sac or
    policy_dagger, or of a policy folder beside a run's config.json); for a policy directory
    anywhere else (a shipped pretrained/<name>), runs/<name>, so that nothing is written
    beside it."""
    policy_dir = Path(policy_dir)
    parent = policy_dir.parent
    if policy_dir.name in POLICY_DIRS or _holds_config(parent):
        return parent
    return Path("runs") / policy_dir.name


def load_policy(path: str | Path) -> Policy:
    """A trained policy from a run directory or a policy directory (`run.load_policy`)."""
    policy_dir = find_policy_dir(path)
    run_dir = outputs_dir(policy_dir)
    params, meta = run.load_policy(policy_dir, f"run `{train_command(run_dir)}` first")
    return Policy(
        "trained",
        jax.tree.map(jnp.asarray, params),
        int(meta["image_size"]),
        str(policy_dir),
        run_dir,
        str(meta.get("source", policy_dir.name.removeprefix("policy_"))),
    )


def split_of_run(run_dir: Path | None) -> dict[str, int]:
    """The training pool a run used (seed, designs per template), from its config.json (or an
    older dagger_config.json), so that the unseen split excludes exactly those designs; {}
    when unknown."""
    found = run.training_split(run_dir)
    if not found:
        return {}
    return {"split_seed": found["seed"],
            "train_designs_per_template": found["designs_per_template"]}


def split_of_policy(policy: Policy) -> dict[str, int]:
    """`split_of_run` of the policy's run directory, else of a config.json shipped in the
    policy directory itself (a pretrained policy); {} when neither says."""
    found = split_of_run(policy.run_dir)
    if not found and policy.checkpoint is not None:
        found = split_of_run(Path(policy.checkpoint))
    return found


def placeholder_params(image_size: int):
    """Zero PolicyNetwork params of the right shapes (the network branch is compiled, unused)."""
    shapes = jax.eval_shape(
        lambda k: networks.init_policy(k, (image_size, image_size, 4)), jax.random.PRNGKey(0)
    )
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


# --- Designs and episodes --------------------------------------------------------------------
def eval_designs(cfg: EvalConfig, designs_file: str | Path | None = None) -> list[designs.Design]:
    """The designs to evaluate: a user's JSON file (validated, one-line errors), or the first
    `n_designs` of the unseen split (linear and curvilinear alternating)."""
    if designs_file is None:
        return list(
            designs.unseen_split(
                cfg.n_designs,
                seed=cfg.split_seed,
                n_train_per_template=cfg.train_designs_per_template,
            ).designs
        )
    path = Path(designs_file)
    if not path.is_file():
        raise ValueError(f"designs file {path} does not exist")
    found = designs.load_designs(path)
    if not found:
        raise ValueError(f"designs file {path} holds no designs")
    return found


def episode_cases(n_designs: int, per_design: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(design index, brick index) of every episode, design-major: every brick in order, or
    `per_design` distinct bricks per design drawn with default_rng(seed), sorted."""
    n = cell.N_WALL_BRICKS
    if per_design == n:
        bricks = [np.arange(n)] * n_designs
    else:
        rng = np.random.default_rng(seed)
        bricks = [np.sort(rng.choice(n, per_design, replace=False)) for _ in range(n_designs)]
    design = np.repeat(np.arange(n_designs), per_design)
    return design, np.concatenate(bricks).astype(np.int32)


def showcase(design_idx: np.ndarray, brick_idx: np.ndarray, n: int) -> list[int]:
    """n episode ids to show: round robin over designs, each design's highest brick first (the
    most wall in the picture)."""
    per = {}
    for e in np.lexsort((-brick_idx, design_idx)):
        per.setdefault(int(design_idx[e]), []).append(int(e))
    queues = [per[d] for d in sorted(per)]
    out = []
    for rank in range(max(map(len, queues), default=0)):
        out.extend(q[rank] for q in queues if rank < len(q))
    return out[:n]


# --- MJX backend -----------------------------------------------------------------------------
class Outcome(NamedTuple):
    """One chunk of episodes, after every world is done (host arrays after device_get)."""

    metrics: dict  # episode metrics (n,) at each world's first done
    done: jax.Array  # (n,) bool
    traj: jax.Array  # (T + 1, n, nq) joint positions, [0] at reset, frozen after done
    brick_pos: jax.Array  # (n, 3) final pose of the episode's brick (where it settled)
    brick_quat: jax.Array  # (n, 4)
    steps: jax.Array  # control steps the loop ran


def make_policy_fn(env: E.BrickEnv):
    """fn(branch, params, key, states) -> actions (n, 6): expert, random or network, chosen by
    `branch` (`_BRANCH`) inside one program."""
    expert = BatchedExpert(env)
    module = networks.PolicyNetwork()
    branches = (
        lambda params, key, states: expert(states),
        lambda params, key, states: rollout.random_policy(key, states),
        lambda params, key, states: networks.apply_policy(params, states.obs, module),
    )

    def act(branch, params, key, states):
        return jax.lax.switch(branch, branches, params, key, states).astype(jnp.float32)

    return act


def make_episode_runner(env: E.BrickEnv, n_steps: int):
    """The jitted episode loop: (branch, params, key, states) -> Outcome. Steps every world
    until all are done (at most `n_steps`), freezing each world at its first done."""
    act = make_policy_fn(env)

    def freeze(done, new, old):
        return jax.tree.map(
            lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), b, a),
            new,
            old,
        )

    @jax.jit
    def run(branch, params, key, states):
        n = states.done.shape[0]
        qpos = states.pipeline_state.qpos
        traj = jnp.zeros((n_steps + 1, *qpos.shape), qpos.dtype).at[0].set(qpos)

        def cond(carry):
            t, _, done, _, _ = carry
            return (t < n_steps) & ~jnp.all(done)

        def body(carry):
            t, states, done, key, traj = carry
            key, k_act = jax.random.split(key)
            new = E.step_batch(env, states, act(branch, params, k_act, states))
            states = freeze(done, new, states)
            done = done | (new.done > 0)
            traj = traj.at[t + 1].set(states.pipeline_state.qpos)
            return t + 1, states, done, key, traj

        init = (jnp.zeros((), jnp.int32), states, jnp.zeros((n,), bool), key, traj)
        t, states, done, _, traj = jax.lax.while_loop(cond, body, init)
        pos, quat = jax.vmap(env.held_brick_pose)(states.pipeline_state)
        return Outcome(states.metrics, done, traj, pos, quat, t)

    return run


def make_reset(env: E.BrickEnv):
    """Jitted batched `reset_to` with explicit wall poses (targets, or where bricks settled)."""
    return jax.jit(jax.vmap(lambda key, p, k, wp, wq: env.reset_to(key, p, k, (wp, wq))))


def _pad(x: np.ndarray, size: int) -> np.ndarray:
    if len(x) == size:
        return x
    return np.concatenate([x, np.repeat(x[-1:], size - len(x), axis=0)])


class Episodes(NamedTuple):
    """Every episode of an evaluation, host arrays in episode order."""

    design: np.ndarray  # (N,) index into the design list
    brick: np.ndarray  # (N,)
    metrics: dict[str, np.ndarray]  # EPISODE_FIELDS, (N,) float
    final_qpos: np.ndarray  # (N, nq) joint positions at the episode's end
    traj: dict[int, np.ndarray]  # episode id -> (T_e + 1, nq), for the recorded episodes


def _episode_rows(out, take: np.ndarray) -> dict[str, np.ndarray]:
    rows = {k: np.asarray(out.metrics[k], np.float64)[take] for k in EPISODE_FIELDS}
    # the env reads the strict test at the episode's last step even when it timed out (brick
    # within 10 mm / 2 deg but still moving): strict success is a success first
    rows["strict_success"] = rows["strict_success"] * rows["success"]
    return rows


def _trajectory(out, j: int) -> np.ndarray:
    steps = int(out.metrics["episode_steps"][j])
    return np.asarray(out.traj[: steps + 1, j])


# measured on 2 shared CPU cores (MJX, the expert, 16-32 worlds at 24-64 px): about 40 world
# steps a second, the batch helping little past 16 worlds
CPU_WORLD_STEPS_PER_S = 40.0
CPU_CHUNK_S = 30.0  # the longest a CPU chunk should take: a progress line at least every minute
GPU_WORLDS = 1024


def default_worlds(platform: str, episode_steps: int) -> int:
    """Worlds per chunk when --worlds is not given: 1,024 on an accelerator; on a CPU the
    largest power of two whose chunk of `episode_steps` control steps takes at most
    CPU_CHUNK_S (16 at the default 74 steps), so progress is reported often and Ctrl-C loses
    little."""
    if platform != "cpu":
        return GPU_WORLDS
    fit = CPU_WORLD_STEPS_PER_S * CPU_CHUNK_S / max(episode_steps, 1)
    return 2 ** max(0, int(math.floor(math.log2(max(fit, 1.0)))))


def cpu_time_hint(n_episodes: int, episode_steps: int, full_wall: bool) -> str | None:
    """A line for a long CPU evaluation: its expected length (every episode to the limit, at
    CPU_WORLD_STEPS_PER_S) and a smaller command; None when it takes under ten minutes."""
    seconds = n_episodes * episode_steps / CPU_WORLD_STEPS_PER_S
    if seconds < 600:
        return None
    smaller = "" if full_wall else "; --episodes-per-design 1 runs one brick per design"
    return (f"up to {runtime.format_duration(seconds)} on this CPU for {n_episodes} episodes "
            f"(a GPU takes about a minute){smaller}")


class Progress:
    """The episodes finished so far, chunk by chunk, and when; thread-safe, so that eval.py's
    main thread can write a partial report from it on Ctrl-C while a chunk still runs."""

    def __init__(self, planned: int):
        self.planned = planned  # episodes planned (full wall: an upper bound)
        self.started = time.perf_counter()
        self.compiled_at: float | None = None  # when the first chunk's compile ended
        self.compiled_done = 0  # episodes finished by then (the ETA's rate starts there)
        self._lock = threading.Lock()
        self._parts: list[tuple[np.ndarray, np.ndarray, dict, np.ndarray]] = []

    def mark_compiled(self) -> None:
        with self._lock:
            self.compiled_at = time.perf_counter()
            self.compiled_done = self._count()

    def add(self, design, brick, rows: dict, final_qpos) -> None:
        """Record finished episodes: (n,) design and brick indices, EPISODE_FIELDS rows (n,),
        final joint positions (n, nq)."""
        part = (np.asarray(design), np.asarray(brick, np.int32),
                {k: np.asarray(v, np.float64) for k, v in rows.items()}, np.asarray(final_qpos))
        with self._lock:
            self._parts.append(part)

    def _count(self) -> int:
        return sum(len(p[0]) for p in self._parts)

    @property
    def done(self) -> int:
        with self._lock:
            return self._count()

    def episodes(self) -> Episodes | None:
        """Every finished episode, ordered by (design, brick); None before the first."""
        with self._lock:
            parts = list(self._parts)
        if not parts:
            return None
        design = np.concatenate([p[0] for p in parts])
        brick = np.concatenate([p[1] for p in parts])
        order = np.lexsort((brick, design))
        metrics = {k: np.concatenate([p[2][k] for p in parts])[order] for k in EPISODE_FIELDS}
        qpos = np.concatenate([p[3] for p in parts])[order]
        return Episodes(design[order], brick[order], metrics, qpos, {})

    def line(self) -> str:
        """'120/3600 episodes (3.3%) | success 97.5%, strict 80.0% so far | ETA 1.2 h'."""
        ep = self.episodes()
        done = 0 if ep is None else len(ep.design)
        text = f"{done}/{self.planned} episodes ({100 * done / max(self.planned, 1):.1f}%)"
        if ep is not None:
            strict = ep.metrics["strict_success"] * ep.metrics["success"]
            text += (
                f" | success {_pct(float(ep.metrics['success'].mean()))}, strict "
                f"{_pct(float(strict.mean()))} so far"
            )
        if self.compiled_at is not None:
            text += " | " + runtime.format_eta(
                done - self.compiled_done, self.planned - self.compiled_done,
                time.perf_counter() - self.compiled_at,
            )
        return text


def _compile_chunk(run, args, log):
    """The episode loop compiled for the chunk shape of `args`, announced and timed."""
    return runtime.compile_timed(
        run, args, "the evaluation's episode loop", "1-2", log, "[eval]"
    )


def wall_targets(design_list):
    """float32 (D, 18, 3) target positions, (D, 18, 4) quaternions and (D, 5) parameters of the
    designs: what the batched `reset_to` takes per world (rows picked by design index)."""
    targets = [designs.brick_targets(d) for d in design_list]
    wall_pos = np.stack([t[0] for t in targets]).astype(np.float32)
    wall_quat = np.stack([t[1] for t in targets]).astype(np.float32)
    params5 = np.stack([d.params for d in design_list]).astype(np.float32)
    return wall_pos, wall_quat, params5


def run_mjx(cfg: EvalConfig, policy: Policy, design_list, log=print,
            progress: Progress | None = None):
    """Per-brick episodes in the batched env; returns (Episodes, wall poses (D, 18, 3/4), None)."""
    env, reset, run, branch, params = _mjx_setup(cfg, policy, design_list)
    design_idx, brick_idx = episode_cases(len(design_list), cfg.episodes_per_design, cfg.seed)
    progress = progress or Progress(len(design_idx))
    wall_pos, wall_quat, params5 = wall_targets(design_list)
    recorded = set(showcase(design_idx, brick_idx, cfg.video))

    n_ep = len(design_idx)
    chunk = min(cfg.worlds, n_ep)
    n_chunks = math.ceil(n_ep / chunk)
    rows, final_qpos, traj = [], [], {}
    key = jax.random.PRNGKey(cfg.seed)
    for c in range(n_chunks):
        t0 = time.perf_counter()
        ids = np.arange(c * chunk, min((c + 1) * chunk, n_ep))
        d, b = _pad(design_idx[ids], chunk), _pad(brick_idx[ids], chunk)
        k_reset, k_run = jax.random.split(jax.random.fold_in(key, c))
        states = reset(jax.random.split(k_reset, chunk), params5[d], b, wall_pos[d], wall_quat[d])
        if c == 0:
            run = _compile_chunk(run, (branch, params, k_run, states), log)
            progress.mark_compiled()
            t0 = time.perf_counter()
        out = jax.device_get(run(branch, params, k_run, states))
        take = np.arange(len(ids))
        rows.append(_episode_rows(out, take))
        final_qpos.append(np.asarray(out.traj[int(out.steps), take]))
        progress.add(design_idx[ids], brick_idx[ids], rows[-1], final_qpos[-1])
        for j, e in enumerate(ids):
            if int(e) in recorded:
                traj[int(e)] = _trajectory(out, j)
        log(
            f"[eval] {progress.line()} | chunk {c + 1}/{n_chunks}: {len(ids)} episodes, "
            f"{int(out.steps)} steps, {time.perf_counter() - t0:.1f} s"
        )
    metrics = {k: np.concatenate([r[k] for r in rows]) for k in EPISODE_FIELDS}
    episodes = Episodes(design_idx, brick_idx, metrics, np.concatenate(final_qpos), traj)
    return episodes, (wall_pos, wall_quat), None


def run_mjx_full_wall(cfg: EvalConfig, policy: Policy, design_list, log=print,
                      progress: Progress | None = None):
    """Whole walls: bricks 0..17 in order per design, batched over designs, each episode's wall
    the poses where the earlier bricks settled; a wall stops at its first brick that does not
    settle within the paper's tolerance. Returns (Episodes, settled wall poses, bricks placed)."""
    env, reset, run, branch, params = _mjx_setup(cfg, policy, design_list)
    n_d, n_b = len(design_list), cell.N_WALL_BRICKS
    progress = progress or Progress(n_d * n_b)
    wall_pos, wall_quat, params5 = wall_targets(design_list)
    placed = np.zeros(n_d, np.int32)
    alive = np.ones(n_d, bool)
    recorded_walls = set(range(min(cfg.video, n_d)))
    per_episode = []  # (design, brick, rows-of-one, final qpos, traj or None)

    chunk = min(cfg.worlds, n_d)
    n_chunks = math.ceil(n_d / chunk)
    key = jax.random.PRNGKey(cfg.seed)
    for c in range(n_chunks):
        ids = np.arange(c * chunk, min((c + 1) * chunk, n_d))
        d = _pad(ids, chunk)
        for k in range(n_b):
            live = alive[ids]
            if not live.any():
                progress.planned -= int((n_b - k) * len(ids))  # those walls stopped early
                break
            t0 = time.perf_counter()
            k_reset, k_run = jax.random.split(jax.random.fold_in(key, c * n_b + k))
            bricks = np.full(chunk, k, np.int32)
            states = reset(
                jax.random.split(k_reset, chunk), params5[d], bricks, wall_pos[d], wall_quat[d]
            )
            if c == 0 and k == 0:
                run = _compile_chunk(run, (branch, params, k_run, states), log)
                progress.mark_compiled()
                t0 = time.perf_counter()
            out = jax.device_get(run(branch, params, k_run, states))
            rows = _episode_rows(out, np.arange(len(ids)))
            for j, design in enumerate(ids):
                if not live[j]:
                    continue
                one = {f: rows[f][j] for f in EPISODE_FIELDS}
                tr = _trajectory(out, j) if design in recorded_walls else None
                per_episode.append((design, k, one, np.asarray(out.traj[int(out.steps), j]), tr))
                if one["settled_success"] > 0:
                    wall_pos[design, k] = out.brick_pos[j]
                    wall_quat[design, k] = out.brick_quat[j]
                    placed[design] += 1
                else:
                    alive[design] = False
            live_ids = ids[live]
            progress.add(
                live_ids, np.full(len(live_ids), k),
                {f: rows[f][live] for f in EPISODE_FIELDS},
                np.asarray(out.traj[int(out.steps)])[: len(ids)][live],
            )
            progress.planned -= int(len(ids) - live.sum())  # walls already stopped
            log(
                f"[eval] walls {ids[0]}-{ids[-1]}, brick {k:2d}: {int(live.sum())} walls "
                f"building, {int(alive[ids].sum())} placed it, {time.perf_counter() - t0:.1f} s"
                f" | {progress.line()}"
            )
    per_episode.sort(key=lambda r: (r[0], r[1]))
    metrics = {f: np.array([r[2][f] for r in per_episode]) for f in EPISODE_FIELDS}
    traj = {e: r[4] for e, r in enumerate(per_episode) if r[4] is not None}
    episodes = Episodes(
        np.array([r[0] for r in per_episode]),
        np.array([r[1] for r in per_episode], np.int32),
        metrics,
        np.stack([r[3] for r in per_episode]),
        traj,
    )
    return episodes, (wall_pos, wall_quat), placed


def _mjx_setup(cfg: EvalConfig, policy: Policy, design_list):
    size = policy.image_size if policy.source == "trained" else cfg.image_size
    env_cfg = dataclasses.replace(cfg.env, image_height=size, image_width=size)
    env = E.BrickEnv(design_list, env_cfg)
    params = policy.params if policy.source == "trained" else placeholder_params(size)
    branch = jnp.int32(_BRANCH[policy.source])
    return env, make_reset(env), make_episode_runner(env, cfg.episode_steps), branch, params


# --- PyBullet backend ------------------------------------------------------------------------
def _mirror_qpos(base_qpos: np.ndarray, ids, q, brick_pos, brick_quat) -> np.ndarray:
    """The scene's qpos with the arm joints and the held brick's pose set (fingers as held)."""
    if ids.rigid_grasp:
        raise ValueError("mirroring the PyBullet state needs a free-jointed brick, not 'rigid'")
    qpos = base_qpos.copy()
    qpos[ids.arm_qpos] = q
    adr = ids.brick_held_qpos
    qpos[adr : adr + 3], qpos[adr + 3 : adr + 7] = brick_pos, brick_quat
    return qpos


def _proxy_image(cfg: EvalConfig, policy: Policy) -> bool:
    """Whether a PyBullet evaluation feeds the policy the MJX proxy's image (`pybullet_image`)."""
    return policy.source == "trained" and cfg.pybullet_image == "proxy"


def _proxy_camera(design_list, size: int):
    """fn(design_index, brick_index) -> fn(qpos) -> the MJX proxy's uint8 RGB-D image (H, W, 4)
    of the scene with that qpos (arm and held brick) and the design's bricks 0..k-1 at their
    targets. The world is built once per episode; each image is kinematics + render only."""
    from mujoco import mjx

    benv = E.BrickEnv(design_list, E.EnvConfig(image_height=size, image_width=size))
    params5 = jnp.asarray(np.stack([d.params for d in design_list]), jnp.float32)

    @jax.jit
    def world(d, k):
        state = benv.reset_to(jax.random.PRNGKey(0), params5[d], k)
        return state.pipeline_state, state.info

    @jax.jit
    def image(data, info, qpos):
        data = mjx.kinematics(benv.mjx_model, data.replace(qpos=qpos))
        return benv._observe(data, info)["image"]

    def episode(d, k):
        data, info = world(d, k)
        return lambda qpos: np.asarray(image(data, info, jnp.asarray(qpos, jnp.float32)))

    return episode


def _host_policy(policy: Policy, design_list, seed: int):
    """fn(obs, qpos, info) -> action (6,) for one PyBullet state."""
    if policy.source == "random":
        rng = np.random.default_rng(seed)
        return lambda obs, qpos, info: rng.uniform(-1.0, 1.0, E.ACTION_SIZE)
    if policy.source == "trained":
        apply = jax.jit(lambda p, o: networks.apply_policy(p, o)[0])
        return lambda obs, qpos, info: np.asarray(
            apply(policy.params, {"image": obs["image"][None], "state": obs["state"][None]})
        )
    from mujoco import mjx

    from bricklax.expert import expert_plan

    benv = E.BrickEnv(design_list, E.EnvConfig(image_height=16, image_width=16, render=False))
    data0 = mjx.put_data(benv.mj_model, mujoco.MjData(benv.mj_model), impl="jax")
    plan = jax.jit(
        lambda data, qpos, tp, tq: (
            expert_plan(benv, data.replace(qpos=qpos), {"target_pos": tp, "target_quat": tq}).action
        )
    )
    return lambda obs, qpos, info: np.asarray(
        plan(
            data0,
            jnp.asarray(qpos, jnp.float32),
            jnp.asarray(info["target_pos"], jnp.float32),
            jnp.asarray(info["target_quat"], jnp.float32),
        )
    )


def run_pybullet(cfg: EvalConfig, policy: Policy, design_list, log=print,
                 progress: Progress | None = None):
    """Per-brick episodes in the PyBullet reference, one at a time; a progress line every
    tenth of the episodes or every 30 s, whichever comes first."""
    from bricklax.reference import pybullet_env as ref

    size = policy.image_size if policy.source == "trained" else cfg.image_size
    ref_cfg = ref.ReferenceConfig(
        image_height=size,
        image_width=size,
        max_steps=cfg.env.max_steps,
        render_camera=policy.source == "trained" and not _proxy_image(cfg, policy),
    )
    env = ref.PyBulletBrickEnv([d.params for d in design_list], ref_cfg)
    mj_model = model.load_model()
    ids = model.scene_ids(mj_model)
    base_qpos = np.array(mj_model.key(model.POST_PICK_KEY).qpos)
    act = _host_policy(policy, design_list, cfg.seed)
    episode_camera = _proxy_camera(design_list, size) if _proxy_image(cfg, policy) else None
    design_idx, brick_idx = episode_cases(len(design_list), cfg.episodes_per_design, cfg.seed)
    progress = progress or Progress(len(design_idx))
    progress.mark_compiled()
    recorded = set(showcase(design_idx, brick_idx, cfg.video))
    rows = {f: [] for f in EPISODE_FIELDS}
    final_qpos, traj = [], {}
    t0 = last_log = time.perf_counter()
    try:
        for e, (d, k) in enumerate(zip(design_idx, brick_idx, strict=True)):
            obs, info = env.reset_to(design_list[d].params, int(k))
            camera = episode_camera(int(d), int(k)) if episode_camera is not None else None
            qs = [
                _mirror_qpos(
                    base_qpos, ids, joints_from_obs(obs), info["brick_pos"], info["brick_quat"]
                )
            ]
            terminated = truncated = False
            while not (terminated or truncated):
                if camera is not None:
                    obs = {**obs, "image": camera(qs[-1])}
                action = act(obs, qs[-1], info)
                obs, _, terminated, truncated, info = env.step(action)
                qs.append(
                    _mirror_qpos(
                        base_qpos, ids, joints_from_obs(obs), info["brick_pos"], info["brick_quat"]
                    )
                )
            values = {
                "success": info["success"],
                "strict_success": info["strict_success"],
                "settled_success": math.nan,
                "settled_strict_success": math.nan,
                "collision": info["collision"],
                "timeout": truncated,
                "nonfinite": False,
                "position_error": info["position_error"],
                "angle_error_deg": info["angle_error_deg"],
                "settled_position_error": math.nan,
                "settled_angle_error_deg": math.nan,
                "episode_steps": info["steps"],
            }
            for f in EPISODE_FIELDS:
                rows[f].append(float(values[f]))
            final_qpos.append(qs[-1])
            progress.add([d], [k], {f: [float(values[f])] for f in EPISODE_FIELDS}, [qs[-1]])
            if e in recorded:
                traj[e] = np.stack(qs)
            tenth = (e + 1) % max(1, len(design_idx) // 10) == 0
            if tenth or e + 1 == len(design_idx) or time.perf_counter() - last_log > 30:
                log(f"[eval] pybullet: {progress.line()} | {time.perf_counter() - t0:.1f} s")
                last_log = time.perf_counter()
    finally:
        env.close()
    metrics = {f: np.array(v) for f, v in rows.items()}
    targets = [designs.brick_targets(d) for d in design_list]
    walls = (np.stack([t[0] for t in targets]), np.stack([t[1] for t in targets]))
    return Episodes(design_idx, brick_idx, metrics, np.stack(final_qpos), traj), walls, None


def joints_from_obs(obs) -> np.ndarray:
    """Arm joint angles from an observation's normalized state (float32, about 1e-6 rad)."""
    return contract.denormalize_joints(obs["state"][contract.JOINTS], xp=np, clip=False)


# --- Report ----------------------------------------------------------------------------------
def _rate(x: np.ndarray):
    x = x[~np.isnan(x)] if len(x) else x
    return float(np.mean(x)) if len(x) else None


def _spread(x: np.ndarray):
    if not len(x):
        return {"median": None, "p90": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))}


def _standard_error(x: np.ndarray):
    """The binomial standard error of a rate over len(x) episodes."""
    if not len(x):
        return None
    p = float(np.mean(x))
    return math.sqrt(p * (1.0 - p) / len(x))


def _block(ep: Episodes, mask: np.ndarray, settled: bool) -> dict:
    """The metrics of the episodes in `mask` (METRIC_KEYS)."""
    m = {k: v[mask] for k, v in ep.metrics.items()}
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
        "collision_rate": _rate(m["collision"]),
        "timeout_rate": _rate(m["timeout"]),
    }


def strict_bricks_per_wall(ep: Episodes, n_designs: int) -> np.ndarray:
    """(n_designs,) bricks of each wall that settled within the strict tolerance."""
    counts = np.zeros(n_designs, np.int32)
    np.add.at(counts, ep.design.astype(int), (ep.metrics["settled_strict_success"] > 0))
    return counts


def _placed_block(placed: np.ndarray, strict: np.ndarray) -> dict:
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
    overall = _block(ep, np.ones(len(ep.design), bool), settled)
    per_template = {t: _block(ep, templates == t, settled) for t in designs.TEMPLATES}
    if placed is not None:
        wall_t = np.array([d.template for d in design_list])
        strict = strict_bricks_per_wall(ep, len(design_list))
        for t in designs.TEMPLATES:
            per_template[t].update(_placed_block(placed[wall_t == t], strict[wall_t == t]))
    report = {k: overall[k] for k in METRIC_KEYS if k not in RATE_KEYS}
    report["per_template"] = per_template
    report.update({k: overall[k] for k in RATE_KEYS})
    report.update(
        {
            "policy": policy.source
            if policy.trained_by is None
            else f"{policy.source} ({policy.trained_by})",
            "checkpoint": policy.checkpoint,
            "seed": cfg.seed,
            "success_rule": cfg.env.success if cfg.backend == "mjx" else "paper",
            "device": device,
            "wall_clock_s": float(wall_clock_s),
        }
    )
    if placed is not None:
        report.update(_placed_block(placed, strict))
    return report


def device_name(backend: str) -> str:
    dev = jax.devices()[0]
    where = f"{dev.device_kind} ({dev.platform})"
    if backend == "pybullet":
        from importlib.metadata import version

        return f"PyBullet {version('pybullet')} on the CPU, policy on {where}"
    return f"MJX on {where}"


class Evaluation(NamedTuple):
    report: dict
    episodes: Episodes
    designs: list
    walls: tuple  # (D, 18, 3), (D, 18, 4): targets, or where bricks settled (full wall)
    placed: np.ndarray | None


def evaluate(
    cfg: EvalConfig,
    policy: Policy,
    design_list: Sequence[designs.Design],
    log: Callable[[str], None] = print,
    progress: Progress | None = None,
) -> Evaluation:
    """Run every episode of `design_list` under `policy` and build the report. `progress`
    collects the finished episodes as they come (for `partial_evaluation`)."""
    if policy.source != cfg.policy:
        raise ValueError(
            f"policy {policy.source!r} does not match EvalConfig.policy {cfg.policy!r}"
        )
    design_list = list(design_list)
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
    device = device_name(cfg.backend)
    if cfg.backend == "pybullet" and policy.source == "trained":
        device += f", camera image: {cfg.pybullet_image}"
    return device


def partial_report(cfg: EvalConfig, policy: Policy, design_list, progress: Progress) -> dict:
    """The report of the episodes finished so far (an interrupted evaluation), marked
    `"partial": true` with `n_episodes_planned`; full walls count the bricks placed so far."""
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


# --- Tables ----------------------------------------------------------------------------------
def _pct(x):
    return "n/a" if x is None else f"{100 * x:.1f}%"


def _num(x, scale=1.0, fmt="{:.2f}"):
    return "n/a" if x is None else fmt.format(scale * x)


_ROWS = (
    ("designs", lambda b: str(b["n_designs"])),
    ("episodes", lambda b: str(b["n_episodes"])),
    ("success (0.15 m, 7 deg)", lambda b: _pct(b["success_rate"])),
    ("strict (10 mm, 2 deg)", lambda b: _pct(b["success_rate_strict"])),
    ("settled success", lambda b: _pct(b["settled_success_rate"])),
    ("settled strict", lambda b: _pct(b.get("settled_success_rate_strict"))),
    ("collision", lambda b: _pct(b["collision_rate"])),
    ("timeout", lambda b: _pct(b.get("timeout_rate"))),
    ("position error median [mm]", lambda b: _num(b["position_error_m"]["median"], 1e3)),
    ("position error p90 [mm]", lambda b: _num(b["position_error_m"]["p90"], 1e3)),
    ("angle error median [deg]", lambda b: _num(b["orientation_error_deg"]["median"])),
    ("angle error p90 [deg]", lambda b: _num(b["orientation_error_deg"]["p90"])),
)
_WALL_ROWS = (
    ("walls completed", lambda b: _pct(b.get("walls_completed_rate"))),
    ("walls completed, strict", lambda b: _pct(b.get("walls_completed_rate_strict"))),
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
        rows.append((f"{t} success", lambda r, t=t: _pct(r["per_template"][t]["success_rate"])))
        rows.append(
            (f"{t} strict", lambda r, t=t: _pct(r["per_template"][t]["success_rate_strict"]))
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


# --- Pictures --------------------------------------------------------------------------------
_HIGHLIGHT = (0.95, 0.8, 0.15)  # the episode's brick
_SKY = (0.62, 0.74, 0.86)
_HIDDEN = np.array([0.0, 0.0, -50.0])  # unplaced wall bricks: far below the floor


def wall_camera(wall_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position, camera-to-world rotation) of an oblique view of a wall from outside the cell,
    the robot behind it (a `video.View` per wall; its pose is traced, so one compile serves all)."""
    centre = wall_pos.mean(axis=0) + np.array([0.0, 0.0, 0.1])
    out = np.array([centre[0], centre[1], 0.0])
    out /= max(np.linalg.norm(out), 1e-6)
    side = np.array([-out[1], out[0], 0.0])
    eye = centre + 1.4 * out - 0.7 * side + np.array([0.0, 0.0, 1.0])
    return video.View(eye=tuple(eye), target=tuple(centre)).pose()


class SceneRenderer:
    """RGB images of scene states (qpos + wall poses) from any viewpoint: MuJoCo kinematics on
    the host, the env's JAX ray caster for the pixels (jitted over a fixed batch of frames)."""

    def __init__(self, size: int, fovy_deg: float = 55.0, batch: int = 8):
        self.model = model.load_model()
        self.data = mujoco.MjData(self.model)
        self.ids = model.scene_ids(self.model)
        self.key = self.model.key(model.POST_PICK_KEY).id
        scene = video.video_scene(self.model)
        held = list(np.asarray(scene.geom_ids)).index(self.ids.brick_held_geom)
        scene = scene.replace(rgb=scene.rgb.at[held].set(jnp.asarray(_HIGHLIGHT)))
        rays = render.camera_rays(size, size, fovy_deg)
        self.batch = batch
        self._render = jax.jit(
            jax.vmap(
                lambda xpos, xmat, cp, cx: render.render_rgbd(scene, rays, xpos, xmat, cp, cx)[0]
            )
        )

    def poses(self, qpos, wall_pos, wall_quat, n_placed: int):
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetDataKeyframe(m, d, self.key)
        d.qpos[:] = qpos
        for i, row in enumerate(ids.wall_mocap):
            d.mocap_pos[row] = wall_pos[i] if i < n_placed else _HIDDEN + [i, 0.0, 0.0]
            d.mocap_quat[row] = wall_quat[i]
        mujoco.mj_kinematics(m, d)
        return d.geom_xpos.copy(), d.geom_xmat.reshape(-1, 3, 3).copy()

    def render(self, frames) -> np.ndarray:
        """frames: list of (qpos, wall_pos, wall_quat, n_placed, cam_pos, cam_xmat) ->
        uint8 (n, H, W, 3)."""
        out = []
        for start in range(0, len(frames), self.batch):
            part = frames[start : start + self.batch]
            poses = [self.poses(*f[:4]) for f in part]
            args = [
                np.stack(x)
                for x in zip(
                    *[(*p, f[4], f[5]) for p, f in zip(poses, part, strict=True)], strict=True
                )
            ]
            n = len(part)
            args = [_pad(a.astype(np.float32), self.batch) for a in args]
            rgb = np.asarray(self._render(*args))[:n]
            sky = np.all(rgb <= 0.0, axis=-1, keepdims=True)  # no geom hit: above the horizon
            rgb = np.where(sky, np.asarray(_SKY, np.float32), rgb)
            out.append(np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8))
        return np.concatenate(out) if out else np.zeros((0, 1, 1, 3), np.uint8)


def settled_label(m: dict) -> bool:
    """Whether an episode's settled errors mean anything: the brick was placed (success), then
    released and left to settle (mjx); after a collision or a time-out nothing settled."""
    return not np.isnan(m["settled_success"]) and m["success"] > 0


def snapshot_frames(ev: Evaluation, n: int):
    """(frames, titles) of the final placements to show: per-brick episodes by `showcase`, or
    the finished walls (full wall)."""
    ep, (wall_pos, wall_quat) = ev.episodes, ev.walls
    frames, titles = [], []
    if ev.placed is None:
        picks = showcase(ep.design, ep.brick, n)
    else:  # each wall's last episode: its settled bricks plus the last brick's end pose
        last = {}
        for e, d in enumerate(ep.design):
            last[int(d)] = e
        picks = [last[d] for d in sorted(last)][:n]
    for e in picks:
        d, k = int(ep.design[e]), int(ep.brick[e])
        eye, rot = wall_camera(designs.brick_targets(ev.designs[d])[0])
        frames.append((ep.final_qpos[e], wall_pos[d], wall_quat[d], k, eye, rot))
        m = {f: ep.metrics[f][e] for f in EPISODE_FIELDS}
        verdict = (
            "success"
            if m["success"] > 0
            else ("collision" if m["collision"] > 0 else "timeout" if m["timeout"] > 0 else "fail")
        )
        head = f"wall {d} ({ev.designs[d].template[:3]}), " + (
            f"{ev.placed[d]}/18 placed" if ev.placed is not None else f"brick {k}"
        )
        settled = (
            f"; settled {1e3 * m['settled_position_error']:.0f} mm, "
            f"{m['settled_angle_error_deg']:.1f} deg"
            if settled_label(m)
            else ""
        )
        titles.append(
            f"{head}\n{verdict} {1e3 * m['position_error']:.0f} mm, "
            f"{m['angle_error_deg']:.1f} deg{settled}"
        )
    return frames, titles


def video_frames(ev: Evaluation, n: int, stride: int = 1) -> list[tuple[str, list]]:
    """(name, frames) per recorded video: one episode each, or one whole wall (full wall)."""
    ep, (wall_pos, wall_quat) = ev.episodes, ev.walls
    groups: dict[str, list[int]] = {}
    for e in sorted(ep.traj):
        d, k = int(ep.design[e]), int(ep.brick[e])
        name = f"wall{d:03d}" if ev.placed is not None else f"wall{d:03d}_brick{k:02d}"
        groups.setdefault(name, []).append(e)
    videos = []
    for name, eps in list(groups.items())[:n]:
        frames = []
        for e in eps:
            d, k = int(ep.design[e]), int(ep.brick[e])
            eye, rot = wall_camera(designs.brick_targets(ev.designs[d])[0])
            frames += [(q, wall_pos[d], wall_quat[d], k, eye, rot) for q in ep.traj[e][::stride]]
        videos.append((name, frames))
    return videos


def plot_report(ev: Evaluation, out: Path) -> None:
    """Error distributions (position, orientation) and success per template, one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep, report = ev.episodes, ev.report
    templates = np.array([ev.designs[d].template for d in ep.design])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, key, scale, unit, tols in (
        (
            axes[0],
            "position_error",
            1e3,
            "mm",
            (reward.STRICT_POSITION_M * 1e3, reward.SUCCESS_POSITION_M * 1e3),
        ),
        (
            axes[1],
            "angle_error_deg",
            1.0,
            "deg",
            (reward.STRICT_ANGLE_DEG, reward.SUCCESS_ANGLE_DEG),
        ),
    ):
        values = np.maximum(ep.metrics[key] * scale, 1e-3)
        bins = np.logspace(-3, np.log10(max(values.max(), 10.0)) + 0.1, 40)
        for t in designs.TEMPLATES:
            if np.any(templates == t):
                ax.hist(values[templates == t], bins=bins, alpha=0.6, label=t)
        for tol, style in zip(tols, (":", "--"), strict=True):
            ax.axvline(tol, color="k", ls=style, lw=1)
        ax.set_xscale("log")
        ax.set_xlabel(
            f"{key.replace('_deg', '').replace('_', ' ')} at episode end [{unit}]"
            "  (dotted: strict, dashed: paper)"
        )
        ax.set_ylabel("episodes")
        ax.legend()
    names = ("success_rate", "success_rate_strict", "settled_success_rate", "collision_rate",
             "timeout_rate")
    width = 0.38
    x = np.arange(len(names))
    for i, t in enumerate(designs.TEMPLATES):
        block = report["per_template"][t]
        vals = [np.nan if block[k] is None else block[k] for k in names]
        bars = axes[2].bar(
            x + (i - 0.5) * width, vals, width, label=f"{t} ({block['n_episodes']} ep.)"
        )
        axes[2].bar_label(bars, fmt="%.2f", fontsize=7)
    axes[2].set_xticks(x, ["success", "strict", "settled", "collision", "timeout"])
    axes[2].set_ylim(0, 1.1)
    axes[2].legend(fontsize=8)
    axes[2].set_title("per template")
    fig.suptitle(
        f"{report['policy']} on {report['n_designs']} designs, "
        f"{report['n_episodes']} episodes: success {_pct(report['success_rate'])}, "
        f"strict {_pct(report['success_rate_strict'])}"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def plot_snapshots(images: np.ndarray, titles: Sequence[str], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(4, len(images))
    rows = math.ceil(len(images) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, im, t in zip(axes.flat, images, titles, strict=False):
        ax.imshow(im)
        ax.set_title(t, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def write_outputs(ev: Evaluation, cfg: EvalConfig, out: Path, log=print) -> list[Path]:
    """report JSON at `out`; beside it <stem>_config.json, <stem>_errors.png,
    <stem>_snapshots.png and <stem>_<video>.gif / .png. Returns the paths written."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.parent / out.stem
    written = [out, Path(f"{stem}_config.json"), Path(f"{stem}_errors.png")]
    checkpoint.save_json(out, ev.report)
    checkpoint.save_json(written[1], dataclasses.asdict(cfg))
    plot_report(ev, written[2])
    renderer = None
    if cfg.snapshots or cfg.video:
        log(f"[eval] drawing {cfg.snapshots} snapshots and {cfg.video} videos at "
            f"{cfg.snapshot_size} px")
        renderer = SceneRenderer(cfg.snapshot_size)
    if cfg.snapshots:
        frames, titles = snapshot_frames(ev, cfg.snapshots)
        path = Path(f"{stem}_snapshots.png")
        plot_snapshots(
            renderer.render(frames),
            titles,
            path,
            f"final placements: {ev.report['policy']} (yellow: the episode's brick)",
        )
        written.append(path)
    for name, frames in video_frames(ev, cfg.video, stride=2 if cfg.full_wall else 1):
        images = renderer.render(frames)
        gif, strip = Path(f"{stem}_{name}.gif"), Path(f"{stem}_{name}.png")
        # one frame per control step (every second one for a whole wall), in real time
        frame_ms = 1e3 * contract.CONTROL_DT * (2 if cfg.full_wall else 1)
        video.write_gif(images, gif, fps=1e3 / frame_ms)
        video.write_strip(images, strip, ncols=8, max_frames=16)
        written += [gif, strip]
        log(f"[eval] video {gif} ({len(images)} frames)")
    return written


def default_out(cfg: EvalConfig, policy: Policy, designs_file: str | Path | None) -> Path:
    """Where a report goes by default: <run_dir>/eval/report[_<designs>][_full_wall]
    [_pybullet].json, run_dir being the checkpoint's run, or runs/<policy> for expert/random."""
    run_dir = policy.run_dir if policy.run_dir is not None else Path("runs") / policy.source
    name = "report"
    if designs_file is not None:
        name += f"_{Path(designs_file).stem}"
    if cfg.full_wall:
        name += "_full_wall"
    if cfg.backend == "pybullet":
        name += "_pybullet"
        if _proxy_image(cfg, policy):
            name += "_proxy_image"
    return Path(run_dir) / "eval" / f"{name}.json"
