"""The mink expert: the same waypoints and phase rule, IK by mink's QP (CPU, one state).

Ground truth for the batched JAX expert. `MinkIK`, the one mink IK of bricklax (the scripted
pick, `expert.pick`, solves its pile poses with it too), solves each IK step as a QP (daqp)
with a `FrameTask` on the tcp site, a `PostureTask` holding the finger joints (the held
brick's free joint is left out of posture by mink; its dofs see no task and stay put),
`ConfigurationLimit` and a `VelocityLimit` at the arm's rated speeds, iterated until the tcp
error is below `tol_pos` / `tol_ang`.

`import mink` below is absolute: it finds the installed mink package, not this module.
"""

from __future__ import annotations

import functools

import jax
import mink
import mujoco
import numpy as np

from bricklax.expert import core
from bricklax.expert.core import DESCEND, WRIST_TURNS, ExpertConfig, ExpertPlan, waypoints
from bricklax.sim import cell, grasp
from bricklax.sim.contract import normalize_joints
from bricklax.sim.env import BrickEnv
from bricklax.sim.kinematics import ArmChain

# the waypoint rule is shared with the JAX expert (float32, as there); jitted once per config
_waypoints = functools.lru_cache(maxsize=None)(
    lambda dt, config: jax.jit(lambda *poses: waypoints(*poses, dt, config))
)


def nearest_turn(q, q_ref):
    """NumPy `core.nearest_turn`: joint_4/joint_6 by whole turns nearest q_ref, within limits.
    Its own, not `core.nearest_turn` in NumPy: it adds the wrapped difference to q_ref before
    the - pi, the JAX one after, and the two round apart (in about 8% of float64 cases)."""
    wrapped = q_ref + (q - q_ref + np.pi) % (2 * np.pi) - np.pi
    ok = WRIST_TURNS & (wrapped >= cell.JOINT_LOWER) & (wrapped <= cell.JOINT_UPPER)
    return np.where(ok, wrapped, q)


class MinkIK:
    """tcp IK with mink on the scene model; arm joints only. With `nearest_turns` (the
    expert's) joint_4 and joint_6 of a solution are moved by whole turns nearest the start
    configuration (`nearest_turn`); without (the pick's) a solution is mink's as it ends."""

    def __init__(self, mj_model: mujoco.MjModel, ids, dt: float = 0.04, max_iterations: int = 400,
                 tol_pos: float = 1e-7, tol_ang: float = 1e-7, nearest_turns: bool = True):
        self.model, self.ids = mj_model, ids
        self.dt, self.max_iterations = dt, max_iterations
        self.tol_pos, self.tol_ang = tol_pos, tol_ang
        self.nearest_turns = nearest_turns
        self.configuration = mink.Configuration(mj_model)
        self.frame = mink.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0)
        posture_cost = np.zeros(mj_model.nv)
        finger_dofs = mj_model.jnt_dofadr[ids.finger_joints]
        posture_cost[finger_dofs] = 1.0
        self.posture = mink.PostureTask(mj_model, cost=posture_cost)
        speeds = dict(zip(cell.JOINT_NAMES, cell.JOINT_MAX_SPEED, strict=True))
        self.limits = [mink.ConfigurationLimit(mj_model), mink.VelocityLimit(mj_model, speeds)]
        self.iterations = 0  # of the last solve

    def tcp_pose(self):
        """tcp position (3,) and quaternion (4,) of the configuration as it stands."""
        data = self.configuration.data
        site = self.ids.tcp_site
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[site])
        return data.site_xpos[site].copy(), quat

    def tcp_at(self, qpos_full):
        """tcp position (3,) and quaternion (4,) at the full configuration `qpos_full`."""
        self.configuration.update(np.array(qpos_full, np.float64))
        return self.tcp_pose()

    def solve(self, qpos_full, goal_pos, goal_quat):
        """Arm joints reaching the tcp goal from the state's qpos: (q, pos and ang residual)."""
        ids = self.ids
        qpos = np.array(qpos_full, np.float64)
        self.configuration.update(qpos)
        self.posture.set_target(qpos)
        self.frame.set_target(
            mink.SE3.from_rotation_and_translation(
                mink.SO3(np.asarray(goal_quat, np.float64)), np.asarray(goal_pos, np.float64)
            )
        )
        tasks = [self.frame, self.posture]
        k = 0
        for k in range(self.max_iterations):  # noqa: B007 (k is kept: iterations used)
            err = self.frame.compute_error(self.configuration)
            if np.linalg.norm(err[:3]) < self.tol_pos and np.linalg.norm(err[3:]) < self.tol_ang:
                break
            vel = mink.solve_ik(self.configuration, tasks, self.dt, "daqp", damping=1e-9,
                                limits=self.limits)
            self.configuration.integrate_inplace(vel, self.dt)
        self.iterations = k
        q = self.configuration.q[ids.arm_qpos].copy()
        if self.nearest_turns:
            q = nearest_turn(q, qpos[ids.arm_qpos])
        qpos[ids.arm_qpos] = q
        self.configuration.update(qpos)
        pos, quat = self.tcp_pose()
        d_pos = np.linalg.norm(np.asarray(goal_pos) - pos)
        rel = np.empty(3)
        mujoco.mju_subQuat(rel, np.asarray(goal_quat, np.float64), quat)
        return q, float(d_pos), float(np.linalg.norm(rel))


