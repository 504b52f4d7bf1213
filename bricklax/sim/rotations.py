"""Quaternions, yaw and relative poses for NumPy and JAX alike, MuJoCo order (w, x, y, z).

Every function takes the array namespace as `xp` (as `designs.brick_layout` does): jax.numpy
by default (jit/vmap-safe; NumPy arrays work as inputs and come back as JAX arrays), or numpy
for host code that must stay in NumPy (float64 in, float64 out). The same expressions run in
either, so a NumPy caller and a JAX caller compute the same formula.

Hand-written because reward, env and the PyBullet reference need the same few jit/vmap-safe
functions, and neither mujoco (C, one pose at a time) nor brax.math covers rotvec/rpy both ways.
"""

from __future__ import annotations

import jax.numpy as jnp


def quat_mul(a, b, xp=jnp):
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = xp.moveaxis(xp.asarray(a), -1, 0)
    bw, bx, by, bz = xp.moveaxis(xp.asarray(b), -1, 0)
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q, xp=jnp):
    q = xp.asarray(q)
    return q * xp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_normalize(q, xp=jnp):
    q = xp.asarray(q)
    return q / xp.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_axis_angle(axis, angle, xp=jnp):
    axis = xp.asarray(axis)
    half = 0.5 * xp.asarray(angle)[..., None]
    return xp.concatenate([xp.cos(half), xp.sin(half) * axis], axis=-1)


def quat_from_yaw(yaw, xp=jnp):
    """Rotation about world z by `yaw` radians."""
    half = 0.5 * xp.asarray(yaw)
    zero = xp.zeros_like(half)
    return xp.stack([xp.cos(half), zero, zero, xp.sin(half)], axis=-1)


def quat_yaw(q, xp=jnp):
    """Yaw of any rotation (`quat_to_rpy`'s third angle): the heading of its x axis, radians."""
    w, x, y, z = xp.moveaxis(xp.asarray(q), -1, 0)
    return xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def z_quat_yaw(q, xp=jnp):
    """Angle of a rotation about z alone (`quat_from_yaw`'s inverse): 2 atan2(z, w), in
    (-2 pi, 2 pi]."""
    q = xp.asarray(q)
    return 2.0 * xp.arctan2(q[..., 3], q[..., 0])


def matrix_yaw(m, xp=jnp):
    """Heading of a rotation matrix's (..., 3, 3) x axis in the world's xy plane, radians."""
    m = xp.asarray(m)
    return xp.arctan2(m[..., 1, 0], m[..., 0, 0])


def quat_to_rotvec(q, xp=jnp):
    """Log map: the rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    q = xp.asarray(q)
    q = xp.where(q[..., :1] < 0, -q, q)  # shortest rotation
    v = q[..., 1:]
    s = xp.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * xp.arctan2(s, q[..., :1])
    # angle / s -> 2 as s -> 0; the where keeps the gradient finite at the identity
    safe_s = xp.where(s > 1e-9, s, 1.0)
    scale = xp.where(s > 1e-9, angle / safe_s, 2.0)
    return v * scale


def quat_to_matrix(q, xp=jnp):
    w, x, y, z = xp.moveaxis(xp.asarray(q), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return xp.stack([xp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(m, xp=jnp):
    """Rotation matrix (..., 3, 3) to a unit quaternion with w >= 0 (Shepperd's method)."""
    m = xp.asarray(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = xp.stack(
        [
            xp.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                      m[..., 1, 0] - m[..., 0, 1]], -1),
            xp.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22,
                      m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            xp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                      1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
            xp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                      m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )
    pick = xp.argmax(xp.stack([trace, m00, m11, m22], -1), axis=-1)
    q = xp.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q, xp)
    return xp.where(q[..., :1] < 0, -q, q)


def quat_to_rpy(q, xp=jnp):
    """Roll, pitch, yaw (extrinsic x-y-z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll)), radians."""
    w, x, y, z = xp.moveaxis(xp.asarray(q), -1, 0)
    roll = xp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = xp.arcsin(xp.clip(2 * (w * y - z * x), -1.0, 1.0))
    return xp.stack([roll, pitch, quat_yaw(q, xp)], axis=-1)


def rpy_to_quat(rpy, xp=jnp):
    rpy = xp.asarray(rpy)
    qx = quat_from_axis_angle(xp.array([1.0, 0.0, 0.0]), rpy[..., 0], xp)
    qy = quat_from_axis_angle(xp.array([0.0, 1.0, 0.0]), rpy[..., 1], xp)
    qz = quat_from_axis_angle(xp.array([0.0, 0.0, 1.0]), rpy[..., 2], xp)
    return quat_mul(qz, quat_mul(qy, qx, xp), xp)


def relative_pose(frame_pos, frame_quat, pos, quat, xp=jnp):
    """The pose (pos, quat) expressed in the frame (frame_pos, frame_quat): position (3,) and
    quaternion (4,) of ONE pose (vmap it for a batch)."""
    rel = xp.swapaxes(quat_to_matrix(frame_quat, xp), -1, -2) @ (pos - frame_pos)
    return rel, quat_mul(quat_conjugate(frame_quat, xp), quat, xp)
