"""Closed-form forward kinematics and Jacobian of the IRB2600 tool centre point, in JAX.

The chain of FACTS.md (every joint origin with rpy = 0, axes z, y, y, x, y, x; tool0 = flange
rotated by rpy (0, pi/2, 0); the tcp cell.TCP_OFFSET along tool0 z). Hand-written because the
expert calls IK in every world at every step: six 3x3 rotations per evaluation instead of
`mjx.kinematics` + `mjx.com_pos` + `mjx.jac` over the scene's 32 bodies, same numbers
(tests/test_kinematics.py checks it against MuJoCo).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bricklax import cell

_ORIGINS = np.array(
    [[0.0, 0.0, 0.445], [0.15, 0.0, 0.0], [0.0, 0.0, 0.7], [0.0, 0.0, 0.115],
     [0.795, 0.0, 0.0], [0.085, 0.0, 0.0]]
)
_AXES = np.array([[0, 0, 1], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], float)
_TOOL0_ROT = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # Ry(pi/2)


def _axis_rotation(axis: np.ndarray, angle):
    """Rotation matrix about a fixed unit coordinate axis (x, y or z)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(angle), jnp.zeros_like(angle)
    if axis[0]:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis[1]:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def tcp_frames(q):
    """World positions (6, 3) and axes (6, 3) of the joints, and the tcp (pos (3,), rot (3, 3))."""
    rot = jnp.eye(3, dtype=q.dtype)
    pos = jnp.zeros(3, dtype=q.dtype)
    origins, axes = [], []
    for i in range(6):
        pos = pos + rot @ jnp.asarray(_ORIGINS[i], q.dtype)
        origins.append(pos)
        axes.append(rot @ jnp.asarray(_AXES[i], q.dtype))
        rot = rot @ _axis_rotation(_AXES[i], q[i])
    rot = rot @ jnp.asarray(_TOOL0_ROT, q.dtype)
    tcp = pos + rot[:, 2] * cell.TCP_OFFSET
    return jnp.stack(origins), jnp.stack(axes), tcp, rot


def tcp_pose(q):
    """tcp position (3,) and rotation matrix (3, 3) at arm joints q (6,)."""
    _, _, pos, rot = tcp_frames(q)
    return pos, rot


def tcp_jacobian(q):
    """Geometric Jacobian (6, 6) of the tcp: rows 0-2 linear, 3-5 angular velocity (world)."""
    origins, axes, tcp, _ = tcp_frames(q)
    lin = jnp.cross(axes, tcp[None, :] - origins)
    return jnp.concatenate([lin.T, axes.T], axis=0)
