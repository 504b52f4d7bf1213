"""The MJX backend: the batched env with `EnvConfig(auto_reset=False, settle_steps=...)`, episodes
in chunks of `worlds` worlds (the last one padded to the same shape). One jitted
`lax.while_loop` over control steps runs a chunk until every world is done; a world's state is
frozen at its first `done`, so its metrics are those of its episode. The policy is picked inside
the program by `lax.switch` (expert | random | network), so all three sources run the same
compiled program (the env step is what costs compile time: 60-100 s on a CPU). The arm and brick
joint positions of every step are recorded too (5 MB at 1,024 worlds): videos are rendered from
them afterwards.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from bricklax import distributed, runtime
from bricklax.evaluation.cases import episode_cases, episode_keys, showcase, wall_reset_keys
from bricklax.evaluation.config import EvalConfig, parse_image
from bricklax.evaluation.episodes import (
    EPISODE_FIELDS,
    Episodes,
    Progress,
    merge_processes,
    pad,
    process_share,
)
from bricklax.evaluation.policy import Policy, placeholder_params
from bricklax.expert import BatchedExpert
from bricklax.learn import networks
from bricklax.sim import as_built, cell, designs, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import step_batch

_BRANCH = {"expert": 0, "random": 1, "trained": 2}  # lax.switch index of each policy source


class Outcome(NamedTuple):
    """One chunk of episodes, after every world is done (host arrays after device_get)."""

    metrics: dict  # episode metrics (n,) at each world's first done
    done: jax.Array  # (n,) bool
    traj: jax.Array  # (T + 1, n, nq) joint positions, [0] at reset, frozen after done
    brick_pos: jax.Array  # (n, 3) final pose of the episode's brick (where it settled)
    brick_quat: jax.Array  # (n, 4)
    steps: jax.Array  # control steps the loop ran


def ablate_image(obs: dict, image: str, camera_names=("static",)) -> dict:
    """The batched observation with its images as `EvalConfig.image` says, camera by camera
    (`config.parse_image`): rendered (as they are), blank (zeros) or shuffled (each world gets
    the next world's image of the batch). `camera_names`: the image's cameras in channel order
    (4 RGB-D channels each); naming a camera the image does not hold is an error."""
    choices = parse_image(image)
    for camera, choice in choices.items():
        if choice != "rendered" and camera not in camera_names and "=" in image:
            raise ValueError(f"image = {image!r} names the {camera} camera, which this "
                             f"policy's image does not hold (it has {', '.join(camera_names)})")
    if all(choices[c] == "rendered" for c in camera_names):
        return obs
    parts = []
    for i, camera in enumerate(camera_names):
        part = obs["image"][..., 4 * i:4 * (i + 1)]
        if choices[camera] == "blank":
            part = jnp.zeros_like(part)
        elif choices[camera] == "shuffled":
            part = jnp.roll(part, 1, axis=0)
        parts.append(part)
    return {**obs, "image": parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=-1)}


def make_policy_fn(env: E.BrickEnv, module: networks.PolicyNetwork | None = None,
                   image: str = "rendered"):
    """fn(branch, params, key, states) -> actions (n, 6): expert, random or network `module`
    (default `networks.policy_module()`), chosen by `branch` (`_BRANCH`) inside one program;
    the network sees the images as `image` says (`ablate_image`), the expert reads the
    state."""
    expert = BatchedExpert(env)
    module = module or networks.policy_module()
    branches = (
        lambda params, key, states: expert(states),
        lambda params, key, states: rollout.random_policy(key, states),
        lambda params, key, states: networks.apply_policy(
            params, ablate_image(states.obs, image, env.sensor.camera_names), module),
    )

    def act(branch, params, key, states):
        return jax.lax.switch(branch, branches, params, key, states).astype(jnp.float32)

    return act


def make_episode_runner(env: E.BrickEnv, n_steps: int,
                        module: networks.PolicyNetwork | None = None, image: str = "rendered"):
    """The jitted episode loop: (branch, params, key, states) -> Outcome. Steps every world
    until all are done (at most `n_steps`), freezing each world at its first done."""
    act = make_policy_fn(env, module, image)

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
            new = step_batch(env, states, act(branch, params, k_act, states))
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
    """Jitted batched `reset_to` with explicit wall poses (targets, or where bricks settled).
    With the wall as built, single bricks (`setout` None) stand in the laid wall that each
    episode's key draws, and a whole wall's (`setout` (n, 3) given) where they settled."""
    if not env.config.uncertainty.wall:
        return jax.jit(jax.vmap(
            lambda key, p, k, wp, wq, setout=None: env.reset_to(key, p, k, (wp, wq))))
    single = jax.jit(jax.vmap(lambda key, p, k: env.reset_to(key, p, k)))
    whole = jax.jit(jax.vmap(
        lambda key, p, k, wp, wq, setout: env.reset_to(key, p, k, (wp, wq), setout)))

    def reset(key, p, k, wp, wq, setout=None):
        return single(key, p, k) if setout is None else whole(key, p, k, wp, wq, setout)

    return reset


def wall_setouts(env: E.BrickEnv, seed: int, n_designs: int):
    """(D, 3) the set-out error of each whole wall (the same for all its bricks), from the
    evaluation's seed; zeros where the wall is not drawn as built."""
    if not env.config.uncertainty.wall:
        return None
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 0x5E7)
    keys = jax.random.split(key, n_designs)
    return np.asarray(jax.vmap(lambda k: as_built.draw_setout(k, env.config.uncertainty))(keys))


