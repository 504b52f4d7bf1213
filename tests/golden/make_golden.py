"""Record tests/golden/golden.json (and with --run, the golden run's policy directory).

    python tests/golden/make_golden.py          # the numbers; tests/golden/run/ stays
    python tests/golden/make_golden.py --run    # also replace tests/golden/run/
    python tests/golden/make_golden.py --as NAME   # another machine's: golden_NAME.json

Run it only when a change of the numbers is intended, or with --as on a machine that has no
recording yet; each recording names its machine (golden.machine_identity(), under "machine"),
and tests/test_golden.py compares against the one naming the machine it runs on.
tests/golden/run/ is the policy directory written before config.json existed (its loader test
reads it); its own numbers are kept in golden.json under "pre_refactor" when the run stays.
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
    args = sys.argv[1:]
    replace_run = "--run" in args
    target = golden.GOLDEN_JSON
    if "--as" in args:  # another machine's recording; golden.json and the run stay
        i = args.index("--as")
        name = args[i + 1] if i + 1 < len(args) else ""
        if not name.replace("_", "").isalnum() or replace_run:
            print("make_golden.py: --as takes a name of letters, digits and _ (and no --run)",
                  file=sys.stderr)
            return 2
        target = golden.GOLDEN_DIR / f"golden_{name}.json"
    old = json.loads(golden.GOLDEN_JSON.read_text()) if golden.GOLDEN_JSON.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        numbers = golden.record(run_dir)
        numbers["machine"] = golden.machine_identity()  # the test picks its recording by it
        if target != golden.GOLDEN_JSON:
            pass  # the loader test reads the kept run's numbers from golden.json
        elif not replace_run:  # the kept run's own numbers, for its loader test
            numbers["pre_refactor"] = old.get("pre_refactor") or {
                k: old["dagger"][k] for k in ("params", "actions")}
        else:
            shutil.rmtree(golden.GOLDEN_RUN, ignore_errors=True)
            golden.GOLDEN_RUN.mkdir(parents=True)
            for name in ("policy_dagger", "config.json"):
                src = run_dir / name
                if src.is_dir():
                    shutil.copytree(src, golden.GOLDEN_RUN / name)
                elif src.exists():
                    shutil.copy(src, golden.GOLDEN_RUN / name)
    target.write_text(json.dumps(numbers, indent=1, sort_keys=True) + "\n")
    print(f"wrote {target}" + (f" and {golden.GOLDEN_RUN}" if replace_run else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
