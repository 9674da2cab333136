"""integrate_sharded: the batch axis over a device mesh gives the single-device result."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dqnav

SCRIPT = textwrap.dedent(
    """
    import os
    os.environ["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=4 "
                               + os.environ.get("DQNAV_TEST_XLA_EXTRA", ""))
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
    # Non-finite data is refused wherever it sits: checked shard by shard (read in place),
    # host data after its placement on the mesh, arrays already on the mesh where they are.
    P_batch = jax.sharding.PartitionSpec("batch")
    mesh_sharding = jax.sharding.NamedSharding(dqnav.batch_mesh(), P_batch)
    for B, at in ((8, (7, 3, 1)), (8, (2, 0, 0))):
        bad = rng.normal(size=(B, 2 * 5, 3)) * 0.05
        bad[at] = np.nan
        for arg in (bad, jax.device_put(bad, mesh_sharding)):
            try:
                dqnav.integrate_sharded(alg, arg, np.zeros_like(bad))
            except ValueError as e:
                assert "NaN" in str(e), e
            else:
                raise AssertionError(f"NaN at {at} not refused")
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
    # Forward mode through the sharded batch: jvp along d equals the gradient's projection.
    d = jnp.triu(jnp.asarray(rng.normal(size=alg.C.shape)), 1)
    t4 = jax.jit(lambda C: jax.jvp(lambda c: loss(c, dqnav.integrate_sharded), (C,), (d,))[1])
    t4 = float(t4(alg.C))
    assert abs(t4) > 1e-3 and abs(t4 - float(jnp.vdot(g1, d))) < 1e-10 * abs(t4), t4

    # A four-row window (the kernel stages each block's slabs in buffers it carries from
    # block to block, carries that shard_map must accept): sharded against one device
    # (N = 20: a short block, then one of 16 steps).
    alg4 = dqnav.lebedev(4, 2, 0, 4, 2)
    p = jnp.asarray(rng.normal(size=(8, 4 * 20, 3)) * 0.05)
    b = jnp.asarray(rng.normal(size=(8, 4 * 20, 3)) * 0.5)
    ref = dqnav.integrate(alg4, p, b).theta
    got = dqnav.integrate_sharded(alg4, p, b).theta
    assert len(got.real.sharding.device_set) == 4
    assert float(jnp.abs(got.dual - ref.dual).max()) < 1e-13

    # Host (NumPy) arrays and arrays on one device are placed on the mesh before the sharded
    # program runs (no transfer inside it); arrays already there are passed as they are.
    import dqnav._sharding as sharding_module
    seen = []
    run = sharding_module._run
    def spy(alg, p, b, theta0, sharding, options):
        seen.append([x.sharding == sharding for x in (p, b, theta0.real, theta0.dual)])
        return run(alg, p, b, theta0, sharding, options)
    sharding_module._run = spy
    p = rng.normal(size=(8, 2 * 12, 3)) * 0.05
    b = rng.normal(size=(8, 2 * 12, 3)) * 0.5
    ref = dqnav.integrate(alg, p, b).theta
    mesh = dqnav.batch_mesh()
    spec = jax.sharding.PartitionSpec("batch")
    placed = jax.device_put(p, jax.sharding.NamedSharding(mesh, spec))
    for pp, bb in ((p, b), (jnp.asarray(p), jnp.asarray(b)), (placed, b),
                   (p[:7], b[:7])):  # 7: padded to 8 first, then placed
        got = dqnav.integrate_sharded(alg, pp, bb, mesh=mesh).theta
        assert seen[-1] == [True] * 4, seen
        n = pp.shape[0]
        assert float(jnp.abs(got.dual - ref.dual[:n]).max()) < 1e-14
    assert len(seen) == 4
    # An empty batch: an empty trajectory on the mesh, all states or the final one.
    for states, rows in (("all", 13), ("final", 1)):
        got = dqnav.integrate_sharded(alg, p[:0], b[:0], states=states).theta
        assert got.real.shape == got.dual.shape == (0, rows, 4), got.real.shape
        assert got.real.dtype == p.dtype
    sharding_module._run = run
    print("OK")
    """
)


@pytest.mark.slow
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
    with pytest.raises(ValueError, match="NaN"):
        dqnav.integrate_sharded(alg, np.asarray(p.at[2, 3, 1].set(jnp.inf)), b)
    # host (NumPy) arrays give the result of integrate on the same arrays
    got = dqnav.integrate_sharded(alg, np.asarray(p), np.asarray(b))
    np.testing.assert_allclose(np.asarray(got.theta.dual), np.asarray(ref.theta.dual), atol=1e-14)


@pytest.mark.both_modes
def test_sharded_options_are_checked_with_clear_messages():
    """Options are integrate's: unknown names and unhashable values get a TypeError naming
    them (not JAX's "Non-hashable static arguments"); integrate's own checks speak first."""
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p = jnp.zeros((2, 8, 3))
    with pytest.raises(TypeError, match="unknown option 'colour'"):
        dqnav.integrate_sharded(alg, p, p, colour="red")
    for bad, match in (
        (dict(states=["final"]), "states"),
        (dict(method=["scan"]), "method"),
        (dict(chunk=[4]), "chunk"),
    ):
        with pytest.raises((TypeError, ValueError), match=match):
            dqnav.integrate_sharded(alg, p, p, **bad)
    with pytest.raises(TypeError, match="mesh must be a jax.sharding.Mesh"):
        dqnav.integrate_sharded(alg, p, p, mesh="batch")
    with pytest.raises(ValueError, match="at least one device"):
        dqnav.batch_mesh([])


@pytest.mark.both_modes
def test_sharded_empty_batch_gives_empty_trajectory():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    p = jnp.zeros((0, 3, 8, 3))
    for states, rows in (("all", 5), ("final", 1)):
        got = dqnav.integrate_sharded(alg, p, p, states=states)
        assert got.theta.real.shape == got.theta.dual.shape == (0, 3, rows, 4)
        assert got.theta.real.dtype == p.dtype
    with pytest.raises(ValueError, match="states"):
        dqnav.integrate_sharded(alg, p, p, states="last")
    with pytest.raises(ValueError, match="too few increments"):
        dqnav.integrate_sharded(alg, p[..., :1, :], p[..., :1, :])


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _Generic:
    """An algorithm exposing only its dual rotation vector: integrate's generic path, not the
    blocked kernels (an independent reference for them)."""

    inner: object
    k: int = dataclasses.field(metadata=dict(static=True))
    history: int = dataclasses.field(metadata=dict(static=True))

    def dual_rotation_vector(self, p, b):
        return self.inner.dual_rotation_vector(p, b)


def _generic(alg):
    return _Generic(alg, alg.k, alg.history)


DISTRIBUTED_WORKER = textwrap.dedent(
    """
    import os, sys
    pid, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    os.environ["XLA_FLAGS"] = os.environ.get("DQNAV_TEST_XLA_EXTRA", "")  # one CPU device
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(f"localhost:{port}", num_processes=2, process_id=pid)
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import NamedSharding, PartitionSpec as P
    import dqnav

    assert len(jax.devices()) == 2 and len(jax.local_devices()) == 1
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    rng = np.random.default_rng(3)  # the same data in both processes; each keeps its rows
    B, N = 6, 20
    p = rng.normal(size=(B, 2 * N, 3)) * 0.05
    b = rng.normal(size=(B, 2 * N, 3)) * 0.5
    mesh = dqnav.batch_mesh()  # over jax.devices(): both processes' devices
    sharding = NamedSharding(mesh, P("batch"))
    mine = slice(3 * pid, 3 * pid + 3)
    glob = lambda x: jax.make_array_from_process_local_data(sharding, x[mine])
    th0 = dqnav.DualQuaternion.from_attitude_velocity(
        dqnav.exp_rotation(np.array([0.1, 0.2, 0.3])), np.array([1.0, 0.0, 2.0]))
    th0 = jax.tree_util.tree_map(lambda x: glob(np.broadcast_to(np.asarray(x), (B, 4))), th0)
    res = {}
    traj = dqnav.integrate_sharded(alg, glob(p), glob(b), th0, mesh=mesh)
    assert not traj.theta.real.is_fully_addressable
    for name in ("real", "dual"):
        (shard,) = getattr(traj.theta, name).addressable_shards
        res[f"{name}_rows"] = np.arange(B)[shard.index[0]]
        res[name] = np.asarray(shard.data)

    def loss(C, p, b):  # a sum over the global batch: an all-reduce across the processes
        tr = dqnav.integrate_sharded(dqnav.bilinear(2, C), p, b, mesh=mesh)
        return jnp.sum(tr.velocity_I ** 2)

    res["grad"] = np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(alg.C), glob(p), glob(b)))
    # Host arrays (the same in every process) of a batch the mesh does not divide: padded.
    res["odd_dual"] = np.asarray(dqnav.integrate_sharded(alg, p[:5], b[:5]).theta.dual)
    # A NaN in the rows process 1 holds is refused there, at its global index.
    if pid == 1:
        bad = p.copy()
        bad[4, 7, 2] = np.nan
        try:
            dqnav.integrate_sharded(alg, glob(bad), glob(b), mesh=mesh)
        except ValueError as e:
            res["error"] = str(e)
    np.savez(out, **res)
    jax.distributed.shutdown()
    """
)


@pytest.mark.slow
def test_two_processes_under_jax_distributed_match_one(tmp_path):
    """Two processes on this host, one CPU device each, under ``jax.distributed``.

    Global arrays in (``jax.make_array_from_process_local_data``), each process's shard of
    the states out, a gradient through the all-reduce of a batch loss, host arrays padded to
    the mesh, and a NaN refused by the process holding it, at its global index.
    """
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    script = tmp_path / "worker.py"
    script.write_text(DISTRIBUTED_WORKER)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    outs = [tmp_path / f"out{i}.npz" for i in range(2)]
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), str(i), str(port), str(outs[i])],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    try:
        # References in this process while the workers run: the generic path (an algorithm
        # without a bilinear form; autodiff), independent of the kernels the workers shard.
        alg = dqnav.lebedev(2, 1, 0, 2, 1)
        rng = np.random.default_rng(3)
        p = jnp.asarray(rng.normal(size=(6, 40, 3)) * 0.05)
        b = jnp.asarray(rng.normal(size=(6, 40, 3)) * 0.5)
        th0 = dqnav.DualQuaternion.from_attitude_velocity(
            dqnav.exp_rotation(jnp.array([0.1, 0.2, 0.3])), jnp.array([1.0, 0.0, 2.0])
        )
        th0 = dqnav.DualQuaternion(*(jnp.broadcast_to(x, (6, 4)) for x in (th0.real, th0.dual)))
        ref = dqnav.integrate(_generic(alg), p, b, th0).theta

        def loss(C):
            traj = dqnav.integrate(_generic(dqnav.bilinear(2, C)), p, b)
            return jnp.sum(traj.velocity_I**2)

        g = np.asarray(jax.grad(loss)(jnp.asarray(alg.C)))
        odd = np.asarray(dqnav.integrate(_generic(alg), p[:5], b[:5]).theta.dual)
        logs = [proc.communicate(timeout=300)[0] for proc in procs]
    finally:
        for proc in procs:
            proc.kill()
    for proc, log in zip(procs, logs, strict=True):
        assert proc.returncode == 0, log[-3000:]

    res = [np.load(o) for o in outs]
    assert sorted(np.concatenate([r["real_rows"] for r in res]).tolist()) == list(range(6))
    for r in res:
        for name in ("real", "dual"):
            want = np.asarray(getattr(ref, name))[r[f"{name}_rows"]]
            np.testing.assert_allclose(r[name], want, rtol=0, atol=1e-14)
        np.testing.assert_allclose(r["grad"], g, rtol=1e-12, atol=1e-12 * np.abs(g).max())
        np.testing.assert_allclose(r["odd_dual"], odd, rtol=0, atol=1e-14)
    assert "error" not in res[0]
    assert "NaN" in str(res[1]["error"]) and "[4, 7, 2]" in str(res[1]["error"])
