"""The reset data of a world: the post-pick data with the wall bricks moved to their poses, and
where the unplaced wall bricks wait. Built once per model (`Start`), then pure functions of the
compiled model and its ids, so that a reset costs a few scatters instead of an `mjx.forward`
(which the auto-reset would pay in every world at every step). `episode_world` builds one
episode's world (its data and `State.info`) from a design and a brick index."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from bricklax.sim import as_built, cell, designs, episode, grasp, model
from bricklax.sim.rotations import quat_to_matrix


@dataclasses.dataclass(frozen=True, eq=False)
class Start:
    """What every world's reset starts from (`start`): the post-pick data with the wall bricks
    parked, and the constants a reset reads besides."""

    data: mjx.Data  # the post-pick keyframe, forward kinematics run
    time: float  # its physics clock: every episode's starts here
    parked: jax.Array  # (N, 3) float32: where unplaced wall bricks wait
    wall_geom_rot: np.ndarray  # (N, 3, 3) float32: each wall brick geom's fixed rotation
    mark_geom_rot: np.ndarray  # (M, 3, 3) float32: each setting-out mark's
    # the tcp's pose in `data`: a grasp offset puts the brick relative to it
    tcp_pos: jax.Array  # (3,) float32
    tcp_quat: jax.Array  # (4,) float32
    hold_grip: float  # the keyframe's gripper command (0: a rigid grasp has no gripper)


def start(mj_model: mujoco.MjModel, ids) -> Start:
    """The `Start` of `mj_model` (its `model.SceneIds` `ids`), its data on this process's first
    device (MJX's default is process 0's in a multi-process run)."""
    key = mj_model.key(model.POST_PICK_KEY)
    data0 = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, data0, key.id)
    data0.mocap_pos[ids.wall_mocap] = parked_positions()
    mujoco.mj_forward(mj_model, data0)
    return Start(
        data=mjx.put_data(mj_model, data0, device=jax.local_devices()[0], impl="jax"),
        time=float(data0.time),
        parked=jnp.asarray(parked_positions(), jnp.float32),
        wall_geom_rot=geom_rotations(mj_model, ids.wall_geoms),
        mark_geom_rot=geom_rotations(mj_model, ids.mark_geoms),
        tcp_pos=jnp.asarray(data0.site_xpos[ids.tcp_site], jnp.float32),
        tcp_quat=jnp.asarray(_mat_quat(data0.site_xmat[ids.tcp_site].reshape(3, 3)),
                             jnp.float32),
        hold_grip=0.0 if ids.rigid_grasp else float(key.ctrl[ids.gripper_actuator]),
    )


def geom_rotations(mj_model: mujoco.MjModel, geoms) -> np.ndarray:
    """(len(geoms), 3, 3) float32: the geoms' fixed rotations in their bodies (MuJoCo's)."""
    return np.stack([_quat_mat(mj_model.geom_quat[g]) for g in geoms]).astype(np.float32)


def _quat_mat(quat) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)


def _mat_quat(mat) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, float).reshape(9))
    return quat


def place_wall(mj_model, ids, start: Start, placed, wall_pos, wall_quat, parked_quat,
               marks=None):
    """`start.data` (the post-pick data) with the wall bricks moved: those `placed` ((N,) bool)
    to `wall_pos` (N, 3), `wall_quat` (N, 4), the others parked (turned as `parked_quat`), and
    the setting-out marks to `marks` = (pos, quat) where given (the wall as built). The wall
    and mark bodies are mocap roots, so their body and geom frames are the mocap poses
    (composed with the geoms' fixed offsets) and nothing else in the forward kinematics
    changes; contacts and constraint rows are recomputed by the next `mjx.step` (tests check
    that this equals an `mjx.forward`)."""
    mocap_pos = start.data.mocap_pos.at[ids.wall_mocap].set(
        jnp.where(placed[:, None], wall_pos, start.parked)
    )
    mocap_quat = start.data.mocap_quat.at[ids.wall_mocap].set(
        jnp.where(placed[:, None], wall_quat, parked_quat)
    )
    if marks is not None:
        mocap_pos = mocap_pos.at[ids.mark_mocap].set(marks[0])
        mocap_quat = mocap_quat.at[ids.mark_mocap].set(marks[1])
    d = start.data.replace(mocap_pos=mocap_pos, mocap_quat=mocap_quat)
    d = move_mocap(mj_model, d, ids.wall_bodies, ids.wall_mocap, ids.wall_geoms,
                   start.wall_geom_rot)
    if marks is not None:
        d = move_mocap(mj_model, d, ids.mark_bodies, ids.mark_mocap, ids.mark_geoms,
                       start.mark_geom_rot)
    return d


def move_mocap(mj_model, data, bodies, rows, geoms, geom_rot):
    """`data` with the frames of the mocap root `bodies` (and their one geom each, `geom_rot`
    its fixed rotation) set from their rows of `data.mocap_pos` / `mocap_quat`."""
    pos, quat = data.mocap_pos[rows], data.mocap_quat[rows]
    rot = quat_to_matrix(quat)
    return data.replace(
        xpos=data.xpos.at[bodies].set(pos),
        xquat=data.xquat.at[bodies].set(quat),
        xmat=data.xmat.at[bodies].set(rot),
        geom_xpos=data.geom_xpos.at[geoms].set(
            pos + jnp.einsum("bij,bj->bi", rot, jnp.asarray(mj_model.geom_pos[geoms]))
        ),
        geom_xmat=data.geom_xmat.at[geoms].set(rot @ jnp.asarray(geom_rot)),
    )


def parked_positions() -> np.ndarray:
    """Where unplaced wall bricks wait (N_WALL_BRICKS, 3): `cell.WALL_PARK`, below the floor,
    spread out, never seen or touched (a copy)."""
    return cell.WALL_PARK.copy()


def episode_world(mj_model, ids, start: Start, config, sensor, rng, params, brick_index,
                  wall=None, setout=None):
    """One episode's world for the design 5-vector `params` and its brick `brick_index`: the
    data (bricks 0..k-1 standing, the arm at the post-pick pose holding brick k) and the
    episode's `State.info`, both drawn from `rng` where `config.uncertainty` asks for it.

    `sensor` is the env's `sensor.ImageSensor` (its camera jitter is drawn here); `wall` and
    `setout` are `BrickEnv.reset_to`'s. With the wall as built the target is where the brick
    must go on that wall, and `info` keeps the design's own (`plan_pos`, `plan_quat`: what the
    17-d state shows) and the set-out error; with a grasp offset the brick is moved in the
    jaws to it (`info["grasp"]`)."""
    pos, quat = designs.brick_targets_jax(params)
    pos, quat = pos.astype(jnp.float32), quat.astype(jnp.float32)
    wall_info, marks = {}, None
    if config.uncertainty.wall:
        (wall_pos, wall_quat, target_pos, target_quat, marks,
         setout) = as_built.episode_wall(rng, config.uncertainty, params, pos, quat,
                                         brick_index, wall, setout)
        wall_info = {"plan_pos": pos[brick_index], "plan_quat": quat[brick_index],
                     "setout": setout}
    else:
        wall_pos, wall_quat = (pos, quat) if wall is None else wall
        target_pos, target_quat = pos[brick_index], quat[brick_index]
    # the bricks 0..k-1 stand, the rest are parked; the setting-out marks on the slab
    # where the wall is set out (as built)
    placed = jnp.arange(cell.N_WALL_BRICKS) < brick_index
    data = place_wall(mj_model, ids, start, placed, wall_pos, wall_quat, quat, marks)
    q0 = data.qpos[ids.arm_qpos]
    info = {
        "rng": rng,
        "design": params,
        "brick_index": brick_index.astype(jnp.int32),
        "target_pos": target_pos,
        "target_quat": target_quat,
        **wall_info,
        **episode.start(q0),
        **sensor.draw_jitter(jax.random.fold_in(rng, 2)),
    }
    if config.uncertainty.grasp:
        info["grasp"] = grasp.episode_draw(rng, config.uncertainty)
        data = grasp.hold_at(mj_model, ids, data, start.tcp_pos, start.tcp_quat, info["grasp"])
    return data, info
