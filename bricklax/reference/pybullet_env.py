"""The bricklaying task in PyBullet (the paper's simulator), as a Gymnasium env.

It mirrors `bricklax.sim.env.BrickEnv` one world at a time: the same cell (models/urdf/cell.urdf and
brick.urdf), designs, brick targets, action normalization and rate limit, 0.005 s physics with 8
substeps per control step, 17-d state, camera, reward, success (at rest), collision and time
limit. It exists to check the MJX env against (tests/reference/test_reference.py) and to time
the paper's kind of setup (benchmarks/reference_throughput.py).

The held brick hangs on the tcp link by a JOINT_FIXED constraint with the MJCF `grasp` weld's
relative pose (brick centre at the tcp, brick axes = tcp axes), or, under a grasp offset
(`config.uncertainty.grasp_*`, `bricklax.sim.grasp`), at the episode's offset from it: the
offset `reset_to` is given (the MuJoCo env's draw for the same reset key,
`grasp.episode_draw`), else one drawn from the env's generator. Placed bricks are static bodies
at their targets; unplaced ones wait where the MJX env parks them. Only the held brick collides
(with the floor and the wall bricks), as in scene.xml's contact pairs.

Arm servo, two modes (`ReferenceConfig.servo`):
* "matched" (default): MuJoCo's position actuator reproduced on PyBullet's rigid-body dynamics.
  Each substep takes the actuator force clamp(kp (q_cmd - q) - kv qdot, +-effort), the mass
  matrix from `calculateMassMatrix` plus the held brick's inertia through the tcp Jacobian, the
  joint armature, Coriolis terms from `calculateInverseDynamics` and the brick's weight (the links
  are gravity-compensated, as `gravcomp="1"` does in the MJCF), makes MuJoCo's (Euler) velocity
  update, and has PyBullet's velocity motors (which converge to a target velocity within
  one step) realise it. Needed because the MJX arm lags its command by about 15 ms at speed
  (stiff servos on heavy links), which a tracking controller would not: the brick would be
  centimetres apart. kp, kv, armature and effort are read from models/mjcf/scene.xml.
* "position": plain `POSITION_CONTROL` (the paper's usual PyBullet setup) with gains that track
  within one control step. Faster, but does not reproduce the MJX arm's lag.

Fingers: PyBullet ignores the URDF mimic, so both finger joints are driven to the post-pick
opening by their own position motors.

`scene.build` makes the PyBullet bodies, `servo.matched_substep` is the matched servo; this
module is the env over them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pybullet as pb

from bricklax.reference import scene, servo
from bricklax.reference.config import ReferenceConfig, with_overrides
from bricklax.reference.scene import TIMESTEP, parked_positions
from bricklax.reference.servo import servo_params
from bricklax.sim import cell, contract, designs, grasp, render, reward
from bricklax.sim.rotations import quat_to_rpy

STATE_SIZE = 17
ACTION_SIZE = 6
ENV_ID = "bricklax/BrickLaying-v0"  # gymnasium.make(ENV_ID, **ReferenceConfig fields)
FINGER_OPENING = 0.0135  # m per finger in the post_pick keyframe: pads just touch the brick
CAMERA_NEAR, CAMERA_FAR = 0.05, 5.0  # OpenGL clip planes; depth is clipped to DEPTH_MIN/MAX
_POSITION_GAIN, _VELOCITY_GAIN = 0.3, 1.0  # "position" servo: Bullet motor gains per substep
# the proxy's light (bricklax.sim.render: ambient + Lambert from a fixed direction, no specular, no
# shadow) given to TinyRenderer, whose default light follows the camera and lit the arm's side
# faces about 1.7x brighter than the proxy does
_LIGHT = dict(
    lightDirection=(-render.LIGHT_DIR).tolist(),  # towards the light
    lightAmbientCoeff=render.AMBIENT,
    lightDiffuseCoeff=render.DIFFUSE,
    lightSpecularCoeff=0.0,
    shadow=0,
)


def normalize_joints(q) -> np.ndarray:
    """`contract.normalize_joints` in NumPy (float64)."""
    return contract.normalize_joints(q, xp=np)


def denormalize_joints(a) -> np.ndarray:
    """`contract.denormalize_joints` in NumPy (float64), clipped to [-1, 1] first."""
    return contract.denormalize_joints(a, xp=np)


def state_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (17,) of the state: joints normalized over their ranges [-1, 1]
    (read clamped to the range, see `observe_state`), the target brick's centre within the
    arm's reach (|x|, |y| <= `designs.REACH_MAX`, every course between the floor and the
    top of the last one), its roll, pitch, yaw in [-pi, pi], the normalized design in [-1, 1]."""
    reach, top = designs.REACH_MAX, cell.COURSES * cell.BRICK_SIZE[2]
    low = np.concatenate([-np.ones(6), [-reach, -reach, 0.0], np.full(3, -np.pi), -np.ones(5)])
    high = np.concatenate([np.ones(6), [reach, reach, top], np.full(3, np.pi), np.ones(5)])
    return low.astype(np.float32), high.astype(np.float32)


