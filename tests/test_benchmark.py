"""experiments/benchmark.py runs end to end (``--smoke``: tiny sizes), compares like with like,
and its contenders agree; every variant it names lowers to a program of its own.

Only that the script works and computes the same states as its comparators: no timing is
asserted (timings belong to the script's own output, never to tests).
"""

import json
import os
import pathlib
import subprocess
import sys

import jax
import pytest

pytest.importorskip("numba")

ROOT = pathlib.Path(__file__).parent.parent


@pytest.mark.slow
def test_benchmark_smoke_run(tmp_path):
    out = tmp_path / "smoke"
    env = {key: val for key, val in os.environ.items() if key != "XLA_FLAGS"}
    # The script's own device count, plus the suite's compile-time flags (tests/conftest.py).
    extra = os.environ.get("DQNAV_TEST_XLA_EXTRA", "")
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count=2 {extra}".strip()
    run = subprocess.run(
        [sys.executable, "experiments/benchmark.py", "--smoke", "--out", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    res = json.loads(out.with_suffix(".json").read_text())
    assert out.with_suffix(".md").read_text().startswith("#")
    rows = res["rows"]
    groups = {(r["title"], r["cores"], r["outputs"]): r["baseline"] for r in rows}
    # like with like: one device against one numba thread, two devices against numba prange
    # on two threads, final state against a loop writing the final state only
    assert groups[("one core", 1, "all states")] == "numba loop, 1 thread"
    assert groups[("one core", 1, "final state")] == "numba loop, 1 thread, θ_N only"
    assert groups[("two cores", 2, "all states")] == "numba prange, 2 threads"
    assert groups[("one trajectory", 1, "all states")] == "numba loop, 1 thread"
    whats = {(r["title"], r["what"]) for r in rows}
    for want in (
        ("one core", "integrate (default path)"),
        ("one core", "integrate states='final'"),
        ("two cores", "integrate_sharded (2 devices), inputs on the mesh"),
        ("NumPy per-step loop", "NumPy per-step loop (vectorised over the batch)"),
        ("gradient against forward", "grad wrt C, default adjoint (BlockedAdjoint)"),
        ("one trajectory", "integrate method='chunked'"),
        ("inputs as the user holds them (eager calls)", "integrate, host (NumPy) arrays"),
        (
            "inputs as the user holds them (eager calls)",
            "integrate_sharded (2 devices), host (NumPy) arrays",
        ),
    ):
        assert want in whats, want
    key = lambda r: (r["alg"], r["shape"], r["title"], r["cores"], r["outputs"])
    firsts = {}
    for r in rows:  # each comparison's ratios are to its first row, its baseline
        assert r["steps_per_s"] > 0 and r["ratio"] > 0 and r["cores_used"] >= 0, r
        first = firsts.setdefault(key(r), r)
        assert first["what"] == r["baseline"], (first, r)
    assert all(f["ratio"] == 1.0 for f in firsts.values())
    assert {"k=2 final", "k=2 chunked"} <= set(res["distinct"]), res["distinct"]
    # dqnav, numba and NumPy compute the same states from the same increments
    checks = set(res["checks"])  # k = 2 only in a smoke run
    assert checks >= {
        "k=2 numpy vs numba max|diff|",
        "k=2 default vs numba max|diff| 64x100",
        "k=2 final vs numba final max|diff| 64x100",
        "k=2 sharded vs numba max|diff| 64x100",
        "k=2 sharded from host arrays vs integrate max|diff| 64x100",
        "k=2 scan vs numba max|diff| 1x4000",
        "k=2 chunked vs numba max|diff| 1x4000",
    }, checks
    for name, diff in res["checks"].items():
        assert diff < (1e-6 if "float32" in name else 1e-13), (name, diff)
    assert res["copy_bandwidth_GBps"] > 0
    assert res["machine"]["xla_flags"] == env["XLA_FLAGS"]  # recorded as given


@pytest.mark.slow
def test_variants_lower_to_their_own_programs():
    """The benchmark's guard: each variant it would time compiles to a program other than
    the default's (the checkpointed gradient, the two-stage and reference paths), and a
    variant equal to the default is refused."""
    sys.path.insert(0, str(ROOT / "experiments"))
    try:
        from bench import variants
    finally:
        sys.path.pop(0)
    import dqnav

    if not jax.config.jax_enable_x64:
        pytest.skip("the guard lowers float64 programs")
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    names = [n for n in ("two-stage", "grad checkpointed") if variants.available(n)]
    assert "grad checkpointed" in names
    assert variants.check_distinct(alg, names, batch=2, steps=1100) == names
    same = variants.Variant("default under another name", (("method", "scan"),))
    variants.FORWARD["same"] = same
    try:
        with pytest.raises(RuntimeError, match="same program as the default"):
            variants.check_distinct(alg, ["same"], batch=2, steps=40)
    finally:
        del variants.FORWARD["same"]
