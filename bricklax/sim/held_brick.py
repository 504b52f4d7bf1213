"""The held brick after a physics step: its pose and velocity, whether it is at rest, and whether
it collides with the floor or the wall (what the env's success and collision tests read); and
before the step, the command that moves and holds it (`command`: the arm, the gripper, the weld).

Pure functions of the compiled model (`mj_model`, its `model.scene_ids`), the env's settings
and one world's MJX `Data`; `BrickEnv` calls them, vmapped over worlds by its caller.
"""

from __future__ import annotations

import jax.numpy as jnp

from bricklax.sim import cell, contract, engine
from bricklax.sim import contact as contact_lib
from bricklax.sim.rotations import quat_mul, quat_normalize, quat_to_matrix


def command(ids, data, action, max_joint_step, settling, last_q_cmd, hold_grip):
    """One world's data commanded for a control step: the arm's targets from `action` (6
    normalized joint angles), limited to `max_joint_step` (rad) from the joints, or held at
    `last_q_cmd` while `settling`; the gripper as the post-pick keyframe holds the brick
    (`hold_grip`) or open while settling; and the grasp weld on while it holds. Returns
    (data, q_cmd, holding). A rigid grasp has no gripper to command and no weld to release."""
    holding = ~settling
    q = data.qpos[ids.arm_qpos]
    q_goal = contract.denormalize_joints(action.astype(jnp.float32))
    q_cmd = q + jnp.clip(q_goal - q, -max_joint_step, max_joint_step)
    q_cmd = jnp.where(settling, last_q_cmd, q_cmd)  # the arm holds still while settling
    if ids.rigid_grasp:
        return data.replace(ctrl=data.ctrl.at[ids.arm_actuators].set(q_cmd)), q_cmd, holding
    grip = jnp.where(settling, float(cell.GRIPPER_CTRL_OPEN), hold_grip)
    ctrl = data.ctrl.at[ids.arm_actuators].set(q_cmd).at[ids.gripper_actuator].set(grip)
    # the weld stands for the pads' grip: it holds until the opening pads have let go of the
    # brick, as friction would (dropping it while the pads still squeezed threw and twisted
    # course-end bricks: docs/environment.md, "Release and settling")
    holding = holding | pads_pressing(ids, data)
    eq_active = data.eq_active.at[ids.grasp_eq].set(holding)
    return data.replace(ctrl=ctrl, eq_active=eq_active), q_cmd, holding


def pose(mj_model, ids, data):
    """Position and quaternion of the held brick from its free joint: after `mjx.step`
    `xpos` is one substep old (kinematics run before the integration), `qpos` is not. A
    rigid grasp has no free joint: its body's pose carried forward over that last substep
    by its new velocity (the integration's own first-order step, cheaper than a second
    kinematics pass; the stale pose lags by up to 4 cm at 10 ms)."""
    if ids.rigid_grasp:
        body = ids.brick_held_body
        lin, ang = velocity(mj_model, ids, data)
        dt = mj_model.opt.timestep
        turn = quat_normalize(jnp.concatenate([jnp.ones(1, ang.dtype), 0.5 * dt * ang]))
        return data.xpos[body] + dt * lin, quat_normalize(quat_mul(turn, data.xquat[body]))
    adr = ids.brick_held_qpos
    return data.qpos[adr : adr + 3], data.qpos[adr + 3 : adr + 7]


def velocity(mj_model, ids, data):
    """The held brick's linear (m/s, of its centre) and angular (rad/s) velocity, world
    frame, after the step: its free joint's, or for a rigid grasp its body's at the new
    joint velocities (every dof of a rigid model moves the brick, so `qvel @ cdof` is its
    spatial velocity (ang, lin) about the tree root's subtree centre of mass, MuJoCo's
    com-based frame; `cvel` holds the same at the old qvel)."""
    if ids.rigid_grasp:
        body = ids.brick_held_body
        twist = data.qvel @ data.cdof
        ang, lin = twist[:3], twist[3:]
        root = int(mj_model.body_rootid[body])
        return lin + jnp.cross(ang, data.xpos[body] - data.subtree_com[root]), ang
    dof = ids.brick_held_dof
    return data.qvel[dof : dof + 3], data.qvel[dof + 3 : dof + 6]


def at_rest(mj_model, ids, config, data):
    """Whether the held brick moves slower than `config.rest_speed` and turns slower than
    `config.rest_rate`."""
    lin, ang = velocity(mj_model, ids, data)
    return (jnp.linalg.norm(lin) < config.rest_speed) & (
        jnp.linalg.norm(ang) < config.rest_rate
    )


def pads_pressing(ids, data):
    """Whether the gripper's pads still press on the held brick: the finger aperture (fully
    open less both fingers' closing travel) has not yet cleared the brick's width by
    `cell.PAD_CLEARANCE`."""
    aperture = cell.GRIPPER_MAX_APERTURE - jnp.sum(data.qpos[ids.finger_qpos])
    return aperture < cell.BRICK_SIZE[1] + cell.PAD_CLEARANCE


def collides(mj_model, ids, config, data):
    """Whether the held brick is deeper than `config.collision_depth` in a placed brick or the
    floor: from MJX's contacts, plus the analytic depths where `config.physics` drops
    those contact pairs."""
    contact = engine.contacts(data)
    held = ids.brick_held_geom
    involves_brick = (contact.geom1 == held) | (contact.geom2 == held)
    other = jnp.where(contact.geom1 == held, contact.geom2, contact.geom1)
    obstacle = jnp.isin(other, jnp.asarray(ids.obstacle_geoms))
    deep = contact.dist < -config.collision_depth
    hit = jnp.any(involves_brick & obstacle & deep)
    if config.physics.analytic_wall:
        hit = hit | (jnp.max(wall_penetration(mj_model, ids, data)) > config.collision_depth)
    if config.physics.analytic_floor:
        hit = hit | (floor_penetration(mj_model, ids, data) > config.collision_depth)
    return hit


def floor_penetration(mj_model, ids, data):
    """How far (m) the held brick's lowest corner is below the floor plane z = 0."""
    pos, quat = pose(mj_model, ids, data)
    half = 0.5 * jnp.asarray(cell.BRICK_SIZE, jnp.float32)
    reach = jnp.sum(jnp.abs(quat_to_matrix(quat)[2, :]) * half)
    return reach - pos[2]


def wall_penetration(mj_model, ids, data):
    """(18,) overlap depth of the held brick with each wall brick (m; parked bricks are
    metres away, so negative), by the separating-axis test on the two boxes."""
    pos, quat = pose(mj_model, ids, data)
    half = 0.5 * jnp.asarray(cell.BRICK_SIZE, jnp.float32)
    wall_pos = data.mocap_pos[ids.wall_mocap]
    wall_rot = quat_to_matrix(data.mocap_quat[ids.wall_mocap])
    depth = contact_lib.box_penetration(
        pos[None], quat_to_matrix(quat)[None], half, wall_pos, wall_rot, half
    )
    return depth
