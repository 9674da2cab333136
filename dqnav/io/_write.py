"""Writers that never leave a half-written file: a temporary file beside the target, renamed
over it (``os.replace``, atomic on POSIX and Windows) only when everything was written.

The temporary file ``.NAME.XXXXXXXX.part`` is created with mode 0o666 less the user's umask,
as ``open`` would create ``NAME`` (an existing ``NAME`` that is replaced keeps its mode);
every temporary file still open is listed in a registry, so that a handler of a termination
signal can remove it (:func:`remove_partial_outputs`; the command line installs one,
``dqnav.cli._files``). Errors name the target path, never the temporary one.

CSV outputs start with ``#`` comment lines (units, frames, conventions), then a header row,
then one row per computation step. Every number reads back as the same float64, bit for bit:
with pyarrow installed (the ``io`` extra) it is the shortest such text (``0.01``, ``1e-7``),
formatted by pyarrow's CSV writer (C++, three times faster than Python's formatting of
720 000 rows); without it ``%.17g`` (``0.01`` then reads ``0.01`` too, longer numbers carry 17
significant digits).
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import os
import secrets
import signal
import stat

import numpy as np

from ._arrow import arrow_csv

__all__ = [
    "atomic_output",
    "TableWriter",
    "format_rows",
    "csv_rows",
    "remove_partial_outputs",
    "partial_outputs",
]

_PARTIAL: set[str] = set()  # temporary files created and not yet renamed or removed


def partial_outputs() -> frozenset:
    """The temporary files of the outputs being written now (absolute paths)."""
    return frozenset(_PARTIAL)


def remove_partial_outputs() -> None:
    """Delete every temporary output file still being written (after a termination signal:
    its target is left as it was, or absent)."""
    for tmp in list(_PARTIAL):
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _PARTIAL.discard(tmp)


@contextlib.contextmanager
def _signals_held():
    """SIGINT, SIGTERM and SIGHUP delivered only after the block (POSIX)."""
    held = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _create_temporary(path: str, directory: str) -> tuple[int, str]:
    """A new file beside ``path``: the umask applies (mode 0o666 less the umask), or, when
    ``path`` exists, its mode is copied."""
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = None
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    name = os.path.basename(path)
    for _ in range(100):
        tmp = os.path.join(directory, f".{name}.{secrets.token_hex(4)}.part")
        try:
            with _signals_held():  # created and registered, or neither
                fd = os.open(tmp, flags, 0o666)
                _PARTIAL.add(tmp)
        except FileExistsError:
            continue
        except OSError as e:
            raise OSError(
                e.errno, f"cannot write {path!r}: {e.strerror} (in the directory {directory!r})"
            ) from None
        if mode is not None:
            try:
                os.chmod(tmp, mode)
            except OSError:  # pragma: no cover - a file system without modes
                pass
        return fd, tmp
    raise OSError(f"cannot write {path!r}: no free temporary name in {directory!r}")


@contextlib.contextmanager
def atomic_output(path, mode: str = "w"):
    """Open a temporary file beside ``path``; rename it to ``path`` on success, delete it on
    any exception (then ``path`` is left as it was, or absent).

    The new file gets the mode ``open(path, "w")`` would give it: 0o666 less the umask, or
    the mode of the file it replaces. Errors (a directory that does not exist or cannot be
    written) name ``path``.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ValueError(f"output {path!r}: the directory {directory!r} does not exist")
    tmp = None
    try:
        fd, tmp = _create_temporary(path, directory)
        with os.fdopen(fd, mode) as f:
            yield f
        try:
            os.replace(tmp, path)
        except OSError as e:
            raise OSError(e.errno, f"cannot write {path!r}: {e.strerror}") from None
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    finally:
        if tmp is not None:
            _PARTIAL.discard(tmp)


def format_rows(rows, fmt: str, delimiter: str) -> str:
    """The text ``np.savetxt(f, rows, fmt=fmt, delimiter=delimiter)`` writes (``fmt`` one
    %-specifier for every value, a newline after each row), formatted by one % over the
    whole block: savetxt's per-row Python loop was a fifth of the writing time."""
    rows = np.asarray(rows, dtype=np.float64)
    line = delimiter.join([fmt] * rows.shape[1]) + "\n"
    return (line * rows.shape[0]) % tuple(rows.ravel().tolist())


