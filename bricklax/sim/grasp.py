"""The grasp offset: where the held brick sits in the gripper's jaws, off the tool centre.

A brick taken from a pile does not sit exactly at the tool centre point: it can be off along its
length, a little across the jaws and turned about the tool axis. `EnvConfig.uncertainty` sets
the ranges; an episode draws its offset at reset (`draw`), and the grasp weld holds the brick
there for the whole episode (`weld_eq_data`: the weld's relative pose, per world). The 17-d
state does not show it, and neither do the tool features (forward kinematics of the tcp): only
the brick itself, seen by a camera, does. The expert is privileged: it reads the offset and
moves the tool so that the brick reaches its target (`tcp_for_brick`).

An offset is a pose of the brick in the tcp frame, `(7,)`: position (3) then quaternion (4,
w first). All functions are pure jax.numpy, vmappable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bricklax.sim import cell
from bricklax.sim.env_config import Uncertainty
from bricklax.sim.rotations import (
    matrix_to_quat,
    quat_conjugate,
    quat_from_yaw,
    quat_mul,
    quat_to_matrix,
    relative_pose,
)

IDENTITY = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], jnp.float32)
# the weld's eq_data: anchor (3), then the pose of body2 (the brick) in body1 (gripper_base):
# position (3) and quaternion (4), then the torque scale
_RELPOSE = slice(3, 10)


def draw(key: jax.Array, uncertainty: Uncertainty) -> jax.Array:
    """An episode's offset, uniform within the ranges: along the brick's length (tcp x),
    across the jaws (tcp y) and in yaw about the tool axis (tcp z)."""
    half = jnp.array([uncertainty.grasp_along, uncertainty.grasp_across,
                      jnp.deg2rad(uncertainty.grasp_yaw_deg)], jnp.float32)
    along, across, yaw = jax.random.uniform(key, (3,), jnp.float32, -1.0, 1.0) * half
    return jnp.concatenate([jnp.stack([along, across, jnp.zeros_like(along)]),
                            quat_from_yaw(yaw).astype(jnp.float32)])


def episode_draw(rng: jax.Array, uncertainty: Uncertainty) -> jax.Array:
    """The offset of the episode whose reset key is `rng` (`BrickEnv.reset_to`'s): the one
    draw every backend makes of it, so that the PyBullet reference holds the brick where the
    MuJoCo env does for the same key."""
    return draw(jax.random.fold_in(rng, 1), uncertainty)


def weld_eq_data(eq_data: jax.Array, grasp_eq: int, offset: jax.Array) -> jax.Array:
    """The model's `eq_data` (neq, NEQDATA) with the grasp weld's relative pose moved by
    `offset`: the tcp sits `cell.TCP_OFFSET` along gripper_base z, its axes those of
    gripper_base, so the brick's pose in gripper_base is the tcp's shifted by the offset."""
    relpose = jnp.concatenate([
        offset[:3] + jnp.array([0.0, 0.0, cell.TCP_OFFSET], offset.dtype), offset[3:]])
    return eq_data.at[grasp_eq, _RELPOSE].set(relpose.astype(eq_data.dtype))


def offset_of(tcp_pos, tcp_quat, brick_pos, brick_quat, xp=jnp) -> jax.Array:
    """The brick's pose in the tcp frame, (7,) as `draw` gives it: `brick_at`'s inverse in the
    offset (`rotations.relative_pose`; xp = numpy keeps NumPy in and out)."""
    return xp.concatenate(relative_pose(tcp_pos, tcp_quat, brick_pos, brick_quat, xp))


def in_jaws(ids, data) -> jax.Array:
    """Where the held brick sits in the tcp frame now (`offset_of`): its body's pose against
    the tcp site's, both from the same (last) kinematics pass. Where the pads press on an
    offset brick it sits a little off the drawn offset (the weld is a soft constraint); the env
    re-anchors the weld here as the release begins (docs/environment.md, "Release and
    settling")."""
    tcp_quat = matrix_to_quat(data.site_xmat[ids.tcp_site].reshape(3, 3))
    body = ids.brick_held_body
    offset = offset_of(data.site_xpos[ids.tcp_site], tcp_quat, data.xpos[body],
                       data.xquat[body])
    return offset.at[3:].divide(jnp.linalg.norm(offset[3:])).astype(jnp.float32)


def brick_at(tcp_pos, tcp_quat, offset):
    """The held brick's pose (position, quaternion) for a tcp pose and an offset."""
    pos = tcp_pos + quat_to_matrix(tcp_quat) @ offset[:3]
    return pos, quat_mul(tcp_quat, offset[3:])


def tcp_for_brick(brick_pos, brick_quat, offset):
    """The tcp pose that puts the held brick at (brick_pos, brick_quat): `brick_at`'s inverse."""
    tcp_quat = quat_mul(brick_quat, quat_conjugate(offset[3:]))
    return brick_pos - quat_to_matrix(tcp_quat) @ offset[:3], tcp_quat


def hold_at(mj_model, ids, data, tcp_pos, tcp_quat, offset):
    """Reset `data` with the held brick moved to `offset` from the tcp (at `tcp_pos`,
    `tcp_quat` in that data): its free joint, and its body and geom frames (what the first
    image draws; the next step's kinematics recompute them all)."""
    pos, quat = brick_at(tcp_pos, tcp_quat, offset)
    adr, body, geom = ids.brick_held_qpos, ids.brick_held_body, ids.brick_held_geom
    rot = quat_to_matrix(quat)
    geom_pos = jnp.asarray(mj_model.geom_pos[geom], jnp.float32)
    geom_rot = quat_to_matrix(jnp.asarray(mj_model.geom_quat[geom], jnp.float32))
    return data.replace(
        qpos=data.qpos.at[adr:adr + 3].set(pos).at[adr + 3:adr + 7].set(quat),
        xpos=data.xpos.at[body].set(pos),
        xquat=data.xquat.at[body].set(quat),
        xmat=data.xmat.at[body].set(rot),
        geom_xpos=data.geom_xpos.at[geom].set(pos + rot @ geom_pos),
        geom_xmat=data.geom_xmat.at[geom].set(rot @ geom_rot),
    )
