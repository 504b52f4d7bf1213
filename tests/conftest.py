"""Test-wide setup: CPU JAX with a persistent compilation cache so repeated runs compile once."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

# outside the clone, so that CI runs on the same machine reuse what earlier runs compiled
_DEFAULT_CACHE = Path.home() / ".cache" / "bricklax" / "jax"
_CACHE = Path(os.environ.get("BRICKLAX_JAX_CACHE", _DEFAULT_CACHE))
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
# every program, the tiny ones of eager ops too: a test file's eager calls compile hundreds of
# them (10-30 ms each), which otherwise add up to minutes of every run
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
