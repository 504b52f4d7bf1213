"""The paper's shaped placement reward and its success tests, as pure functions of poses.

Written in jax.numpy so the MJX environment and the PyBullet reference import the same code.
Poses are positions (..., 3) in metres and unit quaternions (..., 4) in (w, x, y, z) order.

Orientation error: the rotation vector of R_target^T R_brick, i.e. the error about the target
brick's own x, y and z axes, in radians. A brick is the same box after a half turn about its
vertical axis, so the error is the smaller of the two readings (identity and Rz(pi)).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from bricklax.sim.rotations import quat_conjugate, quat_mul, quat_to_rotvec

ORIENTATION_SCALE = 0.35  # rad, the paper's exponential scale (eq. 2-3)
SUCCESS_POSITION_M = 0.15  # the paper's tolerance
SUCCESS_ANGLE_DEG = 7.0
STRICT_POSITION_M = 0.010  # construction-grade tolerance reported beside the paper's
STRICT_ANGLE_DEG = 2.0
SUCCESS_BONUS = 1.0
PRECISION_SCALE = 0.02  # m, the length scale of the precision term
REWARDS = ("paper", "precision", "placement")

# the box's symmetries as quaternions: identity and half turns about x, y, z
_BOX_SYMMETRIES = jnp.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


class PlacementError(NamedTuple):
    position: jnp.ndarray  # (...,) metres
    angles: jnp.ndarray  # (..., 3) absolute rotation error about the target's x, y, z, radians


def placement_error(pos, quat, target_pos, target_quat) -> PlacementError:
    """Position distance and per-axis orientation error of a brick pose against its target."""
    pos, quat = jnp.asarray(pos), jnp.asarray(quat)
    target_pos, target_quat = jnp.asarray(target_pos), jnp.asarray(target_quat)
    dist = jnp.linalg.norm(pos - target_pos, axis=-1)
    rel = quat_mul(quat_conjugate(target_quat), quat)[..., None, :]  # (..., 1, 4)
    # rel * s for each symmetry s: the brick's pose read through each of its twins
    errs = jnp.abs(quat_to_rotvec(quat_mul(rel, _BOX_SYMMETRIES)))  # (..., 4, 3)
    best = jnp.argmin(jnp.linalg.norm(errs, axis=-1), axis=-1)
    angles = jnp.take_along_axis(errs, best[..., None, None], axis=-2)[..., 0, :]
    return PlacementError(dist, angles)


def is_success(
    err: PlacementError, position_tol=SUCCESS_POSITION_M, angle_tol_deg=SUCCESS_ANGLE_DEG
):
    """The paper's success: position within tolerance and every axis within the angle tolerance."""
    return (err.position < position_tol) & jnp.all(err.angles < jnp.deg2rad(angle_tol_deg), axis=-1)


def is_strict_success(err: PlacementError):
    return is_success(err, STRICT_POSITION_M, STRICT_ANGLE_DEG)


def shaped_reward(err: PlacementError):
    """Eq. 1-4: r = -||p - p*|| + 0.5 (X + Y) + 0.5 Z with X = -(1 - exp(-dx / 0.35)), etc."""
    terms = -(1.0 - jnp.exp(-err.angles / ORIENTATION_SCALE))
    r_angle = 0.5 * (terms[..., 0] + terms[..., 1]) + 0.5 * terms[..., 2]
    return -err.position + r_angle


def placement_reward(err: PlacementError, placed):
    """Shaped reward plus the sparse +1 on the step that places the brick (`placed`: the env's
    episode-ending success, the pose in tolerance *and* the brick at rest). Not on every step
    inside the tolerance: that paid about +0.9 a step for hovering there, so a policy gained by
    never coming to rest (benchmarks/RESULTS.md, "The placing bonus")."""
    return shaped_reward(err) + SUCCESS_BONUS * jnp.asarray(placed).astype(err.position.dtype)


def precision_term(err: PlacementError):
    """-(1 - exp(-d / PRECISION_SCALE)): never positive (hovering near the mark earns nothing
    over placing), with a slope of 1 / PRECISION_SCALE = 50 per metre at the target, where the
    paper's -d has 1, so the last millimetres are worth something to an RL learner."""
    return -(1.0 - jnp.exp(-err.position / PRECISION_SCALE))


def step_reward(err: PlacementError, placed, kind: str = "paper"):
    """The env's reward: "paper" is eq. 1-4 plus the placing bonus (`placement_reward`),
    "precision" adds `precision_term`, "placement" is the bonus for a strict placement alone
    (sparse: +1 on the step that places the brick, at rest within the env's end rule, if it
    is within 10 mm / 2 deg there; 0 on every other step; the env adds the settled outcome)."""
    if kind not in REWARDS:
        raise ValueError(f"reward {kind!r} is not one of {REWARDS}")
    if kind == "placement":
        strict = jnp.asarray(placed) & is_strict_success(err)
        return SUCCESS_BONUS * strict.astype(err.position.dtype)
    r = placement_reward(err, placed)
    return r + precision_term(err) if kind == "precision" else r
