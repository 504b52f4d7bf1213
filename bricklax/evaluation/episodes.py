"""What the runners return and share: the per-episode table, the finished evaluation, chunk sizes
and the progress lines of a long run.
"""

from __future__ import annotations

import math
import threading
import time
from typing import NamedTuple

import numpy as np

from bricklax import runtime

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
    "release_height",
    "settle_rise",
    "still_moving",
)


def pad(x: np.ndarray, size: int) -> np.ndarray:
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


# world steps a second of an evaluation on 2 CPU cores, by engine (the expert, 64 x 64 images,
# physics contacts): MJX about 40 at 16-32 worlds, the batch helping little past 16; native
# MuJoCo about 1,100 at 64 worlds (benchmarks/RESULTS.md)
CPU_WORLD_STEPS_PER_S = {"mjx": 40.0, "native": 1000.0}


CPU_CHUNK_S = 30.0  # the longest a CPU chunk should take: a progress line at least every minute


GPU_WORLDS = 1024


def default_worlds(platform: str, episode_steps: int, engine: str = "mjx") -> int:
    """Worlds per chunk when --worlds is not given: 1,024 on an accelerator; on a CPU the
    largest power of two whose chunk of `episode_steps` control steps on `engine` takes at
    most CPU_CHUNK_S (MJX: 16 at the default 74 steps; native: 256), so progress is reported
    often and Ctrl-C loses little."""
    if platform != "cpu":
        return GPU_WORLDS
    rate = CPU_WORLD_STEPS_PER_S.get(engine, CPU_WORLD_STEPS_PER_S["mjx"])  # pybullet: unused
    fit = rate * CPU_CHUNK_S / max(episode_steps, 1)
    return 2 ** max(0, int(math.floor(math.log2(max(fit, 1.0)))))


def cpu_time_hint(n_episodes: int, episode_steps: int, full_wall: bool,
                  engine: str = "mjx") -> str | None:
    """A line for a long CPU evaluation: its expected length (every episode to the limit, at
    CPU_WORLD_STEPS_PER_S of `engine`) and a smaller command; None when it takes under ten
    minutes."""
    seconds = n_episodes * episode_steps / CPU_WORLD_STEPS_PER_S[engine]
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
                f" | success {pct(float(ep.metrics['success'].mean()))}, strict "
                f"{pct(float(strict.mean()))} so far"
            )
        if self.compiled_at is not None:
            text += " | " + runtime.format_eta(
                done - self.compiled_done, self.planned - self.compiled_done,
                time.perf_counter() - self.compiled_at,
            )
        return text


class Evaluation(NamedTuple):
    report: dict
    episodes: Episodes
    designs: list
    walls: tuple  # (D, 18, 3), (D, 18, 4): targets, or where bricks settled (full wall)
    placed: np.ndarray | None


def pct(x) -> str:
    """A rate as a percentage for the console, "n/a" for None."""
    return "n/a" if x is None else f"{100 * x:.1f}%"


def process_share(n_chunks: int) -> list[int]:
    """The chunks this process runs: every `jax.process_count()`-th, from its index (all of
    them in a single process)."""
    import jax

    return list(range(jax.process_index(), n_chunks, jax.process_count()))


def merge_processes(owner: np.ndarray, metrics: dict[str, np.ndarray], final_qpos: np.ndarray,
                    traj: dict[int, np.ndarray], recorded: list[int], max_len: int):
    """Every process's episodes, on every process: (metrics, final_qpos, traj) in episode order.

    Each process passes full-size arrays holding its own episodes (the rest anything) and
    `owner`, the process that ran each episode; `recorded` are the episode ids whose
    trajectories (at most `max_len` rows) the videos need. One `process_allgather` moves them
    (no shared filesystem needed), and each episode is read from its owner's copy, so the
    values are those the owner computed, bit for bit: every field is a float32 on the device
    (steps and flags are small integers), so float32 carries it exactly."""
    from jax.experimental import multihost_utils

    nq = final_qpos.shape[1]
    paths = np.zeros((len(recorded), max_len, nq), np.float32)
    lengths = np.zeros(len(recorded), np.int32)
    for i, e in enumerate(recorded):
        if e in traj:
            lengths[i] = len(traj[e])
            paths[i, : lengths[i]] = traj[e]
    local = {"metrics": {k: v.astype(np.float32) for k, v in metrics.items()},
             "final_qpos": final_qpos.astype(np.float32), "paths": paths, "lengths": lengths}
    every = multihost_utils.process_allgather(local)  # a leading axis of processes
    rows = np.arange(len(owner))
    metrics = {k: np.asarray(v)[owner, rows].astype(np.float64)
               for k, v in every["metrics"].items()}
    final_qpos = np.asarray(every["final_qpos"])[owner, rows]
    paths, lengths = np.asarray(every["paths"]), np.asarray(every["lengths"])
    traj = {}
    for i, e in enumerate(recorded):
        p = owner[e]
        traj[e] = paths[p, i, : lengths[p, i]]
    return metrics, final_qpos, traj
