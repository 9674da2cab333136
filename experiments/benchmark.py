"""Throughput of dqnav.integrate against numba and NumPy loops of one algorithm, like with like.

Everything runs in one process, on the same increments, float64 unless stated. Each
comparison (``bench/cases.py``) times its contenders alternately in one loop and reports
medians and ratios to its first row; its contenders use the same cores (one core: dqnav on
one device against the numba loop on one thread; two cores: ``integrate_sharded`` over two
host devices against the numba loop parallel over the batch) and write the same output
(every state on both sides, or the final state on both sides). Shapes: k = 2 and k = 4
algorithms, 1 000 × 1 000 steps and one trajectory of 2·10⁵ steps (``--full``: also
10 000 × 1 000, and 10⁶ steps).

    python experiments/benchmark.py            # a few minutes on 2 cores
    python experiments/benchmark.py --full     # longer
    python experiments/benchmark.py --smoke    # tiny sizes: checks the script (the tests run it)

On Linux the script re-runs itself with XLA:CPU's buffers on transparent huge pages, as
NumPy's are (``--no-hugepages`` keeps glibc's default; see ``_hugepages.py``). Results:
``experiments/results/benchmark[_full].{json,md}``.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _hugepages import with_hugepages

    with_hugepages()  # before anything is imported or allocated

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import shlex  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from bench import cases, report, timing, variants  # noqa: E402

import dqnav  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="also 10 000 x 1 000; N = 10^6")
    ap.add_argument("--reps", type=int, default=5, help="rounds of each comparison (median)")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, k = 2 only")
    ap.add_argument("--out", type=Path, default=None, help="results stem (.json and .md)")
    ap.add_argument("--no-hugepages", action="store_true", help="keep glibc's default pages")
    args = ap.parse_args(argv)
    batches = [(1000, 1000), (10000, 1000)] if args.full else [(1000, 1000)]
    N_long, N_numpy, reps = (1_000_000 if args.full else 200_000), 500, args.reps
    if args.smoke:
        batches, N_long, N_numpy, reps = [(64, 100)], 4000, 50, 1
    algs = {"k=2": dqnav.lebedev(2, 1, 0, 2, 1), "k=4": dqnav.lebedev(4, 2, 0, 4, 2)}
    if args.smoke:  # the k = 4 rows run the same code
        del algs["k=4"]
    mesh = dqnav.batch_mesh()
    cores = timing.usable_cores()
    ndev = len(mesh.devices)
    if len(cores) < ndev:
        raise SystemExit(f"{ndev} devices but only {len(cores)} usable cores: like with like fails")
    mode = "--smoke" if args.smoke else "--full" if args.full else "fast defaults"
    command = shlex.join(["python", "experiments/benchmark.py", *(argv or sys.argv[1:])])
    flags = os.environ.get("XLA_FLAGS", "")
    if flags != "--xla_force_host_platform_device_count=2":  # the caller's flags: recorded
        command = f"XLA_FLAGS={shlex.quote(flags)} {command}"
    res = dict(
        machine=report.machine(), mode=mode, reps=reps, rows=[], checks={}, command=command,
    )  # fmt: skip
    bw = timing.copy_bandwidth()
    res["copy_bandwidth_GBps"] = bw / 1e9
    print(f"NumPy copy bandwidth: {bw / 1e9:.1f} GB/s (read + write)", flush=True)
    ctx = cases.Context(
        res=res, reps=reps, mesh=mesh, one_core=cores[:1], mesh_cores=cores[:ndev],
        smoke=args.smoke, N_numpy=N_numpy, N_long=N_long,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    for name, alg in algs.items():
        names = [v for v in (*variants.FORWARD, *variants.GRADIENT) if ctx.wanted(v)]
        res.setdefault("distinct", []).extend(
            f"{name} {v}" for v in variants.check_distinct(alg, names)
        )
        for B, N in batches:
            cases.bench_batch(ctx, name, alg, B, N, rng)
        cases.bench_long(ctx, name, alg, rng)
    res["pyins"] = time_pyins(rng, 5000 if args.smoke else 1_000_000 if args.full else 100_000)
    res["max_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res["machine"]["load_average_at_end"] = os.getloadavg()
    out = args.out or (
        Path("/tmp/benchmark_smoke") if args.smoke else RESULTS / f"benchmark{'_full' * args.full}"
    )
    if args.no_hugepages and args.out is None:
        out = out.with_name(out.name + "_nohugepages")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=str))
    out.with_suffix(".md").write_text(report.markdown(res))
    print(f"wrote {out.with_suffix('.json')} and .md")


def time_pyins(rng, N):
    """python-ins (PyPI, numba kernel), as context only: its own Earth-referenced strapdown."""
    try:
        import pandas as pd
        from pyins import strapdown
    except Exception as e:  # noqa: BLE001
        return dict(available=False, reason=f"{type(e).__name__}: {e}")
    dt = 0.01
    imu = pd.DataFrame(
        np.hstack([rng.normal(size=(N + 1, 3)) * 1e-3, rng.normal(size=(N + 1, 3)) * 1e-2]),
        index=np.arange(N + 1) * dt,
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )
    pva = pd.Series(
        dict(lat=50.0, lon=30.0, alt=0.0, VN=0.0, VE=0.0, VD=0.0, roll=0.0, pitch=0.0, heading=0.0)
    )
    inc = strapdown.compute_increments_from_imu(imu, "increment")

    def both():
        strapdown.Integrator(pva).integrate(strapdown.compute_increments_from_imu(imu, "increment"))

    try:
        both()
        (t_all, _), (t_int, _) = timing.interleaved(
            [both, lambda: strapdown.Integrator(pva).integrate(inc)], 3
        )
    except Exception as e:  # noqa: BLE001
        return dict(available=True, ran=False, reason=f"{type(e).__name__}: {e}")
    print(f"\npython-ins Integrator, one trajectory: {N / t_int / 1e6:.2f} Msteps/s", flush=True)
    return dict(
        available=True, ran=True, N=N, steps_per_s_integrator=N / t_int,
        steps_per_s_with_increments=N / t_all,
    )  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
