"""dqnav.io: readers on files written here, rates → increments, chunked integration equal to
one call, bounded buffers, interop with scipy and pyins, a real recording."""

import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dqnav
from dqnav import io, nav

DATA = pathlib.Path(__file__).parent / "data" / "gnss-ins-sim"
RNG = np.random.default_rng(7)


def _increments(n=40, dt=0.01, t0=100.0):
    t = t0 + dt * np.arange(1, n + 1)
    p = RNG.normal(scale=1e-3, size=(n, 3))
    b = RNG.normal(scale=1e-2, size=(n, 3)) + [0, 0, -9.8 * dt]
    return t, p, b


# --- readers -------------------------------------------------------------------------------


@pytest.mark.parametrize("sep", [",", " ", "\t", ", "])
@pytest.mark.parametrize("odometer", [False, True])
def test_kf_gins_text_in_every_separator(tmp_path, sep, odometer):
    t, p, b = _increments()
    cols = [t[:, None], p, b] + ([np.full((len(t), 1), 0.3)] if odometer else [])
    f = tmp_path / "imu.txt"
    np.savetxt(f, np.hstack(cols), fmt="%.17g", delimiter=sep)
    log = io.read_log(f, "kf-gins")
    assert log.kind == "increment" and log.dt is None
    np.testing.assert_array_equal(log.time, t)
    np.testing.assert_array_equal(log.gyro, p)
    np.testing.assert_array_equal(log.accel, b)
    assert io.open_log(f).format == "kf-gins"  # detected: no header


def test_generic_csv_rates_with_units_in_the_header_and_by_option(tmp_path):
    t = np.arange(50) * 0.01
    w = RNG.normal(size=(50, 3))
    a = RNG.normal(size=(50, 3)) + [0, 0, -1.0]
    f = tmp_path / "r.csv"
    head = "time,gyro_x (deg/s),gyro_y (deg/s),gyro_z (deg/s),accel_x (g),accel_y (g),accel_z (g)"
    np.savetxt(f, np.column_stack([t, w, a]), fmt="%.17g", delimiter=",", header=head, comments="")
    log = io.read_log(f)
    assert log.kind == "rate"
    np.testing.assert_allclose(log.gyro, np.radians(w), rtol=1e-15)
    np.testing.assert_allclose(log.accel, a * io.G0, rtol=1e-15)
    g = tmp_path / "plain.csv"
    np.savetxt(
        g,
        np.column_stack([t, w, a]),
        fmt="%.17g",
        delimiter=",",
        header="t,wx,wy,wz,ax,ay,az",
        comments="",
    )
    mapping = dict(
        time="t", gyro_x="wx", gyro_y="wy", gyro_z="wz", accel_x="ax", accel_y="ay", accel_z="az"
    )
    log2 = io.read_log(g, columns=mapping, gyro_units="deg/s", accel_units="g")
    np.testing.assert_array_equal(log2.gyro, log.gyro)
    np.testing.assert_array_equal(log2.accel, log.accel)


def test_pyins_tables_csv_and_dataframe_from_pyins_itself(tmp_path):
    pd = pytest.importorskip("pandas")
    from pyins import strapdown

    t = np.arange(60) * 0.01
    imu = pd.DataFrame(
        np.column_stack([RNG.normal(size=(60, 3)) * 0.1, RNG.normal(size=(60, 3)) + [0, 0, -9.8]]),
        index=pd.Index(t, name="time"),
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )
    rates = io.read_log(imu)
    assert rates.kind == "rate"
    np.testing.assert_array_equal(rates.gyro, imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy())
    inc = strapdown.compute_increments_from_imu(imu, "rate")  # dt, theta_*, dv_*
    f = tmp_path / "inc.csv"
    inc.to_csv(f)
    for source in (inc, f):
        log = io.read_log(source)
        assert log.kind == "increment"
        np.testing.assert_allclose(log.time, inc.index.to_numpy(), rtol=0, atol=1e-15)
        np.testing.assert_allclose(log.dt, inc["dt"].to_numpy(), rtol=1e-15)
        np.testing.assert_allclose(log.gyro, inc[["theta_x", "theta_y", "theta_z"]], rtol=1e-15)
        np.testing.assert_allclose(log.accel, inc[["dv_x", "dv_y", "dv_z"]], rtol=1e-15)
        assert io.start_time(log) == pytest.approx(t[0], abs=1e-15)


