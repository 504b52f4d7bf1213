import math

import numpy as np
import pytest

from bricklax.sim import reward
from bricklax.sim.rotations import (
    matrix_to_quat,
    quat_from_axis_angle,
    quat_from_yaw,
    quat_mul,
    quat_to_matrix,
    quat_to_rotvec,
    quat_to_rpy,
    rpy_to_quat,
)

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _err(offset, axis=(0.0, 0.0, 1.0), angle_deg=0.0, target_yaw=0.3):
    target_pos = np.array([0.9, 0.2, 0.0295])
    target_quat = np.asarray(quat_from_yaw(target_yaw))
    # rotate about the target's own axis: q = q_t * q_delta
    delta = np.asarray(quat_from_axis_angle(np.array(axis), math.radians(angle_deg)))
    quat = np.asarray(quat_mul(target_quat, delta))
    return reward.placement_error(target_pos + np.asarray(offset), quat, target_pos, target_quat)


def test_success_thresholds_match_the_paper():
    # 0.1 m and 5 deg off: a success; 0.2 m or 8 deg: not
    assert bool(reward.is_success(_err([0.1, 0.0, 0.0], angle_deg=5.0)))
    assert not bool(reward.is_success(_err([0.2, 0.0, 0.0])))
    assert not bool(reward.is_success(_err([0.0, 0.0, 0.0], angle_deg=8.0)))
    assert not bool(reward.is_success(_err([0.0, 0.0, 0.0], axis=(1, 0, 0), angle_deg=8.0)))
    assert bool(reward.is_success(_err([0.0, 0.0, 0.14], axis=(0, 1, 0), angle_deg=6.9)))


def test_strict_success():
    assert bool(reward.is_strict_success(_err([0.006, 0.005, 0.0], angle_deg=1.5)))
    assert not bool(reward.is_strict_success(_err([0.011, 0.0, 0.0])))
    assert not bool(reward.is_strict_success(_err([0.0, 0.0, 0.0], angle_deg=2.5)))


def test_per_axis_errors_are_about_the_target_axes():
    err = _err([0.0, 0.0, 0.0], axis=(1, 0, 0), angle_deg=10.0)
    np.testing.assert_allclose(np.asarray(err.angles), [math.radians(10.0), 0.0, 0.0], atol=1e-6)
    err = _err([0.0, 0.0, 0.0], axis=(0, 1, 0), angle_deg=-4.0)
    np.testing.assert_allclose(np.asarray(err.angles), [0.0, math.radians(4.0), 0.0], atol=1e-6)


def test_half_turns_give_the_same_brick():
    err = _err([0.0, 0.0, 0.0], angle_deg=178.0)
    np.testing.assert_allclose(np.asarray(err.angles), [0.0, 0.0, math.radians(2.0)], atol=1e-5)
    # upside down (half turn about x) and then 3 deg about the vertical: 3 deg about z
    flipped = _err([0.0, 0.0, 0.0], axis=(1, 0, 0), angle_deg=180.0)
    np.testing.assert_allclose(np.asarray(flipped.angles), 0.0, atol=1e-5)
    assert bool(reward.is_strict_success(flipped))
    # 90 deg about z is no symmetry of a 230 x 113 brick
    assert not bool(reward.is_success(_err([0.0, 0.0, 0.0], angle_deg=90.0)))


def test_shaped_reward_hand_computed():
    # 0.1 m off, 5 deg about z: r = -0.1 + 0.5 * (-(1 - exp(-0.0872665 / 0.35)))
    err = _err([0.06, 0.08, 0.0], angle_deg=5.0)
    z = -(1.0 - math.exp(-math.radians(5.0) / 0.35))
    assert float(reward.shaped_reward(err)) == pytest.approx(-0.1 + 0.5 * z, abs=1e-6)
    # the +1 is paid on the placing step only (in tolerance and at rest), not for hovering
    placed = reward.is_success(err)
    assert float(reward.placement_reward(err, placed)) == pytest.approx(-0.1 + 0.5 * z + 1.0,
                                                                        abs=1e-6)
    assert float(reward.placement_reward(err, False)) == pytest.approx(-0.1 + 0.5 * z, abs=1e-6)
    # 0.2 m off, 3 deg about x and nothing else: r = -0.2 + 0.5 * X, no bonus
    err = _err([0.0, 0.2, 0.0], axis=(1, 0, 0), angle_deg=3.0)
    x = -(1.0 - math.exp(-math.radians(3.0) / 0.35))
    assert not bool(reward.is_success(err))
    assert float(reward.placement_reward(err, False)) == pytest.approx(-0.2 + 0.5 * x, abs=1e-6)
    # perfect placement: 0 shaped, +1 bonus
    assert float(reward.placement_reward(_err([0.0, 0.0, 0.0]), True)) == pytest.approx(
        1.0, abs=1e-6
    )


def test_reward_is_batched():
    pos = np.zeros((5, 3))
    quats = np.tile(IDENTITY, (5, 1))
    offsets = np.outer(np.arange(5) * 0.04, [1.0, 0.0, 0.0])
    err = reward.placement_error(pos + offsets, quats, pos, quats)
    shaped = np.asarray(reward.shaped_reward(err))
    np.testing.assert_allclose(shaped, -np.arange(5) * 0.04, atol=1e-6)
    assert np.asarray(reward.is_success(err)).tolist() == [True, True, True, True, False]


def test_rotation_round_trips():
    rng = np.random.default_rng(0)
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(64, 3))
    q = np.asarray(rpy_to_quat(rpy))
    np.testing.assert_allclose(np.asarray(quat_to_rpy(q)), rpy, atol=1e-5)
    q_back = np.asarray(matrix_to_quat(quat_to_matrix(q)))
    q_sign = np.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(q_back, q_sign, atol=1e-5)
    axis = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(np.asarray(quat_to_rotvec(quat_from_axis_angle(axis, 0.7))),
                               0.7 * axis, atol=1e-6)
    np.testing.assert_allclose(np.asarray(quat_to_rotvec(IDENTITY)), 0.0, atol=1e-12)


def test_precision_reward_adds_a_steep_nonpositive_term():
    err = reward.PlacementError(np.array([0.0, 0.005, 0.02, 0.5]), np.zeros((4, 3)))
    placed = np.array([True, False, False, False])
    paper = np.asarray(reward.step_reward(err, placed, "paper"))
    precise = np.asarray(reward.step_reward(err, placed, "precision"))
    np.testing.assert_allclose(paper, np.asarray(reward.placement_reward(err, placed)))
    extra = precise - paper
    np.testing.assert_allclose(extra, -(1 - np.exp(-np.array([0, 0.005, 0.02, 0.5]) / 0.02)),
                               rtol=1e-6, atol=1e-7)
    assert extra[0] == 0 and np.all(extra <= 0)
    # near the mark 5 mm cost 0.22 more than the paper's 0.005
    assert extra[1] < -0.2
    with pytest.raises(ValueError, match="reward"):
        reward.step_reward(err, placed, "dense")