def _episode_rows(out, take: np.ndarray) -> dict[str, np.ndarray]:
    rows = {k: np.asarray(out.metrics[k], np.float64)[take] for k in EPISODE_FIELDS}
    # the env reads the strict test at the episode's last step even when it timed out (brick
    # within 10 mm / 2 deg but still moving): strict success is a success first
    rows["strict_success"] = rows["strict_success"] * rows["success"]
    return rows


def _trajectory(out, j: int) -> np.ndarray:
    steps = int(out.metrics["episode_steps"][j])
    return np.asarray(out.traj[: steps + 1, j])


def _compile_chunk(run, args, log, engine: str):
    """The episode loop compiled for the chunk shape of `args`, announced and timed."""
    return runtime.compile_timed(
        run, args, "the evaluation's episode loop", "1-2", log, "[eval]", engine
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
    # several processes: each runs its share of the chunks, then they merge (the same episodes,
    # keys and chunk shapes as one process, so the same numbers)
    mine = process_share(n_chunks)
    if jax.process_count() > 1:
        progress.planned = sum(min(chunk, n_ep - c * chunk) for c in mine)
    metrics = {k: np.zeros(n_ep) for k in EPISODE_FIELDS}
    final_qpos = np.zeros((n_ep, env.mj_model.nq), np.float32)
    traj = {}
    key = jax.random.PRNGKey(cfg.seed)
    keys = episode_keys(cfg.seed, n_ep)  # per episode, whatever its chunk (the PyBullet runner's)
    for c in mine:
        t0 = time.perf_counter()
        ids = np.arange(c * chunk, min((c + 1) * chunk, n_ep))
        d, b = pad(design_idx[ids], chunk), pad(brick_idx[ids], chunk)
        k_run = jax.random.split(jax.random.fold_in(key, c))[1]
        states = reset(pad(keys[ids], chunk), params5[d], b, wall_pos[d], wall_quat[d])
        if c == mine[0]:
            run = _compile_chunk(run, (branch, params, k_run, states), log, env.engine_name)
            progress.mark_compiled()
            t0 = time.perf_counter()
        out = jax.device_get(run(branch, params, k_run, states))
        take = np.arange(len(ids))
        rows = _episode_rows(out, take)
        final = np.asarray(out.traj[int(out.steps), take])
        for k in EPISODE_FIELDS:
            metrics[k][ids] = rows[k]
        final_qpos[ids] = final
        progress.add(design_idx[ids], brick_idx[ids], rows, final)
        for j, e in enumerate(ids):
            if int(e) in recorded:
                traj[int(e)] = _trajectory(out, j)
        log(
            f"[eval] {progress.line()} | chunk {c + 1}/{n_chunks}: {len(ids)} episodes, "
            f"{int(out.steps)} steps, {time.perf_counter() - t0:.1f} s"
        )
    if jax.process_count() > 1:
        # a process with fewer chunks waits here, not in the gather (gloo's 30 s)
        distributed.wait_for_all("eval: every chunk run")
        owner = (np.arange(n_ep) // chunk) % jax.process_count()
        metrics, final_qpos, traj = merge_processes(
            owner, metrics, final_qpos, traj, sorted(recorded), cfg.episode_steps + 1)
    episodes = Episodes(design_idx, brick_idx, metrics, final_qpos, traj)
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
    setouts = wall_setouts(env, cfg.seed, n_d)
    placed = np.zeros(n_d, np.int32)
    alive = np.ones(n_d, bool)
    recorded_walls = set(range(min(cfg.video, n_d)))
    per_episode = []  # (design, brick, rows-of-one, final qpos, traj or None)

    chunk = min(cfg.worlds, n_d)
    n_chunks = math.ceil(n_d / chunk)
    key = jax.random.PRNGKey(cfg.seed)
    reset_keys = wall_reset_keys(cfg.seed, n_d, chunk)  # the per-episode file's keys too
    for c in range(n_chunks):
        ids = np.arange(c * chunk, min((c + 1) * chunk, n_d))
        d = pad(ids, chunk)
        for k in range(n_b):
            live = alive[ids]
            if not live.any():
                progress.planned -= int((n_b - k) * len(ids))  # those walls stopped early
                break
            t0 = time.perf_counter()
            k_run = jax.random.split(jax.random.fold_in(key, c * n_b + k))[1]
            bricks = np.full(chunk, k, np.int32)
            states = reset(
                reset_keys[c, k], params5[d], bricks, wall_pos[d], wall_quat[d],
                None if setouts is None else setouts[d],
            )
            if c == 0 and k == 0:
                run = _compile_chunk(run, (branch, params, k_run, states), log, env.engine_name)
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
    trained = policy.source == "trained"
    size = policy.image_size if trained else cfg.image_size
    env_cfg = dataclasses.replace(cfg.env, image_height=size, image_width=size,
                                  cameras=policy.cameras if trained else cfg.env.cameras)
    env = E.BrickEnv(design_list, env_cfg)
    params = policy.params if trained else placeholder_params(env.observation_size["image"])
    branch = jnp.int32(_BRANCH[policy.source])
    runner = make_episode_runner(env, cfg.episode_steps, policy.module(), cfg.image)
    return env, make_reset(env), runner, branch, params
