"""No behaviour change: a short fixed-seed DAgger run and an expert evaluation on the CPU give
the numbers recorded for this machine: the recording whose "machine" is this machine's identity
(golden.machine_identity(): the CPU's model and whether it has AVX-512; golden_epyc_avx512.json
is a 2-core AMD EPYC with AVX-512, where the same packages gave other numbers), else the default
tests/golden/golden.json (python tests/golden/make_golden.py [--as NAME]); and the policy
directory written before the refactor still loads and acts as it did. The tests that run the
golden run are marked slow."""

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
def want():
    """This machine's recording (golden.recording_for), with what to say where it fails."""
    identity = golden.machine_identity()
    path, numbers, mine = golden.recording_for(identity)
    if mine:
        note = f"compared with {path.name}, this machine's ({golden.describe(identity)})"
    else:
        note = (f"no recording names this machine ({identity}): compared with the default "
                f"{path.name}. If this machine gives other numbers at an unchanged commit, "
                "record its own with python tests/golden/make_golden.py --as NAME")
    return numbers, note


def compare(got, want, *keys):
    """got[keys] against the recording's numbers[keys]; a failure names the recording."""
    numbers, note = want
    for key in keys:
        got, numbers = got[key], numbers[key]
    try:
        assert_close(got, numbers, ".".join(keys))
    except AssertionError as exc:
        pytest.fail(f"{exc}\n{note}")


@pytest.mark.slow
def test_dagger_metrics_rows_are_the_golden_ones(got, want):
    compare(got, want, "dagger", "metrics")


@pytest.mark.slow
def test_dagger_parameters_are_the_golden_ones(got, want):
    compare(got, want, "dagger", "params")
    compare(got, want, "dagger", "actions")


@pytest.mark.slow
def test_expert_evaluation_is_the_golden_one(got, want):
    compare(got, want, "eval_expert")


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
    """A changed number is caught (the test compares real numbers), and the machines'
    recordings differ (each holds its own machine's numbers)."""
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


CPUINFO = """processor\t: 0
model name\t: AMD EPYC
flags\t\t: fpu sse avx2 avx512f avx512dq
processor\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse avx2 avx512f avx512dq
"""


def test_the_recording_is_picked_by_the_machines_identity():
    """Each machine's recording names its machine (golden.json's was not recorded: null), no
    two the same; a machine named by one gets that one, any other the default golden.json."""
    epyc = golden.machine_identity(CPUINFO)
    assert epyc == {"cpu": "AMD EPYC", "avx512f": True}
    assert golden.machine_identity(CPUINFO.replace(" avx512f", "")) == {"cpu": "AMD EPYC",
                                                                        "avx512f": False}
    assert set(golden.machine_identity()) == {"cpu", "avx512f"}  # this machine's
    machines = [json.loads(path.read_text())["machine"] for path in golden.recordings()]
    assert all(m is not None for m in machines[1:])  # golden_<name>.json name theirs
    assert len({json.dumps(m, sort_keys=True) for m in machines}) == len(machines)
    path, numbers, mine = golden.recording_for(epyc)
    assert mine and path.name == "golden_epyc_avx512.json" and numbers["machine"] == epyc
    path, numbers, mine = golden.recording_for({"cpu": "no such CPU", "avx512f": False})
    assert not mine and path == golden.GOLDEN_JSON and "pre_refactor" in numbers
