"""The wall as built: the set-out transform, the mason's rule for the target, the laid wall,
and the env that draws them (the state keeps the design, the target moves with the wall)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.sim import as_built, cell, designs
from bricklax.sim.env_config import AS_BUILT_UNCERTAINTY, EnvConfig, Uncertainty

DESIGN = designs.Design.from_params([0.85, 10.0, 0.02, 0.08, 0.4])  # a curvilinear wall


def cross(a, b):
    """The z of the 2-d cross product a x b."""
    return a[0] * b[1] - a[1] * b[0]


def plan():
    pos, quat = designs.brick_targets(DESIGN)
    return pos, 2.0 * np.arctan2(quat[:, 3], quat[:, 0])


def test_layout_tables():
    # the brick before each in its course, and the two bricks of the course below each upper
    # brick rests on (quarter bond: the one under it and the next)
    assert list(as_built.NEIGHBOUR[:7]) == [-1, 0, 1, 2, 3, 4, -1]
    assert not as_built.SUPPORTS[:6].any()
    assert [list(np.flatnonzero(row)) for row in as_built.SUPPORTS[6:8]] == [[0, 1], [1, 2]]
    assert [list(np.flatnonzero(row)) for row in as_built.SUPPORTS[12:14]] == [[6], [6, 7]]
    assert list(np.flatnonzero(as_built.SUPPORTS[11])) == [5]  # the course's last brick


def test_set_out_turns_about_the_anchor_and_shifts():
    pos, yaw = plan()
    anchor = np.array([DESIGN.params[0], 0.0])
    same = as_built.set_out(pos, yaw, anchor, np.zeros(3))
    np.testing.assert_allclose(same[0], pos, atol=1e-12)
    moved, turned = as_built.set_out(pos, yaw, anchor, np.array([0.01, -0.02, np.deg2rad(1.0)]))
    np.testing.assert_allclose(turned - yaw, np.deg2rad(1.0))
    np.testing.assert_allclose(moved[:, 2], pos[:, 2])
    # distances to the (shifted) anchor are kept: a rigid motion of the wall
    np.testing.assert_allclose(np.linalg.norm(moved[:, :2] - anchor - [0.01, -0.02], axis=1),
                               np.linalg.norm(pos[:, :2] - anchor, axis=1), atol=1e-12)


def test_targets_follow_the_neighbour_along_and_the_course_below_up():
    pos, yaw = plan()
    np.testing.assert_allclose(as_built.targets(pos, yaw, pos)[0], pos, atol=1e-12)
    wall = pos.copy()
    t2 = np.array([np.cos(yaw[2]), np.sin(yaw[2])])
    n2 = np.array([-t2[1], t2[0]])
    wall[2, :2] += 0.005 * t2 + 0.004 * n2  # brick 2 laid 5 mm long and 4 mm across
    wall[1, 2] += 0.002  # brick 1 sits 2 mm high in its bed
    target, target_yaw = as_built.targets(pos, yaw, wall)
    t3 = np.array([np.cos(yaw[3]), np.sin(yaw[3])])
    # brick 3 keeps the design's joint from brick 2 (its along error), not its across error
    assert np.dot(target[3, :2] - pos[3, :2], t3) == pytest.approx(0.005 * np.dot(t2, t3))
    assert abs(cross(t3, target[3, :2] - pos[3, :2])) < 2e-4  # on the line (curved wall)
    np.testing.assert_allclose(target[[0, 1, 2, 4, 5], :2], pos[[0, 1, 2, 4, 5], :2])
    # the upper bricks over brick 1 (6 and 7) rest 2 mm higher; brick 8 does not sit on it
    np.testing.assert_allclose(target[[6, 7], 2] - pos[[6, 7], 2], 0.002, atol=1e-12)
    assert target[8, 2] == pytest.approx(pos[8, 2])
    np.testing.assert_allclose(target_yaw, yaw)  # squared to the line


def test_laid_wall_is_each_target_plus_its_own_error():
    pos, yaw = plan()
    rng = np.random.default_rng(0)
    along, across, height, yerr = (rng.uniform(-s, s, as_built.N)
                                   for s in (0.003, 0.003, 0.001, np.deg2rad(1.0)))
    wall, wall_yaw = as_built.draw_laid_wall(pos, yaw, along, across, height, yerr)
    target, target_yaw = as_built.targets(pos, yaw, wall)
    for j in range(as_built.N):
        t = np.array([np.cos(target_yaw[j]), np.sin(target_yaw[j])])
        off = wall[j] - target[j]
        assert np.dot(off[:2], t) == pytest.approx(along[j], abs=1e-12)
        assert cross(t, off[:2]) == pytest.approx(across[j], abs=1e-12)
        assert off[2] == pytest.approx(height[j] if j >= cell.BRICKS_PER_COURSE else 0.0)
    np.testing.assert_allclose(wall_yaw - yaw, yerr)
    # the same in JAX
    wj, yj = as_built.draw_laid_wall(jnp.asarray(pos), jnp.asarray(yaw), *map(
        jnp.asarray, (along, across, height, yerr)), xp=jnp)
    np.testing.assert_allclose(np.asarray(wj), wall, atol=1e-6)


def test_marks_lie_on_the_robot_side_of_the_first_course():
    pos, yaw = plan()
    marks, mark_yaw = as_built.mark_poses(pos, yaw)
    assert marks.shape == (cell.BRICKS_PER_COURSE + 1, 3)
    # the chalk line is nearer the robot's base than the bricks it runs beside
    assert np.all(np.linalg.norm(marks[:6, :2], axis=1) < np.linalg.norm(pos[:6, :2], axis=1))
    np.testing.assert_allclose(np.linalg.norm(marks[:6, :2] - pos[:6, :2], axis=1),
                               as_built.MARK_LINE_OFFSET, atol=1e-12)
    assert mark_yaw[6] == pytest.approx(yaw[0] + np.pi / 2)


def test_uncertainty_fields_validate_and_scale():
    assert not Uncertainty().wall and AS_BUILT_UNCERTAINTY.wall
    with pytest.raises(ValueError, match="wall_setout"):
        Uncertainty(wall_setout=0.2)
    double = AS_BUILT_UNCERTAINTY.scaled(2.0)
    assert double.wall_setout == pytest.approx(0.03)
    assert double.laid_error_deg == pytest.approx(2.0)
    # at 0 times the errors the wall stands on its design, still marked on the slab
    none = AS_BUILT_UNCERTAINTY.scaled(0.0)
    assert none.wall and none.setout_marks and none.wall_setout == 0.0


@pytest.fixture(scope="module")
def env():
    from bricklax.sim import env as E

    cfg = EnvConfig(image_height=16, image_width=16, cameras="both", engine="native",
                    wall_contacts="kinematic", uncertainty=AS_BUILT_UNCERTAINTY)
    return E.BrickEnv([DESIGN], cfg)


@pytest.mark.slow
def test_env_state_keeps_the_design_the_target_moves_with_the_wall(env):
    k = 9
    state = env.reset_to(jax.random.PRNGKey(3), DESIGN.params, k)
    info = state.info
    pos, quat = designs.brick_targets(DESIGN)
    np.testing.assert_allclose(state.obs["state"][6:9], pos[k], atol=1e-6)  # as drawn
    np.testing.assert_allclose(info["plan_pos"], pos[k], atol=1e-6)
    assert 1e-4 < np.linalg.norm(np.asarray(info["target_pos"]) - pos[k]) < 0.05
    # the placed bricks are where the mason's rule says, given the drawn set-out and errors
    wall = np.asarray(state.pipeline_state.mocap_pos[env.ids.wall_mocap])
    _, yaw = plan()
    setout = np.asarray(info["setout"], np.float64)
    plan_pos, plan_yaw = as_built.set_out(pos, yaw, np.array([DESIGN.params[0], 0.0]), setout)
    target, _ = as_built.targets(plan_pos, plan_yaw, wall)
    np.testing.assert_allclose(info["target_pos"], target[k], atol=2e-5)
    assert np.all(np.abs(wall[:k] - target[:k]) < 0.0031 + 1e-5)  # each within its error
    # the marks on the slab, where the wall is set out
    marks = np.asarray(state.pipeline_state.mocap_pos[env.ids.mark_mocap])
    np.testing.assert_allclose(marks, as_built.mark_poses(plan_pos, plan_yaw)[0], atol=2e-5)
    # a whole wall's set-out is given, not drawn
    given = env.reset_to(jax.random.PRNGKey(3), DESIGN.params, k, setout=[0.01, 0.0, 0.0])
    np.testing.assert_allclose(given.info["setout"], [0.01, 0.0, 0.0])


def test_exact_cell_parks_the_marks_and_keeps_its_info():
    from bricklax.sim import env as E

    cfg = dataclasses.replace(EnvConfig(image_height=16, image_width=16, engine="native",
                                        wall_contacts="kinematic"))
    exact = E.BrickEnv([DESIGN], cfg)
    state = exact.reset_to(jax.random.PRNGKey(0), DESIGN.params, 4)
    assert "plan_pos" not in state.info and "setout" not in state.info
    marks = np.asarray(state.pipeline_state.mocap_pos[exact.ids.mark_mocap])
    assert np.all(marks[:, 2] < -1.0)  # parked below the floor, never seen
