import mujoco
import numpy as np
import pytest

from bricklax.expert import pick
from bricklax.sim import cell, model

# a start where a placement ends: arm turned to the wall, tool down over a first-course brick
Q_PLACE_END = np.array([0.05, 0.55, 0.45, 0.0, 0.57, 0.05])


@pytest.fixture(scope="module")
def picked():
    traj = pick.scripted_pick()
    return traj, pick.simulate_pick(traj)


def _speeds(traj):
    q = np.vstack([traj.q_start, traj.q])
    return np.abs(np.diff(q, axis=0)) / traj.control_dt


def test_trajectory_ends_at_post_pick(picked):
    traj, _ = picked
    np.testing.assert_array_equal(traj.q[-1], cell.Q_POST_PICK)
    assert list(np.unique(traj.phase)) == list(range(len(pick.PHASES)))
    assert np.all(np.diff(traj.phase) >= 0)  # phases in order
    closing = traj.phase >= pick.PHASES.index("close")
    assert np.all(traj.grip[closing] == cell.GRIPPER_CTRL_CLOSED)
    assert np.all(traj.grip[~closing] == cell.GRIPPER_CTRL_OPEN)
    assert traj.control_dt == pytest.approx(0.04)


@pytest.mark.parametrize("q_start", [None, Q_PLACE_END], ids=["home", "place_end"])
def test_joint_speeds_within_limits(q_start):
    config = pick.PickConfig()
    traj = pick.scripted_pick(q_start, config)
    assert traj.phase_slice("retreat").stop > 0  # the retreat's IK solved from both starts
    assert np.all(_speeds(traj) <= cell.JOINT_MAX_SPEED * config.speed_fraction + 1e-9)
    assert np.all((traj.q >= cell.JOINT_LOWER) & (traj.q <= cell.JOINT_UPPER))
    np.testing.assert_array_equal(traj.q[-1], cell.Q_POST_PICK)
    # near the pile the open fingers (pads 18 mm below the tcp) pass well above its top brick
    tcp = pick.tcp_path(traj.q[traj.phase_slice("transfer")])
    near = np.linalg.norm(tcp[:, :2] - cell.PILE_POSITION[:2], axis=1) < 0.25
    assert tcp[near, 2].min() > traj.grasp_pos[2] + cell.BRICK_HALF[2] + 0.05


def test_descent_and_lift_are_vertical_over_the_pile(picked):
    traj, roll = picked
    for phase in ("descend", "close", "lift"):
        xy = roll.tcp_pos[traj.phase_slice(phase), :2]
        assert np.max(np.linalg.norm(xy - cell.PILE_POSITION[:2], axis=1)) < 2e-3, phase
    # the open fingers never reach down to the brick's top before the descent
    transfer = roll.tcp_pos[traj.phase_slice("transfer")]
    assert transfer[:, 2].min() > traj.grasp_pos[2] + 0.1


def test_pads_close_on_the_brick(picked):
    traj, roll = picked
    end_close = traj.phase_slice("close").stop - 1
    assert np.all(roll.pad_force[end_close] > 100.0)  # both pads squeeze (limit 150 N)
    opening = (cell.GRIPPER_MAX_APERTURE - cell.BRICK_SIZE[1]) / 2  # per finger on the brick
    np.testing.assert_allclose(roll.finger_qpos[end_close], opening, atol=1e-3)
    assert np.all(roll.pad_force[: traj.phase_slice("close").start - 1] == 0.0)  # open before


def test_friction_lifts_the_brick_to_the_env_start_pose(picked):
    """Weld off: after the lift the brick is where the env's welded post-pick state holds it."""
    traj, roll = picked
    m = model.load_model()
    key = m.key(model.POST_PICK_KEY)
    adr = model.scene_ids(m).brick_held_qpos
    env_pos, env_quat = key.qpos[adr : adr + 3], key.qpos[adr + 3 : adr + 7]
    pos_err = np.linalg.norm(roll.brick_pos[-1] - env_pos)
    ang_err = 2 * np.arccos(min(1.0, abs(np.dot(roll.brick_quat[-1], env_quat))))
    assert pos_err < 3e-3 and np.rad2deg(ang_err) < 0.5
    assert roll.brick_pos[-1, 2] - traj.grasp_pos[2] > 0.3  # it was really lifted
    # slip: the brick's pose in the tcp frame from the grasp to the end of the hold
    grasped = traj.phase_slice("close").stop - 1
    p0, _ = pick.brick_in_tcp(*(getattr(roll, f)[grasped] for f in pick._POSE_FIELDS))
    p1, a1 = pick.brick_in_tcp(*(getattr(roll, f)[-1] for f in pick._POSE_FIELDS))
    assert np.linalg.norm(p1 - p0) < 1e-3 and np.rad2deg(a1) < 0.2


def test_pick_model_only_adds_the_pile_contact():
    m, mp = model.load_model(), pick.pick_model()
    changed = np.flatnonzero(
        (m.geom_contype != mp.geom_contype) | (m.geom_conaffinity != mp.geom_conaffinity)
    )
    names = {mujoco.mj_id2name(mp, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in changed}
    assert names == {"brick_held", f"pile_brick_{cell.PILE_LAYERS - 1}"}


def test_config_validation():
    with pytest.raises(ValueError, match="speed_fraction"):
        pick.PickConfig(speed_fraction=1.5)
    with pytest.raises(ValueError, match="shape"):
        pick.scripted_pick(np.zeros(5))


@pytest.mark.slow
def test_expert_demo_builds_two_bricks(tmp_path, capsys):
    """`python -m bricklax.expert demo`: picks simulated, both bricks placed, a GIF written."""
    from PIL import Image

    from bricklax.expert.__main__ import main
    from bricklax.sim import designs

    walls = tmp_path / "walls.json"
    designs.save_designs(walls, designs.training_pool(2).designs)
    out = tmp_path / "demo.gif"
    argv = ["demo", "--designs", str(walls), "--design-index", "1", "--out", str(out)]
    assert main([*argv, "--bricks", "2", "--size", "24", "--every", "4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    bricks = [line for line in lines if line.startswith("brick")]
    assert len(bricks) == 2 and all("success" in line for line in bricks), lines
    with Image.open(out) as im:
        assert im.size == (32, 24) and im.n_frames > 50


def test_unused_wall_bricks_wait_where_the_cell_parks_them():
    """One definition (cell.py): scene.xml's bodies and keyframes hold the wall bricks and the
    setting-out marks at the scene's rows, a reset (the env's, the pick's) at WALL_PARK."""
    from bricklax.sim import world

    m = model.load_model()
    ids = model.scene_ids(m)
    for key in ("home", model.POST_PICK_KEY):
        mpos = m.key(key).mpos.reshape(-1, 3)
        np.testing.assert_array_equal(mpos[ids.wall_mocap], cell.SCENE_WALL_PARK)
        np.testing.assert_array_equal(mpos[ids.mark_mocap], cell.SCENE_MARK_PARK)
    np.testing.assert_array_equal(m.body_pos[ids.wall_bodies], cell.SCENE_WALL_PARK)
    np.testing.assert_array_equal(world.parked_positions(), cell.WALL_PARK)
    d = pick.pick_start_data(m, cell.Q_HOME)
    np.testing.assert_array_equal(d.mocap_pos[ids.wall_mocap], cell.WALL_PARK)
    assert np.all(cell.WALL_PARK[:, 2] < 0) and np.all(cell.SCENE_WALL_PARK[:, 2] < 0)
