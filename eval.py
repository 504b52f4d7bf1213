"""Evaluate a bricklaying policy on walls never seen in training.

    python eval.py --unseen 200                       # runs/default's policy: SAC, else DAgger
    python eval.py --split val --unseen 200           # the validation split: for choosing
    python eval.py --checkpoint runs/x --full-wall    # build whole walls brick by brick
    python eval.py --policy expert --unseen 20        # the IK expert (or --policy random)
    python eval.py --designs my_walls.json --policy expert --video 2
    python eval.py --backend pybullet --checkpoint runs/x --unseen 20   # the PyBullet reference
    python eval.py --compare runs/A runs/B            # two saved reports side by side, and
                                # episode by episode where both ran the same episodes
    python eval.py --unseen 200 --coordinator host0:12355 --num-processes 2 --process-id 0
                                # one of two processes, which split the chunks (docs/training.md)
    python eval.py --policy expert --set env.rest_speed=0.01   # any leaf of EvalConfig

Reports go to <run_dir>/eval/report.json by default (run_dir: the checkpoint's run directory,
runs/<name> for a policy directory outside a run such as pretrained/<name>, or runs/<policy> for
expert and random), with _<designs file> (or _val, _fresh), _full_wall and _pybullet added to
the name when those apply; beside it <name>_episodes.npz (each episode's key and outcomes, which
--compare pairs), <name>_errors.png (error distributions, success per template),
<name>_snapshots.png (final placements), <name>_config.json and any videos (GIF and a PNG strip).
Same seed, same report (except wall_clock_s).

Time: 200 designs x 18 bricks (3,600 episodes) take about a minute on one GPU and about two
on 2 CPU cores with the native engine (--engine auto; --engine mjx there: over an hour). On a
CPU the episodes run in chunks of 256 worlds (16 with MJX; --worlds), each reported as it
ends: episodes done, success and strict success so far, ETA. Ctrl-C stops within a second or
two and writes the report of the episodes done so far, marked "partial": true. Compiled
programs are cached in ~/.cache/bricklax/jax (or $BRICKLAX_JAX_CACHE). Exit codes: 0 done, 2
bad input or a missing checkpoint (one line on stderr), 130 interrupted (partial report
written).
"""

from __future__ import annotations

import dataclasses
import signal
import sys
from pathlib import Path

from bricklax import cli


def parse_args(argv=None):
    from bricklax.sim import engine

    p = cli.parser("eval.py", __doc__)
    p.add_argument(
        "--unseen",
        type=int,
        metavar="N",
        help="designs of the split, linear and curvilinear alternating (default 200)",
    )
    p.add_argument(
        "--split",
        choices=("test", "val", "fresh"),
        help="which unseen designs: test (default; the figure reported once per policy), val "
        "(the validation split, where levers and presets are chosen) or fresh (a second test "
        "split); docs/evaluation.md",
    )
    p.add_argument(
        "--designs",
        type=Path,
        metavar="FILE.json",
        help="evaluate these designs instead (python -m bricklax.sim.designs schema)",
    )
    p.add_argument(
        "--image",
        metavar="CHOICE | CAMERA=CHOICE,...",
        help="what a trained policy sees, an ablation: the rendered image (default), a blank "
        "one (zeros), or another world's of the same chunk (shuffled; mjx only); for all "
        "cameras, or per camera: wrist=shuffled, static=shuffled (the control that measures "
        "what a camera carries)",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="a run directory (policy_sac if present, else policy_dagger) or a policy "
        "directory; default runs/default",
    )
    p.add_argument("--policy", choices=("trained", "expert", "random"))
    p.add_argument("--backend", choices=("mjx", "pybullet"))
    p.add_argument("--engine", choices=engine.ENGINES,
                   help="with --backend mjx, what steps the physics: mjx, native (MuJoCo's C "
                   "step) or auto (default: native on a CPU, mjx on a GPU)")
    p.add_argument(
        "--pybullet-image",
        choices=("pybullet", "proxy"),
        help="pybullet backend, trained policy: the camera image from PyBullet's TinyRenderer "
        "(default) or the MJX proxy's render of the same PyBullet state (isolates the render)",
    )
    p.add_argument(
        "--episodes-per-design",
        type=int,
        metavar="K",
        help="18: every brick once; fewer: K distinct bricks per design, drawn with the seed",
    )
    p.add_argument("--seed", type=int)
    p.add_argument(
        "--uncertainty",
        choices=("policy", "none", "default", "as_built", "env"),
        help="what the cell does not know exactly (the grasp offset, the cameras' noise, the "
        "wall as built): policy (default) what the trained policy learnt under, none for "
        "expert/random; none the exact cell; default the vision preset's; as_built that and "
        "the wall set out and laid off its design; env as --set env.uncertainty.* sets it",
    )
    p.add_argument(
        "--offset-scale",
        type=float,
        metavar="F",
        help="the grasp offset's and the wall's ranges times F (0: none, 2: twice the "
        "uncertainty's)",
    )
    p.add_argument(
        "--worlds",
        type=int,
        help="mjx worlds per chunk (default: 1,024 on a GPU; on a CPU as many as keep a chunk "
        "to about 30 s: 256 with the native engine, 16 with MJX)",
    )
    p.add_argument(
        "--image-size",
        type=int,
        help="camera side for expert/random, default 64 (a trained policy uses its own)",
    )
    p.add_argument("--max-steps", type=int,
                   help="control steps before a time-out (the env's default: 64)")
    p.add_argument(
        "--settle-steps",
        type=int,
        help="mjx: steps of release and settling after a success (default 10)",
    )
    p.add_argument(
        "--success",
        choices=("paper", "strict"),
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
        metavar="N",
        help="record N episodes (walls with --full-wall) as GIF + PNG strip",
    )
    p.add_argument(
        "--snapshots",
        type=int,
        metavar="N",
        help="final placements in the snapshot grid (0: none)",
    )
    p.add_argument("--snapshot-size", type=int, metavar="PX")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any leaf of EvalConfig by its dotted key, typed by the field, e.g. --set "
        "env.rest_speed=0.01 --set worlds=64 (repeatable; after the flags above); the flags "
        "are shorthands for these keys",
    )
    p.add_argument("--out", type=Path, metavar="report.json", help="where the report goes")
    cli.add_process_flags(p)
    p.add_argument(
        "--compare",
        nargs=2,
        type=Path,
        metavar=("A", "B"),
        help="print two saved reports (run dirs or report files) side by side, then B - A "
        "episode by episode with its paired standard error where both ran the same episodes "
        "(split, seed, designs, uncertainty)",
    )
    args = p.parse_args(argv)
    if args.policy is None:
        args.policy = "trained"
    return args


