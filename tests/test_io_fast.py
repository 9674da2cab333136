"""The pyarrow paths of CSV reading and writing (dqnav.io._text, dqnav.io._write) against
Python's own float parsing and formatting, and against the paths without pyarrow: the same
values bit for bit, the same errors naming the same lines."""

from __future__ import annotations

import numpy as np
import pytest

from dqnav.io import LogError, TableWriter
from dqnav.io._text import TextTable
from dqnav.io._write import csv_rows

pytest.importorskip("pyarrow")

SPECIAL = [
    np.nan,
    np.inf,
    -np.inf,
    -0.0,
    0.0,
    1e300,
    5e-324,
    2.2250738585072014e-308,
    1e-7,
    1.5e-7,
    123456789012345678.0,
    1e16,
    1e21,
    1e22,
    0.1,
    1 / 3,
    2.0**60,
    -9.80665,
]


def _values(rng, m=2000, n=7):
    x = rng.normal(size=(m, n)) * 10.0 ** rng.integers(-12, 12, size=(m, n))
    x.ravel()[: len(SPECIAL)] = SPECIAL
    return x


def _parse_python(text: bytes):
    """Rows of the CSV text parsed by Python's float (the independent parser)."""
    return np.array([[float(f) for f in line.split(",")] for line in text.decode().splitlines()])


@pytest.mark.parametrize("arrow", [True, False])
def test_csv_rows_round_trip_bit_for_bit(arrow, monkeypatch):
    import dqnav.io._write as w

    if not arrow:
        monkeypatch.setattr(w, "arrow_csv", lambda: None)
    x = _values(np.random.default_rng(1))
    text = csv_rows(x)
    y = _parse_python(text)
    assert y.shape == x.shape
    # the same float64 bits everywhere (-0 as -0), NaN where NaN was
    assert np.array_equal(np.isnan(x), np.isnan(y))
    bits = lambda a: np.where(np.isnan(a), 0.0, a).view(np.int64)  # noqa: E731
    assert np.array_equal(bits(x), bits(y))
    if not arrow:  # without pyarrow: exactly np.savetxt's %.17g text
        import io

        f = io.StringIO()
        np.savetxt(f, x, fmt="%.17g", delimiter=",")
        assert text.decode() == f.getvalue()


def test_csv_rows_shortest_text():
    text = csv_rows(np.array([[0.01, 0.1, 1e-7, 100.0]])).decode()
    assert text == "0.01,0.1,1e-7,100\n"


def test_table_writer_reads_back(tmp_path):
    x = _values(np.random.default_rng(2), m=300, n=3)
    path = tmp_path / "out.csv"
    with TableWriter(path, ["a", "b", "c"], comments=["units: m", "frame: NED"]) as w:
        w.write(x[:100])
        w.write(x[100:])
    lines = path.read_bytes().split(b"\n")
    assert lines[:3] == [b"# units: m", b"# frame: NED", b"a,b,c"]
    y = _parse_python(b"\n".join(lines[3:]))
    assert np.array_equal(np.nan_to_num(x, nan=7.0), np.nan_to_num(y, nan=7.0))


CASES = {
    "plain": "a,b\n1,2\n3,4\n",
    "crlf": "a,b\r\n1,2\r\n3,4\r\n",
    "crlf blank line": "a,b\r\n1,2\r\n\r\n3,4\r\n",
    "spaces around fields": "a,b\n1, 2\n3 ,4\n",
    "signs and exponents": "a,b\n+1,.5\n-3e2,4E-1\n",
    "nan and inf": "a,b\n1,nan\n3,-inf\n",
    "empty field": "a,b\n1,\n3,4\n",
    "extra field": "a,b\n1,2,3\n3,4\n",
    "blank line": "a,b\n1,2\n\n3,4\n",
    "whitespace line": "a,b\n1,2\n  \n3,4\n",
    "word": "a,b\n1,x\n3,4\n",
    "quoted number": 'a,b\n1,"2"\n3,4\n',
    "byte order mark": "\ufeffa,b\n1,2\n3,4\n",
    "tabs": "a\tb\n1\t2\n3\t4\n",
    "trailing comma": "a,b\n1,2,\n3,4,\n",
    "hex": "a,b\n0x10,2\n3,4\n",
    "no final newline": "a,b\n1,2\n3,4",
    "comments first": "# x\n# y\na,b\n1,2\n3,4\n",
    "comment inside": "a,b\n1,2\n# c\n3,4\n",
    "NUL byte": "a,b\n1,2\x00\n3,4\n",
    "spaces": "a b\n1 2\n3 4\n",
    "spaces, CRLF": "a b\r\n1 2\r\n3 4\r\n",
    "spaces, aligned": "a b\n1  2\n3 4\n",
    "spaces, leading": "a b\n 1 2\n3 4\n",
    "spaces, trailing": "a b\n1 2 \n3 4\n",
    "spaces, a tab": "a b\n1 2\n3\t4\n",
    "spaces, a field short": "a b\n1 2\n3\n",
    "spaces, a word": "a b\n1 2\n3 x\n",
    "spaces, a comma": "a b\n1 2\n3,5 4\n",
}


