"""Delimited text tables read in blocks of lines, every row kept with its line number.

Comma, tab or space separated (detected from the first data line, or given); ``#`` starts a
comment line; blank lines are skipped. Each block is parsed by :func:`numpy.loadtxt` (C
speed); only a block that fails is re-read field by field to name the line and the field.
Memory is bounded by the block size (and a line longer than :data:`MAX_LINE_BYTES` is
refused as soon as that much of it is read), so files larger than memory stream through.
"""

from __future__ import annotations

import os

import numpy as np

from ._arrow import arrow_csv
from ._errors import LogError

__all__ = ["TextTable", "read_table"]

_SNIFF = 1 << 16
MAX_LINE_BYTES = 1 << 20  # a numeric row is far shorter: longer is not a table (no newline?)


def _decode(raw: bytes, path, line: int) -> str:
    if b"\x00" in raw:
        raise LogError(path, line, "binary data (a NUL byte), not a text table")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise LogError(path, line, "binary data (not UTF-8 text), not a text table") from None


def _is_data(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("#")


class TextTable:
    """A delimited numeric text table.

    Args:
        path: the file.
        header: the first data line is a header row of column names.
        delimiter: ``","``, ``"\\t"``, ``" "`` (any run of spaces/tabs) or None (detect).
        block_lines: lines per block of :meth:`blocks`.

    Attributes:
        names: header fields (stripped), or None.
        ncols: number of columns.
        header_line: the header's line number (1-based), or None.
        size: file size in bytes; ``position`` is how far :meth:`blocks` has read.
    """

    def __init__(self, path, *, header: bool, delimiter=None, block_lines: int = 1 << 16):
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise LogError(self.path, None, "no such file")
        self.size = os.path.getsize(self.path)
        self.position = 0
        self.block_lines = int(block_lines)
        self.names = None
        self.header_line = None
        found = self._first_lines()
        first, first_line = found[0]
        if delimiter is None:
            # from a data line: a header such as "time (sec)" may hold spaces
            sample = found[1][0] if (header and len(found) > 1) else first
            delimiter = "," if "," in sample else ("\t" if "\t" in sample.strip() else " ")
        self.delimiter = delimiter
        fields = self._split(first)
        if header and self.delimiter == " ":  # "gyro_x (deg/s)": the unit joins its name
            merged = []
            for f in fields:
                if merged and f[:1] in "([":
                    merged[-1] += " " + f
                else:
                    merged.append(f)
            fields = merged
        if header:
            self.names = [f.strip() for f in fields]
            self.header_line = first_line
            self._data_start = first_line + 1
        else:
            self._data_start = first_line
        self.ncols = len(fields)

    def _split(self, line: str) -> list[str]:
        if self.delimiter in (" ", None):
            return line.split()
        return line.strip().split(self.delimiter)

    def _first_lines(self):
        """The first two data lines and their line numbers."""
        with open(self.path, "rb") as f:
            raw = f.read(_SNIFF)
        if not raw:
            raise LogError(self.path, None, "empty file (no header, no data)")
        lines = raw.split(b"\n")
        if len(raw) == _SNIFF and len(lines) > 1:
            lines = lines[:-1]  # the last one may be cut by the sniff
        found = []
        for i, rawline in enumerate(lines, start=1):
            text = _decode(rawline, self.path, i)
            if i == 1:
                text = text.lstrip("\ufeff")  # a UTF-8 byte order mark
            if _is_data(text):
                found.append((text, i))
                if len(found) == 2:
                    break
        if not found:
            raise LogError(self.path, None, "no data lines (only comments or blank lines)")
        return found

    def blocks(self):
        """Yield (values (m, ncols) float64, lines (m,) int64) for each block of data lines.

        The file is read ``block_lines * 64`` bytes at a time, a line cut by a read carried
        to the next; a line longer than :data:`MAX_LINE_BYTES` is refused as soon as so much
        of it has been read (memory stays bounded whatever the file holds)."""
        any_rows = False
        for start, count, truncated, raw in self._raw_blocks():
            fast = None if truncated else self._fast_block(start, count, raw)
            if fast is not None:
                any_rows = True
                yield fast
                continue
            raw_lines = [raw] if truncated else raw.split(b"\n")[:-1]
            raw_lines = [r.removesuffix(b"\r") for r in raw_lines]
            lines, numbers = self._data_lines(start, raw_lines)
            if not lines:
                continue
            values = self._parse(lines, numbers, self._loadtxt_delimiter(), truncated)
            any_rows = True
            yield values, numbers
        if not any_rows:
            where = "after the header" if self.names is not None else ""
            raise LogError(self.path, None, f"no data rows {where}".strip() + ": the file is empty")

    def _loadtxt_delimiter(self):
        return None if self.delimiter == " " else self.delimiter

    def _raw_blocks(self):
        """(first line number, number of lines, whether it is the last line without its
        newline, the lines' bytes (each with its newline, but that last line)) of each
        read."""
        size = max(self.block_lines * 64, 1 << 12)
        lineno = 0
        carry = b""
        with open(self.path, "rb") as f:
            while True:
                data = f.read(size)
                if not data:
                    if carry:  # the last line, without a newline
                        self.position = f.tell()
                        yield lineno + 1, 1, True, carry
                    return
                buf = carry + data if carry else data
                cut = buf.rfind(b"\n")
                head, carry = (b"", buf) if cut < 0 else (buf[: cut + 1], buf[cut + 1 :])
                count = head.count(b"\n")
                if len(carry) > MAX_LINE_BYTES:
                    raise LogError(
                        self.path,
                        lineno + count + 1,
                        f"a line longer than {MAX_LINE_BYTES} bytes (no newline within "
                        f"{len(carry)} bytes): not a table row",
                    )
                if not count:
                    continue
                self.position = f.tell() - len(carry)
                yield lineno + 1, count, False, head
                lineno += count

    def _fast_block(self, start, count, head):
        """(values, line numbers) of a block of whole lines parsed by pyarrow's CSV reader
        (C++, multithreaded: a 720 000-row log in a fifth of :func:`numpy.loadtxt`'s time), or
        None where that path does not apply or the block is not plain numbers in ``ncols``
        columns: no pyarrow, comments, blank or header lines, an empty or quoted field, a row
        of another length, anything not a number, and in a whitespace-separated table any
        run of blanks other than one space between fields. The caller then parses the block
        line by line as without pyarrow (the same values; its errors name the line).
        """
        if self.delimiter not in (",", "\t", " "):
            return None
        if self.delimiter == " " and (
            b"  " in head or b"\t" in head or b" \n" in head or b"\n " in head or head[:1] == b" "
        ):
            return None  # runs of whitespace (aligned columns): split line by line
        m = count  # whole lines; a blank one (which pyarrow skips) changes the row count
        if start < self._data_start:  # the header (and what precedes it) cut off
            skip = self._data_start - start
            if skip >= count:
                return None
            cut = -1
            for _ in range(skip):
                cut = head.find(b"\n", cut + 1)
            head, start, m = head[cut + 1 :], self._data_start, count - skip
        if b"#" in head or b'"' in head:
            return None
        arrow = arrow_csv()
        if arrow is None:
            return None
        pa, pc = arrow
        names = [f"c{j}" for j in range(self.ncols)]
        try:
            table = pc.read_csv(
                pa.py_buffer(head),
                read_options=pc.ReadOptions(column_names=names),
                parse_options=pc.ParseOptions(delimiter=self.delimiter),
                convert_options=pc.ConvertOptions(
                    column_types={c: pa.float64() for c in names},
                    null_values=[],
                    strings_can_be_null=False,
                    quoted_strings_can_be_null=False,
                ),
            )
        except (pa.ArrowInvalid, pa.ArrowTypeError, ValueError):
            return None
        if table.num_rows != m or any(c.null_count for c in table.columns):
            return None
        values = np.empty((m, self.ncols), dtype=np.float64)
        for j, column in enumerate(table.columns):
            # from the chunks' data buffers (to_numpy would import pandas: 0.1 s)
            row = 0
            for c in column.chunks:
                data = np.frombuffer(c.buffers()[1], np.float64, count=len(c), offset=8 * c.offset)
                values[row : row + len(c), j] = data
                row += len(c)
        return values, np.arange(start, start + m, dtype=np.int64)

    def _data_lines(self, start, raw_lines):
        """The decoded data lines of a block (header, comments, blank lines dropped) and
        their line numbers."""
        raw = b"\n".join(raw_lines)
        try:
            text = _decode(raw, self.path, start)
        except LogError:
            for i, r in enumerate(raw_lines, start=start):
                _decode(r, self.path, i)
            raise
        lines = text.split("\n")
        if start == 1:
            lines[0] = lines[0].lstrip("\ufeff")
        numbers = np.arange(start, start + len(lines), dtype=np.int64)
        if start < self._data_start:
            keep = numbers >= self._data_start
            lines = [s for s, k in zip(lines, keep, strict=True) if k]
            numbers = numbers[keep]
        if "#" in text or any(not s.strip() for s in lines):
            keep = np.array([_is_data(s) for s in lines], dtype=bool)
            lines = [s for s, k in zip(lines, keep, strict=True) if k]
            numbers = numbers[keep]
        return lines, numbers

    def _parse(self, lines, numbers, delim, truncated):
        try:
            values = np.loadtxt(lines, delimiter=delim, dtype=np.float64, ndmin=2)
            if values.shape[1] == self.ncols:
                return values
        except ValueError:
            pass
        for k, (s, n) in enumerate(zip(lines, numbers, strict=True)):
            fields = self._split(s)
            if len(fields) != self.ncols:
                last = truncated and k == len(lines) - 1
                hint = " (the file ends inside this line: truncated?)" if last else ""
                raise LogError(
                    self.path,
                    n,
                    f"{len(fields)} fields, expected {self.ncols} like the "
                    f"{'header' if self.names else 'first row'}{hint}",
                )
            for j, field in enumerate(fields):
                try:
                    float(field)
                except ValueError:
                    col = self.names[j] if self.names else f"column {j + 1}"
                    raise LogError(
                        self.path, n, f"{col}: {field.strip()!r} is not a number"
                    ) from None
        raise LogError(self.path, int(numbers[0]), "unreadable block of lines")


def read_table(path, *, delimiter=None) -> dict:
    """A whole delimited table with a header row as {column name: (n,) float64 array}.

    Names are the header fields as written (units in parentheses kept); ``#`` comment lines
    and blank lines are skipped; errors name the file and line (:class:`LogError`). The
    ``"__lines__"`` entry holds each row's line number.
    """
    table = TextTable(path, header=True, delimiter=delimiter)
    blocks = list(table.blocks())
    values = np.concatenate([v for v, _ in blocks])
    out = {name: values[:, j] for j, name in enumerate(table.names)}
    out["__lines__"] = np.concatenate([n for _, n in blocks])
    return out
