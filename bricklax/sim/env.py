"""The batched bricklaying environment: one brick placement per episode, over MJX.

A world is one wall design and one target brick k of it. At reset the bricks 0..k-1 of that
design stand at their targets (mocap bodies: they differ per world, so they live in Data), and
the arm is in the post-pick configuration holding brick k (the scripted pick's end state,
`scripted_pick` gives the motion itself). Each step the policy sends 6 joint-angle targets in
[-1, 1] (normalized over the joint ranges); the command is limited to the rated joint speeds
and tracked by the position actuators for `substeps` physics steps.

An episode ends on
- success: the held brick at rest (below `rest_speed` and `rest_rate`) within the tolerance of
  `EnvConfig.success`, "paper" (0.15 m, 7 deg about every axis) or "strict" (10 mm, 2 deg: a
  brick at rest farther away, above its mark say, goes on until placed or timed out). The
  policy has no release action: bringing the brick to a stop is how it says "here", and the
  errors and the strict success are read at that moment; with `settle_steps > 0` the weld is
  then released, the gripper opens and the brick settles for up to that many control steps
  (its settled error is recorded; training configs skip this, `settle_steps = 0`),
- collision: a contact of the held brick with a placed brick or the floor deeper than
  `collision_depth` (resting on the course below at the target is contact, not collision),
- the time limit `max_steps` (a truncation),
- non-finite physics: counted in `metrics["nonfinite"]`, flagged in `info["invalid"]` so that
  learners drop the transition, and the world is reset.
Finished worlds are reset inside `step` with a new design and brick from the pool: the returned
state holds the new episode's first observation while `reward`/`done` and the metrics describe
the step that ended (brax's convention). With `EnvConfig(auto_reset=False)` (evaluation) it is
the terminal one; stepping a finished world further is the caller's business (the evaluator
masks it).

Everything is a pure function of a `State` pytree (brax's), vmapped over worlds by the caller
(`bricklax.sim.batch`: `reset_batch`, `step_batch`). The image is the env's `ImageSensor`'s
(`bricklax.sim.sensor`: the cameras, their scenes, the static layer and the noise). brax's
training wrappers run the env as it is (registered as "bricklax", built by `make_env`):
docs/environment.md ("brax's training wrappers") tells how their keys, auto-resets and
truncation meet the env's own.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax import envs as brax_envs
from brax.envs.base import Env, State

from bricklax.sim import cell, contract, designs, episode, grasp, held_brick, model, reward, world
from bricklax.sim import engine as engine_lib
from bricklax.sim import sensor as sensor_lib
from bricklax.sim.env_config import INTEGRATORS, SUCCESS_RULES, EnvConfig
from bricklax.sim.episode import FIRST_STATE_KEYS, STEP_INFO_KEYS
from bricklax.sim.rotations import quat_to_rpy

BRAX_NAME = "bricklax"  # brax.envs.get_environment(BRAX_NAME, ...) builds `make_env(...)`


class BrickEnv(Env):
    """brax `Env` over MJX: `reset(rng)` draws a design from the pool, `step` places brick k."""

    def __init__(
        self, pool, config: EnvConfig | None = None, mj_model: mujoco.MjModel | None = None
    ):
        pool = np.asarray([d.params if isinstance(d, designs.Design) else d for d in pool], float)
        if pool.ndim != 2 or pool.shape[1] != 5 or len(pool) == 0:
            raise ValueError(f"the design pool must be a non-empty (P, 5) array, got {pool.shape}")
        for row in pool:  # validates every design once, at the edge
            designs.Design.from_params(row)
        config = EnvConfig() if config is None else config
        self.config = config
        self.engine_name = engine_lib.resolve(config.engine)
        if mj_model is None:
            mj_model = model.load_model(
                wall_pairs=config.physics.wall_pairs,
                held_pairs=config.physics.held_pairs,
                fuse_static=config.fuse_static,
                rigid_grasp=config.physics.rigid_grasp,
                contact_sensors=self.engine_name == "native",
            )
        self.mj_model = model.with_options(mj_model, INTEGRATORS[config.integrator],
                                           config.physics_dt, config.solver_iterations)
        self.ids = model.scene_ids(self.mj_model)
        self.mjx_model = model.load_mjx_model(self.mj_model)
        self.pool = jnp.asarray(pool, jnp.float32)
        self.sensor = sensor_lib.ImageSensor(config, self.mj_model, self.ids)  # the cameras
        self.control_dt = float(self.mj_model.opt.timestep) * config.substeps
        self.max_joint_step = jnp.asarray(cell.JOINT_MAX_SPEED * self.control_dt, jnp.float32)
        self._start = world.start(self.mj_model, self.ids)  # what every reset builds on
        self.engine = engine_lib.make(self.engine_name, self.mj_model, self.mjx_model, self.ids,
                                      config.substeps, config.native_threads,
                                      int(engine_lib.contacts(self._start.data).dist.shape[0]))
        # the weld's equality data, which a grasp offset moves
        self._eq_data = jnp.asarray(self.mj_model.eq_data, jnp.float32)

    # --- brax Env interface -------------------------------------------------------------
    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        return {"image": self.config.image_shape, "state": (contract.STATE_DIM,)}

    @property
    def action_size(self) -> int:
        return contract.ACTION_DIM

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        """A world from the pool: random design and brick index, arm at the post-pick pose."""
        return self._first_state(*self._reset_world(rng))

    def reset_to(self, rng: jax.Array, params, brick_index, wall=None, setout=None) -> State:
        """A world for an explicit design 5-vector and brick index (evaluation, demos).

        `wall = (pos (18, 3), quat (18, 4))` puts the placed bricks 0..k-1 at those poses (a
        whole wall built brick by brick, each where it actually settled) instead of at their
        targets (or, with the wall as built, instead of the laid wall drawn from `rng`); rows
        k.. are ignored. `setout` (3,): the wall's set-out error (dx, dy m, dyaw rad) with the
        wall as built, instead of one drawn from `rng` (a whole wall keeps one)."""
        if not isinstance(params, jax.core.Tracer):  # concrete input: validate at the edge
            designs.Design.from_params(np.asarray(params, float))
        n = cell.N_WALL_BRICKS
        if not isinstance(brick_index, jax.core.Tracer) and not 0 <= int(brick_index) < n:
            raise ValueError(f"brick_index = {int(brick_index)} is outside [0, {n - 1}]")
        if wall is not None:
            wall = (jnp.asarray(wall[0], jnp.float32), jnp.asarray(wall[1], jnp.float32))
            if wall[0].shape[-2:] != (n, 3) or wall[1].shape[-2:] != (n, 4):
                raise ValueError(f"wall poses must be ({n}, 3) positions and ({n}, 4) "
                                 f"quaternions, got {wall[0].shape}, {wall[1].shape}")
        if setout is not None:
            setout = jnp.asarray(setout, jnp.float32)
        return self._first_state(*self._world(
            rng, jnp.asarray(params, jnp.float32), jnp.asarray(brick_index), wall, setout))

    def step(self, state: State, action: jax.Array) -> State:
        """One control step of one world (brax's interface; `step_batch` is the batched one and
        gives the same result, drawing the static layer of reset worlds only). Under brax's
        AutoResetWrapper a world the env resets is also the wrapper's new first state."""
        state, restarted = self.advance(state, action)
        info = state.info
        if self.sensor.uses_static_layer and self.config.auto_reset:  # else no world restarts
            layer = self.sensor.static_layer(state.pipeline_state, info)
            info = {**info, "static_layer": episode.select(restarted, layer, info["static_layer"])}
        obs = self.observe(state.pipeline_state, info)
        if self.config.auto_reset and episode.under_auto_reset_wrapper(info):
            # the wrapper puts its first state back where done: make that the new world
            first = dict(zip(FIRST_STATE_KEYS, (state.pipeline_state, obs), strict=True))
            info = {**info, **episode.select(restarted, first, {k: info[k] for k in first})}
        return state.replace(obs=obs, info=info)

    def advance(self, state: State, action: jax.Array) -> tuple[State, jax.Array]:
        """The step without its observation: physics, reward, metrics and the auto-reset.

        Returns (state with `obs` still the previous one, restarted): `restarted` says that the
        world was reset in this step, so its `info["static_layer"]` is stale (the caller draws
        it again: `step` always, `step_batch` for the reset worlds only)."""
        if action.shape[-1:] != (contract.ACTION_DIM,):
            raise ValueError(f"action must have shape ({contract.ACTION_DIM},), got {action.shape}")
        cfg, ids, info = self.config, self.ids, state.info
        data = state.pipeline_state
        if episode.under_auto_reset_wrapper(info):  # decided at trace time
            info = episode.restart_restored(data, info, self._start.time,
                                            float(self.mj_model.opt.timestep), ids.arm_qpos)
        settling = info["settle_left"] > 0
        # the arm's targets, the gripper and the grasp weld (`holding`: whether it still holds)
        data, q_cmd, holding = held_brick.command(ids, data, action, self.max_joint_step,
                                                  settling, info["q_cmd"], self._start.hold_grip)
        if cfg.uncertainty.grasp:  # the weld holds the brick at this episode's offset
            data = self.engine.step(
                data, grasp.weld_eq_data(self._eq_data, ids.grasp_eq, info["grasp"]))
        else:
            data = self.engine.step(data)

        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        pos, quat = self.held_brick_pose(data)
        err = reward.placement_error(pos, quat, info["target_pos"], info["target_quat"])
        height = pos[2] - info["target_pos"][2]  # above its mark
        at_rest = held_brick.at_rest(self.mj_model, ids, cfg, data)
        success = reward.is_success(err, *SUCCESS_RULES[cfg.success]) & at_rest & ~settling & finite
        collision = (held_brick.collides(self.mj_model, ids, cfg, data) & ~settling & ~success
                     & finite)
        steps = info["env_steps"] + 1
        timeout = (steps >= cfg.max_steps) & ~settling & ~success & ~collision & finite
        r = jnp.where(settling | ~finite, 0.0, reward.step_reward(err, success, cfg.reward))

        settle_left = jnp.where(
            success, cfg.settle_steps, jnp.maximum(info["settle_left"] - 1, 0)
        ).astype(jnp.int32)
        # settling ends once the let-go brick is at rest, or at the bound (`settle_steps`)
        settle_done = settling & ((settle_left == 0) | (~holding & at_rest))
        if cfg.reward == "placement":  # and the settled outcome: +1 where it is still strict
            r = r + jnp.where(settle_done & finite,
                              reward.SUCCESS_BONUS * reward.is_strict_success(err), 0.0)
        placed = success & (cfg.settle_steps == 0)
        done = placed | settle_done | collision | timeout | ~finite

        metrics = episode.step_metrics(info, err, success, settling, collision, timeout, finite,
                                       steps, height, at_rest)
        metrics = {**state.metrics, **metrics}  # a wrapper's own metrics ride along
        info = {**info, **episode.after_step(info, steps, q_cmd, settle_left, success, err, height,
                                             timeout, finite)}
        if cfg.uncertainty.grasp:  # the offset in the jaws at the success, as the errors
            info["grasp"] = jnp.where(success, grasp.in_jaws(ids, data), info["grasp"])

        # auto-reset: a new world where done; physics selected first so that one render serves
        restarted = jnp.zeros((), bool)
        if cfg.auto_reset:
            rng, key = jax.random.split(info["rng"])
            info["rng"] = rng
            data_new, info_new = self._reset_world(key)
            data = episode.select(done, data_new, data)
            # the env's own keys only: the static layer (redrawn by the caller) and whatever a
            # wrapper keeps in info are carried through as they are
            # truncation and invalid describe the step that ended, as reward and done do
            # (brax's learners bootstrap through truncation, drop invalid transitions): kept
            fresh = {k: v for k, v in info_new.items() if k not in STEP_INFO_KEYS}
            info = {**info, **episode.select(done, fresh, {k: info[k] for k in fresh})}
            restarted = done
        state = State(data, state.obs, r.astype(jnp.float32), done.astype(jnp.float32), metrics,
                      info)
        return state, restarted

    # --- observation and the held brick -------------------------------------------------
    def observe(self, data, info) -> dict[str, jax.Array]:
        """The observation of one world: the sensor's image and the 17-d state."""
        state = self.observe_state(data, info)
        return {"image": self.sensor.image(data, info), "state": state}

    def observe_state(self, data, info):
        """The paper's 17-d state: joints, target position + rpy, design (normalized)."""
        q = contract.normalize_joints(data.qpos[self.ids.arm_qpos])
        # the design's target as drawn: with the wall as built, the true one is the cameras' to see
        plan_pos = info.get("plan_pos", info["target_pos"])
        rpy = quat_to_rpy(info.get("plan_quat", info["target_quat"]))
        return jnp.concatenate(
            [q, plan_pos, rpy, designs.normalize_params(info["design"])]
        ).astype(jnp.float32)

    def held_brick_pose(self, data):
        """Position and quaternion of the held brick after a step (`held_brick.pose`)."""
        return held_brick.pose(self.mj_model, self.ids, data)

    def held_brick_velocity(self, data):
        """Linear and angular velocity of the held brick after a step (`held_brick.velocity`)."""
        return held_brick.velocity(self.mj_model, self.ids, data)

    # --- the world's reset --------------------------------------------------------------
    def _first_state(self, data, info) -> State:
        """An episode's first state: its static layer drawn, observed, nothing scored yet."""
        info = self.sensor.with_static_layer(data, info)
        zero = jnp.zeros((), jnp.float32)
        return State(data, self.observe(data, info), zero, zero, episode.zero_metrics(), info)

    def _reset_world(self, rng):
        k_design, k_brick, k_world = jax.random.split(rng, 3)
        params = self.pool[jax.random.randint(k_design, (), 0, self.pool.shape[0])]
        brick = jax.random.randint(k_brick, (), 0, self.config.curriculum_max_brick)
        return self._world(k_world, params, brick)

    def _world(self, rng, params, brick_index, wall=None, setout=None):
        """One episode's data and info for a design and brick index (`world.episode_world`)."""
        return world.episode_world(self.mj_model, self.ids, self._start, self.config,
                                   self.sensor, rng, params, brick_index, wall, setout)


def make_env(pool=None, config: EnvConfig | None = None, mj_model: mujoco.MjModel | None = None,
             **overrides) -> BrickEnv:
    """A `BrickEnv` by keywords, as `brax.envs.get_environment("bricklax", ...)` builds it.

    `pool` defaults to the training designs (`designs.training_pool()`, what DAgger and SAC
    train on); `overrides` replace fields of `config` (default `EnvConfig()`), e.g.
    `make_env(image_height=32, image_width=32, max_steps=50)`."""
    if pool is None:
        pool = designs.training_pool().designs
    config = dataclasses.replace(config if config is not None else EnvConfig(), **overrides)
    return BrickEnv(pool, config, mj_model)


brax_envs.register_environment(BRAX_NAME, make_env)
