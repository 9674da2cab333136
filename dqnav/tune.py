"""Gradient-based tuning of bilinear coning/sculling algorithms (2.2)–(2.3), with optax.

A **structure** fixes which cross products an algorithm uses: the bilinear matrix of (2.2) is a
linear parametrisation C = Σ_r c_r T_r with fixed integer (W, W) term matrices T_r (W = history
+ k, window rows oldest first; T_r[a, b] is the weight of p_a × p_b, a < b). The integers are
static (hashable) structure, the coefficients c_r are the only pytree leaves, so an algorithm
``structure.algorithm(c)`` can be differentiated, jitted and passed to :func:`dqnav.integrate`.

**Objectives.** Every objective is computed from the part of the one-step error that is
quadratic in the motion amplitude (the bilinear part; :mod:`dqnav._tune_series`), which is
affine in c. With time in units of 1/Ω and λ = Ωh:

- ``"coning"``: classical coning at small half-angle α. The drift per step (cone-axis component
  of δφ, SPEC.md §2 sign: algorithm minus truth) is α² Σ_m e_m(c) λ^m + O(α⁴); the leading
  e_m are zeroed in order (the low-frequency optimum). Only the α² part is used, so the exact
  solution's own α⁴ (Bortz cubic) terms cannot bias the fit.
- ``"coning-band"``: mean over λ ∈ [0, x_max] of the squared α² drift rate δφ₂/(kλ).
- ``"sculling"`` / ``"sculling-band"``: the same for the rectified velocity error (z component of
  δφ° (2.7)) of the transferred algorithm (2.3) on classical sculling ω = A_θ cos t e_x,
  a = A_a sin t e_y, in units of A_θ A_a.
- ``"polynomial"``: zero the bilinear error coefficients of ω⁽ⁱ⁾ × ω⁽ʲ⁾ (h power i + j + 2) for
  0 ≤ i < j ≤ d, for the largest degree d the structure allows: then the algorithm's bilinear
  error vanishes for every angular rate polynomial in time of degree ≤ d.

**Fitting** (:func:`fit`): the conditions that can be met are found by a rank analysis of the
ordered system (the longest consistent prefix); the coefficients are then found by gradient
descent (optax Adam, then L-BFGS) on the normalised sum of squares; exact fractions are
recovered with ``Fraction.limit_denominator`` and confirmed by re-evaluating the objective (and,
where the system's rows are themselves recovered exactly, by exact rational arithmetic).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import _tune_series as _ts
from ._coning import Bilinear, lebedev_matrix, mu

__all__ = [
    "Structure",
    "Tuned",
    "structure",
    "cross_with_last",
    "all_pairs",
    "miller",
    "symmetric_four",
    "lebedev_structure",
    "Objective",
    "objective",
    "FitResult",
    "LeadingTerm",
    "fit",
    "TuningError",
    "DivergenceError",
    "ObjectiveNotMet",
    "search",
    "exhaustive",
    "SearchResult",
    "recover_lebedev_xi",
    "lebedev_table_structures",
    "conditions",
]


class TuningError(ValueError):
    """A structure or objective that cannot be tuned as asked."""


class DivergenceError(TuningError, FloatingPointError):
    """The optimisation diverged (non-finite or growing loss)."""


class ObjectiveNotMet(TuningError):
    """The structure cannot meet the requested order/degree; ``best`` holds the best fit."""

    def __init__(self, message, best):
        super().__init__(message)
        self.best = best


# ---------------------------------------------------------------------------------------------
# Structures
# ---------------------------------------------------------------------------------------------


def _as_term(T, W: int) -> tuple[tuple[int, ...], ...]:
    arr = np.asarray(T)
    if arr.shape != (W, W):
        raise ValueError(f"each term must be a ({W}, {W}) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr.astype(float))) or np.any(arr != np.round(arr)):
        raise ValueError("term matrices must have integer entries")
    arr = arr.astype(np.int64)
    if np.any(np.tril(arr) != 0):
        raise ValueError(
            "term matrices must be strictly upper triangular: T[a, b] (a < b) is the weight "
            "of p_a × p_b; write p_b × p_a as −1 at T[a, b]"
        )
    if not np.any(arr):
        raise ValueError("a term matrix is all zero (it multiplies no cross product)")
    return tuple(tuple(int(v) for v in row) for row in arr)


@dataclasses.dataclass(frozen=True)
class Structure:
    """Static structure of a tuned bilinear algorithm: C = Σ_r c_r T_r (hashable).

    Attributes:
        k: sub-intervals per step.
        history: past sub-intervals in the window.
        terms: the integer term matrices T_r as nested tuples, each (W, W).
        names: a readable name per term (e.g. ``"p1×p3"``; window rows numbered from 1 for
            current sub-intervals and 0, −1, … for past ones).
        label: a name for the structure.
    """

    k: int
    history: int
    terms: tuple
    names: tuple
    label: str = "structure"

    @property
    def window(self) -> int:
        return self.history + self.k

    @property
    def n_terms(self) -> int:
        return len(self.terms)

    @property
    def matrices(self) -> np.ndarray:
        """(R, W, W) integer array of the term matrices."""
        return np.asarray(self.terms, dtype=np.int64).reshape(
            self.n_terms, self.window, self.window
        )

    @property
    def cost(self) -> int:
        """Number of distinct cross products the structure evaluates."""
        return int(np.count_nonzero(np.any(self.matrices != 0, axis=0)))

    def algorithm(self, coefficients, label: str | None = None) -> Tuned:
        """The algorithm with these coefficients (a pytree: coefficients are its only leaf)."""
        c = jnp.asarray(coefficients)
        if not jnp.issubdtype(c.dtype, jnp.floating):
            c = c.astype(jnp.result_type(float))
        if c.shape != (self.n_terms,):
            raise ValueError(f"expected {self.n_terms} coefficients, got shape {tuple(c.shape)}")
        return Tuned(c, self, label or self.label)

    def describe(self, coefficients=None) -> str:
        """φ = Σ p + … as text, with the given coefficients (floats or Fractions)."""
        if coefficients is None:
            coefficients = [f"c{r + 1}" for r in range(self.n_terms)]
        parts = [f"{c}·({n})" for c, n in zip(coefficients, self.names, strict=True)]
        return "φ = Σp + " + " + ".join(parts)


def _row_name(m: int, history: int) -> str:
    v = m - history
    return f"p{v + 1}" if v >= 0 else f"p{v + 1}"


def _term_name(T: np.ndarray, history: int) -> str:
    """Readable name of a term matrix: a sum of weighted cross products."""
    out = []
    for a, b in zip(*np.nonzero(T), strict=True):
        w = int(T[a, b])
        s = f"{_row_name(a, history)}×{_row_name(b, history)}"
        out.append(s if w == 1 else (f"−{s}" if w == -1 else f"{w}{s}"))
    return " + ".join(out).replace("+ −", "− ")


def structure(k: int, terms, history: int = 0, names=None, label: str | None = None) -> Structure:
    """A structure from its (W, W) integer term matrices (W = history + k)."""
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"k must be a positive int, got {k!r}")
    if not isinstance(history, (int, np.integer)) or history < 0:
        raise ValueError(f"history must be a non-negative int, got {history!r}")
    k, history = int(k), int(history)
    W = k + history
    terms = tuple(_as_term(T, W) for T in terms)
    if not terms:
        raise ValueError("a structure needs at least one term")
    if names is None:
        names = tuple(_term_name(np.asarray(T), history) for T in terms)
    elif len(names) != len(terms):
        raise ValueError("names must have one entry per term")
    return Structure(k, history, terms, tuple(names), label or f"structure(k={k}, h={history})")


def _pair(W: int, a: int, b: int) -> np.ndarray:
    T = np.zeros((W, W), dtype=np.int64)
    T[a, b] = 1
    return T


def cross_with_last(n: int, history: int = 0) -> Structure:
    """φ = Σp + Σ_m c_m p_m × p_last for every earlier window row m (k = n sub-intervals)."""
    W = n + history
    if n < 1 or W < 2:
        raise ValueError("cross_with_last needs a window of at least two sub-intervals")
    return structure(
        n,
        [_pair(W, m, W - 1) for m in range(W - 1)],
        history,
        label=f"cross-with-last(n={n}, history={history})",
    )


def all_pairs(k: int, history: int = 0) -> Structure:
    """Every cross product p_a × p_b (a < b) of the window as its own term (index search)."""
    W = k + history
    if W < 2:
        raise ValueError("all_pairs needs a window of at least two sub-intervals")
    pairs = [(a, b) for a in range(W) for b in range(a + 1, W)]
    return structure(
        k,
        [_pair(W, a, b) for a, b in pairs],
        history,
        label=f"all-pairs(k={k}, history={history})",
    )


def miller() -> Structure:
    """Miller's three-sample form φ = Σp + c₁ p₁×p₃ + c₂ p₂×(p₃ − p₁)."""
    T1 = _pair(3, 0, 2)
    T2 = _pair(3, 1, 2) + _pair(3, 0, 1)  # p2×p3 − p2×p1 = p2×p3 + p1×p2
    return structure(3, [T1, T2], names=("p1×p3", "p2×(p3−p1)"), label="Miller three-sample")


