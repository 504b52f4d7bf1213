"""The IK expert: kinematics, IK accuracy, JAX vs mink agreement, reachability, placements."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.expert import (
    DESCEND,
    BatchedExpert,
    ReachabilityCheck,
    TcpIK,
    design_reachable,
)
from bricklax.expert.core import (
    APPROACH,
    ExpertConfig,
    solve_placement,
    waypoints,
    yaw_times,
)
from bricklax.expert.mink import MinkExpert, agreement_states
from bricklax.sim import cell, designs
from bricklax.sim import env as envlib
from bricklax.sim.batch import reset_batch, step_batch
from bricklax.sim.env_config import EnvConfig
from bricklax.sim.kinematics import ArmChain

N_WORLDS = 6


@pytest.fixture(scope="module")
def pool():
    return designs.training_pool(4, seed=3).designs


@pytest.fixture(scope="module")
def env(pool):
    config = EnvConfig(image_height=16, image_width=16, render=False, max_steps=60)
    return envlib.BrickEnv(pool, config)


@pytest.fixture(scope="module")
def expert(env):
    return BatchedExpert(env)


@pytest.fixture(scope="module")
def states0(env):
    """N_WORLDS reset states (jitted reset: eager vmap of mjx.forward is slow)."""
    return jax.jit(lambda key: reset_batch(env, key, N_WORLDS))(jax.random.PRNGKey(7))


@pytest.fixture(scope="module")
def mink_expert(env):
    return MinkExpert(env)


def test_arm_chain_matches_mujoco(env):
    m, ids = env.mj_model, env.ids
    data = mujoco.MjData(m)
    chain = ArmChain(m, ids)
    tcp = jax.jit(chain.tcp)
    rng = np.random.default_rng(0)
    for _ in range(8):
        q = rng.uniform(cell.JOINT_LOWER, cell.JOINT_UPPER)
        data.qpos[ids.arm_qpos] = q
        mujoco.mj_forward(m, data)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, data, jacp, jacr, ids.tcp_site)
        pos, rot, jac = tcp(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(pos, data.site_xpos[ids.tcp_site], atol=2e-6)
        np.testing.assert_allclose(rot, data.site_xmat[ids.tcp_site].reshape(3, 3), atol=2e-6)
        np.testing.assert_allclose(jac, np.concatenate([jacp, jacr])[:, ids.arm_dofs], atol=5e-6)


def test_arm_chain_matches_mjx_jacobian(env, states0):
    data = jax.tree.map(lambda x: x[0], states0.pipeline_state)
    q = jnp.asarray(cell.Q_POST_PICK + 0.1, jnp.float32)
    fast, slow = TcpIK(env), TcpIK(env, kinematics="mjx")
    a = fast.tcp_pose_jac(data, q)
    b = jax.jit(slow.tcp_pose_jac)(data, q)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, atol=5e-6)


def _all_targets(pool):
    pos, quat = zip(*(designs.brick_targets(d) for d in pool[:3]), strict=True)
    return np.concatenate(pos).astype(np.float32), np.concatenate(quat).astype(np.float32)


def test_ik_reaches_sampled_brick_poses(env, pool):
    ik = TcpIK(env)
    pos, quat = _all_targets(pool)
    q0 = jnp.asarray(cell.Q_POST_PICK, jnp.float32)
    q_pre, q_place, pos_err, ang_err = jax.jit(
        jax.vmap(lambda p, r: solve_placement(ik, q0, p, r))
    )(pos, quat)
    assert float(jnp.max(pos_err)) < 1e-4
    assert float(jnp.max(ang_err)) < 1e-3
    for q in (q_pre, q_place):
        q = np.asarray(q)
        assert np.all(q >= cell.JOINT_LOWER) and np.all(q <= cell.JOINT_UPPER)


@pytest.mark.slow
def test_unreachable_target_is_flagged(env, pool, expert, states0):
    check = ReachabilityCheck(env.mj_model)
    pos, quat = _all_targets(pool)
    far = pos[:2] + np.array([3.0, 0.0, 0.0], np.float32)
    flags = check.targets_reachable(np.concatenate([pos[:4], far]), quat[:6])
    assert flags.tolist() == [True] * 4 + [False] * 2
    assert check(pool[0]) and check(pool[1])
    # the expert's plan carries the flag for a state whose target is out of reach
    far_info = dict(states0.info, target_pos=states0.info["target_pos"] + jnp.array([3.0, 0, 0]))
    plan = expert.plan(states0.replace(info=far_info))
    assert not np.any(np.asarray(plan.reachable))
    assert np.all(np.abs(np.asarray(plan.action)) <= 1.0)


@pytest.mark.slow
def test_jax_and_mink_experts_agree(env, pool, expert, mink_expert, states0):
    batch = agreement_states(env, states0, pool, n=24)
    n = batch.done.shape[0]
    plan = expert.plan(batch)
    phases = np.asarray(plan.phase)
    assert 0 < np.sum(phases == DESCEND) < n  # both phases exercised
    chain = ArmChain(env.mj_model, env.ids)
    for k in range(n):
        state = jax.tree.map(lambda x, k=k: np.asarray(x[k]), batch)
        ref = mink_expert.plan(state.pipeline_state, state.info)
        assert int(ref.phase) == phases[k]
        assert bool(ref.reachable) and bool(plan.reachable[k])
        dq = np.max(np.abs(np.asarray(plan.q_goal[k]) - ref.q_goal))
        if dq > 1e-3:  # another IK branch: then the same tcp pose
            p1, r1, _ = chain.tcp(plan.q_goal[k])
            p2, r2, _ = chain.tcp(jnp.asarray(ref.q_goal, jnp.float32))
            assert float(jnp.linalg.norm(p1 - p2)) < 1e-3
            cos = (float(jnp.trace(r1.T @ r2)) - 1.0) / 2.0
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 0.1
        np.testing.assert_allclose(np.asarray(plan.action[k]), ref.action, atol=2e-3)


@pytest.fixture(scope="module")
def rollout(env, expert, states0):
    """N_WORLDS worlds run until each has finished one episode; one jitted step, one expert."""
    step = jax.jit(lambda s, a: step_batch(env, s, a))
    states = states0
    first = None
    finished = np.zeros(N_WORLDS, bool)
    results = {}
    actions, rewards = [], []
    for _ in range(env.config.max_steps + 1):
        action = expert(states)
        actions.append(np.asarray(action))
        if first is None:
            first = (states, np.asarray(action))
        states = step(states, action)
        done = np.asarray(states.done) > 0
        rewards.append(np.where(finished, np.nan, np.asarray(states.reward)))
        for j in np.where(done & ~finished)[0]:
            results[j] = {k: float(v[j]) for k, v in states.metrics.items()}
            results[j]["end_reward"] = float(np.asarray(states.reward)[j])
        finished |= done
        if finished.all():
            break
    return results, np.stack(actions), first, np.stack(rewards)


def test_expert_places_bricks(rollout):
    results, _, _, rewards = rollout
    assert len(results) == N_WORLDS, "every world finishes an episode within max_steps"
    success = [r["success"] for r in results.values()]
    strict = [r["strict_success"] for r in results.values()]
    assert all(s == 1.0 for s in success), results
    assert sum(strict) >= N_WORLDS - 1, results
    assert all(r["collision"] == 0.0 for r in results.values())
    # the +1 is paid once, on the placing step; every step before it is shaped reward only
    # (<= 0), although the brick spends several steps inside the 0.15 m / 7 deg tolerance
    assert all(r["end_reward"] > 0.5 for r in results.values())
    live = ~np.isnan(rewards)
    assert int((rewards[live] > 0.0).sum()) == N_WORLDS, rewards


def test_actions_in_range_and_deterministic(rollout, expert):
    _, actions, (states, first_action), _ = rollout
    assert actions.shape[-1] == 6
    assert np.all(np.abs(actions) <= 1.0)
    np.testing.assert_array_equal(np.asarray(expert(states)), first_action)


def test_sample_designs_accepts_design_reachable():
    sample = designs.sample_designs(4, seed=5, reachable=design_reachable)
    assert len(sample.designs) == 4


def test_alignment_gates_loosen_with_height_only_when_asked():
    """6 mm off the vertical through the target: low in the descent 4 mm / 1 deg gates send
    the brick back up (approach), the same with loosened low gates keep it descending; at the
    pre-place height both approach (the top gate is 4 mm either way). The default 2 cm / 4 deg
    gates descend at both heights."""
    target = jnp.array([1.0, 0.2, 0.3])
    quat = jnp.array([1.0, 0.0, 0.0, 0.0])
    tight = ExpertConfig(align_pos=0.004, align_angle_deg=1.0, align_pos_low=0.004,
                         align_angle_low_deg=1.0)
    loose = dataclasses.replace(tight, align_pos_low=0.012, align_angle_low_deg=3.0)
    cases = ((0.01, APPROACH, DESCEND), (0.12, APPROACH, APPROACH))
    for height, tight_phase, loose_phase in cases:
        brick = target + jnp.array([0.006, 0.0, height])
        got = [int(waypoints(brick, quat, target, quat, 0.04, c)[0])
               for c in (tight, loose, ExpertConfig())]
        assert got == [tight_phase, loose_phase, DESCEND], (height, got)
    # 3 cm off, or 5 deg of yaw, is outside the default gates: approach
    brick = target + jnp.array([0.03, 0.0, 0.12])
    assert int(waypoints(brick, quat, target, quat, 0.04, ExpertConfig())[0]) == APPROACH
    yawed = jnp.array([np.cos(np.deg2rad(2.5)), 0.0, 0.0, np.sin(np.deg2rad(2.5))])
    assert int(waypoints(target + jnp.array([0.0, 0.0, 0.12]), yawed, target, quat, 0.04,
                         ExpertConfig())[0]) == APPROACH


def test_pre_place_yaw_is_a_function_of_the_target_only():
    """Two pre-place joint goals for yaw and yaw + pi (joint 6 half a turn apart). From the
    post-pick configuration goal 0 is nearer. A student whose wrist has turned most of the way
    towards goal 1: the old rule ("current") now labels towards goal 1, the default keeps goal 0,
    so the label does not flip halfway."""
    q_pick = jnp.asarray(cell.Q_POST_PICK, jnp.float32)
    goal0 = q_pick.at[5].add(0.6)
    goal1 = goal0.at[5].add(-jnp.pi)
    goals = jnp.stack([goal0, goal1])
    turned = q_pick.at[5].add(-1.8)  # nearer goal 1 now
    default, old = ExpertConfig(), ExpertConfig(yaw_reference="current")
    for q in (q_pick, turned):
        assert int(jnp.argmin(yaw_times(q, goals, default))) == 0
    assert int(jnp.argmin(yaw_times(q_pick, goals, old))) == 0
    assert int(jnp.argmin(yaw_times(turned, goals, old))) == 1
    with pytest.raises(ValueError, match="yaw_reference"):
        ExpertConfig(yaw_reference="nearest")


@pytest.mark.slow
def test_implicitfast_at_10_ms_keeps_the_expert_placing_where_euler_does_not(pool):
    """The opt-in faster physics (4 x 10 ms per 40 ms control step) is only sound with
    implicitfast: the expert places every brick with it (the rigid grasp too), and none with
    Euler at 10 ms (the stiff servos oscillate and the brick is never at rest;
    benchmarks/RESULTS.md, session 10)."""
    from bricklax.expert.__main__ import episode_cases, measure

    params, bricks = episode_cases(pool, 4, seed=1)
    success = {}
    for contacts, integrator in (("kinematic", "implicitfast"), ("kinematic", "euler"),
                                 ("rigid", "implicitfast")):
        config = EnvConfig(image_height=16, image_width=16, render=False, max_steps=64,
                           wall_contacts=contacts, integrator=integrator,
                           substeps=4, physics_dt=0.01)
        episodes, _ = measure(envlib.BrickEnv(pool, config), params, bricks)
        success[contacts, integrator] = [e["success"] for e in episodes]
        if integrator == "implicitfast":
            assert all(e["strict_success"] == 1.0 for e in episodes), episodes
    assert success == {("kinematic", "implicitfast"): [1.0] * 4,
                       ("kinematic", "euler"): [0.0] * 4,
                       ("rigid", "implicitfast"): [1.0] * 4}, success
