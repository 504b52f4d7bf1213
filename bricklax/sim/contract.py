"""The observation / action contract that the env, the networks, the expert, the evaluator and
the PyBullet reference share: the 17-d state's layout, the control step, the policy's joint
step and the joint normalisation.

The state (`STATE_DIM` floats): the 6 arm joints normalized over their ranges to [-1, 1], the
target brick's centre (m, world frame), its roll, pitch, yaw (rad), and the 5 design
parameters normalized by `designs.normalize_params`. An action is 6 joint-angle targets in the
same normalized units. The functions take `xp` (numpy or jax.numpy) so that the MJX side and
the NumPy side compute the same numbers with one formula.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell

STATE_DIM = 17
ACTION_DIM = 6
JOINTS = slice(0, 6)
TARGET_POS = slice(6, 9)
TARGET_RPY = slice(9, 12)
DESIGN = slice(12, 17)

CONTROL_DT = 0.04  # s, the env's control step (8 physics steps of 5 ms by default)
# per joint, in normalized action units: 1.25 x the largest joint step the env executes
ACTION_STEP = (
    1.25 * 2.0 * cell.JOINT_MAX_SPEED * CONTROL_DT / (cell.JOINT_UPPER - cell.JOINT_LOWER)
).astype(np.float32)


def _as(xp, x):
    """x as an array of xp: float64 for NumPy (the reference's precision), jax's default
    float for jax.numpy."""
    return np.asarray(x, np.float64) if xp is np else xp.asarray(x)


def normalize_joints(q, xp=jnp):
    """Joint angles (..., 6) in radians -> [-1, 1] over the joint ranges."""
    lo, hi = _as(xp, cell.JOINT_LOWER), _as(xp, cell.JOINT_UPPER)
    return 2.0 * (_as(xp, q) - lo) / (hi - lo) - 1.0


def denormalize_joints(a, xp=jnp, clip: bool = True):
    """The inverse of `normalize_joints`; `clip` first clips `a` to [-1, 1] (an action: a
    target outside the ranges is the nearest one inside)."""
    lo, hi = _as(xp, cell.JOINT_LOWER), _as(xp, cell.JOINT_UPPER)
    a = _as(xp, a)
    if clip:
        a = xp.clip(a, -1.0, 1.0)
    return lo + (a + 1.0) * 0.5 * (hi - lo)