def test_npz_and_parquet(tmp_path):
    t, p, b = _increments()
    f = tmp_path / "log.npz"
    np.savez(f, time=t, theta=p, dv=b)
    log = io.read_log(f)
    np.testing.assert_array_equal(log.gyro, p)
    np.testing.assert_array_equal(log.accel, b)
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    table = pa.table(
        {
            "time": t,
            **{f"theta_{a}": p[:, j] for j, a in enumerate("xyz")},
            **{f"dv_{a}": b[:, j] for j, a in enumerate("xyz")},
        }
    )
    g = tmp_path / "log.parquet"
    pq.write_table(table, g, row_group_size=7)
    log2 = io.read_log(g, chunk_rows=5)
    np.testing.assert_array_equal(log2.gyro, p)
    np.testing.assert_array_equal(log2.time, t)
    assert log2.unit == "row"


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_npz_members_are_read_chunk_by_chunk_in_bounded_memory(tmp_path, save):
    """Stored or deflated, an NPZ's arrays are streamed: the peak of Python-traced memory
    (NumPy's allocations included) while reading 2000-row chunks of an 11 MB archive stays
    below 1/8 of it, and the chunks join to the arrays exactly."""
    import tracemalloc

    n = 200_000
    t = 0.01 * np.arange(1, n + 1)
    p = np.sin(np.arange(3 * n, dtype=np.float64)).reshape(n, 3)
    f = tmp_path / "big.npz"
    save(f, time=t, theta=p, dv=2 * p)
    whole = t.nbytes + 2 * p.nbytes
    reader = io.open_log(f, chunk_rows=2000)
    tracemalloc.start()
    sums, rows, first = np.zeros(3), 0, None
    for chunk in reader.chunks():
        assert len(chunk) <= 2000
        first = first if first is not None else chunk.gyro[:3].copy()
        sums += chunk.accel.sum(axis=0)
        rows += len(chunk)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert rows == n and peak < whole / 8, (peak, whole)
    np.testing.assert_array_equal(first, p[:3])
    np.testing.assert_allclose(sums, 2 * p.sum(axis=0), rtol=1e-12)


