"""Implementation variants of :func:`dqnav.integrate` for benchmarks (not stable API)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._algorithm import bilinear_form
from .._dual_quaternion import DualQuaternion
from ._adjoints import BlockedAdjoint, RecursiveCheckpointAdjoint
from ._dispatch import Options, run_kernel

__all__ = ["integrate_variant"]

_PATHS = ("auto", "blocked", "two_stage", "reference")


def integrate_variant(
    algorithm,
    p,
    b,
    theta0: DualQuaternion | None = None,
    *,
    path: str = "auto",
    block: int = 16,
    unroll: int = 1,
    method: str = "scan",
    states: str = "all",
    renormalize: bool = True,
    adjoint: RecursiveCheckpointAdjoint | BlockedAdjoint | None = None,
    chunk: int | None = None,
) -> DualQuaternion:
    """The states of :func:`dqnav.integrate` by a chosen implementation (for benchmarks).

    ``path``: ``"auto"`` (what ``integrate`` runs), ``"blocked"`` (the blocked kernel; needs a
    bilinear form and ``method`` "scan" or "chunked"), ``"two_stage"`` (all factors, then the
    chain: ``block=None`` of earlier releases), ``"reference"`` (DualQuaternion products,
    ``fused=False`` of earlier releases; ``method`` "scan" or "associative"). ``block``: steps
    per iteration of the blocked kernel; ``unroll``: steps per iteration of the two-stage
    chain's scan. The inputs are not validated (use :func:`dqnav.integrate` for that): p, b
    finite (..., history + N k, 3) of one float dtype, θ₀ a unit DualQuaternion of the batch
    shape or None. Returns the states as a DualQuaternion (..., N + 1) ((..., 1) with
    ``states="final"``), the ``theta`` of ``integrate``'s result.
    """
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise ValueError(f"block must be a positive int, got {block!r}")
    if isinstance(unroll, bool) or not isinstance(unroll, (int, np.integer)) or unroll < 1:
        raise ValueError(f"unroll must be a positive int, got {unroll!r}")
    if path not in _PATHS:
        raise ValueError(f"path must be one of {_PATHS}, got {path!r}")
    C = bilinear_form(algorithm)
    if path == "blocked" and (C is None or method == "associative"):
        raise ValueError("path='blocked' needs a bilinear form and method 'scan' or 'chunked'")
    if path == "reference" and method == "chunked":
        raise ValueError("path='reference' has method 'scan' or 'associative' only")
    if theta0 is None:
        theta0 = DualQuaternion.identity(p.shape[:-2], p.dtype)
    else:
        theta0 = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(jnp.asarray(x).astype(p.dtype), (*p.shape[:-2], 4)), theta0
        )
    options = Options(
        method=method,
        final=states == "final",
        renormalize=bool(renormalize),
        adjoint=adjoint,
        chunk=chunk,
        path=path,
        block=int(block),
        unroll=int(unroll),
    )
    return run_kernel(algorithm, C, p, b, theta0, options)
