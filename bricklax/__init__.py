"""bricklax: design-adaptive robotic bricklaying in batched MuJoCo-MJX, trained by DAgger + SAC."""

import contextlib
import importlib.abc
import importlib.machinery
import io
import sys

__version__ = "0.1.0"

# mujoco.mjx.warp prints these lines to stdout when the optional NVIDIA Warp backend is not
# installed; bricklax never uses that backend, so the lines only alarm a new user
_WARP_MODULE = "mujoco.mjx.warp"
_WARP_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


def drop_warp_noise(text: str) -> str:
    """`text` without the lines that report the missing optional Warp backend."""
    lines = text.splitlines(keepends=True)
    return "".join(line for line in lines if not line.startswith(_WARP_NOISE))


class _QuietLoader(importlib.abc.Loader):
    """Runs the wrapped loader with stdout captured, then prints it back minus the Warp noise."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        buffer = io.StringIO()
        try:
            with contextlib.redirect_stdout(buffer):
                self._loader.exec_module(module)
        finally:
            sys.stdout.write(drop_warp_noise(buffer.getvalue()))


class _QuietWarpFinder(importlib.abc.MetaPathFinder):
    """Finds `mujoco.mjx.warp` with the other finders and wraps its loader in `_QuietLoader`, so
    that importing bricklax costs nothing until mujoco.mjx itself is imported."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _WARP_MODULE:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


if _WARP_MODULE not in sys.modules and not any(
    isinstance(f, _QuietWarpFinder) for f in sys.meta_path
):
    sys.meta_path.insert(0, _QuietWarpFinder())
