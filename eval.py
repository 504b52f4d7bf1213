"""Evaluate a bricklaying policy on walls never seen in training.

    python eval.py --unseen 200                       # runs/default's policy: SAC, else DAgger
    python eval.py --checkpoint runs/x --full-wall    # build whole walls brick by brick
    python eval.py --policy expert --unseen 20        # the IK expert (or --policy random)
    python eval.py --designs my_walls.json --policy expert --video 2
    python eval.py --backend pybullet --checkpoint runs/x --unseen 20   # the PyBullet reference
    python eval.py --compare runs/A runs/B            # two saved reports side by side

Reports go to <run_dir>/eval/report.json by default (run_dir: the checkpoint's run directory,
or runs/<policy> for expert and random), with _<designs file>, _full_wall and _pybullet added to
the name when those apply; beside it <name>_errors.png (error distributions, success per
template), <name>_snapshots.png (final placements), <name>_config.json and any videos (GIF and a
PNG strip). Same seed, same report (except wall_clock_s). Exit codes: 0 done, 2 bad input or a
missing checkpoint (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        print(f"eval.py: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def parse_args(argv=None):
    p = _OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--unseen",
        type=int,
        default=200,
        metavar="N",
        help="designs of the unseen split, linear and curvilinear alternating",
    )
    p.add_argument(
        "--designs",
        type=Path,
        metavar="FILE.json",
        help="evaluate these designs instead (python -m bricklax.designs schema)",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="a run directory (policy_sac if present, else policy_dagger) or a policy "
        "directory; default runs/default",
    )
    p.add_argument("--policy", choices=("trained", "expert", "random"), default="trained")
    p.add_argument("--backend", choices=("mjx", "pybullet"), default="mjx")
    p.add_argument(
        "--pybullet-image",
        choices=("pybullet", "proxy"),
        default="pybullet",
        help="pybullet backend, trained policy: the camera image from PyBullet's TinyRenderer "
        "(default) or the MJX proxy's render of the same PyBullet state (isolates the render)",
    )
    p.add_argument(
        "--episodes-per-design",
        type=int,
        default=18,
        metavar="K",
        help="18: every brick once; fewer: K distinct bricks per design, drawn with the seed",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--worlds", type=int, default=1024, help="mjx worlds per chunk")
    p.add_argument(
        "--image-size",
        type=int,
        default=64,
        help="camera side for expert/random (a trained policy uses its own)",
    )
    p.add_argument("--max-steps", type=int, default=64,
                   help="control steps before a time-out (the env's default)")
    p.add_argument(
        "--settle-steps",
        type=int,
        default=10,
        help="mjx: steps of release and settling after a success",
    )
    p.add_argument(
        "--success",
        choices=("paper", "strict"),
        default="paper",
        help="mjx: the episode's end rule: paper (placed at the first rest within 0.15 m / "
        "7 deg, the paper's) or strict (only at a rest within 10 mm / 2 deg)",
    )
    p.add_argument(
        "--full-wall",
        action="store_true",
        help="place bricks 0..17 of each wall in order; a wall stops at its first failure",
    )
    p.add_argument(
        "--video",
        type=int,
        default=0,
        metavar="N",
        help="record N episodes (walls with --full-wall) as GIF + PNG strip",
    )
    p.add_argument(
        "--snapshots",
        type=int,
        default=12,
        metavar="N",
        help="final placements in the snapshot grid (0: none)",
    )
    p.add_argument("--snapshot-size", type=int, default=112, metavar="PX")
    p.add_argument("--out", type=Path, metavar="report.json", help="where the report goes")
    p.add_argument(
        "--compare",
        nargs=2,
        type=Path,
        metavar=("A", "B"),
        help="print two saved reports (run dirs or report files) side by side",
    )
    return p.parse_args(argv)


def run(args) -> int:
    import jax

    from bricklax import evaluate as ev

    if args.compare:
        a, b = (ev.load_report(p) for p in args.compare)
        print(ev.format_compare(a, b, [str(p) for p in args.compare]))
        return 0
    cfg = ev.EvalConfig(
        policy=args.policy,
        backend=args.backend,
        n_designs=args.unseen,
        episodes_per_design=args.episodes_per_design,
        seed=args.seed,
        worlds=args.worlds,
        image_size=args.image_size,
        max_steps=args.max_steps,
        settle_steps=args.settle_steps,
        full_wall=args.full_wall,
        video=args.video,
        snapshots=args.snapshots,
        snapshot_size=args.snapshot_size,
        pybullet_image=args.pybullet_image,
        success=args.success,
    )
    if args.policy == "trained":
        policy = ev.load_policy(args.checkpoint or ev.DEFAULT_RUN_DIR)
        cfg = ev.dataclasses.replace(cfg, **ev.split_of_run(policy.run_dir))
    else:
        if args.checkpoint is not None:
            raise ValueError(f"--checkpoint needs --policy trained (got --policy {args.policy})")
        policy = ev.Policy(args.policy)
    design_list = ev.eval_designs(cfg, args.designs)
    out = args.out or ev.default_out(cfg, policy, args.designs)
    source = args.designs or f"{len(design_list)} unseen designs (split seed {cfg.split_seed})"
    print(
        f"[eval] {policy.source} policy {policy.checkpoint or ''} on {source}, "
        f"{cfg.backend} on {jax.devices()[0].device_kind}"
        + (", full walls" if cfg.full_wall else f", {cfg.episodes_per_design} bricks each"),
        flush=True,
    )
    result = ev.evaluate(cfg, policy, design_list, log=lambda s: print(s, flush=True))
    print(ev.format_report(result.report))
    written = ev.write_outputs(result, cfg, out, log=lambda s: print(s, flush=True))
    print(f"[eval] wrote {', '.join(str(p) for p in written)}")
    return 0


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # bad flags (one line printed) or --help
        return int(exc.code or 0)
    from bricklax.checkpoint import CheckpointError

    try:
        return run(args)
    except (ValueError, CheckpointError, OSError) as exc:
        text = str(exc).strip().splitlines()
        print(f"eval.py: {text[0] if text else type(exc).__name__}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
