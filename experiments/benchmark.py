"""Throughput of dqnav.integrate beside a NumPy and a numba per-step loop of the same algorithm.

Everything is measured in one run, on the same increments, float64 unless stated:

- dqnav ``integrate`` (jitted, warm; compile time reported separately) for a k = 2 and a k = 4
  algorithm: batches (B × N under ``vmap`` and as a batched call, and sharded over two CPU
  devices) and one long trajectory with ``method="scan"``, ``"associative"`` and ``"chunked"``;
- a numba-compiled scalar per-step loop and a NumPy per-step loop (vectorised over the batch)
  computing the same states θ_0 … θ_N from the same increments — checked to agree with dqnav;
- the gradient of a scalar loss of the whole trajectory with respect to the coefficients C;
- ``states="final"`` (θ_N only, batched and sharded): less output than the numba loop,
  which writes every state, so those rows are labelled and not like-for-like;
- float32; peak memory (XLA's buffer assignment for the compiled program); a roofline line from
  the bytes per step and a NumPy-copy bandwidth measurement; python-ins (PyPI) as context.

Usage: ``python experiments/benchmark.py`` (fast, a few minutes on 2 cores) or ``--full``
(B = 10 000 and N = 10⁶ everywhere). On Linux the script re-runs itself with XLA:CPU's
buffers on huge pages, as NumPy's are (``_with_hugepages``; ``--no-hugepages`` to keep glibc's
default). Results: ``experiments/results/benchmark[_full].{json,md}``.
"""

from __future__ import annotations

import os
import sys

_THP = "/sys/kernel/mm/transparent_hugepage/enabled"
_HUGETLB = "glibc.malloc.hugetlb=1"


def _with_hugepages():
    """Re-run this script with XLA:CPU's buffers on transparent huge pages, as NumPy's are.

    NumPy asks the kernel for huge pages (``madvise``) for its large arrays, so the numba
    comparator's arrays get them, whereas XLA:CPU takes its buffers from glibc's ``malloc``,
    which does not: on a kernel whose transparent huge pages are in ``madvise`` mode (a
    common default, this machine's too), every fresh output then costs one page fault per
    4 KiB (16 000 faults for the 64 MB of states of 1 000 × 1 000 steps; NumPy 552 for
    640 MB). glibc ≥ 2.35 makes ``malloc`` ask for huge pages too with the start-up tunable
    ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``; being read at process start, it takes a
    re-execution. Both contenders then run with the same page policy. ``--no-hugepages``
    keeps the default (docs/performance.md gives figures both ways).
    """
    if sys.platform != "linux" or "--no-hugepages" in sys.argv:
        return
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    if "glibc.malloc.hugetlb" in tunables:
        return
    try:
        with open(_THP) as f:
            if "[madvise]" not in f.read():
                return  # "always": malloc's memory gets huge pages anyway; "never": none can
    except OSError:
        return
    env = dict(os.environ, GLIBC_TUNABLES=":".join(filter(None, (tunables, _HUGETLB))))
    os.execve(sys.executable, [sys.executable, *sys.argv], env)


if __name__ == "__main__":
    _with_hugepages()  # before anything is imported or allocated

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402

import dqnav  # noqa: E402
from dqnav._quaternion import _COS_HALF, _SINC_HALF  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
_BETA = tuple(-2.0 * (i + 1) * _SINC_HALF[i + 1] for i in range(len(_SINC_HALF) - 1))


# --------------------------------------------------------------------------------------------
# Comparators: the same algorithm (bilinear coning, its transference, exp_dual, chain product,
# renormalisation) and the same outputs (all states θ_0 … θ_N), step by step.
# --------------------------------------------------------------------------------------------
@numba.njit(cache=False, fastmath=False)
def _horner(x, c):
    acc = c[len(c) - 1]
    for i in range(len(c) - 2, -1, -1):
        acc = acc * x + c[i]
    return acc


