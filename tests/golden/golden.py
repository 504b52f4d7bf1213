"""The golden end-to-end CPU run: a short fixed-seed DAgger run and an expert evaluation.

`record(run_dir)` runs both and returns the numbers that must not change under a refactor:
the DAgger run's metrics rows (all but the wall-clock columns), a checksum of its final policy
parameters (per-leaf sum and L2 norm), the policy's actions on a fixed observation, and the
report of `evaluate()` with the expert on two unseen designs (all but wall_clock_s and the
device). tests/golden/make_golden.py writes them to golden.json, or with --as NAME to
golden_NAME.json, with the machine's identity (`machine_identity()`) under "machine";
tests/test_golden.py holds the code to the recording of the machine it runs on. golden.json's
machine was not recorded when it was made (its "machine" is null): it is the default, compared
with wherever no recording names the machine.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

GOLDEN_DIR = Path(__file__).resolve().parent
GOLDEN_JSON = GOLDEN_DIR / "golden.json"
GOLDEN_RUN = GOLDEN_DIR / "run"  # the golden run's policy directory (and config), pre-refactor
TIMING_COLUMNS = ("env_steps_per_s", "wall_s", "updates_per_s")
REPORT_SKIP = ("wall_clock_s", "device", "checkpoint", "split", "image", "uncertainty",
               "by_training_match")
IMAGE = 16
# the golden run guards the MJX path bit for bit; the native engine is held to MJX by the
# agreement tests (tests/sim/test_engine.py) instead
ENGINE = "mjx"


def recordings() -> list[Path]:
    """golden.json first, then the same run recorded on other machines by name
    (golden_<name>.json, `make_golden.py --as NAME`): with the same packages a DAgger run's float
    path differs between machines and its numbers drift apart over training, so each machine
    the tests run on has its recording."""
    return [GOLDEN_JSON] + sorted(GOLDEN_DIR.glob("golden_*.json"))


def machine_identity(cpuinfo: str | None = None) -> dict:
    """What tells the machines' float paths apart: the CPU's model name and whether it has
    AVX-512 (`avx512f` among its flags), from /proc/cpuinfo (`cpuinfo`: its text, for tests);
    where there is no /proc/cpuinfo, the model is platform.processor()'s and avx512f None."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            import platform

            return {"cpu": platform.processor() or platform.machine(), "avx512f": None}
    fields = {}
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())  # the first CPU's
    return {"cpu": fields.get("model name", ""), "avx512f": "avx512f" in fields.get("flags",
                                                                                   "").split()}


def describe(identity: dict | None) -> str:
    """A machine's identity in words, for the test's messages."""
    if not identity or identity.get("cpu") is None:
        return "a machine not recorded"
    avx = {True: "with AVX-512", False: "without AVX-512"}.get(identity.get("avx512f"), "")
    return f"{identity['cpu']} {avx}".strip()


def recording_for(identity: dict) -> tuple[Path, dict, bool]:
    """The recording made on a machine of this `identity` (its top-level "machine", written by
    make_golden.py): (path, numbers, True); golden.json comes first where several are. Where
    none is, golden.json, the default: (GOLDEN_JSON, numbers, False)."""
    loaded = [(path, json.loads(path.read_text())) for path in recordings()]
    for path, numbers in loaded:
        if numbers.get("machine") == identity:
            return path, numbers, True
    return GOLDEN_JSON, loaded[0][1], False


def dagger_config(engine: str = ENGINE):
    """The tiny configuration of tests/learn/test_dagger.py (its compiled iteration is shared),
    on `engine`."""
    from bricklax.learn import dagger
    from bricklax.learn.train_config import train_env

    env = dataclasses.replace(train_env(IMAGE, max_steps=40), engine=engine)
    return dagger.DaggerConfig(
        env=env, n_worlds=4, bc_episodes=6, dagger_episodes=4,
        chunk_steps=20, updates_per_chunk=48, batch_size=64, dataset_capacity=1024,
        designs_per_template=2, checkpoint_every_s=1e9,
    )


def eval_config():
    """The expert on two unseen designs, two bricks each (the shape of
    tests/evaluation/test_evaluate.py)."""
    from bricklax import evaluation as ev

    env = dataclasses.replace(ev.EVAL_ENV, image_height=IMAGE, image_width=IMAGE, engine=ENGINE)
    return ev.EvalConfig(policy="expert", n_designs=2, episodes_per_design=2, worlds=4,
                         env=env, seed=3, snapshots=0, snapshot_size=32)


def fixed_observation():
    """A fixed batch of 3 observations (a seeded image and a state in the joints' range)."""
    rng = np.random.default_rng(27)
    image = rng.integers(0, 256, (3, IMAGE, IMAGE, 4), dtype=np.uint8)
    state = rng.uniform(-0.9, 0.9, (3, 17)).astype(np.float32)
    return {"image": image, "state": state}


def policy_actions(params) -> list:
    from bricklax.learn import networks

    return np.asarray(networks.apply_policy(params, fixed_observation())).tolist()


def param_summary(params) -> dict:
    flat = jax.tree_util.tree_flatten_with_path(params)[0]
    leaves = {}
    for path, x in flat:
        x = np.asarray(x, np.float64)
        leaves[jax.tree_util.keystr(path)] = {"sum": float(x.sum()),
                                              "l2": float(np.sqrt((x**2).sum())),
                                              "shape": list(x.shape)}
    return {"leaves": leaves, "total_sum": sum(v["sum"] for v in leaves.values()),
            "total_l2": float(np.sqrt(sum(v["l2"] ** 2 for v in leaves.values())))}


def metrics_rows(run_dir: Path) -> list[dict]:
    with (Path(run_dir) / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    return [{k: (float(v) if v != "" else None) for k, v in r.items()
             if k not in TIMING_COLUMNS} for r in rows]


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def run_dagger(run_dir: Path):
    from bricklax.expert import make_expert_policy
    from bricklax.learn import dagger

    out = dagger.train(dagger_config(), make_expert_policy, run_dir, log=lambda s: None)
    return out["params"]


def run_expert_eval() -> dict:
    from bricklax import evaluation as ev

    cfg = eval_config()
    result = ev.evaluate(cfg, ev.Policy("expert"), ev.eval_designs(cfg), log=lambda s: None)
    return _jsonable({k: v for k, v in result.report.items() if k not in REPORT_SKIP})


def record(run_dir: Path) -> dict:
    params = run_dagger(run_dir)
    return {
        "dagger": {"metrics": metrics_rows(run_dir), "params": param_summary(params),
                   "actions": policy_actions(params)},
        "eval_expert": run_expert_eval(),
    }
