"""Batch evaluation sharded over devices: a ``jax.sharding`` mesh over the first batch axis.

Every trajectory of a batch is independent, so the batch axis is split over the devices and
each device integrates its share; XLA's SPMD partitioner needs no communication at all. The
same code runs on one CPU, on several GPUs, and on several hosts under JAX's distributed
runtime (``jax.distributed.initialize()``; then pass global ``jax.Array`` inputs, e.g. built by
``jax.make_array_from_process_local_data``, and a mesh over ``jax.devices()``). Each process
checks the increments it holds (a NaN raises in that process, at its global index) and gets
its shards of the states; a loss summed over the batch is an all-reduce, so its gradient is
the same in every process. Tested with two processes on one host
(``tests/test_sharding.py``); on CPU, cross-process computations need
``jax.config.update("jax_cpu_collectives_implementation", "gloo")``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._dual_quaternion import DualQuaternion
from ._integrate import Trajectory, _check_increments, initial_state, integrate

__all__ = ["integrate_sharded", "batch_mesh"]


def batch_mesh(devices=None, axis_name: str = "batch") -> Mesh:
    """A one-axis mesh over ``devices`` (default: all of ``jax.devices()``)."""
    devices = jax.devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("batch_mesh needs at least one device")
    return Mesh(np.asarray(devices), (axis_name,))


def integrate_sharded(
    algorithm,
    p,
    b,
    theta0: DualQuaternion | None = None,
    *,
    mesh: Mesh | None = None,
    devices=None,
    **kwargs,
) -> Trajectory:
    """:func:`dqnav.integrate` with the first batch axis sharded over devices.

    Args:
        algorithm, p, b, theta0: as for :func:`dqnav.integrate`; p and b need at least one
            batch axis, (B, ..., n, 3). Any B works: the batch is padded with zero increments
            (and identity initial states) up to a multiple of the device count and the padding
            is dropped from the result.
        mesh: a :class:`jax.sharding.Mesh`; its first axis shards the batch (default: a mesh
            over ``devices``).
        devices: devices for the default mesh (default: all of ``jax.devices()``).
        **kwargs: passed to :func:`dqnav.integrate` (``method``, ``renormalize``, ...).

    Returns:
        The same :class:`Trajectory` as :func:`dqnav.integrate` (to rounding), its arrays
        sharded over the mesh along the batch axis.

    Called repeatedly on the same increments (a tuning loop), place them on the mesh once,
    ``jax.device_put(p, NamedSharding(mesh, P(axis)))``: increments held on one device are
    moved to their shards on every call (measured 1.2–2 × slower on 2 CPU devices).
    """
    if mesh is not None and devices is not None:
        raise ValueError("give mesh or devices, not both")
    p, b = _check_increments(p, b)
    if p.ndim < 3:
        raise ValueError(
            f"integrate_sharded needs a batch axis: p of shape (B, ..., n, 3), got "
            f"{tuple(p.shape)}; use dqnav.integrate for a single trajectory"
        )
    mesh = batch_mesh(devices) if mesh is None else mesh
    axis = mesh.axis_names[0]
    count = mesh.shape[axis]
    batch = p.shape[:-2]
    theta0 = initial_state(theta0, batch, p.dtype)
    B = batch[0]
    pad = (-B) % count
    if pad:
        ident = DualQuaternion.identity((pad, *batch[1:]), p.dtype)
        p = jnp.concatenate([p, jnp.zeros((pad, *p.shape[1:]), p.dtype)])
        b = jnp.concatenate([b, jnp.zeros((pad, *b.shape[1:]), b.dtype)])
        theta0 = jax.tree_util.tree_map(lambda x, e: jnp.concatenate([x, e]), theta0, ident)
    sharding = NamedSharding(mesh, P(axis))
    traj = _run(algorithm, p, b, theta0, sharding, tuple(sorted(kwargs.items())))
    if pad:
        traj = Trajectory(traj.theta[:B])
    return traj


@functools.partial(jax.jit, static_argnames=("sharding", "options"))
def _run(algorithm, p, b, theta0, sharding, options):
    # shard_map: each device integrates its own share with the single-device program (the
    # blocked kernel's loops over batch tiles cannot be partitioned by XLA's SPMD pass, which
    # would gather the batch onto one device).
    spec = sharding.spec

    def local(alg, p_, b_, th):
        return integrate(alg, p_, b_, th, **dict(options))

    # Place the inputs on the mesh first: shard_map over a mesh with Explicit axes (the
    # default of jax.make_mesh) requires inputs already sharded as in_specs says.
    p, b, theta0 = jax.device_put((p, b, theta0), sharding)

    # check_vma=False: constants made inside the kernels (identity states, zero cotangents)
    # carry no varying-axis type, which the replication check would reject in scan carries.
    f = jax.shard_map(
        local,
        mesh=sharding.mesh,
        in_specs=(P(), spec, spec, spec),
        out_specs=spec,
        check_vma=False,
    )
    return f(algorithm, p, b, theta0)