@numba.njit(cache=False)
def numba_chain(p, b, D, k, history, cosc, sincc, betac, out):
    """One trajectory: p, b (n, 3); D = C − Cᵀ (W, W); out (N + 1, 8) with out[0] = θ_0."""
    W = history + k
    N = out.shape[0] - 1
    t = out[0].copy()
    for i in range(N):
        base = i * k
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        for a in range(history, W):
            r = base + a
            f0 += p[r, 0]
            f1 += p[r, 1]
            f2 += p[r, 2]
            g0 += b[r, 0]
            g1 += b[r, 1]
            g2 += b[r, 2]
        for a in range(W):
            ra = base + a
            pa0, pa1, pa2 = p[ra, 0], p[ra, 1], p[ra, 2]
            ba0, ba1, ba2 = b[ra, 0], b[ra, 1], b[ra, 2]
            for c in range(a + 1, W):
                d = D[a, c]
                if d == 0.0:
                    continue
                rc = base + c
                pc0, pc1, pc2 = p[rc, 0], p[rc, 1], p[rc, 2]
                bc0, bc1, bc2 = b[rc, 0], b[rc, 1], b[rc, 2]
                f0 += d * (pa1 * pc2 - pa2 * pc1)
                f1 += d * (pa2 * pc0 - pa0 * pc2)
                f2 += d * (pa0 * pc1 - pa1 * pc0)
                g0 += d * (ba1 * pc2 - ba2 * pc1 + pa1 * bc2 - pa2 * bc1)
                g1 += d * (ba2 * pc0 - ba0 * pc2 + pa2 * bc0 - pa0 * bc2)
                g2 += d * (ba0 * pc1 - ba1 * pc0 + pa0 * bc1 - pa1 * bc0)
        x = f0 * f0 + f1 * f1 + f2 * f2
        dd = f0 * g0 + f1 * g1 + f2 * g2
        if x < 1.0:
            cc = _horner(x, cosc)
            al = _horner(x, sincc)
            be = _horner(x, betac)
        else:
            nrm = math.sqrt(x)
            cc = math.cos(0.5 * nrm)
            al = math.sin(0.5 * nrm) / nrm
            be = (al - 0.5 * cc) / x
        l0, l1, l2, l3 = cc, al * f0, al * f1, al * f2
        m0 = -0.5 * al * dd
        m1 = al * g0 - be * dd * f0
        m2 = al * g1 - be * dd * f1
        m3 = al * g2 - be * dd * f2
        a0, a1, a2, a3, e0, e1, e2, e3 = t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7]
        r0 = a0 * l0 - a1 * l1 - a2 * l2 - a3 * l3
        r1 = a0 * l1 + a1 * l0 + a2 * l3 - a3 * l2
        r2 = a0 * l2 - a1 * l3 + a2 * l0 + a3 * l1
        r3 = a0 * l3 + a1 * l2 - a2 * l1 + a3 * l0
        s0 = a0 * m0 - a1 * m1 - a2 * m2 - a3 * m3 + e0 * l0 - e1 * l1 - e2 * l2 - e3 * l3
        s1 = a0 * m1 + a1 * m0 + a2 * m3 - a3 * m2 + e0 * l1 + e1 * l0 + e2 * l3 - e3 * l2
        s2 = a0 * m2 - a1 * m3 + a2 * m0 + a3 * m1 + e0 * l2 - e1 * l3 + e2 * l0 + e3 * l1
        s3 = a0 * m3 + a1 * m2 - a2 * m1 + a3 * m0 + e0 * l3 + e1 * l2 - e2 * l1 + e3 * l0
        inv = 1.0 / math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
        r0 *= inv
        r1 *= inv
        r2 *= inv
        r3 *= inv
        s0 *= inv
        s1 *= inv
        s2 *= inv
        s3 *= inv
        dot = r0 * s0 + r1 * s1 + r2 * s2 + r3 * s3
        t[0], t[1], t[2], t[3] = r0, r1, r2, r3
        t[4], t[5], t[6], t[7] = s0 - dot * r0, s1 - dot * r1, s2 - dot * r2, s3 - dot * r3
        out[i + 1] = t


@numba.njit(cache=False)
def numba_batch(p, b, D, k, history, cosc, sincc, betac, out):
    """Trajectories one after another on one core: p, b (B, n, 3), out (B, N + 1, 8)."""
    for j in range(p.shape[0]):
        numba_chain(p[j], b[j], D, k, history, cosc, sincc, betac, out[j])


@numba.njit(cache=False, parallel=True)
def numba_batch_parallel(p, b, D, k, history, cosc, sincc, betac, out):
    """The same with ``prange`` over trajectories (all cores)."""
    for j in numba.prange(p.shape[0]):
        numba_chain(p[j], b[j], D, k, history, cosc, sincc, betac, out[j])


def _numba_args(alg, dtype=np.float64):
    C = np.asarray(alg.C, np.float64)
    return (
        (C - C.T).astype(dtype),
        alg.k,
        alg.history,
        np.asarray(_COS_HALF, dtype),
        np.asarray(_SINC_HALF, dtype),
        np.asarray(_BETA, dtype),
    )


def run_numba(alg, p, b, parallel=False):
    """p, b numpy (B, n, 3) → states (B, N + 1, 8); θ_0 = identity."""
    B, n, _ = p.shape
    N = (n - alg.history) // alg.k
    out = np.zeros((B, N + 1, 8), p.dtype)
    out[:, 0, 0] = 1.0
    (numba_batch_parallel if parallel else numba_batch)(p, b, *_numba_args(alg, p.dtype), out)
    return out


