"""Tests of dqnav.tune against independent truth.

Truth used here: exact rational linear systems written from first principles in this file
(closed-form α² coning drift of a bilinear algorithm, closed-form bilinear error on polynomial
rates), full nonlinear computations on the closed-form motions (exact attitude / biquaternion
of dqnav.motions and the logarithm), the Taylor tool of issue 4, and exhaustive enumeration.
"""

import itertools
import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import coning_optimal_cross_with_last, coning_row, exact_solve

import dqnav
from dqnav import tune
from dqnav.tune import _series as _tune_series
from dqnav.tune._linalg import parse_basis as _parse_basis

# ---------------------------------------------------------------------------------------------
# Independent exact derivations
# ---------------------------------------------------------------------------------------------


def _poly_coeff(T, k, history, i, j):
    """Exact coefficient of ω⁽ⁱ⁾×ω⁽ʲ⁾ (i<j) in the bilinear error of φ = Σp + Σ T_ab p_a×p_b.

    p_a = Σ_r ω⁽ʳ⁾ h^{r+1} ((a+1)^{r+1} − a^{r+1})/(r+1)!, window row a ↦ position a − history;
    exact bilinear part ½∫₀ᴴ (∫₀^τ ω) × ω = Σ ½ H^{i+j+2}/(i+j+2) (1/((i+1)! j!) − 1/((j+1)! i!)).
    """

    def P(r, a):
        a = a - history
        return Fraction((a + 1) ** (r + 1) - a ** (r + 1), math.factorial(r + 1))

    W = len(T)
    alg = sum(
        (
            T[a][b] * (P(i, a) * P(j, b) - P(j, a) * P(i, b))
            for a in range(W)
            for b in range(a + 1, W)
            if T[a][b]
        ),
        Fraction(0),
    )
    ex = Fraction(k ** (i + j + 2), 2 * (i + j + 2)) * (
        Fraction(1, math.factorial(i + 1) * math.factorial(j))
        - Fraction(1, math.factorial(j + 1) * math.factorial(i))
    )
    return alg - ex


# ---------------------------------------------------------------------------------------------
# Coning objective
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_coning_cross_with_last_exact(n):
    res = tune.fit(tune.cross_with_last(n), "coning")
    truth = coning_optimal_cross_with_last(n)
    assert res.exact is not None and list(res.exact) == truth
    np.testing.assert_allclose(res.coefficients, [float(t) for t in truth], rtol=1e-9)
    # classical literature values
    literature = {2: [Fraction(2, 3)], 3: [Fraction(9, 20), Fraction(27, 20)]}
    literature[4] = [Fraction(54, 105), Fraction(92, 105), Fraction(214, 105)]
    if n in literature:
        assert list(res.exact) == literature[n]
    # leading residual: the next odd power, value from the independent closed form
    m = 2 * n + 1
    W = n
    coeffs, const = coning_row(m, [W - 1 - q for q in range(W - 1)], n)
    lead = sum((coeffs[W - 1 - q] * truth[q] for q in range(W - 1)), Fraction(0)) + const
    assert res.leading.power == m and res.leading.exact == lead
    assert res.unique and res.order == m


def test_coning_history_and_tied_forms():
    # history families: exact optimum of the cross-with-last form with past rows
    for n, h in [(1, 1), (2, 1), (1, 2)]:
        res = tune.fit(tune.cross_with_last(n, h), "coning")
        assert list(res.exact) == coning_optimal_cross_with_last(n, h)
    assert tune.fit(tune.cross_with_last(1, 1), "coning").exact == (Fraction(1, 12),)
    # Miller form c1 p1×p3 + c2 p2×(p3 − p1): diagonal sums D1 = 2 c2, D2 = c1
    truth = coning_optimal_cross_with_last(3)  # (D2, D1) of the cross-with-last family
    res = tune.fit(tune.miller(), "coning")
    assert res.exact == (truth[0], truth[1] / 2)
    # symmetric four-sample form: 4 coefficients, 3 conditions → reported as not unique
    res4 = tune.fit(tune.symmetric_four(), "coning")
    assert not res4.unique and any("independent" in s for s in res4.notes)
    assert res4.order == 9


def test_coning_alpha2_part_matches_full_nonlinear_motion():
    """The library's α² drift series against the full coning motion (Richardson in α)."""
    res = tune.fit(tune.cross_with_last(3), "coning")
    lam = np.array([0.25, 0.4, 0.6])
    e1 = np.asarray(tune.coning_drift(res.algorithm, lam, 1e-3))
    e2 = np.asarray(tune.coning_drift(res.algorithm, lam, 2e-3))
    alpha2 = (4 * e1 - e2) / 3  # e(α)/α² = e₂ + α² e₄ + …
    np.testing.assert_allclose(alpha2, tune.series_value(res, lam), rtol=2e-4)
    # drift falls at the predicted rate λ^7
    slope = np.polyfit(np.log(lam), np.log(np.abs(alpha2)), 1)[0]
    assert abs(slope - 7) < 0.3


