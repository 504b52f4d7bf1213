"""The PyBullet backend: the PyBullet reference (`bricklax.reference`), one episode at a time on
the CPU. The reference does not release and settle the brick, so `settled_success_rate` is None
there. The expert there is the batched JAX expert on one mirrored state: it reads only the arm
joints and the held brick's pose (its IK runs on the arm chain), which are copied from PyBullet
into an MJX Data of the scene; mink (`expert.reference.MinkExpert`) agrees with it on 498 of 500
cases and costs 12 ms a state instead of about 1.

Under a grasp offset (`cfg.env.uncertainty.grasp_*`) each episode's brick hangs at the offset
the MJX runner's env draws for the same episode (`episode_offsets`: the same reset key,
`cases.episode_keys`), and the expert is privileged as in the MJX env: it reads the brick's
true pose off the tcp (PyBullet's brick pose, the mirrored arm's tcp). The reference models
no camera noise or jitter: those parts of the uncertainty are left out here.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax.evaluation.cases import episode_cases, episode_keys, showcase
from bricklax.evaluation.config import EvalConfig
from bricklax.evaluation.episodes import EPISODE_FIELDS, Episodes, Progress
from bricklax.evaluation.policy import Policy
from bricklax.learn import networks
from bricklax.sim import contract, designs, grasp, model
from bricklax.sim import env as E
from bricklax.sim.env_config import EnvConfig, Uncertainty


def _mirror_qpos(base_qpos: np.ndarray, ids, q, brick_pos, brick_quat) -> np.ndarray:
    """The scene's qpos with the arm joints and the held brick's pose set (fingers as held)."""
    if ids.rigid_grasp:
        raise ValueError("mirroring the PyBullet state needs a free-jointed brick, not 'rigid'")
    qpos = base_qpos.copy()
    qpos[ids.arm_qpos] = q
    adr = ids.brick_held_qpos
    qpos[adr : adr + 3], qpos[adr + 3 : adr + 7] = brick_pos, brick_quat
    return qpos


def proxy_image(cfg: EvalConfig, policy: Policy) -> bool:
    """Whether a PyBullet evaluation feeds the policy the MJX proxy's image (`pybullet_image`)."""
    return policy.source == "trained" and cfg.pybullet_image == "proxy"


def proxy_camera(design_list, size: int, cameras: str = "static"):
    """fn(design_index, brick_index) -> fn(qpos) -> the MJX proxy's uint8 RGB-D image
    (H, W, 4 per camera of `cameras`) of the scene with that qpos (arm and held brick) and the
    design's bricks 0..k-1 at their targets. The world is built once per episode; each image
    is kinematics + render only."""
    from mujoco import mjx

    benv = E.BrickEnv(design_list, EnvConfig(image_height=size, image_width=size,
                                             cameras=cameras))
    params5 = jnp.asarray(np.stack([d.params for d in design_list]), jnp.float32)

    @jax.jit
    def world(d, k):
        state = benv.reset_to(jax.random.PRNGKey(0), params5[d], k)
        return state.pipeline_state, state.info

    @jax.jit
    def image(data, info, qpos):
        data = mjx.kinematics(benv.mjx_model, data.replace(qpos=qpos))
        # the cameras' poses: mjx.kinematics leaves cam_xpos / cam_xmat at the reset's, which
        # holds for the fixed static camera but not for the wrist one, which rides the gripper
        data = mjx.camlight(benv.mjx_model, mjx.com_pos(benv.mjx_model, data))
        return benv.observe(data, info)["image"]

    def episode(d, k):
        data, info = world(d, k)
        return lambda qpos: np.asarray(image(data, info, jnp.asarray(qpos, jnp.float32)))

    return episode


def grasp_part(uncertainty: Uncertainty) -> Uncertainty:
    """The part of an uncertainty the reference models: the grasp offset's ranges."""
    return Uncertainty(grasp_along=uncertainty.grasp_along,
                       grasp_across=uncertainty.grasp_across,
                       grasp_yaw_deg=uncertainty.grasp_yaw_deg)


def episode_offsets(cfg: EvalConfig, n_episodes: int) -> np.ndarray | None:
    """(n, 7) float64: each episode's grasp offset, the MJX env's draw for its reset key; None
    without a grasp offset."""
    u = cfg.env.uncertainty
    if not u.grasp:
        return None
    keys = episode_keys(cfg.seed, n_episodes)
    return np.asarray(jax.vmap(lambda k: grasp.episode_draw(k, u))(keys), np.float64)


def _host_policy(policy: Policy, design_list, seed: int, image: str = "rendered",
                 uncertainty: Uncertainty | None = None):
    """fn(obs, qpos, info) -> action (6,) for one PyBullet state (a trained policy's image
    blanked with image = "blank"; the expert privileged under `uncertainty`'s grasp offset)."""
    if policy.source == "random":
        rng = np.random.default_rng(seed)
        return lambda obs, qpos, info: rng.uniform(-1.0, 1.0, contract.ACTION_DIM)
    if policy.source == "trained":
        module = policy.module()
        apply = jax.jit(lambda p, o: networks.apply_policy(p, o, module)[0])
        def seen(obs):
            return np.zeros_like(obs["image"]) if image == "blank" else obs["image"]

        return lambda obs, qpos, info: np.asarray(
            apply(policy.params, {"image": seen(obs)[None], "state": obs["state"][None]})
        )
    from mujoco import mjx

    from bricklax.expert import expert_plan

    benv = E.BrickEnv(design_list, EnvConfig(image_height=16, image_width=16, render=False,
                                             uncertainty=grasp_part(uncertainty or
                                                                    Uncertainty())))
    data0 = mjx.put_data(benv.mj_model, mujoco.MjData(benv.mj_model), impl="jax")
    plan = jax.jit(
        lambda data, qpos, tp, tq: (
            expert_plan(benv, data.replace(qpos=qpos), {"target_pos": tp, "target_quat": tq}).action
        )
    )
    return lambda obs, qpos, info: np.asarray(
        plan(
            data0,
            jnp.asarray(qpos, jnp.float32),
            jnp.asarray(info["target_pos"], jnp.float32),
            jnp.asarray(info["target_quat"], jnp.float32),
        )
    )


