"""The wall as built: where the wall really stands, and where the next brick belongs in it.

A real wall is not where its drawing says. Its frame is set out on the slab to a few
millimetres and a fraction of a degree (the set-out error), and each brick a mason or a robot
lays sits off its own place by the error made laying it. The next brick is laid to the wall as
it stands, not to the drawing (the mason's rule, `targets`):

- **on the wall's actual line**: across the wall and in yaw, the brick follows the design as
  set out (the design's poses moved by the set-out error: `set_out`), as a mason follows the
  string line and the setting-out marks;
- **at the design's spacing from its actual neighbour**: along the wall, the brick keeps the
  design's joint from the brick before it in its course, wherever that one ended up (its
  along-wall error is carried over); the first brick of a course starts at the set-out mark
  (plumbed up from the slab's mark at the wall's end);
- **on the course below as it stands**: a dry-laid brick rests on the highest of the bricks
  below that it overlaps (each brick of an upper course overlaps two of the course below,
  quarter bond), so its height follows theirs; a course-0 brick rests on the slab.

Everything is a pure function of (N, 3) positions and (N,) yaws in NumPy or JAX (`xp`): the env
draws the laid wall with it at reset (`draw_laid_wall`), the full-wall evaluation applies it to
the poses where the earlier bricks settled, and the PyBullet twin to its own wall.
docs/environment.md ("The wall as built") gives the model and its numbers.
"""

from __future__ import annotations

import numpy as np

from bricklax.sim import cell, rotations

N = cell.N_WALL_BRICKS
COURSE = np.repeat(np.arange(cell.COURSES), cell.BRICKS_PER_COURSE)  # (N,) course of brick k
# the brick before k in its course, or -1 for the first brick of a course
NEIGHBOUR = np.where(np.tile(np.arange(cell.BRICKS_PER_COURSE), cell.COURSES) > 0,
                     np.arange(N) - 1, -1)


def _supports() -> np.ndarray:
    """(N, N) bool: brick j of the course below overlaps brick k along the wall. With the
    quarter bond an upper brick's centre is 0.25 and 0.75 pitches from the two below it, both
    within a brick length at every spacing of the design space; arc lengths scale with the
    pitch, so one spacing gives the pattern for all."""
    from bricklax.sim.designs.layout import brick_arc_lengths

    s = brick_arc_lengths(0.02)
    overlap = np.abs(s[:, None] - s[None, :]) < cell.BRICK_SIZE[0]
    return overlap & (COURSE[None, :] == COURSE[:, None] - 1)


SUPPORTS = _supports()
# the setting-out marks on the slab (model.SETOUT_MARK_NAMES): a chalk line in front of each
# brick of the first course, on the robot's side, and a start mark across the wall's first end
MARK_LINE_OFFSET = cell.BRICK_HALF[1] + 0.015  # m from the wall's centre line to the chalk line
MARK_WIDTH = 0.010  # m
MARK_THICKNESS = 0.002  # m: flat on the slab, below any collision depth
MARK_Z = MARK_THICKNESS / 2.0


def set_out(pos, yaw, anchor_xy, error, xp=np):
    """The design's poses (N, 3), (N,) moved by the set-out error `error` = (dx, dy, dyaw rad):
    the wall's frame turned by dyaw about its anchor `anchor_xy` (the design's (start, 0), the
    wall's middle) and shifted by (dx, dy)."""
    c, s = xp.cos(error[2]), xp.sin(error[2])
    rel = pos[..., :2] - anchor_xy
    xy = xp.stack([c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]], -1)
    xy = xy + anchor_xy + error[:2]
    return xp.concatenate([xy, pos[..., 2:]], axis=-1), yaw + error[2]


def targets(plan_pos, plan_yaw, wall_pos, xp=np):
    """Where each brick belongs given the bricks before it as they stand (the mason's rule).

    `plan_pos`, `plan_yaw`: the design as set out (`set_out`), (N, 3) and (N,); `wall_pos`
    (N, 3): where the wall's bricks actually are (only the rows before each brick's own are
    read for it). Returns (N, 3) positions and (N,) yaws: row k is brick k's target with the
    bricks 0..k-1 at `wall_pos`."""
    tangent = xp.stack([xp.cos(plan_yaw), xp.sin(plan_yaw)], axis=-1)  # (N, 2)
    n = xp.asarray(np.maximum(NEIGHBOUR, 0))
    err = wall_pos - plan_pos  # (N, 3): each brick's error against its set-out pose
    along = xp.sum(err[n, :2] * tangent, axis=-1) * xp.asarray(NEIGHBOUR >= 0, plan_pos.dtype)
    xy = plan_pos[:, :2] + along[:, None] * tangent
    # the highest support's height error (course 0: the slab, no error)
    lift = xp.where(xp.asarray(SUPPORTS), err[None, :, 2], -xp.inf)
    lift = xp.where(xp.asarray(COURSE > 0), xp.max(lift, axis=-1), 0.0)
    z = plan_pos[:, 2] + lift
    return xp.concatenate([xy, z[:, None]], axis=-1), plan_yaw


