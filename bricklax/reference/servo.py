"""The reference arm's servo: the MJCF's position actuators (kp, kv, armature and force limit,
read from scene.xml) and one substep of them as MuJoCo's Euler step integrates them, realised
by PyBullet's velocity motors (`ReferenceConfig.servo = "matched"`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import NamedTuple

import numpy as np
import pybullet as pb

from bricklax.reference.scene import TIMESTEP, Scene
from bricklax.sim import cell, model

_VELOCITY_MOTOR_FORCE = 1e7  # N m: the velocity motors always reach their target


class ServoParams(NamedTuple):
    """The MJCF arm actuators and joints, per joint_1..joint_6."""

    kp: np.ndarray
    kv: np.ndarray
    armature: np.ndarray
    effort: np.ndarray  # actuatorfrcrange upper bound


def servo_params(scene=None) -> ServoParams:
    """Read kp, kv, armature and the force limit of each arm joint from scene.xml."""
    root = ET.parse(scene if scene is not None else model.scene_path()).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    actuators = {a.get("name"): a for a in root.iter("general")}
    rows = []
    for name in cell.JOINT_NAMES:
        act, joint = actuators[name], joints[name]
        gain = float(act.get("gainprm").split()[0])
        bias = [float(v) for v in act.get("biasprm").split()]
        if act.get("biastype") != "affine" or not np.isclose(bias[1], -gain):
            raise ValueError(f"scene actuator {name!r} is not a position servo (affine, kp = -b1)")
        frc = joint.get("actuatorfrcrange")
        rows.append((gain, -bias[2], float(joint.get("armature", 0.0)),
                     float(frc.split()[1]) if frc else np.inf))
    kp, kv, arm, eff = (np.array(c) for c in zip(*rows, strict=True))
    return ServoParams(kp, kv, arm, eff)


def matched_substep(c: int, scene: Scene, s: ServoParams, q_cmd) -> None:
    """One substep of MuJoCo's position actuators + armature, as its Euler step integrates,
    set as the arm's velocity-motor targets in client `c`."""
    joints = scene.arm_joints + scene.finger_joints
    zeros = [0.0] * len(joints)
    states = pb.getJointStates(scene.robot, joints, physicsClientId=c)
    q8 = [st[0] for st in states]
    v8 = [st[1] for st in states]
    q, v = np.array(q8[:6]), np.array(v8[:6])
    dyn, dc = scene.dynamics_robot, scene.dynamics_client
    mass = np.array(pb.calculateMassMatrix(dyn, q8, physicsClientId=dc))[:6, :6]
    # arm + brick Coriolis and gravity, less the links' gravity (compensated, gravcomp="1")
    bias = np.subtract(
        pb.calculateInverseDynamics(dyn, q8, v8, zeros, physicsClientId=dc),
        pb.calculateInverseDynamics(scene.robot, q8, zeros, zeros, physicsClientId=c),
    )[:6]
    force = np.clip(s.kp * (q_cmd - q) - s.kv * v, -s.effort, s.effort)
    # scene.xml integrates with Euler: the actuator damping is explicit, as here
    lhs = mass + np.diag(s.armature)
    v_new = v + TIMESTEP * np.linalg.solve(lhs, force - bias)
    pb.setJointMotorControlArray(
        scene.robot, scene.arm_joints, pb.VELOCITY_CONTROL, targetVelocities=v_new,
        forces=[_VELOCITY_MOTOR_FORCE] * len(scene.arm_joints), physicsClientId=c,
    )
