"""The release: a brick placed within tolerance stays there after the gripper opens. Design 85
of the unseen split's 200 is where the old release (the grasp weld let go while the pads still
squeezed the brick) threw its last brick 716 mm up."""

import dataclasses

from bricklax import evaluation as ev
from bricklax.sim import designs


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
