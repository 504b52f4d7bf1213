"""Train a bricklaying policy: `python train.py --phase dagger`, then `--phase sac`."""

from __future__ import annotations

import argparse
import sys

PHASES = {
    "dagger": "behaviour cloning on expert demonstrations, then DAgger (issue 6)",
    "sac": "SAC fine-tuning from the DAgger checkpoint, or from scratch with --baseline (issue 7)",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--phase", choices=sorted(PHASES), required=True)
    args = parser.parse_args(argv)
    msg = f"train.py: phase {args.phase!r} ({PHASES[args.phase]}) is not built yet"
    print(msg, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