def run_numpy(alg, p, b):
    """A NumPy per-step loop vectorised over the batch: p, b (B, n, 3) → (B, N + 1, 8)."""
    D, k, history, cosc, sincc, betac = _numba_args(alg)
    B, n, _ = p.shape
    W = history + k
    N = (n - history) // k
    out = np.zeros((B, N + 1, 8))
    out[:, 0, 0] = 1.0
    t = out[:, 0].T.copy()  # (8, B)

    def horner(x, c):
        acc = np.full_like(x, c[-1])
        for ci in c[-2::-1]:
            acc = acc * x + ci
        return acc

    for i in range(N):
        P = p[:, i * k : i * k + W]  # (B, W, 3)
        Bw = b[:, i * k : i * k + W]
        f = P[:, history:].sum(1)
        g = Bw[:, history:].sum(1)
        for a in range(W):
            for c in range(a + 1, W):
                if D[a, c] != 0.0:
                    f += D[a, c] * np.cross(P[:, a], P[:, c])
                    g += D[a, c] * (np.cross(Bw[:, a], P[:, c]) + np.cross(P[:, a], Bw[:, c]))
        x = np.einsum("bi,bi->b", f, f)
        dd = np.einsum("bi,bi->b", f, g)
        small = x < 1.0
        nrm = np.sqrt(np.where(small, 1.0, x))
        cc = np.where(small, horner(x, cosc), np.cos(0.5 * nrm))
        al = np.where(small, horner(x, sincc), np.sin(0.5 * nrm) / nrm)
        be = np.where(small, horner(x, betac), (np.sin(0.5 * nrm) / nrm - 0.5 * cc) / x)
        lam = np.stack([cc, al * f[:, 0], al * f[:, 1], al * f[:, 2]])
        m = np.concatenate([(-0.5 * al * dd)[None], (al[:, None] * g - (be * dd)[:, None] * f).T])
        r = _np_qmul(t[:4], lam)
        s = _np_qmul(t[:4], m) + _np_qmul(t[4:], lam)
        inv = 1.0 / np.sqrt((r * r).sum(0))
        r *= inv
        s *= inv
        s -= (r * s).sum(0) * r
        t = np.concatenate([r, s])
        out[:, i + 1] = t.T
    return out


def _np_qmul(a, b):
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ]
    )


# --------------------------------------------------------------------------------------------
# Timing helpers
# --------------------------------------------------------------------------------------------
def best_of(fn, reps):
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return min(ts)


def best_of_interleaved(fns, reps):
    """Best time of each of ``fns``, run alternately: the machine's drift hits all alike.

    In each round every function runs twice in a row and only the second run is timed, so
    that each is measured warm (its caches and freshly freed buffers its own), as in
    :func:`best_of`, and not in the state the previous contender left behind.
    """
    best = [float("inf")] * len(fns)
    for _ in range(reps):
        for i, fn in enumerate(fns):
            jax.block_until_ready(fn())
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def alternate(res, name, shape, steps, contenders, reps):
    """Headline ratios again, numba and dqnav contenders timed alternately in one loop.

    ``contenders``: (label, zero-argument callable) pairs, the first being the numba loop.
    The rows above time each program in turn, minutes apart on a shared machine; these
    ratios do not carry that drift. Recorded in ``res["alternate"]`` and printed.
    """
    times = best_of_interleaved([fn for _, fn in contenders], max(reps, 5))
    entry = dict(alg=name, shape=shape, numba_steps_per_s=steps / times[0], ratios={})
    for (label, _), t in zip(contenders[1:], times[1:], strict=True):
        entry["ratios"][label] = times[0] / t
    res.setdefault("alternate", []).append(entry)
    print(
        f"{name} {shape} timed alternately (x numba at {steps / times[0] / 1e6:.2f} Msteps/s): "
        + ", ".join(f"{k} {v:.2f}" for k, v in entry["ratios"].items()),
        flush=True,
    )


def time_jax(f, args, steps, reps):
    """Compile time, best run time and XLA's memory figures of jit(f)(*args).

    Returns (figures, output, call): ``call`` runs the compiled program again (zero arguments),
    for the alternate timing, so that nothing is compiled twice.
    """
    t0 = time.perf_counter()
    compiled = jax.jit(f).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)
    run_s = best_of(lambda: compiled(*args), reps)
    mem = compiled.memory_analysis()
    peak = None
    if mem is not None:
        peak = int(
            mem.argument_size_in_bytes
            + mem.output_size_in_bytes
            + mem.temp_size_in_bytes
            - mem.alias_size_in_bytes
        )
    figures = dict(
        compile_s=compile_s, run_s=run_s, steps=steps, steps_per_s=steps / run_s, peak_bytes=peak
    )
    return figures, out, lambda: compiled(*args)


