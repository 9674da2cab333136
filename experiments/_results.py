"""Shared by the experiment scripts: where results go and how tables are written.

Every table is kept once, in full, as ``results/<stem>.csv``. Its ``results/<stem>.md`` is a
summary for reading: a title, the command that wrote it, the machine, where the full table
is, and either the table itself (when it is short) or the script's summary of it (key rows,
counts, a pivot). The summary is built from the rows alone, so :func:`rewrite_markdown`
rebuilds a stored ``.md`` from its ``.csv`` without re-running the experiment.
"""

from __future__ import annotations

import csv
import os
import pathlib
import platform
import sys

RESULTS = pathlib.Path(__file__).resolve().parent / "results"

#: Tables of at most this many rows are shown whole in their .md; longer ones by a summary.
MAX_MD_ROWS = 40


def markdown_table(rows, keys=None, digits: int | None = None) -> list[str]:
    """Lines of a Markdown table of dict rows (columns: ``keys``, default the first row's);
    ``digits``: floats shown to that many significant digits (default: in full)."""
    if not rows:
        return ["(no rows)"]
    keys = list(rows[0]) if keys is None else list(keys)

    def cell(v):
        if digits is not None and isinstance(v, float):
            v = f"{v:.{digits}g}"
        return str(v).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(map(cell, keys)) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(r.get(k, "")) for k in keys) + " |" for r in rows]
    return lines


def pivot(rows, index, column, value) -> list[dict]:
    """Rows keyed by ``index`` (a key or a tuple of keys), one column per ``column`` value.

    ``value`` is a key or a function of the row; order of first appearance is kept.
    """
    index = (index,) if isinstance(index, str) else tuple(index)
    get = value if callable(value) else (lambda r: r[value])
    out: dict[tuple, dict] = {}
    for r in rows:
        key = tuple(r[i] for i in index)
        out.setdefault(key, {i: r[i] for i in index})[r[column]] = get(r)
    return list(out.values())


def machine() -> str:
    """One line naming the machine and the versions that matter for the results."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = [f"Python {platform.python_version()}"]
    for name in ("jax", "numpy", "numba", "pyins"):  # those the experiment has imported
        if (mod := sys.modules.get(name)) is not None:
            versions.append(f"{name} {getattr(mod, '__version__', '?')}")
    return f"{cpu}, {os.cpu_count()} CPUs; " + ", ".join(versions)


def _command() -> str | None:
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is None or pathlib.Path(path).resolve().parent != RESULTS.parent:
        return None
    return " ".join(["python", f"experiments/{pathlib.Path(path).name}", *sys.argv[1:]])


def _title(stem: str) -> str:
    main = sys.modules.get("__main__")
    doc = (getattr(main, "__doc__", None) or "").strip()
    return " ".join(doc.split("\n\n")[0].split()).rstrip(".") if doc and _command() else stem


def write_markdown(
    rows,
    stem: str,
    *,
    keys=None,
    title: str | None = None,
    command: str | None = None,
    notes=(),
    summary=None,
    max_rows: int = MAX_MD_ROWS,
    directory=None,
    machine_line: str | None = None,
    digits: int | None = None,
):
    """Write results/<stem>.md: the summary of a table whose rows are in <stem>.csv.

    ``summary(rows)`` returns a list of (heading, rows) tables shown instead of the whole
    table when it has more than ``max_rows`` rows (default: its first ``max_rows`` rows).
    ``command`` defaults to the running script's command line, ``title`` to the first line of
    its docstring, ``machine_line`` to :func:`machine` (pass it when the rows were computed
    elsewhere, as :func:`rewrite_markdown` does), ``digits`` to :func:`markdown_table`.
    """
    directory = pathlib.Path(directory or RESULTS)
    directory.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0]) if keys is None and rows else keys
    command = command or _command()
    lines = [f"# {title or _title(stem)}", ""]
    if command:
        lines += [f"Command: `{command}`", ""]
    lines += [f"Machine: {machine_line or machine()}", ""]
    lines += [f"Full table: `{stem}.csv` ({len(rows)} rows)."]
    for note in notes:
        lines += ["", note]
    if len(rows) <= max_rows:
        tables = [(None, [{k: r[k] for k in keys} for r in rows])]
    elif summary is not None:
        tables = summary(rows)
    else:
        tables = [
            (f"The first {max_rows} rows", [{k: r[k] for k in keys} for r in rows[:max_rows]])
        ]
    for heading, table in tables:
        lines.append("")
        if heading:
            lines += [f"**{heading}**", ""]
        lines += markdown_table(table, digits=digits)
    (directory / f"{stem}.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_table(rows, stem: str, skip=("result",), **markdown):
    """Write a list of dict rows as results/<stem>.csv (all of them) and its summary .md.

    Keys named in ``skip`` (e.g. the fitted result objects kept for plotting) are left out;
    ``markdown`` goes to :func:`write_markdown` (``title``, ``command``, ``notes``,
    ``summary``, ``max_rows``, ``digits``).
    """
    RESULTS.mkdir(exist_ok=True)
    keys = [k for k in rows[0] if k not in skip]
    with open(RESULTS / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in keys})
    write_markdown(rows, stem, keys=keys, **markdown)


def read_table(stem: str, directory=None) -> list[dict]:
    """The rows of results/<stem>.csv, as strings."""
    with open(
        pathlib.Path(directory or RESULTS) / f"{stem}.csv", newline="", encoding="utf-8"
    ) as f:
        return list(csv.DictReader(f))


#: What a rebuilt .md says of the machine: the .csv does not record it.
NOT_RECORDED = "not recorded with the stored .csv (the .md was rebuilt from it)"


def rewrite_markdown(stem: str, **markdown):
    """Rebuild results/<stem>.md from the stored results/<stem>.csv (no experiment re-run)."""
    markdown.setdefault("machine_line", NOT_RECORDED)
    write_markdown(read_table(stem), stem, **markdown)
