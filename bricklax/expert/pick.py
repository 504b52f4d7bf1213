"""The scripted pick from the brick pile, as a joint trajectory, and its MuJoCo C simulation.

The paper scripts the pick; so does bricklax. `scripted_pick` returns joint-angle targets and
gripper commands at the env's control rate, from a start configuration (home, or where the last
placement ended) to `cell.Q_POST_PICK`, holding a new brick. The motion is built from joint
waypoints only, so MuJoCo, MJX and the PyBullet reference can all replay the same arrays:

  retreat   straight up from the start pose (after a placement: the gripper leaves the wall)
  transfer  joint-space move to above the pile's top brick, tool down, fingers open
  descend   straight down until the tcp is at the brick's centre
  close     the gripper closes and squeezes, the arm holds still
  lift      straight up to the post-pick pose, ending exactly at Q_POST_PICK
  hold      a short dwell there, so that the hand-over to the env starts at rest

Every move follows a quintic time scaling (zero speed and acceleration at both ends) whose
duration is the slowest joint's at `speed_fraction` of its rated speed, and, on the straight
moves, no less than `cartesian_speed` allows. Pile poses are solved by the mink expert's IK
(`expert.mink.MinkIK`: a tcp FrameTask under joint and speed limits, 300 iterations at most,
no whole-turn wrapping), point by point along each straight move, seeded at Q_POST_PICK so
every solution is on its branch. The motion is NumPy, MuJoCo and mink: nothing to compile.

`simulate_pick` plays a trajectory in MuJoCo C with the `grasp` weld off: the brick starts on
the pile and only the finger pads' friction lifts it. The picked brick is a fifth one on top of
the (visual) pile, which stays PILE_LAYERS high, as if restocked; for the simulation the pile's
top geom is given a contact with the brick (scene.xml gives the pile none).
"""

from __future__ import annotations

import copy
import dataclasses
import weakref
from typing import NamedTuple

import mujoco
import numpy as np

from bricklax.expert.mink import MinkIK
from bricklax.sim import cell, model, world
from bricklax.sim.grasp import offset_of

PHASES = ("retreat", "transfer", "descend", "close", "lift", "hold")
_DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])  # tcp (and held brick) orientation at post-pick
_QUINTIC_PEAK = 1.875  # peak of d/du (10u^3 - 15u^4 + 6u^5)
_PILE_CONTACT_BIT = 2  # contype/conaffinity bit shared only by the pile top and the brick


@dataclasses.dataclass(frozen=True)
class PickConfig:
    """Heights, speeds and dwell times of the scripted pick."""

    approach_height: float = 0.15  # m, tcp above the grasp pose before the descent
    retreat_height: float = 0.12  # m, straight up from the start pose (0: no retreat)
    speed_fraction: float = 0.8  # of the rated joint speeds
    cartesian_speed: float = 0.3  # m/s, peak tcp speed of the straight moves
    close_steps: int = 8  # control steps the arm waits while the gripper closes
    hold_steps: int = 4  # control steps of dwell at Q_POST_PICK
    line_points: int = 12  # IK points per straight move
    control_dt: float = 0.04  # s, the env's (timestep 0.005 x 8 substeps)

    def __post_init__(self):
        if not (0 < self.speed_fraction <= 1):
            raise ValueError(f"PickConfig.speed_fraction = {self.speed_fraction} not in (0, 1]")
        for name in ("approach_height", "retreat_height"):
            if getattr(self, name) < 0:
                raise ValueError(f"PickConfig.{name} must be >= 0")
        if self.cartesian_speed <= 0 or self.control_dt <= 0 or self.line_points < 2:
            raise ValueError("PickConfig: speeds and control_dt > 0, line_points >= 2")