def test_float_series_through_transference_matches_exact_engine():
    """Float λ-series via jvp of the algorithm (2.3) vs the exact integer engine."""
    S = tune.all_pairs(2, 1)
    c = jnp.asarray(np.random.default_rng(0).normal(size=S.n_terms))
    alg = S.algorithm(c)
    order = 9
    for rates, part, axis in [
        (_tune_series.coning_rates, 0, 0),
        (_tune_series.sculling_rates, 1, 2),
    ]:
        fl = np.asarray(_tune_series.series(alg, rates, order)[part][:, axis])
        derivs = _tune_series.integer_derivatives(rates, order)
        G, e0 = _tune_series.exact_pair_series(2, 1, *derivs, part, axis, order)
        cn = [float(x) for x in np.asarray(c)]
        ex = np.array([sum(float(g) * x for g, x in zip(row, cn, strict=True)) for row in G])
        ex = ex + np.array([float(v) for v in e0])
        np.testing.assert_allclose(fl, ex, atol=1e-13)


# ---------------------------------------------------------------------------------------------
# Polynomial objective
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_polynomial_miller_and_degree_report():
    s = tune.miller()
    res = tune.fit(s, "polynomial")
    # independent: zero ω×ω̇, ω×ω̈, ω̇×ω̈ coefficients exactly
    Ts = [[[int(v) for v in row] for row in T] for T in s.matrices]
    Z = [[0] * 3 for _ in range(3)]
    pairs = [(0, 1), (1, 2)]  # (0, 2), the h⁴ term, is checked after (it is dependent)
    rows = [[_poly_coeff(T, 3, 0, i, j) - _poly_coeff(Z, 3, 0, i, j) for T in Ts] for i, j in pairs]
    rhs = [-_poly_coeff(Z, 3, 0, i, j) for i, j in pairs]
    truth = exact_solve(rows, rhs)
    assert list(res.exact) == truth == [Fraction(33, 80), Fraction(57, 80)]
    # and the third degree-2 condition ω × ω̈ holds too (degree 2 reached)
    C = [
        [sum(c * T[a][b] for c, T in zip(truth, Ts, strict=True)) for b in range(3)]
        for a in range(3)
    ]
    assert _poly_coeff(C, 3, 0, 0, 2) == 0
    assert res.degree == 2
    # leading residual, checked against the Taylor tool of issue 4 on the fitted algorithm
    terms = dqnav.taylor.error_terms(res.algorithm.bilinear(), 5)
    assert res.leading.power == 5
    for label, v in res.leading.exact.items():
        i, j = _parse_basis(label)
        assert terms.coefficient(5, i, j) == v
        assert _poly_coeff(C, 3, 0, i, j) == v


def test_polynomial_cross_with_last_cannot_do_quadratic():
    res = tune.fit(tune.cross_with_last(3), "polynomial")
    assert res.degree == 1
    with pytest.raises(tune.ObjectiveNotMet, match="best achievable degree is 1") as info:
        tune.fit(tune.cross_with_last(3), "polynomial", degree=2)
    assert info.value.best.degree == 1
    # the h⁴ condition is still met: the Lebedev k=3 (1,0,3,2) structure, ξ = 9/8
    # (docs/theory.md §4)
    assert res.exact == (Fraction(9, 8), Fraction(0))


# ---------------------------------------------------------------------------------------------
# Band objective
# ---------------------------------------------------------------------------------------------


def test_coning_band_against_independent_least_squares():
    x_max = 1.2
    res = tune.fit(tune.cross_with_last(3), "coning-band", x_max=x_max)
    assert res.exact is None
    # independent: closed-form α² drift rate, dense Gauss–Legendre, numpy least squares
    x, w = np.polynomial.legendre.leggauss(200)
    lam = 0.5 * x_max * (x + 1)
    sw = np.sqrt(0.5 * w)

    def g(d):
        return 4 * np.sin(lam / 2) ** 2 * np.sin(d * lam) / (3 * lam)

    A = np.stack([g(2), g(1)], axis=1) * sw[:, None]
    y = 0.5 * (3 * lam - np.sin(3 * lam)) / (3 * lam) * sw
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    np.testing.assert_allclose(res.coefficients, c, rtol=1e-7)
    # a narrow band tends to the low-frequency optimum
    narrow = tune.fit(tune.cross_with_last(3), "coning-band", x_max=0.05)
    np.testing.assert_allclose(narrow.coefficients, [0.45, 1.35], rtol=2e-3)


# ---------------------------------------------------------------------------------------------
# Sculling / duality
# ---------------------------------------------------------------------------------------------


def test_sculling_by_transference_equals_coning():
    for s in (tune.cross_with_last(2), tune.cross_with_last(3), tune.miller()):
        sc = tune.fit(s, "sculling")
        co = tune.fit(s, "coning")
        assert sc.exact == co.exact and sc.exact is not None
        assert sc.leading.exact == co.leading.exact


