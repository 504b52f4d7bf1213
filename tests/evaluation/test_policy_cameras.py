"""A saved policy records the cameras its image held, and evaluation builds its env with them;
a policy saved before the record saw the static camera."""

import jax

from bricklax import checkpoint
from bricklax.evaluation import policy as P
from bricklax.learn import networks, rundir
from bricklax.learn.spec import PolicySpec


def _saved(tmp_path, name, spec=None):
    """A policy saved with `spec`, or (None) as one saved before its metadata held a spec."""
    params = networks.init_policy(jax.random.PRNGKey(0), (16, 16, 8 if spec else 4))
    if spec is not None:
        rundir.save_policy(tmp_path / name, "dagger", params, spec)
    else:
        with checkpoint.Checkpointer(tmp_path / name, max_to_keep=1) as c:
            c.save(0, {"params": params}, {"image_size": 16, "source": "dagger"})
    return P.load_policy(tmp_path / name)


def test_a_policy_keeps_its_cameras(tmp_path):
    both = _saved(tmp_path, "both", PolicySpec(image_size=16, cameras="both"))
    assert both.cameras == "both" and both.image_size == 16
    assert _saved(tmp_path, "old").cameras == "static"
    assert rundir.inherited_settings(tmp_path / "both", both.spec)["env.cameras"] == "both"


def test_placeholder_params_fit_the_image_shape():
    shapes = jax.tree.map(lambda a: a.shape, P.placeholder_params((16, 16, 8)))
    want = jax.tree.map(lambda a: a.shape,
                        networks.init_policy(jax.random.PRNGKey(1), (16, 16, 8)))
    assert shapes == want
    assert jax.tree.map(lambda a: a.shape, P.placeholder_params(16)) == jax.tree.map(
        lambda a: a.shape, networks.init_policy(jax.random.PRNGKey(1), (16, 16, 4)))