def symmetric_four() -> Structure:
    """Four-sample form with p₁×p₂, p₃×p₄ tied and p₁×p₃, p₂×p₄ tied, plus p₁×p₄ and p₂×p₃."""
    T1 = _pair(4, 0, 1) + _pair(4, 2, 3)
    T2 = _pair(4, 0, 2) + _pair(4, 1, 3)
    return structure(
        4,
        [T1, T2, _pair(4, 0, 3), _pair(4, 1, 2)],
        names=("p1×p2 + p3×p4", "p1×p3 + p2×p4", "p1×p4", "p2×p3"),
        label="symmetric four-sample",
    )


def lebedev_structure(k: int, I: int, i: int, J: int, j: int, history=None) -> Structure:
    """The one-term structure p_{I,i} × p_{J,j} of (2.4) (seed index convention, SPEC.md §2)."""
    if history is None:
        history = max(0, -min(I, i, J, j))
    if mu(1, I, i, J, j) == 0:
        raise TuningError(
            f"(I, i, J, j) = {(I, i, J, j)} has mu_1 = 0: no coning term, nothing to tune"
        )
    T = lebedev_matrix(k, I, i, J, j, history)
    return structure(
        k,
        [T],
        history,
        names=(f"p_{{{I},{i}}}×p_{{{J},{j}}}",),
        label=f"lebedev(k={k}, I={I}, i={i}, J={J}, j={j})",
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Tuned:
    """A bilinear algorithm with C = Σ_r c_r T_r: coefficients are a leaf, the structure static.

    Has the algorithm interface of :class:`dqnav.Bilinear` (``k``, ``history``,
    ``rotation_vector``, ``dual_rotation_vector`` (2.3)), so it works with
    :func:`dqnav.integrate` and is differentiable in its coefficients.
    """

    coefficients: jax.Array
    structure: Structure = dataclasses.field(metadata=dict(static=True))
    label: str = dataclasses.field(default="tuned", metadata=dict(static=True))

    @property
    def k(self) -> int:
        return self.structure.k

    @property
    def history(self) -> int:
        return self.structure.history

    @property
    def window(self) -> int:
        return self.structure.window

    @property
    def C(self) -> jax.Array:
        T = jnp.asarray(self.structure.matrices, dtype=self.coefficients.dtype)
        return jnp.tensordot(self.coefficients, T, axes=1)

    def bilinear(self) -> Bilinear:
        return Bilinear(self.C, self.k, self.history, self.label)

    def rotation_vector(self, p):
        """φ (2.2) of one step from a window p (..., W, 3)."""
        return self.bilinear().rotation_vector(p)

    def dual_rotation_vector(self, p, b):
        """(φ, φ°) by transference (2.3)."""
        return self.bilinear().dual_rotation_vector(p, b)

    def __call__(self, p):
        return self.rotation_vector(p)


# ---------------------------------------------------------------------------------------------
# The ε² error systems: rows are affine in the coefficients of all window pairs
# ---------------------------------------------------------------------------------------------


def _pairs(W: int):
    return [(a, b) for a in range(W) for b in range(a + 1, W)]


def _series_order(W: int) -> int:
    return 2 * W + 5


_RATES = {
    "coning": (_ts.coning_rates, 0, 0),
    "sculling": (_ts.sculling_rates, 1, 2),
}


@functools.lru_cache(maxsize=64)
def _pair_series(kind: str, k: int, history: int):
    """(G, e0, powers): exact λ-series rows of the ε² error per window pair (Fractions).

    kind "coning": x of δφ₂ on classical coning; "sculling": z of δφ°₂ on classical sculling.
    Rows m = 0 … 2W + 5; residual of a structure = G·(pair coefficients) + e0.
    """
    order = _series_order(k + history)
    rates, part, axis = _RATES[kind]
    derivs = _ts.integer_derivatives(rates, order)
    G, e0 = _ts.exact_pair_series(k, history, *derivs, part, axis, order)
    return G, e0, np.arange(order + 1)


@functools.lru_cache(maxsize=64)
def _pair_band(kind: str, k: int, history: int, x_max: float, nodes: int):
    S = all_pairs(k, history)
    rates, part, axis = _RATES[kind]

    def vals(c):
        lam, wt, v = _ts.band(S.algorithm(c), rates, part, axis, x_max, nodes)
        return jnp.sqrt(wt) * v

    c0 = jnp.zeros(S.n_terms, jnp.result_type(float))
    return np.asarray(jax.jit(jax.jacfwd(vals))(c0)), np.asarray(jax.jit(vals)(c0))


def _basis_pairs(max_degree: int):
    """Basis terms ω⁽ⁱ⁾ × ω⁽ʲ⁾, 0 ≤ i < j ≤ max_degree, ordered by degree j then h power."""
    return [(i, j) for j in range(1, max_degree + 1) for i in range(j)]


@functools.lru_cache(maxsize=64)
def _pair_polynomial(k: int, history: int, max_degree: int):
    """Rows: exact coefficient of ω⁽ⁱ⁾×ω⁽ʲ⁾ in the bilinear error (h power i+j+2), per pair.

    Computed by the ε² series on the rate ω(t) = tⁱ/i! e_y + tʲ/j! e_z, whose bilinear error
    is exactly (coefficient) h^{i+j+2} e_y × e_z = (coefficient) h^{i+j+2} e_x.
    """
    basis = _basis_pairs(max_degree)
    G, e0 = [], []
    for i, j in basis:
        m = i + j + 2
        wd = [[0, 0, 0] for _ in range(m + 1)]
        wd[i][1] = 1
        wd[j][2] = 1
        ad = [[0, 0, 0] for _ in range(m + 1)]
        Gm, em = _ts.exact_pair_series(k, history, wd, ad, 0, 0, m)
        G.append(Gm[m])
        e0.append(em[m])
    return G, e0, basis


def _pair_columns(s: Structure) -> list[list[int]]:
    """M[pair][r]: weight of window pair in term r (pairs in :func:`all_pairs` order)."""
    iu = np.triu_indices(s.window, 1)
    return [[int(T[a, b]) for T in s.matrices] for a, b in zip(*iu, strict=True)]


def _to_structure(G, e0, s: Structure):
    """Exact rows for the structure's terms: A = G M, y = −e0 (lists of Fractions)."""
    M = _pair_columns(s)
    R = s.n_terms
    A = [
        [sum((g * M[p][r] for p, g in enumerate(row) if M[p][r]), Fraction(0)) for r in range(R)]
        for row in G
    ]
    y = [-e for e in e0]
    return A, y


@dataclasses.dataclass(frozen=True)
class _System:
    A: np.ndarray  # (J, R): residual r = A c − y
    y: np.ndarray
    labels: tuple  # per row
    powers: np.ndarray  # h (λ) power per row
    kind: str  # "zero" (ordered conditions) or "lsq"
    exact: tuple | None = None  # (A, y) as Fractions


def _exact_system(G, e0, s, labels, powers):
    EA, Ey = _to_structure(G, e0, s)
    keep = [j for j in range(len(Ey)) if Ey[j] != 0 or any(EA[j])]
    EA = [EA[j] for j in keep]
    Ey = [Ey[j] for j in keep]
    A = np.array([[float(v) for v in row] for row in EA], dtype=np.float64).reshape(
        len(keep), s.n_terms
    )
    y = np.array([float(v) for v in Ey], dtype=np.float64)
    return _System(A, y, tuple(labels[j] for j in keep), np.asarray(powers)[keep], "zero", (EA, Ey))


# ---------------------------------------------------------------------------------------------
# Objectives
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Objective:
    """An objective: ``name`` in {"coning", "sculling", "coning-band", "sculling-band",
    "polynomial"}; ``x_max`` and ``nodes`` for the band objectives (λ = Ωh ∈ [0, x_max]);
    ``max_degree`` for "polynomial" (highest rate degree examined)."""

    name: str
    x_max: float = 1.0
    nodes: int = 32
    max_degree: int | None = None

    def __post_init__(self):
        if self.name not in ("coning", "sculling", "coning-band", "sculling-band", "polynomial"):
            raise ValueError(
                f"unknown objective {self.name!r}; use 'polynomial', 'coning', 'coning-band', "
                "'sculling' or 'sculling-band'"
            )
        if not (np.isfinite(self.x_max) and self.x_max > 0):
            raise ValueError(f"x_max must be positive and finite, got {self.x_max!r}")

    @property
    def rational(self) -> bool:
        """Whether the optimum is expected rational (exact conditions, not a band mean)."""
        return not self.name.endswith("band")

    @property
    def series_kind(self) -> str:
        return "sculling" if self.name.startswith("sculling") else "coning"

    def system(self, s: Structure) -> _System:
        if self.name in ("coning", "sculling"):
            G, e0, powers = _pair_series(self.name, s.k, s.history)
            return _exact_system(G, e0, s, [f"λ^{m}" for m in powers], powers)
        if self.name == "polynomial":
            D = self.max_degree if self.max_degree is not None else max(3, min(s.window + 1, 7))
            G, e0, basis = _pair_polynomial(s.k, s.history, D)
            return _exact_system(
                G, e0, s, [f"ω^({i})×ω^({j})" for i, j in basis], [i + j + 2 for i, j in basis]
            )
        G, e0 = _pair_band(self.series_kind, s.k, s.history, float(self.x_max), int(self.nodes))
        M = np.asarray(_pair_columns(s), dtype=np.float64)
        return _System(G @ M, -e0, (), np.zeros(len(e0), int), "lsq", None)


def objective(name, **kwargs) -> Objective:
    """An :class:`Objective` from its name (or pass one through)."""
    if isinstance(name, Objective):
        if kwargs:
            return dataclasses.replace(name, **kwargs)
        return name
    return Objective(str(name), **kwargs)


def conditions(s: Structure, obj="coning", **kwargs):
    """The ordered conditions (labels, A, y) of an objective for a structure: residual A c − y."""
    sysm = objective(obj, **kwargs).system(s)
    return sysm.labels, sysm.A.copy(), sysm.y.copy()


def _normalised(A: np.ndarray, y: np.ndarray):
    sc = np.maximum(np.abs(A).max(axis=1) if A.shape[1] else 0.0, np.abs(y))
    sc = np.where(sc > 0, sc, 1.0)
    return A / sc[:, None], y / sc


def _rank(M: np.ndarray, rtol: float = 1e-10) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], 1e-300)))