class MinkExpert:
    """The expert of `bricklax.expert.core` with mink IK: `plan(data, info)` for ONE world.

    `data` is one world's scene data (an unbatched mjx.Data, or mujoco.MjData);
    `info` the env's per-world info (target_pos, target_quat).
    """

    def __init__(self, env: BrickEnv, config: ExpertConfig | None = None, **ik_kwargs):
        self.env, self.config = env, config if config is not None else ExpertConfig()
        self.ik = MinkIK(env.mj_model, env.ids, **ik_kwargs)
        self._chain = ArmChain(env.mj_model, env.ids)  # tcp forward kinematics (grasp offset)

    def plan(self, data, info) -> ExpertPlan:
        cfg, ids = self.config, self.env.ids
        qpos = np.asarray(data.qpos, np.float64)
        q = qpos[ids.arm_qpos]
        brick_pos, brick_quat = (np.asarray(x, np.float64) for x in self.env.held_brick_pose(data))
        target_pos = np.asarray(info["target_pos"], np.float64)
        target_quat = np.asarray(info["target_quat"], np.float64)
        phase, pre_pos, pre_quat, down_pos, down_quat = (
            np.asarray(x, np.float64)
            for x in _waypoints(self.env.control_dt, cfg)(
                brick_pos, brick_quat, target_pos, target_quat
            )
        )
        goals_pos = [pre_pos[0], pre_pos[1], down_pos]
        goals_quat = [pre_quat[0], pre_quat[1], down_quat]
        if self.env.config.uncertainty.grasp:  # privileged, as the JAX expert: tcp goals that
            # put the offset brick at the waypoints
            tcp_pos, tcp_quat = self._chain.tcp_pose(np.asarray(q, np.float32))
            offset = grasp.offset_of(tcp_pos, tcp_quat, brick_pos, brick_quat)
            moved = [grasp.tcp_for_brick(p, r, offset) for p, r in zip(goals_pos, goals_quat,
                                                                        strict=True)]
            goals_pos = [np.asarray(p, np.float64) for p, _ in moved]
            goals_quat = [np.asarray(r, np.float64) for _, r in moved]
        descend = int(phase) == DESCEND
        solved, ok = [], []
        # the descent waypoint is only needed while descending; pre-place always (yaw choice)
        for j in (0, 1, 2) if descend else (0, 1):
            qj, e_pos, e_ang = self.ik.solve(qpos, goals_pos[j], goals_quat[j])
            solved.append((qj, e_pos, e_ang))
            ok.append(e_pos < cfg.reach_pos and e_ang < np.deg2rad(cfg.reach_angle_deg))
        ref = q if cfg.yaw_reference == "current" else cell.Q_POST_PICK
        times = [float(core.motion_time(ref, nearest_turn(solved[j][0], ref), np))
                 + (0.0 if ok[j] else 1e3) for j in (0, 1)]
        pick = int(np.argmin(times))
        use = 2 if descend else pick
        q_goal, e_pos, e_ang = solved[use]
        max_step = cell.JOINT_MAX_SPEED * self.env.control_dt * cfg.speed_fraction
        q_next = core.synchronous_step(q, q_goal, max_step, np)
        action = np.clip(normalize_joints(q_next, np), -1.0, 1.0)
        return ExpertPlan(
            action=action,
            q_goal=q_goal,
            phase=np.int32(phase),
            waypoint_pos=goals_pos[use],
            waypoint_quat=goals_quat[use],
            ik_pos_err=np.float64(e_pos),
            ik_ang_err=np.float64(e_ang),
            reachable=np.bool_(ok[pick] and (ok[2] if descend else True)),
        )

    def action(self, data, info) -> np.ndarray:
        return self.plan(data, info).action


