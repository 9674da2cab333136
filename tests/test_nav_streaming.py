"""dqnav.nav.navigate_chunks: a log split anywhere navigates as in one call, in bounded memory.

Truth: the one-shot :func:`dqnav.nav.navigate` on the joined log (itself checked against
closed-form motions and pyins in tests/test_nav.py); the streamed run does the same
arithmetic on windows (docs/theory.md, "Navigation on the rotating Earth"; docs/data.md,
"Long logs"), so the two agree to rounding: a tolerance of 64 eps of the dtype times each
quantity's magnitude (the thrust chain and the low-rate recurrence run in different
compiled programs, which may fuse and order the same operations differently).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dqnav
from dqnav import nav


def _log(rng, n, batch=()):
    t = np.arange(n) * 0.01
    dth = 1e-2 * np.stack([np.sin(t + 1), np.cos(2 * t), 0.5 * np.sin(3 * t)], -1)
    dv = 1e-2 * np.stack([np.cos(t), 0.3 * np.sin(t), -9.8 + np.sin(5 * t)], -1)
    noise = rng.normal(size=(*batch, n, 6)) * 1e-4
    return dth + noise[..., :3], dv + noise[..., 3:]


def _split(dth, dv, cuts):
    bounds = [0, *cuts, dth.shape[-2]]
    pairs = zip(bounds[:-1], bounds[1:], strict=True)
    return [(dth[..., a:b, :], dv[..., a:b, :]) for a, b in pairs]


def _joined(pieces):
    return {
        "time": np.concatenate([np.asarray(p.time) for p in pieces]),
        **{
            f: np.concatenate([np.asarray(getattr(p, f)) for p in pieces], axis=-2)
            for f in ("ecef", "velocity_ecef", "quaternion_eb")
        },
    }


def _assert_equal_to_rounding(one, pieces, dtype):
    got = _joined(pieces)
    eps = float(jnp.finfo(dtype).eps)
    for f, b in got.items():
        a = np.asarray(getattr(one, f))
        assert a.shape == b.shape, f
        scale = np.max(np.abs(a)) if f != "velocity_ecef" else np.max(np.abs(a)) + 1.0
        # velocity: the ECEF velocity is a difference of inertial terms ~ ω r ≈ 465 m/s
        if f == "velocity_ecef":
            scale = max(scale, 7.3e-5 * np.max(np.abs(np.asarray(one.ecef))))
        np.testing.assert_allclose(b, a, rtol=0, atol=64 * eps * scale, err_msg=f)


# One algorithm with k = 2 and history = 2 (lebedev(2, 2, 1, 0, -2)), and per case: steps N,
# gravity_every, chunk_steps and the rows where the log is cut: seams inside the past-data
# rows (1), inside a step (odd rows), inside gravitation intervals, an empty chunk (7, 7),
# integration calls shorter than one interval (3 < 4 steps), a partial step at the end
# (dropped); and a run shorter than one interval (3 < 5 steps: held to its end).
CASES = [
    pytest.param(29, 4, 3, [1, 2, 7, 7, 12, 19, 26, 40, 55], marks=pytest.mark.both_modes),
    (3, None, 1, [2, 5]),
]
ALG = dqnav.lebedev(2, 2, 1, 0, -2)


def _start(dtype, v_north=80.0):
    """An initial state and gyro biases (the same structures in every test: compiled once)."""
    x0 = nav.initial_state(
        45.0,
        10.0,
        300.0,
        velocity_ned=jnp.stack([jnp.asarray(v_north, dtype), *jnp.asarray([-20.0, 1.0], dtype)]),
        rph=jnp.asarray([2.0, -3.0, 40.0], dtype),
        dtype=dtype,
    )
    return x0, nav.sensor_errors(gyro_bias=jnp.asarray([1e-5, -2e-5, 3e-5], dtype))


def _streamed(dth, dv, cuts, x0, errors, every, chunk, stats=None):
    return list(
        nav.navigate_chunks(
            ALG,
            _split(dth, dv, cuts),
            0.01,
            x0,
            gravity_every=every,
            chunk_steps=chunk,
            sensor_errors=errors,
            stats=stats,
        )
    )


def _data(N, dtype):
    n = ALG.history + ALG.k * N
    dth, dv = _log(np.random.default_rng(N), n + 1, batch=(2,))
    return n, jnp.asarray(dth, dtype), jnp.asarray(dv, dtype)


@pytest.mark.slow
@pytest.mark.parametrize("N,every,chunk,cuts", CASES)
def test_split_anywhere_equals_one_shot(N, every, chunk, cuts):
    dtype = jnp.result_type(float)
    n, dth, dv = _data(N, dtype)
    x0, errors = _start(dtype)
    one = nav.navigate(
        ALG, dth[:, :n], dv[:, :n], 0.01, x0, gravity_every=every, sensor_errors=errors
    )
    stats = {}
    pieces = _streamed(dth, dv, cuts, x0, errors, every, chunk, stats)
    _assert_equal_to_rounding(one, pieces, dtype)
    assert stats["steps"] == N and stats["dropped_rows"] == 1
    assert pieces[0].time[0] == 0 and len(pieces) >= (2 if N > 3 else 1)
    assert all(p.ecef.shape[:-2] == (2,) for p in pieces)


def test_memory_bounded_by_the_chunks_not_the_log():
    """The step samples held at once stay within chunk_steps + one call's whole intervals
    (here 3 and 4) + 3 of overlap, whatever the log's length (the buffers themselves, counted
    by the run). The first case's structures and sizes: its compiled programs are reused."""
    dtype = jnp.result_type(float)
    x0, errors = _start(dtype)
    held = {}
    for n_chunks in (3, 12):
        dth, dv = (
            jnp.asarray(x, dtype) for x in _log(np.random.default_rng(1), 16 * n_chunks, (2,))
        )

        def chunks(dth=dth, dv=dv, n_chunks=n_chunks):
            for i in range(n_chunks):  # a generator: the log is never whole in memory
                yield dth[:, 16 * i : 16 * (i + 1)], dv[:, 16 * i : 16 * (i + 1)]

        stats = {}
        last = None
        for piece in nav.navigate_chunks(
            ALG,
            chunks(),
            0.01,
            x0,
            gravity_every=4,
            chunk_steps=3,
            sensor_errors=errors,
            stats=stats,
        ):
            last = piece
        steps = (16 * n_chunks - 2) // 2
        assert stats["steps"] == steps and last.time[-1] == pytest.approx(0.02 * steps)
        held[n_chunks] = stats["max_buffer_steps"]
    assert max(held.values()) <= 3 + 4 + 3  # a 4× longer log, the same bound


