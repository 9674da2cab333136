"""Input checks for dqnav.nav: shapes, dtypes and finite values, each error naming its argument.

The value checks are the library's own (:mod:`dqnav._checks`): they run whenever the values
are known — concrete arrays and the tracers of eager ``jax.grad``, ``jax.jvp`` and
``jax.vmap`` — and, under ``jit``, inside ``dqnav.checked`` (``checkify``). This module adds
only what navigation needs on top: real floating arrays of a given trailing size, and the
static positive step ``dt``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_batch_shapes, check_finite, concrete_value, is_concrete

__all__ = [
    "as_float_array",
    "broadcast_batch",
    "check_finite",
    "check_positive_scalar",
    "check_vectors",
    "concrete_value",
    "is_concrete",
]


def as_float_array(x, name: str, dtype=None):
    """``jnp.asarray(x)`` as a floating array, refusing strings, objects and complex values."""
    try:
        arr = jnp.asarray(x) if dtype is None else jnp.asarray(x, dtype)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be an array of real numbers, got {type(x).__name__}") from err
    if jnp.issubdtype(arr.dtype, jnp.complexfloating) or arr.dtype == jnp.bool_:
        raise TypeError(f"{name} must be real floating point, got dtype {arr.dtype}")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        arr = arr.astype(jnp.result_type(float))
    return arr


def check_vectors(x, size: int, name: str, dtype=None):
    """A (..., size) floating array, refused with a message naming ``name`` otherwise."""
    arr = as_float_array(x, name, dtype)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got {tuple(arr.shape)}")
    return arr


def check_positive_scalar(x, name: str) -> float:
    """A positive finite Python float (static: sizes and grids depend on it)."""
    if isinstance(x, jax.core.Tracer):
        raise TypeError(
            f"{name} must be a concrete positive number (it fixes the time grid), "
            "got a traced value"
        )
    a = np.asarray(x)
    if (
        a.ndim != 0
        or not np.issubdtype(a.dtype, np.number)
        or np.iscomplexobj(a)
        or a.dtype == bool
    ):
        raise TypeError(f"{name} must be a positive real scalar, got {x!r}")
    v = float(a)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {v}")
    return v


def broadcast_batch(shapes: dict[str, tuple[int, ...]]) -> tuple[int, ...]:
    """Broadcast named batch shapes; a ValueError names them all when they do not broadcast."""
    return check_batch_shapes(**shapes)