def states8(theta):
    return np.concatenate([np.asarray(theta.real), np.asarray(theta.dual)], axis=-1)


def copy_bandwidth(nbytes=512 * 2**20, reps=5):
    a = np.ones(nbytes // 8)
    c = np.empty_like(a)
    t = best_of(lambda: np.copyto(c, a), reps)
    return 2 * nbytes / t  # read + write


def machine():
    info = dict(
        python=platform.python_version(),
        jax=jax.__version__,
        numba=numba.__version__,
        numpy=np.__version__,
        devices=[str(d) for d in jax.devices()],
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        glibc_tunables=os.environ.get("GLIBC_TUNABLES", ""),
        cpu_count=os.cpu_count(),
    )
    try:
        info["transparent_hugepage"] = Path(_THP).read_text().strip()
    except OSError:
        pass
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        keep = ("Model name", "CPU(s):", "Thread(s) per core", "L2 cache", "L3 cache", "Flags")
        for line in lscpu.splitlines():
            key = line.split(":")[0].strip()
            if any(line.startswith(k) for k in keep):
                val = line.split(":", 1)[1].strip()
                if key == "Flags":
                    val = " ".join(f for f in val.split() if f.startswith(("avx", "fma")))
                info[key] = val
    except OSError:
        pass
    try:
        info["load_average_at_start"] = os.getloadavg()
    except OSError:
        pass
    return info


# --------------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--full", action="store_true", help="B = 1000 and 10 000, N = 10^6")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="tiny sizes and k = 2 only, to check the script (the test suite runs it)",
    )
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument(
        "--no-hugepages",
        action="store_true",
        help="keep glibc's default (XLA:CPU buffers on 4 KiB pages; see _with_hugepages)",
    )
    args = ap.parse_args(argv)
    full = args.full
    batches = [(1000, 1000), (10000, 1000)] if full else [(1000, 1000)]
    N_long = 1_000_000 if full else 200_000
    N_numpy = 2000 if full else 500
    reps = args.reps
    if args.smoke:
        batches, N_long, N_numpy, reps = [(64, 100)], 4000, 50, 1
    rng = np.random.default_rng(0)
    algs = {"k=2": dqnav.lebedev(2, 1, 0, 2, 1), "k=4": dqnav.lebedev(4, 2, 0, 4, 2)}
    if args.smoke:  # the k = 4 rows run the same code: one algorithm checks the script
        del algs["k=4"]
    res = dict(machine=machine(), full=full, rows=[], checks={})
    bw = copy_bandwidth()
    res["copy_bandwidth_GBps"] = bw / 1e9
    print(f"NumPy copy bandwidth: {bw / 1e9:.1f} GB/s (read + write)", flush=True)
    rows = res["rows"]

    def row(**r):
        rows.append(r)
        ratio = r.get("ratio_to_numba")
        print(
            f"{r['alg']:4s} {r['what']:46s} {r['shape']:>14s} "
            f"{r['steps_per_s'] / 1e6:9.2f} Msteps/s"
            + (f"  x{ratio:6.2f} numba" if ratio is not None else "")
            + (f"  compile {r['compile_s']:.2f}s" if r.get("compile_s") is not None else "")
            + (f"  peak {r['peak_bytes'] / 2**20:.0f} MiB" if r.get("peak_bytes") else ""),
            flush=True,
        )

    mesh = dqnav.batch_mesh()
    ctx = dict(
        res=res,
        row=row,
        rows=rows,
        rng=rng,
        reps=reps,
        mesh=mesh,
        bw=bw,
        N_numpy=N_numpy,
        smoke=args.smoke,
        N_long=N_long,
    )
    for name, alg in algs.items():
        for B, N in batches:
            bench_batch(name, alg, B, N, **ctx)
        bench_long(name, alg, **ctx)

    res["pyins"] = time_pyins(rng, 5000 if args.smoke else 1_000_000 if full else 100_000, reps)
    res["max_rss_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    try:
        res["machine"]["load_average_at_end"] = os.getloadavg()
    except OSError:
        pass
    out = args.out or RESULTS / ("benchmark_full" if full else "benchmark")
    if args.smoke and args.out is None:
        out = Path("/tmp/benchmark_smoke")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1, default=str))
    out.with_suffix(".md").write_text(markdown(res))
    print(f"wrote {out.with_suffix('.json')} and .md")


