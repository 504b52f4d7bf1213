"""The env's per-episode bookkeeping: what `State.info` holds at an episode's start and after each
step, the names of `State.metrics`, and the keys that brax's AutoResetWrapper shares with the env
(and the bookkeeping's restart where that wrapper restores an episode's start).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from bricklax.sim import reward

# what brax's AutoResetWrapper keeps in State.info and puts back where an episode is done
FIRST_STATE_KEYS = ("first_pipeline_state", "first_obs")
# State.info keys that describe the step just taken, not the episode: a reset keeps them
STEP_INFO_KEYS = ("truncation", "invalid")
METRIC_NAMES = (
    "success", "strict_success", "settled_success", "settled_strict_success", "collision",
    "timeout", "nonfinite", "position_error", "angle_error_deg", "settled_position_error",
    "settled_angle_error_deg", "episode_steps", "brick_index", "release_height",
    "settle_rise", "still_moving",
)  # the keys of State.metrics, the same at reset and after every step


def zero_metrics() -> dict[str, jax.Array]:
    return {n: jnp.zeros((), jnp.float32) for n in METRIC_NAMES}


def start(q0) -> dict[str, jax.Array]:
    """The env's per-episode bookkeeping in `State.info` at an episode's start (arm at q0).

    `env_steps` is the env's own count of control steps (brax's EpisodeWrapper keeps its own in
    `info["steps"]`); `truncation` says that the step ended the episode at the time limit, as
    brax's `info["truncation"]` does (under the EpisodeWrapper, its own limit writes it)."""
    return {
        "env_steps": jnp.zeros((), jnp.int32),
        "q_cmd": jnp.asarray(q0, jnp.float32),
        "settle_left": jnp.zeros((), jnp.int32),
        "succeeded": jnp.zeros((), bool),
        "strict": jnp.zeros((), bool),
        "final_pos_err": jnp.zeros((), jnp.float32),
        "final_ang_err": jnp.zeros((), jnp.float32),
        "release_height": jnp.zeros((), jnp.float32),
        "truncation": jnp.zeros((), jnp.float32),
        "invalid": jnp.zeros((), jnp.float32),
    }


def after_step(info, steps, q_cmd, settle_left, success, err, height, timeout, finite):
    """`start`'s keys after a step of one world: its count `steps`, the arm's command `q_cmd`,
    the settling steps left, and at a success the strict flag, the errors (`err`) and the
    release height (`height` above the mark) of that moment; `timeout` and `finite` describe
    the step (`truncation`, `invalid`). `info` is the episode's bookkeeping before it."""
    return {
        "env_steps": steps,
        "q_cmd": q_cmd,
        "settle_left": settle_left,
        "succeeded": info["succeeded"] | success,
        "strict": jnp.where(success, reward.is_strict_success(err), info["strict"]),
        "final_pos_err": jnp.where(success, err.position, info["final_pos_err"]),
        "final_ang_err": jnp.where(
            success, jnp.rad2deg(jnp.max(err.angles)), info["final_ang_err"]
        ),
        "release_height": jnp.where(success, height, info["release_height"]),
        "truncation": timeout.astype(jnp.float32),
        "invalid": (~finite).astype(jnp.float32),
    }


def under_auto_reset_wrapper(info) -> bool:
    """Whether brax's AutoResetWrapper keeps its first state in this `State.info`."""
    return all(k in info for k in FIRST_STATE_KEYS)


def select(pred, on_true, on_false):
    """`jnp.where(pred, a, b)` leaf by leaf over two pytrees of one structure."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def restart_restored(data, info, start_time: float, timestep: float, arm_qpos):
    """The episode bookkeeping started afresh where the physics is back at its start time.

    brax's AutoResetWrapper ends an episode by putting `info["first_pipeline_state"]` back
    into the state, behind the env's back (its EpisodeWrapper's time limit does this while
    the env's episode goes on); the clock of the restored data reads the start time
    (`start_time`, within half a physics step `timestep`), and the env's own counters,
    settling and success flags then restart with it, the arm's command at its joints
    (`arm_qpos`, their rows of `data.qpos`). Only under that wrapper: elsewhere the
    bookkeeping is reset together with the world."""
    fresh = data.time < start_time + 0.5 * timestep
    begin = start(data.qpos[arm_qpos])
    return {**info, **select(fresh, begin, {k: info[k] for k in begin})}


def step_metrics(info, err, success, settling, collision, timeout, finite, steps, height,
                 at_rest):
    """The episode summaries after a step of one world, valid where the step ends the episode
    (`METRIC_NAMES`): `err` the held brick's placement error, `height` its height above its
    mark, `at_rest` whether it is at rest, the rest the step's flags and `info` the episode's
    bookkeeping before it."""
    # the settled error is the error at the end of settling, or the success-step error when
    # settling is off
    ep_success = jnp.where(settling, info["succeeded"], success)
    metrics = {
        "success": ep_success.astype(jnp.float32),
        "strict_success": (
            ep_success & jnp.where(settling, info["strict"], reward.is_strict_success(err))
        ).astype(jnp.float32),  # strict is a kind of success: never without one
        "settled_success": (ep_success & reward.is_success(err)).astype(jnp.float32),
        "settled_strict_success": (ep_success & reward.is_strict_success(err)).astype(
            jnp.float32
        ),
        "collision": collision.astype(jnp.float32),
        "timeout": timeout.astype(jnp.float32),
        "nonfinite": (~finite).astype(jnp.float32),
        "position_error": jnp.where(settling, info["final_pos_err"], err.position),
        "angle_error_deg": jnp.where(
            settling, info["final_ang_err"], jnp.rad2deg(jnp.max(err.angles))
        ),
        "settled_position_error": err.position,
        "settled_angle_error_deg": jnp.rad2deg(jnp.max(err.angles)),
        "episode_steps": steps.astype(jnp.float32),
        "brick_index": info["brick_index"].astype(jnp.float32),
        # where the brick was let go: its height above its resting height at the success
        "release_height": jnp.where(settling, info["release_height"], height),
        # how far the brick rose between the release and the end of settling (0 without it),
        # and whether it was still moving when the settling ran out of steps
        "settle_rise": jnp.where(settling, height - info["release_height"], 0.0),
        "still_moving": (settling & ~at_rest).astype(jnp.float32),
    }
    assert tuple(metrics) == METRIC_NAMES  # trace-time check: reset and step agree
    return metrics