@jax.jit
def _score(pos, quat, target_pos, target_quat, at_rest):
    """The shared reward and success tests of one brick pose (bricklax.sim.reward), jitted once;
    the +1 only where the pose is in tolerance and the brick at rest (the episode's success)."""
    err = reward.placement_error(pos, quat, target_pos, target_quat)
    return (
        reward.placement_reward(err, reward.is_success(err) & at_rest),
        reward.is_success(err),
        reward.is_strict_success(err),
        err.position,
        jnp.rad2deg(jnp.max(err.angles)),
    )


def _xyzw_to_wxyz(q) -> np.ndarray:
    return np.array([q[3], q[0], q[1], q[2]])


def _wxyz_to_xyzw(q) -> list[float]:
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


class PyBulletBrickEnv(gym.Env):
    """One brick placement per episode in PyBullet (p.DIRECT), the twin of `BrickEnv`.

    `reset(seed, options)` draws a design from `pool` and a brick index k (or takes
    `options["design"]` (a Design or 5-vector), `options["brick_index"]` and
    `options["grasp_offset"]` (see `reset_to`)); `step(action)`
    sends 6 joint targets in [-1, 1]. The episode truncates itself at `config.max_steps`.
    Registered with gymnasium as `ENV_ID` on `import bricklax.reference`: keywords other than
    `pool`, `config` and `render_mode` replace fields of `config` (default `ReferenceConfig()`),
    e.g. `gymnasium.make(ENV_ID, image_height=32, image_width=32, max_steps=50)`; a field it
    does not hold is a ValueError (`reference.reference_config` builds one from an EnvConfig).
    `render_mode` "rgb_array" renders the camera's RGB (H, W, 3) uint8, "depth_array" its
    metric depth (H, W).
    """

    metadata = {"render_modes": ["rgb_array", "depth_array"], "render_fps": 25}

    def __init__(self, pool=None, config: ReferenceConfig | None = None,
                 render_mode: str | None = None, **overrides):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        config = with_overrides(config, overrides)
        if pool is None:
            pool = designs.training_pool(10).designs
        pool = np.asarray([d.params if isinstance(d, designs.Design) else d for d in pool], float)
        if pool.ndim != 2 or pool.shape[1] != 5 or len(pool) == 0:
            raise ValueError(f"the design pool must be a non-empty (P, 5) array, got {pool.shape}")
        for row in pool:
            designs.Design.from_params(row)
        self.pool = pool
        self.config = config
        self.render_mode = render_mode
        self.control_dt = TIMESTEP * config.substeps
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_dt}
        self.max_joint_step = cell.JOINT_MAX_SPEED * self.control_dt
        self.servo = servo_params()
        h, w = config.image_height, config.image_width
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (h, w, 4), np.uint8),
                "state": gym.spaces.Box(*state_bounds(), (STATE_SIZE,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)
        self._client = pb.connect(pb.DIRECT)
        self.scene = scene.build(self._client, config.arm_visual)
        self._view = pb.computeViewMatrix(
            cell.CAMERA_POSITION.tolist(),
            (cell.CAMERA_POSITION - [0.0, 0.0, 1.0]).tolist(),
            [0.0, 1.0, 0.0],  # image up = camera y = world +y (scene.xml camera: identity)
        )
        proj = list(pb.computeProjectionMatrixFOV(
            cell.CAMERA_FOVY_DEG, w / h, CAMERA_NEAR, CAMERA_FAR
        ))
        # TinyRenderer samples pixel corners, MuJoCo's camera rays pass through pixel centres:
        # move the principal point half a pixel so that both sample the same points
        proj[8] += 1.0 / w
        proj[9] += 1.0 / h
        self._proj = proj
        self._episode: dict[str, Any] = {}
        self._held = None  # the grasp offset the constraint holds the brick at (None: none)

    # --- gym API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "design" in options:
            d = options["design"]
            params = d.params if isinstance(d, designs.Design) else np.asarray(d, float)
            designs.Design.from_params(params)
        else:
            params = self.pool[self.np_random.integers(len(self.pool))]
        if "brick_index" in options:
            k = int(options["brick_index"])
            if not 0 <= k < cell.N_WALL_BRICKS:
                raise ValueError(
                    f"brick_index = {k} is outside [0, {cell.N_WALL_BRICKS - 1}]"
                )
        else:
            k = int(self.np_random.integers(self.config.curriculum_max_brick))
        return self.reset_to(params, k, options.get("grasp_offset"))

    def reset_to(self, params, brick_index: int, grasp_offset=None):
        """An episode for an explicit design 5-vector and brick index (validated), the held
        brick at `grasp_offset` from the tcp ((7,): position, quaternion w first, as
        `grasp.draw` gives it); None: drawn from the env's generator under a grasp offset
        (`config.uncertainty.grasp`), else none (the brick at the tcp)."""
        offset = self._offset_of(grasp_offset)
        params = np.asarray(params, np.float64)
        designs.Design.from_params(params)
        k = int(brick_index)
        if not 0 <= k < cell.N_WALL_BRICKS:
            raise ValueError(f"brick_index = {k} is outside [0, {cell.N_WALL_BRICKS - 1}]")
        c = self._client
        pos, quat = designs.brick_targets(params)
        parked = parked_positions()
        for i, b in enumerate(self.scene.wall):
            where = pos[i] if i < k else parked[i]
            pb.resetBasePositionAndOrientation(b, where.tolist(), _wxyz_to_xyzw(quat[i]),
                                               physicsClientId=c)
        for j, q in zip(self.scene.arm_joints, cell.Q_POST_PICK, strict=True):
            pb.resetJointState(self.scene.robot, j, q, 0.0, physicsClientId=c)
        for j in self.scene.finger_joints:
            pb.resetJointState(self.scene.robot, j, FINGER_OPENING, 0.0, physicsClientId=c)
        if not scene.same_offset(offset, self._held):
            self.scene, self._held = scene.hold_at(c, self.scene, offset), offset
        tcp = pb.getLinkState(self.scene.robot, self.scene.tcp_link, computeForwardKinematics=True,
                              physicsClientId=c)
        held = (tcp[4], tcp[5]) if offset is None else pb.multiplyTransforms(
            tcp[4], tcp[5], *scene.offset_pose(offset))
        pb.resetBasePositionAndOrientation(self.scene.brick, *held, physicsClientId=c)
        pb.resetBaseVelocity(self.scene.brick, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        pb.setJointMotorControlArray(
            self.scene.robot, self.scene.finger_joints, pb.POSITION_CONTROL,
            targetPositions=[FINGER_OPENING] * 2, forces=[cell.GRIPPER_FORCE] * 2,
            physicsClientId=c,
        )
        target_quat = np.asarray(quat[k])
        self._episode = {
            "design": params,
            "brick_index": k,
            "target_pos": np.asarray(pos[k]),
            "target_quat": target_quat,
            "target_rpy": np.asarray(quat_to_rpy(target_quat), np.float64),
            "steps": 0,
            "q_cmd": cell.Q_POST_PICK.copy(),
            "grasp_offset": np.asarray(grasp.IDENTITY if offset is None else offset, np.float64),
        }
        q, _ = self.arm_state()
        err = self._score()
        info = self._info(err, at_rest=True, collision=False, success=False)
        return self._observe(q), info

    def step(self, action):
        action = np.asarray(action, np.float64)
        if action.shape != (ACTION_SIZE,):
            raise ValueError(f"action must have shape ({ACTION_SIZE},), got {action.shape}")
        if not self._episode:
            raise RuntimeError("call reset() before step()")
        cfg, ep = self.config, self._episode
        q, _ = self.arm_state()
        q_goal = denormalize_joints(action)
        q_cmd = q + np.clip(q_goal - q, -self.max_joint_step, self.max_joint_step)
        ep["q_cmd"] = q_cmd
        if cfg.servo == "position":
            pb.setJointMotorControlArray(
                self.scene.robot, self.scene.arm_joints, pb.POSITION_CONTROL, targetPositions=q_cmd,
                forces=self.servo.effort * 10, positionGains=[_POSITION_GAIN] * ACTION_SIZE,
                velocityGains=[_VELOCITY_GAIN] * ACTION_SIZE, physicsClientId=self._client,
            )
        for _ in range(cfg.substeps):
            if cfg.servo == "matched":
                servo.matched_substep(self._client, self.scene, self.servo, q_cmd)
            pb.stepSimulation(physicsClientId=self._client)
        ep["steps"] += 1

        q, _ = self.arm_state()
        at_rest = self._at_rest()
        err = self._score(at_rest)
        success = bool(err["pose_success"]) and at_rest
        collision = self._collision() and not success
        terminated = success or collision
        truncated = ep["steps"] >= cfg.max_steps and not terminated
        info = self._info(err, at_rest, collision, success)
        return self._observe(q), float(err["reward"]), terminated, truncated, info

    def render(self):
        """The camera's view in `render_mode`: RGB (H, W, 3) uint8 or metric depth (H, W)
        float32; None without a render mode."""
        if self.render_mode is None:
            return None
        rgb, depth = self.render_rgbd()
        if self.render_mode == "depth_array":
            return depth
        return np.round(rgb * 255.0).astype(np.uint8)

    def close(self):
        dynamics = None if self.scene is None else self.scene.dynamics_client
        for client in (self._client, dynamics):
            if client is not None and pb.isConnected(client):
                pb.disconnect(client)
        self._client, self.scene = None, None

    # --- pieces ---------------------------------------------------------------------------
    def _offset_of(self, grasp_offset):
        """The episode's grasp offset (float64 (7,), unit quaternion) or None (none)."""
        if grasp_offset is None:
            if not self.config.uncertainty.grasp:
                return None
            key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
            grasp_offset = grasp.draw(key, self.config.uncertainty)
        return scene.checked_offset(grasp_offset)

    def held_offset(self) -> np.ndarray:
        """The held brick's pose in the tcp link's frame now, (7,) as `grasp.draw` gives it:
        position, quaternion w first (read off the simulation, not the draw)."""
        tcp = pb.getLinkState(self.scene.robot, self.scene.tcp_link,
                              computeForwardKinematics=True, physicsClientId=self._client)
        brick = pb.getBasePositionAndOrientation(self.scene.brick, physicsClientId=self._client)
        pos, orn = pb.multiplyTransforms(*pb.invertTransform(tcp[4], tcp[5]), *brick)
        return np.concatenate([pos, _xyzw_to_wxyz(orn)])

    def arm_state(self):
        """The arm's joint angles (6,) and velocities (6,), rad and rad/s."""
        states = pb.getJointStates(self.scene.robot, self.scene.arm_joints,
                                   physicsClientId=self._client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def brick_pose(self):
        """Held brick centre (3,) and quaternion (4,), MuJoCo order (w, x, y, z)."""
        pos, quat = pb.getBasePositionAndOrientation(self.scene.brick, physicsClientId=self._client)
        return np.array(pos), _xyzw_to_wxyz(quat)

    def link_pose(self, name: str):
        """World pose of the `tool0` or `tcp` link: position (3,), rotation matrix (3, 3)."""
        link = {"tool0": self.scene.tool0_link, "tcp": self.scene.tcp_link}[name]
        state = pb.getLinkState(self.scene.robot, link, computeForwardKinematics=True,
                                physicsClientId=self._client)
        return np.array(state[4]), np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)

    def set_joints(self, q):
        """Put the arm at joint angles q (6,) without simulating (kinematics checks)."""
        for j, qj in zip(self.scene.arm_joints, q, strict=True):
            pb.resetJointState(self.scene.robot, j, float(qj), 0.0, physicsClientId=self._client)

    def _score(self, at_rest: bool = False) -> dict[str, float]:
        pos, quat = self.brick_pose()
        ep = self._episode
        r, ok, strict, pos_err, ang_err = _score(
            pos.astype(np.float32), quat.astype(np.float32),
            ep["target_pos"].astype(np.float32), ep["target_quat"].astype(np.float32),
            np.bool_(at_rest),
        )
        return {"reward": float(r), "pose_success": bool(ok), "strict": bool(strict),
                "position_error": float(pos_err), "angle_error_deg": float(ang_err),
                "brick_pos": pos, "brick_quat": quat}

    def _at_rest(self) -> bool:
        lin, ang = pb.getBaseVelocity(self.scene.brick, physicsClientId=self._client)
        return bool(np.linalg.norm(lin) < self.config.rest_speed
                    and np.linalg.norm(ang) < self.config.rest_rate)

    def _collision(self) -> bool:
        contacts = pb.getContactPoints(bodyA=self.scene.brick, physicsClientId=self._client)
        depth = self.config.collision_depth
        return any(cp[2] in self.scene.obstacles and -cp[8] > depth for cp in contacts)

    def _info(self, err, at_rest, collision, success) -> dict[str, Any]:
        """What a step or reset reports; every array a copy, so that no two calls share one
        (users keep what they are given)."""
        ep = self._episode
        return {
            "success": success,
            "strict_success": success and err["strict"],
            "collision": collision,
            "at_rest": at_rest,
            "position_error": err["position_error"],
            "angle_error_deg": err["angle_error_deg"],
            "brick_pos": err["brick_pos"],
            "brick_quat": err["brick_quat"],
            "steps": ep["steps"],
            "brick_index": ep["brick_index"],
            "design": ep["design"].copy(),
            "target_pos": ep["target_pos"].copy(),
            "target_quat": ep["target_quat"].copy(),
            "q_cmd": ep["q_cmd"].copy(),
            "grasp_offset": ep["grasp_offset"].copy(),  # the episode's (identity: none)
        }

    def observe_state(self, q) -> np.ndarray:
        """The paper's 17-d state: joints, target position + rpy, design (normalized).

        The joints read clamped to their ranges: PyBullet's joint limits are soft, and the
        servo pushes a joint a few percent of its range past one."""
        ep = self._episode
        return np.concatenate(
            [np.clip(normalize_joints(q), -1.0, 1.0), ep["target_pos"], ep["target_rpy"],
             designs.normalize_params(ep["design"])]
        ).astype(np.float32)

    def _observe(self, q) -> dict[str, np.ndarray]:
        cfg = self.config
        if cfg.render_camera:
            rgb, depth = self.render_rgbd()
            image = to_uint8_image(rgb, depth)
        else:
            image = np.zeros((cfg.image_height, cfg.image_width, 4), np.uint8)
        return {"image": image, "state": self.observe_state(q)}

    def robot_mask(self):
        """(H, W) bool: pixels where the camera sees the arm or gripper (their meshes here,
        their collision capsules and boxes in the MJX proxy, so depth differs there)."""
        h, w = self.config.image_height, self.config.image_width
        seg = pb.getCameraImage(
            w, h, self._view, self._proj, renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self._client,
        )[4]
        return (np.asarray(seg).reshape(h, w) & ((1 << 24) - 1)) == self.scene.robot

    def render_rgbd(self):
        """RGB (H, W, 3) in [0, 1] and metric z-depth (H, W), clipped as the MJX env does."""
        h, w = self.config.image_height, self.config.image_width
        _, _, rgba, buf, _ = pb.getCameraImage(
            w, h, self._view, self._proj, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self._client, **_LIGHT,
        )
        rgb = np.asarray(rgba, np.float32).reshape(h, w, 4)[..., :3] / 255.0
        buf = np.asarray(buf, np.float64).reshape(h, w)
        near, far = CAMERA_NEAR, CAMERA_FAR
        depth = far * near / (far - (far - near) * buf)  # OpenGL depth buffer -> z-depth
        return rgb, np.clip(depth, cell.DEPTH_MIN, cell.DEPTH_MAX).astype(np.float32)


def to_uint8_image(rgb, depth) -> np.ndarray:
    """NumPy twin of `bricklax.sim.render.to_uint8_image` (no JAX dispatch in the hot loop)."""
    depth01 = (depth - cell.DEPTH_MIN) / (cell.DEPTH_MAX - cell.DEPTH_MIN)
    img = np.concatenate([rgb, depth01[..., None]], axis=-1)
    return np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)


class Replay(NamedTuple):
    """Per control step of a replayed action sequence, up to the step that ended the episode."""

    brick_pos: np.ndarray  # (T, 3)
    brick_quat: np.ndarray  # (T, 4) w, x, y, z
    joints: np.ndarray  # (T, 6)
    rewards: np.ndarray  # (T,)
    success: np.ndarray  # (T,) bool, at-rest success
    collision: np.ndarray  # (T,) bool
    terminated: bool
    truncated: bool


def replay_actions(env: PyBulletBrickEnv, actions, design, brick_index: int,
                   grasp_offset=None) -> Replay:
    """Reset to (design, brick_index, grasp_offset) and step `actions` (T, 6) until the
    episode ends."""
    actions = np.asarray(actions, np.float64)
    if actions.ndim != 2 or actions.shape[1] != ACTION_SIZE:
        raise ValueError(f"actions must have shape (T, {ACTION_SIZE}), got {actions.shape}")
    params = design.params if isinstance(design, designs.Design) else design
    env.reset_to(params, brick_index, grasp_offset)
    rows = []
    terminated = truncated = False
    for a in actions:
        _, r, terminated, truncated, info = env.step(a)
        q, _ = env.arm_state()
        rows.append((info["brick_pos"], info["brick_quat"], q, r, info["success"],
                     info["collision"]))
        if terminated or truncated:
            break
    pos, quat, q, r, ok, hit = (np.array(c) for c in zip(*rows, strict=True))
    return Replay(pos, quat, q, r, ok.astype(bool), hit.astype(bool), terminated, truncated)
