"""The device mesh and the shardings of parameters, optimizer state and batches.

One ``Mesh`` with axes ("data", "fsdp") spans every visible device (on every host). Parameters with
at least ``fsdp_min_size`` elements are split along "fsdp" on their largest dimension that the axis
divides; the rest are replicated. The batch is split along both axes: FSDP is data parallelism with
sharded parameters, so the fsdp devices take different samples too (as openpi and MaxText do);
``data x fsdp`` must divide the batch.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from cogvla_jax.config import ConfigError

AXES = ("data", "fsdp")


def maybe_initialize_distributed() -> bool:
    """``jax.distributed.initialize`` when the environment describes a multi-process job: an explicit
    ``JAX_COORDINATOR_ADDRESS`` (with ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID``), or a SLURM job
    with more than one task, or ``COGVLA_DISTRIBUTED=1`` (let JAX detect the cluster, e.g. on TPU
    pods). Returns whether it initialized."""
    env = os.environ
    if env.get("JAX_COORDINATOR_ADDRESS"):
        for k in ("JAX_NUM_PROCESSES", "JAX_PROCESS_ID"):
            if k not in env:
                raise ConfigError(f"environment: JAX_COORDINATOR_ADDRESS is set but {k} is not (an int)")
        jax.distributed.initialize(env["JAX_COORDINATOR_ADDRESS"], int(env["JAX_NUM_PROCESSES"]), int(env["JAX_PROCESS_ID"]))
        return True
    if int(env.get("SLURM_NTASKS", "1")) > 1 or env.get("COGVLA_DISTRIBUTED") == "1":
        jax.distributed.initialize()
        return True
    return False


def make_mesh(data: int = -1, fsdp: int = 1, devices=None) -> Mesh:
    devices = list(jax.devices() if devices is None else devices)
    n = len(devices)
    if data == -1:
        if n % fsdp:
            raise ConfigError(f"train.mesh.fsdp={fsdp} must divide the {n} visible devices")
        data = n // fsdp
    elif fsdp == -1:
        if n % data:
            raise ConfigError(f"train.mesh.data={data} must divide the {n} visible devices")
        fsdp = n // data
    if data * fsdp != n:
        raise ConfigError(f"train.mesh: data x fsdp = {data} x {fsdp} = {data * fsdp} must equal the {n} visible "
                          f"devices (use -1 on one axis for 'all left over')")
    return Mesh(np.asarray(devices, dtype=object).reshape(data, fsdp), AXES)


def check_batch(batch_size: int, mesh: Mesh, accum_steps: int = 1) -> None:
    per_step = batch_size // accum_steps
    n = mesh.shape["data"] * mesh.shape["fsdp"]
    if per_step % n:
        raise ConfigError(f"train.batch_size={batch_size} (micro-batch {per_step} with accum_steps={accum_steps}) must "
                          f"be divisible by the data x fsdp devices of the mesh ({mesh.shape['data']} x "
                          f"{mesh.shape['fsdp']} = {n})")


def spec_for(shape: tuple, fsdp: int, min_size: int) -> P:
    """The PartitionSpec of one parameter: its largest dimension divisible by ``fsdp`` along "fsdp"."""
    if fsdp == 1 or int(np.prod(shape, dtype=np.int64)) < min_size:
        return P()
    for d in sorted(range(len(shape)), key=lambda i: -shape[i]):
        if shape[d] % fsdp == 0:
            return P(*([None] * d + ["fsdp"]))
    return P()


def param_shardings(tree, mesh: Mesh, min_size: int):
    fsdp = mesh.shape["fsdp"]
    return jax.tree_util.tree_map(lambda x: NamedSharding(mesh, spec_for(tuple(x.shape), fsdp, min_size)), tree)


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, P(AXES))


def put_batch(batch, mesh: Mesh):
    """A host- or device-local global batch -> arrays split over (data, fsdp). On several hosts each
    process builds the same global batch (the loader is deterministic) and contributes its rows."""
    sh = batch_sharding(mesh)
    if jax.process_count() == 1:
        return jax.device_put(batch, sh)

    def one(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])

    return jax.tree_util.tree_map(one, batch)
