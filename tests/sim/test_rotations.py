"""The geometry layer serves NumPy and JAX alike: the same formula in either namespace, and the
names kept elsewhere are the same functions."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from bricklax.sim import designs, grasp
from bricklax.sim import rotations as R


@pytest.fixture(scope="module")
def quats():
    q = np.random.default_rng(0).normal(size=(32, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


ONE_ARG = ("quat_conjugate", "quat_normalize", "quat_yaw", "z_quat_yaw", "quat_to_rotvec",
           "quat_to_matrix", "quat_to_rpy")


@pytest.mark.parametrize("name", ONE_ARG)
def test_numpy_stays_numpy_float64_and_agrees_with_jax(name, quats):
    f = getattr(R, name)
    got = f(quats, np)
    assert isinstance(got, np.ndarray) and got.dtype == np.float64
    want = f(jnp.asarray(quats, jnp.float32))
    assert isinstance(want, jax.Array) and want.dtype == jnp.float32
    np.testing.assert_allclose(got, np.asarray(want), atol=2e-6)


def test_numpy_matrices_round_trip_and_match_mujoco(quats):
    mats = R.quat_to_matrix(quats, np)
    for q, m in zip(quats, mats, strict=True):
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q)
        np.testing.assert_allclose(m.ravel(), ref, atol=1e-15)
    back = R.matrix_to_quat(mats, np)
    np.testing.assert_allclose(back, np.where(quats[:, :1] < 0, -quats, quats), atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jit(R.matrix_to_quat)(mats.astype(np.float32))),
                               back, atol=2e-6)


def test_yaws(quats):
    yaw = np.linspace(-3.0, 3.0, 13)
    q = R.quat_from_yaw(yaw, np)
    np.testing.assert_allclose(R.z_quat_yaw(q, np), yaw, atol=1e-12)
    np.testing.assert_allclose(R.quat_yaw(q, np), yaw, atol=1e-12)
    np.testing.assert_array_equal(R.quat_yaw(quats, np), R.quat_to_rpy(quats, np)[:, 2])
    np.testing.assert_allclose(R.matrix_yaw(R.quat_to_matrix(quats, np), np),
                               R.quat_yaw(quats, np), atol=1e-12)
    # the designs' name is the same function, NumPy by default
    np.testing.assert_array_equal(designs.yaw_to_quat(yaw), q)
    np.testing.assert_array_equal(np.asarray(designs.yaw_to_quat(jnp.asarray(yaw), jnp)),
                                  np.asarray(R.quat_from_yaw(jnp.asarray(yaw))))


def test_rpy_axis_angle_and_product_in_numpy(quats):
    rpy = np.array([0.3, -0.2, 1.1])
    q = R.rpy_to_quat(rpy, np)
    assert q.dtype == np.float64
    np.testing.assert_allclose(R.quat_to_rpy(q, np), rpy, atol=1e-12)
    ref = np.zeros(4)
    mujoco.mju_mulQuat(ref, quats[0], quats[1])
    np.testing.assert_allclose(R.quat_mul(quats[0], quats[1], np), ref, atol=1e-15)
    axis = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(R.quat_to_rotvec(R.quat_from_axis_angle(axis, 0.7, np), np),
                               0.7 * axis, atol=1e-12)


def test_relative_pose_inverts_the_composition(quats):
    frame_pos, pos = np.array([0.3, -0.1, 0.9]), np.array([0.32, -0.05, 0.86])
    rel_pos, rel_quat = R.relative_pose(frame_pos, quats[0], pos, quats[1], np)
    assert rel_pos.dtype == rel_quat.dtype == np.float64
    back_pos, back_quat = grasp.brick_at(frame_pos, quats[0],
                                         np.concatenate([rel_pos, rel_quat]))
    np.testing.assert_allclose(np.asarray(back_pos), pos, atol=1e-6)
    np.testing.assert_allclose(np.asarray(back_quat), quats[1], atol=1e-6)
    # grasp.offset_of is the relative pose, in either namespace
    offset = grasp.offset_of(frame_pos, quats[0], pos, quats[1], np)
    np.testing.assert_array_equal(offset, np.concatenate([rel_pos, rel_quat]))
    np.testing.assert_allclose(np.asarray(grasp.offset_of(frame_pos, quats[0], pos, quats[1])),
                               offset, atol=1e-6)
