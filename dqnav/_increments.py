"""Sensor increments (2.1): p_{n+1} = ∫ ω dτ and b_{n+1} = ∫ a dτ over sub-intervals of length h.

Computed by Gauss–Legendre quadrature on each sub-interval (default 8 nodes, exact for
polynomials of degree 15), which is accurate to machine precision for smooth motions whose
rates change little over one sub-interval.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import (
    check_batch_shapes,
    check_finite,
    check_last_axis,
    check_positive,
    float_dtype,
)

__all__ = ["increments"]


def _gauss_legendre(nodes: int):
    x, w = np.polynomial.legendre.leggauss(nodes)
    return 0.5 * (x + 1.0), 0.5 * w  # on [0, 1]


def increments(omega: Callable, accel: Callable, t0, h, n: int, *, nodes: int = 8):
    """Gyro and accelerometer increments over ``n`` consecutive sub-intervals of length ``h``.

    Args:
        omega, accel: JAX-traceable functions of a scalar time returning (..., 3).
        t0: start time of the first sub-interval (scalar).
        h: sub-interval length, positive (scalar).
        n: number of sub-intervals (static).
        nodes: Gauss–Legendre nodes per sub-interval (static).

    Returns:
        (p, b), each of shape (..., n, 3): p[..., r] = ∫_{t0+rh}^{t0+(r+1)h} ω dτ and likewise
        b with a.
    """
    if not isinstance(n, int) or n <= 0:
        raise ValueError(f"n (number of sub-intervals) must be a positive int, got {n!r}")
    if not isinstance(nodes, int) or nodes <= 0:
        raise ValueError(f"nodes must be a positive int, got {nodes!r}")
    dtype = float_dtype(t0, h)  # float32 t0/h make a float32 run; Python floats the default
    t0 = jnp.asarray(t0, dtype)
    h = jnp.asarray(h, dtype)
    if t0.ndim or h.ndim:
        raise ValueError("t0 and h must be scalars; vmap increments over several start times")
    check_positive(h, "h (sub-interval length)")
    check_finite(t0, "t0")
    batch = {}
    for f, name in ((omega, "omega"), (accel, "accel")):
        probe = jax.eval_shape(f, t0)
        check_last_axis(jnp.zeros(probe.shape, probe.dtype), 3, f"{name}(t)")
        batch[f"{name}(t)"] = probe.shape[:-1]
    check_batch_shapes(**batch)
    p, b = _quadrature(omega, accel, t0, h, n, nodes)
    check_finite(p, "omega increments")
    check_finite(b, "accel increments")
    return p, b


@functools.partial(jax.jit, static_argnums=(0, 1, 4, 5))
def _quadrature(omega, accel, t0, h, n, nodes):
    """Gauss–Legendre increments, jitted (cached per motion function, n and node count)."""
    dtype = t0.dtype
    c, w = _gauss_legendre(nodes)
    c = jnp.asarray(c, dtype)
    w = jnp.asarray(w, dtype)
    t = t0 + (jnp.arange(n, dtype=dtype)[:, None] + c[None, :]) * h  # (n, nodes)

    def integrate(f):
        vals = jax.vmap(jax.vmap(f))(t)  # (n, nodes, ..., 3)
        vdtype = vals.dtype if jnp.issubdtype(vals.dtype, jnp.floating) else dtype
        vals = vals.astype(vdtype)
        out = h.astype(vdtype) * jnp.tensordot(
            w.astype(vdtype), jnp.moveaxis(vals, 1, -1), axes=([0], [-1])
        )  # (n, ..., 3)
        return jnp.moveaxis(out, 0, -2)  # (..., n, 3)

    return integrate(omega), integrate(accel)
