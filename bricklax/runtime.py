"""What train.py and eval.py share at run time: the compilation cache, compile announcements,
durations and ETAs, and optional TensorBoard scalars.

The persistent JAX compilation cache keeps every compiled program of a run (the env step, the
DAgger and SAC iterations, the evaluation loop) on disk, so a second run of the same
configuration, a resume included, loads them instead of compiling again. It lives in
~/.cache/bricklax/jax (the tests' too), or where the BRICKLAX_JAX_CACHE environment variable
says; BRICKLAX_JAX_CACHE=off turns it off.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

CACHE_ENV = "BRICKLAX_JAX_CACHE"
DEFAULT_CACHE = Path.home() / ".cache" / "bricklax" / "jax"
CACHE_OFF = ("", "0", "off", "none")


def cache_dir(environ: Mapping[str, str] = os.environ) -> Path | None:
    """The compilation cache folder: $BRICKLAX_JAX_CACHE, else ~/.cache/bricklax/jax; None when
    the variable turns it off."""
    value = environ.get(CACHE_ENV)
    if value is None:
        return DEFAULT_CACHE
    return None if value.strip().lower() in CACHE_OFF else Path(value).expanduser()


def enable_compilation_cache(environ: Mapping[str, str] = os.environ) -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir()` (every program that takes over
    half a second to compile is kept); returns the folder, or None when it is off."""
    import jax

    path = cache_dir(environ)
    if path is None:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return path


def on_cpu() -> bool:
    import jax

    return jax.devices()[0].platform == "cpu"


def format_duration(seconds: float) -> str:
    """'45 s', '3.2 min' or '1.5 h'."""
    if not math.isfinite(seconds):
        return "?"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def eta_seconds(done: float, total: float, elapsed: float) -> float | None:
    """Seconds left at the rate so far (`done` of `total` in `elapsed` s); None before any
    progress."""
    if done <= 0 or elapsed <= 0:
        return None
    return max(total - done, 0.0) * elapsed / done


def format_eta(done: float, total: float, elapsed: float) -> str:
    left = eta_seconds(done, total, elapsed)
    return "ETA ?" if left is None else f"ETA {format_duration(left)}"


def training_eta(done: float, total: float, elapsed: float, steps: int, n_worlds: int,
                 max_steps: int) -> str:
    """The ETA of a training phase after `done` of `total` episodes and `steps` control steps
    of all worlds in `elapsed` s: the rate of ended episodes so far, capped by the worst case,
    every world's episodes running to the time limit (`max_steps`), which also gives an ETA
    before any episode has ended (episodes end in waves, so the rate alone swings)."""
    left = max(total - done, 0.0)
    rate = eta_seconds(done, total, elapsed)
    worst = None
    if steps > 0 and elapsed > 0:
        worst = elapsed / steps * math.ceil(left / max(n_worlds, 1)) * max_steps
    if worst is not None and (rate is None or worst < rate):
        return f"ETA at most {format_duration(worst)}"
    return "ETA ?" if rate is None else f"ETA {format_duration(rate)}"


def compile_message(what: str, cpu_minutes: str, platform: str, engine: str = "mjx") -> str:
    """The line printed before a long compile: what, and how long it takes where. A program
    that steps the native engine holds a host callback, which keeps it out of jax's persistent
    cache: it compiles each time, in well under a minute (no MJX step to compile)."""
    if engine == "native":
        return f"compiling {what} (about 20-40 s on a CPU with the native engine, not cached)"
    where = f"about {cpu_minutes} min on a CPU" if platform == "cpu" else "under a minute on a GPU"
    cache = cache_dir()
    again = f", seconds when {cache} already holds it" if cache is not None else ""
    return f"compiling {what} ({where}{again})"


def compile_timed(jitted, args: tuple, what: str, cpu_minutes: str, log: Callable[[str], None],
                  prefix: str, engine: str = "mjx"):
    """`jitted` compiled for `args` ahead of time, announced before and timed after; returns
    the compiled callable (the same program, called with arguments of the same shapes)."""
    import jax

    log(f"{prefix} {compile_message(what, cpu_minutes, jax.devices()[0].platform, engine)}")
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile()
    log(f"{prefix} compiled {what} in {time.perf_counter() - t0:.1f} s")
    return compiled


class MissingExtraError(RuntimeError):
    """An optional feature was asked for without its extra installed; the message says how."""


def require_tensorboard() -> None:
    """Raise `MissingExtraError` unless tensorboardX (the `tensorboard` extra) imports."""
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        raise MissingExtraError(
            "--tensorboard needs tensorboardX, an optional extra: pip install -e '.[tensorboard]'"
        ) from None


class ScalarWriter:
    """TensorBoard scalars of the metrics rows (tensorboardX, the optional `tensorboard` extra):
    every numeric field of a row under `<prefix>/<field>`, at step = the row's episodes."""

    def __init__(self, logdir: Path, prefix: str):
        require_tensorboard()
        from tensorboardX import SummaryWriter

        self.prefix = prefix
        self._writer = SummaryWriter(str(logdir))

    def add_row(self, row: Mapping[str, object], step_key: str = "episodes") -> None:
        step = int(float(row[step_key]))
        for key, value in row.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isfinite(value):
                self._writer.add_scalar(f"{self.prefix}/{key}", float(value), step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
