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
    """50 unseen episodes (10 designs of the test split its config.json names, 5 bricks each),
    with the evaluation env's full physics and settling: placed to the millimetre. A policy that
    only reaches the paper's 0.15 m (the paper-budget ones place 10% strict) fails here."""
    policy = ev.load_policy(PRETRAINED)
    assert policy.trained_by == "dagger" and policy.image_size == 24
    env = dataclasses.replace(ev.EVAL_ENV, image_height=24, image_width=24)
    cfg = ev.EvalConfig(policy="trained", n_designs=10, episodes_per_design=5, worlds=50,
                        env=env, seed=seed, snapshots=0, **ev.split_of_policy(policy))
    assert cfg.train_designs_per_template == 100  # the unseen split excludes its training pool
    report = ev.evaluate(cfg, policy, ev.eval_designs(cfg), log=lambda s: None).report
    assert report["n_episodes"] == 50
    assert report["success_rate_strict"] >= 0.9, report["success_rate_strict"]
    assert report["position_error_m"]["median"] <= 0.005, report["position_error_m"]