def _select(A: np.ndarray, y: np.ndarray) -> list[int]:
    """Greedy selection of ordered conditions A c = y: keep each row consistent with those kept.

    A row is consistent when appending it to the kept rows does not raise the rank of the
    augmented matrix [A | y] above that of A (SVD rank, normalised rows).
    """
    An, yn = _normalised(A, y)
    kept: list[int] = []
    for j in range(len(y)):
        trial = kept + [j]
        M = An[trial]
        if _rank(np.column_stack([M, yn[trial]])) == _rank(M):
            kept.append(j)
    return kept


# ---------------------------------------------------------------------------------------------
# Optimisation
# ---------------------------------------------------------------------------------------------


def _make_loss(A, y, w):
    def loss(c):
        r = A @ c - y
        return jnp.sum(w * r * r)

    return loss


@functools.partial(jax.jit, static_argnames=("adam_steps", "lbfgs_steps", "opt1"))
def _minimize(A, y, w, c0, *, adam_steps, lbfgs_steps, opt1):
    loss = _make_loss(A, y, w)
    vg = jax.value_and_grad(loss)

    def adam_body(carry, _):
        c, s = carry
        val, g = vg(c)
        u, s = opt1.update(g, s, c)
        return (optax.apply_updates(c, u), s), val

    (c, _), h1 = jax.lax.scan(adam_body, (c0, opt1.init(c0)), None, length=adam_steps)

    opt2 = optax.lbfgs()
    vgs = optax.value_and_grad_from_state(loss)
    tiny = jnp.asarray(jnp.finfo(c0.dtype).tiny, c0.dtype)

    def lb_body(carry, _):
        c, s, done = carry
        val, g = vgs(c, state=s)
        u, s_new = opt2.update(g, s, c, value=val, grad=g, value_fn=loss)
        c_new = optax.apply_updates(c, u)
        ok = jnp.all(jnp.isfinite(c_new)) & ~done
        stop = done | (jnp.sqrt(jnp.sum(g * g)) <= 10 * tiny) | (val <= tiny)
        c = jnp.where(ok & ~stop, c_new, c)
        s = jax.tree_util.tree_map(lambda a, b: jnp.where(ok & ~stop, a, b), s_new, s)
        return (c, s, stop | ~ok), val

    if lbfgs_steps:
        (c, _, _), h2 = jax.lax.scan(
            lb_body, (c, opt2.init(c), jnp.array(False)), None, length=lbfgs_steps
        )
    else:
        h2 = jnp.zeros((0,), c0.dtype)
    return c, loss(c), jnp.concatenate([h1, h2])


