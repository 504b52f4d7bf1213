"""Train a bricklaying policy: `python train.py --phase dagger`, then `--phase sac`.

    python train.py --phase dagger                       # CPU preset, a few minutes
    python train.py --phase dagger --preset gpu          # the paper's 1000 + 700 episodes
    python train.py --phase dagger --resume              # continue a killed run
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PHASES = {
    "dagger": "behaviour cloning on expert demonstrations, then DAgger",
    "sac": "SAC fine-tuning from the DAgger checkpoint, or from scratch with --baseline (issue 7)",
}


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        print(f"train.py: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def parse_args(argv=None):
    p = _OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--phase", choices=sorted(PHASES), required=True)
    p.add_argument("--preset", choices=("cpu", "gpu"), default="cpu")
    p.add_argument("--run-dir", type=Path, default=Path("runs/default"))
    p.add_argument("--worlds", type=int, dest="n_worlds", help="parallel worlds")
    p.add_argument("--bc-episodes", type=int, help="phase 1 episodes (expert drives)")
    p.add_argument("--dagger-episodes", type=int, help="phase 2 episodes (student drives)")
    p.add_argument("--image-size", type=int, help="square image side in pixels")
    p.add_argument("--seed", type=int)
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    return p.parse_args(argv)


def run_dagger(args) -> int:
    import jax

    from bricklax import dagger
    from bricklax.expert import expert_action

    overrides = {k: getattr(args, k) for k in
                 ("n_worlds", "bc_episodes", "dagger_episodes", "image_size", "seed")}
    cfg = dagger.config_from_args(args.preset, overrides)
    print(f"[dagger] device {jax.devices()[0].device_kind}, config {dagger.describe(cfg)}",
          flush=True)

    def teacher_factory(env):
        one = lambda d, i: expert_action(env, d, i)  # noqa: E731
        return lambda state: jax.vmap(one)(state.pipeline_state, state.info)

    out = dagger.train(cfg, teacher_factory, args.run_dir, resume=args.resume,
                       log=lambda s: print(s, flush=True))
    print(f"[dagger] done: {out['iterations']} iterations, {out['episodes']:.0f} episodes in "
          f"{out['wall_s']:.0f} s; policy in {args.run_dir / dagger.POLICY_DIR}, metrics in "
          f"{args.run_dir / 'metrics.csv'}")
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.phase != "dagger":
        print(f"train.py: phase {args.phase!r} ({PHASES[args.phase]}) is not built yet",
              file=sys.stderr)
        return 2
    from bricklax.checkpoint import CheckpointError

    try:
        return run_dagger(args)
    except (ValueError, CheckpointError) as exc:
        print(f"train.py: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
