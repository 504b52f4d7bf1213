"""The release: a brick placed within tolerance stays there after the gripper opens. Design 85
of the unseen split's 200 is where the old release (the grasp weld let go while the pads still
squeezed the brick) threw its last brick 716 mm up."""

import dataclasses

import numpy as np
import pytest

from bricklax import evaluation as ev
from bricklax.sim import designs


@pytest.mark.slow
def test_every_brick_of_a_wall_that_used_to_throw_one_stays_where_it_was_put():
    wall = designs.unseen_split(200).designs[85]
    env = dataclasses.replace(ev.EVAL_ENV, image_height=16, image_width=16)
    cfg = ev.EvalConfig(policy="expert", worlds=18, snapshots=0, env=env, split="file")
    report = ev.evaluate(cfg, ev.Policy("expert"), [wall], log=lambda s: None).report
    assert report["n_episodes"] == 18
    assert report["success_rate_strict"] == 1.0
    assert report["settled_success_rate_strict"] == 1.0, report["settled_success_rate_strict"]
    assert report["settle_rise_m"]["max"] < 0.005, report["settle_rise_m"]
    assert report["still_moving_rate"] == 0.0


@pytest.mark.slow
def test_an_offset_brick_is_not_twisted_by_the_release():
    """Under a yaw offset the pads press on a brick that sits turned in the jaws, so it rests a
    little off the weld's drawn pose; the weld re-anchored where the brick is as the release
    begins keeps the opening pads from pulling it back (it turned by 0.9 deg median, up to
    1.2 deg, before)."""
    from bricklax.evaluation import mjx_runner
    from bricklax.sim.env_config import Uncertainty

    wall = designs.unseen_split(200).designs[85]
    env = dataclasses.replace(ev.EVAL_ENV, image_height=16, image_width=16,
                              uncertainty=Uncertainty(grasp_yaw_deg=3.0))
    cfg = ev.EvalConfig(policy="expert", worlds=18, snapshots=0, env=env, split="file",
                        uncertainty="env")
    episodes, _, _ = mjx_runner.run_mjx(cfg, ev.Policy("expert"), [wall], log=lambda s: None)
    m = episodes.metrics
    assert (m["strict_success"] == 1.0).all() and (m["settled_strict_success"] == 1.0).all()
    twist = np.abs(m["settled_angle_error_deg"] - m["angle_error_deg"])
    assert twist.max() < 0.3, twist