def draw_laid_wall(plan_pos, plan_yaw, along, across, height, yaw_err, xp=np):
    """The wall as a robot laid it, brick by brick with the mason's rule: brick j sits at its
    target (given the bricks before it) plus its own laying error, `along` and `across` its
    long axis (m), `height` (m, the bed: course 0 rests on the slab and has none) and `yaw_err`
    (rad), each (N,). Returns (N, 3) positions and (N,) yaws."""
    wall = plan_pos
    yaws = plan_yaw
    for j in range(N):  # 18 small steps: brick j reads only the bricks before it
        pos, yaw = targets(plan_pos, plan_yaw, wall, xp)
        t = xp.stack([xp.cos(yaw[j]), xp.sin(yaw[j])])
        normal = xp.stack([-t[1], t[0]])
        dz = height[j] if COURSE[j] > 0 else 0.0 * height[j]
        off = xp.concatenate([along[j] * t + across[j] * normal, dz[None]])
        wall = _set_row(wall, j, pos[j] + off, xp)
        yaws = _set_row(yaws, j, yaw[j] + yaw_err[j], xp)
    return wall, yaws


def _set_row(a, j, value, xp):
    if xp is np:
        a = a.copy()
        a[j] = value
        return a
    return a.at[j].set(value)


def mark_poses(plan_pos, plan_yaw, xp=np):
    """Centres (7, 3) and yaws (7,) of the setting-out marks for the design as set out: the
    chalk-line segment in front of each first-course brick (on the robot's side, along its
    tangent), then the start mark across the wall just past the first brick's outer end."""
    n = cell.BRICKS_PER_COURSE
    pos, yaw = plan_pos[:n], plan_yaw[:n]
    t = xp.stack([xp.cos(yaw), xp.sin(yaw)], axis=-1)
    normal = xp.stack([-t[:, 1], t[:, 0]], axis=-1)
    # the robot's side: the normal that points back toward the base (the origin)
    side = xp.where(xp.sum(normal * pos[:, :2], axis=-1, keepdims=True) > 0, -1.0, 1.0)
    line_xy = pos[:, :2] + side * MARK_LINE_OFFSET * normal
    start_xy = pos[:1, :2] - (cell.BRICK_HALF[0] + 0.5 * MARK_WIDTH + 0.01) * t[:1]
    xy = xp.concatenate([line_xy, start_xy], axis=0)
    z = xp.full((n + 1, 1), MARK_Z, dtype=plan_pos.dtype)
    return xp.concatenate([xy, z], axis=-1), xp.concatenate([yaw, yaw[:1] + np.pi / 2])


def draw_setout(key, uncertainty):
    """(3,) set-out error (dx m, dy m, dyaw rad), uniform in the uncertainty's ranges."""
    import jax

    u = uncertainty
    scale = np.array([u.wall_setout, u.wall_setout, np.deg2rad(u.wall_setout_yaw_deg)],
                     np.float32)
    return jax.random.uniform(key, (3,), minval=-1.0, maxval=1.0) * scale


def draw_laying_errors(key, uncertainty):
    """(along, across, height, yaw) laying errors of every brick, (N,) each, uniform in the
    uncertainty's ranges (m, m, m, rad): what `draw_laid_wall` adds."""
    import jax

    u = uncertainty
    scale = np.array([u.laid_error, u.laid_error, u.laid_height, np.deg2rad(u.laid_error_deg)],
                     np.float32)
    e = jax.random.uniform(key, (4, N), minval=-1.0, maxval=1.0) * scale[:, None]
    return e[0], e[1], e[2], e[3]


def episode_wall(rng, uncertainty, params, pos, quat, brick_index, wall=None, setout=None):
    """One episode's wall as built, in JAX (the env's reset): the placed bricks' poses (N, 3)
    and (N, 4), this episode's target (where brick `brick_index` belongs among them), the
    setting-out marks' poses and the set-out error, for the design `params` whose brick targets
    are `pos`, `quat` (yaw-only quaternions). `wall` (poses where the bricks 0..k-1 stand, a
    whole wall's evaluation) and `setout` (the wall's own error, the same for all its bricks)
    replace what is otherwise drawn from `rng`."""
    import jax
    import jax.numpy as jnp

    from bricklax.sim.designs.layout import yaw_to_quat

    u = uncertainty
    yaw = rotations.z_quat_yaw(quat)  # the design's quaternions are yaw-only
    if setout is None:
        setout = draw_setout(jax.random.fold_in(rng, 3), u)
    anchor = jnp.stack([params[0], jnp.zeros_like(params[0])])
    plan_pos, plan_yaw = set_out(pos, yaw, anchor, setout, jnp)
    if wall is None:
        errors = draw_laying_errors(jax.random.fold_in(rng, 4), u)
        wall_pos, wall_yaw = draw_laid_wall(plan_pos, plan_yaw, *errors, xp=jnp)
        wall_quat = yaw_to_quat(wall_yaw, jnp)
    else:
        wall_pos, wall_quat = wall
    t_pos, t_yaw = targets(plan_pos, plan_yaw, wall_pos, jnp)
    target_quat = yaw_to_quat(t_yaw[brick_index], jnp)
    mark_pos, mark_yaw = mark_poses(plan_pos, plan_yaw, jnp)
    marks = (mark_pos, yaw_to_quat(mark_yaw, jnp))
    return wall_pos, wall_quat, t_pos[brick_index], target_quat, marks, setout
