"""Train a bricklaying policy: `python train.py --phase dagger`, then `--phase sac`.

python train.py --phase dagger                       # CPU preset: a trained policy, see below
python train.py --phase dagger --preset smoke        # every piece in a few minutes
python train.py --phase dagger --preset gpu          # placement to the millimetre (one GPU)
python train.py --phase dagger --preset paper        # the paper's 1000 + 700 episodes and rule
python train.py --phase dagger --resume              # continue a killed run
python train.py --phase dagger --overwrite           # start afresh, the old run moved aside
python train.py --phase sac                          # fine-tune runs/default's DAgger policy
python train.py --phase sac --from runs/d --run-dir runs/s   # DAgger policy from another run
python train.py --phase sac --baseline               # SAC from scratch into runs/baseline
python train.py --phase dagger --preset gpu --devices 4     # data-parallel over 4 GPUs
python train.py --phase dagger --coordinator host0:12355 --num-processes 2 --process-id 0
                                                     # one of 2 processes (docs/training.md)
python train.py --phase dagger --preset gpu --wall-contacts rigid --integrator implicitfast \
    --substeps 4                                     # the cheapest physics (RESULTS.md)
python train.py --phase dagger --set env.wall_contacts=rigid --set batch_size=256
                                                     # any leaf of the config tree, dotted

The cpu preset (the default) trains a real policy on a laptop: on 2 CPU cores `--phase dagger`
takes under 30 minutes (64 worlds, 1,000 + 1,500 episodes, about 14,500 gradient steps) and
`--phase sac` fine-tunes it in about as long; the physics run in native MuJoCo there
(`--engine auto`), whose programs compile in 20-40 s each time (a host callback keeps them out
of jax's persistent cache). `--preset smoke` runs every piece in a few minutes without a
useful policy (tests, CI). Programs with the MJX step (`--engine mjx`, and every GPU run) are
cached (~/.cache/bricklax/jax, or $BRICKLAX_JAX_CACHE; BRICKLAX_JAX_CACHE=off: no cache), so a
second run or a resume skips most of their compile. The gpu preset trains for placement to the
millimetre in minutes on one GPU.

A phase started on a run directory that already holds that phase's run exits 2 unless
--resume (continue it) or --overwrite (move its files into <run-dir>.<phase>-<timestamp>/) is
given. Each phase ends with a "next:" line naming the command to run after it. Ctrl-C stops
a run after the current iteration with a checkpoint saved (exit 130; a second Ctrl-C quits at
once), and --resume continues it (checkpoints are also saved every 3 minutes).
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

from bricklax import cli

# the flags that set a leaf of the phase's config tree (sugar for --set KEY=VALUE): the dotted
# keys each one sets; --image-size sets both image sides, --substeps keeps the 40 ms control step
SETTING_FLAGS = {
    "n_worlds": ("n_worlds",),
    "bc_episodes": ("bc_episodes",),
    "dagger_episodes": ("dagger_episodes",),
    "episodes": ("episodes",),
    "image_size": ("env.image_height", "env.image_width"),
    "seed": ("seed",),
    "wall_contacts": ("env.wall_contacts",),
    "integrator": ("env.integrator",),
    "substeps": ("env.substeps",),
    "success": ("env.success",),
    "reward": ("env.reward",),
    "engine": ("env.engine",),
}
PHASE_ONLY = {"bc_episodes": "dagger", "dagger_episodes": "dagger", "episodes": "sac",
              "reward": "sac"}
PHASES = {
    "dagger": "behaviour cloning on expert demonstrations, then DAgger",
    "sac": "SAC fine-tuning from the DAgger checkpoint, or from scratch with --baseline",
}


def parse_args(argv=None):
    from bricklax.sim import engine

    p = cli.parser("train.py", __doc__)
    p.add_argument("--phase", choices=sorted(PHASES), required=True)
    p.add_argument(
        "--preset",
        choices=("cpu", "exact", "smoke", "gpu", "paper", "vision", "vision_gpu", "as_built",
                 "as_built_gpu"),
        default="cpu",
        help="cpu (default): a policy that reads its cameras, trained under the grasp offset "
        "and camera noise the state does not show, in under 30 minutes a phase on 2 CPU cores; "
        "exact: the exact cell (the brick welded at the tool centre, perfect cameras); smoke: "
        "every piece of the pipeline in a few minutes, not a trained policy; gpu: placement to "
        "the millimetre on one GPU, exact cell; paper: the paper's episode budget, end rule "
        "and reward; vision, vision_gpu: exact and gpu under the offset and noise, with both "
        "cameras (vision: the five-layer encoder on 32 px, pretrained/dagger_vision's recipe); "
        "as_built, as_built_gpu: those with the wall set out and laid off its design, seen by "
        "the cameras only",
    )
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
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any leaf of the phase's config tree by its dotted key, typed by the field, "
        "e.g. --set batch_size=256 --set env.wall_contacts=rigid (repeatable; applied after "
        "the flags above). The keys: the fields of DaggerConfig / SacConfig, env.* those of "
        "EnvConfig",
    )
    physics = p.add_argument_group(
        "training physics (either phase, the env.* keys of the config tree; not inherited by "
        "--phase sac; eval.py keeps the env's full physics)")
    physics.add_argument("--wall-contacts", help="physics, analytic, kinematic or rigid "
                         "(EnvConfig.wall_contacts; default: the preset's)")
    physics.add_argument("--integrator", help="euler or implicitfast (default: the MJCF's Euler)")
    physics.add_argument("--substeps", type=int,
                         help="physics steps per 40 ms control step (default 8: 5 ms each)")
    physics.add_argument("--engine", choices=engine.ENGINES,
                         help="what steps the physics: mjx, native (MuJoCo's C step, a "
                         "hundred times MJX on a CPU) or auto (default: native on a CPU, mjx on "
                         "a GPU)")
    physics.add_argument("--success", help="the training episode's end rule: strict (a brick "
                         "is placed at rest within 10 mm / 2 deg) or paper (0.15 m / 7 deg); "
                         "default: the preset's")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="start afresh on a run directory that holds this phase's run: its files are moved "
        "into <run-dir>.<phase>-<timestamp>/ (the DAgger phase moves the SAC files and "
        "reports built on it too)",
    )
    p.add_argument(
        "--tensorboard",
        action="store_true",
        help="also write the metrics rows as TensorBoard scalars into <run-dir>/tensorboard/"
        "<phase> (needs the extra: pip install -e '.[tensorboard]')",
    )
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
    cli.add_process_flags(p)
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


LOG_LINES = threading.Event()  # cleared on the processes other than 0 of a multi-process run
LOG_LINES.set()


def _log(line: str) -> None:
    if LOG_LINES.is_set():
        print(line, flush=True)


def _scalar_writer(args, phase: str):
    """The TensorBoard writer of --tensorboard (None without the flag)."""
    if not args.tensorboard or not LOG_LINES.is_set():  # process 0 writes them
        return None
    from bricklax.runtime import ScalarWriter

    return ScalarWriter(args.run_dir / "tensorboard" / phase, phase)


def _preset_flag(args) -> str:
    return "" if args.preset == "cpu" else f" --preset {args.preset}"


def eval_command(run_dir: Path, preset: str) -> str:
    """The evaluation to run after training: the full 200 x 18 (minutes on a GPU, or on a CPU
    with the native engine), a sample after a smoke run."""
    size = " --unseen 20 --episodes-per-design 1" if preset == "smoke" else ""
    return f"python eval.py --checkpoint {run_dir}{size}"


def _spent(out: dict) -> str:
    text = f"{out['wall_s']:.0f} s"
    if out["session_s"] < out["wall_s"] - 1:
        text += f" ({out['session_s']:.0f} s in this session, the rest before the resume)"
    return text


def _train_phase(train_fn, args, phase: str, *train_args, **train_kwargs) -> dict:
    """`train_fn` (dagger.train or sac.train) with what both phases pass from the command line:
    resume, devices, the console log, the TensorBoard rows and the Ctrl-C stop."""
    writer = _scalar_writer(args, phase)
    try:
        return train_fn(
            *train_args, resume=args.resume, log=_log, devices=args.devices,
            on_row=None if writer is None else writer.add_row, stop=STOP.is_set,
            **train_kwargs,
        )
    finally:
        if writer is not None:
            writer.close()


def overrides_of(args, phase: str) -> dict:
    """The dotted overrides of the command line for `phase`: the setting flags of that phase
    given, then every --set (a one-line ValueError for a malformed one)."""
    from bricklax.sim import contract

    flags = {flag: keys for flag, keys in SETTING_FLAGS.items()
             if PHASE_ONLY.get(flag, phase) == phase}
    substeps = getattr(args, "substeps", None)
    derived = {} if substeps is None else {"env.physics_dt": contract.CONTROL_DT / substeps}
    return cli.overrides_of(args, flags, derived)


def run_dagger(args) -> int:
    import jax

    from bricklax import config
    from bricklax.expert import make_expert_policy
    from bricklax.learn import dagger, rundir

    cfg = dagger.config_from_args(args.preset, overrides_of(args, "dagger"))
    _log(f"[dagger] device {jax.devices()[0].device_kind}, config {config.describe(cfg)}")
    out = _train_phase(dagger.train, args, "dagger", cfg, make_expert_policy, args.run_dir)
    if out.get("stopped"):
        return _stopped(args)
    _log(
        f"[dagger] done: {out['iterations']} iterations, {out['episodes']:.0f} episodes in "
        f"{_spent(out)}; policy in {args.run_dir / rundir.POLICY_DIRS['dagger']}, metrics in "
        f"{args.run_dir / 'metrics.csv'}"
    )
    _log(
        f"[dagger] next: python train.py --phase sac{_preset_flag(args)} --run-dir "
        f"{args.run_dir}   (or evaluate this policy: {eval_command(args.run_dir, args.preset)})"
    )
    return 0


def run_sac(args) -> int:
    import jax

    from bricklax import config
    from bricklax.learn import rundir, sac

    overrides = overrides_of(args, "sac")
    policy = spec = None
    if not args.baseline:
        source = args.from_dir or args.run_dir
        policy, spec = rundir.dagger_policy(source)
        if not spec.tool_features:
            raise ValueError(
                f"the DAgger policy in {source} was trained without the tool features "
                "(dagger.tool_features=false, an ablation); SAC fine-tunes only policies that "
                "take them"
            )
        if args.image_size not in (None, spec.image_size):
            raise ValueError(
                f"--image-size {args.image_size} does not match the DAgger policy's "
                f"{spec.image_size} px in {source}"
            )
        # fine-tune on the DAgger run's image size, training pool, time limit and seed (the
        # seed draws the pool), unless the command line says otherwise
        inherited = rundir.inherited_settings(source, spec)
        overrides = {**inherited, **overrides,
                     "env.image_height": spec.image_size, "env.image_width": spec.image_size}
    cfg = sac.config_from_args(args.preset, overrides)
    if policy is not None and LOG_LINES.is_set():  # process 0 writes the run's files
        rundir.carry_config(source, args.run_dir)
    _log(f"[sac] device {jax.devices()[0].device_kind}, config {config.describe(cfg)}")
    out = _train_phase(sac.train, args, "sac", cfg, args.run_dir, policy_params=policy,
                       parent_spec=spec)
    if out.get("stopped"):
        return _stopped(args)
    _log(
        f"[sac] done: {out['iterations']} iterations, {out['episodes']:.0f} episodes, "
        f"{out['grad_steps']} gradient steps in {_spent(out)}; policy in "
        f"{args.run_dir / rundir.POLICY_DIRS['sac']}, metrics in {args.run_dir / 'metrics_sac.csv'}"
    )
    _log(f"[sac] next: {eval_command(args.run_dir, args.preset)}")
    return 0


STOP = threading.Event()  # set by the first Ctrl-C: save a checkpoint after this iteration
# what Ctrl-C says: the first stops the phase after its iteration, a second quits at once
CTRL_C = cli.GracefulStop(
    STOP,
    stopping="train.py: Ctrl-C: stopping after the current iteration to save a checkpoint "
    "(Ctrl-C again to quit at once)",
    quitting="train.py: stopped at once; the work since the last checkpoint is lost",
)


def resume_command(args) -> str:
    flags = " --baseline" if args.baseline else ""
    if args.from_dir is not None:
        flags += f" --from {args.from_dir}"
    return (f"python train.py --phase {args.phase}{_preset_flag(args)}{flags} --resume "
            f"--run-dir {args.run_dir}")


def _stopped(args) -> int:
    _log(f"[{args.phase}] next: {resume_command(args)}   (continues from that checkpoint)")
    return cli.INTERRUPTED


def check_run_dir(args, main: bool = True) -> str | None:
    """None when the phase may start on --run-dir; else the one-line refusal. With --overwrite
    the phase's old files are moved aside first (printed), by process 0 alone (`main`) in a
    multi-process run."""
    from bricklax.learn import rundir

    if args.resume and args.overwrite:
        return "--resume continues the run in --run-dir, --overwrite starts afresh: pick one"
    if args.resume:
        return None
    found = rundir.existing(args.run_dir, args.phase)
    if not found:
        return None
    if not args.overwrite:
        return rundir.refusal(args.run_dir, args.phase, found)
    if not main:
        return None
    moved = rundir.move_aside(args.run_dir, args.phase)
    _log(f"[{args.phase}] moved the earlier {args.phase} run of {args.run_dir} into {moved}")
    return None


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"


def set_deterministic() -> None:
    """Ask XLA for deterministic GPU kernels (no atomics in reductions and scatters, no
    autotuned convolution algorithm that differs between machines); must run before jax starts
    its backend (XLA reads the flags then; importing jax, as parse_args does, is early
    enough)."""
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
    started = cli.start_processes("train.py", args, Path(__file__).resolve(), argv)
    if started is not None:
        return started
    from bricklax import distributed, runtime

    if not distributed.is_main():
        LOG_LINES.clear()
    if args.tensorboard:
        try:
            runtime.require_tensorboard()
        except runtime.MissingExtraError as exc:
            print(f"train.py: {exc}", file=sys.stderr)
            return 2
    refused = check_run_dir(args, distributed.is_main())
    if refused is not None:
        print(f"train.py: {refused}", file=sys.stderr)
        return 2
    distributed.barrier("train.py: run directory checked")  # process 0 may have moved files
    from bricklax.checkpoint import CheckpointError

    runtime.enable_compilation_cache()
    STOP.clear()
    phase = run_dagger if args.phase == "dagger" else run_sac
    try:
        return cli.run_interruptible(lambda: phase(args), "train", _log, CTRL_C)
    except (ValueError, CheckpointError, runtime.MissingExtraError) as exc:
        print(f"train.py: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