def time_pyins(rng, N, reps):
    """python-ins (PyPI, numba kernel), as context: its own Earth-referenced strapdown."""
    try:
        import pandas as pd
        from pyins import strapdown
    except Exception as e:  # noqa: BLE001
        print(f"python-ins: not usable here ({type(e).__name__}: {e})", flush=True)
        return dict(available=False, reason=f"{type(e).__name__}: {e}")
    dt = 0.01
    gyro = rng.normal(size=(N + 1, 3)) * 1e-3
    accel = rng.normal(size=(N + 1, 3)) * 1e-2
    imu = pd.DataFrame(
        np.hstack([gyro, accel]),
        index=np.arange(N + 1) * dt,
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )
    pva = pd.Series(
        dict(lat=50.0, lon=30.0, alt=0.0, VN=0.0, VE=0.0, VD=0.0, roll=0.0, pitch=0.0, heading=0.0)
    )

    def run():
        inc = strapdown.compute_increments_from_imu(imu, "increment")
        integ = strapdown.Integrator(pva)
        return integ.integrate(inc)

    try:
        run()
        t_all = best_of(run, reps)
        inc = strapdown.compute_increments_from_imu(imu, "increment")
        t_int = best_of(lambda: strapdown.Integrator(pva).integrate(inc), reps)
    except Exception as e:  # noqa: BLE001
        print(f"python-ins: failed to run ({type(e).__name__}: {e})", flush=True)
        return dict(available=True, ran=False, reason=f"{type(e).__name__}: {e}")
    r = dict(
        available=True,
        ran=True,
        N=N,
        steps_per_s_integrator=N / t_int,
        steps_per_s_with_increments=N / t_all,
    )
    print(
        f"python-ins Integrator (one trajectory, Earth-referenced, k=1 coning): "
        f"{N / t_int / 1e6:.2f} Msteps/s ({N / t_all / 1e6:.2f} incl. coning/sculling)",
        flush=True,
    )
    return r


