"""Save and restore training pytrees with orbax: one `Checkpointer` per run's checkpoint folder.

Each step holds two items: "state" (any pytree of numpy/jax arrays, restored with the exact
shapes and dtypes of a template) and "metadata" (a JSON dict). Saves are synchronous, so once
`save` returns the step is on disk. Typed PRNG keys (`jax.random.key`) are stored as their
uint32 key data and re-wrapped on restore when the template holds a typed key.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

DEFAULT_HINT = "save one first with Checkpointer.save"


class CheckpointError(RuntimeError):
    """A checkpoint is missing or unreadable; the message says what to do."""


def _is_typed_key(x: Any) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_storable(tree: Any) -> Any:
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_typed_key(x) else x, tree)


def _from_storable(restored: Any, like: Any) -> Any:
    def rewrap(template, value):
        if _is_typed_key(template):
            return jax.random.wrap_key_data(value, impl=jax.random.key_impl(template))
        return value

    return jax.tree.map(rewrap, like, restored)


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"[:300]


class Checkpointer:
    """Numbered checkpoints of (pytree, metadata) in `directory`, keeping the newest
    `max_to_keep`. `hint` finishes the "no checkpoint" error, e.g. "run `python train.py
    --phase dagger --run-dir runs/x` first"."""

    def __init__(
        self, directory: str | os.PathLike, max_to_keep: int = 3, hint: str = DEFAULT_HINT
    ):
        self.directory = Path(directory).absolute()
        self.hint = hint
        self._manager: ocp.CheckpointManager | None = None
        self._max_to_keep = max_to_keep

    def _open(self, create: bool) -> ocp.CheckpointManager | None:
        if self._manager is None:
            if not create and not self.directory.is_dir():
                return None
            options = ocp.CheckpointManagerOptions(
                max_to_keep=self._max_to_keep, create=True, enable_async_checkpointing=False
            )
            self._manager = ocp.CheckpointManager(
                self.directory, options=options, item_names=("state", "metadata")
            )
        return self._manager

    def save(self, step: int, pytree: Any, metadata: dict | None = None) -> None:
        """Write `pytree` and `metadata` as `step` (replacing an existing `step`); returns once
        the files are on disk."""
        manager = self._open(create=True)
        step = int(step)
        if step in manager.all_steps():
            manager.delete(step)
        manager.save(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_storable(pytree)),
                metadata=ocp.args.JsonSave(_plain_json(metadata or {})),
            ),
            force=True,
        )
        manager.wait_until_finished()

    def all_steps(self) -> list[int]:
        manager = self._open(create=False)
        if manager is None:
            return []
        manager.reload()  # another process (or a deleted step folder) may have changed the disk
        return sorted(manager.all_steps())

    def latest_step(self) -> int | None:
        steps = self.all_steps()
        return steps[-1] if steps else None

    def restore(self, step: int | None = None, like: Any = None) -> tuple[Any, dict]:
        """(pytree, metadata) of `step` (default: latest). With `like` (a pytree of arrays of the
        saved structure) the result has its structure, shapes and dtypes; without it, nested
        dicts of arrays as stored."""
        steps = self.all_steps()
        if not steps:
            raise CheckpointError(f"no checkpoint in {self.directory}: {self.hint}")
        if step is None:
            step = steps[-1]
        elif int(step) not in steps:
            raise CheckpointError(
                f"no checkpoint step {step} in {self.directory} (steps there: {steps}): "
                "pass one of those or step=None for the latest"
            )
        step = int(step)
        # a checkpoint written on other devices (a GPU run read on a CPU) restores onto this
        # process's first device instead of failing on the saved sharding
        fallback = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        state_args = ocp.args.StandardRestore(
            None if like is None else _to_storable(like), fallback_sharding=fallback
        )
        try:
            restored = self._manager.restore(
                step,
                args=ocp.args.Composite(state=state_args, metadata=ocp.args.JsonRestore()),
            )
            state = restored["state"]
            metadata = restored["metadata"]
            if like is not None:
                state = _from_storable(state, like)
        except Exception as error:  # orbax raises many types; turn them into one clear line
            raise CheckpointError(
                f"checkpoint step {step} in {self.directory / str(step)} is unreadable or does "
                f"not match the template ({_first_line(error)}): delete that step folder to "
                "fall back to an earlier step, or restore with a matching `like`"
            ) from error
        if metadata is None:
            raise CheckpointError(
                f"checkpoint step {step} in {self.directory / str(step)} has no metadata: "
                "delete that step folder to fall back to an earlier step"
            )
        return state, dict(metadata)

    def wait(self) -> None:
        if self._manager is not None:
            self._manager.wait_until_finished()

    def close(self) -> None:
        if self._manager is not None:
            self._manager.close()
            self._manager = None

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def save_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON atomically (temp file + rename), creating parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=2, sort_keys=True, default=_json_default)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_json(path: str | os.PathLike) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as error:
        raise CheckpointError(f"{path} does not exist: check the run directory") from error
    except json.JSONDecodeError as error:
        raise CheckpointError(
            f"{path} is not valid JSON ({error}): rewrite or delete it"
        ) from error


def _plain_json(obj: Any) -> Any:
    """`obj` with numpy scalars/arrays turned into JSON numbers and lists."""
    return json.loads(json.dumps(obj, default=_json_default))


def _json_default(x: Any) -> Any:
    """numpy scalars and arrays as plain JSON numbers and lists."""
    if isinstance(x, np.generic | np.ndarray | jax.Array):
        return np.asarray(x).tolist()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")
