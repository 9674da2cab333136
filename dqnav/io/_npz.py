"""NPZ archives read lazily, member by member (the ``"npz"`` format of :func:`open_log`)."""

from __future__ import annotations

import numpy as np

from ._errors import LogError

AXES = ("x", "y", "z")


def npz_columns(path, chunk_rows):
    """(column names, row count, blocks) of an NPZ archive read lazily: each member's .npy
    header at open, its rows chunk by chunk; ``blocks()`` yields (start, stop, values).

    Every member is read as a stream through :mod:`zipfile` (stored or deflated alike: NumPy's
    ``mmap_mode`` cannot map members of a zip), so memory holds one chunk of each array, not
    the arrays. A Fortran-ordered (n, 3) member, whose rows are not contiguous, is read whole.
    """
    import zipfile

    try:
        zf = zipfile.ZipFile(path)
        members = {n[:-4] if n.endswith(".npy") else n: n for n in zf.namelist()}
        headers = {k: _npy_header(zf, name) for k, name in members.items()}
        zf.close()
    except LogError:
        raise
    except Exception as e:  # noqa: BLE001 — any failure to open is "not an NPZ archive"
        raise LogError(path, None, f"not an NPZ archive ({type(e).__name__}: {e})") from None
    names = []
    for k, (shape, _, dtype) in headers.items():
        if dtype.hasobject or not np.issubdtype(dtype, np.number):
            raise LogError(path, None, f"column {k!r} is not numeric (dtype {dtype})")
        if len(shape) == 2 and shape[1] == 3 and k in ("gyro", "accel", "theta", "dv"):
            names += [f"{k}_{ax}" for ax in AXES]
        elif len(shape) == 1:
            names.append(k)
        else:
            raise LogError(
                path,
                None,
                f"array {k!r} has shape {shape}; expected (n,) or, for gyro/accel/theta/dv, (n, 3)",
            )
    lengths = {shape[0] for shape, _, _ in headers.values()}
    if len(lengths) > 1:
        raise LogError(path, None, f"columns of different lengths {sorted(lengths)}")
    nrows = lengths.pop() if lengths else 0

    def get_blocks():
        """(start, stop, values) for consecutive blocks of chunk_rows rows, all members in step."""
        with zipfile.ZipFile(path) as zf:
            streams = {k: _NpyRows(zf, members[k], path, *headers[k]) for k in headers}
            for start in range(0, nrows, chunk_rows):
                stop = min(start + chunk_rows, nrows)
                try:
                    cols = [streams[k].read(stop - start) for k in headers]
                except LogError:
                    raise
                except Exception as e:  # noqa: BLE001 — a corrupt member (zlib, CRC)
                    raise LogError(
                        path, start + 1, f"unreadable data ({type(e).__name__}: {e})", unit="row"
                    ) from None
                yield start, stop, np.column_stack(cols)

    return names, nrows, get_blocks


def _npy_header(zf, name):
    """(shape, fortran_order, dtype) of a .npy member, from its header alone."""
    with zf.open(name) as f:
        return _read_npy_header(f)


def _read_npy_header(f):
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(f)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(f)
    return np.lib.format._read_array_header(f, version)  # 3.0: UTF-8 field names


class _NpyRows:
    """Consecutive rows of one .npy member of an open zip, read as a stream."""

    def __init__(self, zf, name, path, shape, fortran, dtype):
        self.f = zf.open(name)
        _read_npy_header(self.f)
        self.name, self.path, self.dtype = name, path, np.dtype(dtype)
        self.width = int(np.prod(shape[1:], dtype=np.int64))
        self.whole = None
        if fortran and self.width > 1:  # columns contiguous: read the member whole
            data = self.f.read()
            self.whole = self._decode(data, shape[0]).reshape(shape[::-1]).T
            self.at = 0

    def _decode(self, data, n):
        want = n * self.width * self.dtype.itemsize
        if len(data) != want:
            raise LogError(
                self.path,
                None,
                f"member {self.name!r} is truncated ({len(data)} bytes where {want} were due)",
                unit="row",
            )
        return np.frombuffer(data, self.dtype)

    def read(self, n):
        if self.whole is not None:
            out, self.at = self.whole[self.at : self.at + n], self.at + n
        else:
            data = self.f.read(n * self.width * self.dtype.itemsize)
            out = self._decode(data, n).reshape(n, self.width)
        return np.asarray(out, np.float64).reshape(n, self.width)