def _log(line: str) -> None:
    print(line, flush=True)


def _quiet(line: str) -> None:
    """The log of a process other than 0 in a multi-process evaluation: nothing."""


# the flags that set a leaf of EvalConfig (sugar for --set KEY=VALUE): the dotted keys of each
SETTING_FLAGS = {
    "policy": ("policy",),
    "backend": ("backend",),
    "unseen": ("n_designs",),
    "split": ("split",),
    "image": ("image",),
    "episodes_per_design": ("episodes_per_design",),
    "seed": ("seed",),
    "uncertainty": ("uncertainty",),
    "offset_scale": ("offset_scale",),
    "worlds": ("worlds",),
    "image_size": ("env.image_height", "env.image_width"),
    "max_steps": ("env.max_steps",),
    "settle_steps": ("env.settle_steps",),
    "success": ("env.success",),
    "full_wall": ("full_wall",),
    "video": ("video",),
    "snapshots": ("snapshots",),
    "snapshot_size": ("snapshot_size",),
    "pybullet_image": ("pybullet_image",),
    "engine": ("env.engine",),
}


def build(args):
    """(EvalConfig, Policy, designs, report path) of the command line."""
    import jax

    from bricklax import config
    from bricklax import evaluation as ev

    overrides = cli.overrides_of(args, SETTING_FLAGS)
    cfg = ev.resolve_engine(config.override(ev.EvalConfig(), overrides, "eval"))
    if "worlds" not in overrides:
        worlds = ev.default_worlds(jax.devices()[0].platform, cfg.episode_steps,
                                   ev.engine_of(cfg))
        cfg = dataclasses.replace(cfg, worlds=worlds)
    if cfg.policy == "trained":
        policy = ev.load_policy(args.checkpoint or ev.DEFAULT_RUN_DIR)
        cfg = dataclasses.replace(cfg, **ev.split_of_policy(policy))
        if ev.trained_blind(policy) and cfg.image == "rendered":
            # its CNN's first layer never had a gradient: a real image would feed it noise
            _log("[eval] the policy was trained with no image (env.render=false): it is fed "
                 "blank images (--image blank)")
            cfg = dataclasses.replace(cfg, image="blank")
    else:
        if args.checkpoint is not None:
            raise ValueError(f"--checkpoint needs --policy trained (got --policy {cfg.policy})")
        policy = ev.Policy(cfg.policy)
    if args.designs is not None:
        if args.split is not None:
            raise ValueError("--designs and --split both choose the walls: give one")
        cfg = dataclasses.replace(cfg, split="file")
    design_list = ev.eval_designs(cfg, args.designs)
    out = args.out or ev.default_out(cfg, policy, args.designs)
    cfg = ev.resolve_uncertainty(cfg, ev.uncertainty_of_policy(policy))
    return cfg, policy, design_list, out


