"""Paired comparisons: the paired difference by hand, the per-episode file beside a report, and
two reports refused where their episodes differ."""

import dataclasses
import json
import math

import jax
import numpy as np
import pytest

import eval as eval_cli
from bricklax import checkpoint
from bricklax import evaluation as ev
from bricklax.evaluation import cases, paired
from bricklax.sim.env_config import Uncertainty

CFG = ev.EvalConfig(policy="expert", n_designs=2, episodes_per_design=2, seed=3)


def test_paired_difference_by_hand():
    p = ev.paired_difference([1, 1, 0, 0], [1, 0, 1, 1])
    # d = (0, -1, 1, 1): mean 0.25, sample variance 2.75 / 3
    assert p["mean"] == pytest.approx(0.25)
    assert p["se"] == pytest.approx(math.sqrt(2.75 / 3) / 2)
    # var(a) = var(b) = 1/3 and 1/4 (ddof 1): sqrt((1/3 + 1/4) / 4)
    assert p["unpaired_se"] == pytest.approx(math.sqrt((1 / 3 + 1 / 4) / 4))
    assert p["n"] == 4 and p["flipped_to_fail"] == 1 and p["flipped_to_ok"] == 2


def test_paired_se_is_far_below_the_unpaired_one_when_the_failures_coincide():
    """B fails where A fails, except two episodes it now places: 50% -> 52% over 100."""
    a = np.zeros(100)
    a[:50] = 1.0
    b = a.copy()
    b[50:52] = 1.0
    p = ev.paired_difference(a, b)
    assert p["mean"] == pytest.approx(0.02)
    assert p["se"] == pytest.approx(math.sqrt((2 * 0.98**2 + 98 * 0.02**2) / 99) / 10)  # 0.014
    unpaired = math.sqrt((0.25 + 0.52 * 0.48) * 100 / 99 / 100)  # 0.071
    assert p["unpaired_se"] == pytest.approx(unpaired)
    assert p["se"] < p["unpaired_se"] / 5
    assert (p["flipped_to_fail"], p["flipped_to_ok"]) == (0, 2)
    same = ev.paired_difference(a, a)
    assert same["mean"] == 0.0 and same["se"] == 0.0


def test_paired_difference_leaves_out_nan_and_checks_shapes():
    p = ev.paired_difference([1.0, np.nan, 0.0], [1.0, 1.0, 1.0])  # PyBullet: no settling
    assert p["n"] == 2 and p["mean"] == pytest.approx(0.5) and p["flipped_to_ok"] == 1
    assert ev.paired_difference([np.nan], [1.0])["mean"] is None
    with pytest.raises(ValueError, match="same episodes"):
        ev.paired_difference([1, 0], [1, 0, 1])


def _episodes(cfg, strict):
    d, b = ev.episode_cases(cfg.n_designs, cfg.episodes_per_design, cfg.seed)
    metrics = {f: np.ones(len(d)) for f in ev.EPISODE_FIELDS}
    metrics["strict_success"] = np.asarray(strict, float)
    metrics["position_error"] = np.linspace(1e-3, 2e-3, len(d)) * (1 + metrics["strict_success"])
    return ev.Episodes(d, b, metrics, np.zeros((len(d), 1)), {})


def _saved(tmp_path, name, cfg, strict, table_edit=None):
    """A saved report with its per-episode file, as eval.py writes them (no episodes run)."""
    designs = ev.eval_designs(cfg)
    table = ev.episode_table(cfg, designs, _episodes(cfg, strict))
    if table_edit:
        table_edit(table)
    out = tmp_path / name / "report.json"
    out.parent.mkdir()
    paired.write_episodes(ev.episodes_path(out), table)
    checkpoint.save_json(out, {"episodes_file": ev.episodes_path(out).name,
                               "episode_key": ev.episode_key(cfg, designs)})
    return out


def test_pair_reports_of_the_same_episodes(tmp_path):
    a = _saved(tmp_path, "a", CFG, [1, 1, 0, 0])
    _saved(tmp_path, "b", CFG, [1, 0, 1, 1])
    got = ev.pair_reports(a, tmp_path / "b")  # a report file or its directory
    assert got["n"] == 4 and set(got["rates"]) == {"success", "strict", "settled strict"}
    assert got["rates"]["strict"]["mean"] == pytest.approx(0.25)
    assert got["rates"]["success"]["se"] == 0.0
    pos = got["medians"]["position_error_m"]
    assert pos["diff"] == pytest.approx(pos["b"] - pos["a"])
    text = ev.format_paired(got)
    print(text)
    assert "paired, B - A over 4 episodes" in text
    assert "strict          +25.00 points (SE 47.87, +0.5 SE" in text
    assert "flipped 1 -> fail, 2 -> ok" in text and "not paired" in text  # the medians' note


