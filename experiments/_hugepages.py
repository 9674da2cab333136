"""Run an experiment with XLA:CPU's buffers on transparent huge pages, as NumPy's are.

Shared by the benchmark scripts (call :func:`with_hugepages` first thing, before anything is
imported or allocated); ``--no-hugepages`` on their command line keeps glibc's default.
"""

from __future__ import annotations

import os
import sys

_HUGETLB = "glibc.malloc.hugetlb=1"


def with_hugepages():
    """Re-run this script with XLA:CPU's buffers on transparent huge pages, as NumPy's are.

    NumPy asks the kernel for huge pages (``madvise``) for large arrays, so the numba
    comparator's arrays get them, whereas XLA:CPU takes its buffers from glibc's ``malloc``,
    which does not: with transparent huge pages in ``madvise`` mode every fresh output costs
    one page fault per 4 KiB. glibc ≥ 2.35 makes ``malloc`` ask for huge pages too with the
    start-up tunable ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``; read at process start, it
    takes a re-execution. Both contenders then run with the same page policy.
    """
    if sys.platform != "linux" or "--no-hugepages" in sys.argv:
        return
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    if "glibc.malloc.hugetlb" in tunables:
        return
    try:
        with open("/sys/kernel/mm/transparent_hugepage/enabled") as f:
            if "[madvise]" not in f.read():
                return  # "always": malloc's memory gets huge pages anyway; "never": none can
    except OSError:
        return
    env = dict(os.environ, GLIBC_TUNABLES=":".join(filter(None, (tunables, _HUGETLB))))
    os.execve(sys.executable, [sys.executable, *sys.argv], env)
