"""Forward kinematics of the arm from its joint angles alone, and the tool features a policy
reads from them.

The robot knows its joint angles and the target it was given, so the tool's pose and its error
to the target are features it computes, not extra sensing. `tcp_pose` is the serial chain of
`cell.JOINT_ORIGINS` / `cell.JOINT_AXES` (every joint a pure rotation about a principal axis),
tool0 and the tcp `cell.TCP_OFFSET` along tool0's z, where the grasp holds the brick's centre
with the brick's frame equal to the tcp's (tests check both against MuJoCo). Written in
jax.numpy over any leading batch axes, without a MuJoCo model, so that the networks can call
it on the 17-d state.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell

# features in `tool_features`: tcp position, error to the target in the world and tool frames,
# the world error squashed at FINE_SCALE, the tool's z axis, and the yaw error as sin / cos of
# it and of twice it (the brick is the same after a half turn)
TOOL_FEATURES = 3 + 3 + 3 + 3 + 3 + 4
FINE_SCALE = 0.02  # m: tanh(error / FINE_SCALE) resolves millimetres near the target
_AXIS = np.argmax(cell.JOINT_AXES, axis=-1)  # 0: x, 1: y, 2: z


def _axis_rotation(axis: int, angle):
    """(..., 3, 3) rotation by `angle` (...) about principal axis `axis`."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    rows = {
        0: ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        1: ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        2: ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def _quat_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


_TOOL0_ROT = _quat_matrix(cell.TOOL0_QUAT)


def tcp_pose(q):
    """Joint angles (..., 6) in radians -> tcp position (..., 3) and rotation (..., 3, 3),
    world frame (the robot's base at the origin)."""
    q = jnp.asarray(q, jnp.float32)
    batch = q.shape[:-1]
    pos = jnp.zeros(batch + (3,), q.dtype)
    rot = jnp.broadcast_to(jnp.eye(3, dtype=q.dtype), batch + (3, 3))
    for k in range(6):
        pos = pos + jnp.einsum("...ij,j->...i", rot, jnp.asarray(cell.JOINT_ORIGINS[k], q.dtype))
        rot = rot @ _axis_rotation(int(_AXIS[k]), q[..., k])
    rot = rot @ jnp.asarray(_TOOL0_ROT, q.dtype)
    pos = pos + cell.TCP_OFFSET * rot[..., :, 2]
    return pos, rot


def tool_features(q, target_pos, target_yaw):
    """(..., TOOL_FEATURES) from joint angles (..., 6, radians), the target position (..., 3)
    and yaw (...): tcp position, target - tcp in the world frame and in the tcp's frame,
    tanh of the world error over FINE_SCALE, the tcp's z axis (pointing down when the brick is
    flat), and sin / cos of the yaw error and of twice it. The held brick's long axis is the
    tcp's x axis."""
    pos, rot = tcp_pose(q)
    err = jnp.asarray(target_pos, pos.dtype) - pos
    err_tool = jnp.einsum("...ji,...j->...i", rot, err)
    heading = jnp.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    dyaw = jnp.asarray(target_yaw, pos.dtype) - heading
    yaw = jnp.stack([jnp.sin(dyaw), jnp.cos(dyaw), jnp.sin(2 * dyaw), jnp.cos(2 * dyaw)], -1)
    return jnp.concatenate(
        [pos, err, err_tool, jnp.tanh(err / FINE_SCALE), rot[..., :, 2], yaw], axis=-1
    )
