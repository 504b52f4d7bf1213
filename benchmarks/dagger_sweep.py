"""DAgger config variants side by side, in one process: train each, evaluate each the same way.

    python benchmarks/dagger_sweep.py --preset gpu --out-dir runs/sweep \\
        --variant base --variant more_updates:updates_per_chunk=2000 \\
        --variant few_worlds:n_worlds=256,updates_per_chunk=800

Each `--variant NAME[:KEY=VALUE,...]` is the preset with those DaggerConfig fields replaced;
keys written `expert.FIELD` set the teacher's ExpertConfig instead (e.g. expert.align_pos_low).
Every variant trains with train.py's code path (run directory `--work-dir/NAME`, outside
`--out-dir` since it holds the dataset checkpoint), then its deterministic policy runs one
episode per world on the training pool and on `--unseen` held-out designs (the evaluators are
compiled once and shared). `--out-dir` gets each variant's metrics.csv and policy
(`NAME/policy_dagger`, for eval.py --checkpoint), `sweep.json` and the table printed last:
success, strict success, collisions, time-outs and what the time-outs looked like (median
final error, brick speed, share inside the paper's tolerance).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import jax

from benchmarks import common
from bricklax import config
from bricklax.learn import dagger, rundir
from bricklax.sim import designs


def parse_variant(text: str) -> tuple[str, dict]:
    """'name:a=1,b=2' -> ('name', {'a': 1, 'b': 2}); 'name' alone is the preset itself."""
    name, _, rest = text.partition(":")
    if not name:
        raise ValueError(f"variant {text!r} has no name: write NAME or NAME:KEY=VALUE,...")
    return name, common.parse_overrides([p for p in rest.split(",") if p])


def split_expert(overrides: dict):
    """(DaggerConfig overrides, the teacher's ExpertConfig from the `expert.` keys)."""
    expert = {k.removeprefix("expert."): v for k, v in overrides.items()
              if k.startswith("expert.")}
    rest = {k: v for k, v in overrides.items() if not k.startswith("expert.")}
    return rest, common.expert_config(expert)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="gpu", choices=sorted(dagger.PRESETS))
    p.add_argument("--variant", action="append", default=[], metavar="NAME[:KEY=VALUE,...]")
    p.add_argument("--out-dir", type=Path, default=Path("runs/sweep"))
    p.add_argument("--work-dir", type=Path, default=Path("/tmp/bricklax_sweep"))
    p.add_argument("--unseen", type=int, default=200)
    p.add_argument("--eval-worlds", type=int, default=2048)
    args = p.parse_args(argv)
    try:
        variants = [parse_variant(v) for v in (args.variant or ["base"])]
        configs, experts = {}, {}
        for name, overrides in variants:
            overrides, experts[name] = split_expert(overrides)
            configs[name] = dagger.config_from_args(args.preset, overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    log = lambda s: print(s, flush=True)  # noqa: E731
    log(f"device {dev.device_kind}, jax {jax.__version__}, {len(configs)} variants")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    evaluators: dict = {}
    results = {}
    for name, cfg in configs.items():
        log(f"== {name}: {config.describe(cfg)} expert {experts[name]}")
        run_dir = args.work_dir / name
        shutil.rmtree(run_dir, ignore_errors=True)
        t0 = time.perf_counter()
        teacher = lambda env, e=experts[name]: common.teacher_factory(env, e)  # noqa: E731
        out = dagger.train(cfg, teacher, run_dir, log=log)
        train_s = time.perf_counter() - t0
        shutil.copy(run_dir / "metrics.csv", args.out_dir / f"metrics_{name}.csv")
        # the trained policy alone (a few MB; eval.py --checkpoint takes the directory)
        policy_dir = rundir.POLICY_DIRS["dagger"]
        shutil.copytree(run_dir / policy_dir, args.out_dir / name / policy_dir, dirs_exist_ok=True)
        env_key = (cfg.env, cfg.designs_per_template, cfg.seed)
        if env_key not in evaluators:
            train_pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
            unseen = designs.unseen_split(args.unseen, seed=cfg.seed,
                                          n_train_per_template=cfg.designs_per_template).designs
            evaluators[env_key] = {
                "train": common.make_evaluator(cfg, train_pool, args.eval_worlds, 1),
                "unseen": common.make_evaluator(cfg, unseen, args.eval_worlds, 2),
            }
        t0 = time.perf_counter()
        res = {"config": dataclasses.asdict(cfg), "expert": dataclasses.asdict(experts[name]),
               "train_s": round(train_s, 1),
               "iterations": out["iterations"], "episodes": out["episodes"]}
        for pool_name, evaluate in evaluators[env_key].items():
            res[pool_name] = evaluate(out["params"])
        res["eval_s"] = round(time.perf_counter() - t0, 1)
        results[name] = res
        log(f"== {name} done: {json.dumps(res)}")
        (args.out_dir / "sweep.json").write_text(json.dumps(
            {"device": dev.device_kind, "jax": jax.__version__, "variants": results}, indent=1
        ))
    log(table(results))
    return 0


def table(results: dict) -> str:
    cols = ("success_rate", "strict_success_rate", "collision_rate", "timeout_rate",
            "timeout_pos_err_m", "timeout_speed_m_s", "timeout_in_tolerance")
    head = "| variant | train s | iters | " + " | ".join(
        f"{pool} {c.replace('_rate', '')}" for pool in ("train", "unseen") for c in cols[:4]
    ) + " | unseen " + " | unseen ".join(c for c in cols[4:]) + " |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, r in results.items():
        cells = [name, f"{r['train_s']:.0f}", str(r["iterations"])]
        cells += [f"{r[pool][c]:.3f}" for pool in ("train", "unseen") for c in cols[:4]]
        cells += [f"{r['unseen'].get(c, float('nan')):.3f}" for c in cols[4:]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
