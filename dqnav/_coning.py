"""Coning algorithms (2.2): the rotation vector of one computation step from gyro increments.

Window convention. An algorithm reads a window of ``W = history + k`` sub-interval increments,
oldest first: rows ``0 … history−1`` are past data, rows ``history … W−1`` the k sub-intervals
of the current step [t_n, t_n + kh]. The bilinear family used throughout the field is

    φ = Σ_{m ≥ history} p_m + Σ_{a<b} C_ab p_a × p_b,

with C a strictly upper-triangular (W, W) coefficient matrix. The Lebedev family (2.4),
φ_{n+k} = p_{n+k} + ξ p_{I,i} × p_{J,j}, ξ = k³/(6μ₁), is the special case whose C is ξ times
the antisymmetrised outer product of two index vectors (SPEC.md §2, seed index convention:
p_{n+v} = ∫_{t_n}^{t_n+vh} ω for v > 0 and ∫_{t_n+vh}^{t_n} ω for v < 0).

Third order: the per-step error of any Lebedev structure is O(h⁴), given by (2.5); it is
O(h⁵) when 2μ₂ − 3kμ₁ = 0.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import check_last_axis, is_concrete
from ._quaternion import cross
from ._transference import transfer

__all__ = [
    "Bilinear",
    "bilinear",
    "uncompensated",
    "lebedev",
    "lebedev_xi",
    "mu",
    "index_vector",
]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Bilinear:
    """A bilinear coning algorithm φ = Σ_{current} p_m + Σ_{a<b} C_ab p_a × p_b.

    Attributes:
        C: (W, W) strictly upper-triangular coefficients, W = history + k (a pytree leaf:
            differentiable and tunable).
        k: sub-intervals per computation step (static).
        history: past sub-intervals read by the algorithm (static).
        label: a human-readable name (static).
    """

    C: jax.Array
    k: int = dataclasses.field(metadata=dict(static=True))
    history: int = dataclasses.field(default=0, metadata=dict(static=True))
    label: str = dataclasses.field(default="bilinear", metadata=dict(static=True))

    @property
    def window(self) -> int:
        """W = history + k, the number of sub-interval increments one step reads."""
        return self.history + self.k

    def rotation_vector(self, p):
        """φ of one step from a window of gyro increments p, (..., W, 3) → (..., 3)."""
        p = _check_window(p, self.window, "p")
        C = jnp.asarray(self.C).astype(p.dtype)
        current = jnp.sum(p[..., self.history :, :], axis=-2)
        q = jnp.einsum("ab,...bj->...aj", C, p)  # q_a = Σ_b C_ab p_b
        return current + jnp.sum(cross(p, q), axis=-2)

    def dual_rotation_vector(self, p, b):
        """(φ, φ°) of one step by transference (2.3): the same F applied to q = p + s b."""
        return transfer(self.rotation_vector)(p, b)

    def __call__(self, p):
        return self.rotation_vector(p)

    def order(self, **kwargs) -> int:
        """The lowest power of h in the per-step error (computed by Taylor expansion)."""
        from . import taylor  # local import: taylor builds on this module

        return taylor.order(self, **kwargs)


def _check_window(p, window: int, name: str):
    p = check_last_axis(p, 3, name)
    if p.ndim < 2 or p.shape[-2] != window:
        raise ValueError(
            f"{name} must have shape (..., {window}, 3) (a window of history + k increments), "
            f"got {tuple(p.shape)}"
        )
    return p


def _check_static_ints(k, history):
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k (sub-intervals per step) must be a positive int, got {k!r}")
    if not isinstance(history, (int, np.integer)) or history < 0:
        raise ValueError(f"history must be a non-negative int, got {history!r}")
    return int(k), int(history)


def bilinear(k: int, C, history: int = 0, label: str = "bilinear") -> Bilinear:
    """A bilinear algorithm from a strictly upper-triangular (W, W) matrix C, W = history + k."""
    k, history = _check_static_ints(k, history)
    W = history + k
    C = jnp.asarray(C)
    if not jnp.issubdtype(C.dtype, jnp.floating):
        C = C.astype(jnp.result_type(float))
    if C.shape != (W, W):
        raise ValueError(
            f"C must have shape (W, W) = ({W}, {W}) for k={k}, history={history}; "
            f"got {tuple(C.shape)}"
        )
    if is_concrete(C):
        Cn = np.asarray(C)
        if not np.all(np.isfinite(Cn)):
            raise ValueError("C contains NaN or infinite coefficients")
        if np.any(np.tril(Cn) != 0):
            raise ValueError(
                "C must be strictly upper triangular (C[a, b] = 0 for a >= b): "
                "the coefficient of p_a × p_b is stored at a < b"
            )
    return Bilinear(C, k, history, label)


def uncompensated(k: int, history: int = 0) -> Bilinear:
    """φ = Σ p over the step: no coning compensation (the first-order reference)."""
    k, history = _check_static_ints(k, history)
    W = history + k
    return bilinear(k, jnp.zeros((W, W)), history, label=f"uncompensated(k={k})")


def mu(sigma: int, I: int, i: int, J: int, j: int) -> int:
    """μ_σ of SPEC.md §2 (corrected).

    μ_σ = |iJ|(i^σ−J^σ) + |Ij|(I^σ−j^σ) − |IJ|(I^σ−J^σ) − |ij|(i^σ−j^σ) (the source prints |iI|
    in the first term, a misprint).
    """
    s = int(sigma)
    I, i, J, j = (int(v) for v in (I, i, J, j))
    return (
        abs(i * J) * (i**s - J**s)
        + abs(I * j) * (I**s - j**s)
        - abs(I * J) * (I**s - J**s)
        - abs(i * j) * (i**s - j**s)
    )


def _check_structure(k, I, i, J, j, history):
    for name, v in zip("IiJj", (I, i, J, j), strict=True):
        if not isinstance(v, (int, np.integer)):
            raise ValueError(f"index {name} must be an int, got {v!r}")
        if not -history <= v <= k:
            raise ValueError(
                f"index {name}={v} is outside [-history, k] = [{-history}, {k}]; "
                "negative indices read past sub-intervals, so history must be at least "
                f"{-min(I, i, J, j, 0)}"
            )
    if I == i or J == j:
        raise ValueError(
            f"degenerate structure (I, i, J, j) = {(I, i, J, j)}: I = i or J = j "
            "makes an increment p_{I,i} or p_{J,j} vanish"
        )
    m1 = mu(1, I, i, J, j)
    if m1 == 0:
        raise ValueError(
            f"degenerate structure (I, i, J, j) = {(I, i, J, j)}: mu_1 = 0, so the "
            "structure has no coning term and xi = k^3/(6 mu_1) is undefined"
        )
    return m1


def lebedev_xi(k: int, I: int, i: int, J: int, j: int) -> Fraction:
    """ξ = k³ / (6 μ₁) of (2.4), exactly."""
    k, _ = _check_static_ints(k, 0)
    m1 = _check_structure(k, I, i, J, j, history=max(0, -min(I, i, J, j)))
    return Fraction(k**3, 6 * m1)


def index_vector(v: int, k: int, history: int) -> np.ndarray:
    """Window weights of p_{n+v}: ∫_{t_n}^{t_n+vh} ω for v > 0, ∫_{t_n+vh}^{t_n} ω for v < 0."""
    u = np.zeros(history + k, dtype=np.int64)
    if v > 0:
        u[history : history + v] = 1
    elif v < 0:
        u[history + v : history] = 1
    return u


def lebedev_matrix(k: int, I: int, i: int, J: int, j: int, history: int) -> np.ndarray:
    """Integer (W, W) strictly upper matrix T with p_{I,i} × p_{J,j} = Σ_{a<b} T_ab p_a × p_b."""
    u = index_vector(I, k, history) - index_vector(i, k, history)
    w = index_vector(J, k, history) - index_vector(j, k, history)
    outer = np.outer(u, w)
    return np.triu(outer - outer.T, 1)


def lebedev(k: int, I: int, i: int, J: int, j: int, history: int | None = None) -> Bilinear:
    """The (2.4) algorithm φ = p_{n+k} + ξ p_{I,i} × p_{J,j}, ξ = k³/(6μ₁).

    ``history`` defaults to the number of past sub-intervals the indices reach.
    Degenerate structures (μ₁ = 0, I = i, J = j, indices outside [−history, k]) are refused.
    """
    k, _ = _check_static_ints(k, 0)
    if history is None:
        history = max(0, -min(I, i, J, j))
    k, history = _check_static_ints(k, history)
    _check_structure(k, I, i, J, j, history)
    xi = lebedev_xi(k, I, i, J, j)
    T = lebedev_matrix(k, I, i, J, j, history)
    return bilinear(k, float(xi) * T, history, label=f"lebedev(k={k}, I={I}, i={i}, J={J}, j={j})")
