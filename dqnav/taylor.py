"""Automatic Taylor expansion of the one-step error of a coning/sculling algorithm.

The motion near t_n is given by its derivatives, ω(t_n + τ) = Σ_j ω^(j) τ^j / j! and
a(t_n + τ) = Σ_j a^(j) τ^j / j!. Both sides of the error are expanded in the sub-interval h:

* **The algorithm.** Every sub-interval increment (2.1) of a polynomial motion is a polynomial
  in h: row r of the window (sub-interval [t_n + ch, t_n + (c+1)h], c = r − history; past
  rows have c < 0, in the index convention of SPEC.md §2) is
  p_r(h) = Σ_j ω^(j)/(j+1)! ((c+1)^(j+1) − c^(j+1)) h^(j+1), and b_r likewise with a. These
  polynomials are pushed through the dual algorithm (2.3) with ``jax.experimental.jet``.
* **The truth.** The Taylor coefficients of θ(t_n + t) with θ(t_n) = 1 follow from (1.5),
  2θ̇ = θ ∘ (ω + s a), which is linear in θ:
  2 (m+1) θ_(m+1) = Σ_(j ≤ m) θ_j ∘ Ω_(m−j), Ω_i = (ω^(i) + s a^(i)) / i!.
  The series of θ(t_n + kh) is then pushed through the dual logarithm (``log_dual``, the jvp
  of the real quaternion logarithm, SPEC.md §3) with ``jet``.

The error (algorithm minus exact, the δ of (2.5)/(2.7)) is returned as the coefficients of
h^0 … h^order. Scaling ω → εω, a → εa and expanding in ε as well (a nested ``jet``) splits
each coefficient by its degree in the motion amplitude: degree 1 (the increments themselves),
degree 2 (what a bilinear algorithm can match: the terms of (2.5), (2.7)) and the rest
(cubic and higher terms of the Bortz equation, from h⁵ on).

:func:`error_terms` turns the degree-1 and degree-2 parts into exact rational coefficients of
the basis terms ω^(a), ω^(a) × ω^(b) (and a^(a), a^(a) × ω^(b) for φ°), found by evaluating on
integer basis inputs in float64, recovering fractions with a bounded denominator and
confirming them by re-evaluation on random integer inputs. :func:`order` is the lowest power
of h whose error coefficient does not vanish.

Only one computation step is expanded: ``jet`` cannot trace ``lax.scan``.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from collections.abc import Callable
from fractions import Fraction
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import jet

from ._dual_quaternion import DualQuaternion
from ._quaternion import qmul
from ._transference import transfer

__all__ = [
    "Coefficients",
    "ErrorTerms",
    "algorithm_series",
    "as_dual_algorithm",
    "error_coefficients",
    "error_terms",
    "error_terms_many",
    "DegreeSplit",
    "exact_series",
    "exact_theta_series",
    "increment_series",
    "order",
    "step_error",
    "step_error_by_degree",
]


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------


def _float_dtype(*xs):
    dts = [x.dtype for x in xs if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.result_type(*dts) if dts else jnp.result_type(float)


def _as_derivs(derivs, name: str, need: int):
    """Stack ``[x, ẋ, ẍ, …]`` (arrays (..., 3)) into one array (n, ..., 3)."""
    if isinstance(derivs, (list, tuple)):
        if len(derivs) == 0:
            raise ValueError(f"{name} must hold at least one derivative, got an empty sequence")
        arrs = [jnp.asarray(d) for d in derivs]
        for m, d in enumerate(arrs):
            if d.ndim == 0 or d.shape[-1] != 3:
                raise ValueError(
                    f"{name}[{m}] must have shape (..., 3), got shape {tuple(d.shape)}"
                )
        try:
            shape = jnp.broadcast_shapes(*(d.shape for d in arrs))
        except ValueError:
            raise ValueError(
                f"the derivatives in {name} have incompatible shapes "
                f"{[tuple(d.shape) for d in arrs]}"
            ) from None
        dtype = _float_dtype(*arrs)
        x = jnp.stack([jnp.broadcast_to(d, shape).astype(dtype) for d in arrs])
    else:
        x = jnp.asarray(derivs)
        if x.ndim < 2 or x.shape[-1] != 3:
            raise ValueError(
                f"{name} must be a sequence of arrays (..., 3) or one array (n, ..., 3) "
                f"[value, first derivative, …], got shape {tuple(x.shape)}"
            )
        if not jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(jnp.result_type(float))
    if x.shape[0] < need:
        raise ValueError(
            f"{name} holds {x.shape[0]} derivative(s) [value, first derivative, …], but the "
            f"expansion through h^{need} needs the first {need} (0 … {need - 1}); pass more "
            "derivatives (zeros for a motion that is polynomial of lower degree)"
        )
    return x[:need]


def _check_order(order, minimum: int = 0):
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < minimum:
        raise ValueError(f"order must be an int >= {minimum}, got {order!r}")
    return int(order)


def _rates(omega_derivs, accel_derivs, order: int):
    """(ω derivatives, a derivatives), each (order, ..., 3), same dtype and batch shape."""
    need = max(order, 1)
    w = _as_derivs(omega_derivs, "omega_derivs", need)
    a = (
        jnp.zeros_like(w)
        if accel_derivs is None
        else _as_derivs(accel_derivs, "accel_derivs", need)
    )
    try:
        batch = jnp.broadcast_shapes(w.shape[1:-1], a.shape[1:-1])
    except ValueError:
        raise ValueError(
            "omega_derivs and accel_derivs have incompatible batch shapes "
            f"{tuple(w.shape[1:-1])} and {tuple(a.shape[1:-1])}"
        ) from None
    dtype = _float_dtype(w, a)

    def full(x):
        x = x.reshape(need, *(1,) * (len(batch) + 2 - x.ndim), *x.shape[1:])
        return jnp.broadcast_to(x, (need, *batch, 3)).astype(dtype)

    return full(w), full(a)


def _taylor(derivs):
    """Taylor coefficients x^(j)/j! from derivatives (n, ..., 3)."""
    n = derivs.shape[0]
    f = np.array([1.0 / math.factorial(j) for j in range(n)])
    return derivs * jnp.asarray(f, derivs.dtype).reshape((n,) + (1,) * (derivs.ndim - 1))


# --------------------------------------------------------------------------------------------
# algorithms
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _DualAlgorithm:
    fn: Callable  # (p, b) -> (phi, phi0) for p, b of shape (W, 3)
    k: int
    history: int
    label: str

    @property
    def window(self) -> int:
        return self.k + self.history


def _n_positional(fn) -> int | None:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    params = list(sig.parameters.values())
    if any(p.kind == inspect.Parameter.VAR_POSITIONAL for p in params):
        return None
    return sum(1 for p in params if p.kind in kinds and p.default is inspect.Parameter.empty)


def as_dual_algorithm(algorithm, k: int | None = None, history: int | None = None):
    """Normalise ``algorithm`` to a dual algorithm (p, b) → (φ, φ°) with its k and history.

    Accepted: any object with ``k``, ``history`` (default 0) and ``dual_rotation_vector``
    (e.g. :class:`dqnav.Bilinear`) or only ``rotation_vector`` (transferred by (2.3)); or a
    plain function — a dual algorithm ``G(p, b) -> (phi, phi0)`` such as ``transfer(F)``, or a
    coning function ``F(p) -> phi`` (then transferred) — with ``k`` (and ``history``) given
    here. Windows are (history + k, 3), oldest row first (SPEC.md §2).
    """
    if isinstance(algorithm, _DualAlgorithm):
        return algorithm
    obj_k = getattr(algorithm, "k", None)
    if k is None:
        k = obj_k
    if history is None:
        history = getattr(algorithm, "history", 0)
    if k is None:
        raise ValueError(
            "the algorithm has no attribute k (sub-intervals per step): pass k= (and history=) "
            "for a plain function"
        )
    for name, v, lo in (("k", k, 1), ("history", history, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    label = getattr(algorithm, "label", None) or getattr(algorithm, "__name__", None)
    label = str(label) if label is not None else repr(algorithm)
    if hasattr(algorithm, "dual_rotation_vector"):
        fn = algorithm.dual_rotation_vector
    elif hasattr(algorithm, "rotation_vector"):
        fn = transfer(algorithm.rotation_vector)
    elif callable(algorithm):
        fn = transfer(algorithm) if _n_positional(algorithm) == 1 else algorithm
    else:
        raise TypeError(
            "algorithm must have dual_rotation_vector or rotation_vector, or be a function "
            f"G(p, b) -> (phi, phi0) or F(p) -> phi; got {type(algorithm).__name__}"
        )
    return _DualAlgorithm(fn, int(k), int(history), label)


# --------------------------------------------------------------------------------------------
# series
# --------------------------------------------------------------------------------------------


def increment_series(omega_derivs, order: int, k: int, history: int = 0):
    """Taylor coefficients in h of the window increments (2.1) of a polynomial motion.

    Row r of the window covers [t_n + ch, t_n + (c+1)h], c = r − history (c < 0: past data),
    so p_r(h) = Σ_j ω^(j) ((c+1)^(j+1) − c^(j+1)) / (j+1)! h^(j+1).

    Returns (order + 1, ..., history + k, 3); row m is the coefficient of h^m (row 0 is zero).
    """
    order = _check_order(order)
    w = _as_derivs(omega_derivs, "omega_derivs", max(order, 1))
    return _increments(_taylor(w), order, k, history)


def _increments(wt, order, k, history):
    """From Taylor coefficients wt (n, ..., 3) to increment coefficients (order+1, ..., W, 3)."""
    c = np.arange(-history, k)
    rows = [jnp.zeros((*wt.shape[1:-1], k + history, 3), wt.dtype)]
    for m in range(1, order + 1):
        weight = ((c + 1.0) ** m - c**m) / m  # ∫_c^{c+1} τ^(m-1) dτ
        rows.append(jnp.asarray(weight, wt.dtype)[:, None] * wt[m - 1][..., None, :])
    return jnp.stack(rows)


def exact_theta_series(omega_derivs, accel_derivs, order: int) -> DualQuaternion:
    """Taylor coefficients in t of the exact θ(t_n + t), θ(t_n) = 1, from (1.5).

    2θ̇ = θ ∘ (ω + s a) is linear in θ, so with Ω_i = (ω^(i) + s a^(i))/i! the coefficients
    obey 2 (m+1) θ_(m+1) = Σ_(j ≤ m) θ_j ∘ Ω_(m−j). Returns a DualQuaternion of batch shape
    (order + 1, ...): element m is the coefficient of t^m.
    """
    order = _check_order(order)
    w, a = _rates(omega_derivs, accel_derivs, order)
    out = _over_batch(lambda wt, at: _theta_series(wt, at, order), w, a)
    return DualQuaternion(*out)


def _pure(v):
    return jnp.concatenate([jnp.zeros_like(v[..., :1]), v], axis=-1)


@functools.cache
def _hamilton_numpy() -> np.ndarray:
    e = np.eye(4)
    with jax.ensure_compile_time_eval():
        G = [[np.asarray(qmul(e[j], e[k])) for k in range(4)] for j in range(4)]
    return np.moveaxis(np.array(G), -1, 0)  # (i, j, k)


def _hamilton_tensor(dtype):
    """G with (a ∘ b)_i = Σ_jk G_ijk a_j b_k, read off ``qmul`` on basis quaternions."""
    return jnp.asarray(_hamilton_numpy(), dtype)


def _theta_series(wt, at, order):
    """Single motion: Taylor coefficients (order+1, 4) of Λ and M, θ(0) = 1 (1.5)."""
    R, D = _theta_graded(wt, at, order)
    return jnp.sum(R, axis=1), jnp.sum(D, axis=1)


def _theta_graded(wt, at, order):
    """Single motion: coefficients (order+1 [t^m], order+1 [ε^d], 4) of Λ and M for the motion
    scaled ω → εω, a → εa, from the recurrence 2 (m+1) θ_(m+1) = Σ_(j ≤ m) θ_j ∘ εΩ_(m−j).

    θ_m has degree ≤ m in ε, so nothing is lost by keeping degrees 0 … order.
    """
    G = _hamilton_tensor(wt.dtype)
    E = order + 1
    # Toeplitz view of the rates: row m holds Ω_(m−s) for s ≤ m (zero rows beyond)
    zero_row = jnp.zeros((1, 4), wt.dtype)
    W = jnp.concatenate([_pure(wt), zero_row])
    A = jnp.concatenate([_pure(at), zero_row])
    n = wt.shape[0]
    idx = np.array([[m - s if s <= m else n for s in range(E)] for m in range(max(order, 1))])
    Wt, At = W[idx], A[idx]  # (order, E, 4)
    R = jnp.zeros((E, E, 4), wt.dtype).at[0, 0, 0].set(1.0)
    D = jnp.zeros((E, E, 4), wt.dtype)

    def up(x):  # multiply by ε: shift the degree axis
        return jnp.concatenate([jnp.zeros_like(x[:1]), x[:-1]], axis=0)

    def body(m, RD):
        R, D = RD
        r = jnp.einsum("ijk,sdj,sk->di", G, R, Wt[m])
        d = jnp.einsum("ijk,sdj,sk->di", G, R, At[m]) + jnp.einsum("ijk,sdj,sk->di", G, D, Wt[m])
        c = 1.0 / (2.0 * (m + 1.0))
        return R.at[m + 1].set(c * up(r)), D.at[m + 1].set(c * up(d))

    R, D = jax.lax.fori_loop(0, order, body, (R, D))
    return R, D


def _cauchy(order, dtype):
    """T with (x y)_n = Σ_ij T_ijn x_i y_j for truncated power series (Cauchy product)."""
    n = order + 1
    T = np.zeros((n, n, n))
    for i in range(n):
        for j in range(n - i):
            T[i, j, i + j] = 1.0
    return jnp.asarray(T, dtype)


def _series_log(R, order):
    """Real quaternion logarithm (the near-identity branch of ``log_rotation``) on series.

    R: (order+1 [h^m], order+1 [ε^d], 4) coefficients of a unit quaternion with R_00 = 1 and
    v = O(h). Returns (order+1, order+1, 3) of φ = 2 (v/w) · atan(√y)/√y, y = |v|²/w², in
    truncated bivariate power-series arithmetic. Since w = 1 + O(h²) and y = O(h²), the
    series 1/w = Σ (1 − w)^n and atan(√y)/√y = Σ (−y)^n/(2n+1) with order//2 + 1 terms are
    exact through h^order.
    """
    T = _cauchy(order, R.dtype)
    mul = lambda x, y: jnp.einsum("ijn,pqr,ip...,jq...->nr...", T, T, x, y)
    w, v = R[..., 0], R[..., 1:]
    one = jnp.zeros_like(w).at[0, 0].set(1.0)
    delta = w - one
    terms = order // 2 + 1
    # Horner for 1/w = Σ (−δ)^n
    u = jax.lax.fori_loop(0, terms - 1, lambda _, u: one - mul(delta, u), one)
    q = mul(u, v)  # v / w
    y = jnp.einsum("ijn,pqr,ipc,jqc->nr", T, T, q, q)

    def horner(i, acc):  # coefficient of y^n, n = terms − 2 − i: (−1)^n / (2n + 1)
        n = terms - 2 - i
        return mul(acc, y) + one * ((1.0 - 2.0 * (n % 2)) / (2.0 * n + 1.0))

    last = (-1.0) ** (terms - 1) / (2 * terms - 1)
    acc = jax.lax.fori_loop(0, terms - 1, horner, one * last)
    return 2.0 * mul(acc, q)


def _jet(fn, primals, coeffs, order):
    """Taylor coefficients (order+1 per output leaf) of fn along polynomial inputs.

    ``coeffs``: one array (order + 1, ...) of Taylor coefficients per argument (row 0 the
    primal). ``jet`` works with derivatives, so rows are scaled by m! on the way in and out.
    """
    if order == 0:
        return jax.tree.map(lambda x: x[None], fn(*primals))
    fact = [float(math.factorial(m)) for m in range(order + 1)]
    series = tuple([c[m] * fact[m] for m in range(1, order + 1)] for c in coeffs)
    out, out_series = jet.jet(fn, primals, series)
    leaves, treedef = jax.tree.flatten(out)
    series_leaves = jax.tree.leaves(out_series, is_leaf=lambda x: isinstance(x, list))
    stacked = [
        jnp.stack([p] + [s / fact[m + 1] for m, s in enumerate(sl)])
        for p, sl in zip(leaves, series_leaves, strict=True)
    ]
    return jax.tree.unflatten(treedef, stacked)


def _exact_graded(wt, at, order, k):
    """Single motion: the exact (φ, φ°) over [t_n, t_n + kh], graded: (order+1 [h^m],
    order+1 [ε^d], 3) each, ε the motion amplitude (ω → εω, a → εa).

    θ(t_n + kh) has coefficients θ_m k^m of h^m; the dual logarithm is the jvp of the real one
    along the dual part (SPEC.md §3, transference).
    """
    R, D = _theta_graded(wt, at, order)
    scale = jnp.asarray([float(k) ** m for m in range(order + 1)], wt.dtype)[:, None, None]
    return jax.jvp(lambda r: _series_log(r, order), (R * scale,), (D * scale,))


def _exact_phi(wt, at, order, k):
    """Single motion: coefficients (order+1, 3) of the exact (φ, φ°) over [t_n, t_n + kh]."""
    return tuple(jnp.sum(x, axis=1) for x in _exact_graded(wt, at, order, k))


def _alg_phi(alg: _DualAlgorithm, wt, at, order):
    """Single motion: coefficients (order+1, 3) of the algorithm's (φ, φ°), by jet."""
    P = _increments(wt, order, alg.k, alg.history)
    B = _increments(at, order, alg.k, alg.history)
    return _jet(alg.fn, (P[0], B[0]), (P, B), order)