_PAD_ROWS, _PAD_COLS = 64, 32


@functools.lru_cache(maxsize=16)
def _adam(learning_rate: float):
    """One optax.adam object per rate, so the jitted minimiser is compiled once per rate."""
    return optax.adam(learning_rate)


def _run(A, y, w, c0, adam_steps, lbfgs_steps, opt1):
    """:func:`_minimize` on a system zero-padded to a fixed shape (one compilation serves all)."""
    J, R = A.shape
    dt = c0.dtype
    Jp, Rp = max(_PAD_ROWS, J), max(_PAD_COLS, R)
    Ap = np.zeros((Jp, Rp))
    Ap[:J, :R] = A
    yp = np.zeros(Jp)
    yp[:J] = y
    wp = np.zeros(Jp)
    wp[:J] = w
    cp = jnp.zeros(Rp, dt).at[:R].set(c0)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes int counters with floats
        c, lossv, hist = _minimize_checked(
            jnp.asarray(Ap, dt),
            jnp.asarray(yp, dt),
            jnp.asarray(wp, dt),
            cp,
            adam_steps=adam_steps,
            lbfgs_steps=lbfgs_steps,
            opt1=opt1,
        )
    return c[:R], lossv, hist


def _minimize_checked(*args, **kwargs):
    return _minimize(*args, **kwargs)


def _check_divergence(history: np.ndarray):
    if not np.all(np.isfinite(history)):
        bad = int(np.argmin(np.isfinite(history)))
        raise DivergenceError(
            f"optimisation diverged: the loss became non-finite at iteration {bad} "
            "(lower the learning rate)"
        )
    start = max(history[0], np.finfo(float).tiny)
    if history.max() > 1e6 * start or history[-1] > 10 * start:
        raise DivergenceError(
            f"optimisation diverged: the loss grew from {history[0]:.3g} to "
            f"{history.max():.3g} (final {history[-1]:.3g}); lower the learning rate"
        )


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LeadingTerm:
    """Leading term of the residual error.

    For series objectives: δ ≈ value · ε² λ^power per step (ε² = α² for coning, A_θA_a for
    sculling). For "polynomial": the h^power bilinear error Σ value[(i, j)] ω⁽ⁱ⁾ × ω⁽ʲ⁾.
    ``exact`` is the same as Fractions where recovered, else None.
    """

    power: int | None
    value: object
    exact: object = None
    text: str = ""

    def __str__(self):
        return self.text


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Result of :func:`fit`.

    Attributes:
        structure, objective: what was fitted.
        coefficients: float coefficients found by optax (numpy, the requested dtype).
        exact: tuple of Fractions confirmed by re-evaluation, or None.
        algorithm: the :class:`Tuned` algorithm (exact coefficients where available).
        loss: normalised objective at ``coefficients``; history: loss per iteration.
        met: labels of the conditions met (zero-type objectives).
        order: for series objectives the λ power of the leading drift term per step (the
            error is O(λ^order)); for "polynomial" the h power of the leading bilinear error.
        degree: for "polynomial", the highest rate degree met exactly (bilinear part).
        leading: :class:`LeadingTerm` of the residual (for band objectives: of the coning or
            sculling series of the fitted algorithm).
        unique: whether the coefficients are determined by the conditions met.
        notes: human-readable remarks (rank deficiency, unmet targets).
    """

    structure: Structure
    objective: Objective
    coefficients: np.ndarray
    exact: tuple | None
    algorithm: Tuned
    loss: float
    history: np.ndarray
    met: tuple
    order: int | None
    degree: int | None
    leading: LeadingTerm
    unique: bool
    notes: tuple = ()

    def __str__(self):
        coefs = self.exact if self.exact is not None else [f"{c:.6g}" for c in self.coefficients]
        out = f"{self.structure.label} [{self.objective.name}]: {self.structure.describe(coefs)}"
        if self.degree is not None:
            out += f"; exact for rate polynomials of degree ≤ {self.degree}"
        out += f"; leading error {self.leading}"
        return out


def _rationalize(c: np.ndarray, loss64, float_loss: float, zero_tol: float):
    """Smallest-denominator fractions near c whose objective is zero to rounding or ≤ float's."""
    for D in (1, 2, 10, 100, 1000, 10**4, 10**5, 10**6):
        fr = tuple(Fraction(float(x)).limit_denominator(D) for x in c)
        cand = np.array([float(f) for f in fr])
        if np.max(np.abs(cand - c) / np.maximum(1.0, np.abs(c))) > 1e-3:
            continue
        val = loss64(cand)
        if val <= zero_tol or (val <= float_loss and float_loss <= zero_tol):
            return fr
    return None


