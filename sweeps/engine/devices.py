"""Devices for batch work: one host device per CPU core, and the batch axis sharded over all.

On CPU, XLA runs one small program on one thread; splitting the batch over one host
device per core (`--xla_force_host_platform_device_count`) uses every core. This must
be set before JAX starts, so the CLI calls `configure_host_devices()` first thing.
A GPU or TPU platform is unaffected (the flag only shapes the CPU platform).
"""

from __future__ import annotations

import os


def configure_host_devices(count: int | None = None) -> None:
    """Ask XLA for `count` (default: the CPU count) host devices, unless XLA_FLAGS sets it."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return
    if count is None:
        count = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={max(1, count)}".strip()


def batch_mesh(batch: int):
    """A 1-D mesh over the largest number of devices that divides `batch`."""
    import jax
    import numpy as np
    from jax.sharding import Mesh
    devs = jax.devices()
    k = len(devs)
    while batch % k:
        k -= 1
    return Mesh(np.array(devs[:k]), ("batch",))


def shard_leading(tree, mesh):
    """Place every leaf with its FIRST axis split over the mesh's 'batch' axis."""
    import jax
    import numpy as np
    from jax.sharding import NamedSharding, PartitionSpec as P

    def put(x):
        ok = np.ndim(x) and x.shape[0] % mesh.size == 0
        return place(x, NamedSharding(mesh, P("batch") if ok else P()))
    return jax.tree_util.tree_map(put, tree)


def shard_trailing(tree, mesh):
    """Place every leaf with its LAST axis split over the mesh (leading-component layout)."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec as P

    def put(x):
        spec = P(*([None] * (x.ndim - 1) + ["batch"])) if x.ndim and x.shape[-1] % mesh.size == 0 and x.shape[-1] > 1 else P()
        return jax.device_put(x, NamedSharding(mesh, spec))
    return jax.tree_util.tree_map(put, tree)


def replicate(tree, mesh):
    from jax.sharding import NamedSharding, PartitionSpec as P
    import jax
    return jax.tree_util.tree_map(lambda x: place(x, NamedSharding(mesh, P())), tree)


# --- several hosts (jax.distributed) ------------------------------------------------------

def initialize_distributed(coordinator=None, num_processes=None, process_id=None) -> None:
    """`jax.distributed.initialize` (all three given, or none: the cluster's auto-detection).
    Every process then runs the same command; the mesh spans all processes' devices."""
    import jax
    if coordinator is None:
        jax.distributed.initialize()
    else:
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                                   process_id=process_id)


def place(x, sharding):
    """`jax.device_put` in one process; with several, each process holds the same full host
    value and supplies the shards of its own devices (`make_array_from_callback`)."""
    import jax
    import numpy as np
    if jax.process_count() == 1:
        return jax.device_put(x, sharding)
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def fetch(tree):
    """Host copies of (possibly multi-process) arrays: every process gets the full values."""
    import jax
    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils
    return multihost_utils.process_allgather(tree, tiled=True)
