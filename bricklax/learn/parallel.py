"""Data parallelism over a 1-D device mesh with JAX's own sharding (GSPMD), no pmap.

The mesh has one axis, "worlds". Training state is placed once before the first jitted
iteration: arrays with a world (or dataset row) axis are sharded along it, everything else
(network parameters, optimizer state, PRNG keys, counters) is replicated. `jax.jit` then
propagates the shardings through the iteration: every device steps its own worlds, and the mean
of a loss over a batch sharded along "worlds" becomes a local mean plus an all-reduce, so the
gradients every device applies to its replica of the parameters are the same.

`devices=None` everywhere means "do nothing": the single-device code path is untouched.
`devices=0` means all devices (`jax.devices()`, which spans every process after
`jax.distributed.initialize`, bricklax/distributed.py).

Several processes: the mesh always spans every process's devices (None and 0 both mean all of
them; a process steps only the worlds on its own devices). Every process computes the same
initial state from the seed; `shard` and `replicate` then build each global array from this
process's part of it (`jax.make_array_from_process_local_data`: its rows of a sharded axis,
the whole of a replicated array), so no process sends another its initial data.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

AXIS = "worlds"


def resolve(devices: int | None) -> int | None:
    """The device count a `devices` argument asks for: None stays None, 0 means all devices;
    a one-line ValueError when more are asked for than exist."""
    available = len(jax.devices())
    if jax.process_count() > 1:  # the mesh spans every process's devices
        if devices not in (None, 0, available):
            raise ValueError(
                f"--devices {devices}: a run of {jax.process_count()} processes trains over "
                f"all {available} devices of them; leave --devices out (or pass 0)"
            )
        return available
    if devices is None:
        return None
    if devices == 0:
        return available
    if devices < 0 or devices > available:
        raise ValueError(
            f"--devices {devices}: this process sees {available} {jax.default_backend()} "
            f"device(s); pass 1..{available} (or 0 for all)"
        )
    return int(devices)


def make_mesh(devices: int | None) -> Mesh:
    """A 1-D mesh over the first `devices` devices (0 or None: all), axis name "worlds"."""
    n = resolve(0 if devices is None else devices)
    return Mesh(jax.devices()[:n], (AXIS,))


def check_divisible(name: str, value: int, n_devices: int) -> None:
    """A one-line ValueError unless `value` (worlds, batch, rows) splits evenly over devices."""
    if value % n_devices:
        raise ValueError(
            f"{name} = {value} is not divisible by {n_devices} devices: choose a multiple of "
            f"{n_devices} (or fewer devices)"
        )


def check_devices(n_worlds: int, batch_size: int, devices: int | None) -> Mesh | None:
    """A training phase's mesh for `devices` (None: none) after one-line checks that its worlds
    and minibatch split evenly over them."""
    n = resolve(devices)
    if n is None:
        return None
    check_divisible("n_worlds", n_worlds, n)
    check_divisible("batch_size", batch_size, n)
    return make_mesh(n)


def sharded(mesh: Mesh, axis: int = 0) -> NamedSharding:
    """Sharding of an array split along `axis` over the mesh, replicated elsewhere."""
    return NamedSharding(mesh, P(*([None] * axis), AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def tree_shardings(tree, mesh: Mesh, size: int, axis: int = 0):
    """Per leaf: sharded along `axis` where that axis has length `size`, else replicated."""
    n = mesh.devices.size
    check_divisible("the sharded axis", size, n)

    def one(x):
        if getattr(x, "ndim", 0) > axis and x.shape[axis] == size:
            return sharded(mesh, axis)
        return replicated(mesh)

    return jax.tree.map(one, tree)


def put(tree, shardings):
    """`tree` placed with `shardings` (a sharding or a tree of them). In one process a
    `device_put`; across processes each global array is built from this process's part of
    the leaf (every process holds the whole leaf, the same on all)."""
    if jax.process_count() == 1:
        return jax.device_put(tree, shardings)
    if isinstance(shardings, jax.sharding.Sharding):
        shardings = jax.tree.map(lambda _: shardings, tree)
    return jax.tree.map(_from_local_part, tree, shardings)


def _from_local_part(x, sharding: NamedSharding):
    """The global array of `x` under `sharding`, from the block of `x` this process's devices
    hold (contiguous: the mesh lists each process's devices together)."""
    x = np.asarray(x)
    indices = sharding.addressable_devices_indices_map(x.shape).values()
    block = tuple(
        slice(min(i[d].start or 0 for i in indices),
              max(x.shape[d] if i[d].stop is None else i[d].stop for i in indices))
        for d in range(x.ndim)
    )
    return jax.make_array_from_process_local_data(sharding, np.asarray(x[block]), x.shape)


def shard(tree, mesh: Mesh, size: int, axis: int = 0):
    """`tree` with every leaf whose `axis` has length `size` sharded along it, the rest
    replicated (a one-line ValueError when `size` does not split over the mesh)."""
    return put(tree, tree_shardings(tree, mesh, size, axis))


def replicate(tree, mesh: Mesh):
    """`tree` with every leaf replicated on all devices of the mesh."""
    return put(tree, replicated(mesh))


def shardings_of(tree):
    """The sharding of every leaf (to pin a jitted function's outputs to its inputs')."""
    return jax.tree.map(lambda x: x.sharding, tree)


def to_host(tree):
    """Replicated arrays as host (numpy) arrays, read from this process's first local copy
    (so it also works when the mesh spans several hosts), for files any device count reads."""
    return jax.tree.map(lambda x: jax.device_get(x.addressable_data(0)), tree)


def constrain_batch(tree, mesh: Mesh):
    """Inside jit: a minibatch (leading batch axis) split over the mesh, so the loss and its
    gradient are computed data-parallel and reduced across devices."""
    return jax.lax.with_sharding_constraint(tree, sharded(mesh))


def constrain(tree, shardings):
    """Inside jit: pin a pytree (e.g. a scan carry) to the given shardings."""
    return jax.lax.with_sharding_constraint(tree, shardings)
