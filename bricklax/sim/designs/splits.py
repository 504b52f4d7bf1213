"""The four named splits of the design space, how far apart they lie, and how much a split's
brick targets repeat the training pool's.

Each split is drawn by `sampling.sample_designs` from a seed of its own (offsets of the
training seed, so that `seed` moves all four together):

    train   seed            the training pool (DAgger and SAC draw their walls from it)
    test    seed + 10_000   the unseen test: `eval.py --unseen N`, reported once per policy
    val     seed + 20_000   the validation split: levers and presets are chosen on it
    fresh   seed + 30_000   a second unseen test, drawn after the first was used

The test split only excludes exact repeats of a training design (its definition since the
first release, kept so that its figures stay comparable). The validation and the fresh split
keep a minimum distance `MIN_DISTANCE` in the normalised design space (`space.normalize_params`:
each parameter mapped to [-1, 1]) from every training design; the validation split keeps it
from the test split's `TEST_REFERENCE_SIZE` designs too, so that a choice made on it does not
also tune the test. `target_overlap` measures what those distances mean for the bricks: the
share of a split's brick targets that some training target matches within the strict
tolerance on the same course.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np

from bricklax.sim import cell
from bricklax.sim.designs.layout import brick_targets, brick_yaws, reachable
from bricklax.sim.designs.sampling import Sample, sample_designs
from bricklax.sim.designs.space import Design, normalize_params

SEED_UNSEEN = 10_000
SPLITS = ("test", "val", "fresh")  # what eval.py can evaluate (train is the training pool)
SEED_OFFSETS = {"train": 0, "test": SEED_UNSEEN, "val": 20_000, "fresh": 30_000}
# Euclidean, in the normalised 5-D space: about 40% of the test split's median distance to its
# nearest training design (0.36); 5.5% of the test split's designs lie nearer than this
MIN_DISTANCE = 0.15
TEST_REFERENCE_SIZE = 200  # the test split the validation split stays away from (--unseen 200)

Reachable = Callable[[Design], bool] | None


def training_pool(
    n_per_template: int = 100,
    seed: int = 0,
    reachable: Reachable = reachable,
) -> Sample:
    """The training designs: n_per_template of each template, alternating."""
    return sample_designs(2 * n_per_template, seed=seed, reachable=reachable)


def unseen_split(
    n: int,
    seed: int = 0,
    template: str | None = None,
    n_train_per_template: int = 100,
    reachable: Reachable = reachable,
) -> Sample:
    """Held-out designs (the test split): drawn from seed + 10_000, none equal to (within
    1e-9) a design of `training_pool(n_train_per_template, seed)`."""
    train = training_pool(n_train_per_template, seed=seed, reachable=reachable).designs
    return sample_designs(
        n, seed=seed + SEED_UNSEEN, template=template, reachable=reachable, exclude=train
    )


def normalized(ds: Iterable[Design]) -> np.ndarray:
    """(n, 5) design parameters in the normalised space of the policy state."""
    return np.asarray([normalize_params(d.params) for d in ds], np.float64).reshape(-1, 5)


def nearest_distance(ds: Sequence[Design], others: Sequence[Design]) -> np.ndarray:
    """(len(ds),) Euclidean distance, normalised space, from each design to the nearest of
    `others` (inf when there are none)."""
    a, b = normalized(ds), normalized(others)
    if len(b) == 0:
        return np.full(len(a), np.inf)
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min(axis=1)


def _far_split(n: int, seed: int, keep_away: Sequence[Design], template: str | None,
               reachable: Reachable, min_distance: float) -> Sample:
    away = normalized(keep_away)

    def accept(design: Design) -> bool:
        if reachable is not None and not reachable(design):
            return False
        d = np.sqrt(((away - normalize_params(design.params)) ** 2).sum(-1))
        return bool(d.size == 0 or d.min() >= min_distance)

    return sample_designs(n, seed=seed, template=template, reachable=accept, max_rounds=1000)


def validation_split(n: int, seed: int = 0, template: str | None = None,
                     n_train_per_template: int = 100, reachable: Reachable = reachable,
                     min_distance: float = MIN_DISTANCE) -> Sample:
    """The validation split: drawn from seed + 20_000, every design at least `min_distance`
    from each training design and each of the test split's first TEST_REFERENCE_SIZE designs
    (`Sample.rejected` counts the unreachable and the too-near draws together)."""
    train = training_pool(n_train_per_template, seed=seed, reachable=reachable).designs
    test = unseen_split(TEST_REFERENCE_SIZE, seed=seed,
                        n_train_per_template=n_train_per_template, reachable=reachable).designs
    return _far_split(n, seed + SEED_OFFSETS["val"], train + test, template, reachable,
                      min_distance)


def fresh_split(n: int, seed: int = 0, template: str | None = None,
                n_train_per_template: int = 100, reachable: Reachable = reachable,
                min_distance: float = MIN_DISTANCE) -> Sample:
    """A second unseen test: drawn from seed + 30_000, every design at least `min_distance`
    from each training design."""
    train = training_pool(n_train_per_template, seed=seed, reachable=reachable).designs
    return _far_split(n, seed + SEED_OFFSETS["fresh"], train, template, reachable,
                      min_distance)


def split_designs(split: str, n: int, seed: int = 0, n_train_per_template: int = 100,
                  template: str | None = None) -> Sample:
    """The n designs of a named split ("test", "val" or "fresh")."""
    draw = {"test": unseen_split, "val": validation_split, "fresh": fresh_split}.get(split)
    if draw is None:
        raise ValueError(f"split {split!r} is not one of {', '.join(SPLITS)}")
    return draw(n, seed=seed, template=template, n_train_per_template=n_train_per_template)


def _course_targets(ds: Sequence[Design]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.concatenate([brick_targets(d)[0] for d in ds]).reshape(-1, 3)
    yaw = np.concatenate([brick_yaws(d) for d in ds])
    course = np.tile(np.arange(cell.N_WALL_BRICKS) // cell.BRICKS_PER_COURSE, len(ds))
    return pos, yaw, course


def target_matched(ds: Sequence[Design], train: Sequence[Design],
                   position_m: float | None = None,
                   angle_deg: float | None = None) -> np.ndarray:
    """(len(ds), N_WALL_BRICKS) bool: whether a brick target of `train` on the same course
    matches each brick target of `ds` within `position_m` and `angle_deg` of yaw (a brick is
    the same under a half turn); None: the strict tolerance (`reward.STRICT_POSITION_M`,
    `reward.STRICT_ANGLE_DEG`)."""
    from bricklax.sim import reward  # here: reward brings JAX, which loading designs needs not

    position_m = reward.STRICT_POSITION_M if position_m is None else position_m
    angle_deg = reward.STRICT_ANGLE_DEG if angle_deg is None else angle_deg
    p, y, c = _course_targets(ds)
    q, z, k = _course_targets(train)
    hit = np.zeros(len(p), bool)
    for course in np.unique(c):
        a, b = np.flatnonzero(c == course), np.flatnonzero(k == course)
        near = np.linalg.norm(p[a, None, :] - q[None, b, :], axis=-1) <= position_m
        dyaw = np.abs((y[a, None] - z[None, b] + np.pi / 2) % np.pi - np.pi / 2)
        hit[a] = (near & (dyaw <= np.deg2rad(angle_deg))).any(axis=1)
    return hit.reshape(len(ds), cell.N_WALL_BRICKS)


def target_overlap(ds: Sequence[Design], train: Sequence[Design],
                   position_m: float | None = None,
                   angle_deg: float | None = None) -> float:
    """The share of the brick targets of `ds` that a training target matches
    (`target_matched`, whose tolerance None stands for): how much of a split the training
    walls already hold, brick for brick."""
    return float(target_matched(ds, train, position_m, angle_deg).mean())
