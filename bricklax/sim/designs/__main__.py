"""The command line of the design space.

python -m bricklax.sim.designs sample --n 200 --split test --seed 0 --out designs.json
python -m bricklax.sim.designs plot designs.json --out walls.png
python -m bricklax.sim.designs schema            # the JSON Schema of a designs file

Every usage or input error exits 2 with one line on stderr.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from bricklax import cli
from bricklax.sim import designs
from bricklax.sim.designs.files import designs_schema, load_designs, save_designs
from bricklax.sim.designs.plots import plot_designs  # matplotlib only once it draws
from bricklax.sim.designs.sampling import sample_designs
from bricklax.sim.designs.space import TEMPLATES
from bricklax.sim.designs.splits import split_designs


def main(argv: Sequence[str] | None = None) -> int:
    parser = cli.OneLineParser(prog="python -m bricklax.sim.designs",
                               description=designs.__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_sample = sub.add_parser("sample", help="draw designs into a JSON file")
    p_sample.add_argument("--n", type=int, required=True)
    p_sample.add_argument("--split", choices=("train", "test", "val", "fresh"), default="train",
                          help="the training pool, the unseen test, the validation split or "
                          "the fresh test (bricklax.sim.designs.splits)")
    p_sample.add_argument("--seed", type=int, default=0)
    p_sample.add_argument("--template", choices=TEMPLATES, default=None)
    p_sample.add_argument("--out", type=Path, required=True)
    p_plot = sub.add_parser("plot", help="draw the walls of a JSON file into a PNG")
    p_plot.add_argument("designs", type=Path)
    p_plot.add_argument("--out", type=Path, required=True)
    p_plot.add_argument("--max-walls", type=int, default=50)
    sub.add_parser("schema", help="print the JSON Schema of a designs file")
    args = parser.parse_args(argv)

    try:
        if args.command == "schema":
            print(json.dumps(designs_schema(), indent=2))
        elif args.command == "sample":
            if args.split == "train":
                sample = sample_designs(args.n, seed=args.seed, template=args.template)
            else:
                sample = split_designs(args.split, args.n, seed=args.seed, template=args.template)
            save_designs(args.out, sample.designs)
            print(
                f"wrote {len(sample.designs)} {args.split} designs to {args.out} "
                f"({sample.rejected} rejected as unreachable)"
            )
        else:
            walls = load_designs(args.designs)
            plot_designs(walls, args.out, max_walls=args.max_walls)
            print(f"wrote {args.out} ({min(len(walls), args.max_walls)} walls)")
    except (OSError, ValueError, RuntimeError) as exc:
        message = (
            f"{exc.strerror}: {exc.filename}" if isinstance(exc, OSError) and exc.strerror else exc
        )
        print(f"{parser.prog} {args.command}: error: {message}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
