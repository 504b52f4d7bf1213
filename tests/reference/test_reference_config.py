"""The reference's settings hold what it reads; from an EnvConfig they are built by one function
that refuses what the reference cannot honour."""

import dataclasses

import pytest

from bricklax.reference import PyBulletBrickEnv, ReferenceConfig, reference_config
from bricklax.reference import config as RC
from bricklax.sim.env_config import (
    AS_BUILT_UNCERTAINTY,
    DEFAULT_UNCERTAINTY,
    EnvConfig,
    Uncertainty,
)


def test_the_defaults_are_the_envs():
    env = EnvConfig()
    assert reference_config(env) == ReferenceConfig()
    assert all(getattr(ReferenceConfig(), name) == getattr(env, name) for name in RC.SHARED)
    assert set(RC.FIELDS) == {*RC.SHARED, "render_camera", "servo", "arm_visual"}


def test_the_shared_fields_and_the_render_flag_are_taken():
    grasp = Uncertainty(grasp_along=0.01)
    env = EnvConfig(image_height=16, image_width=24, max_steps=20, rest_speed=0.01,
                    collision_depth=0.002, substeps=4, render=False, uncertainty=grasp,
                    auto_reset=False, physics_dt=0.005)
    cfg = reference_config(env, servo="position")
    assert (cfg.image_height, cfg.image_width, cfg.max_steps, cfg.rest_speed) == (16, 24, 20, 0.01)
    assert (cfg.collision_depth, cfg.substeps, cfg.uncertainty) == (0.002, 4, grasp)
    assert not cfg.render_camera and cfg.servo == "position"
    assert reference_config(env, render_camera=True).render_camera


@pytest.mark.parametrize("field, value", [
    ("success", "strict"), ("reward", "precision"), ("cameras", "both"), ("engine", "native"),
    ("physics_dt", 0.01), ("settle_steps", 5), ("wall_contacts", "kinematic"),
    ("integrator", "euler"),
])
def test_what_it_cannot_honour_is_refused(field, value):
    env = dataclasses.replace(EnvConfig(), **{field: value})
    with pytest.raises(ValueError, match=f"env.{field} = ") as err:
        reference_config(env)
    assert len(str(err.value).splitlines()) == 1


def test_the_uncertainty_it_does_not_model_is_refused():
    with pytest.raises(ValueError, match="grasp offset only"):
        reference_config(EnvConfig(uncertainty=DEFAULT_UNCERTAINTY))
    with pytest.raises(ValueError, match="grasp offset only"):
        ReferenceConfig(uncertainty=dataclasses.replace(AS_BUILT_UNCERTAINTY, depth_noise=0.0,
                                                        depth_dropout=0.0, rgb_noise=0.0,
                                                        camera_jitter=0.0,
                                                        camera_jitter_deg=0.0))


def test_a_field_it_does_not_hold_is_refused():
    with pytest.raises(ValueError, match="not among the reference's own"):
        reference_config(EnvConfig(), max_steps=3)
    with pytest.raises(ValueError, match="ReferenceConfig has no success"):
        PyBulletBrickEnv(success="strict")
    with pytest.raises(ValueError, match="max_steps"):
        ReferenceConfig(max_steps=0)
