"""The policy shipped in pretrained/: it loads, and it places bricks on walls it never saw."""

import dataclasses
import json
from pathlib import Path

import pytest

from bricklax import evaluation as ev

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained" / "dagger_cpu"


def test_the_shipped_policy_has_its_report_and_command():
    assert (PRETRAINED / "config.json").exists()
    report = json.loads((PRETRAINED / "report.json").read_text())
    assert report["n_episodes"] == 3600 and report["success_rate"] >= 0.72
    assert "python train.py --phase dagger" in (PRETRAINED / "README.md").read_text()
    size = sum(f.stat().st_size for f in PRETRAINED.rglob("*") if f.is_file())
    assert size < 10 * 2**20


@pytest.mark.parametrize("seed", [11])
def test_the_shipped_policy_places_bricks_on_unseen_walls(seed):
    """Four unseen designs (of the split its config.json names), three bricks each, with the
    evaluation env's full physics and settling: most bricks placed at the paper's tolerance."""
    policy = ev.load_policy(PRETRAINED)
    assert policy.trained_by == "dagger" and policy.image_size == 24
    env = dataclasses.replace(ev.EVAL_ENV, image_height=24, image_width=24)
    cfg = ev.EvalConfig(policy="trained", n_designs=4, episodes_per_design=3, worlds=12,
                        env=env, seed=seed, snapshots=0, **ev.split_of_policy(policy))
    assert cfg.train_designs_per_template == 100  # the unseen split excludes its training pool
    result = ev.evaluate(cfg, policy, ev.eval_designs(cfg), log=lambda s: None)
    assert result.report["n_episodes"] == 12
    assert result.report["success_rate"] >= 0.5, result.report["success_rate"]
