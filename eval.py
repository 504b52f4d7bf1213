"""Evaluate a policy on unseen parametric walls: `python eval.py --unseen 200`."""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--unseen", type=int, default=200, help="number of unseen designs")
    parser.parse_args(argv)
    print("eval.py: evaluation is not built yet (issue 8)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
