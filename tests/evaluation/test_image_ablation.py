"""The image ablation of eval.py (`--image rendered|blank|shuffled`): what the policy is fed."""

import jax.numpy as jnp
import numpy as np
import pytest

from bricklax import evaluation as ev
from bricklax.evaluation import mjx_runner


def test_blank_and_shuffled_change_only_the_images():
    images = jnp.arange(3 * 2 * 2 * 4, dtype=jnp.uint8).reshape(3, 2, 2, 4)
    obs = {"image": images, "state": jnp.ones((3, 17))}
    assert mjx_runner.ablate_image(obs, "rendered") is obs
    blank = mjx_runner.ablate_image(obs, "blank")
    assert blank["image"].dtype == jnp.uint8 and not np.any(np.asarray(blank["image"]))
    shuffled = mjx_runner.ablate_image(obs, "shuffled")
    # each world sees the previous world's image (world 0 the last's): never its own
    np.testing.assert_array_equal(shuffled["image"][1], images[0])
    np.testing.assert_array_equal(shuffled["image"][0], images[2])
    for out in (blank, shuffled):
        np.testing.assert_array_equal(out["state"], obs["state"])


def test_the_image_choice_is_validated_in_one_line():
    with pytest.raises(ValueError, match="image = 'noise' is not one of rendered, blank, "
                                         "shuffled"):
        ev.EvalConfig(image="noise")
    with pytest.raises(ValueError, match="needs the mjx backend"):
        ev.EvalConfig(image="shuffled", backend="pybullet")
    assert ev.EvalConfig(image="blank", backend="pybullet").image == "blank"
