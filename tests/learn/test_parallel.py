"""Data-parallel training (bricklax.learn.parallel) on 4 CPU devices, checked against 1 device.

JAX fixes its device count at its first import, so the 4-device runs happen in a subprocess
started with XLA_FLAGS=--xla_force_host_platform_device_count=4; this file is also that
subprocess's script (`python tests/learn/test_parallel.py MODE DIR`). The 1-device reference runs in
a second subprocess on the plain path (`devices=None`), which then resumes the 4-device run's
checkpoint. Compiled programs go to the persistent cache of tests/conftest.py.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# Parameters of the same run on 4 devices and on 1. One iteration from the same checkpoint is
# deterministic up to float reduction order: 3.7e-7 largest absolute difference (2-core CPU),
# checked at ATOL. Two fresh iterations are not: the labels pass the expert's joint targets
# through the inverse of the cubed step (networks.unit_of_step, slope up to 33 above its knee),
# which amplifies the layouts' 1-ulp differences in the IK, and the students of iteration 2
# visit states that follow from them, so how far the two runs part is chaotic in the seed.
# Measured over seeds 0-3, with the scene compiled plain and with fusestatic (8 pairs of runs):
# largest absolute differences 1.2e-5 to 2.9e-3, the worst array's norm 2e-5 to 7.4e-2 of its
# own; but the two runs' updates (final minus initial parameters, 2.1-2.3% of the parameters'
# norm) never differ by more than 6.5% of the update's norm. A layout bug (say, each device
# stepping on its own gradient) makes a different update, so FRESH_REL bounds that ratio.
RTOL, ATOL = 1e-4, 3e-5
FRESH_REL = 0.2
ITERATIONS = 2


def _dagger_cfg():
    # short chunks: contact physics amplifies the last-bit differences between the 1- and the
    # 4-device programs (1 world per device changes XLA's loop and dot blocking), so compared
    # runs stay a few control steps long
    from bricklax.learn import dagger
    from bricklax.learn.train_config import train_env

    return dagger.DaggerConfig(
        env=train_env(16, max_steps=40), n_worlds=4, bc_episodes=6, dagger_episodes=4,
        chunk_steps=2, updates_per_chunk=8, batch_size=64, dataset_capacity=1024,
        designs_per_template=2, checkpoint_every_s=0.0,
    )


def _sac_cfg():
    from bricklax.learn import sac
    from bricklax.learn.train_config import train_env

    return sac.SacConfig(
        env=train_env(16, max_steps=40, reward="precision"), n_worlds=4, episodes=4,
        critic_warmup_steps=2, chunk_steps=4, updates_per_chunk=4, batch_size=16,
        replay_capacity=128, designs_per_template=2, checkpoint_every_s=0.0,
    )


def _teacher_factory(env):
    from bricklax.expert import make_expert_policy

    return make_expert_policy(env)


def _save_leaves(path: Path, tree):
    import jax
    import numpy as np

    np.savez(path, *[np.asarray(x) for x in jax.tree.leaves(tree)])


# ----- the subprocess side ---------------------------------------------------------------------


def _gradient_difference() -> float:
    """Largest |difference| between the BC gradient of one 64-row batch split over the 4
    devices (the mean becomes an all-reduce) and the same gradient on one device."""
    import jax
    import numpy as np

    from bricklax.learn import dagger, networks, parallel
    from bricklax.sim import contract

    module, mesh = networks.policy_module(), parallel.make_mesh(4)
    k_p, k_i, k_s, k_l = jax.random.split(jax.random.PRNGKey(5), 4)
    params = networks.init_policy(k_p, (16, 16, 4), module=module)
    obs = {"image": jax.random.randint(k_i, (64, 16, 16, 4), 0, 256).astype(np.uint8),
           "state": jax.random.uniform(k_s, (64, contract.STATE_DIM), minval=-1, maxval=1)}
    label = jax.random.uniform(k_l, (64, contract.ACTION_DIM), minval=-1, maxval=1)
    grad = jax.jit(jax.grad(lambda p, o, y: dagger.bc_loss(p, module, o, y)))
    one = grad(params, obs, label)
    batch = parallel.shard((obs, label), mesh, 64)
    four = grad(parallel.replicate(params, mesh), *batch)
    assert batch[1].sharding.spec == parallel.sharded(mesh).spec
    diffs = jax.tree.map(lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b)))),
                         one, four)
    return max(jax.tree.leaves(diffs))


def _worker(mode: str, out: Path) -> None:
    """Runs in a subprocess; writes its results under `out`."""
    import jax

    sys.path.insert(0, str(ROOT / "tests"))
    import conftest  # noqa: F401  (the persistent compilation cache)

    from bricklax import checkpoint
    from bricklax.learn import dagger, networks, parallel, sac

    report = {"devices": len(jax.devices())}
    t0 = time.perf_counter()
    if mode == "four":  # 4 devices: errors, DAgger (checkpointed), SAC smoke
        assert len(jax.devices()) == 4, jax.devices()
        errors = {}
        for name, call in {
            "worlds": lambda: dagger.train(
                dagger.DaggerConfig(n_worlds=6, batch_size=8), _teacher_factory, out / "bad",
                devices=4,
            ),
            "too_many": lambda: dagger.train(_dagger_cfg(), _teacher_factory, out / "bad",
                                             devices=5),
            "replay": lambda: parallel.shard({"x": jax.numpy.zeros((3, 6))}, parallel.make_mesh(4),
                                             6, axis=1),
        }.items():
            try:
                call()
                errors[name] = None
            except ValueError as e:
                errors[name] = str(e)
        report["errors"] = errors
        res = dagger.train(_dagger_cfg(), _teacher_factory, out / "dagger4", log=print,
                           stop_after=ITERATIONS, devices=4)
        _save_leaves(out / "dagger4.npz", res["params"])
        report["dagger_s"] = time.perf_counter() - t0
        # resume a copy on 4 devices (restore into the sharded template): one more iteration,
        # the same one the 1-device process runs from the same checkpoint
        shutil.copytree(out / "dagger4", out / "dagger4b")
        res = dagger.train(_dagger_cfg(), _teacher_factory, out / "dagger4b", log=print,
                           resume=True, stop_after=ITERATIONS + 1, devices=4)
        _save_leaves(out / "resumed4.npz", res["params"])
        report["grad_max_diff"] = _gradient_difference()
        t1 = time.perf_counter()
        res = sac.train(_sac_cfg(), out / "sac4", log=print, stop_after=1, devices=4)
        report["sac_grad_steps"] = res["grad_steps"]
        report["sac_s"] = time.perf_counter() - t1
    elif mode == "one":  # 1 device: the plain path, then resume the 4-device checkpoint
        assert len(jax.devices()) == 1, jax.devices()
        res = dagger.train(_dagger_cfg(), _teacher_factory, out / "dagger1", log=print,
                           stop_after=ITERATIONS)
        _save_leaves(out / "dagger1.npz", res["params"])
        _save_leaves(out / "init.npz", dagger.init_params(_dagger_cfg(), networks.policy_module()))
        report["dagger_s"] = time.perf_counter() - t0
        # the 4-device run's checkpoint, restored into this process's 1-device template
        ckpt = checkpoint.Checkpointer(out / "dagger4" / "checkpoints" / "dagger")
        report["restored_step"] = ckpt.latest_step()
        ckpt.close()
        res = dagger.train(_dagger_cfg(), _teacher_factory, out / "dagger4", log=print,
                           resume=True, stop_after=ITERATIONS + 1)
        report["resumed_iterations"] = res["iterations"]
        _save_leaves(out / "resumed.npz", res["params"])
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    (out / f"{mode}.json").write_text(json.dumps(report))


# ----- the pytest side -------------------------------------------------------------------------


def _run(mode: str, out: Path, n_devices: int) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    flags = env.get("XLA_FLAGS", "").replace("--xla_force_host_platform_device_count=4", "")
    if n_devices > 1:
        flags += f" --xla_force_host_platform_device_count={n_devices}"
    env["XLA_FLAGS"] = flags.strip()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), mode, str(out)],
        env=env, cwd=ROOT, capture_output=True, text=True, timeout=900,
    )
    print(proc.stdout[-4000:])
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads((out / f"{mode}.json").read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("parallel")
    four = _run("four", out, 4)  # first: "one" resumes its checkpoint
    one = _run("one", out, 1)
    print("4 devices", four, "\n1 device", one)
    return out, four, one


def _compare(a_path: Path, b_path: Path, atol: float = ATOL):
    import numpy as np

    a, b = np.load(a_path), np.load(b_path)
    assert a.files == b.files and a.files
    worst = 0.0
    for k in a.files:
        np.testing.assert_allclose(a[k], b[k], rtol=RTOL, atol=atol, err_msg=k)
        worst = max(worst, float(np.max(np.abs(a[k] - b[k]))))
    print(f"largest parameter difference {worst:.3g}")
    return worst


@pytest.mark.slow
def test_dagger_on_4_devices_makes_the_1_device_update(runs):
    """Two fresh iterations: the 4-device update is the 1-device one, up to the chaos above."""
    import numpy as np

    out, four, one = runs
    assert four["devices"] == 4 and one["devices"] == 1
    a, b, init = (np.load(out / f) for f in ("dagger4.npz", "dagger1.npz", "init.npz"))
    assert a.files == b.files == init.files and a.files

    def norm(x):
        return float(np.sqrt(sum(np.sum(np.square(x[k])) for k in a.files)))

    update = norm({k: b[k] - init[k] for k in a.files})
    drift = norm({k: a[k] - b[k] for k in a.files})
    print(f"update {update / norm(init):.3g} of the parameters' norm, 4- vs 1-device drift "
          f"{drift / update:.3g} of the update")
    assert 1e-3 < update / norm(init) < 0.5  # it trained, from these initial parameters
    assert all(np.all(np.isfinite(a[k])) for k in a.files)
    assert drift / update < FRESH_REL


@pytest.mark.slow
def test_data_parallel_gradient_equals_the_1_device_gradient(runs):
    _, four, _ = runs
    print("largest gradient difference", four["grad_max_diff"])
    assert four["grad_max_diff"] < 1e-6


@pytest.mark.slow
def test_one_iteration_from_the_same_checkpoint_agrees_on_4_and_1_devices(runs):
    """Both processes resume the 4-device checkpoint and run one more iteration."""
    out, _, _ = runs
    _compare(out / "resumed4.npz", out / "resumed.npz")


@pytest.mark.slow
def test_checkpoint_written_on_4_devices_restores_on_1(runs):
    out, _, one = runs
    assert one["restored_step"] == ITERATIONS
    assert one["resumed_iterations"] == ITERATIONS + 1
    import numpy as np

    resumed = np.load(out / "resumed.npz")
    before = np.load(out / "dagger4.npz")
    assert all(np.all(np.isfinite(resumed[k])) for k in resumed.files)
    assert any(not np.array_equal(resumed[k], before[k]) for k in resumed.files)  # it trained


@pytest.mark.slow
def test_indivisible_worlds_and_too_many_devices_are_one_line_errors(runs):
    _, four, _ = runs
    errors = four["errors"]
    for name in ("worlds", "too_many", "replay"):
        assert errors[name] and "\n" not in errors[name], (name, errors[name])
    assert "n_worlds = 6 is not divisible by 4 devices" in errors["worlds"]
    assert "--devices 5" in errors["too_many"]
    assert "is not divisible by 4 devices" in errors["replay"]


def test_default_path_places_nothing():
    """devices=None resolves to no mesh: the existing single-device code path."""
    from bricklax.learn import parallel

    assert parallel.resolve(None) is None
    assert parallel.check_devices(_dagger_cfg().n_worlds, 64, None) is None
    assert parallel.resolve(0) == parallel.resolve(1) == 1  # this process has one CPU device
    with pytest.raises(ValueError, match="--devices 2: this process sees 1"):
        parallel.resolve(2)


if __name__ == "__main__":
    _worker(sys.argv[1], Path(sys.argv[2]))
