"""The episodes of an evaluation: its designs (the unseen split or a user's file) and the (design,
brick) pairs drawn from them.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from bricklax.evaluation.config import EvalConfig
from bricklax.sim import cell, designs
from bricklax.sim.designs import splits


def eval_designs(cfg: EvalConfig, designs_file: str | Path | None = None) -> list[designs.Design]:
    """The designs to evaluate: a user's JSON file (validated, one-line errors), or the first
    `n_designs` of the config's split (linear and curvilinear alternating)."""
    if designs_file is None:
        if cfg.split == "file":
            raise ValueError("split = 'file' needs a designs file (eval.py --designs FILE.json)")
        return list(splits.split_designs(
            cfg.split, cfg.n_designs, seed=cfg.split_seed,
            n_train_per_template=cfg.train_designs_per_template).designs)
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


def episode_keys(seed: int, n_episodes: int) -> np.ndarray:
    """(n, 2) uint32: each episode's reset key, `fold_in(PRNGKey(seed), e)` for episode e, so
    that an episode is drawn the same (its grasp offset: `grasp.episode_draw`) whatever the
    chunk it runs in, by the MJX runner and the PyBullet one alike."""
    base = jax.random.PRNGKey(seed)
    return np.asarray(jax.vmap(lambda e: jax.random.fold_in(base, e))(np.arange(n_episodes)))


def wall_reset_keys(seed: int, n_designs: int, chunk: int) -> np.ndarray:
    """(n_chunks, 18, chunk, 2) uint32: the reset keys of whole walls, built `chunk` designs at a
    time: brick k of chunk c draws from the first half of `split(fold_in(PRNGKey(seed), c * 18 +
    k))`, split once per world (padded worlds included), so design c * chunk + j gets row j.
    Unlike the per-brick keys they depend on the chunk size (`worlds`)."""
    n, base = cell.N_WALL_BRICKS, jax.random.PRNGKey(seed)
    n_chunks = -(-n_designs // chunk)
    out = np.zeros((n_chunks, n, chunk, 2), np.uint32)
    for c in range(n_chunks):
        for k in range(n):
            k_reset = jax.random.split(jax.random.fold_in(base, c * n + k))[0]
            out[c, k] = np.asarray(jax.random.split(k_reset, chunk))
    return out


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
