"""The observation / action contract: one normalisation for the MJX and the NumPy side."""

import jax.numpy as jnp
import numpy as np

from bricklax.learn import networks
from bricklax.reference import pybullet_env as P
from bricklax.sim import cell, contract


def test_normalisation_round_trips_and_agrees_between_numpy_and_jax():
    q = np.random.default_rng(0).uniform(cell.JOINT_LOWER, cell.JOINT_UPPER, (20, 6))
    a_np = contract.normalize_joints(q, xp=np)
    a_jx = np.asarray(contract.normalize_joints(jnp.asarray(q, jnp.float32)))
    assert a_np.dtype == np.float64 and np.all(np.abs(a_np) <= 1.0)
    np.testing.assert_allclose(a_jx, a_np, atol=1e-6)
    np.testing.assert_allclose(contract.denormalize_joints(a_np, xp=np), q, atol=1e-12)
    np.testing.assert_array_equal(contract.normalize_joints(cell.JOINT_LOWER, xp=np), -1.0)
    np.testing.assert_array_equal(contract.normalize_joints(cell.JOINT_UPPER, xp=np), 1.0)
    # an action past the ranges is clipped to them; a state is read as it is
    np.testing.assert_allclose(contract.denormalize_joints(np.full(6, 1.5), xp=np),
                               cell.JOINT_UPPER)
    assert np.all(contract.denormalize_joints(np.full(6, 1.5), xp=np, clip=False)
                  > cell.JOINT_UPPER)


def test_every_side_uses_the_contract():
    assert contract.normalize_joints is contract.normalize_joints
    assert contract.STATE_DIM == networks.STATE_DIM == contract.STATE_DIM == 17
    assert networks.CONTROL_DT == contract.CONTROL_DT
    np.testing.assert_array_equal(networks.ACTION_STEP, contract.ACTION_STEP)
    q = np.array([0.3, -0.2, 0.5, 1.0, -1.2, 3.0])
    np.testing.assert_array_equal(P.normalize_joints(q), contract.normalize_joints(q, xp=np))
    # the state's slices tile it
    parts = (contract.JOINTS, contract.TARGET_POS, contract.TARGET_RPY, contract.DESIGN)
    assert [s.start for s in parts] == [0, 6, 9, 12] and contract.DESIGN.stop == 17
