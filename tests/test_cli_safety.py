"""Issue 26, a user's files are never destroyed: one test per case (1, 2, 3, 6, 7, 10, 11).

Every command refuses an output that is one of its inputs, in any spelling; a termination
signal leaves no partial file; outputs get the user's umask and a replaced file keeps its
mode; ``derive`` refuses what it cannot allocate; a line without a newline is refused with
bounded memory; nothing non-finite is written and reference tables are value-checked; quiet
means quiet, and errors name the user's paths.
"""

import os
import pathlib
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest
from helpers import BOSCH, HEADER, ROOT, rate_rows, rest_log, write_log

from dqnav.cli import main

INITIAL = "45,7,100,0,0,0,0,0,0"


def _one_line_error(capsys, argv):
    rc = main([*argv, "--no-cache"])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [s for s in err.splitlines() if s.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _no_partial_files(directory):
    return not [p for p in os.listdir(directory) if p.endswith(".part")]


# ---- case 1: an --out that is an input is refused, the input intact -------------------------


def _files(tmp_path):
    log = write_log(tmp_path, rate_rows(), name="log.csv")
    nav_log = rest_log(tmp_path / "rest.txt", n=20)
    nav_ref = tmp_path / "navref.csv"
    nav_ref.write_text("time,lat,lon,alt\n86400.05,45,7,100\n86400.1,45,7,100\n")
    att_ref = tmp_path / "attref.csv"
    att_ref.write_text("time,qw,qx,qy,qz\n0.05,1,0,0,0\n0.1,1,0,0,0\n")
    return log, nav_log, nav_ref, att_ref


# (command argv with {log}, {navlog}, {navref}, {attref} placeholders, the input to target)
COMMAND_INPUTS = [
    (["attitude", "{log}"], "log"),
    (["navigate", "{navlog}", "--initial", INITIAL], "navlog"),
    (["navigate", "{navlog}", "--initial", INITIAL, "--reference", "{navref}"], "navref"),
    (["evaluate", "{log}", "--reference", "{attref}"], "log"),
    (["evaluate", "{log}", "--reference", "{attref}"], "attref"),
]
SPELLINGS = ["same", "dot-slash", "out-is-symlink", "log-is-symlink", "hard-link", "relative"]


@pytest.mark.parametrize("argv, target", COMMAND_INPUTS)
@pytest.mark.parametrize("spelling", SPELLINGS)
def test_case1_an_output_resolving_to_an_input_is_refused(
    tmp_path, capsys, monkeypatch, argv, target, spelling
):
    monkeypatch.chdir(tmp_path)
    log, nav_log, nav_ref, att_ref = _files(tmp_path)
    paths = {"log": log, "navlog": nav_log, "navref": nav_ref, "attref": att_ref}
    victim = paths[target]
    out = str(victim)
    if spelling == "dot-slash":
        out = "./" + victim.name
    elif spelling == "relative":
        (tmp_path / "sub").mkdir()
        out = os.path.join("sub", "..", victim.name)
    elif spelling == "out-is-symlink":  # --out names a link to the input
        out = str(tmp_path / "link.csv")
        os.symlink(victim, out)
    elif spelling == "log-is-symlink":  # the input given through a link, --out the file
        link = tmp_path / ("link" + victim.suffix)
        os.symlink(victim, link)
        paths[target] = link
    elif spelling == "hard-link":
        out = str(tmp_path / "hard.csv")
        os.link(victim, out)
    before = {p: p.read_bytes() for p in (log, victim, nav_ref, att_ref)}
    argv = [a.format(**{k: str(v) for k, v in paths.items()}) for a in argv]
    msg = _one_line_error(capsys, [*argv, "--out", out])
    assert "--out" in msg and "is the input" in msg and "never writes a file it reads" in msg
    for p, data in before.items():
        assert p.read_bytes() == data, p  # byte for byte
    assert _no_partial_files(tmp_path)


def test_case1_plot_and_files_inside_a_log_directory_are_inputs_too(tmp_path, capsys):
    log = write_log(tmp_path, rate_rows(), name="log.png")  # a CSV that happens to end in .png
    before = log.read_bytes()
    msg = _one_line_error(capsys, ["attitude", str(log), "--format", "csv", "--plot", str(log)])
    assert "--plot" in msg and "is the input LOG" in msg and log.read_bytes() == before
    sim = tmp_path / "sim"
    shutil.copytree(BOSCH, sim)
    for name in ("time.csv", "gyro-0.csv", "accel-0.csv"):
        data = (sim / name).read_bytes()
        msg = _one_line_error(capsys, ["attitude", str(sim), "--out", str(sim / name)])
        assert f"is the input LOG '{sim / name}'" in msg and (sim / name).read_bytes() == data
    other = sim / "attitude.csv"  # a new file beside the log's files is fine
    assert main(["attitude", str(sim), "--out", str(other), "--quiet", "--no-cache"]) == 0
    capsys.readouterr()
    assert other.exists() and _no_partial_files(sim)


def test_case1_two_outputs_of_one_command_cannot_be_one_file(tmp_path, monkeypatch):
    from dqnav.cli._files import check_files

    monkeypatch.chdir(tmp_path)

    with pytest.raises(Exception, match="are the same file"):
        check_files(
            {}, {"--a": (str(tmp_path / "x.csv"), (".csv",)), "--b": ("./x.csv", (".csv",))}
        )


# ---- case 2: a termination signal leaves no partial file -------------------------------------

_SLOW_RUN = """
import sys, time
from dqnav.cli import _common, main
opener = _common.open_reader

def slow(args, chunk_rows=1 << 16):
    reader = opener(args, chunk_rows=20)
    chunks = reader.chunks
    def slowly():
        for c in chunks():
            time.sleep(0.05)  # each chunk takes a while: the run is inside its output
            yield c
    reader.chunks = slowly
    return reader

_common.open_reader = slow
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_case2_sigint_sigterm_sighup_leave_no_partial_file(tmp_path):
    """Real processes, real signals, sent while the output is being written (its temporary
    file exists): no file is left, and an existing output (SIGTERM's) is left as it was."""
    sigs = [signal.SIGINT, signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    previous = "the user's previous output\n"
    procs = {}
    for sig in sigs:
        d = tmp_path / sig.name
        d.mkdir()
        log = write_log(d, rate_rows(n=600), name="log.csv")
        name = "old.csv" if sig == signal.SIGTERM else "new.csv"
        if name == "old.csv":
            (d / name).write_text(previous)
        cmd = [sys.executable, "-c", _SLOW_RUN, "attitude", str(log), "--no-cache"]
        cmd += ["--out", str(d / name)]
        procs[sig] = (subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE), d, name)
    deadline = time.monotonic() + 240
    pending = set(procs)
    while pending and time.monotonic() < deadline:
        for sig in list(pending):
            p, d, name = procs[sig]
            assert p.poll() is None, p.communicate()[1]  # not finished before the signal
            if any(f.startswith(f".{name}.") and f.endswith(".part") for f in os.listdir(d)):
                p.send_signal(sig)
                pending.discard(sig)
        time.sleep(0.01)
    assert not pending, "the outputs' temporary files never appeared"
    for sig, (p, d, name) in procs.items():
        _, err = p.communicate(timeout=120)
        assert p.returncode == 128 + sig, err
        assert b"Traceback" not in err and len(err.strip().splitlines()) == 1, err
        if name == "old.csv":
            assert sorted(os.listdir(d)) == ["log.csv", "old.csv"], os.listdir(d)
            assert (d / name).read_text() == previous
        else:
            assert sorted(os.listdir(d)) == ["log.csv"], os.listdir(d)


# ---- case 3: the user's umask, and a replaced file's mode ------------------------------------


@pytest.fixture
def umask_002():
    old = os.umask(0o002)
    yield
    os.umask(old)


def test_case3_outputs_get_the_umask_and_a_replaced_file_keeps_its_mode(
    tmp_path, capsys, umask_002
):
    new, old = tmp_path / "new.csv", tmp_path / "old.csv"
    old.write_text("x\n")
    os.chmod(old, 0o640)
    for out in (new, old):
        assert main(["table", "--out", str(out), "--quiet", "--no-cache"]) == 0
    assert stat.S_IMODE(new.stat().st_mode) == 0o664  # open()'s 0o666 less the umask 002
    assert stat.S_IMODE(old.stat().st_mode) == 0o640 and old.read_text().startswith("k,I,")
    log = write_log(tmp_path, rate_rows(), name="log.csv")
    for name in ("att.csv", "att.npz"):  # the streamed writer too
        assert (
            main(["attitude", str(log), "--out", str(tmp_path / name), "--quiet", "--no-cache"])
            == 0
        )
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o664
    capsys.readouterr()


# ---- case 6: derive refuses what it cannot allocate ------------------------------------------


@pytest.mark.parametrize(
    "structure, words",
    [
        ("cross-with-last:1000000", "a window of 1000000 sub-intervals"),
        ("all-pairs:40", "780 coefficient"),
        ("lebedev:1000000,1,0,0,-1", "a window of 1000001"),
        ("cross-with-last:4,1000000", "a window of 1000004"),
    ],
)
def test_case6_derive_refuses_what_it_cannot_allocate(capsys, structure, words):
    msg = _one_line_error(capsys, ["derive", structure])
    assert msg.startswith("dqnav derive: error:") and words in msg and "at most 32" in msg


# ---- case 7: a line without a newline, memory bounded ----------------------------------------

_PEAK = """
import resource, sys
from dqnav import io
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    for _ in io.open_log(sys.argv[1]).chunks():
        pass
    print("read")
except io.LogError as e:
    print(e)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before)  # KiB on Linux
"""


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss in KiB (Linux)")
def test_case7_a_long_line_without_a_newline_is_refused_in_bounded_memory(tmp_path):
    big = tmp_path / "big.csv"
    size = 32 << 20
    with open(big, "wb") as f:
        f.write(f"{HEADER}\n0,0,0,0,0,0,-9.8\n".encode())
        f.write(b"1,2,3," * (size // 6))  # the third line: 32 MB, no newline
    proc = subprocess.run(
        [sys.executable, "-c", _PEAK, str(big)], capture_output=True, text=True, timeout=300
    )
    message, extra_kib = proc.stdout.strip().splitlines()
    assert message.startswith(f"{big}:3: a line longer than"), proc.stdout + proc.stderr
    assert int(extra_kib) * 1024 < size / 2  # was ~15 times the file's size


def test_case7_lines_still_read_across_every_block_boundary(tmp_path):
    """The reader in small byte blocks: every row and its line number, CRLF and a last line
    without a newline included, equal to a plain parse of the file."""
    from dqnav.io import read_table

    rows = rate_rows(n=50)
    text = HEADER + "\r\n# a comment\r\n" + "\r\n".join(rows[:25]) + "\n\n" + "\n".join(rows[25:])
    f = tmp_path / "t.csv"
    f.write_bytes(text.encode())
    whole = read_table(f)
    from dqnav.io._text import TextTable

    table = TextTable(f, header=True, block_lines=1)  # 4 KiB reads: lines cut by reads
    blocks = list(table.blocks())
    values = np.concatenate([v for v, _ in blocks])
    lines = np.concatenate([n for _, n in blocks])
    want = np.array([[float(x) for x in r.split(",")] for r in rows])
    np.testing.assert_array_equal(values, want)
    np.testing.assert_array_equal(whole["time"], want[:, 0])
    np.testing.assert_array_equal(lines, [*range(3, 28), *range(29, 54)])
    np.testing.assert_array_equal(whole["__lines__"], lines)


# ---- case 10: no NaN rows written; reference tables value-checked ----------------------------


@pytest.mark.parametrize("command", ["attitude", "navigate"])
def test_case10_no_unit_check_never_writes_nan_rows(tmp_path, capsys, command):
    if command == "attitude":
        rows = rate_rows(n=60)
        rows[40] = rows[40].replace("-0.02", "1e300", 1)  # file line 42
        log = write_log(tmp_path, rows)
        argv = ["attitude", str(log)]
    else:
        log = rest_log(tmp_path / "rest.txt", n=60)
        lines = log.read_text().splitlines()
        fields = lines[40].split()
        fields[2] = "1e300"  # a Δθ of 1e300 rad on line 41
        lines[40] = " ".join(fields)
        log.write_text("\n".join(lines) + "\n")
        argv = ["navigate", str(log), "--initial", INITIAL]
    out = tmp_path / "out.csv"
    msg = _one_line_error(capsys, [*argv, "--no-unit-check", "--out", str(out)])
    line = 42 if command == "attitude" else 41
    assert f"{log}:{line}: " in msg and "beyond what the integration represents" in msg, msg
    assert not out.exists() and _no_partial_files(tmp_path)


@pytest.mark.parametrize(
    "rows, line, words",
    [
        (["0.05,nan,7,100", "0.1,45,7,100"], 2, "lat is nan"),
        (["0.05,45,7,100", "0.1,95,7,100"], 3, "lat 95.0 is outside [-90, 90]"),
        (["0.1,45,7,100", "0.05,45,7,100"], 3, "time 0.05 is before the previous row's 0.1"),
        (["0.05,45,7,100,0,0,nan", "0.1,45,7,100,0,0,0"], 2, "vd is nan"),
    ],
)
def test_case10_navigate_reference_tables_are_value_checked(tmp_path, capsys, rows, line, words):
    log = rest_log(tmp_path / "rest.txt", n=20)
    ref = tmp_path / "ref.csv"
    header = "time,lat,lon,alt" + (",VN,VE,VD" if len(rows[0].split(",")) > 4 else "")
    ref.write_text(
        header
        + "\n"
        + "\n".join(f"{86400 + float(r.split(',')[0])}," + r.split(",", 1)[1] for r in rows)
        + "\n"
    )
    if "before" in words:
        words = words.replace("0.05", repr(86400.05)).replace("0.1", repr(86400.1))
    out = tmp_path / "out.csv"
    msg = _one_line_error(
        capsys,
        ["navigate", str(log), "--initial", INITIAL, "--reference", str(ref), "--out", str(out)],
    )
    assert f"{ref}:{line}: " in msg and words in msg, msg
    assert not out.exists()


@pytest.mark.parametrize(
    "row, words",
    [
        ("0.1,2,0,0,0", "|q| = 2: qw,qx,qy,qz must be a unit quaternion"),
        ("0.1,nan,0,0,0", "qw is nan"),
    ],
)
def test_case10_evaluate_reference_tables_are_value_checked(tmp_path, capsys, row, words):
    log = write_log(tmp_path, rate_rows())
    ref = tmp_path / "ref.csv"
    ref.write_text(f"time,qw,qx,qy,qz\n0.05,1,0,0,0\n{row}\n")
    msg = _one_line_error(capsys, ["evaluate", str(log), "--reference", str(ref)])
    assert f"{ref}:3: " in msg and words in msg, msg


# ---- case 11: quiet means quiet; errors name the user's paths --------------------------------


def _unwritable_directory(tmp_path):
    d = tmp_path / "read-only"
    d.mkdir()
    os.chmod(d, 0o555)
    for candidate in (d, pathlib.Path("/sys/kernel")):  # root writes through mode 0o555
        try:
            with tempfile.TemporaryFile(dir=candidate):
                pass
        except OSError:
            return candidate
    pytest.skip("no directory this user cannot write")


@pytest.mark.slow
def test_case11_an_unwritable_cache_prints_nothing_under_quiet(tmp_path):
    cache = _unwritable_directory(tmp_path)
    log = write_log(tmp_path, rate_rows())
    env = dict(os.environ, DQNAV_CACHE_DIR=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = tmp_path / "out.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "dqnav", "attitude", str(log), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # was 38 JAX warnings
    assert out.exists()


def test_case11_an_unwritable_cache_is_not_used_one_note_without_quiet(
    tmp_path, capsys, monkeypatch
):
    import argparse

    from dqnav.cli._common import setup_jax

    cache = _unwritable_directory(tmp_path)
    monkeypatch.setenv("DQNAV_CACHE_DIR", str(cache))
    import jax

    before = jax.config.jax_compilation_cache_dir
    for quiet in (False, True):
        setup_jax(argparse.Namespace(quiet=quiet, command="attitude", float32=False))
        assert jax.config.jax_compilation_cache_dir == before  # not pointed at it
    err = capsys.readouterr().err
    assert err.count("cannot be written") == 1 and str(cache) in err, err


def test_case11_a_read_only_output_directory_is_named_by_the_users_path(tmp_path, capsys):
    d = _unwritable_directory(tmp_path)
    log = write_log(tmp_path, rate_rows())
    out = str(d / "out.csv")
    msg = _one_line_error(capsys, ["attitude", str(log), "--out", out])
    assert f"--out {out!r}" in msg and ".part" not in msg and "cannot write" in msg


def test_case11_atomic_output_errors_name_the_target_not_the_temporary_file(tmp_path):
    from dqnav.io import atomic_output

    d = _unwritable_directory(tmp_path)
    with pytest.raises(OSError) as e:
        with atomic_output(d / "x.csv") as f:
            f.write("never")
    assert str(d / "x.csv") in str(e.value) and ".part" not in str(e.value)


def test_case10_a_non_finite_computed_row_is_refused_naming_its_line():
    """The last guard before any row is written (whatever made the state non-finite)."""
    import types

    from dqnav.cli._references import check_finite_rows
    from dqnav.io import LogError

    reader = types.SimpleNamespace(path="log.csv", format="csv")
    table = np.array([[0.0, 1.0], [0.1, 1.0], [0.2, np.nan]])
    check_finite_rows(table[:2], ["time", "qw"], np.array([0, 5]), reader, False)
    with pytest.raises(LogError, match=r"^log\.csv:9: the computed qw is nan"):
        check_finite_rows(table, ["time", "qw"], np.array([0, 5, 9]), reader, False)