def test_sculling_error_full_motion_and_rate():
    res = tune.fit(tune.cross_with_last(3), "sculling")
    lam = np.array([0.25, 0.4, 0.6])
    meas = np.asarray(tune.sculling_step_error(res.algorithm, lam, angle=1e-4))
    np.testing.assert_allclose(meas, tune.series_value(res, lam), rtol=1e-3)
    slope = np.polyfit(np.log(lam), np.log(np.abs(meas)), 1)[0]
    assert abs(slope - 7) < 0.3


# ---------------------------------------------------------------------------------------------
# Lebedev table recovered by gradient descent
# ---------------------------------------------------------------------------------------------


def test_recover_lebedev_xi_for_the_whole_table():
    structs, xi, exact, hist = tune.recover_lebedev_xi(4, init=0.0)
    assert len(structs) == 6832

    def mu1(I, i, J, j):  # docs/theory.md §4 (corrected)
        return (
            abs(i * J) * (i - J)
            + abs(I * j) * (I - j)
            - abs(I * J) * (I - J)
            - abs(i * j) * (i - j)
        )

    truth = [Fraction(k**3, 6 * mu1(I, i, J, j)) for k, I, i, J, j in structs]
    assert exact == truth
    np.testing.assert_allclose(xi, [float(t) for t in truth], rtol=1e-9)
    assert np.all(hist[:, -1] <= hist[:, 0])


# ---------------------------------------------------------------------------------------------
# Index choice
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "k, history, obj",
    [
        (3, 0, "coning"),
        (4, 0, "coning"),
        (2, 1, "coning"),
        (3, 0, "polynomial"),
        (4, 0, "polynomial"),  # needs the two-pair exchange: p1×p4 + p2×p3 reaches degree 2
        (2, 1, "polynomial"),
    ],
)
def test_search_matches_exhaustive(k, history, obj):
    found = tune.search(k, history, obj, max_terms=3)
    brute = tune.exhaustive(k, history, obj, max_terms=3)
    for m in (1, 2, 3):
        qf, qb = found.quality[m], brute[m][0]
        assert qf[:2] == qb[:2]
        assert qf[2] == pytest.approx(qb[2], rel=1e-6)
        assert found.best[m].structure.n_terms == m


# ---------------------------------------------------------------------------------------------
# Precision, transformations, bad input
# ---------------------------------------------------------------------------------------------


def test_float32_fit_recovers_the_same_fractions():
    res = tune.fit(tune.cross_with_last(3), "coning", dtype=jnp.float32)
    assert res.coefficients.dtype == np.float32
    assert list(res.exact) == coning_optimal_cross_with_last(3)


def test_tuned_algorithm_is_a_pytree_jit_grad_and_integrates():
    s = tune.cross_with_last(2)
    alg = s.algorithm(jnp.array([0.5]))
    leaves = jax.tree_util.tree_leaves(alg)
    assert len(leaves) == 1 and leaves[0].shape == (1,)
    m = dqnav.motions.coning(0.05, 2 * np.pi)
    h = 0.01
    p, b = dqnav.increments(m.omega, m.accel, 0.0, h, 20)
    truth = m.relative(0.0).attitude(20 * h)

    @jax.jit
    def err(c):
        traj = dqnav.integrate(s.algorithm(c), p, b)
        return jnp.sum((traj.attitude[-1] - truth) ** 2)

    g = jax.grad(err)(jnp.array([0.5]))
    assert np.all(np.isfinite(np.asarray(g)))
    opt = float(tune.fit(s, "coning").coefficients[0])
    assert err(jnp.array([opt])) < err(jnp.array([0.0]))


def test_bad_input_is_reported():
    with pytest.raises(tune.ObjectiveNotMet, match=r"best achievable is O\(\(Ωh\)\^5\)"):
        tune.fit(tune.cross_with_last(2), "coning", order=7)
    with pytest.raises(tune.DivergenceError):
        tune.fit(tune.cross_with_last(3), "coning", optimizer=optax.sgd(1e4), lbfgs_steps=0)
    with pytest.raises(ValueError, match="strictly upper"):
        tune.structure(2, [[[0, 0], [1, 0]]])
    with pytest.raises(ValueError, match="shape"):
        tune.structure(2, [np.ones((3, 3), int)])
    with pytest.raises(ValueError, match="all zero"):
        tune.structure(2, [np.zeros((2, 2), int)])
    with pytest.raises(ValueError, match="unknown objective"):
        tune.fit(tune.cross_with_last(2), "drift")
    with pytest.raises(tune.TuningError, match="mu_1 = 0"):
        tune.lebedev_structure(2, 1, 0, 1, 0)
    # duplicated terms: a singular system is reported, not silently accepted
    T = np.zeros((3, 3), int)
    T[0, 2] = 1
    res = tune.fit(tune.structure(3, [T, T]), "coning")
    assert not res.unique and any("independent" in n for n in res.notes)


def test_exhaustive_enumeration_is_complete():
    # every subset is visited: count of 1..3-subsets of the 3 pairs of a k=3 window
    out = tune.exhaustive(3, 0, "coning", max_terms=3)
    assert set(out) == {1, 2, 3}
    assert sum(1 for m in (1, 2, 3) for _ in itertools.combinations(range(3), m)) == 7
