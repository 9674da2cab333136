"""integrate_sharded: the batch axis over a device mesh gives the single-device result."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import dqnav

SCRIPT = textwrap.dedent(
    """
    import os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import dqnav

    assert len(jax.devices()) == 4, jax.devices()
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    rng = np.random.default_rng(1)
    for B, dtype, tol in ((6, np.float64, 1e-14), (8, np.float32, 1e-6)):
        p = jnp.asarray(rng.normal(size=(B, 2 * 25, 3)) * 0.05, dtype)
        b = jnp.asarray(rng.normal(size=(B, 2 * 25, 3)) * 0.5, dtype)
        one = dqnav.integrate(alg, p, b)
        with jax.default_device(jax.devices()[0]):
            ref = jax.jit(lambda p, b: dqnav.integrate(alg, p, b).theta)(p, b)
        got = dqnav.integrate_sharded(alg, p, b)
        assert got.theta.real.dtype == dtype
        assert got.theta.real.shape == (B, 26, 4), got.theta.real.shape
        if B % 4 == 0:
            assert len(got.theta.real.sharding.device_set) == 4
        for x, y in ((got.theta.real, ref.real), (got.theta.dual, ref.dual),
                     (one.theta.real, ref.real)):
            assert float(jnp.abs(x - y).max()) <= tol, float(jnp.abs(x - y).max())
    # A mesh from jax.make_mesh (Explicit axes by default) and one with Auto axes.
    p = jnp.asarray(rng.normal(size=(8, 2 * 12, 3)) * 0.05)
    b = jnp.asarray(rng.normal(size=(8, 2 * 12, 3)) * 0.5)
    ref = dqnav.integrate(alg, p, b).theta
    for mesh in (jax.make_mesh((4,), ("data",)),
                 jax.make_mesh((4,), ("data",), axis_types=(jax.sharding.AxisType.Auto,))):
        got = dqnav.integrate_sharded(alg, p, b, mesh=mesh).theta
        assert len(got.real.sharding.device_set) == 4
        assert float(jnp.abs(got.dual - ref.dual).max()) < 1e-13
    # theta0, another method, and the gradient through the sharded batch.
    p = jnp.asarray(rng.normal(size=(5, 2 * 10, 3)) * 0.05)
    b = jnp.asarray(rng.normal(size=(5, 2 * 10, 3)) * 0.5)
    th0 = dqnav.DualQuaternion.from_attitude_velocity(
        dqnav.exp_rotation(jnp.array([0.1, 0.2, 0.3])), jnp.array([1.0, 0.0, 2.0]))
    got = dqnav.integrate_sharded(alg, p, b, th0, method="chunked", chunk=4)
    ref = dqnav.integrate(alg, p, b, th0)
    assert float(jnp.abs(got.theta.dual - ref.theta.dual).max()) < 1e-12

    def loss(C, f):
        return jnp.sum(f(dqnav.bilinear(2, C), p, b).velocity_I ** 2)

    g1 = jax.grad(loss)(alg.C, dqnav.integrate)
    g4 = jax.jit(jax.grad(loss), static_argnums=1)(alg.C, dqnav.integrate_sharded)
    assert float(jnp.abs(g1 - g4).max()) < 1e-10 * float(jnp.abs(g1).max())
    print("OK")
    """
)


def test_sharded_over_four_cpu_devices_matches_one_device():
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "OK" in out.stdout


def test_sharded_in_process_and_validation():
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    rng = np.random.default_rng(0)
    p = jnp.asarray(rng.normal(size=(3, 11, 3)) * 0.05)
    b = jnp.asarray(rng.normal(size=(3, 11, 3)))
    got = dqnav.integrate_sharded(alg, p, b)
    ref = dqnav.integrate(alg, p, b)
    np.testing.assert_allclose(np.asarray(got.theta.real), np.asarray(ref.theta.real), atol=1e-14)
    assert dqnav.batch_mesh().shape["batch"] == len(dqnav.batch_mesh().devices)
    with pytest.raises(ValueError, match="needs a batch axis"):
        dqnav.integrate_sharded(alg, p[0], b[0])
    with pytest.raises(ValueError, match="mesh or devices"):
        dqnav.integrate_sharded(alg, p, b, mesh=dqnav.batch_mesh(), devices=[])
    with pytest.raises(ValueError, match="NaN"):
        dqnav.integrate_sharded(alg, p.at[0, 0, 0].set(jnp.nan), b)