def _read(path, fast: bool):
    try:
        t = TextTable(path, header=True)
        if not fast:
            t._fast_block = lambda *a: None
        return [(v.tolist(), n.tolist()) for v, n in t.blocks()]
    except LogError as e:
        return ("LogError", str(e))


@pytest.mark.parametrize("name", list(CASES))
def test_text_table_fast_path_as_the_line_by_line_one(name, tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(CASES[name].encode())
    a, b = _read(path, True), _read(path, False)
    assert repr(a) == repr(b)  # the same values (NaN included), or the same error and line


@pytest.mark.parametrize("sep", [b",", b" "])
def test_text_table_fast_path_is_taken_and_exact(sep, tmp_path, monkeypatch):
    """Comma- and single-space-separated (KF-GINS') tables of plain numbers: pyarrow only."""
    x = _values(np.random.default_rng(3), m=5000, n=4)
    x = np.where(np.isfinite(x), x, 1.0)
    path = tmp_path / "big.csv"
    path.write_bytes(b"# a comment\nt,a,b,c\n".replace(b",", sep) + csv_rows(x).replace(b",", sep))

    def refuse(*a, **k):
        raise AssertionError("np.loadtxt called: the pyarrow path was not taken")

    monkeypatch.setattr(np, "loadtxt", refuse)
    t = TextTable(path, header=True, block_lines=1 << 10)
    parts = list(t.blocks())
    values = np.concatenate([v for v, _ in parts])
    lines = np.concatenate([n for _, n in parts])
    assert np.array_equal(values, _parse_python(csv_rows(x)))
    assert np.array_equal(lines, np.arange(3, 3 + len(x)))


def test_text_table_bad_line_far_in_is_named(tmp_path):
    x = np.arange(40000.0).reshape(-1, 4)
    text = csv_rows(x).decode().split("\n")
    text[7000] = "1,2,oops,4"
    path = tmp_path / "bad.csv"
    path.write_text("a,b,c,d\n" + "\n".join(text))
    with pytest.raises(LogError, match=r":7002: c: 'oops' is not a number"):
        list(TextTable(path, header=True, block_lines=1 << 10).blocks())


def test_table_writer_error_in_a_block_removes_the_file(tmp_path, monkeypatch):
    """A block's write fails in the writer's thread (disk full, say): the error reaches the
    caller, nothing is left at the target or beside it, an existing file is untouched."""
    import dqnav.io._write as w

    path = tmp_path / "out.csv"
    path.write_text("the user's old file\n")
    calls = []

    def failing(rows):
        calls.append(len(rows))
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return w.format_rows(rows, "%.17g", ",").encode()

    monkeypatch.setattr(w, "csv_rows", failing)
    with pytest.raises(OSError, match="No space left"):
        with TableWriter(path, ["a", "b"]) as tw:
            for _ in range(6):
                tw.write(np.ones((10, 2)))
    assert path.read_text() == "the user's old file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    assert not w.partial_outputs()


def test_table_writer_caller_error_waits_and_removes(tmp_path):
    path = tmp_path / "new.csv"
    with pytest.raises(KeyboardInterrupt):
        with TableWriter(path, ["a"]) as tw:
            tw.write(np.ones((1000, 1)))
            tw.write(np.ones((1000, 1)))
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_table_writer_copies_the_rows(tmp_path):
    path = tmp_path / "c.csv"
    block = np.zeros((5, 2))
    with TableWriter(path, ["a", "b"]) as tw:
        for i in range(4):
            block[:] = i  # the caller reuses its buffer at once
            tw.write(block)
    y = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.array_equal(y[:, 0], np.repeat(np.arange(4.0), 5))
