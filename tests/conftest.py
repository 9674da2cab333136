"""Test configuration: float64 and strict dtype promotion (catches silent precision loss).

``DQNAV_TEST_X64=0`` runs the suite with JAX's default float32 instead (x64 off);
``tests/test_x64_off.py`` runs every test marked ``both_modes`` that way in a subprocess, so
the core checks hold in both modes. Tolerances in such tests scale with the dtype's epsilon.
"""

import atexit
import os
import shutil
import subprocess
import sys
import tempfile

# Compile time, not semantics. Most of the suite's time is XLA compiling small programs, so
# the tests compile with LLVM's optimisation level 0 and with XLA:CPU's elemental emitters for
# fusions instead of its MLIR fusion emitters (``--xla_cpu_use_fusion_emitters=false``: the
# kernel's gradient and tangent programs compile in half the time). Neither changes the
# arithmetic asked for (no fast-math or reassociation either way), but where LLVM contracts a
# product and a sum into an FMA, and the transcendental functions' last bits, may differ: no
# test compares with values computed under other flags, the notebooks' stated numbers are
# rounded, and the float32 claims that rounding decides are marked ``default_xla`` and run
# with the default flags by tests/test_x64_off.py. The tests also share one
# persistent compilation cache among
# the pytest-xdist workers and every subprocess they start (the x64-off rerun, notebooks, the
# command line, the benchmark smoke run): a program one process compiled, another loads
# (every program, however quick to compile: many are small eager operations).
# Both are environment variables, inherited by subprocesses; the cache is a fresh directory
# per run, removed at exit by the process that made it. ``DQNAV_TEST_XLA_DEFAULT=1`` keeps
# XLA's default optimisation level (what users and the benchmarks get).
# Subprocesses that set XLA_FLAGS themselves (a forced device count) add
# $DQNAV_TEST_XLA_EXTRA to them.
_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
_SERIAL_CODEGEN = "--xla_cpu_parallel_codegen_split_count=1"
DEFAULT_XLA = os.environ.get("DQNAV_TEST_XLA_DEFAULT") == "1"


def _xla_accepts(flag: str) -> bool:
    """Whether this jaxlib's XLA knows ``flag`` (XLA aborts the process on an unknown flag:
    probed once, in a subprocess, before any test imports JAX)."""
    env = dict(os.environ, XLA_FLAGS=flag, JAX_PLATFORMS="cpu")
    probe = [sys.executable, "-c", "import jax; jax.devices()"]
    try:
        return subprocess.run(probe, env=env, capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


if not DEFAULT_XLA:
    if "DQNAV_TEST_XLA_EXTRA" not in os.environ:
        # The elemental emitters' flag is recent (older jaxlibs, which pyproject allows, do
        # not know it) and may be retired: used only where XLA accepts it.
        _extra = "--xla_backend_optimization_level=0"
        if _xla_accepts(_EMITTERS):
            _extra = f"{_extra} {_EMITTERS}"
        # One LLVM module per program: the 1-hour navigation program of test_nav_pyins
        # segfaulted inside XLA:CPU's compile in 2 of 3 whole-suite runs (never alone, with
        # the same program), which points at its parallel codegen under load.
        if _xla_accepts(_SERIAL_CODEGEN):
            _extra = f"{_extra} {_SERIAL_CODEGEN}"
        os.environ["DQNAV_TEST_XLA_EXTRA"] = _extra
    _flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" not in _flags:
        os.environ["XLA_FLAGS"] = f"{_flags} {os.environ['DQNAV_TEST_XLA_EXTRA']}".strip()
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="dqnav-tests-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
# The CLI's own persistent cache (in-process CLI tests): the session's, not the user's
# ~/.cache/dqnav (tests that check the cache set their own).
os.environ.setdefault("DQNAV_CACHE_DIR", os.environ["JAX_COMPILATION_CACHE_DIR"])

import jax  # noqa: E402
import pytest  # noqa: E402

X64 = os.environ.get("DQNAV_TEST_X64", "1") != "0"
jax.config.update("jax_enable_x64", X64)
jax.config.update("jax_numpy_dtype_promotion", "strict")


# The longest single tests (a subprocess each, about a minute on the 2-core machine): first of all.
_FIRST = ("test_x64_off.py", "test_notebooks.py", "test_benchmark.py", "test_sharding.py")


def pytest_runtest_setup(item):
    """Tests marked ``default_xla`` run only under XLA's default flags (see test_x64_off.py)."""
    if item.get_closest_marker("default_xla") is not None and not DEFAULT_XLA:
        pytest.skip(
            "a rounding-level claim about XLA's default compilation: run by "
            "tests/test_x64_off.py with the default flags (x64 on and off)"
        )


def pytest_collection_modifyitems(config, items):
    """The longest tests first, then those marked ``slow`` (stable sort, else file order).

    The suite runs on two pytest-xdist workers (``--dist worksteal``: each starts on its
    share of this order and takes tests from the other's queue when it runs dry): started
    first, the long ones never leave one worker finishing the last while the other idles
    (the x64-off rerun, started last, was the whole tail).
    """

    def rank(item):
        if item.get_closest_marker("slow") is None:
            return 2
        return 0 if item.path.name in _FIRST else 1

    items.sort(key=rank)