def agreement_states(env: BrickEnv, base, pool, n: int, seed: int = 0):
    """n batched test states built from one world of `base` (a batch of env states): random
    designs of `pool` and bricks; even cases with the arm near the post-pick pose (approach),
    odd ones with the held brick straight above its target, up to 0.15 m (descent). Only what
    the experts read is set: the arm and held-brick qpos, target_pos and target_quat."""
    import jax.numpy as jnp

    from bricklax.expert.core import TcpIK, target_yaw, tool_down_quat
    from bricklax.sim import designs
    from bricklax.sim.rotations import matrix_to_quat

    if env.ids.rigid_grasp:
        raise ValueError("agreement_states sets the held brick's free joint: use an env whose "
                         "wall_contacts is not 'rigid'")
    rng = np.random.default_rng(seed)
    ik = TcpIK(env)
    targets = [designs.brick_targets(pool[k % len(pool)]) for k in range(n)]
    bricks = rng.integers(0, cell.N_WALL_BRICKS, n)
    t_pos = np.stack([t[0][b] for t, b in zip(targets, bricks, strict=True)]).astype(np.float32)
    t_quat = np.stack([t[1][b] for t, b in zip(targets, bricks, strict=True)]).astype(np.float32)
    heights = rng.uniform(0.0, 0.15, n).astype(np.float32)
    flips = (np.pi * rng.integers(0, 2, n)).astype(np.float32)
    noise = rng.normal(0.0, 0.15, (n, 6)).astype(np.float32)
    above = np.arange(n) % 2 == 1

    @jax.jit
    def build(base):
        one = jax.tree.map(lambda x: x[0], base)
        states = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), one)
        goal = jnp.asarray(t_pos) + jnp.stack([0 * heights, 0 * heights, heights], -1)
        quat = tool_down_quat(target_yaw(jnp.asarray(t_quat)) + flips)
        q0 = jnp.broadcast_to(jnp.asarray(cell.Q_POST_PICK, jnp.float32), (n, 6))
        q_above = jax.vmap(ik.solve, in_axes=(None, 0, 0, 0))(None, q0, goal, quat)[0]
        q = jnp.where(above[:, None], q_above, q0 + noise)
        tcp_pos, tcp_rot, _ = jax.vmap(ik.chain.tcp)(q)
        brick = jnp.concatenate([tcp_pos, matrix_to_quat(tcp_rot)], -1)  # welded at the tcp
        adr = env.ids.brick_held_qpos
        qpos = states.pipeline_state.qpos.at[:, env.ids.arm_qpos].set(q)
        qpos = qpos.at[:, adr : adr + 7].set(brick)
        info = dict(states.info, target_pos=jnp.asarray(t_pos), target_quat=jnp.asarray(t_quat))
        return states.replace(pipeline_state=states.pipeline_state.replace(qpos=qpos), info=info)

    return build(base)