class PickTrajectory(NamedTuple):
    """Commands per control step t = 1 .. T (the start configuration is not included)."""

    q: np.ndarray  # (T, 6) arm joint targets, rad
    grip: np.ndarray  # (T,) `gripper` actuator ctrl
    phase: np.ndarray  # (T,) index into PHASES
    q_start: np.ndarray  # (6,) where the motion starts
    control_dt: float
    grasp_pos: np.ndarray  # (3,) tcp (brick centre) at the grasp: the pile's top brick
    post_pick_pos: np.ndarray  # (3,) tcp at the end

    @property
    def steps(self) -> int:
        return len(self.q)

    def phase_slice(self, name: str) -> slice:
        idx = np.flatnonzero(self.phase == PHASES.index(name))
        return slice(int(idx[0]), int(idx[-1]) + 1) if len(idx) else slice(0, 0)


def pile_brick_pose() -> tuple[np.ndarray, np.ndarray]:
    """Pose of the brick to pick: on top of the PILE_LAYERS pile bricks, long axis along x."""
    height = cell.BRICK_SIZE[2] * cell.PILE_LAYERS + cell.BRICK_HALF[2]
    return cell.PILE_POSITION + np.array([0.0, 0.0, height]), _DOWN_QUAT.copy()


def post_pick_tcp() -> np.ndarray:
    """tcp position at Q_POST_PICK: POST_PICK_LIFT above the pile's top face."""
    top = cell.BRICK_SIZE[2] * cell.PILE_LAYERS
    return cell.PILE_POSITION + np.array([0.0, 0.0, top + cell.POST_PICK_LIFT])


_IK_CACHE: weakref.WeakKeyDictionary[mujoco.MjModel, MinkIK] = weakref.WeakKeyDictionary()
_DEFAULT_MODEL: list[mujoco.MjModel] = []
_IK_ITERATIONS = 300  # per pile pose


def _pick_ik(mj_model: mujoco.MjModel | None) -> MinkIK:
    """One IK per model (the scene's by default): mink's solutions as they end, no turns."""
    if mj_model is None:
        if not _DEFAULT_MODEL:
            _DEFAULT_MODEL.append(model.load_model())
        mj_model = _DEFAULT_MODEL[0]
    if mj_model not in _IK_CACHE:
        _IK_CACHE[mj_model] = MinkIK(mj_model, model.scene_ids(mj_model),
                                     max_iterations=_IK_ITERATIONS, nearest_turns=False)
    return _IK_CACHE[mj_model]


def _post_pick_qpos(ik: MinkIK, q) -> np.ndarray:
    """The post-pick keyframe's full configuration with arm joints q."""
    qpos = ik.model.key(model.POST_PICK_KEY).qpos.copy()
    qpos[ik.ids.arm_qpos] = q
    return qpos


def _tcp(ik: MinkIK, q) -> tuple[np.ndarray, np.ndarray]:
    """tcp position (3,) and quaternion (4,) at arm joints q."""
    return ik.tcp_at(_post_pick_qpos(ik, q))


def _solve_line(ik: MinkIK, q_seed, points, quat):
    """Joints (n, 6) for tcp points (n, 3) at one orientation, each seeded by the one before
    (the first by q_seed); ok (n,) where within 1 mm and 0.1 deg, and the residuals."""
    q, out, e_pos, e_ang = np.asarray(q_seed, float), [], [], []
    for point in np.atleast_2d(points):
        q, dp, da = ik.solve(_post_pick_qpos(ik, q), point, quat)
        out.append(q)
        e_pos.append(dp)
        e_ang.append(da)
    e_pos, e_ang = np.array(e_pos), np.array(e_ang)
    return np.array(out), (e_pos < 1e-3) & (e_ang < np.deg2rad(0.1)), e_pos, e_ang


def _vertical_line(ik: MinkIK, q_seed, start, stop, quat, n: int, what: str):
    """Joint waypoints (n, 6) on the straight tcp line start -> stop, solved from q_seed on."""
    points = np.linspace(start, stop, n)
    q, ok, e_pos, e_ang = _solve_line(ik, q_seed, points, quat)
    if not ok.all():
        k = int(np.argmin(ok))
        raise ValueError(
            f"scripted pick: IK for the {what} at tcp {np.round(points[k], 3)} missed by "
            f"{1e3 * e_pos[k]:.1f} mm / {np.rad2deg(e_ang[k]):.2f} deg; is the pile reachable?"
        )
    return q


