"""Bad files through the command line, one test per case: one line on stderr naming the file,
the line and the problem, exit status 2, and no output file written or left half-written."""

import os

import numpy as np
import pytest
from helpers import rate_rows, write_log

from dqnav.cli import main


def _run(capsys, tmp_path, argv, out_name="out.csv", existing=None):
    out = tmp_path / out_name
    if existing is not None:
        out.write_text(existing)
    rc = main([*argv, "--out", str(out), "--no-cache"])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [s for s in err.splitlines() if s.strip()]
    assert len(lines) == 1, err
    if existing is None:
        assert not out.exists()
    else:
        assert out.read_text() == existing  # left as it was
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".part")]  # no temp file left
    return lines[0]


def test_wrong_column_count(tmp_path, capsys):
    rows = rate_rows()
    rows[3] = rows[3].rsplit(",", 1)[0]  # 6 fields on file line 5
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:5:" in msg and "6 fields, expected 7" in msg


def test_non_numeric_field(tmp_path, capsys):
    rows = rate_rows()
    rows[2] = rows[2].replace("-0.02", "abc", 1)
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:4:" in msg and "gyro_y" in msg and "'abc' is not a number" in msg


def test_empty_file(tmp_path, capsys):
    f = tmp_path / "empty.csv"
    f.write_bytes(b"")
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert str(f) in msg and "empty" in msg


def test_header_without_data(tmp_path, capsys):
    f = write_log(tmp_path, [])
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert str(f) in msg and "no data rows" in msg


def test_truncated_file(tmp_path, capsys):
    f = write_log(tmp_path, rate_rows())
    data = f.read_bytes()
    f.write_bytes(data[: len(data) - 25])  # cut inside the last line
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:31:" in msg and "truncated" in msg


def test_binary_garbage(tmp_path, capsys):
    f = tmp_path / "garbage.csv"
    f.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8)))
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert str(f) in msg and "binary data" in msg


def test_garbage_named_npz(tmp_path, capsys):
    f = tmp_path / "log.npz"
    f.write_text("not a zip archive\n")
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert str(f) in msg and "not an NPZ archive" in msg


def test_non_monotonic_time(tmp_path, capsys):
    rows = rate_rows()
    rows[10], rows[11] = rows[11], rows[10]  # file lines 12, 13
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:13:" in msg and "is before the previous row's" in msg and "line 12" in msg


def test_duplicated_timestamp(tmp_path, capsys):
    rows = rate_rows()
    rows[7] = rows[6]
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:9:" in msg and "repeats" in msg


def test_gap_in_the_samples(tmp_path, capsys):
    rows = rate_rows()
    del rows[10:15]  # 5 samples missing before file line 12
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:12:" in msg and "gap" in msg and "--max-gap" in msg


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_value(tmp_path, capsys, bad):
    rows = rate_rows()
    fields = rows[8].split(",")
    fields[5] = bad  # accel_y on file line 10
    rows[8] = ",".join(fields)
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:10:" in msg and "accel_y" in msg and "finite" in msg


def test_degrees_read_as_radians(tmp_path, capsys):
    rows = rate_rows()
    fields = rows[15].split(",")
    fields[3] = "120.0"  # a 120 deg/s turn rate in a rad/s column, file line 17
    rows[15] = ",".join(fields)
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert f"{f}:17:" in msg and "--gyro-units deg/s" in msg


def test_g_read_as_metres_per_second_squared(tmp_path, capsys):
    rows = [r.replace("-9.8", "-1.0") for r in rate_rows()]
    f = write_log(tmp_path, rows)
    msg = _run(capsys, tmp_path, ["attitude", str(f)])
    assert str(f) in msg and "--accel-units g" in msg


def test_error_late_in_a_long_log_leaves_the_existing_output_untouched(tmp_path, capsys):
    rows = rate_rows(3000)
    rows[2500] = rows[2500].replace("-9.8", "nan")  # file line 2502, after many chunks
    f = write_log(tmp_path, rows)
    msg = _run(
        capsys,
        tmp_path,
        ["attitude", str(f), "--chunk-steps", "64"],
        existing="an earlier result\n",
    )
    assert f"{f}:2502:" in msg and "accel_z is nan" in msg


def test_missing_file(tmp_path, capsys):
    msg = _run(capsys, tmp_path, ["attitude", str(tmp_path / "nope.csv")])
    assert "nope.csv" in msg and "no such file" in msg


