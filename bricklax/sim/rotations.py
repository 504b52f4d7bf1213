"""Quaternion helpers in jax.numpy, MuJoCo order (w, x, y, z); NumPy arrays work as inputs.

Hand-written because reward, env and the PyBullet reference need the same few jit/vmap-safe
functions, and neither mujoco (C, one pose at a time) nor brax.math covers rotvec/rpy both ways.
"""

from __future__ import annotations

import jax.numpy as jnp


def quat_mul(a, b):
    """Hamilton product a * b (apply b first, then a)."""
    aw, ax, ay, az = jnp.moveaxis(jnp.asarray(a), -1, 0)
    bw, bx, by, bz = jnp.moveaxis(jnp.asarray(b), -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q):
    q = jnp.asarray(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_normalize(q):
    q = jnp.asarray(q)
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_axis_angle(axis, angle):
    axis = jnp.asarray(axis)
    half = 0.5 * jnp.asarray(angle)[..., None]
    return jnp.concatenate([jnp.cos(half), jnp.sin(half) * axis], axis=-1)


def quat_from_yaw(yaw):
    """Rotation about world z by `yaw` radians."""
    half = 0.5 * jnp.asarray(yaw)
    zero = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), zero, zero, jnp.sin(half)], axis=-1)


def quat_to_rotvec(q):
    """Log map: the rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    q = jnp.asarray(q)
    q = jnp.where(q[..., :1] < 0, -q, q)  # shortest rotation
    v = q[..., 1:]
    s = jnp.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * jnp.arctan2(s, q[..., :1])
    # angle / s -> 2 as s -> 0; the where keeps the gradient finite at the identity
    safe_s = jnp.where(s > 1e-9, s, 1.0)
    scale = jnp.where(s > 1e-9, angle / safe_s, 2.0)
    return v * scale


def quat_to_matrix(q):
    w, x, y, z = jnp.moveaxis(jnp.asarray(q), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(m):
    """Rotation matrix (..., 3, 3) to a unit quaternion with w >= 0 (Shepperd's method)."""
    m = jnp.asarray(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                       m[..., 1, 0] - m[..., 0, 1]], -1),
            jnp.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m00 - m11 - m22,
                       m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
            jnp.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                       1 - m00 + m11 - m22, m[..., 1, 2] + m[..., 2, 1]], -1),
            jnp.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                       m[..., 1, 2] + m[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )
    pick = jnp.argmax(jnp.stack([trace, m00, m11, m22], -1), axis=-1)
    q = jnp.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def quat_to_rpy(q):
    """Roll, pitch, yaw (extrinsic x-y-z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll)), radians."""
    w, x, y, z = jnp.moveaxis(jnp.asarray(q), -1, 0)
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw], axis=-1)


def rpy_to_quat(rpy):
    rpy = jnp.asarray(rpy)
    qx = quat_from_axis_angle(jnp.array([1.0, 0.0, 0.0]), rpy[..., 0])
    qy = quat_from_axis_angle(jnp.array([0.0, 1.0, 0.0]), rpy[..., 1])
    qz = quat_from_axis_angle(jnp.array([0.0, 0.0, 1.0]), rpy[..., 2])
    return quat_mul(qz, quat_mul(qy, qx))