def time_scaled(
    waypoints,
    speed_fraction: float,
    control_dt: float,
    cartesian=None,
    cartesian_speed: float = np.inf,
) -> np.ndarray:
    """Joint targets (T, 6) at t = dt .. T dt along the polyline `waypoints` (n, 6), under one
    quintic time scaling: no joint faster than speed_fraction x its rated speed, and with
    `cartesian` tcp points (n, 3) given, the tcp no faster than cartesian_speed."""
    waypoints = np.asarray(waypoints, float)
    vmax = cell.JOINT_MAX_SPEED * speed_fraction
    seg_time = np.max(np.abs(np.diff(waypoints, axis=0)) / vmax, axis=1)  # at top speed
    if cartesian is not None:
        seg_len = np.linalg.norm(np.diff(np.asarray(cartesian, float), axis=0), axis=1)
        seg_time = np.maximum(seg_time, seg_len / cartesian_speed)
    total = float(seg_time.sum())
    if total <= 0.0:
        return waypoints[-1:].copy()
    steps = max(1, int(np.ceil(_QUINTIC_PEAK * total / control_dt)))
    u = np.arange(1, steps + 1) / steps
    s = (10 * u**3 - 15 * u**4 + 6 * u**5) * total  # time-at-top-speed along the polyline
    knots = np.concatenate([[0.0], np.cumsum(seg_time)])
    return np.stack([np.interp(s, knots, waypoints[:, j]) for j in range(6)], axis=1)


def scripted_pick(
    q_start=None, config: PickConfig = PickConfig(), mj_model: mujoco.MjModel | None = None
) -> PickTrajectory:
    """The pick motion from `q_start` (default Q_HOME) to Q_POST_PICK, holding a new brick.

    Gripper commands: open (GRIPPER_CTRL_OPEN) until the close phase, then closed
    (GRIPPER_CTRL_CLOSED: past the brick, so the actuator squeezes at its force limit)."""
    cfg = config
    q_start = np.asarray(cell.Q_HOME if q_start is None else q_start, float)
    if q_start.shape != (6,):
        raise ValueError(f"q_start must have shape (6,), got {q_start.shape}")
    ik = _pick_ik(mj_model)
    q_post = np.asarray(cell.Q_POST_PICK, float)
    grasp, quat = pile_brick_pose()
    above = grasp + np.array([0.0, 0.0, cfg.approach_height])
    top = post_pick_tcp()
    n = cfg.line_points

    moves = []  # (phase, joint targets (T, 6))
    q = q_start
    if cfg.retreat_height > 0:
        start_pos, start_quat = _tcp(ik, q_start)
        line = np.linspace(start_pos, start_pos + [0.0, 0.0, cfg.retreat_height], n)
        q_line, ok, _, _ = _solve_line(ik, q_start, line, start_quat)
        if ok.all():  # a start the IK cannot hold its pose from skips the retreat
            q_line[0] = q_start
            moves.append(
                (
                    "retreat",
                    time_scaled(
                        q_line, cfg.speed_fraction, cfg.control_dt, line, cfg.cartesian_speed
                    ),
                )
            )
            q = q_line[-1]
    descent = _vertical_line(ik, q_post, above, grasp, quat, n, "descent")
    moves.append(
        ("transfer", time_scaled(np.stack([q, descent[0]]), cfg.speed_fraction, cfg.control_dt))
    )
    moves.append(
        (
            "descend",
            time_scaled(
                descent,
                cfg.speed_fraction,
                cfg.control_dt,
                np.linspace(above, grasp, n),
                cfg.cartesian_speed,
            ),
        )
    )
    moves.append(("close", np.repeat(descent[-1:], cfg.close_steps, axis=0)))
    lift = _vertical_line(ik, q_post, grasp, top, quat, n, "lift")
    lift[0], lift[-1] = descent[-1], q_post  # continuous, and exactly the post-pick pose
    moves.append(
        (
            "lift",
            time_scaled(
                lift,
                cfg.speed_fraction,
                cfg.control_dt,
                np.linspace(grasp, top, n),
                cfg.cartesian_speed,
            ),
        )
    )
    moves.append(("hold", np.repeat(q_post[None], cfg.hold_steps, axis=0)))

    q_all = np.concatenate([m for _, m in moves])
    phase = np.concatenate([np.full(len(m), PHASES.index(p)) for p, m in moves])
    closing = phase >= PHASES.index("close")
    grip = np.where(closing, cell.GRIPPER_CTRL_CLOSED, cell.GRIPPER_CTRL_OPEN)
    return PickTrajectory(
        q_all, grip.astype(float), phase.astype(np.int32), q_start, cfg.control_dt, grasp, top
    )