def test_missing_initial_state(tmp_path, capsys):
    f = write_log(tmp_path, rate_rows())
    msg = _run(capsys, tmp_path, ["navigate", str(f)])
    assert "--initial" in msg and "required" in msg


def test_malformed_initial_state(tmp_path, capsys):
    f = write_log(tmp_path, rate_rows())
    msg = _run(capsys, tmp_path, ["navigate", str(f), "--initial", "45,7,100,0,0,0,0,0"])
    assert "--initial" in msg and "9 comma-separated numbers" in msg and "got 8" in msg


def test_bad_algorithm_spec(tmp_path, capsys):
    f = write_log(tmp_path, rate_rows())
    msg = _run(capsys, tmp_path, ["attitude", str(f), "--algorithm", "lebedev:2,1,0,1,0"])
    assert "--algorithm 'lebedev:2,1,0,1,0'" in msg and "mu_1 = 0" in msg


def test_kf_gins_file_with_a_header_line_in_the_middle(tmp_path, capsys):
    t = 0.005 * np.arange(1, 21)
    rows = [f"{float(x)!r} 1e-5 2e-5 3e-5 1e-4 0 -0.049" for x in 431000 + t]
    rows[12] = "GPS_SOW dtheta_x dtheta_y dtheta_z dv_x dv_y dv_z"
    f = write_log(tmp_path, rows, name="imu.txt", header=False)
    msg = _run(capsys, tmp_path, ["attitude", str(f), "--format", "kf-gins"])
    assert f"{f}:13:" in msg and "'GPS_SOW' is not a number" in msg


@pytest.mark.parametrize(
    "option, value, words",
    [
        ("--out", "result.txt", "must end in .csv or .npz"),
        ("--out", "missing_dir/out.csv", "does not exist"),
        ("--plot", "plot.jpg", "must end in .png"),
    ],
)
def test_unusable_output_paths_are_refused_before_any_work(
    tmp_path, capsys, monkeypatch, option, value, words
):
    monkeypatch.chdir(tmp_path)
    f = write_log(tmp_path, rate_rows())
    assert main(["attitude", str(f), option, value, "--no-cache"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and option in err and words in err
    assert sorted(os.listdir(tmp_path)) == ["log.csv"]


def test_navigate_refuses_irregular_sampling(tmp_path, capsys):
    t = 0.01 * np.arange(1, 31)
    t[20:] += 0.004  # one interval of 14 ms among 10 ms ones (file line 21)
    rows = [f"{float(x)!r} 1e-6 0 0 0 0 -0.098" for x in t]
    f = write_log(tmp_path, rows, name="imu.txt", header=False)
    msg = _run(capsys, tmp_path, ["navigate", str(f), "--initial", "45,7,100,0,0,0,0,0,0"])
    assert f"{f}:21:" in msg and "uniform sampling" in msg


@pytest.fixture
def small_reads(monkeypatch):
    """The command line's reader in chunks of 500 rows: errors late in a log come after
    output rows were already streamed to the temporary file."""
    from dqnav.cli import _common

    opener = _common.open_reader
    monkeypatch.setattr(_common, "open_reader", lambda args: opener(args, chunk_rows=500))


@pytest.mark.slow
def test_navigate_error_late_in_a_streamed_log_leaves_the_output_untouched(
    tmp_path, capsys, small_reads
):
    rows = rate_rows(3000)
    rows[2500] = rows[2500].replace("-9.8", "nan")  # file line 2502, in the sixth read
    f = write_log(tmp_path, rows)
    argv = ["navigate", str(f), "--initial", "45,7,100,0,0,0,0,0,0", "--chunk-steps", "64"]
    msg = _run(capsys, tmp_path, argv, existing="an earlier result\n")
    assert f"{f}:2502:" in msg and "accel_z is nan" in msg


def test_navigate_irregular_interval_late_in_a_streamed_log(tmp_path, capsys, small_reads):
    t = 0.01 * np.arange(1, 3001)
    t[2000:] += 0.004  # one interval of 14 ms (file line 2001), after four reads of 500 rows
    rows = [f"{float(x)!r} 1e-6 0 0 0 0 -0.098" for x in t]
    f = write_log(tmp_path, rows, name="imu.txt", header=False)
    argv = ["navigate", str(f), "--initial", "45,7,100,0,0,0,0,0,0", "--chunk-steps", "64"]
    msg = _run(capsys, tmp_path, argv)
    assert f"{f}:2001:" in msg and "uniform sampling" in msg
