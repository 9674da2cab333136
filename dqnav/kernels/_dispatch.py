"""Pick a kernel for validated inputs and run it: one place that knows every path.

Paths (``path``): ``"blocked"`` — the blocked kernel, for an algorithm with a bilinear form
and ``method`` "scan" or "chunked"; ``"two_stage"`` — all factors vectorised over the steps,
then a chain (any traceable algorithm, every ``method``); ``"reference"`` —
:class:`dqnav.DualQuaternion` products (``method`` "scan" or "associative"); ``"auto"`` — the
blocked kernel where it applies, else the two-stage path (what :func:`dqnav.integrate` runs).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .._dual_quaternion import DualQuaternion
from ._adjoints import BlockedAdjoint, RecursiveCheckpointAdjoint, resolve_adjoint
from ._blocked import blocked_bilinear_checkpointed
from ._blocked_vjp import blocked_bilinear
from ._chains import chain_associative, chain_chunked, chain_scan, step_factors8
from ._chunked import chunked_bilinear, default_chunk
from ._reference import reference_states
from ._tiles import TILE

__all__ = ["Options", "run_kernel"]


@dataclasses.dataclass(frozen=True)
class Options:
    """Static options of one integration (hashable: a ``jit`` static argument)."""

    method: str = "scan"
    final: bool = False
    renormalize: bool = True
    adjoint: RecursiveCheckpointAdjoint | BlockedAdjoint | None = None  # None: the path's default
    chunk: int | None = None
    path: str = "auto"
    block: int = 16
    unroll: int = 1


def resolve_path(options: Options, has_form: bool) -> str:
    """The path ``options`` select for an algorithm with (or without) a bilinear form."""
    if options.path == "auto":
        return "blocked" if has_form and options.method in ("scan", "chunked") else "two_stage"
    return options.path


def _states(theta0, out, final: bool) -> DualQuaternion:
    """DualQuaternion (..., N + 1) or (..., 1) from a kernel's (real, dual) or 8-tuple θ_N."""
    if final:
        real = jnp.stack(out[:4], axis=-1)[..., None, :]
        dual = jnp.stack(out[4:], axis=-1)[..., None, :]
        return DualQuaternion(real, dual)
    return DualQuaternion(*out)


def _full(t0, states) -> DualQuaternion:
    """(..., N + 1) from θ_0 and the states θ_1 … θ_N (8-tuples, step axis first)."""
    full = [jnp.concatenate([s0[None], s], axis=0) for s0, s in zip(t0, states, strict=True)]
    real = jnp.moveaxis(jnp.stack(full[:4], axis=-1), 0, -2)
    dual = jnp.moveaxis(jnp.stack(full[4:], axis=-1), 0, -2)
    return DualQuaternion(real, dual)


def _blocked_kernel(options: Options):
    """kernel(C, p, b, theta0, k, h, renormalize, block, final) for the adjoint chosen."""
    adjoint = resolve_adjoint(options.adjoint, True)
    if isinstance(adjoint, BlockedAdjoint):
        return blocked_bilinear
    K = adjoint.checkpoint_every

    def kernel(C, p, b, t0, k, h, renormalize, block, final):
        return blocked_bilinear_checkpointed(C, p, b, t0, k, h, renormalize, block, final, TILE, K)

    return kernel


def run_kernel(algorithm, C, p, b, theta0: DualQuaternion, options: Options) -> DualQuaternion:
    """States of batch shape (..., N + 1), or θ_N as (..., 1) with ``options.final``.

    ``C``: the algorithm's bilinear form (strict upper triangle, (W, W)) or None; inputs are
    assumed valid (shapes, dtypes, values: see :func:`dqnav.integrate`).
    """
    k, h = algorithm.k, algorithm.history
    method, final, renorm = options.method, options.final, options.renormalize
    path = resolve_path(options, C is not None)
    N = (p.shape[-2] - h) // k
    if path == "reference":
        return reference_states(
            algorithm, p, b, theta0, method, renorm, _checkpoint_every(options), final
        )
    t0 = tuple(theta0.real[..., i] for i in range(4)) + tuple(theta0.dual[..., i] for i in range(4))
    if path == "blocked":
        kernel = _blocked_kernel(options)
        if method == "scan":
            out = kernel(C, p, b, t0, k, h, renorm, options.block, final)
        else:
            chunk = default_chunk(N) if options.chunk is None else options.chunk
            out = chunked_bilinear(C, p, b, t0, k, h, renorm, options.block, chunk, final, kernel)
        return _states(t0, out, final)

    factors = step_factors8(algorithm, C, p, b)
    if method == "scan":
        states = chain_scan(t0, factors, renorm, _checkpoint_every(options), options.unroll, final)
        if final:
            return _states(t0, states, True)
    elif method == "associative":
        states = chain_associative(t0, factors, renorm)
    else:
        chunk = options.chunk
        if chunk is None:
            chunk = max(1, int(round((16 * N) ** 0.5)))
        states = chain_chunked(t0, factors, renorm, chunk, options.unroll)
    if final:
        return _states(t0, tuple(s[-1] for s in states), True)
    return _full(t0, states)


def _checkpoint_every(options: Options):
    adjoint = resolve_adjoint(options.adjoint, False)
    return adjoint.checkpoint_every if isinstance(adjoint, RecursiveCheckpointAdjoint) else None