def tcp_path(q, mj_model: mujoco.MjModel | None = None) -> np.ndarray:
    """tcp positions (T, 3) of joint configurations (T, 6)."""
    ik = _pick_ik(mj_model)
    return np.stack([_tcp(ik, qi)[0] for qi in np.atleast_2d(q)])


# --- MuJoCo C simulation -----------------------------------------------------------------
class PickRollout(NamedTuple):
    """What `simulate_pick` recorded after each control step (T = trajectory steps)."""

    q: np.ndarray  # (T, 6) arm joints
    brick_pos: np.ndarray  # (T, 3) picked brick (free body, no weld)
    brick_quat: np.ndarray  # (T, 4)
    tcp_pos: np.ndarray  # (T, 3)
    tcp_quat: np.ndarray  # (T, 4)
    pad_force: np.ndarray  # (T, 2) normal force of each finger pad on the brick, N
    finger_qpos: np.ndarray  # (T, 2)
    geom_xpos: np.ndarray | None  # (T, ngeom, 3), with record_geoms
    geom_xmat: np.ndarray | None  # (T, ngeom, 9)
    data: mujoco.MjData  # the final state


def pick_model(mj_model: mujoco.MjModel | None = None) -> mujoco.MjModel:
    """A copy of the scene in which the held brick rests on (collides with) the pile's top."""
    mj_model = copy.deepcopy(mj_model if mj_model is not None else model.load_model())
    ids = model.scene_ids(mj_model)
    top = _pile_top_geom(mj_model)
    mj_model.geom_contype[ids.brick_held_geom] |= _PILE_CONTACT_BIT
    mj_model.geom_conaffinity[top] |= _PILE_CONTACT_BIT
    # the broad phase filters bodies first, by the OR of their geoms' bits (set at compile)
    mj_model.body_contype[ids.brick_held_body] |= _PILE_CONTACT_BIT
    mj_model.body_conaffinity[mj_model.geom_bodyid[top]] |= _PILE_CONTACT_BIT
    return mj_model


def _pile_top_geom(mj_model: mujoco.MjModel) -> int:
    """The highest static box of the pile (found by position: the pile geoms have no ids)."""
    world = np.flatnonzero(
        (mj_model.geom_bodyid == 0) & (mj_model.geom_type == mujoco.mjtGeom.mjGEOM_BOX)
    )
    at_pile = world[
        np.linalg.norm(mj_model.geom_pos[world, :2] - cell.PILE_POSITION[:2], axis=1) < 1e-3
    ]
    if len(at_pile) == 0:
        raise ValueError(f"the scene has no pile brick at {cell.PILE_POSITION[:2]}")
    return int(at_pile[np.argmax(mj_model.geom_pos[at_pile, 2])])


def pick_start_data(mj_model: mujoco.MjModel, q_start, wall=None, n_placed: int = 0):
    """MjData at the start of a pick: arm at rest at q_start, fingers open, grasp weld off,
    a new brick on the pile, wall bricks 0..n_placed-1 at `wall = (pos, quat)`."""
    ids = model.scene_ids(mj_model)
    d = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, d, ids.post_pick_key)
    d.qpos[ids.arm_qpos] = q_start
    d.qpos[ids.finger_qpos] = 0.0
    pos, quat = pile_brick_pose()
    d.qpos[ids.brick_held_qpos : ids.brick_held_qpos + 7] = [*pos, *quat]
    d.qvel[:] = 0.0
    d.ctrl[ids.arm_actuators] = q_start
    d.ctrl[ids.gripper_actuator] = cell.GRIPPER_CTRL_OPEN
    d.eq_active[ids.grasp_eq] = 0
    d.mocap_pos[ids.wall_mocap] = world.parked_positions()  # as the env parks them
    if wall is not None and n_placed > 0:
        d.mocap_pos[ids.wall_mocap[:n_placed]] = np.asarray(wall[0])[:n_placed]
        d.mocap_quat[ids.wall_mocap[:n_placed]] = np.asarray(wall[1])[:n_placed]
    mujoco.mj_forward(mj_model, d)
    return d


