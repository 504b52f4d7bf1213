"""The DAgger policy of a run as it stood at one of its kept checkpoints, written as a run
directory that `eval.py --checkpoint` reads: a point of the budget curve without a second run
(its learning rate had not finished its decay, unlike a run planned that short).

    python benchmarks/diagnose/policy_at_step.py runs/cpu 95 runs/levers/cpu_it95
    python eval.py --checkpoint runs/levers/cpu_it95 --unseen 200
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np

from bricklax import checkpoint
from bricklax.learn import dagger, networks, rundir


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path, help="a DAgger run directory with checkpoints")
    p.add_argument("step", type=int, help="the checkpoint's iteration (see checkpoints/dagger)")
    p.add_argument("out", type=Path, help="the run directory to write")
    args = p.parse_args(argv)
    cfg = rundir.phase_config(args.run_dir, "dagger", dagger.DaggerConfig)
    if cfg is None:
        print(f"error: no DAgger config in {args.run_dir}", file=sys.stderr)
        return 2
    ckpt = checkpoint.Checkpointer(args.run_dir / "checkpoints" / "dagger")
    if args.step not in ckpt.all_steps():
        print(f"error: no checkpoint {args.step} in {ckpt.directory} (kept: "
              f"{ckpt.all_steps()})", file=sys.stderr)
        return 2
    # The params lead the state's leaves (DaggerState's first field), so they are read by
    # position from the raw checkpoint: that holds across changes to the env state's layout.
    spec = dagger.policy_spec(cfg)
    module = networks.policy_module(spec)
    like = dagger.init_params(cfg, module)
    template, treedef = jax.tree.flatten(like)
    raw, meta = ckpt.restore(args.step)
    ckpt.close()
    stored = raw["leaves"]
    stored = [stored[str(i)] for i in range(len(stored))] if isinstance(stored, dict) else stored
    leaves = [np.asarray(x) for x in stored[: len(template)]]
    if [x.shape for x in leaves] != [t.shape for t in template]:
        print(f"error: the first leaves of checkpoint {args.step} are not this config's policy "
              "parameters", file=sys.stderr)
        return 2
    params = jax.tree.unflatten(treedef, leaves)
    at = {k: meta[k] for k in ("iteration", "episodes", "wall_s")}
    rundir.write_config(args.out, "dagger", cfg, checkpoint_of={"run_dir": str(args.run_dir), **at})
    rundir.save_policy(args.out, "dagger", params, spec)
    print(f"{args.out}: the policy of {args.run_dir} at iteration {at['iteration']} "
          f"({at['episodes']:.0f} episodes, {at['wall_s'] / 60:.1f} min of training)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
