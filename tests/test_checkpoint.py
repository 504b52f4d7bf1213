"""Checkpointer: exact round trips, step bookkeeping, one-line errors for missing/corrupt steps."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from bricklax.checkpoint import Checkpointer, CheckpointError, load_json, save_json
from bricklax.learn import networks as N


def _train_state(seed=0):
    params = N.init_policy(jax.random.key(seed, impl="unsafe_rbg"), (16, 16, 4))
    opt_state = optax.adam(1e-3).init(params)
    return {
        "params": params,
        "opt_state": opt_state,
        "pixels": np.arange(2 * 16 * 16 * 4, dtype=np.uint8).reshape(2, 16, 16, 4),
        "counts": jnp.arange(7, dtype=jnp.int32) * (seed + 1),
        "floats": {"a": np.linspace(-1, 1, 5, dtype=np.float32), "b": jnp.float32(seed)},
        "key_data": jax.random.key_data(jax.random.key(seed)),
        "key": jax.random.key(seed + 100),
        "rbg_key": jax.random.key(seed, impl="rbg"),
    }


def _assert_same(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            assert y.dtype == x.dtype
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        assert np.shape(x) == np.shape(y) and np.asarray(x).dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_exact(tmp_path):
    state = _train_state()
    ckpt = Checkpointer(tmp_path / "ckpt")
    ckpt.save(10, state, {"phase": "dagger", "episodes": np.int64(1000), "lr": 1e-3})
    ckpt.close()
    # A fresh Checkpointer (a new process after a kill) sees the step.
    restored, metadata = Checkpointer(tmp_path / "ckpt").restore(like=_train_state(seed=5))
    _assert_same(state, restored)
    assert metadata == {"phase": "dagger", "episodes": 1000, "lr": 1e-3}
    assert isinstance(restored["opt_state"][0], optax.ScaleByAdamState)
    assert restored["pixels"].dtype == np.uint8 and restored["counts"].dtype == jnp.int32
    # The restored params drive the network exactly as before.
    obs = {"image": state["pixels"], "state": jnp.ones((2, 17))}
    np.testing.assert_array_equal(
        N.apply_policy(restored["params"], obs), N.apply_policy(state["params"], obs)
    )


def test_restore_without_template_keeps_arrays(tmp_path):
    state = {"x": np.arange(4, dtype=np.int32), "y": {"z": np.ones(3, np.uint8)}}
    ckpt = Checkpointer(tmp_path)
    ckpt.save(0, state)
    restored, metadata = ckpt.restore()
    assert metadata == {}
    _assert_same(state, jax.tree.map(np.asarray, restored))


def test_latest_step_max_to_keep_and_specific_step(tmp_path):
    ckpt = Checkpointer(tmp_path / "c", max_to_keep=3)
    assert ckpt.latest_step() is None
    for step in (0, 5, 10, 15, 20):
        ckpt.save(step, _train_state(seed=step), {"step": step})
    assert ckpt.latest_step() == 20
    assert ckpt.all_steps() == [10, 15, 20]
    restored, metadata = ckpt.restore(15, like=_train_state())
    assert metadata == {"step": 15}
    _assert_same(_train_state(seed=15), restored)
    with pytest.raises(CheckpointError, match=r"no checkpoint step 5 .*\[10, 15, 20\]"):
        ckpt.restore(5, like=_train_state())
    # Re-saving an existing step replaces it.
    ckpt.save(20, _train_state(seed=1), {"step": "again"})
    assert ckpt.restore(like=_train_state())[1] == {"step": "again"}
    ckpt.close()


def test_missing_directory_error_carries_hint(tmp_path):
    hint = "run `python train.py --phase dagger --run-dir runs/x` first"
    ckpt = Checkpointer(tmp_path / "runs/x/checkpoints", hint=hint)
    assert ckpt.latest_step() is None
    with pytest.raises(CheckpointError) as info:
        ckpt.restore(like=_train_state())
    message = str(info.value)
    assert message == f"no checkpoint in {tmp_path / 'runs/x/checkpoints'}: {hint}"
    assert "\n" not in message
    assert not (tmp_path / "runs").exists()  # reading never creates folders
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="no checkpoint in"):
        Checkpointer(tmp_path / "empty").restore()


@pytest.mark.parametrize("damage", ["truncate", "delete_state"])
def test_corrupt_checkpoint_names_step_and_path(tmp_path, damage):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(1, _train_state(), {"ok": True})
    ckpt.save(2, _train_state(), {"ok": True})
    step_dir = tmp_path / "2"
    data = [p for p in (step_dir / "state").rglob("*") if p.is_file() and p.stat().st_size > 0]
    assert data
    if damage == "truncate":
        for path in data:
            with open(path, "r+b") as f:
                f.truncate(3)
    else:
        for path in data:
            path.unlink()
    with pytest.raises(CheckpointError) as info:
        ckpt.restore(like=_train_state())
    message = str(info.value)
    assert "step 2" in message and str(step_dir) in message and "\n" not in message
    # The earlier step still restores.
    _assert_same(_train_state(), ckpt.restore(1, like=_train_state())[0])


def test_template_mismatch_is_a_checkpoint_error(tmp_path):
    ckpt = Checkpointer(tmp_path)
    ckpt.save(3, {"a": np.zeros(3, np.float32)})
    with pytest.raises(CheckpointError, match="step 3"):
        ckpt.restore(like={"a": np.zeros(3, np.float32), "b": np.zeros(2, np.float32)})


def test_json_helpers(tmp_path):
    path = tmp_path / "run" / "config.json"
    obj = {"lr": 3e-4, "hidden": [256, 256], "n": np.int64(5), "v": np.float32(0.5)}
    save_json(path, obj)
    assert load_json(path) == {"lr": 3e-4, "hidden": [256, 256], "n": 5, "v": 0.5}
    assert json.loads(path.read_text())["n"] == 5
    assert [p.name for p in path.parent.iterdir()] == ["config.json"]  # no temp file left
    with pytest.raises(CheckpointError, match="does not exist"):
        load_json(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_json(tmp_path / "bad.json")


_SAVE_ON_SECOND_DEVICE = """
import sys, jax, numpy as np
from bricklax.checkpoint import Checkpointer
x = jax.device_put(np.arange(6, dtype=np.float32), jax.devices()[1])
Checkpointer(sys.argv[1]).save(0, {"w": x}, {"devices": len(jax.devices())})
"""


def test_restores_a_checkpoint_saved_on_other_devices(tmp_path):
    """A policy trained on a GPU is evaluated on a CPU: the saved sharding names a device this
    process does not have, and restoring must still work (onto the first local device)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS="--xla_force_host_platform_device_count=2")
    subprocess.run([sys.executable, "-c", _SAVE_ON_SECOND_DEVICE, str(tmp_path)], env=env,
                   check=True, capture_output=True)
    assert len(jax.devices()) == 1  # this process: one CPU device, no device 1
    state, meta = Checkpointer(tmp_path).restore()
    np.testing.assert_array_equal(np.asarray(state["w"]), np.arange(6, dtype=np.float32))
    assert meta == {"devices": 2}
    like = {"w": np.zeros(6, np.float32)}
    np.testing.assert_array_equal(Checkpointer(tmp_path).restore(like=like)[0]["w"],
                                  np.arange(6, dtype=np.float32))
