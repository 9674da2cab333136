"""Input validation shared by the public functions.

Shapes are checked eagerly, at trace time, so a wrong shape is refused under ``jit`` too.
Values (NaN, infinities, non-positive steps) are checked whenever the array is concrete, i.e.
outside ``jit``; inside ``jit`` wrap the call with :func:`dqnav.checked` (``checkify``) to
have the same checks raised at run time.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify

__all__ = [
    "check_last_axis",
    "check_batch_shapes",
    "check_finite",
    "check_positive",
    "float_dtype",
    "is_concrete",
    "checked",
]

# True while a function is being traced under ``checked``: only then are traced values checked
# with ``checkify.check`` (a bare ``check`` under plain ``jit`` is an error in JAX).
_FUNCTIONALIZED = contextvars.ContextVar("dqnav_checkify", default=False)


def is_concrete(x) -> bool:
    """True if ``x`` holds values now (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def check_last_axis(x, size: int, name: str):
    """Return ``jnp.asarray(x)``, refusing anything whose last axis is not ``size``."""
    x = jnp.asarray(x)
    if x.ndim == 0 or x.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got shape {tuple(x.shape)}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def check_batch_shapes(**named) -> tuple[int, ...]:
    """Broadcast the batch shapes given by name, refusing ones that do not broadcast.

    ``check_batch_shapes(a=(3,), b=(2,))`` raises a ValueError naming ``a`` and ``b``.
    """
    try:
        return tuple(np.broadcast_shapes(*(tuple(s) for s in named.values())))
    except ValueError:
        shapes = ", ".join(f"{k} {tuple(v)}" for k, v in named.items())
        raise ValueError(f"batch shapes do not broadcast: {shapes}") from None


def float_dtype(*xs):
    """The floating dtype of the non-weak floating arrays among ``xs``, else the default float.

    The widest wins. Python scalars (weakly typed) do not decide it, so ``t0=0.0`` follows the
    default float and ``t0=jnp.float32(0.0)`` makes a float32 run.
    """
    strong = [
        x.dtype
        for x in xs
        if hasattr(x, "dtype")
        and jnp.issubdtype(x.dtype, jnp.floating)
        and not getattr(x, "weak_type", False)
    ]
    return max(strong, key=lambda d: np.dtype(d).itemsize) if strong else jnp.result_type(float)


def check_finite(x, name: str):
    """Refuse NaN or infinite values: eagerly when concrete, via checkify when traced.

    Arrays on the host's CPU are read in place (NumPy, no copy). Arrays on an accelerator are
    reduced there to one flag (``jnp.isfinite(x).all()``), so a check does not move the data to
    the host; only a failing array is fetched, to name the entry. A global ``jax.Array`` of a
    multi-process run (not fully addressable) is checked shard by shard: each process checks the
    data it holds, with no communication.
    """
    x = jnp.asarray(x)
    if is_concrete(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            for shard in x.addressable_shards:
                if not _all_finite(shard.data):
                    start = [s.start or 0 for s in shard.index]
                    _refuse_non_finite(np.asarray(shard.data), name, start)
        elif not _all_finite(x):
            _refuse_non_finite(np.asarray(x), name)
    elif _FUNCTIONALIZED.get():
        checkify.check(jnp.all(jnp.isfinite(x)), f"{name} contains NaN or infinite values")
    return x


def _on_host(x) -> bool:
    """True if every device holding ``x`` is a CPU (its buffers are host memory)."""
    return all(d.platform == "cpu" for d in x.devices())


def _all_finite(x) -> bool:
    """No NaN and no infinity in the concrete array ``x`` (see :func:`check_finite`)."""
    if _on_host(x):
        return bool(np.isfinite(np.asarray(x)).all())
    return bool(jnp.isfinite(x).all())


def _refuse_non_finite(values, name: str, start=None):
    """Raise naming the first non-finite entry of ``values`` (at global index start + i)."""
    bad = ~np.isfinite(values)
    if bad.any():
        where = np.argwhere(bad)[0]
        if start is not None:
            where = where + np.asarray(start)
        raise ValueError(
            f"{name} contains NaN or infinite values ({int(bad.sum())} entries"
            f"{'' if start is None else ' in this process’s shards'}, first at index "
            f"{where.tolist()}); dqnav refuses non-finite data"
        )


def check_positive(x, name: str):
    """Refuse non-positive (or non-finite) scalars/arrays: eagerly when concrete."""
    if is_concrete(x):
        arr = np.asarray(x)
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"{name} must be positive and finite, got {x!r}")
    elif _FUNCTIONALIZED.get():
        checkify.check(jnp.all(jnp.asarray(x) > 0), f"{name} must be positive")
    return x


def checked(fn):
    """``checkify`` a dqnav function so its value checks raise under ``jit`` as well.

    Example: ``err, out = jax.jit(dqnav.checked(dqnav.integrate))(alg, p, b)``;
    ``err.throw()`` raises if any input was NaN or infinite.
    """

    @functools.wraps(fn)
    def traced(*args, **kwargs):
        with _functionalized():
            return fn(*args, **kwargs)

    return checkify.checkify(traced, errors=checkify.user_checks)


@contextlib.contextmanager
def _functionalized():
    token = _FUNCTIONALIZED.set(True)
    try:
        yield
    finally:
        _FUNCTIONALIZED.reset(token)
