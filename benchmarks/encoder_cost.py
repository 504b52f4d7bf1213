"""The cost of one DAgger update for each image encoder, image size and batch.

    python benchmarks/encoder_cost.py [--cameras both] [--sizes 32 24] [--batches 256 128]

For each encoder of `networks.ENCODERS`, each image side and each batch: one Adam step of the
behaviour-cloning loss (`dagger.losses.bc_loss`) on the policy `networks.policy_module` builds,
timed inside a `lax.scan` of `--steps` steps as DAgger's UPDATE runs them (median of
`--repeats` calls after a warm-up). Prints milliseconds per step and the policy's parameter
count. Nothing else should run beside it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import optax

from benchmarks.common import device_header
from bricklax.learn import networks
from bricklax.learn.dagger.losses import bc_loss
from bricklax.learn.spec import PolicySpec


def step_ms(spec: PolicySpec, batch: int, steps: int, repeats: int) -> tuple[float, int]:
    """(milliseconds per Adam step in a scan of `steps`, parameter count) for `spec`'s policy."""
    module = networks.policy_module(spec)
    obs = {"image": jnp.zeros((batch, *spec.image_shape), jnp.uint8),
           "state": jnp.zeros((batch, networks.STATE_DIM), jnp.float32)}
    params = networks.init_policy(jax.random.key(0), spec.image_shape, module=module)
    label = jnp.zeros((batch, networks.ACTION_DIM), jnp.float32)
    tx = optax.adam(3e-4)

    @jax.jit
    def run(params, opt_state):
        def body(carry, _):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(bc_loss)(params, module, obs, label)
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        return jax.lax.scan(body, (params, opt_state), None, length=steps)

    opt_state = tx.init(params)
    jax.block_until_ready(run(params, opt_state))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(params, opt_state))
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times) / steps, networks.count_params(params)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cameras", default="both", choices=("static", "wrist", "both"))
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 24])
    p.add_argument("--batches", type=int, nargs="+", default=[256, 128])
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    print(f"{device_header()}, {os.cpu_count()} cores, cameras {args.cameras}", flush=True)
    print("\n| encoder | image | batch | ms per update | parameters |\n|---|---:|---:|---:|---:|")
    for encoder in networks.ENCODERS:
        for size in args.sizes:
            for batch in args.batches:
                spec = PolicySpec(image_size=size, cameras=args.cameras, encoder=encoder)
                ms, n = step_ms(spec, batch, args.steps, args.repeats)
                print(f"| {encoder} | {size} px | {batch} | {ms:.1f} | {n:,} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
