"""The separating-axis penetration depth against MuJoCo's own box-box contacts."""

import mujoco
import numpy as np

from bricklax.sim import cell
from bricklax.sim.contact import box_penetration
from bricklax.sim.rotations import quat_to_matrix

HALF = 0.5 * np.asarray(cell.BRICK_SIZE)


def _two_bricks():
    size = " ".join(str(h) for h in HALF)
    xml = f"""
    <mujoco><worldbody>
      <body name="a"><freejoint/><geom name="a" type="box" size="{size}"/></body>
      <body name="b"><freejoint/><geom name="b" type="box" size="{size}"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    m.geom_margin[:] = 0.05  # report near misses too
    m.opt.gravity[:] = 0.0
    return m, mujoco.MjData(m)


def _random_quat(rng, scale):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-scale, scale)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def test_depth_matches_mujoco_box_box():
    m, d = _two_bricks()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        qa, qb = _random_quat(rng, 0.3), _random_quat(rng, 0.3)
        pa = np.zeros(3)
        pb = rng.uniform([-0.25, -0.13, -0.08], [0.25, 0.13, 0.08])
        d.qpos[:] = np.concatenate([pa, qa, pb, qb])
        mujoco.mj_forward(m, d)
        ours = float(box_penetration(pa, quat_to_matrix(qa), HALF, pb, quat_to_matrix(qb), HALF))
        if d.ncon == 0:
            assert ours < 0.0 + 1e-6  # MuJoCo sees no contact within its margin: apart
            continue
        theirs = -float(d.contact.dist[: d.ncon].min())
        if ours > 0.0 and theirs > 0.0:
            assert abs(ours - theirs) < 1e-3, (ours, theirs)  # measured: median 4e-9, max 4e-4
            checked += 1
    assert checked > 50


def test_known_configurations():
    eye = np.eye(3)
    # stacked exactly: touching faces, zero overlap
    top = np.array([0.0, 0.0, 2 * HALF[2]])
    assert abs(float(box_penetration(np.zeros(3), eye, HALF, top, eye, HALF))) < 1e-6
    # 1 cm into the brick below
    sunk = top - np.array([0.0, 0.0, 0.01])
    np.testing.assert_allclose(
        box_penetration(np.zeros(3), eye, HALF, sunk, eye, HALF), 0.01, atol=1e-6
    )
    # side by side with a 12 mm joint: 12 mm apart
    beside = np.array([2 * HALF[0] + 0.012, 0.0, 0.0])
    np.testing.assert_allclose(
        box_penetration(np.zeros(3), eye, HALF, beside, eye, HALF), -0.012, atol=1e-6
    )
    # batched over (4,) pairs
    pos = np.stack([top, sunk, beside, 10 * beside])
    out = np.asarray(
        box_penetration(
            np.zeros((4, 3)), np.tile(eye, (4, 1, 1)), HALF, pos, np.tile(eye, (4, 1, 1)), HALF
        )
    )
    assert out.shape == (4,) and out[1] > 0 > out[2] > out[3]
