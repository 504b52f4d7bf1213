"""The policies shipped in pretrained/: they load, and they place bricks on walls they never saw."""

import dataclasses
import json
from pathlib import Path

import pytest

from bricklax import evaluation as ev

PRETRAINED = Path(__file__).resolve().parents[1] / "pretrained"
CPU = PRETRAINED / "dagger_cpu"  # the default command's policy: the vision cell
EXACT = PRETRAINED / "dagger_exact"  # the exact cell
VISION = PRETRAINED / "dagger_vision"  # the vision preset's five-layer encoder on 32 px


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def test_the_default_policy_has_its_report_and_command():
    report = json.loads((CPU / "report.json").read_text())
    assert report["n_episodes"] == 3600 and report["split"] == "test"
    # the default preset's bar: at least 95% strict under the uncertainty it learnt under
    # (96.0%; settled strict 96.9%)
    assert report["success_rate_strict"] >= 0.95 and report["settled_success_rate_strict"] >= 0.96
    assert report["uncertainty"]["grasp_along"] == pytest.approx(0.02)
    policy = ev.load_policy(CPU)
    assert (policy.cameras, policy.image_size, policy.spec.encoder) == ("both", 24, "cnn3")
    assert "`python train.py --phase dagger`" in (CPU / "README.md").read_text()
    assert _size(CPU) < 10 * 2**20


def test_the_exact_policy_has_its_report_and_command():
    assert (EXACT / "config.json").exists()
    report = json.loads((EXACT / "report.json").read_text())
    assert report["n_episodes"] == 3600 and report["success_rate"] >= 0.72
    assert "python train.py --phase dagger --preset exact" in (EXACT / "README.md").read_text()
    assert _size(EXACT) < 10 * 2**20


@pytest.mark.slow
@pytest.mark.parametrize("seed", [11])
def test_the_exact_policy_places_bricks_on_unseen_walls(seed):
    """50 unseen episodes (10 designs of the test split its config.json names, 5 bricks each),
    with the evaluation env's full physics and settling: placed to the millimetre. A policy that
    only reaches the paper's 0.15 m (the paper-budget ones place 10% strict) fails here."""
    policy = ev.load_policy(EXACT)
    assert policy.trained_by == "dagger" and policy.image_size == 24
    env = dataclasses.replace(ev.EVAL_ENV, image_height=24, image_width=24)
    cfg = ev.EvalConfig(policy="trained", n_designs=10, episodes_per_design=5, worlds=50,
                        env=env, seed=seed, snapshots=0, **ev.split_of_policy(policy))
    assert cfg.train_designs_per_template == 100  # the unseen split excludes its training pool
    report = ev.evaluate(cfg, policy, ev.eval_designs(cfg), log=lambda s: None).report
    assert report["n_episodes"] == 50
    assert report["success_rate_strict"] >= 0.9, report["success_rate_strict"]
    assert report["position_error_m"]["median"] <= 0.005, report["position_error_m"]


def test_the_shipped_vision_policy_has_its_report_and_command():
    report = json.loads((VISION / "report.json").read_text())
    assert report["n_episodes"] == 3600 and report["success_rate_strict"] >= 0.95
    # the release leaves it where it was put (settled strict was 92.1% before the weld was
    # re-anchored where the brick sits in the jaws)
    assert report["settled_success_rate_strict"] >= 0.97
    assert report["uncertainty"]["grasp_along"] == pytest.approx(0.02)
    assert "python train.py --phase dagger --preset vision" in (VISION / "README.md").read_text()
    assert _size(VISION) < 10 * 2**20


def _vision_report(image: str, path: Path = VISION) -> dict:
    """50 unseen episodes (10 test designs, 5 bricks each) under the uncertainty the policy
    learnt under (the grasp offset, the cameras' noise), full physics and settling."""
    policy = ev.load_policy(path)
    assert policy.cameras == "both"
    size = policy.image_size
    cfg = ev.EvalConfig(policy="trained", n_designs=10, episodes_per_design=5, worlds=50,
                        seed=11, snapshots=0, image=image, **ev.split_of_policy(policy))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, image_height=size,
                                                           image_width=size))
    cfg = ev.resolve_uncertainty(cfg, ev.uncertainty_of_policy(policy))
    assert cfg.env.uncertainty.grasp and cfg.env.uncertainty.camera
    return ev.evaluate(cfg, policy, ev.eval_designs(cfg), log=lambda s: None).report


@pytest.mark.slow
def test_the_vision_policy_reads_its_image_to_place_the_offset_brick():
    """With the brick up to 20 mm / 3 deg off in the jaws the state cannot say where it is:
    the policy places it strict from its cameras, and fed blank images it cannot."""
    seen = _vision_report("rendered")
    assert seen["n_episodes"] == 50
    assert seen["success_rate_strict"] >= 0.9, seen["success_rate_strict"]
    blind = _vision_report("blank")
    assert blind["success_rate_strict"] <= seen["success_rate_strict"] - 0.5, (
        blind["success_rate_strict"], seen["success_rate_strict"])


@pytest.mark.slow
def test_the_default_policy_places_the_offset_brick_from_its_cameras():
    """The default command's policy under its uncertainty: strict from what its cameras see."""
    seen = _vision_report("rendered", CPU)
    assert seen["n_episodes"] == 50
    assert seen["success_rate_strict"] >= 0.9, seen["success_rate_strict"]
    assert seen["position_error_m"]["median"] <= 0.005, seen["position_error_m"]
