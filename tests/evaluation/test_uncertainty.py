"""What an evaluation runs under: eval.py's --uncertainty and --offset-scale resolved into the
eval env, the policy's training uncertainty read from its run, and where the report goes."""

import json
from pathlib import Path

import numpy as np
import pytest

from bricklax import checkpoint
from bricklax import evaluation as ev
from bricklax.sim.env_config import DEFAULT_UNCERTAINTY, Uncertainty

TRAINED = Uncertainty(grasp_along=0.01, depth_noise=0.02)


@pytest.mark.parametrize("mode, want", [
    ("policy", TRAINED),
    ("none", Uncertainty()),
    ("default", DEFAULT_UNCERTAINTY),
])
def test_the_mode_chooses_the_ranges(mode, want):
    cfg = ev.resolve_uncertainty(ev.EvalConfig(uncertainty=mode), TRAINED)
    assert cfg.env.uncertainty == want
    # resolved once: a second call keeps it
    assert ev.resolve_uncertainty(cfg, Uncertainty()).env.uncertainty == want


def test_offset_scale_scales_the_grasp_only():
    cfg = ev.resolve_uncertainty(ev.EvalConfig(uncertainty="default", offset_scale=2.0), TRAINED)
    u = cfg.env.uncertainty
    assert (u.grasp_along, u.grasp_across, u.grasp_yaw_deg) == pytest.approx((0.04, 0.006, 6.0))
    assert u.depth_noise == DEFAULT_UNCERTAINTY.depth_noise
    zero = ev.resolve_uncertainty(ev.EvalConfig(uncertainty="default", offset_scale=0.0), TRAINED)
    assert not zero.env.uncertainty.grasp and zero.env.uncertainty.camera


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="uncertainty"):
        ev.EvalConfig(uncertainty="some")
    with pytest.raises(ValueError, match="offset_scale"):
        ev.EvalConfig(offset_scale=5.0)


def _run_dir(tmp_path: Path, env: dict) -> ev.Policy:
    """A policy saved before its metadata held its spec, in a run whose config.json's env is
    `env`: its spec is completed from the run."""
    (tmp_path / "config.json").write_text(json.dumps({"dagger": {"env": env}}))
    with checkpoint.Checkpointer(tmp_path / "policy_dagger", max_to_keep=1) as c:
        c.save(0, {"params": {"w": np.zeros(1)}}, {"image_size": 16, "source": "dagger"})
    return ev.load_policy(tmp_path)


def test_the_policy_run_says_what_it_learnt_under(tmp_path):
    policy = _run_dir(tmp_path, {"render": False, "uncertainty": {"grasp_along": 0.01,
                                                                  "depth_noise": 0.02}})
    assert ev.uncertainty_of_policy(policy) == TRAINED
    assert ev.trained_blind(policy)
    assert ev.uncertainty_of_policy(ev.Policy("expert")) == Uncertainty()
    assert not ev.trained_blind(ev.Policy("expert"))


def test_a_run_without_the_group_is_exact(tmp_path):
    policy = _run_dir(tmp_path, {"render": True})
    assert ev.uncertainty_of_policy(policy) == Uncertainty()
    assert not ev.trained_blind(policy)


def test_the_report_name_says_the_sweep(tmp_path):
    policy = ev.Policy("expert")
    name = ev.default_out(ev.EvalConfig(policy="expert", uncertainty="default",
                                        offset_scale=2.0), policy, None).name
    assert name == "report_uncertainty_default_offset_2.json"
    assert ev.default_out(ev.EvalConfig(policy="expert"), policy, None).name == "report.json"
