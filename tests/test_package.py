"""The package itself: importing it says nothing it does not mean."""

import os
import subprocess
import sys
from pathlib import Path

import bricklax

REPO = Path(__file__).parents[1]


def test_importing_the_env_prints_nothing_about_warp():
    """mujoco.mjx prints "Failed to import warp" (an optional NVIDIA backend bricklax never
    uses) when it is imported; bricklax drops those lines and nothing else."""
    done = subprocess.run(
        [sys.executable, "-c", "import bricklax.sim.env; from mujoco import mjx; print('ready')"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert done.returncode == 0, done.stderr
    assert "warp" not in (done.stdout + done.stderr).lower(), done.stdout + done.stderr
    assert done.stdout.strip().splitlines()[-1] == "ready"


def test_only_the_warp_lines_are_dropped():
    text = "a\nFailed to import warp: No module named 'warp'\nb\nFailed to import mujoco_warp: x\n"
    assert bricklax.drop_warp_noise(text) == "a\nb\n"
