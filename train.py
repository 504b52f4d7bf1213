"""Train a bricklaying policy: `python train.py --phase dagger`, then `--phase sac`.

python train.py --phase dagger                       # CPU preset, a few minutes
python train.py --phase dagger --preset gpu          # placement to the millimetre (one GPU)
python train.py --phase dagger --preset paper        # the paper's 1000 + 700 episodes and rule
python train.py --phase dagger --resume              # continue a killed run
python train.py --phase sac                          # fine-tune runs/default's DAgger policy
python train.py --phase sac --from runs/d --run-dir runs/s   # DAgger policy from another run
python train.py --phase sac --baseline               # SAC from scratch into runs/baseline
python train.py --phase dagger --preset gpu --devices 4     # data-parallel over 4 GPUs
python train.py --phase dagger --preset gpu --wall-contacts rigid --integrator implicitfast \
    --substeps 4                                     # the cheapest physics (RESULTS.md)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# DaggerConfig / SacConfig fields set by the flags of the same names
PHYSICS_FLAGS = ("wall_contacts", "integrator", "substeps", "success")
PHASES = {
    "dagger": "behaviour cloning on expert demonstrations, then DAgger",
    "sac": "SAC fine-tuning from the DAgger checkpoint, or from scratch with --baseline",
}


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message):
        print(f"train.py: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def parse_args(argv=None):
    p = _OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--phase", choices=sorted(PHASES), required=True)
    p.add_argument("--preset", choices=("cpu", "gpu", "paper"), default="cpu",
                   help="cpu: a smoke run; gpu: placement to the millimetre on one GPU; paper: "
                   "the paper's episode budget, end rule and reward")
    p.add_argument(
        "--run-dir",
        type=Path,
        help="run directory (default runs/default; runs/baseline with --baseline)",
    )
    p.add_argument("--worlds", type=int, dest="n_worlds", help="parallel worlds")
    p.add_argument("--bc-episodes", type=int, help="phase 1 episodes (expert drives)")
    p.add_argument("--dagger-episodes", type=int, help="phase 2 episodes (student drives)")
    p.add_argument("--image-size", type=int, help="square image side in pixels")
    p.add_argument("--seed", type=int)
    physics = p.add_argument_group(
        "training physics (either phase; not inherited by --phase sac; eval.py keeps the env's "
        "full physics)")
    physics.add_argument("--wall-contacts", help="physics, analytic, kinematic or rigid "
                         "(EnvConfig.wall_contacts; default: the preset's)")
    physics.add_argument("--integrator", help="euler or implicitfast (default: the MJCF's Euler)")
    physics.add_argument("--substeps", type=int,
                         help="physics steps per 40 ms control step (default 8: 5 ms each)")
    physics.add_argument("--success", help="the training episode's end rule: strict (a brick "
                         "is placed at rest within 10 mm / 2 deg) or paper (0.15 m / 7 deg); "
                         "default: the preset's")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument(
        "--devices",
        type=int,
        help="data-parallel over the first N devices, worlds split evenly (0: all devices; "
        "default: one device, no sharding)",
    )
    p.add_argument(
        "--deterministic",
        action="store_true",
        help="GPU: only deterministic XLA kernels (same seed, same device: the same numbers, "
        "at some speed); a CPU run is deterministic without it",
    )
    sac = p.add_argument_group("--phase sac")
    sac.add_argument(
        "--from",
        type=Path,
        dest="from_dir",
        help="DAgger run directory holding policy_dagger (default: --run-dir)",
    )
    sac.add_argument(
        "--baseline",
        action="store_true",
        help="SAC from scratch (same architecture and budget, no DAgger policy)",
    )
    sac.add_argument("--episodes", type=int, help="SAC episodes in total, across worlds")
    sac.add_argument("--reward", help="precision (the paper's reward plus a term steep near the "
                     "target) or paper (eq. 1-4 and +1 on placing); default: the preset's")
    args = p.parse_args(argv)
    if args.run_dir is None:
        args.run_dir = Path("runs/baseline" if args.baseline else "runs/default")
    return args


def run_dagger(args) -> int:
    import jax

    from bricklax import dagger
    from bricklax.expert import make_expert_policy

    overrides = {
        k: getattr(args, k)
        for k in ("n_worlds", "bc_episodes", "dagger_episodes", "image_size", "seed",
                  *PHYSICS_FLAGS)
    }
    cfg = dagger.config_from_args(args.preset, overrides)
    print(
        f"[dagger] device {jax.devices()[0].device_kind}, config {dagger.describe(cfg)}", flush=True
    )

    out = dagger.train(
        cfg,
        make_expert_policy,
        args.run_dir,
        resume=args.resume,
        log=lambda s: print(s, flush=True),
        devices=args.devices,
    )
    print(
        f"[dagger] done: {out['iterations']} iterations, {out['episodes']:.0f} episodes in "
        f"{out['wall_s']:.0f} s; policy in {args.run_dir / dagger.POLICY_DIR}, metrics in "
        f"{args.run_dir / 'metrics.csv'}"
    )
    return 0


def run_sac(args) -> int:
    import jax

    from bricklax import checkpoint, dagger, sac

    overrides = {
        k: getattr(args, k)
        for k in ("n_worlds", "episodes", "image_size", "seed", "reward", *PHYSICS_FLAGS)
    }
    policy = None
    if not args.baseline:
        source = args.from_dir or args.run_dir
        if not (source / dagger.POLICY_DIR).is_dir():
            raise ValueError(
                f"no DAgger policy in {source / dagger.POLICY_DIR}: run `python train.py --phase "
                f"dagger --run-dir {source}` first (or pass --baseline for SAC from scratch)"
            )
        policy, meta = dagger.load_policy(source)
        if args.image_size not in (None, meta["image_size"]):
            raise ValueError(
                f"--image-size {args.image_size} does not match the DAgger policy's "
                f"{meta['image_size']} px in {source}"
            )
        overrides["image_size"] = meta["image_size"]
        dagger_cfg = source / "dagger_config.json"
        if dagger_cfg.exists():  # fine-tune on the DAgger run's training pool and time limit
            d = checkpoint.load_json(dagger_cfg)
            overrides.update({k: d[k] for k in ("designs_per_template", "max_steps") if k in d})
            if args.seed is None and "seed" in d:  # the seed draws the training pool
                overrides["seed"] = d["seed"]
    cfg = sac.config_from_args(args.preset, overrides)
    print(f"[sac] device {jax.devices()[0].device_kind}, config {dagger.describe(cfg)}", flush=True)
    out = sac.train(
        cfg,
        args.run_dir,
        policy_params=policy,
        resume=args.resume,
        log=lambda s: print(s, flush=True),
        devices=args.devices,
    )
    print(
        f"[sac] done: {out['iterations']} iterations, {out['episodes']:.0f} episodes, "
        f"{out['grad_steps']} gradient steps in {out['wall_s']:.0f} s; policy in "
        f"{args.run_dir / sac.POLICY_DIR}, metrics in {args.run_dir / 'metrics_sac.csv'}"
    )
    return 0


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"


def set_deterministic() -> None:
    """Ask XLA for deterministic GPU kernels (no atomics in reductions and scatters, no
    autotuned convolution algorithm that differs between machines); must run before jax starts
    its backend, so train.py imports jax only after it."""
    flags = os.environ.get("XLA_FLAGS", "")
    if DETERMINISTIC_FLAG not in flags.split():
        os.environ["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.deterministic:
        set_deterministic()
    if args.phase == "dagger" and (args.baseline or args.from_dir or args.episodes
                                   or args.reward):
        print("train.py: --baseline, --from, --episodes and --reward belong to --phase sac",
              file=sys.stderr)
        return 2
    from bricklax.checkpoint import CheckpointError

    try:
        return run_dagger(args) if args.phase == "dagger" else run_sac(args)
    except (ValueError, CheckpointError) as exc:
        print(f"train.py: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