def run_pybullet(cfg: EvalConfig, policy: Policy, design_list, log=print,
                 progress: Progress | None = None):
    """Per-brick episodes in the PyBullet reference, one at a time; a progress line every
    tenth of the episodes or every 30 s, whichever comes first."""
    from bricklax.reference import pybullet_env as ref

    size = policy.image_size if policy.source == "trained" else cfg.image_size
    if policy.cameras != "static" and not proxy_image(cfg, policy):
        raise ValueError(
            f"the policy sees cameras={policy.cameras!r}; the PyBullet reference renders the "
            "static camera only: evaluate it with --pybullet-image proxy")
    ref_cfg = ref.ReferenceConfig(
        image_height=size,
        image_width=size,
        max_steps=cfg.env.max_steps,
        render_camera=policy.source == "trained" and not proxy_image(cfg, policy),
        uncertainty=grasp_part(cfg.env.uncertainty),
    )
    if cfg.env.uncertainty.camera:
        log("[eval] pybullet: the reference models the grasp offset only; the cameras' noise "
            "and jitter of env.uncertainty are left out")
    env = ref.PyBulletBrickEnv([d.params for d in design_list], ref_cfg)
    mj_model = model.load_model()
    ids = model.scene_ids(mj_model)
    base_qpos = np.array(mj_model.key(model.POST_PICK_KEY).qpos)
    act = _host_policy(policy, design_list, cfg.seed, cfg.image, ref_cfg.uncertainty)
    episode_camera = (proxy_camera(design_list, size, policy.cameras)
                      if proxy_image(cfg, policy) else None)
    design_idx, brick_idx = episode_cases(len(design_list), cfg.episodes_per_design, cfg.seed)
    offsets = episode_offsets(cfg, len(design_idx))
    progress = progress or Progress(len(design_idx))
    progress.mark_compiled()
    recorded = set(showcase(design_idx, brick_idx, cfg.video))
    rows = {f: [] for f in EPISODE_FIELDS}
    final_qpos, traj = [], {}
    t0 = last_log = time.perf_counter()
    try:
        for e, (d, k) in enumerate(zip(design_idx, brick_idx, strict=True)):
            obs, info = env.reset_to(design_list[d].params, int(k),
                                     None if offsets is None else offsets[e])
            camera = episode_camera(int(d), int(k)) if episode_camera is not None else None
            qs = [
                _mirror_qpos(
                    base_qpos, ids, joints_from_obs(obs), info["brick_pos"], info["brick_quat"]
                )
            ]
            terminated = truncated = False
            while not (terminated or truncated):
                if camera is not None:
                    obs = {**obs, "image": camera(qs[-1])}
                action = act(obs, qs[-1], info)
                obs, _, terminated, truncated, info = env.step(action)
                qs.append(
                    _mirror_qpos(
                        base_qpos, ids, joints_from_obs(obs), info["brick_pos"], info["brick_quat"]
                    )
                )
            values = {
                "success": info["success"],
                "strict_success": info["strict_success"],
                "settled_success": math.nan,
                "settled_strict_success": math.nan,
                "collision": info["collision"],
                "timeout": truncated,
                "nonfinite": False,
                "position_error": info["position_error"],
                "angle_error_deg": info["angle_error_deg"],
                "settled_position_error": math.nan,
                "settled_angle_error_deg": math.nan,
                "episode_steps": info["steps"],
                "release_height": math.nan,  # the reference has no release
                "settle_rise": math.nan,
                "still_moving": math.nan,
            }
            for f in EPISODE_FIELDS:
                rows[f].append(float(values[f]))
            final_qpos.append(qs[-1])
            progress.add([d], [k], {f: [float(values[f])] for f in EPISODE_FIELDS}, [qs[-1]])
            if e in recorded:
                traj[e] = np.stack(qs)
            tenth = (e + 1) % max(1, len(design_idx) // 10) == 0
            if tenth or e + 1 == len(design_idx) or time.perf_counter() - last_log > 30:
                log(f"[eval] pybullet: {progress.line()} | {time.perf_counter() - t0:.1f} s")
                last_log = time.perf_counter()
    finally:
        env.close()
    metrics = {f: np.array(v) for f, v in rows.items()}
    targets = [designs.brick_targets(d) for d in design_list]
    walls = (np.stack([t[0] for t in targets]), np.stack([t[1] for t in targets]))
    return Episodes(design_idx, brick_idx, metrics, np.stack(final_qpos), traj), walls, None


def joints_from_obs(obs) -> np.ndarray:
    """Arm joint angles from an observation's normalized state (float32, about 1e-6 rad)."""
    return contract.denormalize_joints(obs["state"][contract.JOINTS], xp=np, clip=False)