def test_pair_reports_refuses_other_episodes(tmp_path):
    a = _saved(tmp_path, "a", CFG, [1, 1, 0, 0])
    cases = {
        "seed": (dataclasses.replace(CFG, seed=4), None, "seed 3 vs 4"),
        "split": (dataclasses.replace(CFG, split="val"), None, "split test vs val"),
        "designs": (dataclasses.replace(CFG, n_designs=4, episodes_per_design=1), None,
                    "n_designs 2 vs 4"),
        "offsets": (dataclasses.replace(CFG, env=dataclasses.replace(
            CFG.env, uncertainty=Uncertainty(grasp_along=0.01))), None,
            "uncertainty.grasp_along 0.0 vs 0.01"),
        "bricks": (CFG, lambda t: t["brick"].__setitem__(0, 17),
                   "the bricks differ at 1 of 4 episodes (first: episode 0)"),
        "keys": (CFG, lambda t: t["reset_key"].__setitem__(3, 0),
                 "the reset keys differ at 1 of 4 episodes (first: episode 3)"),
    }
    for name, (cfg, edit, expected) in cases.items():
        b = _saved(tmp_path, name, cfg, [1] * (cfg.n_designs * cfg.episodes_per_design), edit)
        with pytest.raises(ValueError, match="not on the same episodes") as exc:
            ev.pair_reports(a, b)
        assert expected in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
        assert ev.paired_block(a, b).startswith("not paired: A and B are not on the same")


def test_a_report_without_episodes_is_not_paired(tmp_path):
    a = _saved(tmp_path, "a", CFG, [1, 1, 0, 0])
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"n_episodes": 4}))  # a report written before the file
    assert ev.paired_block(a, old) == (
        f"not paired: B ({old}) has no per-episode outcomes: re-run eval.py to pair")
    old.write_text(json.dumps({"partial": True, "episodes_file": "x.npz"}))
    assert "partial report" in ev.paired_block(old, a)
    np.savez(ev.episodes_path(a), design=np.zeros(4))
    assert "is not a per-episode file (missing brick, template" in ev.paired_block(a, a)
    ev.episodes_path(a).write_text("not an npz")
    assert "is not a per-episode file" in ev.paired_block(a, a)
    ev.episodes_path(a).unlink()
    assert "is missing: re-run eval.py to pair" in ev.paired_block(a, a)


def test_whole_wall_keys_are_the_runners():
    """Whole walls draw brick k of chunk c from split(fold_in(PRNGKey(seed), c * 18 + k))[0],
    split once per world of the chunk."""
    keys = cases.wall_reset_keys(5, 3, 2)
    assert keys.shape == (2, 18, 2, 2)
    k_reset = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(5), 1 * 18 + 7))[0]
    np.testing.assert_array_equal(keys[1, 7], np.asarray(jax.random.split(k_reset, 2)))


FLAGS = ["--policy", "expert", "--unseen", "2", "--episodes-per-design", "2", "--worlds", "4",
         "--image-size", "16", "--seed", "3", "--snapshots", "0"]


@pytest.mark.slow
def test_same_seed_twice_gives_the_same_episodes_and_compare_pairs_them(tmp_path, capsys):
    """The expert's 4 episodes through eval.py, twice: the same keys and outcomes, which
    --compare pairs (the round trip of the report-writing path)."""
    outs = [tmp_path / name / "report.json" for name in ("a", "b")]
    for out in outs:
        assert eval_cli.main([*FLAGS, "--out", str(out)]) == 0
    report = json.loads(outs[0].read_text())
    assert set(ev.REPORT_KEYS) | set(ev.PAIRING_KEYS) == set(report)
    assert report["episodes_file"] == "report_episodes.npz"
    assert report["episode_key"] == {
        "split": "test", "split_seed": 0, "seed": 3, "n_designs": 2, "episodes_per_design": 2,
        "full_wall": False, "uncertainty": report["uncertainty"]}
    a, b = (ev.load_episodes(ev.episodes_path(out)) for out in outs)
    assert set(a) == set(paired.KEY_FIELDS) | set(paired.OUTCOME_FIELDS)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the keys are the runner's: every episode's reset key in (design, brick) order
    np.testing.assert_array_equal(a["reset_key"], ev.episode_keys(3, 4))
    assert a["strict_success"].mean() == report["success_rate_strict"]
    assert np.median(a["position_error"]) == report["position_error_m"]["median"]
    capsys.readouterr()
    assert eval_cli.main(["--compare", str(outs[0]), str(outs[1].parent)]) == 0
    text = capsys.readouterr().out
    assert "linear success" in text and "paired, B - A over 4 episodes" in text
    assert "strict          +0.00 points (SE 0: no episode flipped)" in text
