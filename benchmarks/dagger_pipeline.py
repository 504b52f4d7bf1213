"""Time the DAgger phase end to end and measure the student on training and unseen designs.

    python benchmarks/dagger_pipeline.py --preset gpu --run-dir runs/bench_dagger

Trains with `train.py`'s code path (the batched expert as teacher), then rolls the trained
policy out on the training pool and on `--unseen` held-out designs (designs.unseen_split), every
world once per brick draw, and prints success rates with episode counts, wall-clock times and
samples/s (`eval.py` gives the full report of a saved policy).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

from benchmarks.common import make_evaluator, parse_overrides, teacher_factory
from bricklax import config
from bricklax.learn import dagger
from bricklax.sim import designs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="gpu")
    p.add_argument("--run-dir", type=Path, default=Path("runs/bench_dagger"))
    p.add_argument("--unseen", type=int, default=200)
    p.add_argument("--eval-worlds", type=int, default=2048)
    p.add_argument("--out", type=Path)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="DaggerConfig overrides, e.g. --set updates_per_chunk=1024")
    args = p.parse_args(argv)
    overrides = parse_overrides(args.set)
    cfg = dagger.config_from_args(args.preset, overrides)
    dev = jax.devices()[0]
    print(f"device {dev.device_kind}, jax {jax.__version__}, config {config.describe(cfg)}",
          flush=True)
    t0 = time.perf_counter()
    out = dagger.train(cfg, teacher_factory, args.run_dir, log=lambda s: print(s, flush=True))
    train_s = time.perf_counter() - t0
    train_pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    unseen = designs.unseen_split(args.unseen, seed=cfg.seed,
                                  n_train_per_template=cfg.designs_per_template).designs
    t0 = time.perf_counter()
    res = {
        "device": dev.device_kind, "train_s": round(train_s, 1),
        "iterations": out["iterations"], "episodes": out["episodes"],
        "train_pool": make_evaluator(cfg, train_pool, args.eval_worlds, 1)(out["params"]),
        "unseen": make_evaluator(cfg, unseen, args.eval_worlds, 2)(out["params"]),
    }
    res["eval_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res, indent=1))
    if args.out:
        args.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