def test_npz_fortran_order_truncated_and_bad_members(tmp_path):
    t, p, b = _increments()
    f = tmp_path / "f.npz"
    np.savez(f, time=t, theta=np.asfortranarray(p), dv=b)  # columns contiguous: read whole
    log = io.read_log(f, chunk_rows=7)
    np.testing.assert_array_equal(log.gyro, p)
    np.testing.assert_array_equal(log.time, t)
    g = tmp_path / "cut.npz"
    np.savez(g, time=t, theta=p, dv=b)
    raw = g.read_bytes()
    import zipfile

    with zipfile.ZipFile(g) as z:  # rewrite the archive with a short dv member
        members = {n: z.read(n) for n in z.namelist()}
    members["dv.npy"] = members["dv.npy"][:-8]
    with zipfile.ZipFile(g, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    with pytest.raises(io.LogError, match="truncated"):
        io.read_log(g)
    assert raw != g.read_bytes()
    h = tmp_path / "obj.npz"
    np.savez(h, time=t, theta=p, dv=b, note=np.array(["a"] * len(t)))
    with pytest.raises(io.LogError, match="'note' is not numeric"):
        io.read_log(h)


def test_gnss_ins_sim_files_are_read_in_step_block_by_block(tmp_path):
    import shutil

    whole = io.read_log(DATA / "bosch")
    reader = io.open_log(DATA / "bosch", chunk_rows=64)
    chunks = list(reader.chunks())
    assert max(len(c) for c in chunks) == 64 and sum(len(c) for c in chunks) == len(whole)
    joined = io.concatenate(chunks)
    for name in ("time", "gyro", "accel", "lines"):
        np.testing.assert_array_equal(getattr(joined, name), getattr(whole, name))
    d = tmp_path / "short"
    shutil.copytree(DATA / "bosch", d)
    lines = (d / "accel-0.csv").read_text().splitlines(keepends=True)
    (d / "accel-0.csv").write_text("".join(lines[:-100]))
    with pytest.raises(io.LogError, match="row counts differ"):
        io.read_log(d, chunk_rows=64)


def test_gnss_ins_sim_directory_real_log_reads_with_header_units():
    log = io.read_log(DATA / "bosch")
    raw = np.loadtxt(DATA / "bosch" / "gyro-0.csv", delimiter=",", skiprows=1)
    assert len(log) == 1000 and log.kind == "rate"
    np.testing.assert_allclose(log.gyro, np.radians(raw), rtol=1e-15)
    assert log.lines[0] == 2  # line 1 is the header


# --- rates → increments --------------------------------------------------------------------


def test_cubic_rule_weights_and_exactness_on_cubics_irregular_times():
    t = np.cumsum(0.01 * (1 + 0.3 * RNG.uniform(-1, 1, size=30)))
    coef = RNG.normal(size=(4, 3))
    f = lambda s: sum(coef[m] * s[:, None] ** m for m in range(4))
    F = lambda s: sum(coef[m] * s[:, None] ** (m + 1) / (m + 1) for m in range(4))
    te, p, b = io.increments_from_rates(t, f(t), 2 * f(t))
    np.testing.assert_array_equal(te, t[1:])
    exact = F(t[1:]) - F(t[:-1])
    np.testing.assert_allclose(p, exact, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(b, 2 * exact, rtol=1e-11, atol=1e-15)
    # uniform spacing: h(-w0 + 13 w1 + 13 w2 - w3)/24 inside
    u = np.arange(8) * 0.5
    w = RNG.normal(size=(8, 3))
    _, pu, _ = io.increments_from_rates(u, w, w)
    np.testing.assert_allclose(pu[2], 0.5 * (-w[1] + 13 * w[2] + 13 * w[3] - w[4]) / 24, rtol=1e-13)


@pytest.mark.parametrize("rule, order", [("cubic", 5), ("trapezoid", 3)])
def test_rule_error_order_on_a_smooth_rate(rule, order):
    errs = []
    for h in (0.02, 0.01):
        t = np.arange(0, 1 + h / 2, h)
        w = np.stack([np.sin(3 * t), np.cos(2 * t), t * 0 + 1], 1)
        _, p, _ = io.increments_from_rates(t, w, w, rule)
        ex = np.stack(
            [
                (np.cos(3 * t[:-1]) - np.cos(3 * t[1:])) / 3,
                (np.sin(2 * t[1:]) - np.sin(2 * t[:-1])) / 2,
                np.diff(t),
            ],
            1,
        )
        errs.append(np.abs(p - ex)[5:-5].max())
    assert math.log2(errs[0] / errs[1]) == pytest.approx(order, abs=0.3)


def test_rectangular_rule_is_exact_for_interval_means():
    t = np.arange(0, 1.0001, 0.1)
    means = np.stack([np.sin(t[1:]), t[1:], t[1:] ** 2], 1)  # mean rate over (t_{j-1}, t_j]
    w = np.vstack([np.zeros((1, 3)), means])
    _, p, _ = io.increments_from_rates(t, w, w, "rectangular")
    np.testing.assert_allclose(p, means * 0.1, rtol=1e-14)


def test_streamed_conversion_equals_one_shot_for_any_split():
    t = np.cumsum(0.01 + 0.001 * RNG.uniform(size=97))
    w = RNG.normal(size=(97, 3))
    a = RNG.normal(size=(97, 3))
    one = io.increments_from_rates(t, w, a)
    for rule in io.RULES:
        one = io.increments_from_rates(t, w, a, rule)
        for cuts in ([1, 2, 3, 50], [4, 5, 96], sorted(RNG.choice(np.arange(1, 97), 9, False))):
            conv = io.RateConverter(rule)
            edges = [0, *cuts, 97]
            parts = [
                conv.push(io.ImuLog(t[a_:b_], w[a_:b_], a[a_:b_], "rate"), b_ == 97)
                for a_, b_ in zip(edges[:-1], edges[1:], strict=True)
            ]
            np.testing.assert_array_equal(np.concatenate([x.time for x in parts]), one[0])
            np.testing.assert_allclose(
                np.concatenate([x.gyro for x in parts]), one[1], rtol=0, atol=1e-15
            )


# --- chunked integration -------------------------------------------------------------------


def _csv_log(path, t, p, b):
    np.savetxt(
        path,
        np.column_stack([t, p, b]),
        fmt="%.17g",
        delimiter=",",
        comments="",
        header="time,theta_x,theta_y,theta_z,dv_x,dv_y,dv_z",
    )
    return path


@pytest.mark.slow
@pytest.mark.parametrize("spec", [(1, 1, 0, 0, -1), (3, 1, 0, 3, 2)])
def test_chunked_integration_equals_one_call_history_rows_included(tmp_path, spec):
    alg = dqnav.lebedev(*spec)
    n = alg.history + 3 * 37 * alg.k + 1  # one spare row: not a full step
    t, p, b = _increments(n)
    f = _csv_log(tmp_path / "log.csv", t, p, b)
    used = alg.history + alg.k * ((n - alg.history) // alg.k)
    one = dqnav.integrate(alg, jnp.asarray(p[:used]), jnp.asarray(b[:used]))
    # reader chunks of 7 and 1 rows split the log at arbitrary points; 5 steps per call
    # split it again (history rows carried); 1000 steps: one padded call
    for chunk_rows, chunk_steps in ((7, 5), (1, 5), (1000, 1000)):
        stats = {}
        rows = io.integrate_log_all(
            alg, io.open_log(f, chunk_rows=chunk_rows), chunk_steps=chunk_steps, stats=stats
        )
        assert stats["dropped_rows"] == n - used
        np.testing.assert_allclose(rows.attitude, one.attitude, rtol=0, atol=1e-14)
        np.testing.assert_allclose(rows.velocity_I, one.velocity_I, rtol=0, atol=1e-13)
        t_start = t[alg.history - 1] if alg.history else t[0] - (t[1] - t[0])
        assert rows.time[0] == pytest.approx(t_start, abs=1e-12)
        np.testing.assert_array_equal(rows.time[1:], t[alg.history + alg.k - 1 : used : alg.k])


def test_chunk_buffers_stay_bounded_on_a_long_log(tmp_path):
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    t, p, b = _increments(6000)
    f = _csv_log(tmp_path / "long.csv", t, p, b)
    sizes = []
    stats = {}
    n_out = 0
    for rows in io.integrate_log(
        alg,
        io.open_log(f, chunk_rows=100),
        chunk_steps=64,
        on_chunk=lambda p_, b_: sizes.append(p_.shape),
        stats=stats,
    ):
        n_out += len(rows.time)
    assert n_out == 6000  # initial row + 5999 steps (one history row)
    assert set(sizes) == {(1 + 64, 3)}  # every call the same shape: compiled once
    assert stats["calls"] == math.ceil(5999 / 64)
    assert stats["max_buffer_rows"] <= 100 + 64 + 1  # a reader chunk + a call's rows


def test_attitude_of_a_rate_log_matches_the_exact_motion(tmp_path):
    motion = dqnav.motions.coning_sculling(0.2, 2 * np.pi, 1.0, phase=0.3).relative(0.0)
    t = np.arange(0, 1.0 + 1e-9, 0.002)
    w, a = jax.jit(jax.vmap(lambda s: (motion.omega(s), motion.accel(s))))(jnp.asarray(t))
    w, a = np.asarray(w), np.asarray(a)
    f = tmp_path / "rates.csv"
    np.savetxt(
        f,
        np.column_stack([t, w, a]),
        fmt="%.17g",
        delimiter=",",
        comments="",
        header="time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z",
    )
    free = lambda: io.LogChecks(units_check=False)  # no gravity here: |a| ~ 1 m/s²
    rows = io.integrate_log_all(dqnav.lebedev(2, 1, 0, 2, 1), io.open_log(f), checks=free())
    assert rows.time[0] == 0 and rows.time[-1] == pytest.approx(1.0)
    exact = motion.theta(1.0)
    dq = dqnav.qmul(dqnav.qconj(exact.real), jnp.asarray(rows.attitude[-1]))
    cubic_error = float(jnp.linalg.norm(dqnav.log_rotation(dq)))
    assert cubic_error < 1e-8
    w_exact = dqnav.Trajectory(jax.tree_util.tree_map(lambda x: x[None], exact)).velocity_I[0]
    np.testing.assert_allclose(rows.velocity_I[-1], w_exact, atol=1e-8)
    # the rectangular rule on point samples (not interval means) is far less accurate
    rect = io.integrate_log_all(
        dqnav.lebedev(2, 1, 0, 2, 1), io.open_log(f), rule="rectangular", checks=free()
    )
    dq = dqnav.qmul(dqnav.qconj(exact.real), jnp.asarray(rect.attitude[-1]))
    assert float(jnp.linalg.norm(dqnav.log_rotation(dq))) > 100 * cubic_error


# --- the real recordings -------------------------------------------------------------------


@pytest.mark.parametrize("sensor", ["bosch", "nxp"])
def test_real_log_turn_heading_against_integral_of_z_rate_and_nearly_level(sensor):
    log = io.read_log(DATA / sensor)
    rows = io.integrate_log_all(dqnav.lebedev(2, 1, 0, 2, 1), io.open_log(DATA / sensor))
    rph = np.asarray(nav.quaternion_to_rph(rows.attitude))
    yaw = np.unwrap(rph[:, 2], period=360)
    # ∫ω_z dt by the trapezoid rule over the samples integrated (both from the data alone)
    end = np.searchsorted(log.time, rows.time[-1]) + 1
    z_turn = np.degrees(np.trapezoid(log.gyro[:end, 2], log.time[:end]))
    assert 340 < abs(z_turn) < 380  # one turn, as the recording's description says
    # a nearly level turn: heading change ≈ ∫ω_z within (1 - cos tilt)·360° + rule error
    assert yaw[-1] == pytest.approx(z_turn, abs=0.15)
    assert np.abs(rph[:, :2]).max() < 3.0  # roll and pitch relative to the start stay small
    # W_I: the specific force at rest integrates to ≈ g·T upwards (-z of the level start frame)
    T = rows.time[-1] - rows.time[0]
    g_mean = np.median(np.linalg.norm(log.accel, axis=1))
    assert rows.velocity_I[-1, 2] == pytest.approx(-g_mean * T, rel=3e-3)
    assert np.linalg.norm(rows.velocity_I[-1, :2]) < 0.03 * g_mean * T


# --- interop -------------------------------------------------------------------------------


@pytest.mark.both_modes
def test_scipy_rotation_round_trip_and_same_matrix():
    q = RNG.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r = io.to_scipy_rotation(q)
    np.testing.assert_allclose(
        r.as_matrix(), np.asarray(dqnav.quat_to_matrix(jnp.asarray(q))), atol=1e-6
    )
    back = io.from_scipy_rotation(r)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1, atol=1e-12)


def test_pyins_attitude_tables_both_ways_match_pyins_own_matrices():
    pd = pytest.importorskip("pandas")
    from pyins import transform

    rph = np.column_stack(
        [RNG.uniform(-170, 170, 20), RNG.uniform(-80, 80, 20), RNG.uniform(-179, 179, 20)]
    )
    df = pd.DataFrame(
        rph, index=pd.Index(np.arange(20) * 0.1, name="time"), columns=["roll", "pitch", "heading"]
    )
    t, q = io.from_pyins_attitude(df)
    np.testing.assert_array_equal(t, df.index.to_numpy())
    np.testing.assert_allclose(
        np.asarray(dqnav.quat_to_matrix(jnp.asarray(q))), transform.mat_from_rph(rph), atol=1e-12
    )
    back = io.to_pyins_attitude(t, q)
    assert list(back.columns) == ["roll", "pitch", "heading"] and back.index.name == "time"
    np.testing.assert_allclose(back.to_numpy(), rph, atol=1e-9)
    with pytest.raises(ValueError, match="roll, pitch, heading"):
        io.from_pyins_attitude(df[["roll", "pitch"]])


@pytest.mark.both_modes
def test_streamed_integration_in_the_default_float_equals_one_call(tmp_path):
    dtype = jnp.result_type(float)
    eps = float(jnp.finfo(dtype).eps)
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    t, p, b = _increments(41)
    f = _csv_log(tmp_path / "log.csv", t, p, b)
    one = dqnav.integrate(alg, jnp.asarray(p, dtype), jnp.asarray(b, dtype))
    rows = io.integrate_log_all(alg, io.open_log(f, chunk_rows=9), chunk_steps=7)
    np.testing.assert_allclose(rows.attitude, one.attitude, rtol=0, atol=20 * eps)
    np.testing.assert_allclose(rows.velocity_I, one.velocity_I, rtol=0, atol=200 * eps)


def test_windows_line_ends_and_a_byte_order_mark(tmp_path):
    t, p, b = _increments(12)
    body = "\r\n".join(",".join(repr(float(x)) for x in row) for row in np.column_stack([t, p, b]))
    f = tmp_path / "kf.txt"
    f.write_bytes(("\ufeff" + body + "\r\n").encode("utf-8"))
    log = io.read_log(f)
    np.testing.assert_array_equal(log.time, t)
    g = tmp_path / "pyins.csv"
    g.write_bytes(("\ufefftime,theta_x,theta_y,theta_z,dv_x,dv_y,dv_z\r\n" + body).encode())
    np.testing.assert_array_equal(io.read_log(g).accel, b)


_FIELD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "abc", "1e400", "--1", "0x10", "1,2", " ", "#", "nan", "\x00", "é"]),
)
_LINE = st.lists(_FIELD, min_size=0, max_size=9).map(",".join)


@settings(max_examples=60, deadline=None)
@given(lines=st.lists(_LINE, max_size=12), header=st.booleans(), cut=st.integers(0, 40))
def test_arbitrary_text_is_read_or_refused_with_a_log_error_never_another_exception(
    tmp_path_factory, lines, header, cut
):
    f = tmp_path_factory.mktemp("fuzz") / "log.csv"
    head = "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z"
    text = "\n".join(([head] if header else []) + lines)
    f.write_bytes(text.encode("utf-8")[: len(text.encode("utf-8")) - cut])
    try:
        log = io.read_log(f, rule="cubic")
    except io.LogError as e:
        assert str(f) in str(e) and "\n" not in str(e)
    else:
        assert np.all(np.isfinite(log.gyro)) and np.all(np.diff(log.time) > 0)