def csv_rows(rows) -> bytes:
    """The CSV text (UTF-8, a newline after each row, no header) of the (m, ncols) float64
    ``rows``: each number the shortest text that reads back as the same float64 (pyarrow's
    CSV writer), or ``%.17g`` (:func:`format_rows`) without pyarrow. ``nan``, ``inf``,
    ``-inf``, ``-0`` as written by either."""
    rows = np.asarray(rows, dtype=np.float64)
    arrow = arrow_csv()
    if arrow is None or rows.shape[0] == 0 or rows.shape[1] == 0:
        return format_rows(rows, "%.17g", ",").encode("ascii")
    pa, pc = arrow
    # Arrays over the columns' own buffers (pa.array(ndarray) would import pandas: 0.1 s)
    cols = np.ascontiguousarray(rows.T)
    arrays = [pa.Array.from_buffers(pa.float64(), len(c), [None, pa.py_buffer(c)]) for c in cols]
    table = pa.Table.from_arrays(arrays, names=[str(j) for j in range(len(arrays))])
    out = pa.BufferOutputStream()
    pc.write_csv(table, out, write_options=pc.WriteOptions(include_header=False))
    return out.getvalue().to_pybytes()


class TableWriter:
    """Rows streamed to ``path`` (``.csv``: written as they come; ``.npz``: gathered, saved at
    the end), atomically. Use as a context manager; :meth:`write` takes (m, ncols) rows.

    Args:
        path: output file, ``.csv`` or ``.npz`` (by extension).
        columns: column names.
        comments: lines written as ``# line`` above the CSV header (stored as ``comments``
            in an NPZ).
    """

    def __init__(self, path, columns, comments=()):
        self.path = os.fspath(path)
        ext = os.path.splitext(self.path)[1].lower()
        if ext not in (".csv", ".npz"):
            raise ValueError(
                f"output {self.path!r} must end in .csv or .npz, got {ext or 'no extension'!r}"
            )
        self.npz = ext == ".npz"
        self.columns = list(columns)
        self.comments = list(comments)
        self.rows = 0
        self._parts = []

    def __enter__(self):
        self._ctx = atomic_output(self.path, "wb")
        self._f = self._ctx.__enter__()
        if not self.npz:
            head = "".join(f"# {c}\n" for c in self.comments) + ",".join(self.columns) + "\n"
            self._f.write(head.encode("utf-8"))
            # CSV blocks are formatted and written by one worker thread (pyarrow's formatting
            # and the file writes release the GIL), overlapping the caller's next block;
            # at most one block waits besides the one being written.
            self._pool = concurrent.futures.ThreadPoolExecutor(1, "dqnav-csv")
            self._pending = collections.deque()
        return self

    def write(self, rows):
        rows = np.array(rows, dtype=np.float64)  # a copy: the caller may reuse its array
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"rows must have shape (m, {len(self.columns)}), got {rows.shape}")
        if self.npz:
            self._parts.append(rows)
        else:
            while len(self._pending) > 1:  # a failed write raises here, in the caller
                self._pending.popleft().result()
            self._pending.append(self._pool.submit(self._emit, rows))
        self.rows += len(rows)

    def _emit(self, rows):
        self._f.write(csv_rows(rows))

    def _finish_blocks(self):
        """Wait for every block; the first error of a block's write, or None."""
        error = None
        try:
            while self._pending:
                try:
                    self._pending.popleft().result()
                except Exception as e:  # the first is raised; the rest were on that file too
                    error = error or e
        finally:
            self._pool.shutdown(wait=True)
        return error

    def __exit__(self, *exc):
        if not self.npz:
            error = self._finish_blocks()
            if exc[0] is None and error is not None:  # the file is incomplete: removed
                self._ctx.__exit__(type(error), error, error.__traceback__)
                raise error
        if exc[0] is None and self.npz:
            data = np.concatenate(self._parts) if self._parts else np.zeros((0, len(self.columns)))
            np.savez(
                self._f,
                comments=np.array(self.comments),
                **{c: data[:, j] for j, c in enumerate(self.columns)},
            )
        return self._ctx.__exit__(*exc)
