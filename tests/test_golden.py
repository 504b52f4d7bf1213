"""No behaviour change: a short fixed-seed DAgger run and an expert evaluation on the CPU give
the numbers recorded in tests/golden/golden.json (python tests/golden/make_golden.py), or on
another machine those of its own recording (golden_<name>.json: the same packages gave other
numbers on a 2-core AMD EPYC with AVX-512, golden_epyc_avx512.json), and the policy directory
written before the refactor still loads and acts as it did."""

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))

import golden  # noqa: E402

RTOL, ATOL = 1e-4, 1e-6
EXACT = {"episodes", "phase", "iteration", "dataset_size", "nonfinite", "n_designs",
         "n_episodes", "seed", "shape"}


def assert_close(got, want, where="", exact=False):
    """`got` equals `want` key by key: counts (and `exact` trees) exactly, floats within
    RTOL / ATOL, strings and None as they are."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), (where, sorted(got), sorted(want))
        for k in want:
            assert_close(got[k], want[k], f"{where}.{k}", exact or k in EXACT)
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            assert_close(g, w, f"{where}[{i}]", exact)
    elif isinstance(want, bool) or want is None or isinstance(want, str):
        assert got == want, (where, got, want)
    elif exact or isinstance(want, int):
        assert got == want, (where, got, want)
    elif math.isnan(want):
        assert math.isnan(got), (where, got)
    else:
        assert got == pytest.approx(want, rel=RTOL, abs=ATOL), (where, got, want)


def matches(got, want) -> bool:
    try:
        assert_close(got, want)
    except AssertionError:
        return False
    return True


@pytest.fixture(scope="module")
def got(tmp_path_factory):
    return golden.record(tmp_path_factory.mktemp("golden") / "run")


@pytest.fixture(scope="module")
def want(got):
    """This machine's recording: the one (golden.json, or another machine's
    golden_<name>.json) whose DAgger metrics rows this run reproduces, else golden.json, which
    the tests then fail against. Every test compares with that one recording."""
    recorded = [json.loads(path.read_text()) for path in golden.recordings()]
    for numbers in recorded:
        if matches(got["dagger"]["metrics"], numbers["dagger"]["metrics"]):
            return numbers
    return recorded[0]


def test_dagger_metrics_rows_are_the_golden_ones(got, want):
    assert_close(got["dagger"]["metrics"], want["dagger"]["metrics"], "metrics")


def test_dagger_parameters_are_the_golden_ones(got, want):
    assert_close(got["dagger"]["params"], want["dagger"]["params"], "params")
    assert_close(got["dagger"]["actions"], want["dagger"]["actions"], "actions")


def test_expert_evaluation_is_the_golden_one(got, want):
    assert_close(got["eval_expert"], want["eval_expert"], "eval")


def test_the_pre_refactor_policy_directory_loads_and_acts_the_same():
    from bricklax import evaluation as ev

    want = json.loads(golden.GOLDEN_JSON.read_text())
    policy = ev.load_policy(golden.GOLDEN_RUN)
    assert policy.image_size == golden.IMAGE and policy.trained_by == "dagger"
    kept = want.get("pre_refactor", want["dagger"])  # the run's numbers, if re-recorded since
    assert_close(golden.param_summary(policy.params), kept["params"], "params")
    np.testing.assert_allclose(golden.policy_actions(policy.params),
                               kept["actions"], rtol=RTOL, atol=ATOL)


def test_the_pre_refactor_run_config_reads_as_the_golden_config():
    """The golden run directory holds the dagger_config.json written before config.json: it
    reads back as the nested config tree, its training split included (an engine it
    predates reads as the default, "auto")."""
    from bricklax import evaluation as ev
    from bricklax.learn import dagger, rundir

    assert rundir.phase_config(golden.GOLDEN_RUN, "dagger", dagger.DaggerConfig) == (
        golden.dagger_config(engine="auto"))
    assert ev.split_of_run(golden.GOLDEN_RUN) == {"split_seed": 0,
                                                  "train_designs_per_template": 2}


def test_the_comparison_can_fail():
    """A changed number is caught (the test compares real numbers), and a run is matched to
    its own machine's recording only."""
    want = json.loads(golden.GOLDEN_JSON.read_text())
    bad = json.loads(json.dumps(want))
    bad["dagger"]["metrics"][-1]["loss"] *= 1.001
    with pytest.raises(AssertionError):
        assert_close(bad["dagger"]["metrics"], want["dagger"]["metrics"])
    bad["eval_expert"]["n_episodes"] += 1
    with pytest.raises(AssertionError):
        assert_close(bad["eval_expert"], want["eval_expert"])
    assert not matches(bad["dagger"]["metrics"], want["dagger"]["metrics"])
    recorded = [json.loads(path.read_text()) for path in golden.recordings()]
    for a, b in itertools.combinations(recorded, 2):  # each machine's recording is its own
        assert not matches(a["dagger"]["metrics"], b["dagger"]["metrics"])
