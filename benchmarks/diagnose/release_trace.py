"""What happens to one brick in the physics steps after the grasp lets go: the expert (or a
trained policy) places brick BRICK of design DESIGN of a split in the evaluation env, and the
settling that follows is replayed in native MuJoCo one 5 ms step at a time from the exact state
at the success, printing the brick's height, speed and yaw, the finger opening, and every
contact the brick has with its depth and normal force.

    python benchmarks/diagnose/release_trace.py --design 41 --brick 0 [--split test]
        [--unseen 200] [--checkpoint runs/x] [--every 1]

A contact deeper than a few tenths of a millimetre at the release, or a pad force that does
not fall to zero as the fingers open, is what throws or twists a brick.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax import evaluation as ev
from bricklax.evaluation import mjx_runner
from bricklax.sim import cell
from bricklax.sim.rotations import quat_to_rpy

RELEASE_CLEARANCE_M = 0.002  # pads this far off the brick's faces: they have let go


def mj_data_of(mj_model: mujoco.MjModel, data) -> mujoco.MjData:
    """A native MjData holding the state of one (unbatched) MJX Data."""
    d = mujoco.MjData(mj_model)
    for name in ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "mocap_pos", "mocap_quat",
                 "eq_active", "qfrc_applied", "xfrc_applied"):
        value = np.asarray(getattr(data, name))
        if value.size:
            getattr(d, name)[:] = value.astype(getattr(d, name).dtype)
    d.time = float(data.time)
    mujoco.mj_forward(mj_model, d)
    return d


def contacts_of(m: mujoco.MjModel, d: mujoco.MjData, body: int) -> list[str]:
    """'other geom: depth mm, normal force N' for every active contact of `body`'s geoms."""
    out = []
    force = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if body not in (m.geom_bodyid[g1], m.geom_bodyid[g2]) or c.efc_address < 0:
            continue
        other = g2 if m.geom_bodyid[g1] == body else g1
        mujoco.mj_contactForce(m, d, i, force)
        out.append(f"{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other)}: "
                   f"{-1000 * c.dist:.2f} mm, {force[0]:.0f} N")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--design", type=int, required=True, help="index in the split")
    p.add_argument("--brick", type=int, required=True)
    p.add_argument("--split", default="test", choices=("test", "val", "fresh"))
    p.add_argument("--unseen", type=int, default=200,
                   help="designs in the split (a Latin hypercube of another size is another "
                   "set of walls)")
    p.add_argument("--checkpoint", help="a trained policy (default: the expert)")
    p.add_argument("--every", type=int, default=1, help="print every Nth physics step")
    p.add_argument("--release", choices=("together", "fingers-first"), default="together",
                   help="together: the grasp weld goes off as the fingers start to open; "
                   "fingers-first: it holds until the pads have let go of the brick (checked "
                   "at each control step, as the env does)")
    args = p.parse_args(argv)

    policy = ev.load_policy(args.checkpoint) if args.checkpoint else ev.Policy("expert")
    source = "trained" if args.checkpoint else "expert"
    extra = ev.split_of_policy(policy) if args.checkpoint else {}
    cfg = ev.EvalConfig(policy=source, split=args.split, n_designs=args.unseen, worlds=1,
                        snapshots=0, **extra)
    design_list = ev.eval_designs(cfg)
    env, _, _, branch, params = mjx_runner._mjx_setup(cfg, policy, design_list)
    wall_pos, wall_quat, params5 = mjx_runner.wall_targets(design_list)
    act = jax.jit(mjx_runner.make_policy_fn(env, policy.module()))
    step = jax.jit(env.step)
    reset = jax.jit(env.reset_to)
    d, b = args.design, args.brick
    state = reset(jax.random.PRNGKey(cfg.seed), params5[d], jnp.int32(b),
                  (wall_pos[d], wall_quat[d]))
    key = jax.random.PRNGKey(cfg.seed + 1)
    batched = jax.tree.map(lambda x: x[None], state)
    for t in range(cfg.env.max_steps):
        key, k = jax.random.split(key)
        action = act(branch, params, k, batched)[0]
        state = step(state, action)
        batched = jax.tree.map(lambda x: x[None], state)
        steps = t + 1
        if int(state.info["settle_left"]) > 0 or float(state.done) > 0:
            break
    if int(state.info["settle_left"]) == 0:
        print(f"design {d} brick {b}: no success within {steps} steps; nothing to release")
        return 1
    print(f"design {d} brick {b} of the {args.split} split ({design_list[d].template}): placed at "
          f"step {steps}, position error {1000 * float(state.metrics['position_error']):.2f} mm, "
          f"release height {1000 * float(state.info['release_height']):.2f} mm")

    # the env's own settling command: arm held, grasp weld off, gripper open
    m = env.mj_model
    data = mj_data_of(m, state.pipeline_state)
    ids = env.ids
    clear = cell.BRICK_SIZE[1] + RELEASE_CLEARANCE_M
    data.eq_active[ids.grasp_eq] = int(args.release == "fingers-first")
    data.ctrl[ids.gripper_actuator] = cell.GRIPPER_CTRL_OPEN
    brick = ids.brick_held_body
    target = np.asarray(state.info["target_pos"])
    z0 = float(data.xpos[brick][2])
    settle = cfg.env.settle_steps * cfg.env.substeps
    print(f"{'ms':>5} {'dz mm':>8} {'vz mm/s':>9} {'|v| mm/s':>9} {'yaw deg':>8} {'open mm':>8}  "
          "contacts (depth, normal force)")
    for k in range(settle + 1):
        if k % args.every == 0 or k == settle:
            v = data.qvel[ids.brick_held_dof:][:3]
            rpy = np.rad2deg(np.asarray(quat_to_rpy(jnp.asarray(data.xquat[brick]))))
            opening = 1000 * float(data.qpos[ids.finger_qpos].sum())
            print(f"{5 * k:5d} {1000 * (data.xpos[brick][2] - z0):8.2f} {1000 * v[2]:9.1f} "
                  f"{1000 * np.linalg.norm(v):9.1f} {rpy[2]:8.2f} {opening:8.2f}  "
                  + "; ".join(contacts_of(m, data, brick)))
        if k % cfg.env.substeps == 0 and args.release == "fingers-first":
            aperture = cell.GRIPPER_MAX_APERTURE - float(data.qpos[ids.finger_qpos].sum())
            data.eq_active[ids.grasp_eq] = int(aperture < clear)
        mujoco.mj_step(m, data)
    final = data.xpos[brick] - target
    print(f"after {settle * 5} ms the brick is {1000 * np.linalg.norm(final):.1f} mm from its "
          f"target ({', '.join(f'{1000 * v:.1f}' for v in final)} mm) in this replay")
    # the env's own settling, through its engine, for comparison
    for k in range(cfg.env.settle_steps):
        state = step(state, jnp.zeros(6, jnp.float32))
        pos, _ = env.held_brick_pose(state.pipeline_state)
        print(f"env control step {k + 1}: dz {1000 * (float(pos[2]) - z0):8.2f} mm, done "
              f"{float(state.done):.0f}, settled error "
              f"{1000 * float(state.metrics['settled_position_error']):.2f} mm")
    final = np.asarray(pos) - target
    print(f"after {settle * 5} ms the brick is {1000 * np.linalg.norm(final):.1f} mm from its "
          f"target ({', '.join(f'{1000 * v:.1f}' for v in final)} mm)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
