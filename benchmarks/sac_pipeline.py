"""DAgger -> SAC fine-tuning against SAC from scratch at the same budget (the paper's Figure 3).

    python benchmarks/sac_pipeline.py --preset gpu --out-dir runs/bench_sac
    python benchmarks/sac_pipeline.py --preset cpu --out-dir /tmp/bench_sac \\
        --dagger-set bc_episodes=4 dagger_episodes=4 n_worlds=4 --sac-set episodes=4 n_worlds=4

Runs, in this process and with train.py's code path: DAgger (`out-dir/dagger_sac`), SAC
fine-tuning from its policy into the same run directory (as `--phase dagger` then `--phase sac`
with one `--run-dir`), and the baseline, SAC from scratch with the same config and episode budget
(`out-dir/baseline`). Times each phase, evaluates each policy as soon as it exists with
deterministic actions (one episode per world, no auto-reset) on the training pool and on
`--unseen` held-out designs, saves `summary.json` after every step, and writes
`sac_vs_baseline.png` (reward and success against episodes, both runs) and `summary.json` into
`--out-dir`.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import jax

from benchmarks.common import expert_config, make_evaluator, parse_overrides, teacher_factory
from bricklax import config
from bricklax.learn import dagger, rundir, sac
from bricklax.sim import designs


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def plot_comparison(runs: dict[str, Path], out: Path, dagger_episodes: float | None):
    """Reward and success against SAC episodes, one line per run (the paper's Figure 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for label, run_dir in runs.items():
        rows = sac.episode_rows(_rows(run_dir / "metrics_sac.csv"))
        ep = [float(r["episodes"]) for r in rows]
        for ax, key in zip(axes, ("mean_return", "success_rate"), strict=True):
            ax.plot(ep, [float(r[key]) for r in rows], marker=".", label=label)
    for ax, title in zip(
        axes, ("mean episodic reward", "success rate (0.15 m / 7 deg)"), strict=True
    ):
        ax.set_xlabel("SAC episodes (all worlds)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()
    note = f" (after {dagger_episodes:.0f} DAgger episodes)" if dagger_episodes else ""
    fig.suptitle(f"DAgger + SAC{note} against SAC from scratch, same budget")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="gpu", choices=sorted(sac.PRESETS))
    p.add_argument("--out-dir", type=Path, default=Path("runs/bench_sac"))
    p.add_argument("--dagger-set", nargs="*", metavar="KEY=VALUE", help="DaggerConfig fields")
    p.add_argument("--sac-set", nargs="*", metavar="KEY=VALUE", help="SacConfig fields")
    p.add_argument("--expert-set", nargs="*", metavar="KEY=VALUE",
                   help="ExpertConfig fields of DAgger's teacher")
    p.add_argument("--unseen", type=int, default=200, help="held-out designs to evaluate on")
    p.add_argument("--eval-worlds", type=int, default=1024)
    p.add_argument("--skip-baseline", action="store_true")
    p.add_argument("--dagger-policy", type=Path, metavar="RUN_DIR",
                   help="fine-tune this run's saved DAgger policy instead of training one")
    args = p.parse_args(argv)

    dcfg = dagger.config_from_args(args.preset, parse_overrides(args.dagger_set))
    # SAC fine-tunes on DAgger's image size, training pool and time limit unless told otherwise
    shared = {"env.image_height": dcfg.image_size, "env.image_width": dcfg.image_size,
              "env.max_steps": dcfg.env.max_steps, "env.wall_contacts": dcfg.env.wall_contacts,
              "designs_per_template": dcfg.designs_per_template}
    scfg = sac.config_from_args(args.preset, {**shared, **parse_overrides(args.sac_set)})
    dev = jax.devices()[0]
    log = lambda s: print(s, flush=True)  # noqa: E731
    log(
        f"device {dev.device_kind}, jax {jax.__version__}\n dagger {config.describe(dcfg)}\n"
        f" sac {config.describe(scfg)}"
    )
    args.out_dir.mkdir(parents=True, exist_ok=True)
    main_dir, base_dir = args.out_dir / "dagger_sac", args.out_dir / "baseline"
    res = {
        "device": dev.device_kind,
        "jax": jax.__version__,
        "dagger_config": config.to_dict(dcfg),
        "sac_config": config.to_dict(scfg),
        "expert_set": args.expert_set,
        "phases": {},
    }

    def timed(name, fn):
        t0 = time.perf_counter()
        out = fn()
        res["phases"][name] = {
            "wall_s": round(time.perf_counter() - t0, 1),
            "episodes": out["episodes"],
            "iterations": out["iterations"],
        }
        if "grad_steps" in out:
            res["phases"][name]["grad_steps"] = out["grad_steps"]
        log(f"== {name}: {res['phases'][name]}")
        save()  # after every phase, so a run killed later keeps what it measured
        return out

    def save():
        (args.out_dir / "summary.json").write_text(json.dumps(res, indent=1, default=str))

    pools = {
        "train_pool": designs.training_pool(dcfg.designs_per_template, seed=dcfg.seed).designs,
        "unseen": designs.unseen_split(
            args.unseen, seed=dcfg.seed, n_train_per_template=dcfg.designs_per_template
        ).designs,
    }
    evaluators = {name: make_evaluator(scfg, pool, args.eval_worlds, seed=1)
                  for name, pool in pools.items()}
    res["eval"] = {name: {} for name in pools}
    res["eval_s"] = 0.0

    def evaluate(policy_name, params):
        """Both pools, as soon as a policy exists (a run cut short keeps what it measured)."""
        t0 = time.perf_counter()
        for pool_name, fn in evaluators.items():
            res["eval"][pool_name][policy_name] = fn(params)
            log(f"== eval {policy_name} on {pool_name}: "
                f"{json.dumps(res['eval'][pool_name][policy_name])}")
        res["eval_s"] = round(res["eval_s"] + time.perf_counter() - t0, 1)
        save()

    ecfg = expert_config(parse_overrides(args.expert_set))
    teacher = lambda env: teacher_factory(env, ecfg)  # noqa: E731
    if args.dagger_policy is None:
        d_out = timed("dagger", lambda: dagger.train(dcfg, teacher, main_dir, log=log))
    else:  # a policy trained earlier (benchmarks/dagger_sweep.py keeps them)
        params, spec = rundir.dagger_policy(args.dagger_policy)
        d_out = {"params": params, "episodes": dcfg.bc_episodes + dcfg.dagger_episodes,
                 "spec": spec}
        log(f"== dagger: loaded {args.dagger_policy} ({spec})")
    evaluate("dagger", d_out["params"])
    s_out = timed(
        "sac_finetune", lambda: sac.train(scfg, main_dir, policy_params=d_out["params"],
                                          parent_spec=d_out["spec"], log=log)
    )
    res["dagger_plus_sac_s"] = round(
        sum(v["wall_s"] for k, v in res["phases"].items() if k != "sac_baseline"), 1
    )
    evaluate("dagger_sac", s_out["params"])
    runs = {"DAgger + SAC": main_dir}
    plot_comparison(runs, args.out_dir / "sac_vs_baseline.png", d_out["episodes"])
    if not args.skip_baseline:
        b_out = timed("sac_baseline", lambda: sac.train(scfg, base_dir, log=log))
        evaluate("sac_baseline", b_out["params"])
        runs["SAC from scratch"] = base_dir
        plot_comparison(runs, args.out_dir / "sac_vs_baseline.png", d_out["episodes"])
    save()
    log(json.dumps({k: res[k] for k in ("phases", "dagger_plus_sac_s", "eval")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
