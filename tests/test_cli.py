"""The command line: the default job, each subcommand on data with known answers, the
persistent compilation cache, issue 15's edge cases, and README's examples."""

import argparse
import io
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import BOSCH, ROOT, rest_log

from dqnav.cli import COMMANDS, main
from dqnav.cli._demo import DEFAULT_ALGORITHMS

README = ROOT / "README.md"


def _table(path):
    """(comment lines, header, values) of a CSV written by the command line."""
    lines = pathlib.Path(path).read_text().splitlines()
    comments = [s for s in lines if s.startswith("#")]
    body = [s for s in lines if not s.startswith("#")]
    values = np.array([[float(x) for x in s.split(",")] for s in body[1:]])
    return comments, body[0].split(","), values


@pytest.mark.slow
def test_default_job_prints_an_accuracy_table_with_the_promised_orders(capsys):
    assert main(["--steps", "50", "100", "--no-cache"]) == 0
    out = capsys.readouterr().out
    table = {}
    for line in out.splitlines():
        for name in DEFAULT_ALGORITHMS:
            if line.startswith(name):
                cols = line[len(name) :].split()  # N, H, attitude, dW_I, dW_E[, order]
                table[name, int(cols[0])] = [float(c) for c in cols[1:]]
    assert len(table) == 2 * len(DEFAULT_ALGORITHMS)
    # attitude error over a fixed time under coning + sculling: uncompensated ~H², the
    # third-order structures ~H⁴ here (their h⁴ per-step term averages out over the cone)
    assert abs(table["uncompensated k=1", 100][-1] - 2) < 0.1
    assert abs(table["lebedev k=2 (1,0,2,1)", 100][-1] - 4) < 0.1
    assert table["lebedev k=2 (1,0,2,1)", 100][1] < 1e-7 < table["uncompensated k=1", 100][1]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(capsys, command):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert f"usage: dqnav {command}" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--duration", "nan"], "--duration: 'nan' is not a finite number"),
        (["--accel", "inf"], "--accel: 'inf' is not a finite number"),
        (["--half-angle=-inf"], "--half-angle: '-inf' is not a finite number"),
        (["--steps", "0"], "'0' is not a positive integer"),
        (["--steps", "1000000000"], "more than the built-in job's limit of 1000000"),
    ],
)
def test_default_job_refuses_bad_values_in_one_line(capsys, argv, words):
    assert main([*argv, "--no-cache"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("dqnav demo: error:") and words in err


def test_huge_step_count_is_refused_by_the_process_not_aborted():
    """issue 15: ``python -m dqnav --steps 1000000000`` aborted with status 134."""
    proc = subprocess.run(
        [sys.executable, "-m", "dqnav", "--steps", "1000000000"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_attitude_of_the_real_log_by_the_console_script_uses_the_compilation_cache(tmp_path):
    """Two runs as a user runs them; the second compiles nothing (all cache hits)."""
    cache = tmp_path / "cache"
    env = dict(os.environ, DQNAV_CACHE_DIR=str(cache), DQNAV_CACHE_REPORT="1")
    outs = []
    for run in range(2):
        out = tmp_path / f"out{run}.csv"
        proc = subprocess.run(
            [sys.executable, "-m", "dqnav", "attitude", str(BOSCH), "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr
        assert "it/s" not in proc.stderr and "%|" not in proc.stderr  # no bar: not a terminal
        m = re.search(r"dqnav cache: (\d+) hits, (\d+) misses", proc.stderr)
        assert m, proc.stderr
        outs.append((int(m.group(1)), int(m.group(2)), out))
        if run == 0:
            assert any(cache.iterdir())  # populated
    (_, miss0, out0), (hits1, miss1, out1) = outs
    assert miss0 > 0 and hits1 >= miss0 and miss1 == 0
    assert out0.read_text() == out1.read_text()


def test_attitude_command_output_columns_conventions_and_plot(tmp_path, capsys):
    out, png = tmp_path / "att.csv", tmp_path / "att.png"
    assert (
        main(
            ["attitude", str(BOSCH), "--out", str(out), "--plot", str(png), "--quiet", "--no-cache"]
        )
        == 0
    )
    stdout = capsys.readouterr().out
    comments, header, v = _table(out)
    assert header == ["time", "qw", "qx", "qy", "qz", "wx", "wy", "wz"]
    text = " ".join(comments)
    for words in (
        "scalar first",
        "x forward, y right, z down",
        "end of each computation step",
        "specific force",
    ):
        assert words in text
    np.testing.assert_array_equal(v[0], [0, 1, 0, 0, 0, 0, 0, 0])  # initial state at t0
    np.testing.assert_allclose(np.diff(v[:, 0]), 0.02, rtol=1e-9)  # k = 2 steps of 10 ms
    np.testing.assert_allclose(np.linalg.norm(v[:, 1:5], axis=1), 1, atol=1e-12)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "499 steps" in stdout and f"wrote {out}" in stdout


def test_npz_output_and_npz_input_round_trip(tmp_path, capsys):
    t = 0.01 * np.arange(1, 41)
    p = np.tile([1e-4, 0, 2e-3], (40, 1))  # constant rate about z: exact rotation
    b = np.tile([0, 0, -0.098], (40, 1))
    src = tmp_path / "in.npz"
    np.savez(src, time=t, theta=p, dv=b)
    out = tmp_path / "out.npz"
    assert (
        main(
            [
                "attitude",
                str(src),
                "--out",
                str(out),
                "--no-cache",
                "--algorithm",
                "uncompensated:1",
            ]
        )
        == 0
    )
    z = np.load(out)
    assert z["time"][0] == pytest.approx(0.0) and len(z["time"]) == 41
    angle = 2 * np.arctan2(np.hypot(z["qx"], np.hypot(z["qy"], z["qz"])), z["qw"])
    np.testing.assert_allclose(angle[-1], 40 * np.linalg.norm(p[0]), rtol=1e-12)
    assert "scalar first" in " ".join(z["comments"])


@pytest.mark.slow
def test_navigate_a_body_at_rest_stays_put_and_reports_reference_errors(tmp_path, capsys):
    log = rest_log(tmp_path / "rest.txt")
    ref = tmp_path / "ref.csv"
    ref.write_text(
        "time,lat,lon,alt,VN,VE,VD,roll,pitch,heading\n"
        + "".join(f"{86400 + s},45,7,100,0,0,0,0,0,0\n" for s in (1.0, 5.0, 10.0))
    )
    out, png = tmp_path / "nav.csv", tmp_path / "nav.png"
    assert (
        main(
            [
                "navigate",
                str(log),
                "--initial",
                "45,7,100,0,0,0,0,0,0",
                "--out",
                str(out),
                "--reference",
                str(ref),
                "--plot",
                str(png),
                "--no-cache",
            ]
        )
        == 0
    )
    stdout = capsys.readouterr().out
    comments, header, v = _table(out)
    assert header == [
        "time",
        "lat",
        "lon",
        "alt",
        "vn",
        "ve",
        "vd",
        "roll",
        "pitch",
        "heading",
        "qw",
        "qx",
        "qy",
        "qz",
    ]
    assert v[0, 0] == pytest.approx(86400.0)  # first row's time minus its interval
    assert v[-1, 0] == pytest.approx(86410.0)
    np.testing.assert_allclose(v[:, 1:4], [[45, 7, 100]] * len(v), atol=1e-7)  # ~1 cm
    np.testing.assert_allclose(v[:, 4:10], 0, atol=1e-7)
    assert "| north | m |" in stdout and png.exists()
    north = next(s for s in stdout.splitlines() if s.startswith("| north"))
    assert abs(float(north.split("|")[4])) < 1e-3  # max |error| in metres


@pytest.mark.slow
def test_evaluate_on_the_built_in_motion_and_against_a_reference(tmp_path, capsys):
    assert (
        main(
            [
                "evaluate",
                "--algorithm",
                "lebedev:2,1,0,2,1",
                "--steps",
                "50",
                "100",
                "--plot",
                str(tmp_path / "orders.png"),
                "--no-cache",
            ]
        )
        == 0
    )
    assert (tmp_path / "orders.png").stat().st_size > 5000
    out = capsys.readouterr().out
    row = next(s for s in out.splitlines() if s.startswith("lebedev:2,1,0,2,1") and " 100 " in s)
    assert float(row.split()[-1]) == pytest.approx(4, abs=0.1)  # the measured order
    ref = tmp_path / "ref.csv"
    assert main(["attitude", str(BOSCH), "--out", str(ref), "--quiet", "--no-cache"]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "evaluate",
                str(BOSCH),
                "--reference",
                str(ref),
                "--algorithm",
                "lebedev:2,1,0,2,1",
                "--algorithm",
                "uncompensated:2",
                "--out",
                str(tmp_path / "errors.csv"),
                "--no-cache",
            ]
        )
        == 0
    )
    lines = {
        s.split("|")[1].strip(): s
        for s in capsys.readouterr().out.splitlines()
        if s.startswith("| ") and "|---" not in s
    }
    same = lines["lebedev:2,1,0,2,1"].split("|")
    assert int(same[2]) == 500 and float(same[3]) < 1e-12  # itself: no error
    other = float(lines["uncompensated:2"].split("|")[3])
    assert 1e-9 < other < 1e-2  # no coning correction: a visible but small difference
    _, header, v = _table(tmp_path / "errors.csv")
    assert header[:3] == ["algorithm", "rows", "max_attitude_error"]
    np.testing.assert_allclose(v[:, 2], [float(same[3]), other], rtol=1e-3)


def test_table_of_lebedev_structures_exact_values(tmp_path, capsys):
    out = tmp_path / "table.csv"
    assert main(["table", "--k", "1", "2", "--out", str(out), "--no-cache"]) == 0
    md = capsys.readouterr().out
    assert md.startswith("| k | I | i | J | j | xi |")
    rows = {tuple(r[:5]): r for r in (s.split(",") for s in out.read_text().splitlines()[1:])}
    assert rows["1", "1", "0", "0", "-1"][5:] == ["1/12", "2", "0", "-1/24"]  # (2.5): -h⁴/24
    assert rows["2", "1", "0", "2", "1"][5] == "2/3" and rows["2", "1", "0", "2", "1"][8] == "0"


@pytest.mark.slow
def test_derive_recovers_millers_coefficients(tmp_path, capsys):
    out = tmp_path / "coef.csv"
    assert (
        main(["derive", "miller", "--objective", "polynomial", "--out", str(out), "--no-cache"])
        == 0
    )
    rows = [s.split(",") for s in out.read_text().splitlines()[1:]]
    assert [r[2] for r in rows] == ["33/80", "57/80"]


@pytest.mark.slow
def test_readme_examples_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks
    namespace = {}
    exec(compile("\n".join(blocks), str(README), "exec"), namespace)
    traj, motion = namespace["traj"], namespace["motion"]
    np.testing.assert_allclose(traj.attitude[-1], motion.attitude(2.0), atol=1e-8)
    np.testing.assert_allclose(traj.velocity_I[-1], motion.velocity_I(2.0), atol=1e-8)
    assert [str(c) for c in namespace["r"].exact] == ["33/80", "57/80"]
    assert namespace["alg"].order() == 5  # README: the h⁴ term of (2.5) vanishes
    assert "δφ  h^4: -1/24 ω × ω̈" in str(namespace["terms"])  # README's (2.5), k = 1


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize(
    "tty, quiet, shown", [(True, False, True), (True, True, False), (False, False, False)]
)
def test_progress_bar_only_on_a_terminal_and_not_with_quiet(monkeypatch, tty, quiet, shown):
    from dqnav.cli import _common

    stream = _Terminal() if tty else io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    args = argparse.Namespace(quiet=quiet, command="attitude")
    with _common.progress_bar(args, 1000, "B") as bar:
        bar.update(500)
        bar.refresh()
    assert ("500" in stream.getvalue()) == shown, stream.getvalue()


def test_a_bad_file_as_a_user_runs_it(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n"
        "0,0,0,0,0,0,-9.8\n0.01,0,nan,0,0,0,-9.8\n"
    )
    out = tmp_path / "out.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "dqnav", "attitude", str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"dqnav attitude: error: {bad}:3: gyro_y is nan: every value must be finite"
    )
    assert not out.exists() and proc.stdout == ""


def test_plot_points_of_a_long_run_stay_bounded_and_evenly_spaced():
    from dqnav.cli._attitude import Decimated as _Decimated

    d = _Decimated(100)
    rows = np.arange(100_000, dtype=np.float64)[:, None]
    for i in range(0, len(rows), 777):
        d.add(rows[i : i + 777])
    kept = d.rows(rows[-1])
    assert 100 <= len(kept) <= 201 and kept[-1, 0] == rows[-1, 0]
    assert len(np.unique(np.diff(kept[:-1, 0]))) == 1  # every s-th row


def test_other_column_names_and_units_by_option_give_the_same_result(tmp_path, capsys):
    t = np.arange(201) * 0.005
    w = np.column_stack([0.3 * np.sin(5 * t), 0.2 * np.cos(3 * t), 0.5 + 0 * t])  # rad/s
    a = np.column_stack([0.1 * t, 0 * t, -9.8 + 0 * t])  # m/s²
    si = tmp_path / "si.csv"
    np.savetxt(
        si,
        np.column_stack([t, w, a]),
        fmt="%.17g",
        delimiter=",",
        comments="",
        header="time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z",
    )
    other = tmp_path / "other.txt"
    np.savetxt(
        other,
        np.column_stack([np.degrees(w), a / 9.80665, t]),
        fmt="%.17g",
        delimiter="\t",
        comments="",
        header="wx\twy\twz\tfx\tfy\tfz\tstamp",
    )
    cols = "time=stamp,gyro_x=wx,gyro_y=wy,gyro_z=wz,accel_x=fx,accel_y=fy,accel_z=fz"
    outs = []
    for argv in (
        ["attitude", str(si)],
        [
            "attitude",
            str(other),
            "--format",
            "csv",
            "--columns",
            cols,
            "--gyro-units",
            "deg/s",
            "--accel-units",
            "g",
        ],
    ):
        outs.append(tmp_path / f"out{len(outs)}.csv")
        assert main([*argv, "--out", str(outs[-1]), "--quiet", "--no-cache"]) == 0
    capsys.readouterr()
    np.testing.assert_allclose(_table(outs[1])[2], _table(outs[0])[2], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_navigate_streamed_in_small_chunks_equals_the_one_shot_library_call(
    tmp_path, capsys, monkeypatch
):
    """`dqnav navigate` streams (the file read 13 rows at a time, integration calls of 23
    steps, gravitation intervals of 5: seams inside them) and writes what one call of
    dqnav.nav.navigate on the whole log gives, to rounding: 64 eps of position (a, in degrees
    and metres), velocity (ω a) and attitude (rad); the row times are the log's own."""
    import jax.numpy as jnp

    import dqnav
    from dqnav import io, nav
    from dqnav.cli import _common

    opener = _common.open_reader
    monkeypatch.setattr(_common, "open_reader", lambda args: opener(args, chunk_rows=13))

    out = tmp_path / "nav.csv"
    initial = "30,120,50,1,2,0,1,2,30"
    argv = ["navigate", str(BOSCH), "--initial", initial, "--out", str(out), "--quiet"]
    assert main([*argv, "--chunk-steps", "23", "--no-cache"]) == 0
    capsys.readouterr()
    _, _, got = _table(out)

    log = io.read_log(BOSCH, rule="cubic")
    alg = dqnav.lebedev(2, 1, 0, 2, 1)  # the default
    used = (len(log) // 2) * 2
    x0 = nav.initial_state(30, 120, 50, velocity_ned=jnp.asarray([1.0, 2, 0]), rph=[1.0, 2, 30])
    tr = nav.navigate(alg, log.gyro[:used], log.accel[:used], float(np.median(log.dt)), x0)
    want = np.column_stack([tr.lat, tr.lon, tr.alt, tr.velocity_ned, tr.rph, tr.quaternion]).astype(
        np.float64
    )
    assert got.shape == (used // 2 + 1, 14)
    np.testing.assert_allclose(got[1:, 0], log.time[1:used:2], rtol=0, atol=0)
    eps, a = np.finfo(np.float64).eps, 6.378e6
    deg = 64 * eps * 180 / np.pi
    atol = [deg, deg, 64 * eps * a] + [64 * eps * 7.3e-5 * a] * 3 + [deg] * 3 + [64 * eps] * 4
    excess = np.abs(got[:, 1:] - want) / np.array(atol)
    assert excess.max() <= 1, np.unravel_index(np.argmax(excess), excess.shape)
    assert np.ptp(got[:, 9]) > 300  # the log's one turn: the test sees a real motion


def test_evaluate_interpolates_the_output_to_a_reference_at_another_rate(tmp_path, capsys):
    """A 100 Hz rate log of a constant 0.5 rad/s turn about z under a constant specific force
    along z, against its exact attitude q = (cos ωt/2, 0, 0, sin ωt/2) and W_I = f t sampled at
    30 Hz (mostly between the 50 Hz computation steps): slerp and linear W_I are exact for
    this motion, so the errors are rounding; matching step times only would compare 19 of
    the 59 reference rows."""
    w, f = 0.5, -9.8
    t = 0.01 * np.arange(201)
    log = tmp_path / "turn.csv"
    rows = [f"{float(x)!r},0,0,{w},0,0,{f}" for x in t]
    log.write_text("time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n" + "\n".join(rows) + "\n")
    tr = [float(x) for x in np.arange(1, 60) / 30.0]
    ref = tmp_path / "ref.csv"
    ref.write_text(
        "time,qw,qx,qy,qz,wx,wy,wz\n"
        + "".join(
            f"{x!r},{float(np.cos(w * x / 2))!r},0,0,{float(np.sin(w * x / 2))!r},0,0,{f * x!r}\n"
            for x in tr
        )
    )
    argv = ["evaluate", str(log), "--reference", str(ref), "--algorithm", "lebedev2"]
    assert main([*argv, "--no-cache"]) == 0
    row = next(s for s in capsys.readouterr().out.splitlines() if s.startswith("| lebedev2"))
    cells = [x.strip() for x in row.split("|")[1:-1]]
    assert int(cells[1]) == len(tr)  # every reference time within the 2 s run
    assert float(cells[2]) < 1e-13 and float(cells[4]) < 1e-12  # rad; m/s of ~20 m/s


def test_navigate_reference_errors_gathered_piece_by_piece_equal_the_whole_tables(tmp_path):
    """The --reference errors of a streamed run: pieces cut anywhere (a reference time on a
    seam counted once) give the same rows as the whole table, heading wrapped across ±180."""
    from dqnav import nav
    from dqnav.cli._nav_report import Reference as _Reference

    t = 0.02 * np.arange(60)
    table = np.zeros((60, 14))
    table[:, 0] = t
    table[:, 1], table[:, 2], table[:, 3] = 45 + 1e-5 * t, 7 - 2e-5 * t, 100 + t
    table[:, 4:7] = [1.0, -2.0, 0.5]
    table[:, 9] = (170 + 200 * t + 180) % 360 - 180  # heading through ±180
    ref = tmp_path / "ref.csv"
    times = [0.0, 0.1, 0.2, 0.33, 0.4, 0.555, 1.0, 1.18, 2.0]  # 0.2, 0.4: on seams below
    ref.write_text(
        "time,lat,lon,alt,vn,ve,vd,heading\n"
        + "".join(f"{s},45,7,100,1,-2,0.5,{(170 + 200 * s + 180) % 360 - 180}\n" for s in times)
    )
    earth = nav.Earth()
    whole = _Reference(str(ref), earth)
    whole.add(table)
    pieces = _Reference(str(ref), earth)
    for a, b in [(0, 1), (1, 11), (11, 21), (21, 22), (22, 60)]:  # rows 10, 20: t = 0.2, 0.4
        pieces.add(table[a:b])
    e1, e2 = whole.errors(), pieces.errors()
    assert list(e1) == list(e2) and len(e1["time"]) == len(times) - 1  # 2.0 is after the run
    for k in e1:
        np.testing.assert_allclose(e2[k], e1[k], rtol=0, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(e1["heading"], 0, atol=1e-9)
    np.testing.assert_allclose(e1["down"], -np.array(times[:-1]), rtol=1e-12)


def test_navigate_row_times_are_the_logs_and_are_dropped_once_written():
    """Each output row's time is its step's last row time (the initial state's: the end of
    the past-data rows), and the rows' times are held only until their row is out."""
    from dqnav.cli._navigate import _Times
    from dqnav.io import ImuLog

    k, hist = 2, 2
    t = 0.01 * np.arange(1, 200)
    times = _Times(k, hist)
    first = ImuLog(t[:7], np.zeros((7, 3)), np.zeros((7, 3)), "increment")
    times.start(first)
    got, held = [], []
    for a in range(0, 199, 7):
        times.add(t[a : a + 7])
        done = (len(t[: a + 7]) - hist) // k  # steps whose rows are in; output lags one
        n = done - times.next_step
        if n > 0:
            got.append(times.take(n))
        held.append(len(times.rows))
    got = np.concatenate(got)
    steps = np.arange(len(got))
    want = np.where(steps == 0, t[hist - 1], t[np.maximum(hist + k * steps - 1, 0)])
    np.testing.assert_array_equal(got, want)
    assert len(got) == (len(t) - hist) // k and max(held) <= 7 + 2 * k