@pytest.mark.slow
def test_gradient_through_the_pieces_matches_central_differences():
    """jax.grad through the generator (reverse mode over every chunk's programs) of the final
    north velocity wrt the initial one (the first case: 29 steps in calls of 3, nine seams),
    against central differences of the streamed run: h = 1e-3 m/s, error ~ eps |v| / h."""
    dtype = jnp.float64
    n, dth, dv = _data(29, dtype)  # the first case's structures: its programs are reused
    cuts, every, chunk = [1, 2, 7, 7, 12, 19, 26, 40, 55], 4, 3

    def final_north(v):
        x0, errors = _start(dtype, v)
        return _streamed(dth, dv, cuts, x0, errors, every, chunk)[-1].velocity_ned[0, -1, 0]

    g = jax.grad(final_north)(80.0)
    h = 1e-3
    fd = (final_north(80.0 + h) - final_north(80.0 - h)) / (2 * h)
    assert np.isfinite(g) and abs(g) > 0.5
    np.testing.assert_allclose(g, fd, rtol=1e-7)


def test_bad_chunks_are_refused_naming_the_problem():
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    x0 = nav.initial_state(10.0, 0.0, 0.0)
    z = np.zeros((8, 3))
    run = lambda chunks, **kw: list(nav.navigate_chunks(alg, chunks, 0.01, x0, **kw))  # noqa: E731
    with pytest.raises(TypeError, match="pairs"):
        run([z])
    with pytest.raises(ValueError, match="dtheta and dv must both have shape"):
        run([(z, z[:4])])
    bad = z.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="dv .*NaN"):
        run([(z, bad)])
    with pytest.raises(ValueError, match="batch shape"):
        run([(z, z), (np.zeros((3, 8, 3)), np.zeros((3, 8, 3)))])
    with pytest.raises(ValueError, match="no increments"):
        run([])
    with pytest.raises(ValueError, match="history \\+ k"):
        run([(z[:1], z[:1])])
    with pytest.raises(ValueError, match="chunk_steps"):
        run([(z, z)], chunk_steps=0)
    with pytest.raises(ValueError, match="gravity_every"):
        run([(z, z)], gravity_every=0)