def pad_forces(mj_model: mujoco.MjModel, d: mujoco.MjData, ids=None) -> np.ndarray:
    """Normal force (2,) of the left and right pad contacts on the held brick, N."""
    ids = ids if ids is not None else model.scene_ids(mj_model)
    out = np.zeros(2)
    wrench = np.zeros(6)
    for i in range(d.ncon):
        con = d.contact[i]
        pair = {int(con.geom1), int(con.geom2)}
        for k, pad in enumerate(ids.pad_geoms):
            if pair == {int(pad), ids.brick_held_geom}:
                mujoco.mj_contactForce(mj_model, d, i, wrench)
                out[k] += abs(wrench[0])
    return out


def simulate_pick(
    trajectory: PickTrajectory,
    mj_model: mujoco.MjModel | None = None,
    wall=None,
    n_placed: int = 0,
    record_geoms: bool = False,
) -> PickRollout:
    """Play `trajectory` in MuJoCo C (grasp weld off: friction holds the brick); `mj_model`
    should come from `pick_model` (default: a fresh one)."""
    mj_model = mj_model if mj_model is not None else pick_model()
    ids = model.scene_ids(mj_model)
    substeps = int(round(trajectory.control_dt / mj_model.opt.timestep))
    if not np.isclose(substeps * mj_model.opt.timestep, trajectory.control_dt):
        raise ValueError(
            f"control_dt {trajectory.control_dt} is not a whole number of physics steps "
            f"({mj_model.opt.timestep} s)"
        )
    d = pick_start_data(mj_model, trajectory.q_start, wall, n_placed)
    adr = ids.brick_held_qpos
    rec: dict[str, list] = {k: [] for k in PickRollout._fields[:-1]}
    for q_cmd, grip in zip(trajectory.q, trajectory.grip, strict=True):
        d.ctrl[ids.arm_actuators] = q_cmd
        d.ctrl[ids.gripper_actuator] = grip
        mujoco.mj_step(mj_model, d, nstep=substeps)
        mujoco.mj_forward(mj_model, d)  # poses and contacts of the state after the step
        rec["q"].append(d.qpos[ids.arm_qpos].copy())
        rec["brick_pos"].append(d.qpos[adr : adr + 3].copy())
        rec["brick_quat"].append(d.qpos[adr + 3 : adr + 7].copy())
        rec["tcp_pos"].append(d.site_xpos[ids.tcp_site].copy())
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[ids.tcp_site])
        rec["tcp_quat"].append(quat)
        rec["pad_force"].append(pad_forces(mj_model, d, ids))
        rec["finger_qpos"].append(d.qpos[ids.finger_qpos].copy())
        if record_geoms:
            rec["geom_xpos"].append(d.geom_xpos.copy())
            rec["geom_xmat"].append(d.geom_xmat.copy())
    out = {k: (np.asarray(v) if v else None) for k, v in rec.items()}
    return PickRollout(**out, data=d)


_POSE_FIELDS = ("brick_pos", "brick_quat", "tcp_pos", "tcp_quat")


def brick_in_tcp(brick_pos, brick_quat, tcp_pos, tcp_quat):
    """The brick's pose in the tcp frame (`grasp.offset_of` in NumPy, float64): (position (3,),
    rotation angle to identity, rad)."""
    offset = offset_of(np.asarray(tcp_pos, float), np.asarray(tcp_quat, float),
                       np.asarray(brick_pos, float), np.asarray(brick_quat, float), np)
    return offset[:3], 2.0 * np.arccos(min(1.0, abs(offset[3])))
