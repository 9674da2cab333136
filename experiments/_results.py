"""Shared by the experiment scripts: where results go and how tables are written."""

from __future__ import annotations

import csv
import pathlib

RESULTS = pathlib.Path(__file__).resolve().parent / "results"


def write_table(rows, stem: str, skip=("result",)):
    """Write a list of dict rows as results/<stem>.csv and results/<stem>.md.

    Keys named in ``skip`` (e.g. the fitted result objects kept for plotting) are left out.
    """
    RESULTS.mkdir(exist_ok=True)
    keys = [k for k in rows[0] if k not in skip]
    with open(RESULTS / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in keys})
    with open(RESULTS / f"{stem}.md", "w") as f:
        f.write("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys) + "\n")
        for r in rows:
            f.write("| " + " | ".join(str(r[k]) for k in keys) + " |\n")
