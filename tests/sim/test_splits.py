"""The named design splits: their seeds, their distances from the training pool, and the brick
target overlap that says how much of a split the training walls already hold."""

import dataclasses

import numpy as np
import pytest

from bricklax.sim import designs
from bricklax.sim.designs import splits


@pytest.fixture(scope="module")
def pool():
    return designs.training_pool().designs


def test_the_test_split_is_the_unseen_split_as_it_always_was(pool):
    test = designs.unseen_split(20).designs
    again = designs.sample_designs(20, seed=10_000, exclude=pool).designs
    assert test == again
    assert splits.split_designs("test", 20).designs == test


@pytest.mark.parametrize("name", ["val", "fresh"])
def test_val_and_fresh_keep_their_distance_from_the_training_pool(pool, name):
    sample = splits.split_designs(name, 40)
    assert len(sample.designs) == 40
    assert [d.template for d in sample.designs[:4]] == ["linear", "curvilinear"] * 2
    assert splits.nearest_distance(sample.designs, pool).min() >= splits.MIN_DISTANCE
    # the draws that came too near were redrawn, so at this size some were rejected
    assert sample.rejected > 0


def test_val_keeps_its_distance_from_the_test_split_too(pool):
    val = splits.validation_split(40).designs
    test = designs.unseen_split(splits.TEST_REFERENCE_SIZE).designs
    assert splits.nearest_distance(val, test).min() >= splits.MIN_DISTANCE
    # and the plain test split does come nearer than that to the training pool
    assert splits.nearest_distance(test, pool).min() < splits.MIN_DISTANCE


def test_the_splits_differ_from_each_other():
    firsts = {name: splits.split_designs(name, 4).designs for name in splits.SPLITS}
    assert len({tuple(d.params.round(6)) for ds in firsts.values() for d in ds}) == 12


def test_nearest_distance_is_euclidean_in_the_normalised_space():
    a = designs.Design("linear", start=0.75, angle=0.0, spacing=0.012)
    b = dataclasses.replace(a, start=0.95)  # start spans [-1, 1] over [0.75, 0.95]
    assert splits.nearest_distance([a], [b])[0] == pytest.approx(2.0)
    assert splits.nearest_distance([a], [a, b])[0] == 0.0
    assert splits.nearest_distance([a], [])[0] == np.inf


def test_target_overlap_counts_bricks_matched_on_their_course():
    a = designs.Design("linear", start=0.85, angle=0.0, spacing=0.02)
    assert splits.target_overlap([a], [a]) == 1.0
    # 2 cm further out: every target moves 2 cm, beyond 10 mm
    assert splits.target_overlap([a], [dataclasses.replace(a, start=0.87)]) == 0.0
    # 5 mm further out: within 10 mm, same yaw
    assert splits.target_overlap([a], [dataclasses.replace(a, start=0.855)]) == 1.0
    # turned by 3 deg: the bricks near the anchor stay within 10 mm but not within 2 deg
    assert splits.target_overlap([a], [dataclasses.replace(a, angle=3.0)]) == 0.0
    # a wider gap moves every brick but the anchored middle ones along the wall
    wider = splits.target_overlap([a], [dataclasses.replace(a, spacing=0.028)])
    assert 0.0 < wider < 1.0


def test_an_unknown_split_is_one_line():
    with pytest.raises(ValueError, match="not one of test, val, fresh"):
        splits.split_designs("train", 4)
