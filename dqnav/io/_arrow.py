"""pyarrow's CSV module where pyarrow is installed (the ``io`` and ``test`` extras): the one
optional import that the text reader (:mod:`._text`) and the CSV writer (:mod:`._write`)
share."""

from __future__ import annotations

__all__ = ["arrow_csv"]


def arrow_csv():
    """(pyarrow, pyarrow.csv), or None without pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pc
    except ImportError:  # pragma: no cover - pyarrow is in the io and test extras
        return None
    return pa, pc