def _leading(sysm, c, exact, obj, s, rows_exact):
    """Leading residual term from the ordered system at c (exact where possible)."""
    r = sysm.A @ c - sysm.y
    sc = np.maximum(np.abs(sysm.A).max(axis=1), np.abs(sysm.y))
    sc = np.where(sc > 0, sc, 1.0)
    nz = np.nonzero(np.abs(r) > 1e-9 * sc)[0]
    if not len(nz):
        return LeadingTerm(None, 0.0, None, "zero through the examined orders")
    p = int(sysm.powers[nz[0]])
    idx = [j for j in nz if sysm.powers[j] == p]
    exact_vals = None
    if exact is not None and rows_exact is not None:
        EA, Ey = rows_exact
        exact_vals = [
            sum((a * x for a, x in zip(EA[j], exact, strict=True)), Fraction(0)) - Ey[j]
            for j in idx
        ]
    if obj.name == "polynomial":
        vals = {sysm.labels[j]: float(r[j]) for j in idx}
        ex = (
            None
            if exact_vals is None
            else dict(zip([sysm.labels[j] for j in idx], exact_vals, strict=True))
        )
        shown = ex if ex is not None else {k_: f"{v:.6g}" for k_, v in vals.items()}
        text = f"h^{p}: " + " + ".join(f"({v})·{k_}" for k_, v in shown.items())
        return LeadingTerm(p, vals, ex, text)
    val = float(r[idx[0]])
    ex = None if exact_vals is None else exact_vals[0]
    amp = "α²" if obj.series_kind == "coning" else "A_θA_a/Ω"
    shown = ex if ex is not None else f"{val:.6g}"
    comp = "δφ_x" if obj.series_kind == "coning" else "δφ°_z"
    return LeadingTerm(p, val, ex, f"{comp} ≈ ({shown})·{amp}·(Ωh)^{p} per step")


