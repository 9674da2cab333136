"""The fused (structure-of-arrays) path of ``integrate`` computes the reference chain.

No timings here: speed is shown by ``experiments/benchmark.py`` only.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dqnav

ALGORITHMS = [
    dqnav.lebedev(1, 1, 0, 0, -1),  # k = 1 with one past sub-interval
    dqnav.lebedev(2, 1, 0, 2, 1),
    dqnav.lebedev(4, 2, 0, 4, 2),
    dqnav.lebedev(3, 1, 0, 3, 2),
]


@dataclasses.dataclass(frozen=True)
class Wrapped:
    """A non-Bilinear algorithm object: exercises the generic (jvp) path of the fused code."""

    inner: dqnav.Bilinear

    @property
    def k(self):
        return self.inner.k

    @property
    def history(self):
        return self.inner.history

    def dual_rotation_vector(self, p, b):
        return self.inner.dual_rotation_vector(p, b)


def _increments(alg, batch, N, scale=0.05, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    n = alg.history + alg.k * N
    p = rng.normal(size=(*batch, n, 3)) * scale
    b = rng.normal(size=(*batch, n, 3)) * 10 * scale
    return jnp.asarray(p, dtype), jnp.asarray(b, dtype)


def _close(x, y, tol):
    np.testing.assert_allclose(np.asarray(x.real), np.asarray(y.real), rtol=0, atol=tol)
    np.testing.assert_allclose(np.asarray(x.dual), np.asarray(y.dual), rtol=0, atol=tol)


@pytest.mark.parametrize("alg", ALGORITHMS, ids=lambda a: a.label)
def test_fused_equals_reference(alg):
    p, b = _increments(alg, (3,), 40)
    fused = dqnav.integrate(alg, p, b)
    ref = dqnav.integrate(alg, p, b, fused=False)
    assert fused.theta.real.shape == ref.theta.real.shape == (3, 41, 4)
    _close(fused.theta, ref.theta, 1e-13)


def test_fused_associative_equals_reference():
    alg = ALGORITHMS[0]
    p, b = _increments(alg, (3,), 20)
    fused = dqnav.integrate(alg, p, b, method="associative")
    ref = dqnav.integrate(alg, p, b, fused=False)
    _close(fused.theta, ref.theta, 1e-13)


def test_fused_generic_algorithm_and_large_angles():
    # Angles above 1 rad per step take the closed-form (non-series) branch of exp_dual.
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (2,), 30, scale=0.8)
    ref = dqnav.integrate(alg, p, b, fused=False)
    _close(dqnav.integrate(alg, p, b).theta, ref.theta, 1e-12)
    _close(dqnav.integrate(Wrapped(alg), p, b).theta, ref.theta, 1e-12)


def test_fused_with_theta0_unbatched_and_no_renormalize():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (), 25)
    att = dqnav.exp_rotation(jnp.array([0.3, -0.2, 0.1]))
    theta0 = dqnav.DualQuaternion.from_attitude_velocity(att, jnp.array([1.0, 2.0, -3.0]))
    for renorm in (True, False):
        fused = dqnav.integrate(alg, p, b, theta0, renormalize=renorm)
        ref = dqnav.integrate(alg, p, b, theta0, renormalize=renorm, fused=False)
        assert fused.theta.real.shape == (26, 4)
        _close(fused.theta, ref.theta, 1e-12)


@pytest.mark.parametrize("chunk", [7, 100])
def test_chunked_equals_scan(chunk):
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    p, b = _increments(alg, (2,), 45)
    ref = dqnav.integrate(alg, p, b, fused=False)
    _close(dqnav.integrate(alg, p, b, method="chunked", chunk=chunk).theta, ref.theta, 1e-12)
    p1, b1 = p[0], b[0]
    got = dqnav.integrate(alg, p1, b1, method="chunked", chunk=chunk)
    _close(got.theta, ref.theta[0], 1e-12)


def test_vmap_jit_equal_batched():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (4,), 20)
    batched = dqnav.integrate(alg, p, b)
    vm = jax.jit(jax.vmap(lambda p_, b_: dqnav.integrate(alg, p_, b_).theta))(p, b)
    _close(vm, batched.theta, 1e-14)


@pytest.mark.parametrize("method", ["scan", "chunked"])
def test_float32(method):
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p64, b64 = _increments(alg, (2,), 30)
    p32, b32 = p64.astype(jnp.float32), b64.astype(jnp.float32)
    traj = jax.jit(lambda p_, b_: dqnav.integrate(alg, p_, b_, method=method).theta)(p32, b32)
    assert traj.real.dtype == traj.dual.dtype == jnp.float32
    _close(traj, dqnav.integrate(alg, p64, b64).theta, 2e-5)


def _loss(C, p, b, **kw):
    alg = dqnav.bilinear(2, C)
    traj = dqnav.integrate(alg, p, b, **kw)
    return jnp.sum(traj.velocity_I**2) + jnp.sum(traj.attitude[..., 1:] ** 2)


@pytest.mark.slow
def test_gradient_fused_reference_and_checkpointing():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (2,), 15)
    C = alg.C

    # One compiled program for all four gradients (far cheaper than four eager traces).
    @jax.jit
    def grads(C, p, b):
        return (
            jax.grad(_loss)(C, p, b, fused=False),
            jax.grad(_loss)(C, p, b),
            jax.grad(lambda C_: _loss(C_, p, b, checkpoint_every=7))(C),
            jax.grad(lambda C_: _loss(C_, p, b, method="chunked", chunk=8))(C),
            jax.grad(lambda C_: _loss(C_, p, b, one_scan=True))(C),
        )

    g_ref, *others = grads(C, p, b)
    for got in others:
        np.testing.assert_allclose(np.asarray(got), np.asarray(g_ref), rtol=1e-10, atol=1e-12)
    assert np.abs(np.asarray(g_ref)).max() > 0


def test_gradient_float32():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (2,), 20, dtype=np.float32)
    g = jax.grad(_loss)(alg.C.astype(jnp.float32), p, b)
    assert g.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(g)))


def test_validation():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p, b = _increments(alg, (), 5)
    with pytest.raises(ValueError, match="method must be"):
        dqnav.integrate(alg, p, b, method="parallel")
    with pytest.raises(ValueError, match="checkpoint_every applies"):
        dqnav.integrate(alg, p, b, method="associative", checkpoint_every=2)
    with pytest.raises(ValueError, match="checkpoint_every applies"):
        dqnav.integrate(alg, p, b, method="chunked", checkpoint_every=2)
    with pytest.raises(ValueError, match="chunk must be"):
        dqnav.integrate(alg, p, b, method="chunked", chunk=0)
    with pytest.raises(ValueError, match="unroll must be"):
        dqnav.integrate(alg, p, b, unroll=0)
    with pytest.raises(ValueError, match="fused path only"):
        dqnav.integrate(alg, p, b, method="chunked", fused=False)
    with pytest.raises(ValueError, match="not a multiple"):
        dqnav.integrate(alg, p[:-1], b[:-1])


@pytest.mark.parametrize("alg", ALGORITHMS, ids=lambda a: a.label)
def test_states_final_and_checkpointed_one_scan(alg):
    """states="final" gives .final of the full run; checkpoint_every (padded) changes nothing."""
    p, b = _increments(alg, (2,), 23)
    th0 = dqnav.DualQuaternion.from_attitude_velocity(
        dqnav.exp_rotation(jnp.array([0.1, -0.2, 0.3])), jnp.array([1.0, 0.5, -2.0])
    )

    @jax.jit
    def runs(p, b):
        full = dqnav.integrate(alg, p, b, th0).theta
        ck = dqnav.integrate(alg, p, b, th0, checkpoint_every=5).theta
        fin = dqnav.integrate(alg, p, b, th0, states="final").theta
        fin_ck = dqnav.integrate(alg, p, b, th0, checkpoint_every=5, states="final").theta
        fin_ch = dqnav.integrate(alg, p, b, th0, method="chunked", states="final").theta
        one = dict(one_scan=True)
        o_full = dqnav.integrate(alg, p, b, th0, **one).theta
        o_ck = dqnav.integrate(alg, p, b, th0, checkpoint_every=5, **one).theta
        o_fin = dqnav.integrate(alg, p, b, th0, states="final", **one).theta
        o_fin_ck = dqnav.integrate(alg, p, b, th0, checkpoint_every=5, states="final", **one)
        return full, ck, fin, fin_ck, fin_ch, o_full, o_ck, o_fin, o_fin_ck.theta

    full, ck, fin, fin_ck, fin_ch, o_full, o_ck, o_fin, o_fin_ck = runs(p, b)
    _close(o_full, full, 1e-13)
    _close(o_ck, full, 1e-13)
    fin = (fin, fin_ck, fin_ch, o_fin, o_fin_ck)
    for got in fin:
        assert got.shape == (2, 1)
    ref = dqnav.integrate(alg, p, b, th0, fused=False)
    assert full.shape == (2, 24)
    _close(full, ref.theta, 1e-13)
    _close(ck, full, 1e-14)
    for got in fin:
        _close(got[..., 0], ref.final, 1e-13)
    ref_fin = dqnav.integrate(alg, p, b, th0, fused=False, states="final")
    _close(ref_fin.final, ref.final, 0)
    with pytest.raises(ValueError, match="states"):
        dqnav.integrate(alg, p, b, states="last")
