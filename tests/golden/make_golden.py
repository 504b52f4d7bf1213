"""Record tests/golden/golden.json and the golden run's policy directory (tests/golden/run/).

    python tests/golden/make_golden.py

Run it only when a change of the numbers is intended; tests/test_golden.py compares against it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import golden  # noqa: E402


def main() -> int:
    from bricklax import runtime

    runtime.enable_compilation_cache()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        numbers = golden.record(run_dir)
        if golden.GOLDEN_RUN.exists():
            shutil.rmtree(golden.GOLDEN_RUN)
        golden.GOLDEN_RUN.mkdir(parents=True)
        for name in ("policy_dagger", "dagger_config.json", "config.json"):
            src = run_dir / name
            if src.is_dir():
                shutil.copytree(src, golden.GOLDEN_RUN / name)
            elif src.exists():
                shutil.copy(src, golden.GOLDEN_RUN / name)
    golden.GOLDEN_JSON.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")
    print(f"wrote {golden.GOLDEN_JSON} and {golden.GOLDEN_RUN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