def markdown(res):
    m = res["machine"]
    lines = [
        f"# dqnav benchmark ({'--full' if res['full'] else 'fast defaults'})",
        "",
        f"Machine: {m.get('Model name', '?')}, {m.get('CPU(s)', m.get('cpu_count'))} CPUs "
        f"({m.get('Flags', '')}); L2 {m.get('L2 cache', '?')}, L3 {m.get('L3 cache', '?')}. "
        f"Python {m['python']}, jax {m['jax']}, numba {m['numba']}, numpy {m['numpy']}; "
        f"JAX devices: {len(m['devices'])} CPU ({m['xla_flags']}); transparent huge pages "
        f"{m.get('transparent_hugepage', '?')}, GLIBC_TUNABLES="
        f"'{m.get('glibc_tunables', '')}' (see _with_hugepages). Load average at start "
        f"{m.get('load_average_at_start')}, at end {m.get('load_average_at_end')} "
        "(the machine is shared: expect noise).",
        "",
        f"NumPy copy bandwidth: {res['copy_bandwidth_GBps']:.1f} GB/s (read + write).",
        "",
        "| alg | what | B×N | Msteps/s | × numba | compile s | peak MiB |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for r in res["rows"]:
        ratio = r.get("ratio_to_numba")
        cs = r.get("compile_s")
        pk = r.get("peak_bytes")
        extra = ""
        if "ratio_to_forward" in r:
            extra = f" (= {r['ratio_to_forward']:.2f} × forward)"
        lines.append(
            f"| {r['alg']} | {r['what']}{extra} | {r['shape']} | {r['steps_per_s'] / 1e6:.2f} | "
            f"{'' if ratio is None else f'{ratio:.2f}'} | {'' if cs is None else f'{cs:.2f}'} | "
            f"{'' if not pk else f'{pk / 2**20:.0f}'} |"
        )
    if res.get("alternate"):
        lines += [
            "",
            "Headline ratios to the numba loop, the contenders timed alternately in one loop "
            "(best of each; free of the drift between the rows above):",
            "",
        ]
        for e in res["alternate"]:
            lines.append(
                f"- {e['alg']} {e['shape']} (numba {e['numba_steps_per_s'] / 1e6:.2f} "
                "Msteps/s): " + ", ".join(f"{k} {v:.2f} ×" for k, v in e["ratios"].items())
            )
    lines += [
        "",
        "Roofline (minimal traffic: the step's k·6 increments in, 8 state components "
        "out, float64):",
        "",
    ]
    for name, r in res.get("roofline", {}).items():
        lines.append(
            f"- {name}: {r['bytes_per_step']} B/step → "
            f"{r['limit_steps_per_s'] / 1e6:.0f} Msteps/s memory-bandwidth limit"
        )
    lines += ["", "Agreement (max |difference| of the 8 state components):", ""]
    for key, v in res["checks"].items():
        lines.append(f"- {key}: {v:.2e}")
    py = res.get("pyins", {})
    lines += [
        "",
        "python-ins (PyPI 'python-ins', module pyins; numba kernel; Earth-referenced "
        "navigation with gravity and Earth rate, k = 1 coning/sculling — a different, "
        "heavier per-step problem, shown as context only):",
        "",
    ]
    if py.get("ran"):
        lines.append(
            f"- Integrator.integrate, one trajectory of {py['N']} steps: "
            f"{py['steps_per_s_integrator'] / 1e6:.2f} Msteps/s "
            f"({py['steps_per_s_with_increments'] / 1e6:.2f} including "
            "compute_increments_from_imu)"
        )
    else:
        lines.append(f"- not run: {py.get('reason')}")
    lines += [
        "",
        f"Process peak RSS: {res['max_rss_MiB']:.0f} MiB. Peak MiB in the table is "
        "XLA's buffer assignment for the compiled program (arguments + outputs + "
        "temporaries).",
    ]
    return "\n".join(lines) + "\n"


def timed_row(row, checks, f, args, *, alg, what, shape, steps, reps, nb_rate, check=None):
    """Time jit(f)(*args), record its row with the ratio to numba, and its agreement check.

    ``check`` is ``(key, compare)``: ``checks[key] = compare(out)`` on the program's output.
    Returns the compiled program as a zero-argument callable (see :func:`time_jax`).
    """
    r, out, call = time_jax(f, args, steps, reps)
    if check is not None:
        key, compare = check
        checks[key] = compare(out)
    del out
    row(alg=alg, what=what, shape=shape, ratio_to_numba=r["steps_per_s"] / nb_rate, **r)
    return call


# Rows a --smoke run leaves out: the same code of this script as rows it keeps, with another
# dqnav option (the suite tests those options; the smoke run checks the script).
_SMOKE_SKIPS = (
    "dqnav integrate, vmap",
    "dqnav integrate block=None (two-stage path)",
    "dqnav integrate one_scan=True (whole step in one scan)",
    "dqnav integrate one_scan=True, states='final'",
    "dqnav integrate_sharded float32",
    "dqnav grad, scan, checkpoint_every=1000",
)


def _wanted(label: str, smoke: bool) -> bool:
    """Whether this run times the row ``label`` (see _SMOKE_SKIPS)."""
    return not (smoke and label in _SMOKE_SKIPS)


def bench_batch(
    name, alg, B, N, *, res, row, rows, rng, reps, mesh, bw, N_numpy, N_long, smoke=False
):
    """One batch B × N: numba, NumPy, dqnav (batched, vmap, reference, sharded, float32, grad)."""
    k, h = alg.k, alg.history
    n = h + k * N
    p = rng.normal(size=(B, n, 3)) * 1e-3
    b = rng.normal(size=(B, n, 3)) * 1e-2
    steps = B * N
    numba_run = run_numba(
        alg, np.ascontiguousarray(p[:2, : h + k * 4]), np.ascontiguousarray(b[:2, : h + k * 4])
    )  # compile
    t_nb = best_of(lambda p=p, b=b: run_numba(alg, p, b), reps)
    nb_rate = steps / t_nb
    row(
        alg=name,
        what="numba scalar loop (1 core)",
        shape=f"{B}x{N}",
        steps_per_s=nb_rate,
        run_s=t_nb,
        ratio_to_numba=1.0,
    )
    run_numba(
        alg,
        np.ascontiguousarray(p[:2, : h + k * 4]),
        np.ascontiguousarray(b[:2, : h + k * 4]),
        parallel=True,
    )
    t_nbp = best_of(lambda p=p, b=b: run_numba(alg, p, b, parallel=True), reps)
    row(
        alg=name,
        what="numba prange over batch (all cores)",
        shape=f"{B}x{N}",
        steps_per_s=steps / t_nbp,
        run_s=t_nbp,
        ratio_to_numba=t_nb / t_nbp,
    )
    numba_run = run_numba(alg, p, b)
    Bn = min(B, 1000)
    t_np = best_of(
        lambda p=p, b=b: run_numpy(alg, p[:Bn, : h + k * N_numpy], b[:Bn, : h + k * N_numpy]),
        1,
    )
    row(
        alg=name,
        what="NumPy per-step loop (vectorised over batch)",
        shape=f"{Bn}x{N_numpy}",
        steps_per_s=Bn * N_numpy / t_np,
        run_s=t_np,
        ratio_to_numba=(Bn * N_numpy / t_np) / nb_rate,
    )
    np_out = run_numpy(alg, p[:4, : h + k * 50], b[:4, : h + k * 50])
    res["checks"][f"{name} numpy vs numba max|diff|"] = float(
        np.abs(np_out - numba_run[:4, :51]).max()
    )
    pj, bj = jnp.asarray(p), jnp.asarray(b)
    bench = functools.partial(
        timed_row,
        row,
        res["checks"],
        alg=name,
        shape=f"{B}x{N}",
        steps=steps,
        reps=reps,
        nb_rate=nb_rate,
    )

    def all_states(out):
        return float(np.abs(states8(out) - numba_run).max())

    def final_state(out):
        return float(np.abs(states8(out)[:, -1] - numba_run[:, -1]).max())

    calls = {}
    for label, f in (
        ("dqnav integrate, batched call", lambda p, b: dqnav.integrate(alg, p, b).theta),
        ("dqnav integrate, vmap", jax.vmap(lambda p, b: dqnav.integrate(alg, p, b).theta)),
        (
            "dqnav integrate block=None (two-stage path)",
            lambda p, b: dqnav.integrate(alg, p, b, block=None).theta,
        ),
        (
            "dqnav integrate one_scan=True (whole step in one scan)",
            lambda p, b: dqnav.integrate(alg, p, b, one_scan=True).theta,
        ),
        (
            "dqnav integrate, reference path (fused=False)",
            lambda p, b: dqnav.integrate(alg, p, b, fused=False).theta,
        ),
    ):
        if ("reference" in label and B > 1000) or not _wanted(label, smoke):
            continue
        check = (
            (f"{name} dqnav vs numba max|diff| {B}x{N}", all_states) if "batched" in label else None
        )
        calls[label] = bench(f, (pj, bj), what=label, check=check)
    # The sharded rows take the increments already placed on the mesh (as a tuning loop would
    # hold them): with inputs on one device every call first moves half of them over, which
    # measured 1.2–2 × slower and erratic.
    ps = jax.device_put(pj, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")))
    bs = jax.device_put(bj, ps.sharding)
    sharded = bench(
        lambda p, b: dqnav.integrate_sharded(alg, p, b, mesh=mesh).theta,
        (ps, bs),
        what=f"dqnav integrate_sharded ({len(mesh.devices)} CPU devices)",
        check=(f"{name} sharded vs numba max|diff| {B}x{N}", all_states),
    )
    # Final state only: dqnav skips the (B, N + 1) output; numba above still writes every state,
    # so these rows do less work than the comparator (labelled as such).
    for label, f, args in (
        (
            "dqnav integrate states='final' (θ_N only)",
            lambda p, b: dqnav.integrate(alg, p, b, states="final").theta,
            (pj, bj),
        ),
        (
            "dqnav integrate_sharded states='final'",
            lambda p, b: dqnav.integrate_sharded(alg, p, b, mesh=mesh, states="final").theta,
            (ps, bs),
        ),
        (
            "dqnav integrate one_scan=True, states='final'",
            lambda p, b: dqnav.integrate(alg, p, b, states="final", one_scan=True).theta,
            (pj, bj),
        ),
    ):
        if _wanted(label, smoke):
            check = (f"{name} {label} vs numba final max|diff|", final_state)
            bench(f, args, what=label, check=check)
    p32, b32 = pj.astype(jnp.float32), bj.astype(jnp.float32)
    bench(
        lambda p, b: dqnav.integrate(alg, p, b).theta,
        (p32, b32),
        what="dqnav integrate float32, batched call",
        check=(f"{name} float32 vs numba float64 max|diff|", all_states),
    )
    if _wanted("dqnav integrate_sharded float32", smoke):
        bench(
            lambda p, b: dqnav.integrate_sharded(alg, p, b, mesh=mesh).theta,
            jax.device_put((p32, b32), ps.sharding),  # placed on the mesh, as ps, bs above
            what="dqnav integrate_sharded float32",
        )
    batched = calls["dqnav integrate, batched call"]
    # gradient of a scalar loss of the whole trajectory wrt the coefficients
    if B <= 1000:

        def loss(C, p, b, k=k, h=h):
            traj = dqnav.integrate(dqnav.bilinear(k, C, h), p, b)
            return jnp.mean(jnp.sum(traj.velocity_I**2, -1)) + jnp.mean(traj.attitude[..., 1:] ** 2)

        r, _, grad = time_jax(jax.grad(loss), (alg.C, pj, bj), steps, reps)
        # The ratio from the gradient and the forward call timed alternately, so that the
        # shared machine's drift between rows does not enter it.
        t_fwd, t_grad = best_of_interleaved([batched, grad], max(reps, 5))
        row(
            alg=name,
            what="dqnav grad wrt C of trajectory loss",
            shape=f"{B}x{N}",
            ratio_to_numba=r["steps_per_s"] / nb_rate,
            ratio_to_forward=t_fwd / t_grad,
            **r,
        )
        print(
            f"     gradient / forward throughput = {t_fwd / t_grad:.2f} (timed alternately: "
            f"forward {steps / t_fwd / 1e6:.2f}, gradient {steps / t_grad / 1e6:.2f} Msteps/s)",
            flush=True,
        )
    contenders = [
        ("numba", lambda: run_numba(alg, p, b)),
        ("batched call", batched),
        ("integrate_sharded", sharded),
    ]
    alternate(res, name, f"{B}x{N}", steps, contenders, reps)


def bench_long(name, alg, *, res, row, rows, rng, reps, mesh, bw, N_numpy, N_long, smoke=False):
    """One long trajectory: numba, NumPy, dqnav scan / associative / chunked, grad, roofline."""
    k, h = alg.k, alg.history
    # ---- one long trajectory --------------------------------------------------------
    n = h + k * N_long
    p = rng.normal(size=(1, n, 3)) * 1e-3
    b = rng.normal(size=(1, n, 3)) * 1e-2
    t_nb = best_of(lambda p=p, b=b: run_numba(alg, p, b), reps)
    nb_rate = N_long / t_nb
    numba_run = run_numba(alg, p, b)[0]
    row(
        alg=name,
        what="numba scalar loop, one trajectory",
        shape=f"1x{N_long}",
        steps_per_s=nb_rate,
        run_s=t_nb,
        ratio_to_numba=1.0,
    )
    t_np = best_of(lambda: run_numpy(alg, p[:, : h + k * N_numpy], b[:, : h + k * N_numpy]), 1)
    row(
        alg=name,
        what="NumPy per-step loop, one trajectory",
        shape=f"1x{N_numpy}",
        steps_per_s=N_numpy / t_np,
        run_s=t_np,
        ratio_to_numba=(N_numpy / t_np) / nb_rate,
    )
    pj, bj = jnp.asarray(p[0]), jnp.asarray(b[0])
    bench = functools.partial(
        timed_row,
        row,
        res["checks"],
        alg=name,
        shape=f"1x{N_long}",
        steps=N_long,
        reps=reps,
        nb_rate=nb_rate,
    )
    calls = {}
    for method in ("scan", "associative", "chunked"):
        calls[method] = bench(
            lambda p, b, m=method: dqnav.integrate(alg, p, b, method=m).theta,
            (pj, bj),
            what=f"dqnav integrate method={method!r}",
            check=(
                f"{name} {method} vs numba max|diff| 1x{N_long}",
                lambda out: float(np.abs(states8(out) - numba_run).max()),
            ),
        )
    bench(
        lambda p, b: dqnav.integrate(alg, p, b, method="chunked").theta,
        (pj.astype(jnp.float32), bj.astype(jnp.float32)),
        what="dqnav integrate method='chunked' float32",
    )
    contenders = [("numba", lambda: run_numba(alg, p, b))] + [
        (m, calls[m]) for m in ("chunked", "associative")
    ]
    alternate(res, name, f"1x{N_long}", N_long, contenders, reps)
    if name == "k=2":
        for ck in (None, 1000):
            if not _wanted(f"dqnav grad, scan, checkpoint_every={ck}", smoke):
                continue

            def loss1(C, p, b, ck=ck):
                traj = dqnav.integrate(dqnav.bilinear(k, C, h), p, b, checkpoint_every=ck)
                return jnp.mean(jnp.sum(traj.velocity_I**2, -1))

            r, _, _ = time_jax(jax.grad(loss1), (alg.C, pj, bj), N_long, 1)
            row(
                alg=name,
                what=f"dqnav grad, scan, checkpoint_every={ck}",
                shape=f"1x{N_long}",
                ratio_to_numba=r["steps_per_s"] / nb_rate,
                **r,
            )
    # roofline: minimal traffic per step = the step's increments in, one state out.
    item = 8
    bytes_per_step = k * 6 * item + 8 * item
    res.setdefault("roofline", {})[name] = dict(
        bytes_per_step=bytes_per_step, limit_steps_per_s=bw / bytes_per_step
    )
    print(
        f"roofline {name}: {bytes_per_step} B/step (k·6 inputs + 8 outputs, float64) -> "
        f"{bw / bytes_per_step / 1e6:.0f} Msteps/s at {bw / 1e9:.1f} GB/s",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())
