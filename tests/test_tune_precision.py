"""dqnav.tune in both precisions (x64 on and off), its float64 rows, and argument refusals.

Truth: the exact coning optimum of the cross-with-last family, solved from first principles in
tests/test_tune.py; a dense NumPy least squares of the closed-form α² drift rate; the JAX float
series of the ε² error (jacfwd through the algorithm, x64); exhaustive enumeration.
"""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import coning_optimal_cross_with_last

from dqnav import tune
from dqnav.taylor import _precision
from dqnav.tune import _series

X64 = jnp.result_type(float) == jnp.float64
EPS = float(jnp.finfo(jnp.result_type(float)).eps)


@pytest.mark.both_modes
@pytest.mark.parametrize("obj", ["coning", "sculling"])
def test_fit_exact_fractions_in_both_precisions(obj):
    # float32 crashed here (TypeError in the rows: rate derivatives not integers in float32)
    res = tune.fit(tune.cross_with_last(3), obj)
    assert res.coefficients.dtype == jnp.result_type(float)
    assert list(res.exact) == coning_optimal_cross_with_last(3)  # duality for sculling
    assert res.order == 7


@pytest.mark.both_modes
def test_fit_band_in_both_precisions():
    x_max = 1.2
    res = tune.fit(tune.cross_with_last(3), "coning-band", x_max=x_max)
    x, w = np.polynomial.legendre.leggauss(200)
    lam = 0.5 * x_max * (x + 1)
    sw = np.sqrt(0.5 * w)

    def g(d):
        return 4 * np.sin(lam / 2) ** 2 * np.sin(d * lam) / (3 * lam)

    A = np.stack([g(2), g(1)], axis=1) * sw[:, None]
    y = 0.5 * (3 * lam - np.sin(3 * lam)) / (3 * lam) * sw
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    # float32: the rows are float64, only the optimiser's rounding is left
    np.testing.assert_allclose(res.coefficients, c, rtol=max(1e-7, 64 * EPS))
    assert res.leading.power == 3


@pytest.mark.both_modes
def test_search_in_both_precisions():
    found = tune.search(3)
    brute = tune.exhaustive(3)
    for m in (1, 2, 3):
        assert found.quality[m][:2] == brute[m][0][:2]
        assert found.best[m].exact is not None
    assert list(found.best[2].exact) == coning_optimal_cross_with_last(3)


@pytest.mark.both_modes
def test_recover_lebedev_xi_in_both_precisions():
    structs, _, exact, _ = tune.recover_lebedev_xi(2)
    from dqnav import lebedev_xi

    assert all(f == lebedev_xi(*s) for s, f in zip(structs, exact, strict=True))


def test_float32_rational_optimum_out_of_reach_is_refused():
    # cross-with-last(5): denominators up to 504, recovered from float32 coefficients within
    # a band of float32 rounding and confirmed on the exact rows
    res = tune.fit(tune.cross_with_last(5), "coning", dtype=jnp.float32)
    assert list(res.exact) == coning_optimal_cross_with_last(5)
    # cross-with-last(6): fractions float32 coefficients cannot pin down
    s = tune.cross_with_last(6)
    try:
        res = tune.fit(s, "coning", dtype=jnp.float32)
    except tune.TuningError as e:
        assert "float64 is needed" in str(e) and "jax_enable_x64" in str(e)
    else:  # recovered: then the fractions must be the exact optimum
        assert list(res.exact) == coning_optimal_cross_with_last(6)


@pytest.mark.both_modes
def test_float32_warning_once(monkeypatch):
    monkeypatch.setattr(_precision, "_WARNED", set())
    s = tune.cross_with_last(2)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        tune.fit(s, "coning")
        tune.fit(s, "coning")
    ours = [w for w in got if "dqnav.tune.fit" in str(w.message)]
    assert len(ours) == (0 if X64 else 1)


@pytest.mark.slow
def test_band_rows_match_the_jax_series():
    if not X64:
        pytest.skip("the reference is the JAX float series in float64")
    k, history, x_max, nodes = 2, 1, 1.0, 4
    S = tune.all_pairs(k, history)
    for kind, rates, part, axis in (
        ("coning", _series.coning_rates, 0, 0),
        ("sculling", _series.sculling_rates, 1, 2),
    ):

        def vals(c, rates=rates, part=part, axis=axis):
            _, wt, v = _series.band(S.algorithm(c), rates, part, axis, x_max, nodes)
            return jnp.sqrt(wt) * v

        c0 = jnp.zeros(S.n_terms)
        G, e0 = _series.band_pair_rows(kind, k, history, x_max, nodes)
        np.testing.assert_allclose(G, jax.jacfwd(vals)(c0), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(e0, vals(c0), rtol=1e-12, atol=1e-14)


def test_exact_rate_derivatives_match_jet():
    if not X64:
        pytest.skip("jet derivatives are integers to rounding in float64 only")
    for rates, exact in (
        (_series.coning_rates, _series.coning_derivatives),
        (_series.sculling_rates, _series.sculling_derivatives),
    ):
        assert _series.integer_derivatives(rates, 13) == [list(x) for x in exact(13)]
    wd, _ = _series.coning_derivatives(5)
    assert [r[1] for r in wd] == [-round(math.sin(j * math.pi / 2)) for j in range(6)]


@pytest.mark.both_modes
def test_fit_arguments_are_refused_clearly():
    s = tune.cross_with_last(3)  # two terms
    with pytest.raises(ValueError, match=r"init must hold 2 coefficients.*got shape \(3,\)"):
        tune.fit(s, init=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"init must be finite.*nan"):
        tune.fit(s, init=[np.nan, 0.0])
    with pytest.raises(TypeError, match="init must be a sequence of 2 numbers"):
        tune.fit(s, init=["a", object()])
    with pytest.raises(ValueError, match=r"adam_steps must be a non-negative int.*-5"):
        tune.fit(s, adam_steps=-5)
    with pytest.raises(ValueError, match=r"lbfgs_steps must be a non-negative int.*2.5"):
        tune.fit(s, lbfgs_steps=2.5)
    with pytest.raises(ValueError, match=r"learning_rate must be a positive finite float.*-1"):
        tune.fit(s, learning_rate=-1)
    with pytest.raises(ValueError, match="learning_rate"):
        tune.fit(s, learning_rate=float("nan"))
    with pytest.raises(TypeError, match="dtype must be a float dtype"):
        tune.fit(s, dtype=jnp.int32)
    with pytest.raises(ValueError, match="order= applies"):
        tune.fit(s, "polynomial", order=5)
    with pytest.raises(ValueError, match="pair_term needs window rows"):
        tune.pair_term(3, 2, 1)


def test_public_names_documented():
    from dqnav import taylor

    for mod in (tune, taylor):
        for name in mod.__all__:
            obj = getattr(mod, name)
            assert obj.__doc__ and obj.__doc__.strip(), f"{mod.__name__}.{name} has no docstring"
    assert tune.term_name(tune.pair_term(4, 0, 3), 1) == "p0×p3"
