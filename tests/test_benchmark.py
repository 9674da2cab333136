"""experiments/benchmark.py runs end to end (``--smoke``: tiny sizes) and its contenders agree.

Only that the script works and computes the same states as its comparators: no timing is
asserted (timings belong to the script's own output, never to tests).
"""

import json
import os
import pathlib
import subprocess
import sys

import pytest

pytest.importorskip("numba")

ROOT = pathlib.Path(__file__).parent.parent


@pytest.mark.slow
def test_benchmark_smoke_run(tmp_path):
    out = tmp_path / "smoke"
    env = {key: val for key, val in os.environ.items() if key != "XLA_FLAGS"}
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
    assert (out.with_suffix(".md")).read_text().startswith("#")
    whats = {row["what"] for row in res["rows"]}
    for contender in (
        "numba scalar loop (1 core)",
        "NumPy per-step loop (vectorised over batch)",
        "dqnav integrate, batched call",
        "dqnav integrate_sharded (2 CPU devices)",
        "dqnav grad wrt C of trajectory loss",
        "dqnav integrate method='chunked'",
        "dqnav integrate method='associative'",
    ):
        assert contender in whats, contender
    assert all(row["steps_per_s"] > 0 for row in res["rows"])
    # dqnav, numba and NumPy compute the same states from the same increments
    checks = set(res["checks"])  # k = 2 only in a smoke run
    assert checks >= {
        "k=2 numpy vs numba max|diff|",
        "k=2 dqnav vs numba max|diff| 64x100",
        "k=2 sharded vs numba max|diff| 64x100",
        "k=2 dqnav integrate states='final' (θ_N only) vs numba final max|diff|",
        "k=2 float32 vs numba float64 max|diff|",
        "k=2 scan vs numba max|diff| 1x4000",
        "k=2 associative vs numba max|diff| 1x4000",
        "k=2 chunked vs numba max|diff| 1x4000",
    }, checks
    for name, diff in res["checks"].items():
        assert diff < (1e-6 if "float32" in name else 1e-13), (name, diff)
    assert res["copy_bandwidth_GBps"] > 0
    assert res["machine"]["xla_flags"] == "--xla_force_host_platform_device_count=2"
