"""A saved policy records the cameras its image held, and evaluation builds its env with them;
a policy saved before the record saw the static camera."""

import jax

from bricklax.evaluation import policy as P
from bricklax.learn import networks, rundir


def _saved(tmp_path, name, **meta):
    params = networks.init_policy(jax.random.PRNGKey(0), (16, 16, 8 if meta else 4))
    rundir.save_policy(tmp_path / name, "dagger", params, 16, **meta)
    return P.load_policy(tmp_path / name)


def test_a_policy_keeps_its_cameras(tmp_path):
    both = _saved(tmp_path, "both", cameras="both")
    assert both.cameras == "both" and both.image_size == 16
    assert _saved(tmp_path, "old").cameras == "static"
    assert rundir.inherited_settings(tmp_path / "both", {"image_size": 16, "cameras": "both"})[
        "env.cameras"] == "both"


def test_placeholder_params_fit_the_image_shape():
    shapes = jax.tree.map(lambda a: a.shape, P.placeholder_params((16, 16, 8)))
    want = jax.tree.map(lambda a: a.shape,
                        networks.init_policy(jax.random.PRNGKey(1), (16, 16, 8)))
    assert shapes == want
    assert jax.tree.map(lambda a: a.shape, P.placeholder_params(16)) == jax.tree.map(
        lambda a: a.shape, networks.init_policy(jax.random.PRNGKey(1), (16, 16, 4)))
