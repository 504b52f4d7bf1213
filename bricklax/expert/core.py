"""The batched IK expert: waypoints, phase rule and damped-least-squares IK in JAX.

The expert is a pure function of the env state (`expert_plan(env, data, info)`), so DAgger can
label any state the policy visits. From the held brick's current pose it picks a phase:

* approach: the brick is not yet straight above its target (horizontal error > `align_pos`,
  or any angle error > `align_angle_deg`): go to the pre-place pose, the target raised by
  `clearance`, the tool pointing straight down and the brick's long axis along the target yaw
  or the target yaw + pi (the brick is symmetric), whichever joint goal is reached sooner from
  the post-pick configuration (so the choice depends on the target only, `yaw_reference`);
* descend: the brick is above its target: the next waypoint is `descent_speed * control_dt`
  lower on the vertical through the target, the target itself for the last step, so the arm
  stops exactly there and the env's at-rest success fires.

Every waypoint is turned into a joint goal by damped-least-squares IK on the tcp site (the held
brick's centre), `mjx.kinematics` + `mjx.com_pos` + `mjx.jac` over the arm dofs in a fixed-length
`lax.scan`, clipped to the joint limits. The action moves all joints synchronously toward that
goal: the joint step is scaled so that no joint exceeds its rated speed, a straight line in joint
space that the env's own speed clip never bends.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from bricklax.sim import cell, designs, grasp, model, reward
from bricklax.sim.contract import normalize_joints
from bricklax.sim.env import BrickEnv
from bricklax.sim.kinematics import ArmChain
from bricklax.sim.rotations import (
    matrix_to_quat,
    quat_conjugate,
    quat_from_yaw,
    quat_mul,
    quat_to_rotvec,
    quat_yaw,
)

APPROACH, DESCEND = 0, 1
_FLIP_X = np.array([0.0, 1.0, 0.0, 0.0])  # half turn about x: tool z points down
WRIST_TURNS = np.array([False, False, False, True, False, True])  # joints free to turn 2 pi


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """Waypoint, phase and IK settings of the expert (both the JAX and the mink one)."""

    clearance: float = 0.12  # m, pre-place height above the target
    # m/s of the descent waypoint below the brick; the servos lag, so the brick moves at about
    # 60% of it (18 control steps for the 0.12 m). Slow enough that the wrist keeps within the
    # alignment gate on the way down (a faster descent sent some bricks back up, over and over)
    descent_speed: float = 0.30
    # m, horizontal error below which the brick is "above" its target, and the angle gate. Loose
    # enough that a student's regression can meet them (it need not hover at the pre-place height
    # for an alignment it cannot resolve); the placement stays exact because the descent
    # waypoint lies on the vertical through the target, so its IK takes out what the gate lets
    # through (benchmarks/RESULTS.md compares these gates with tighter ones)
    align_pos: float = 0.02
    align_angle_deg: float = 4.0
    # the same gates at the target height; between the pre-place height and the target they
    # are interpolated linearly in the height (looser low gates keep a descending brick going
    # down instead of sending it back up over a few millimetres). Equal to the top gates by
    # default, so the interpolation is a no-op; kept for tests/expert/test_expert.py and the gate
    # variants of benchmarks/dagger_sweep.py (`expert.align_pos_low=...`)
    align_pos_low: float = 0.02
    align_angle_low_deg: float = 4.0
    speed_fraction: float = 0.98  # of the rated joint speeds: the env's clip never bites
    ik_iterations: int = 40
    ik_damping: float = 0.02  # lambda of the DLS step (J^T (J J^T + lambda^2 I)^-1 e)
    ik_max_step: float = 0.4  # rad, largest joint change of one IK iteration
    reach_pos: float = 1e-3  # m: an IK residual above this (or reach_angle_deg) is unreachable
    reach_angle_deg: float = 0.1
    # which of the two pre-place yaws (yaw, yaw + pi: the same brick pose) to take: the one whose
    # joint goal is reached sooner from the post-pick configuration ("post_pick": a function of
    # the target alone, so every state of an episode, the expert's or a student's, is labelled
    # towards the same yaw) or from the current joints ("current": a student halfway between the
    # two is labelled towards either, a label that flips there). "current" is kept for
    # tests/expert/test_expert.py, which shows that flip against the default
    yaw_reference: str = "post_pick"

    def __post_init__(self):
        if self.yaw_reference not in ("post_pick", "current"):
            raise ValueError(
                f"ExpertConfig.yaw_reference is {self.yaw_reference!r}: use 'post_pick' or "
                "'current'"
            )


class ExpertPlan(NamedTuple):
    """What the expert decided for one state (leading batch axes under vmap)."""

    action: jax.Array  # (6,) normalized joint targets in [-1, 1]
    q_goal: jax.Array  # (6,) IK joint goal of the current waypoint
    phase: jax.Array  # APPROACH or DESCEND
    waypoint_pos: jax.Array  # (3,) tcp position the IK aimed at
    waypoint_quat: jax.Array  # (4,)
    ik_pos_err: jax.Array  # m, residual of q_goal
    ik_ang_err: jax.Array  # rad
    reachable: jax.Array  # bool: pre-place and current waypoint both solved within tolerance


def tool_down_quat(yaw):
    """tcp orientation: tool z straight down, tool x (the brick's long axis) at `yaw`."""
    yaw = jnp.asarray(yaw)
    return quat_mul(quat_from_yaw(yaw), jnp.broadcast_to(jnp.asarray(_FLIP_X, yaw.dtype),
                                                         yaw.shape + (4,)))


def target_yaw(target_quat):
    return quat_yaw(target_quat)


def pose_error(pos, quat, goal_pos, goal_quat):
    """(position error vector, world-frame rotation vector taking quat to goal_quat)."""
    rot = quat_to_rotvec(quat_mul(goal_quat, quat_conjugate(quat)))
    return goal_pos - pos, rot


def synchronous_step(q, q_goal, max_step, xp=jnp):
    """q moved toward q_goal on the joint-space line, no joint farther than its max_step
    (xp = numpy: the mink expert's, in float64)."""
    dq = q_goal - q
    scale = xp.min(xp.where(xp.abs(dq) > 1e-12, max_step / xp.maximum(xp.abs(dq), 1e-12),
                            xp.inf))
    return q + dq * xp.minimum(1.0, scale)


def nearest_turn(q, q_ref):
    """q with joint_4 and joint_6 moved by whole turns to the value nearest q_ref (same pose),
    where that stays within the limits: DLS may wind the wrist the long way round."""
    wrapped = q_ref + _wrap(q - q_ref)
    lo, hi = jnp.asarray(cell.JOINT_LOWER, q.dtype), jnp.asarray(cell.JOINT_UPPER, q.dtype)
    ok = WRIST_TURNS & (wrapped >= lo) & (wrapped <= hi)
    return jnp.where(ok, wrapped, q)


def motion_time(q, q_goal, xp=jnp):
    """Seconds to reach q_goal at the rated joint speeds (the slowest joint decides; xp = numpy:
    the mink expert's, in float64)."""
    t = xp.abs(q_goal - q) / xp.asarray(cell.JOINT_MAX_SPEED, q.dtype)
    return xp.max(t, axis=-1) + 1e-3 * xp.sum(t, axis=-1)  # ties: the smaller motion


def yaw_times(q, q_goals, config: ExpertConfig):
    """Motion times (2,) to the two pre-place joint goals from the configuration that decides
    the yaw (`config.yaw_reference`), wrist goals taken by whole turns nearest to it."""
    if config.yaw_reference == "current":
        return jax.vmap(motion_time, in_axes=(None, 0))(q, q_goals)
    ref = jnp.asarray(cell.Q_POST_PICK, q.dtype)
    near = jax.vmap(nearest_turn, in_axes=(0, None))(q_goals, ref)
    return jax.vmap(motion_time, in_axes=(None, 0))(ref, near)


class TcpIK:
    """Damped-least-squares IK of the tcp site over the arm joints, in JAX (jit/vmap-able).

    kinematics="chain" (default) uses `kinematics.ArmChain`; "mjx" the scene's `mjx.kinematics` +
    `mjx.com_pos` + `mjx.jac` (same result, slow on CPU, for cross-checks and GPUs).
    """

    def __init__(self, env: BrickEnv | mujoco.MjModel, config: ExpertConfig = ExpertConfig(),
                 kinematics: str = "chain"):
        if kinematics not in ("chain", "mjx"):
            raise ValueError(f"kinematics = {kinematics!r} is not 'chain' or 'mjx'")
        mj_model = env if isinstance(env, mujoco.MjModel) else env.mj_model
        self.ids = model.scene_ids(mj_model)
        self.mx = model.load_mjx_model(mj_model) if kinematics == "mjx" else None
        self.config = config
        self.kinematics = kinematics
        self.chain = ArmChain(mj_model, self.ids)
        self.site_body = int(mj_model.site_bodyid[self.ids.tcp_site])
        self.lower = jnp.asarray(cell.JOINT_LOWER, jnp.float32)
        self.upper = jnp.asarray(cell.JOINT_UPPER, jnp.float32)

    def tcp_pose_jac(self, data: mjx.Data, q):
        """tcp position, quaternion and (6, 6) Jacobian at arm joints q (rest of data as is)."""
        if self.kinematics == "chain":
            pos, rot, jac = self.chain.tcp(q)
            return pos, matrix_to_quat(rot), jac
        ids = self.ids
        d = data.replace(qpos=data.qpos.at[ids.arm_qpos].set(q))
        d = mjx.com_pos(self.mx, mjx.kinematics(self.mx, d))
        pos = d.site_xpos[ids.tcp_site]
        jacp, jacr = mjx.jac(self.mx, d, pos, self.site_body)
        dofs = jnp.asarray(ids.arm_dofs)
        jac = jnp.concatenate([jacp[dofs].T, jacr[dofs].T], axis=0)
        return pos, matrix_to_quat(d.site_xmat[ids.tcp_site]), jac

    def solve(self, data: mjx.Data, q_seed, goal_pos, goal_quat):
        """Joints reaching the tcp goal from q_seed: (q, position residual, angle residual)."""
        cfg = self.config
        goal_pos = goal_pos.astype(jnp.float32)
        goal_quat = goal_quat.astype(jnp.float32)
        lam2 = cfg.ik_damping**2

        def iterate(q, _):
            pos, quat, jac = self.tcp_pose_jac(data, q)
            e_pos, e_rot = pose_error(pos, quat, goal_pos, goal_quat)
            e = jnp.concatenate([e_pos, e_rot])
            dq = jac.T @ jnp.linalg.solve(jac @ jac.T + lam2 * jnp.eye(6, dtype=q.dtype), e)
            dq = dq * jnp.minimum(1.0, cfg.ik_max_step / (jnp.max(jnp.abs(dq)) + 1e-12))
            return jnp.clip(q + dq, self.lower, self.upper), None

        q_seed = q_seed.astype(jnp.float32)
        q, _ = jax.lax.scan(iterate, q_seed, None, length=cfg.ik_iterations)
        q = nearest_turn(q, q_seed)
        pos, quat, _ = self.tcp_pose_jac(data, q)
        e_pos, e_rot = pose_error(pos, quat, goal_pos, goal_quat)
        return q, jnp.linalg.norm(e_pos), jnp.linalg.norm(e_rot)

    def within_tolerance(self, pos_err, ang_err):
        cfg = self.config
        return (pos_err < cfg.reach_pos) & (ang_err < np.deg2rad(cfg.reach_angle_deg))


def waypoints(brick_pos, brick_quat, target_pos, target_quat, control_dt, config: ExpertConfig):
    """The phase and the tcp goals the phase rule needs, from the held brick's pose.

    Returns (phase, pre-place positions (2, 3) and quats (2, 4) for yaw and yaw + pi, the
    descent waypoint position (3,) and quat (4,)). Pure jax.numpy: the mink reference shares it.
    """
    err = reward.placement_error(brick_pos, brick_quat, target_pos, target_quat)
    horizontal = jnp.linalg.norm(brick_pos[:2] - target_pos[:2])
    up = jnp.clip((brick_pos[2] - target_pos[2]) / config.clearance, 0.0, 1.0)
    gate_pos = config.align_pos_low + (config.align_pos - config.align_pos_low) * up
    gate_ang = config.align_angle_low_deg + (
        config.align_angle_deg - config.align_angle_low_deg) * up
    above = (horizontal < gate_pos) & jnp.all(
        err.angles < jnp.deg2rad(gate_ang)
    ) & (brick_pos[2] >= target_pos[2] - 0.02)
    phase = jnp.where(above, DESCEND, APPROACH)

    yaw = target_yaw(target_quat)
    yaws = jnp.stack([yaw, yaw + jnp.pi])
    pre_pos = jnp.broadcast_to(target_pos + jnp.array([0.0, 0.0, config.clearance]), (2, 3))
    pre_quat = tool_down_quat(yaws)

    # descent: keep the candidate yaw the brick already shows (its long axis, tool x)
    heading = quat_yaw(brick_quat)
    flip = jnp.abs(_wrap(heading - yaw)) > jnp.pi / 2
    down_quat = tool_down_quat(jnp.where(flip, yaw + jnp.pi, yaw))
    height = brick_pos[2] - target_pos[2]
    step = config.descent_speed * control_dt
    next_height = jnp.where(height > step, height - step, 0.0)
    down_pos = target_pos + jnp.array([0.0, 0.0, 1.0]) * jnp.minimum(next_height, config.clearance)
    return phase, pre_pos, pre_quat, down_pos, down_quat


def _wrap(angle):
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def expert_plan(env: BrickEnv, data: mjx.Data, info, config: ExpertConfig = ExpertConfig(),
                ik: TcpIK | None = None) -> ExpertPlan:
    """The expert's decision for one world's state (vmap it for a batch)."""
    ik = ik if ik is not None else TcpIK(env, config)
    ids = env.ids
    q = data.qpos[ids.arm_qpos].astype(jnp.float32)
    brick_pos, brick_quat = env.held_brick_pose(data)
    phase, pre_pos, pre_quat, down_pos, down_quat = waypoints(
        brick_pos, brick_quat, info["target_pos"], info["target_quat"], env.control_dt, config
    )
    # three IK problems at once: pre-place for both yaws, and the descent waypoint
    goal_pos = jnp.concatenate([pre_pos, down_pos[None]], axis=0)
    goal_quat = jnp.concatenate([pre_quat, down_quat[None]], axis=0)
    if env.config.uncertainty.grasp:
        # privileged: the brick sits off the tcp, so the tcp goes where it puts the brick at
        # the waypoint; the offset is read from the true poses (the tcp's forward kinematics
        # and the brick's free joint), not from the draw, so the pads' push is included
        goal_pos, goal_quat = jax.vmap(grasp.tcp_for_brick, in_axes=(0, 0, None))(
            goal_pos, goal_quat, held_offset(ik, data, q, brick_pos, brick_quat))
    qs, pos_errs, ang_errs = jax.vmap(ik.solve, in_axes=(None, None, 0, 0))(
        data, q, goal_pos, goal_quat
    )
    ok = ik.within_tolerance(pos_errs, ang_errs)
    # pre-place yaw: the solved candidate reached sooner (from the post-pick configuration, or
    # from q); an unsolved one only if both fail
    times = yaw_times(q, qs[:2], config) + jnp.where(ok[:2], 0.0, 1e3)
    pick = jnp.argmin(times)
    descend = phase == DESCEND
    q_goal = jnp.where(descend, qs[2], qs[pick])
    max_step = jnp.asarray(cell.JOINT_MAX_SPEED * env.control_dt * config.speed_fraction,
                           jnp.float32)
    q_next = synchronous_step(q, q_goal, max_step)
    action = jnp.clip(normalize_joints(q_next), -1.0, 1.0)
    return ExpertPlan(
        action=action.astype(jnp.float32),
        q_goal=q_goal,
        phase=phase.astype(jnp.int32),
        waypoint_pos=jnp.where(descend, goal_pos[2], goal_pos[pick]),
        waypoint_quat=jnp.where(descend, goal_quat[2], goal_quat[pick]),
        ik_pos_err=jnp.where(descend, pos_errs[2], pos_errs[pick]),
        ik_ang_err=jnp.where(descend, ang_errs[2], ang_errs[pick]),
        reachable=ok[pick] & jnp.where(descend, ok[2], True),
    )


def held_offset(ik: TcpIK, data: mjx.Data, q, brick_pos, brick_quat):
    """The held brick's pose in the tcp frame at joints q, (7,) as `grasp.draw` gives it."""
    tcp_pos, tcp_quat, _ = ik.tcp_pose_jac(data, q)
    return grasp.offset_of(tcp_pos, tcp_quat, brick_pos, brick_quat)


def expert_action(env: BrickEnv, data: mjx.Data, info, config: ExpertConfig = ExpertConfig()):
    """The expert's action (6,) in [-1, 1] for one world's state."""
    return expert_plan(env, data, info, config).action


class BatchedExpert:
    """The expert over a batch of env states: `plan(states)` and `__call__(states) -> actions`,
    each jitted once."""

    def __init__(self, env: BrickEnv, config: ExpertConfig = ExpertConfig()):
        self.env, self.config = env, config
        self.ik = TcpIK(env, config)
        one = lambda d, i: expert_plan(env, d, i, config, self.ik)  # noqa: E731
        self._plan = jax.jit(jax.vmap(one))

    def plan(self, states) -> ExpertPlan:
        return self._plan(states.pipeline_state, states.info)

    def __call__(self, states) -> jax.Array:
        return self.plan(states).action


def make_expert_policy(env: BrickEnv, config: ExpertConfig = ExpertConfig()):
    """A jitted fn(states) -> actions (n_worlds, 6) for the batched env."""
    expert = BatchedExpert(env, config)
    return expert.__call__


# --- Reachability ----------------------------------------------------------------------------
def solve_placement(ik: TcpIK, q_start, target_pos, target_quat, data=None):
    """IK of a brick's pre-place pose (the yaw reached sooner from q_start) and then of its place
    pose seeded there: (q_pre, q_place, worst position residual, worst angle residual)."""
    cfg = ik.config
    yaw = target_yaw(target_quat)
    pre_pos = target_pos + jnp.array([0.0, 0.0, cfg.clearance], target_pos.dtype)
    quats = tool_down_quat(jnp.stack([yaw, yaw + jnp.pi]))
    qs, pos_errs, ang_errs = jax.vmap(ik.solve, in_axes=(None, None, None, 0))(
        data, q_start, pre_pos, quats
    )
    ok = ik.within_tolerance(pos_errs, ang_errs)
    times = jax.vmap(motion_time, in_axes=(None, 0))(q_start, qs) + jnp.where(ok, 0.0, 1e3)
    pick = jnp.argmin(times)
    q_place, pos_err, ang_err = ik.solve(data, qs[pick], target_pos, quats[pick])
    return (qs[pick], q_place, jnp.maximum(pos_errs[pick], pos_err),
            jnp.maximum(ang_errs[pick], ang_err))


class ReachabilityCheck:
    """`check(design) -> bool`: every brick's pre-place and place pose solved from the
    post-pick configuration within the expert's tolerance (1 mm, 0.1 deg); jitted once."""

    def __init__(self, mj_model: mujoco.MjModel | None = None,
                 config: ExpertConfig = ExpertConfig()):
        self.ik = TcpIK(mj_model if mj_model is not None else model.load_model(), config)

        def residuals(params):
            pos, quat = designs.brick_targets_jax(params.astype(jnp.float32))
            q0 = jnp.asarray(cell.Q_POST_PICK, jnp.float32)
            _, _, pos_err, ang_err = jax.vmap(
                lambda p, q: solve_placement(self.ik, q0, p, q)
            )(pos.astype(jnp.float32), quat.astype(jnp.float32))
            return pos_err, ang_err

        self.residuals = jax.jit(residuals)
        self.targets_residuals = jax.jit(jax.vmap(
            lambda p, q: solve_placement(self.ik, jnp.asarray(cell.Q_POST_PICK, jnp.float32),
                                         p, q)[2:]
        ))

    def __call__(self, design) -> bool:
        params = design.params if isinstance(design, designs.Design) else np.asarray(design)
        pos_err, ang_err = self.residuals(jnp.asarray(params, jnp.float32))
        return bool(np.all(np.asarray(self.ik.within_tolerance(pos_err, ang_err))))

    def targets_reachable(self, target_pos, target_quat) -> np.ndarray:
        """Per-target flags (n,) for explicit brick poses (n, 3), (n, 4)."""
        pos_err, ang_err = self.targets_residuals(jnp.asarray(target_pos, jnp.float32),
                                                  jnp.asarray(target_quat, jnp.float32))
        return np.asarray(self.ik.within_tolerance(pos_err, ang_err))


_REACHABILITY: list[ReachabilityCheck] = []


def design_reachable(design) -> bool:
    """True when the expert's IK solves every brick of `design` (pre-place and place poses)
    within 1 mm and 0.1 deg and the joint limits; for `designs.sample_designs(reachable=...)`."""
    if not _REACHABILITY:
        _REACHABILITY.append(ReachabilityCheck())
    return _REACHABILITY[0](design)