def fit(
    s: Structure,
    obj="coning",
    *,
    order: int | None = None,
    degree: int | None = None,
    init=None,
    dtype=None,
    learning_rate: float = 0.05,
    adam_steps: int = 300,
    lbfgs_steps: int = 200,
    optimizer: optax.GradientTransformation | None = None,
    **objective_kwargs,
) -> FitResult:
    """Fit the coefficients of structure ``s`` under objective ``obj`` with optax.

    Args:
        s: a :class:`Structure`.
        obj: objective name or :class:`Objective` (extra keywords such as ``x_max`` build it).
        order: for "coning"/"sculling", require the per-step drift to be O(λ^order); raises
            :class:`ObjectiveNotMet` (with the best fit attached) when the structure can't.
        degree: for "polynomial", require exactness for rate polynomials of this degree.
        init: starting coefficients (default zeros).
        dtype: float dtype of the optimisation (default: JAX's default float).
        learning_rate, adam_steps: the Adam phase (``optimizer`` replaces Adam).
        lbfgs_steps: L-BFGS iterations after it (stops early at convergence).

    Raises:
        DivergenceError: the loss became non-finite or grew.
        ObjectiveNotMet: a requested order/degree is out of reach.
    """
    if not isinstance(s, Structure):
        raise TypeError(f"fit expects a Structure, got {type(s).__name__}")
    obj = objective(obj, **objective_kwargs)
    sysm = obj.system(s)
    R = s.n_terms
    notes = []
    if sysm.kind == "zero":
        kept = _select(sysm.A, sysm.y)
        n_met = len(kept)
        if n_met == 0:
            notes.append("not even the first condition can be met")
        A, y = sysm.A[kept], sysm.y[kept]
        rank = _rank(_normalised(A, y)[0]) if n_met else 0
        unique = rank == R
        if not unique:
            notes.append(
                f"{R} coefficients but only {rank} independent conditions can be met: the "
                "minimum-norm solution is returned"
            )
        skipped = [sysm.labels[j] for j in range(len(sysm.y)) if j not in kept]
        if skipped:
            notes.append(
                f"cannot be met together with the earlier conditions: {', '.join(skipped[:4])}"
                + (" …" if len(skipped) > 4 else "")
            )
        sc = np.maximum(np.abs(A).max(axis=1), np.abs(y)) if n_met else np.ones(0)
        w = 1.0 / np.where(sc > 0, sc, 1.0) ** 2 / max(n_met, 1)
    else:
        n_met, unique, rank = 0, True, R
        A, y = sysm.A, sysm.y
        base = float(np.sum(y * y))
        w = np.full(len(y), 1.0 / (base if base > 0 else 1.0))
    dt = jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)
    c0 = jnp.zeros(R, dt) if init is None else jnp.asarray(init, dt).reshape(R)
    lbfgs = lbfgs_steps
    if not unique and init is None and sysm.kind == "zero":
        adam_steps, lbfgs = 0, max(lbfgs_steps, 50)  # L-BFGS from 0 stays in the row space
    opt1 = optimizer if optimizer is not None else _adam(float(learning_rate))
    if n_met == 0 and sysm.kind == "zero":
        c, lossv, hist = c0, jnp.zeros((), dt), np.zeros(1)
    else:
        c, lossv, hist = _run(A, y, w, c0, int(adam_steps), int(lbfgs), opt1)
        hist = np.asarray(hist, dtype=np.float64)
        _check_divergence(hist)
    c = np.asarray(c)
    if not np.all(np.isfinite(c)):
        raise DivergenceError("optimisation diverged: non-finite coefficients")

    def loss64(v):
        r = A @ np.asarray(v, np.float64) - y
        return float(np.sum(w * r * r))

    exact = None
    rows_exact = sysm.exact
    if obj.rational and sysm.kind == "zero" and n_met:
        zero_tol = 1e-24 if np.finfo(np.float64).eps < 1e-15 else 1e-12
        exact = _rationalize(c.astype(np.float64), loss64, loss64(c), zero_tol)
        if exact is not None and rows_exact is not None:
            EA, Ey = rows_exact
            for j in kept:
                lhs = sum((a * x for a, x in zip(EA[j], exact, strict=True)), Fraction(0))
                if lhs != Ey[j]:
                    notes.append("exact rows do not confirm the fractions; dropped")
                    exact = None
                    break
    c_alg = np.array([float(f) for f in exact]) if exact is not None else c.astype(np.float64)

    # leading residual term and degree
    if sysm.kind == "zero":
        lead_sys, lead_rows = sysm, rows_exact
    else:
        lead_sys = objective(obj.series_kind).system(s)
        lead_rows = lead_sys.exact
    leading = _leading(
        lead_sys,
        c_alg,
        exact,
        obj if sysm.kind == "zero" else objective(obj.series_kind),
        s,
        lead_rows,
    )
    deg = None
    if obj.name == "polynomial":
        D = max(j for _, j in [_parse_basis(lab) for lab in sysm.labels])
        met_pairs = [_parse_basis(sysm.labels[j]) for j in kept]
        deg = 0
        for d in range(1, D + 1):
            need = [(i, d) for i in range(d)]
            if all(p in met_pairs for p in need):
                deg = d
            else:
                break
        if deg == D:
            notes.append(f"exact for every examined degree (≤ {D}); raise max_degree to probe")
    ord_ = leading.power

    result = FitResult(
        structure=s,
        objective=obj,
        coefficients=c,
        exact=exact,
        algorithm=s.algorithm(jnp.asarray(c_alg, dt), label=f"{s.label} [{obj.name}]"),
        loss=float(lossv),
        history=np.asarray(hist),
        met=tuple(sysm.labels[j] for j in kept) if sysm.kind == "zero" else (),
        order=ord_,
        degree=deg,
        leading=leading,
        unique=bool(unique),
        notes=tuple(notes),
    )
    if order is not None:
        if obj.name not in ("coning", "sculling"):
            raise ValueError("order= applies to the 'coning' and 'sculling' objectives")
        if ord_ is not None and ord_ < order:
            raise ObjectiveNotMet(
                f"{s.label} cannot make the {obj.name} error O((Ωh)^{order}): the best "
                f"achievable is O((Ωh)^{ord_}) ({'; '.join(notes)})",
                result,
            )
    if degree is not None:
        if obj.name != "polynomial":
            raise ValueError("degree= applies to the 'polynomial' objective")
        if deg < degree:
            raise ObjectiveNotMet(
                f"{s.label} cannot be exact (bilinear part) for rate polynomials of degree "
                f"{degree}: the best achievable degree is {deg} ({'; '.join(notes)})",
                result,
            )
    return result


def _parse_basis(label: str):
    a, b = label.split("×")
    return int(a[a.index("(") + 1 : a.index(")")]), int(b[b.index("(") + 1 : b.index(")")])


# ---------------------------------------------------------------------------------------------
# Index choice: sparse relaxation over all window pairs, pruned and refitted
# ---------------------------------------------------------------------------------------------


def _quality(s: Structure, obj: Objective):
    """(degree, order, −|leading|) of the best coefficients of s, by linear algebra (fast)."""
    sysm = obj.system(s)
    kept = _select(sysm.A, sysm.y)
    if not kept:
        return (0, 0, -np.inf), None
    An, yn = _normalised(sysm.A[kept], sysm.y[kept])
    c, *_ = np.linalg.lstsq(An, yn, rcond=None)
    r = sysm.A @ c - sysm.y
    sc = np.maximum(np.abs(sysm.A).max(axis=1), np.abs(sysm.y))
    nz = np.nonzero(np.abs(r) > 1e-9 * np.where(sc > 0, sc, 1.0))[0]
    order = int(sysm.powers[nz[0]]) if len(nz) else 10**6
    lead = float(np.linalg.norm(r[[j for j in nz if sysm.powers[j] == order]])) if len(nz) else 0
    deg = 0
    if obj.name == "polynomial":
        met = {_parse_basis(sysm.labels[j]) for j in kept}
        D = max(b for _, b in (_parse_basis(lab) for lab in sysm.labels))
        for d in range(1, D + 1):
            if all((i, d) in met for i in range(d)):
                deg = d
            else:
                break
    return (deg, order, -lead), c


def _better(q1, q2, rtol=1e-6) -> bool:
    """Whether quality q1 beats q2 (higher degree, then higher order, then smaller leading)."""
    if q2 is None:
        return True
    if q1[:2] != q2[:2]:
        return q1[:2] > q2[:2]
    return -q1[2] < -q2[2] * (1 - rtol)


def _sub_structure(k, history, pairs, label):
    W = k + history
    return structure(k, [_pair(W, a, b) for a, b in pairs], history, label=label)