def _alg_low_degree(alg: _DualAlgorithm, wt, at, order):
    """Single motion: degree-1 and degree-2 parts (in the amplitude) of the algorithm's series.

    With X(h) = Σ_m X_m h^m the dual increments (X_0 = 0), G(X(h)) has degree-1 part
    DG(0)[X_m] and degree-2 part ½ Σ_(i+j=m) D²G(0)[X_i, X_j] at h^m — the first two terms of
    the same Taylor expansion jet computes, without the higher ones.
    """
    P = _increments(wt, order, alg.k, alg.history)
    B = _increments(at, order, alg.k, alg.history)
    zp, zb = jnp.zeros_like(P[0]), jnp.zeros_like(B[0])

    def d1(x, y):
        return jax.jvp(alg.fn, (zp, zb), (x, y))[1]

    def d2(x1, y1, x2, y2):
        inner = lambda p, b: jax.jvp(alg.fn, (p, b), (x2, y2))[1]
        return jax.jvp(inner, (zp, zb), (x1, y1))[1]

    lin = jax.vmap(d1)(P, B)  # row 0 is zero since X_0 = 0
    pairs = [(i, m - i) for m in range(2, order + 1) for i in range(1, m // 2 + 1)]
    zero = jnp.zeros((order + 1, 3), P.dtype)
    bil = (zero, zero)
    if pairs:
        ii = np.array([i for i, _ in pairs])
        jj = np.array([j for _, j in pairs])
        H = jax.vmap(d2)(P[ii], B[ii], P[jj], B[jj])
        w = jnp.asarray(np.where(ii == jj, 0.5, 1.0), P.dtype)[:, None]
        mm = ii + jj
        bil = tuple(zero.at[mm].add(w * h) for h in H)
    return lin, bil


def _exact_low_degree(wt, at, order, k):
    """Single motion: degree-1 and degree-2 parts of the exact series, and the whole."""
    phi, phi0 = _exact_graded(wt, at, order, k)
    return (phi[:, 1], phi0[:, 1]), (phi[:, 2], phi0[:, 2]), (phi.sum(1), phi0.sum(1))


def _over_batch(single, w, a):
    """Apply single(wt, at) -> pytree of (order+1, 3) over the batch axes of w, a."""
    batch = w.shape[1:-1]
    n = w.shape[0]
    wf = jnp.moveaxis(w.reshape(n, -1, 3), 1, 0)
    af = jnp.moveaxis(a.reshape(n, -1, 3), 1, 0)
    out = jax.vmap(single)(_taylor_batched(wf), _taylor_batched(af))
    return jax.tree.map(
        lambda x: jnp.moveaxis(x, 0, -2).reshape(*x.shape[1:-1], *batch, x.shape[-1]), out
    )


def _taylor_batched(x):  # (B, n, 3)
    n = x.shape[1]
    f = np.array([1.0 / math.factorial(j) for j in range(n)])
    return x * jnp.asarray(f, x.dtype)[None, :, None]


def exact_series(omega_derivs, accel_derivs, order: int, k: int = 1):
    """Taylor coefficients in h of the exact dual rotation vector (φ, φ°) over [t_n, t_n + kh].

    θ(t_n + kh) from :func:`exact_theta_series`, then the dual logarithm (SPEC.md §3) by
    ``jet``. Returns (phi, phi0), each (order + 1, ..., 3).
    """
    order = _check_order(order)
    k = _check_order(k, 1)
    w, a = _rates(omega_derivs, accel_derivs, order)
    return _exact_jit(w, a, order, k)


@functools.partial(jax.jit, static_argnums=(2, 3))
def _exact_jit(w, a, order, k):
    return _over_batch(lambda wt, at: _exact_phi(wt, at, order, k), w, a)


def algorithm_series(algorithm, omega_derivs, accel_derivs, order: int, *, k=None, history=None):
    """Taylor coefficients in h of an algorithm's (φ, φ°) (2.2)/(2.3) on a polynomial motion.

    Returns (phi, phi0), each (order + 1, ..., 3).
    """
    return _dispatch("algorithm", algorithm, omega_derivs, accel_derivs, order, k, history)


def _error_single(alg, wt, at, order):
    ap, ap0 = _alg_phi(alg, wt, at, order)
    ep, ep0 = _exact_phi(wt, at, order, alg.k)
    return ap - ep, ap0 - ep0


def step_error(algorithm, omega_derivs, accel_derivs, order: int, *, k=None, history=None):
    """Taylor coefficients in h of the one-step error δ = algorithm − exact of (φ, φ°).

    The quantity of (2.5) for φ and (2.7) for φ° (SPEC.md §2), expanded automatically through
    h^order (see the module docstring).

    Args:
        algorithm: a :class:`dqnav.Bilinear` or any object with ``k``, ``history`` and
            ``dual_rotation_vector`` (or ``rotation_vector``); or a function ``G(p, b) ->
            (phi, phi0)`` (e.g. ``dqnav.transfer(F)``) or ``F(p) -> phi``, with ``k=`` (and
            ``history=``) given. The function must accept windows (history + k, 3).
        omega_derivs: ``[ω_n, ω̇_n, ω̈_n, …]``, arrays (..., 3), or one array (n, ..., 3);
            at least ``order`` of them (h^m involves ω^(0) … ω^(m−1)).
        accel_derivs: ``[a_n, ȧ_n, ä_n, …]`` likewise, or None for a = 0.
        order: highest power of h (static).

    Returns:
        (dphi, dphi0), each (order + 1, ..., 3); row m is the coefficient of h^m.
        Jit-compatible (``order`` and the algorithm's structure static).
    """
    return _dispatch("error", algorithm, omega_derivs, accel_derivs, order, k, history)


class DegreeSplit(NamedTuple):
    """The error split by degree in the motion amplitude (ω → εω, a → εa).

    Each field is a pair (dphi, dphi0) of arrays (order + 1, ..., 3), row m the coefficient of
    h^m: ``linear`` (degree 1: the increments themselves), ``bilinear`` (degree 2: what a
    bilinear algorithm can match, the terms of (2.5)/(2.7)) and ``rest`` (degree ≥ 3: the cubic
    and higher terms of the Bortz equation, from h⁵ on). The three add up to
    :func:`step_error`.
    """

    linear: tuple
    bilinear: tuple
    rest: tuple


def _low_degree_single(alg, wt, at, order):
    (al, al0), (ab, ab0) = _alg_low_degree(alg, wt, at, order)
    (el, el0), (eb, eb0), _ = _exact_low_degree(wt, at, order, alg.k)
    return (al - el, al0 - el0), (ab - eb, ab0 - eb0)


def _by_degree_single(alg, wt, at, order):
    (al, al0), (ab, ab0) = _alg_low_degree(alg, wt, at, order)
    (el, el0), (eb, eb0), (et, et0) = _exact_low_degree(wt, at, order, alg.k)
    at_, at0 = _alg_phi(alg, wt, at, order)
    lin = (al - el, al0 - el0)
    bil = (ab - eb, ab0 - eb0)
    rest = (at_ - al - ab - (et - el - eb), at0 - al0 - ab0 - (et0 - el0 - eb0))
    return DegreeSplit(lin, bil, rest)


def step_error_by_degree(
    algorithm, omega_derivs, accel_derivs, order: int, *, k=None, history=None
) -> DegreeSplit:
    """:func:`step_error` split by degree in the motion amplitude (ω → εω, a → εa).

    Returns a :class:`DegreeSplit` (linear, bilinear, rest), each a pair (dphi, dphi0) of
    arrays (order + 1, ..., 3). The degree-1 and -2 parts are the first and second derivatives
    in ε at ε = 0 (for the algorithm: DG(0) and D²G(0) applied to the increment polynomials);
    the rest is the full :func:`step_error` minus these.
    """
    return _dispatch("by_degree", algorithm, omega_derivs, accel_derivs, order, k, history)


_SINGLE = {
    "algorithm": lambda alg, wt, at, order: _alg_phi(alg, wt, at, order),
    "error": _error_single,
    "by_degree": _by_degree_single,
    "low_degree": _low_degree_single,
}


def _dispatch(what, algorithm, omega_derivs, accel_derivs, order, k, history):
    """Validate, then run ``_SINGLE[what]`` over the batch under ``jit``."""
    as_dual_algorithm(algorithm, k, history)  # validation, eagerly
    order = _check_order(order)
    w, a = _rates(omega_derivs, accel_derivs, order)
    return _jitted(what, algorithm, (w, a), order, k, history)


def _jitted(what, algorithm, arrays, order, k, history):
    """Run ``_run(what)`` under ``jit``.

    A pytree algorithm (e.g. Bilinear) passes its array leaves as jit arguments and its
    structure as a static argument (its label is dropped from the cache key); any other
    algorithm is a static argument when hashable, else it is closed over (traced per call).
    """
    leaves, treedef, static = _split(algorithm)
    if treedef is not None:
        return _run_pytree(leaves, treedef, arrays, what, order, k, history)
    try:
        hash(static)
    except TypeError:
        return jax.jit(lambda arrays: _run(static, arrays, what, order, k, history))(arrays)
    return _run_static(static, arrays, what, order, k, history)


def _run(algorithm, arrays, what, order, k, history):
    alg = as_dual_algorithm(algorithm, k, history)
    if what == "measure":  # low-degree terms on basis inputs and the split on references
        wb, ab, wr, ar = arrays
        return (
            _run(alg, (wb, ab), "low_degree", order, k, history),
            _run(alg, (wr, ar), "by_degree", order, k, history),
        )
    single = _SINGLE[what]
    w, a = arrays
    return _over_batch(lambda wt, at: single(alg, wt, at, order), w, a)


@functools.partial(jax.jit, static_argnums=(1, 3, 4, 5, 6))
def _run_pytree(leaves, treedef, arrays, what, order, k, history):
    return _run(jax.tree.unflatten(treedef, leaves), arrays, what, order, k, history)


@functools.partial(jax.jit, static_argnums=(0, 2, 3, 4, 5))
def _run_static(algorithm, arrays, what, order, k, history):
    return _run(algorithm, arrays, what, order, k, history)


def _split(algorithm):
    """(leaves, treedef, None) for an array pytree, else (None, None, algorithm)."""
    if isinstance(algorithm, _DualAlgorithm):
        return None, None, algorithm
    alg = algorithm
    if dataclasses.is_dataclass(alg) and not isinstance(alg, type):
        if any(f.name == "label" for f in dataclasses.fields(alg)):
            try:
                alg = dataclasses.replace(alg, label="")
            except Exception:  # noqa: BLE001 - keep the original if it cannot be rebuilt
                alg = algorithm
    leaves, treedef = jax.tree.flatten(alg)
    if leaves and all(isinstance(x, (jax.Array, np.ndarray)) for x in leaves):
        return leaves, treedef, None
    return None, None, algorithm


# --------------------------------------------------------------------------------------------
# order
# --------------------------------------------------------------------------------------------


def order(
    algorithm,
    max_order: int = 8,
    *,
    tol: float = 1e-9,
    seed: int = 0,
    samples: int = 3,
    k=None,
    history=None,
) -> int:
    """The lowest power of h in the one-step error of φ or φ°, computed by expansion.

    Expands :func:`step_error` through ``max_order`` on ``samples`` random motions (normal
    derivatives, ``numpy.random.default_rng(seed)``) and returns the first m whose coefficient
    is above ``tol`` relative to the size of the exact coefficients (at h^m plus at h¹).
    For a Lebedev structure (2.4) this is 4, or 5 where 2μ₂ − 3kμ₁ = 0 (2.5).
    Raises ValueError if the error vanishes through h^max_order.
    """
    max_order = _check_order(max_order, 1)
    alg = as_dual_algorithm(algorithm, k, history)
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(max_order, samples, 3))
    a = rng.normal(size=(max_order, samples, 3))
    # expand to h⁵ first (enough for every bilinear algorithm: the cubic terms of the exact
    # solution appear at h⁵), and further only when the error vanishes that far
    for depth in sorted({min(5, max_order), max_order}):
        wj, aj = jnp.asarray(w[:depth]), jnp.asarray(a[:depth])
        errs = step_error(algorithm, wj, aj, depth, k=k, history=history)
        exact = exact_series(wj, aj, depth, alg.k)
        found = []
        for e, x in zip(errs, exact, strict=True):
            e = np.linalg.norm(np.asarray(e), axis=-1).max(axis=-1)  # (depth + 1,)
            x = np.linalg.norm(np.asarray(x), axis=-1).max(axis=-1)
            found += [m for m in range(depth + 1) if e[m] > tol * (x[m] + x[1])]
        if found:
            return min(found)
    raise ValueError(
        f"the error of {alg.label} vanishes through h^{max_order} on random motions; "
        "increase max_order"
    )


_lowest_order = order


# --------------------------------------------------------------------------------------------
# exact error terms
# --------------------------------------------------------------------------------------------


class Coefficients(NamedTuple):
    """Float coefficients of the degree-1 and degree-2 error terms (jit/grad-compatible).

    With D = order (derivative orders 0 … D−1):
        phi_linear[m, a]: coefficient of h^m ω^(a) in δφ (non-zero only for a = m − 1).
        phi0_linear[m, a]: coefficient of h^m a^(a) in δφ°.
        phi[m, a, b]: coefficient of h^m ω^(a) × ω^(b) in δφ, a < b, a + b + 2 = m.
        phi0[m, a, b]: coefficient of h^m a^(a) × ω^(b) in δφ°, a + b + 2 = m (any a, b).
    """

    phi_linear: Any
    phi0_linear: Any
    phi: Any
    phi0: Any


def _basis(order):
    """Static list of basis inputs: (kind, a, b, ω orders->vectors, a orders->vectors)."""
    D = max(order, 1)
    items = []
    for m in range(1, order + 1):
        items.append(("phi_linear", m, m - 1, -1, {m - 1: 0}, {}))
        items.append(("phi0_linear", m, m - 1, -1, {}, {m - 1: 0}))
    for m in range(2, order + 1):
        for a in range(m - 1):
            b = m - 2 - a
            if a < b:
                items.append(("phi", m, a, b, {a: 0, b: 1}, {}))
            items.append(("phi0", m, a, b, {b: 1}, {a: 0}))
    return D, items


def error_coefficients(algorithm, order: int, *, k=None, history=None) -> Coefficients:
    """Degree-1 and degree-2 error coefficients on the basis terms, as floats.

    Each is measured on a basis input (ω^(a) = e_x, ω^(b) = e_y or a^(a) = e_x, …) from the
    degree split of :func:`step_error_by_degree`. Differentiable in the algorithm's
    coefficients and vmappable over them (e.g. ``jax.vmap(lambda C: error_coefficients(
    dqnav.Bilinear(C, k, history), 5))(Cs)``). See :func:`error_terms` for exact rationals.
    """
    as_dual_algorithm(algorithm, k, history)
    order = _check_order(order, 1)
    wb, ab = _basis_inputs(order)
    low = _jitted("low_degree", algorithm, (wb, ab), order, k, history)
    return _read_basis(low, order)


def _basis_inputs(order):
    D, items = _basis(order)
    dtype = jnp.result_type(float)
    wb = np.zeros((D, len(items), 3))
    ab = np.zeros((D, len(items), 3))
    for n, (_, _, _, _, wo, ao) in enumerate(items):
        for o, e in wo.items():
            wb[o, n, e] = 1.0
        for o, e in ao.items():
            ab[o, n, e] = 1.0
    return jnp.asarray(wb, dtype), jnp.asarray(ab, dtype)


def _read_basis(low, order) -> Coefficients:
    """Coefficients from the degree-1/2 parts on the basis inputs of :func:`_basis`."""
    D, items = _basis(order)
    (l1, l0), (b1, b0) = low
    # each (order+1 [power of h], N [basis input], 3); read e_x for linear terms, e_z = e_x × e_y
    read = {
        "phi_linear": (l1, 0),
        "phi0_linear": (l0, 0),
        "phi": (b1, 2),
        "phi0": (b0, 2),
    }
    out = {}
    for kind, (src, comp) in read.items():
        sel = [(n, it) for n, it in enumerate(items) if it[0] == kind]
        linear = kind.endswith("linear")
        shape = (order + 1, D) if linear else (order + 1, D, D)
        table = jnp.zeros(shape, src.dtype)
        if sel:
            n_idx = np.array([n for n, _ in sel])
            m_idx = np.array([it[1] for _, it in sel])
            vals = src[m_idx, n_idx, comp]
            idx = (m_idx, np.array([it[2] for _, it in sel]))
            if not linear:
                idx = (*idx, np.array([it[3] for _, it in sel]))
            table = table.at[idx].set(vals)
        out[kind] = table
    return Coefficients(**out)


def _predict(coeffs, w, a):
    """Degree-1 and -2 parts predicted from coefficients (numpy, float): (phi1, phi2, phi01,
    phi02), each (order+1, S, 3), for derivative arrays w, a (D, S, 3)."""
    cl, cl0, cb, cb0 = (np.asarray(x, dtype=np.float64) for x in coeffs)
    ww = np.cross(w[:, None], w[None, :])  # ω^(x) × ω^(y), (D, D, S, 3)
    aw = np.cross(a[:, None], w[None, :])  # a^(x) × ω^(y)
    return (
        np.einsum("mx,xsc->msc", cl, w),
        np.einsum("mxy,xysc->msc", cb, ww),
        np.einsum("mx,xsc->msc", cl0, a),
        np.einsum("mxy,xysc->msc", cb0, aw),
    )


def _derivative_symbol(base: str, n: int) -> str:
    marks = {0: "", 1: "\u0307", 2: "\u0308", 3: "\u20db", 4: "\u20dc"}
    return base + marks[n] if n in marks else f"{base}^({n})"


def _fmt_fraction(c) -> str:
    if isinstance(c, Fraction):
        return str(c.numerator) if c.denominator == 1 else f"{c.numerator}/{c.denominator}"
    return f"{c:.12g}"


@dataclasses.dataclass(frozen=True)
class ErrorTerms:
    """The one-step error of an algorithm on the basis terms, with exact coefficients.

    Attributes:
        label: the algorithm's name.
        k, history: its structure.
        order: the highest power of h examined.
        phi: {m: {key: c}} — δφ at h^m; key (a,) is ω^(a), key (a, b) is ω^(a) × ω^(b).
        phi0: {m: {key: c}} — δφ° at h^m; key (a,) is a^(a), key (a, b) is a^(a) × ω^(b).
        rest_phi, rest_phi0: {m: size} — the part of degree ≥ 3 in the rates at h^m (not
            matchable by a bilinear algorithm), as the largest norm over the reference motions
            (random integer derivatives); 0.0 where it vanishes.
        exact: True when the coefficients are confirmed rationals (Fraction), False for floats.
    """

    label: str
    k: int
    history: int
    order: int
    phi: dict
    phi0: dict
    rest_phi: dict
    rest_phi0: dict
    exact: bool = True

    @property
    def leading_order(self) -> int | None:
        """The lowest m with a non-zero term (bilinear, linear or rest), None if none."""
        for m in range(self.order + 1):
            if self.phi.get(m) or self.phi0.get(m) or self.rest_phi.get(m) or self.rest_phi0.get(m):
                return m
        return None

    def truncated(self, order: int) -> ErrorTerms:
        """The same terms through h^order only."""
        cut = lambda d: {m: v for m, v in d.items() if m <= order}
        return dataclasses.replace(
            self,
            order=order,
            phi=cut(self.phi),
            phi0=cut(self.phi0),
            rest_phi=cut(self.rest_phi),
            rest_phi0=cut(self.rest_phi0),
        )

    def coefficient(self, m: int, a: int, b: int | None = None, dual: bool = False):
        """The coefficient of h^m ω^(a) × ω^(b) (or ω^(a) with b None; a^(a) … when dual)."""
        key = (a,) if b is None else (a, b)
        table = self.phi0 if dual else self.phi
        return table.get(m, {}).get(key, Fraction(0) if self.exact else 0.0)

    def terms(self, m: int, dual: bool = False) -> str:
        """The terms at h^m as text, e.g. ``-1/24 ω × ω̈``."""
        table = (self.phi0 if dual else self.phi).get(m, {})
        parts = []
        done = set()
        for key in sorted(table, key=lambda t: (len(t), t)):
            if key in done:
                continue
            c = table[key]
            if len(key) == 1:
                sym = _derivative_symbol("a" if dual else "ω", key[0])
            elif not dual:
                sym = f"{_derivative_symbol('ω', key[0])} × {_derivative_symbol('ω', key[1])}"
            else:
                x, y = key
                partner = table.get((y, x))
                ax, wy = _derivative_symbol("a", x), _derivative_symbol("ω", y)
                if x < y and partner is not None and partner == -c:
                    wx, ay = _derivative_symbol("ω", x), _derivative_symbol("a", y)
                    sym = f"({ax} × {wy} + {wx} × {ay})"
                    done.add((y, x))
                else:
                    sym = f"{ax} × {wy}"
            parts.append((c, sym))
        if not parts:
            return "0"
        out = ""
        for n, (c, sym) in enumerate(parts):
            neg = c < 0
            mag = _fmt_fraction(-c if neg else c)
            coef = "" if mag == "1" else mag + " "
            if n == 0:
                out += ("-" if neg else "") + coef + sym
            else:
                out += (" - " if neg else " + ") + coef + sym
        return out

    def __str__(self) -> str:
        lead = self.leading_order
        lines = [
            f"error per step (algorithm − exact) of {self.label}, k={self.k}, "
            f"history={self.history}: "
            + (f"leading order h^{lead}" if lead is not None else f"zero through h^{self.order}")
        ]
        for m in range(self.order + 1):
            for dual, table, rest in (
                (False, self.phi, self.rest_phi),
                (True, self.phi0, self.rest_phi0),
            ):
                r = rest.get(m, 0.0)
                if not table.get(m) and not r:
                    continue
                name = "δφ°" if dual else "δφ "
                line = f"  {name} h^{m}: {self.terms(m, dual)}"
                if r:
                    line += f"  [+ terms of degree ≥ 3 in the rates, size {r:.3g}]"
                lines.append(line)
        return "\n".join(lines)


def _rationalize(x: float, max_denominator: int, zero: float) -> Fraction:
    if abs(x) <= zero:
        return Fraction(0)
    return Fraction(x).limit_denominator(max_denominator)


def _reference_motions(order, seed, samples):
    """Random integer derivatives (D, samples, 3) for ω and a, for the re-evaluation."""
    rng = np.random.default_rng(seed)
    D = max(order, 1)
    w = rng.integers(-3, 4, size=(D, samples, 3)).astype(np.float64)
    a = rng.integers(-3, 4, size=(D, samples, 3)).astype(np.float64)
    return w, a


def _measure(algorithm, order, k, history, w, a):
    """Float coefficients on the basis, and the degree split on the reference motions (one
    jitted call)."""
    wb, ab = _basis_inputs(order)
    low, split = _jitted("measure", algorithm, (wb, ab, w, a), order, k, history)
    return _read_basis(low, order), DegreeSplit(*split)


def error_terms(
    algorithm,
    order: int | None = None,
    *,
    max_denominator: int = 10**6,
    rational: bool = True,
    seed: int = 0,
    samples: int = 4,
    k=None,
    history=None,
) -> ErrorTerms:
    """The error of an algorithm through h^order on the basis terms, with exact rationals.

    δφ = Σ_m h^m [Σ_a c_a ω^(a) + Σ_(a<b) c_ab ω^(a) × ω^(b) + (degree ≥ 3)], and δφ°
    likewise with a^(a) and a^(a) × ω^(b) (for a transferred algorithm these pair up as
    c_ab (a^(a) × ω^(b) + ω^(a) × a^(b)), the form of (2.7)). For a Lebedev structure (2.4) the
    h⁴ term is k³/(72μ₁)(2μ₂ − 3kμ₁) ω × ω̈ (2.5).

    The coefficients are measured in float64 on integer basis inputs
    (:func:`error_coefficients`), recovered as fractions with denominator ≤
    ``max_denominator`` and confirmed by re-evaluation on ``samples`` random integer motions:
    the degree-1 and -2 parts predicted by the fractions must match the measured ones to 1e-11
    relative, else ValueError (with ``rational=False`` float coefficients are returned,
    unconfirmed). The part of degree ≥ 3 in the rates (cubic and higher terms of the Bortz
    equation, from h⁵ on; the same for every bilinear algorithm) is reported apart, by size.

    Args:
        algorithm: as for :func:`step_error`.
        order: highest power of h; default: the algorithm's :func:`order` (its leading term).

    Returns:
        an :class:`ErrorTerms`; ``print`` it for terms like ``-1/24 h^4 ω × ω̈``.
    """
    kw = dict(
        max_denominator=max_denominator,
        rational=rational,
        seed=seed,
        samples=samples,
        k=k,
        history=history,
    )
    if order is not None:
        return error_terms_many([algorithm], order, **kw)[0]
    # expand to h⁵ (enough for every bilinear algorithm), further only if all of it vanishes
    for depth in (5, 8):
        terms = error_terms_many([algorithm], depth, **kw)[0]
        lead = terms.leading_order
        if lead is not None:
            return terms.truncated(lead)
    raise ValueError(f"the error of {terms.label} vanishes through h^8; pass order=")


def error_terms_many(
    algorithms,
    order: int,
    *,
    max_denominator: int = 10**6,
    rational: bool = True,
    seed: int = 0,
    samples: int = 4,
    k=None,
    history=None,
) -> list[ErrorTerms]:
    """:func:`error_terms` for many algorithms at once (through h^order).

    Pytree algorithms of the same structure (e.g. all :class:`dqnav.Bilinear` with the same k
    and history, whatever their C and label) are stacked and measured in one vmapped,
    jitted call; other algorithms one by one.
    """
    order = _check_order(order, 1)
    algorithms = list(algorithms)
    w, a = _reference_motions(order, seed, samples)
    wj, aj = jnp.asarray(w), jnp.asarray(a)
    groups: dict = {}
    singles = []
    for n, alg in enumerate(algorithms):
        as_dual_algorithm(alg, k, history)  # validation
        leaves, treedef, _ = _split(alg)
        if treedef is None:
            singles.append(n)
        else:
            key = (treedef, tuple((x.shape, str(x.dtype)) for x in leaves))
            groups.setdefault(key, []).append((n, leaves))
    measured: dict = {}
    for (treedef, _), members in groups.items():
        stacked = [
            jnp.stack([jnp.asarray(m[1][i]) for m in members]) for i in range(treedef.num_leaves)
        ]
        fn = lambda lv, treedef=treedef: _measure(
            jax.tree.unflatten(treedef, lv), order, k, history, wj, aj
        )
        out = jax.tree.map(np.asarray, jax.vmap(fn)(stacked))
        for j, (n, _) in enumerate(members):
            measured[n] = jax.tree.map(lambda x, j=j: x[j], out)
    for n in singles:
        measured[n] = jax.tree.map(np.asarray, _measure(algorithms[n], order, k, history, wj, aj))
    return [
        _finish(algorithms[n], measured[n], order, w, a, max_denominator, rational, k, history)
        for n in range(len(algorithms))
    ]


def _finish(algorithm, measured, order, w, a, max_denominator, rational, k, history):
    alg = as_dual_algorithm(algorithm, k, history)
    coeffs, split = measured
    zero = 1e-12
    if rational:
        to_fraction = np.vectorize(
            lambda v: _rationalize(float(v), max_denominator, zero), otypes=[object]
        )
        exact = tuple(to_fraction(x) for x in coeffs)
    else:
        exact = tuple(np.where(np.abs(x) <= zero, 0.0, x) for x in coeffs)
    (l1, l0), (b1, b0), (r1, r0) = split
    if rational:
        p1, p2, q1, q2 = _predict(exact, w, a)
        for name, meas, pred in (
            ("δφ, degree 1", l1, p1),
            ("δφ, degree 2", b1, p2),
            ("δφ°, degree 1", l0, q1),
            ("δφ°, degree 2", b0, q2),
        ):
            diff = float(np.max(np.abs(meas - pred)))
            scale = max(1.0, float(np.max(np.abs(meas))))
            if diff > 1e-11 * scale:
                raise ValueError(
                    f"{alg.label}: the {name} error terms are not confirmed as rationals with "
                    f"denominator <= {max_denominator} (mismatch {diff:.3g} on re-evaluation);"
                    " the coefficients may be irrational (tuned floats: use rational=False), "
                    "or the algorithm not rotation-covariant"
                )
    total = max(1.0, float(np.max(np.abs(l1 + b1 + r1))), float(np.max(np.abs(l0 + b0 + r0))))
    rest = np.linalg.norm(r1, axis=-1).max(axis=-1)
    rest0 = np.linalg.norm(r0, axis=-1).max(axis=-1)
    D = max(order, 1)

    def table(lin, bil):
        out = {}
        for m in range(order + 1):
            row = {}
            for x in range(D):
                if lin[m, x] != 0:
                    row[(x,)] = lin[m, x]
                for y in range(D):
                    if bil[m, x, y] != 0:
                        row[(x, y)] = bil[m, x, y]
            if row:
                out[m] = row
        return out

    cl, cl0, cb, cb0 = exact
    return ErrorTerms(
        label=alg.label,
        k=alg.k,
        history=alg.history,
        order=order,
        phi=table(cl, cb),
        phi0=table(cl0, cb0),
        rest_phi={m: float(r) for m, r in enumerate(rest) if r > 1e-11 * total},
        rest_phi0={m: float(r) for m, r in enumerate(rest0) if r > 1e-11 * total},
        exact=rational,
    )
