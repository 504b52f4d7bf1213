"""Image ablations one camera at a time: `--image wrist=shuffled` and its parsing."""

import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.evaluation.config import EvalConfig, parse_image
from bricklax.evaluation.mjx_runner import ablate_image


def test_parse_image():
    assert parse_image("shuffled") == {"static": "shuffled", "wrist": "shuffled"}
    assert parse_image("wrist=shuffled") == {"static": "rendered", "wrist": "shuffled"}
    assert parse_image("static=blank,wrist=shuffled") == {"static": "blank",
                                                           "wrist": "shuffled"}
    for bad in ("noise", "wrist=noise", "top=shuffled", "wrist"):
        with pytest.raises(ValueError):
            parse_image(bad)
    with pytest.raises(ValueError, match="image"):
        EvalConfig(image="elbow=blank")


def test_ablate_image_touches_one_camera():
    image = jnp.asarray(np.arange(3 * 2 * 2 * 8).reshape(3, 2, 2, 8), jnp.uint8)
    obs = {"image": image, "state": jnp.zeros((3, 17))}
    both = ("static", "wrist")
    out = np.asarray(ablate_image(obs, "wrist=shuffled", both)["image"])
    np.testing.assert_array_equal(out[..., :4], np.asarray(image)[..., :4])
    np.testing.assert_array_equal(out[..., 4:], np.roll(np.asarray(image)[..., 4:], 1, axis=0))
    out = np.asarray(ablate_image(obs, "static=blank", both)["image"])
    assert not out[..., :4].any()
    np.testing.assert_array_equal(out[..., 4:], np.asarray(image)[..., 4:])
    # all cameras, as before
    out = np.asarray(ablate_image(obs, "shuffled", both)["image"])
    np.testing.assert_array_equal(out, np.roll(np.asarray(image), 1, axis=0))
    assert ablate_image(obs, "rendered", both) is obs
    # a camera the policy's image does not hold
    with pytest.raises(ValueError, match="wrist"):
        ablate_image({"image": image[..., :4], "state": obs["state"]}, "wrist=shuffled",
                     ("static",))
