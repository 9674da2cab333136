"""``aided.fit``: tune a filter's noise model by maximising its likelihood (optax).

The filter's log-likelihood Σ log N(ν; 0, S) is a differentiable function of every number in
the model (:class:`ImuModel`, measurement sd, lever arms, x0), so the model can be learned
from data instead of tuned by hand: gradient ascent on log L over positive parameters, in
log space (each step multiplies a parameter by a factor near 1).
"""

from __future__ import annotations

import dataclasses
import weakref

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

__all__ = ["fit", "FitResult"]


@dataclasses.dataclass(frozen=True)
class FitResult:
    """The fitted parameters (same pytree as given) and log L at every step (steps + 1,)."""

    params: object
    log_likelihood: jax.Array


GRADIENTS = ("auto", "forward", "reverse")
# Parameters up to which "auto" takes forward mode: its run time per parameter overtakes the
# reverse pass beyond about four (docs/aided.md, "Learning the noise model").
FORWARD_UP_TO = 4

# The compiled value-and-gradient of the objectives fit has seen: objective (held weakly,
# so that its data go when the caller drops it) → {(mode, the parameters' structure): fn}.
# A second fit of the same objective (other starting values, other ``args``, more steps)
# reuses it instead of tracing and compiling the filter again.
_COMPILED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def fit(
    objective,
    params,
    *,
    steps: int = 100,
    learning_rate: float = 0.05,
    optimizer=None,
    gradient: str = "auto",
    args=(),
):
    """Maximise ``objective(params, *args)`` over positive ``params`` (any pytree of arrays).

    Args:
        objective: (params, *args) → log-likelihood (a scalar), typically
            ``lambda p: aided.run(..., imu=ImuModel(...p...), ...).log_likelihood``; jitted
            here. Its value and gradient are compiled once per objective (the same Python
            function), gradient mode and parameter structure: fitting the same ``objective``
            again — other starting values, other ``args`` of the same shapes — reuses them.
            A new lambda each call compiles anew.
        params: the starting values, every leaf positive (noise densities, sd, times).
        args: further arguments of ``objective`` (arrays or pytrees: the data, say), traced,
            so that one objective serves several data sets without recompiling.
        steps: optimiser steps. learning_rate: Adam's step in log space (0.05: ≈ 5 % a step).
        optimizer: an optax GradientTransformation to use instead of Adam.
        gradient: ``"forward"`` (one tangent pass per parameter, ``jax.jacfwd``),
            ``"reverse"`` (``jax.value_and_grad``) or ``"auto"``: forward mode for up to
            4 parameters (every element of every leaf counts), else reverse. Both give the
            same gradient to rounding.

    Returns:
        :class:`FitResult` with the parameters after ``steps`` steps and the log-likelihood
        history (the last entry is the objective at the returned parameters).
    """
    leaves = jax.tree_util.tree_leaves(params)
    if not leaves:
        raise ValueError("fit needs at least one parameter")
    for leaf in leaves:
        value = jnp.asarray(leaf)
        if not jnp.issubdtype(value.dtype, jnp.floating):
            raise TypeError(f"fit's parameters must be floating arrays, got dtype {value.dtype}")
        if not bool(jnp.all(value > 0)):
            raise ValueError("fit's parameters must all be positive (they are fitted in log space)")
    if gradient not in GRADIENTS:
        raise ValueError(f"fit: gradient must be one of {GRADIENTS}, got {gradient!r}")
    opt = optax.adam(learning_rate) if optimizer is None else optimizer
    # strongly typed from the start, as the optimiser's updates are: one trace, not two
    log_p = jax.tree_util.tree_map(lambda a: _strong(jnp.log(jnp.asarray(a))), params)
    with jax.numpy_dtype_promotion("standard"):
        state = opt.init(log_p)

    flat, _ = _ravel(log_p)
    if gradient == "auto":
        gradient = "forward" if flat.size <= FORWARD_UP_TO else "reverse"
    args = tuple(args)
    value_and_grad = _compiled(objective, gradient, log_p)

    @jax.jit
    def step(lp, state, g):
        with jax.numpy_dtype_promotion("standard"):  # optax mixes int counters with floats
            updates, state = opt.update(g, state, lp)
            return optax.apply_updates(lp, updates), state

    history = []
    for _ in range(steps):
        v, g = value_and_grad(log_p, args)
        history.append(-v)
        log_p, state = step(log_p, state, g)
    history.append(-value_and_grad(log_p, args)[0])
    return FitResult(jax.tree_util.tree_map(jnp.exp, log_p), jnp.stack(history))


def _strong(x):
    """x without JAX's weak type (a Python float's), in its own dtype."""
    return jnp.array(x, dtype=x.dtype)


def _ravel(tree):
    with jax.numpy_dtype_promotion("standard"):  # leaves of mixed precision
        return ravel_pytree(tree)


def _compiled(objective, gradient: str, log_p):
    """The jitted (log params, args) → (−log L, its gradient) of ``objective``, cached."""
    key = (gradient, jax.tree_util.tree_structure(log_p))
    try:
        cached = _COMPILED.setdefault(objective, {})
        ref = weakref.ref(objective)  # the compiled function must not keep it alive
    except TypeError:  # not weakly referable or not hashable: compiled for this call only
        cached, ref = {}, lambda: objective
    if key in cached:
        return cached[key]

    def neg(lp, args):
        return -ref()(jax.tree_util.tree_map(jnp.exp, lp), *args)

    if gradient == "reverse":
        value_and_grad = jax.jit(jax.value_and_grad(neg))
    else:

        @jax.jit
        def value_and_grad(lp, args):
            flat, unravel = _ravel(lp)

            def neg_flat(v):
                value = neg(unravel(v), args)
                return value, value  # the primal rides along as the auxiliary output

            g, value = jax.jacfwd(neg_flat, has_aux=True)(flat)
            return value, unravel(g)

    cached[key] = value_and_grad
    return value_and_grad