@functools.partial(jax.jit, static_argnames=("steps",))
def _lasso(A, y, w, gamma, c0, *, steps):
    delta = 1e-8

    def loss(c):
        r = A @ c - y
        return jnp.sum(w * r * r) + gamma * jnp.sum(jnp.sqrt(c * c + delta**2) - delta)

    opt = optax.lbfgs()
    vgs = optax.value_and_grad_from_state(loss)

    def body(carry, _):
        c, s = carry
        val, g = vgs(c, state=s)
        u, s_new = opt.update(g, s, c, value=val, grad=g, value_fn=loss)
        c_new = optax.apply_updates(c, u)
        ok = jnp.all(jnp.isfinite(c_new))
        c = jnp.where(ok, c_new, c)
        s = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), s_new, s)
        return (c, s), val

    (c, _), hist = jax.lax.scan(body, (c0, opt.init(c0)), None, length=steps)
    return c, hist


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Result of :func:`search`.

    Attributes:
        best: {number of terms m: FitResult of the best m-pair structure found}.
        quality: {m: (degree, order, −|leading|)} of those.
        path: [(m, γ, relaxed coefficients over all pairs)] of the sparsity sweeps.
        pairs: the candidate window pairs (a, b), in coefficient order.
    """

    best: dict
    quality: dict
    path: list
    pairs: list


def search(
    k: int,
    history: int = 0,
    obj="coning",
    *,
    max_terms: int | None = None,
    penalties=None,
    steps: int = 300,
    **objective_kwargs,
) -> SearchResult:
    """Choose which cross products to use: L1-relaxed fit over all window pairs, prune, refit.

    For m terms and each penalty γ (a decreasing sweep, warm-started) the relaxed problem
    min Σ_j w_j r_j(c)² + γ Σ_p |c_p| over the coefficients of every pair p_a × p_b of the
    window is solved by L-BFGS (smoothed |·|, normalised rows; w = 1 on the first m, m + 1 or m + 2
    ordered conditions, 10⁻³ on the next); the m largest |c_p| give a candidate structure, refitted
    without penalty, then improved by exchanging one or two pairs while that helps. Candidates
    are ranked by highest polynomial degree, then highest error order, then smallest leading
    term; the best per m is fitted with :func:`fit` and returned.
    """
    obj = objective(obj, **objective_kwargs)
    if not obj.rational:
        raise ValueError("search needs an ordered-condition objective (not a band mean)")
    cand = all_pairs(k, history)
    pairs = _pairs(cand.window)
    max_terms = max_terms or min(len(pairs), 4)
    sysm = obj.system(cand)
    An, yn = _normalised(sysm.A, sysm.y)
    J, P = An.shape
    w = 4.0 ** (-np.arange(J))
    gammas = np.geomspace(1e-2, 1e-8, 7) if penalties is None else np.asarray(penalties, float)
    dt = jnp.result_type(float)
    best, quality, path, seen = {}, {}, [], set()

    def consider(m, sup):
        sup = tuple(sorted(sup))
        if sup in seen:
            return
        seen.add(sup)
        s = _sub_structure(k, history, [pairs[p] for p in sup], "candidate")
        q, _ = _quality(s, obj)
        if _better(q, quality.get(m)):
            quality[m] = q
            best[m] = sup

    for m in range(1, max_terms + 1):
        # the first m conditions (an m-term structure can meet at most m), the next one lightly
        for extra, g in itertools.product((0, 1, 2), gammas):
            if g == gammas[0]:
                w = np.zeros(J)
                w[: m + extra] = 1.0
                w[m + extra : m + extra + 1] = 1e-3
                c = jnp.zeros(P, dt)
            with jax.numpy_dtype_promotion("standard"):
                c, _ = _lasso(
                    jnp.asarray(An, dt),
                    jnp.asarray(yn, dt),
                    jnp.asarray(w, dt),
                    jnp.asarray(g, dt),
                    c,
                    steps=int(steps),
                )
            cn = np.asarray(c)
            path.append((m, float(g), cn))
            order = np.argsort(-np.abs(cn), kind="stable")
            consider(m, [int(p) for p in order[:m]])
        # refine the pruned support by exchanging one pair, then two pairs at once (a two-pair
        # exchange escapes supports where every single swap loses a condition the pair needs)
        improved = True
        while improved and m in best:
            improved = False
            cur = best[m]
            for width in (1, 2):
                for outs in itertools.combinations(cur, min(width, m)):
                    rest = [p for p in cur if p not in outs]
                    others = [p for p in range(P) if p not in cur]
                    for ins in itertools.combinations(others, len(outs)):
                        consider(m, rest + list(ins))
                        if best[m] != cur:
                            improved = True
                            break
                    if improved:
                        break
                if improved:
                    break
    results = {}
    for m, sup in sorted(best.items()):
        sel = [pairs[p] for p in sup]
        s = _sub_structure(
            k, history, sel, f"search(k={k}, history={history}, {obj.name}, {m} terms)"
        )
        results[m] = fit(s, obj)
    return SearchResult(results, quality, path, pairs)


def exhaustive(k: int, history: int = 0, obj="coning", *, max_terms: int | None = None, **kw):
    """Best structure per number of terms by enumerating every subset of window pairs.

    Returns {m: (quality, pairs)} with the same quality order as :func:`search`.
    """
    obj = objective(obj, **kw)
    pairs = _pairs(k + history)
    max_terms = max_terms or min(len(pairs), 4)
    out = {}
    for m in range(1, max_terms + 1):
        for sub in itertools.combinations(range(len(pairs)), m):
            s = _sub_structure(k, history, [pairs[p] for p in sub], "candidate")
            q, _ = _quality(s, obj)
            if m not in out or _better(q, out[m][0]):
                out[m] = (q, [pairs[p] for p in sub])
    return out


# ---------------------------------------------------------------------------------------------
# The Lebedev table: ξ of every structure recovered by gradient descent from a wrong start
# ---------------------------------------------------------------------------------------------


def lebedev_table_structures(k_max: int = 4):
    """Every (k, I, i, J, j), k ≤ k_max, indices in [−k, k], I ≠ i, J ≠ j, μ₁ ≠ 0."""
    out = []
    for k in range(1, k_max + 1):
        rng = range(-k, k + 1)
        for I, i, J, j in itertools.product(rng, rng, rng, rng):
            if I != i and J != j and mu(1, I, i, J, j) != 0:
                out.append((k, I, i, J, j))
    return out


def recover_lebedev_xi(k_max: int = 4, *, init: float = 0.0, steps: int = 60, dtype=None):
    """ξ of (2.4) for every structure of the Taylor table, by vectorised gradient descent.

    Each one-term structure p_{I,i} × p_{J,j} (window history = k) is fitted under the
    "polynomial" objective of degree 1 (zero the h³ bilinear error ω × ω̇), all at once with a
    vmapped optax Adam + L-BFGS run started from ξ = ``init``; the fractions are recovered and
    confirmed exactly against the exact rows.

    Returns (structures, xi_float (N,), xi_exact list of Fraction or None, loss histories).
    """
    structs = lebedev_table_structures(k_max)
    a_rows, y_rows, exact_rows = [], [], []
    for k in range(1, k_max + 1):
        G, e0, basis = _pair_polynomial(k, k, 1)
        pairs = _pairs(2 * k)
        row, y = G[0], -e0[0]
        for kk, I, i, J, j in structs:
            if kk != k:
                continue
            T = lebedev_matrix(k, I, i, J, j, k)
            a = sum(
                (row[p] * int(T[pa, pb]) for p, (pa, pb) in enumerate(pairs) if T[pa, pb]),
                Fraction(0),
            )
            exact_rows.append((a, y))
            a_rows.append(float(a))
            y_rows.append(float(y))
    dt = jnp.dtype(dtype) if dtype is not None else jnp.result_type(float)
    A = jnp.asarray(a_rows, dt)[:, None, None]
    Y = jnp.asarray(y_rows, dt)[:, None]
    Wt = 1.0 / jnp.maximum(jnp.abs(A[:, :, 0]), jnp.abs(Y)) ** 2
    C0 = jnp.full((len(structs), 1), init, dt)
    run = jax.vmap(
        lambda A_, y_, w_, c_: _minimize(
            A_, y_, w_, c_, adam_steps=steps, lbfgs_steps=steps, opt1=_adam(0.1)
        )
    )
    with jax.numpy_dtype_promotion("standard"):  # optax mixes int counters with floats
        xi, _, hist = run(A, Y, Wt, C0)
    hist = np.asarray(hist, np.float64)
    for h in hist:
        _check_divergence(h)
    xi = np.asarray(xi)[:, 0]
    exact = []
    for x, (a, y) in zip(xi, exact_rows, strict=True):
        f = None
        for D in (10, 100, 1000, 10**4):
            cand = Fraction(float(x)).limit_denominator(D)
            if a * cand == y:
                f = cand
                break
        exact.append(f)
    return structs, xi, exact, hist


# ---------------------------------------------------------------------------------------------
# Measurements on the closed-form motions (used by the experiments, notebooks and tests)
# ---------------------------------------------------------------------------------------------


def coning_drift(algorithm, lam, half_angle: float = 1e-2):
    """Measured cone-axis error per step, δφ_x/α², of ``algorithm`` on classical coning.

    Full nonlinear computation: increments of :func:`dqnav.motions.coning` (Ω = 1, h = λ) by
    quadrature, the algorithm's φ of the first step, and the exact φ = log(Λ(0)⁻¹ ∘ Λ(kλ)).
    Vectorised over an array of λ.
    """
    from ._increments import increments
    from ._quaternion import log_rotation, qconj, qmul
    from .motions import coning

    m = coning(half_angle, 1.0)
    k, hist = algorithm.k, algorithm.history

    def one(l_):
        p, _ = increments(m.omega, m.accel, -hist * l_, l_, hist + k)
        phi = algorithm.rotation_vector(p)
        exact = log_rotation(qmul(qconj(m.attitude(0.0)), m.attitude(k * l_)))
        return (phi - exact)[0] / half_angle**2

    return jax.vmap(one)(jnp.asarray(lam, jnp.result_type(float)))


def sculling_velocity_error(algorithm, h, *, periods: float = 1.0, angle=0.05, accel=1.0):
    """|W_I error| after ``periods`` periods of classical sculling (Ω = 2π) integrated with the
    transferred algorithm (2.3) and the update (2.8)–(2.9), for sub-interval h (static)."""
    from ._increments import increments
    from ._integrate import integrate
    from .motions import sculling

    m = sculling(angle, accel, 2 * np.pi)
    k, hist = algorithm.k, algorithm.history
    N = int(round(periods / (k * h)))
    p, b = increments(m.omega, m.accel, -hist * h, h, hist + N * k)
    traj = integrate(algorithm, p, b, m.theta(0.0))
    v = traj.velocity_I[-1]
    return float(jnp.linalg.norm(v - m.velocity_I(N * k * h)))


def sculling_step_error(algorithm, lam, *, angle: float = 1e-3, accel: float = 1.0):
    """Measured δφ°_z/(A_θ A_a) of the first step on classical sculling (Ω = 1, h = λ).

    Full nonlinear computation: increments of :func:`dqnav.motions.sculling` (phase 0), the
    transferred algorithm (2.3), and the exact (φ, φ°) = log_dual(θ(0)⁻¹ ∘ θ(kλ)). Vectorised
    over an array of λ.
    """
    from ._dual_quaternion import log_dual
    from ._increments import increments
    from .motions import sculling

    m = sculling(angle, accel, 1.0)
    k, hist = algorithm.k, algorithm.history

    def one(l_):
        p, b = increments(m.omega, m.accel, -hist * l_, l_, hist + k)
        _, phi0 = algorithm.dual_rotation_vector(p, b)
        _, ex0 = log_dual(m.theta(0.0).conjugate() @ m.theta(k * l_))
        return (phi0 - ex0)[2] / (angle * accel)

    return jax.vmap(one)(jnp.asarray(lam, jnp.result_type(float)))


def series_value(result: FitResult, lam, kind: str | None = None):
    """The predicted ε² error per step Σ_m e_m λ^m of a fitted algorithm (coning/sculling)."""
    kind = kind or objective(result.objective.name).series_kind
    sysm = objective(kind).system(result.structure)
    c = np.asarray(result.algorithm.coefficients, np.float64)
    r = sysm.A @ c - sysm.y
    lam = np.asarray(lam, np.float64)
    return sum(rj * lam**p for rj, p in zip(r, sysm.powers, strict=True))


def coning_leading(result: FitResult, kind: str = "coning") -> LeadingTerm:
    """Leading term in Ωh of the classical coning (or sculling) drift of a fitted algorithm."""
    obj = objective(kind)
    sysm = obj.system(result.structure)
    c = np.asarray(result.algorithm.coefficients, np.float64)
    return _leading(sysm, c, result.exact, obj, result.structure, sysm.exact)
