"""The arm's serial chain: forward kinematics from the joint angles alone, the tcp Jacobian,
and the tool features a policy reads from them.

The robot knows its joint angles and the target it was given, so the tool's pose and its error
to the target are features it computes, not extra sensing. Two evaluations of the one chain
live here, each checked against MuJoCo's own kinematics (tests/sim/test_kinematics.py,
tests/expert/test_expert.py):

* `tcp_pose`: from the cell's numbers (`cell.JOINT_ORIGINS` / `cell.JOINT_AXES`, every joint a
  pure rotation about a principal axis of its link, tool0 and the tcp `cell.TCP_OFFSET` along
  tool0's z, where the grasp holds the brick's centre with the brick's frame equal to the
  tcp's), over any leading batch axes, without a MuJoCo model, so that the networks can call
  it on the 17-d state (`tool_features`).
* `ArmChain`: the same chain read off the MjModel (its bodies' poses, joint anchors and axes,
  the tcp site), each joint turning about its world axis, with the (6, 6) tcp Jacobian: the JAX
  IK's (`expert.core.TcpIK`), and the mink expert's for the held brick's grasp offset (its mink
  IK itself runs MuJoCo C's, in float64).

They agree to float32 rounding (a few 1e-6), not bit for bit: the rotations are composed in
another order, from numbers written another way. Each is what its callers' recorded numbers
were made with, so both stay; `expert.core.TcpIK(kinematics="mjx")` keeps MJX's own kinematics
beside them for cross-checks.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from bricklax.sim import cell
from bricklax.sim.rotations import matrix_to_quat, matrix_yaw, quat_from_axis_angle, quat_to_matrix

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


_TOOL0_ROT = quat_to_matrix(cell.TOOL0_QUAT, np)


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
    heading = matrix_yaw(rot)
    dyaw = jnp.asarray(target_yaw, pos.dtype) - heading
    yaw = jnp.stack([jnp.sin(dyaw), jnp.cos(dyaw), jnp.sin(2 * dyaw), jnp.cos(2 * dyaw)], -1)
    return jnp.concatenate(
        [pos, err, err_tool, jnp.tanh(err / FINE_SCALE), rot[..., :, 2], yaw], axis=-1
    )


class ArmChain:
    """Forward kinematics and the tcp Jacobian of the arm's serial chain, read off the MjModel
    (`ids` its `model.scene_ids`).

    The same numbers as `mjx.kinematics` + `mjx.com_pos` + `mjx.jac` for the tcp site (the
    tests check it), but only the 6 joints' chain: on a 2-core CPU `mjx.kinematics` of the
    whole scene costs about 6 ms a call, this about 50 us, and the IK calls it 120 times a state.
    """

    def __init__(self, mj_model, ids):
        site = int(ids.tcp_site)
        chain, body = [], int(mj_model.site_bodyid[site])
        while body != 0:
            chain.append(body)
            body = int(mj_model.body_parentid[body])
        chain.reverse()
        links = []
        arm_joints = [int(j) for j in ids.arm_joints]
        for body in chain:
            joints = [j for j in range(mj_model.njnt) if mj_model.jnt_bodyid[j] == body]
            if len(joints) > 1 or (joints and joints[0] not in arm_joints):
                raise ValueError(f"body {body} on the tcp chain has non-arm joints {joints}")
            links.append((
                np.array(mj_model.body_pos[body]), np.array(mj_model.body_quat[body]),
                arm_joints.index(joints[0]) if joints else -1,
                np.array(mj_model.jnt_axis[joints[0]]) if joints else np.zeros(3),
                np.array(mj_model.jnt_pos[joints[0]]) if joints else np.zeros(3),
            ))
        self.links = links
        self.site_pos = np.array(mj_model.site_pos[site])
        self.site_quat = np.array(mj_model.site_quat[site])

    def tcp(self, q):
        """tcp position (3,), rotation matrix (3, 3) and the (6, 6) [linear; angular] Jacobian
        over the arm joints, all in the world frame."""
        dtype = q.dtype
        pos = jnp.zeros(3, dtype)
        rot = jnp.eye(3, dtype=dtype)
        anchors, axes = [None] * 6, [None] * 6
        for body_pos, body_quat, k, axis, jnt_pos in self.links:
            pos = pos + rot @ jnp.asarray(body_pos, dtype)
            rot = rot @ quat_to_matrix(jnp.asarray(body_quat, dtype))
            if k >= 0:
                anchor = pos + rot @ jnp.asarray(jnt_pos, dtype)
                world_axis = rot @ jnp.asarray(axis, dtype)
                rot = quat_to_matrix(quat_from_axis_angle(world_axis, q[k])) @ rot
                pos = anchor + quat_to_matrix(quat_from_axis_angle(world_axis, q[k])) @ (
                    pos - anchor
                )
                anchors[k], axes[k] = anchor, world_axis
        tcp_pos = pos + rot @ jnp.asarray(self.site_pos, dtype)
        tcp_rot = rot @ quat_to_matrix(jnp.asarray(self.site_quat, dtype))
        axes = jnp.stack(axes)
        jacp = jnp.cross(axes, tcp_pos - jnp.stack(anchors))
        return tcp_pos, tcp_rot, jnp.concatenate([jacp.T, axes.T], axis=0)

    def tcp_pose(self, q):
        """tcp position (3,) and quaternion (4,) at arm joints q (`tcp` without the Jacobian)."""
        pos, rot, _ = self.tcp(q)
        return pos, matrix_to_quat(rot)
