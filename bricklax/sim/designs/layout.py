"""The brick layout of a design: target centres and yaws (NumPy and JAX), and its reach.

Geometry (world frame of `bricklax.sim.cell`: robot base at the origin, z up, +x ahead):

* The wall baseline is a curve on the floor anchored at (start, 0). With a = angle, the wall
  direction is d = (-sin a, cos a) (a = 0 deg: the wall runs along the robot's y-axis) and its
  normal n = (cos a, sin a). At chord coordinate u the baseline point is

      P(u) = (start, 0) + u d + amplitude * sin(2 pi wave u / L0) n,    L0 = 1.5 m,

  so `wave` is the number of sine periods over the nominal wall span L0.
* Bricks are laid along P by ARC LENGTH with pitch p = 0.230 m + spacing (`spacing` is the gap
  between neighbouring end faces along the curve). Course c brick i is centred at signed arc
  length s = (i - (N - 1) / 2) p + (p / 4 if c is odd) from the anchor (quarter bond), at height
  z = 0.0295 + 0.059 c, its long axis along the curve tangent (yaw only). Order: course by
  course, i ascending; N = cell.BRICKS_PER_COURSE, cell.COURSES courses. Why a quarter and not
  a half pitch: with whole bricks only, a half-pitch (running) bond leaves the end brick of
  every other course with its centre p / 2 - 0.115 m = spacing / 2 past the end of the course
  below, and it tips over when released (seen in the expert demo); a quarter pitch keeps every
  centre over the brick below while the joints still stagger.

`reachable` is the geometric check the sampling applies by default: every brick centre within
[REACH_MIN, REACH_MAX] of the base axis, and its wrist centre within WRIST_REACH of the
shoulder, for a tool pointing down.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bricklax.sim import cell
from bricklax.sim.designs.space import NOMINAL_SPAN, Design
from bricklax.sim.rotations import quat_from_yaw

# --- Geometric reach of the IRB2600 with the tool pointing down ----------------------------
REACH_MIN = 0.45  # m, horizontal distance of a brick centre from the base axis
REACH_MAX = 1.58
SHOULDER = np.array([0.15, 0.0, 0.445])  # joint_2 at q = 0 (radial offset, height)
WRIST_BEHIND_TOOL0 = 0.085  # joint_5 centre to tool0 along the tool axis
WRIST_REACH = 1.45  # m, wrist centre to shoulder in the arm's vertical plane

# Dense arc-length table: u in [-U_MAX, U_MAX]; |s| <= 3 * 0.26 = 0.78 m needs |u| <= 0.78.
_U_MAX = 1.2
_N_GRID = 1025


# --- Brick targets: one implementation over the array namespace (np or jax.numpy) ---------
def brick_arc_lengths(spacing, xp=np):
    """Signed arc length of every brick centre from the anchor, (N_WALL_BRICKS,)."""
    n, courses = cell.BRICKS_PER_COURSE, cell.COURSES
    pitch = cell.BRICK_SIZE[0] + spacing
    i = xp.tile(xp.arange(n), courses)
    c = xp.repeat(xp.arange(courses), n)
    return (i - (n - 1) / 2.0) * pitch + (c % 2) * (pitch / 4.0)


def brick_layout(params, xp=np):
    """Brick centres (N_WALL_BRICKS, 3) and yaws (N_WALL_BRICKS,) of one 5-vector of params.

    Pure in `xp`: with xp = jax.numpy it jits and vmaps. The arc length s(u) of the baseline is
    tabulated on a dense u grid (trapezoid rule on the speed |P'(u)|) and inverted by linear
    interpolation.
    """
    start, angle_deg, spacing, amplitude, wave = (params[k] for k in range(5))
    a = angle_deg * (np.pi / 180.0)
    d = xp.stack([-xp.sin(a), xp.cos(a)])
    nrm = xp.stack([xp.cos(a), xp.sin(a)])
    k = 2.0 * np.pi * wave / NOMINAL_SPAN

    u = xp.linspace(-_U_MAX, _U_MAX, _N_GRID, dtype=params.dtype)
    speed = xp.sqrt(1.0 + (amplitude * k * xp.cos(k * u)) ** 2)
    steps = 0.5 * (speed[1:] + speed[:-1]) * (u[1:] - u[:-1])
    s_grid = xp.concatenate([xp.zeros(1, dtype=u.dtype), xp.cumsum(steps)])
    s_grid = s_grid - s_grid[_N_GRID // 2]  # u = 0 is the middle grid point

    s = brick_arc_lengths(spacing, xp).astype(u.dtype)
    ub = xp.interp(s, s_grid, u)
    lateral = amplitude * xp.sin(k * ub)
    xy = xp.stack([start + ub * d[0] + lateral * nrm[0], ub * d[1] + lateral * nrm[1]], axis=-1)
    slope = amplitude * k * xp.cos(k * ub)  # dP/du = d + slope n
    yaw = xp.arctan2(d[1] + slope * nrm[1], d[0] + slope * nrm[0])
    c = xp.repeat(xp.arange(cell.COURSES), cell.BRICKS_PER_COURSE)
    z = (cell.BRICK_HALF[2] + cell.BRICK_SIZE[2] * c).astype(u.dtype)
    return xp.concatenate([xy, z[:, None]], axis=-1), yaw


def yaw_to_quat(yaw, xp=np):
    """Quaternions (w, x, y, z), MuJoCo order, of rotations by `yaw` about z: the NumPy-default
    name of `rotations.quat_from_yaw`, kept for bricklax/sim/env.py's callers."""
    return quat_from_yaw(yaw, xp)


def brick_targets(design: Design | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Target centres (N_WALL_BRICKS, 3) and quaternions (N_WALL_BRICKS, 4) of a design."""
    params = design.params if isinstance(design, Design) else np.asarray(design, np.float64)
    pos, yaw = brick_layout(params, np)
    return pos, quat_from_yaw(yaw, np)


def brick_targets_jax(params):
    """JAX `brick_targets` of a 5-vector (angle in degrees); jit- and vmap-able."""
    import jax.numpy as jnp

    params = jnp.asarray(params)
    if not jnp.issubdtype(params.dtype, jnp.floating):
        params = params.astype(jnp.result_type(float))
    pos, yaw = brick_layout(params, jnp)
    return pos, quat_from_yaw(yaw, jnp)


def brick_yaws(design: Design | Sequence[float]) -> np.ndarray:
    """Yaw of every brick's long axis (N_WALL_BRICKS,), radians."""
    params = design.params if isinstance(design, Design) else np.asarray(design, np.float64)
    return brick_layout(params, np)[1]


def max_curvature(design: Design) -> float:
    """Largest curvature of the baseline, 1/m: A (2 pi w / L0)^2 at the sine's crests."""
    return design.amplitude * (2.0 * np.pi * design.wave / NOMINAL_SPAN) ** 2


# --- Reachability --------------------------------------------------------------------------
def reach_extents(design: Design) -> tuple[float, float, float]:
    """(min, max) horizontal brick-centre distance from the base axis, and the largest
    wrist-centre to shoulder distance in the arm's vertical plane, for a tool pointing down."""
    pos, _ = brick_targets(design)
    radial = np.hypot(pos[:, 0], pos[:, 1])
    wrist_z = pos[:, 2] + cell.TCP_OFFSET + WRIST_BEHIND_TOOL0
    wrist = np.hypot(radial - SHOULDER[0], wrist_z - SHOULDER[2])
    return float(radial.min()), float(radial.max()), float(wrist.max())


def reachable(design: Design) -> bool:
    """Geometric check: every brick centre within [REACH_MIN, REACH_MAX] of the base axis and
    its wrist centre within WRIST_REACH of the shoulder. The IK expert can supply a stricter one."""
    r_min, r_max, wrist = reach_extents(design)
    return REACH_MIN <= r_min and r_max <= REACH_MAX and wrist <= WRIST_REACH