def heartbeat(progress) -> cli.Heartbeat:
    """A line whenever no episode ended for a minute (a long chunk, or the compile)."""
    import time

    return cli.Heartbeat(
        lambda: progress.done,
        lambda: f"[eval] still working ({time.perf_counter() - progress.started:.0f} s in): "
        f"{progress.line()}",
    )


def write_partial(cfg, policy, design_list, progress, out) -> tuple:
    """The partial report (and its config) of an interrupted evaluation: (report, paths)."""
    from bricklax import checkpoint
    from bricklax import evaluation as ev

    report = ev.partial_report(cfg, policy, design_list, progress)
    out = Path(out)
    config = out.parent / f"{out.stem}_config.json"
    checkpoint.save_json(out, report)
    checkpoint.save_json(config, dataclasses.asdict(cfg))
    return report, [out, config]


def run(args) -> int:
    import jax

    from bricklax import distributed
    from bricklax import evaluation as ev

    is_main = distributed.is_main()  # process 0 alone logs and writes the report and pictures
    log = _log if is_main else _quiet

    if args.compare:
        a, b = (ev.load_report(p) for p in args.compare)
        print(ev.format_compare(a, b, [str(p) for p in args.compare]))
        print(ev.paired_block(*args.compare))  # or why the two cannot be paired
        return 0
    cfg, policy, design_list, out = build(args)
    source = args.designs or (f"{len(design_list)} designs of the {cfg.split} split (training "
                              f"seed {cfg.split_seed})")
    n_ep = len(design_list) * (18 if cfg.full_wall else cfg.episodes_per_design)
    log(
        f"[eval] {policy.source} policy {policy.checkpoint or ''} on {source}, "
        f"{ev.engine_label(cfg)} on {jax.devices()[0].device_kind}"
        + (", full walls" if cfg.full_wall else
           f", {cfg.episodes_per_design} brick{'s' * (cfg.episodes_per_design != 1)} each")
        + f": {n_ep} episodes"
        + (f" in chunks of {cfg.worlds} worlds" if cfg.backend == "mjx" else "")
    )
    if cfg.backend == "mjx" and jax.devices()[0].platform == "cpu":
        hint = ev.cpu_time_hint(n_ep, cfg.episode_steps, cfg.full_wall, ev.engine_of(cfg))
        if hint:
            log(f"[eval] {hint}")
    progress = ev.Progress(n_ep)
    try:
        result = cli.run_interruptible(
            lambda: ev.evaluate(cfg, policy, design_list, log, progress), "eval", log,
            heartbeat=heartbeat(progress))
    except KeyboardInterrupt:
        if not is_main:
            return cli.INTERRUPTED
        # a second Ctrl-C: the report still lands; the handler is put back afterwards, so that
        # a caller of run() in this process (a test) keeps its Ctrl-C and its children theirs
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            report, written = write_partial(cfg, policy, design_list, progress, out)
            print(ev.format_report(report))
            print(f"[eval] interrupted: wrote the partial report {', '.join(map(str, written))}",
                  flush=True)
        finally:
            signal.signal(signal.SIGINT, previous)
        return cli.INTERRUPTED
    if not is_main:
        return 0
    print(ev.format_report(result.report))
    written = ev.write_outputs(result, cfg, out, log=log)
    print(f"[eval] wrote {', '.join(str(p) for p in written)}")
    return 0


def main(argv=None) -> int:
    try:
        args = parse_args(argv)
    except SystemExit as exc:  # bad flags (one line printed) or --help
        return int(exc.code or 0)
    if not args.compare:
        started = cli.start_processes("eval.py", args, Path(__file__).resolve(), argv)
        if started is not None:
            return started
    from bricklax import runtime
    from bricklax.checkpoint import CheckpointError

    runtime.enable_compilation_cache()
    try:
        return run(args)
    except (ValueError, CheckpointError, OSError) as exc:
        text = str(exc).strip().splitlines()
        print(f"eval.py: {text[0] if text else type(exc).__name__}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    code = main()
    if code == cli.INTERRUPTED:  # the worker thread may still be inside a JAX call
        cli.quit_now()
    sys.exit(code)
