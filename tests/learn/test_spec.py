"""The policy spec: saved with the parameters, read back in one place, old metadata completed
from its run, and the one factory that builds the networks from it."""

import json

import jax
import numpy as np
import pytest

from bricklax import checkpoint
from bricklax.learn import dagger, networks, rundir
from bricklax.learn.spec import PolicySpec, TrainingSplit, of_training
from bricklax.learn.train_config import train_env
from bricklax.sim.env_config import DEFAULT_UNCERTAINTY, Uncertainty

SPEC = PolicySpec(image_size=32, cameras="both", tool_features=False,
                  first_conv="space_to_depth", encoder="cnn3", aux_dim=6,
                  uncertainty=DEFAULT_UNCERTAINTY, render=False, split=TrainingSplit(3, 7),
                  trained_by="dagger")


def _old_policy(path, **meta):
    """A policy directory as saved before its metadata held the whole spec."""
    with checkpoint.Checkpointer(path, max_to_keep=1) as c:
        c.save(0, {"params": {"w": np.zeros(2)}}, {"image_size": 16, "source": "dagger", **meta})


def test_the_spec_round_trips_through_json_and_the_policy_directory(tmp_path):
    assert PolicySpec.from_json(json.loads(json.dumps(SPEC.to_json()))) == SPEC
    rundir.save_policy(tmp_path, "dagger", {"w": np.ones(2)}, SPEC)
    params, spec = rundir.load_policy(tmp_path / "policy_dagger", "")
    assert spec == SPEC and spec.image_shape == (32, 32, 8)
    np.testing.assert_array_equal(params["w"], np.ones(2))
    # the phase that saves it is its source
    rundir.save_policy(tmp_path, "sac", {"w": np.ones(2)}, SPEC, baseline=True)
    assert rundir.load_policy(tmp_path / "policy_sac", "")[1].trained_by == "sac"


def test_old_metadata_reads_as_an_old_policy(tmp_path):
    _old_policy(tmp_path / "policy_dagger")
    _, spec = rundir.load_policy(tmp_path / "policy_dagger", "")
    assert spec == PolicySpec(image_size=16, trained_by="dagger")
    assert (spec.cameras, spec.tool_features, spec.first_conv, spec.encoder, spec.aux_dim) == (
        "static", True, "plain", "cnn5", 0)
    assert spec.uncertainty == Uncertainty() and spec.render and spec.split is None


def test_old_metadata_takes_the_rest_from_its_run(tmp_path):
    """The uncertainty, the render flag and the split of an old policy: its run's
    config.json next to it, else one shipped in the policy directory itself."""
    cfg = dagger.DaggerConfig(env=train_env(16, render=False, uncertainty=DEFAULT_UNCERTAINTY),
                              seed=4, designs_per_template=9)
    rundir.write_config(tmp_path, "dagger", cfg)
    _old_policy(tmp_path / "policy_dagger", cameras="static")
    _, spec = rundir.load_policy(tmp_path / "policy_dagger", "")
    assert spec.uncertainty == DEFAULT_UNCERTAINTY and not spec.render
    assert spec.split == TrainingSplit(4, 9)
    shipped = tmp_path / "shipped"
    _old_policy(shipped)
    (tmp_path / "config.json").rename(shipped / "config.json")
    _, spec = rundir.load_policy(shipped, "", run_dir=tmp_path / "elsewhere")
    assert spec.uncertainty == DEFAULT_UNCERTAINTY and spec.split == TrainingSplit(4, 9)
    # a spec in the metadata is the policy's own: the run is not read
    rundir.write_config(tmp_path, "dagger", cfg)
    rundir.save_policy(tmp_path, "dagger", {"w": np.zeros(2)}, PolicySpec(image_size=16))
    assert rundir.load_policy(tmp_path / "policy_dagger", "")[1].uncertainty == Uncertainty()


def test_a_training_config_gives_its_spec():
    cfg = dagger.DaggerConfig(env=train_env(24, cameras="wrist", uncertainty=DEFAULT_UNCERTAINTY),
                              seed=2, designs_per_template=5, tool_features=False,
                              aux_weight=0.5)
    spec = dagger.policy_spec(cfg)
    assert spec == of_training(cfg, "dagger", tool_features=False, aux_dim=6)
    assert (spec.image_size, spec.cameras, spec.split) == (24, "wrist", TrainingSplit(2, 5))
    assert spec.uncertainty == DEFAULT_UNCERTAINTY and spec.render


@pytest.mark.parametrize("bad", [{"cameras": "side"}, {"first_conv": "fft"}, {"aux_dim": -1},
                                 {"image_size": 8}, {"encoder": "resnet"}])
def test_a_bad_spec_is_refused(bad):
    with pytest.raises(ValueError, match="PolicySpec"):
        PolicySpec(**bad)


def test_the_factory_builds_the_networks_of_a_spec():
    spec = PolicySpec(image_size=16, tool_features=False, first_conv="space_to_depth",
                      encoder="cnn3")
    policy = networks.policy_module(spec)
    assert (policy.tool_features, policy.first_conv, policy.aux_dim, policy.encoder_name) == (
        False, "space_to_depth", 0, "cnn3")
    actor = networks.actor_module(spec, init_log_std=-3.0)
    assert (actor.tool_features, actor.first_conv, actor.init_log_std, actor.encoder_name) == (
        False, "space_to_depth", -3.0, "cnn3")
    critic = networks.critic_module(spec)
    assert (critic.first_conv, critic.encoder_name) == ("space_to_depth", "cnn3")
    # the actor's mean head is the spec's policy: the same parameters, the same mean
    key = jax.random.PRNGKey(0)
    params = networks.init_policy(key, spec.image_shape, module=policy)
    actor_params = networks.init_actor(key, spec.image_shape, module=actor, policy_params=params)
    obs = networks.dummy_observation(spec.image_shape)
    mean, _ = networks.apply_actor(actor_params, obs, actor)
    np.testing.assert_allclose(mean, networks.apply_policy(params, obs, policy, pre_tanh=True),
                               atol=1e-6)
    # the default spec is the classes' defaults
    assert networks.policy_module() == networks.PolicyNetwork()
    assert networks.actor_module() == networks.GaussianActor()
    assert networks.critic_module() == networks.TwinQ()
