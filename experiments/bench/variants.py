"""The dqnav programs the benchmark times, by name: the one place that knows how to select them.

Public options (``method``, ``states``, ``adjoint``) go through :func:`dqnav.integrate`;
implementation paths that are not part of the public signature (the two-stage path, the
reference path) go through ``dqnav.kernels.integrate_variant`` (``path=...``), or through the
keyword switches of a dqnav that still has them (``block=None``, ``fused=False``,
``one_scan=True``). :func:`_selector` is the only function to edit when the way of selecting
them changes. A variant this dqnav does not have is reported as unavailable and its rows are
left out (never replaced by another path).

:func:`check_distinct` lowers every variant and refuses to go on when one compiles to the
same program as the default path: a row must time the path its label names.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax
import jax.numpy as jnp

import dqnav

__all__ = ["Variant", "FORWARD", "GRADIENT", "available", "forward", "gradient", "check_distinct"]

_PARAMS = inspect.signature(dqnav.integrate).parameters
# The keyword switches of earlier releases, by path (integrate's signature had them).
_SWITCHES = {
    "two_stage": {"block": None},
    "reference": {"fused": False},
    "one_scan": {"one_scan": True},
}


@dataclasses.dataclass(frozen=True)
class Variant:
    """A dqnav program: a label for the tables, public options, a path and an adjoint.

    ``options``: keyword arguments of :func:`dqnav.integrate` (public API), as sorted pairs.
    ``path``: an implementation path (None: what :func:`dqnav.integrate` runs). ``adjoint``:
    for gradient rows, the derivative strategy, ``"checkpoint:K"`` (None:
    dqnav's default).
    """

    label: str
    options: tuple = ()
    path: str | None = None
    adjoint: str | None = None


def _v(label, options=None, path=None, adjoint=None):
    return Variant(label, tuple(sorted((options or {}).items())), path, adjoint)


FORWARD = {
    "default": _v("integrate (default path)"),
    "final": _v("integrate states='final'", {"states": "final"}),
    "vmap": _v("integrate under vmap"),
    "two-stage": _v("two-stage path (all factors, then the chain)", path="two_stage"),
    "one-scan": _v("one-scan path (whole step in one scan)", path="one_scan"),
    "one-scan final": _v("one-scan path, states='final'", {"states": "final"}, "one_scan"),
    "reference": _v("reference path (DualQuaternion products)", path="reference"),
    "scan": _v("integrate method='scan'", {"method": "scan"}),
    "associative": _v("integrate method='associative'", {"method": "associative"}),
    "chunked": _v("integrate method='chunked'", {"method": "chunked"}),
}
GRADIENT = {
    "grad": _v("grad wrt C, default adjoint (BlockedAdjoint)"),
    # The default on the blocked kernel is BlockedAdjoint (the hand-assembled reverse pass);
    # the alternative is JAX's transpose of the chain checkpointed at the kernel's block.
    "grad recursive": _v(
        "grad wrt C, RecursiveCheckpointAdjoint() (autodiff, every 16 steps)",
        adjoint="checkpoint:16",
    ),
    "grad checkpointed": _v(
        "grad wrt C, RecursiveCheckpointAdjoint(checkpoint_every=1000)", adjoint="checkpoint:1000"
    ),
}


def _selector(v: Variant):
    """(call, kwargs): the function running ``v`` and its extra keyword arguments, or None.

    ``call`` is :func:`dqnav.integrate` (its ``.theta`` taken) or
    ``dqnav.kernels.integrate_variant`` (returns the states). None: this dqnav has no such
    variant. On a dqnav whose integrate still takes ``checkpoint_every``, the checkpointed
    gradient is the two-stage scan storing every K-th state (``block=None``: the blocked
    kernel of those releases ignored ``checkpoint_every``).
    """
    kw = {}
    if v.adjoint is not None:
        kind, _, every = v.adjoint.partition(":")
        if kind == "checkpoint" and hasattr(dqnav, "RecursiveCheckpointAdjoint"):
            kw["adjoint"] = dqnav.RecursiveCheckpointAdjoint(checkpoint_every=int(every))
        elif kind == "checkpoint" and {"checkpoint_every", "block"} <= set(_PARAMS):
            kw.update(checkpoint_every=int(every), block=None)
        else:
            return None
    if v.path is None:
        return (lambda *a, **k: dqnav.integrate(*a, **k).theta), kw
    variant = getattr(getattr(dqnav, "kernels", None), "integrate_variant", None)
    if variant is not None:
        paths = inspect.signature(variant).parameters
        if "path" in paths and v.path != "one_scan":
            return variant, {**kw, "path": v.path}
        return None
    switches = _SWITCHES[v.path]
    if not set(switches) <= set(_PARAMS):
        return None
    return (lambda *a, **k: dqnav.integrate(*a, **k).theta), {**kw, **switches}


def available(name: str) -> bool:
    """Whether this dqnav has the variant ``name`` (of FORWARD or GRADIENT)."""
    v = FORWARD.get(name) or GRADIENT[name]
    return _selector(v) is not None


def _resolve(v: Variant):
    sel = _selector(v)
    if sel is None:
        raise LookupError(f"this dqnav has no variant {v.label!r}")
    call, kw = sel
    return call, {**dict(v.options), **kw}


def forward(name: str, alg):
    """(p, b) -> θ (DualQuaternion) for the variant ``name`` of FORWARD, to be jitted."""
    call, kw = _resolve(FORWARD[name])
    f = lambda p, b: call(alg, p, b, **kw)
    return jax.vmap(f) if name == "vmap" else f


def gradient(name: str, alg):
    """(C, p, b) -> ∂loss/∂C for the variant ``name`` of GRADIENT, to be jitted.

    The loss is a scalar of every state: the mean square of M plus that of the vector part
    of Λ.
    """
    call, kw = _resolve(GRADIENT[name])
    k, h = alg.k, alg.history

    def loss(C, p, b):
        theta = call(dqnav.bilinear(k, C, h), p, b, **kw)
        return jnp.mean(theta.dual**2) + jnp.mean(theta.real[..., 1:] ** 2)

    return jax.grad(loss)


def check_distinct(alg, names=None, batch=3, steps=2048):
    """Refuse any available variant whose lowered program is the default's (see module doc).

    Lowers (nothing is compiled or run) for ``batch`` trajectories of ``steps`` steps: more
    steps than any variant's checkpoint interval, so each one's structure shows. Returns the
    names checked.
    """
    p = b = jax.ShapeDtypeStruct((batch, alg.history + alg.k * steps, 3), jnp.float64)
    checked = []
    base = jax.jit(forward("default", alg)).lower(p, b).as_text()
    gbase = jax.jit(gradient("grad", alg)).lower(alg.C, p, b).as_text()
    for name in names or [*FORWARD, *GRADIENT]:
        # "scan" is the default method and "vmap" the default path under vmap: by definition
        if name in ("default", "grad", "vmap", "scan") or not available(name):
            continue
        if name in GRADIENT:
            text, ref = jax.jit(gradient(name, alg)).lower(alg.C, p, b).as_text(), gbase
        else:
            text, ref = jax.jit(forward(name, alg)).lower(p, b).as_text(), base
        if text == ref:
            label = (FORWARD.get(name) or GRADIENT[name]).label
            raise RuntimeError(
                f"variant {name!r} ({label}) lowers to the same program as the default path: "
                "its row would time the default under another label"
            )
        checked.append(name)
    return checked
