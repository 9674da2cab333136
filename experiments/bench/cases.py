"""The benchmark's comparisons: each one a set of contenders timed alternately in one loop.

A comparison names its baseline and its conditions, the same for every contender in it:
the cores (one core: the process pinned to one CPU, dqnav on one device against the numba
loop on one thread; two cores: dqnav over two host devices against the numba loop parallel
over the batch with ``prange`` on two threads, the process pinned to those two CPUs), and
the output (every state θ_0 … θ_N on both sides, or θ_N alone on both sides). Ratios are to
the baseline of the same comparison, measured in the same loop (:func:`timing.interleaved`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numba
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

import dqnav

from . import timing, variants
from .numba_ref import run_numba, run_numpy

__all__ = ["Context", "bench_batch", "bench_long", "SMOKE_SKIPS"]

# Contenders a --smoke run leaves out: the same code of this script with another dqnav
# variant (the suite tests the variants; the smoke run checks the script).
SMOKE_SKIPS = {
    "vmap", "two-stage", "one-scan", "one-scan final", "reference", "grad recursive",
    "grad checkpointed", "associative", "sharded final", "float32",
}  # fmt: skip


@dataclasses.dataclass
class Context:
    """What every comparison needs: results, repeats, the mesh and the cores to pin to."""

    res: dict
    reps: int
    mesh: jax.sharding.Mesh
    one_core: list
    mesh_cores: list
    smoke: bool
    N_numpy: int
    N_long: int

    def wanted(self, name):
        """Whether this run times ``name`` (a variant this dqnav has, not skipped by --smoke)."""
        known = name in variants.FORWARD or name in variants.GRADIENT
        return (not known or variants.available(name)) and not (self.smoke and name in SMOKE_SKIPS)

    def compare(self, title, *, alg, shape, steps, cores, outputs, entries):
        """Time ``entries`` alternately (the first is the baseline) and record the rows.

        ``entries``: dicts with ``what``, ``call`` (zero arguments), optional ``compile_s``,
        ``peak_bytes`` and ``steps`` (when a contender runs another size than ``steps``).
        """
        with timing.pinned(cores):
            got = timing.interleaved([e["call"] for e in entries], self.reps)
        base = entries[0].get("steps", steps) / got[0][0]
        group = dict(
            title=title, alg=alg, shape=shape, cores=len(cores), outputs=outputs,
            baseline=entries[0]["what"],
        )  # fmt: skip
        print(f"\n{alg} {shape}: {title} ({len(cores)} core(s), {outputs}; x {group['baseline']})")
        for e, (wall, used) in zip(entries, got, strict=True):
            rate = e.get("steps", steps) / wall
            r = dict(
                group,
                what=e["what"],
                steps_per_s=rate,
                run_s=wall,
                ratio=rate / base,
                cores_used=used,
                compile_s=e.get("compile_s"),
                peak_bytes=e.get("peak_bytes"),
            )
            self.res["rows"].append(r)
            print(
                f"  {e['what']:58s} {rate / 1e6:8.2f} Msteps/s  x{r['ratio']:5.2f}  "
                f"cores {used:4.2f}"
                + (f"  compile {r['compile_s']:.2f}s" if r["compile_s"] is not None else "")
                + (f"  peak {r['peak_bytes'] / 2**20:.0f} MiB" if r["peak_bytes"] else ""),
                flush=True,
            )


def states8(theta):
    """The 8 components (Λ, M) of a DualQuaternion's arrays, as NumPy."""
    return np.concatenate([np.asarray(theta.real), np.asarray(theta.dual)], axis=-1)


def _jax_entry(ctx, what, f, args, check=None, want=None):
    """Compile ``f`` for ``args``; record ``check`` = max |states − want|; return the entry."""
    call, compile_s, peak = timing.compile_jax(f, args)
    if check is not None:
        ctx.res["checks"][check] = float(np.abs(states8(call()) - want).max())
    return dict(what=what, call=call, compile_s=compile_s, peak_bytes=peak)


def _numba_entry(what, alg, p, b, **kw):
    run_numba(alg, p[:2, : alg.history + 4 * alg.k], b[:2, : alg.history + 4 * alg.k], **kw)
    return dict(what=what, call=lambda: run_numba(alg, p, b, **kw))


def bench_batch(ctx: Context, name, alg, B, N, rng):
    """A batch of B trajectories of N steps: the comparisons on one core and on two."""
    k, h = alg.k, alg.history
    p = rng.normal(size=(B, h + k * N, 3)) * 1e-3
    b = rng.normal(size=(B, h + k * N, 3)) * 1e-2
    shape, steps, checks = f"{B}x{N}", B * N, ctx.res["checks"]
    ndev = len(ctx.mesh.devices)
    want_all = run_numba(alg, p, b)
    want_final = want_all[:, -1:]
    pj, bj = jnp.asarray(p), jnp.asarray(b)
    sharding = NamedSharding(ctx.mesh, PartitionSpec(ctx.mesh.axis_names[0]))
    ps, bs = jax.device_put((pj, bj), sharding)
    nb1 = dict(alg=name, shape=shape, steps=steps)

    # NumPy per-step loop (a smaller size: it is slow) against numba on the same size
    Bn, n_np = min(B, 1000), h + k * ctx.N_numpy
    pn, bn = np.ascontiguousarray(p[:Bn, :n_np]), np.ascontiguousarray(b[:Bn, :n_np])
    checks[f"{name} numpy vs numba max|diff|"] = float(
        np.abs(run_numpy(alg, pn[:4, : h + 50 * k], bn[:4, : h + 50 * k]) - want_all[:4, :51]).max()
    )
    ctx.compare(
        "NumPy per-step loop", **dict(nb1, shape=f"{Bn}x{ctx.N_numpy}", steps=Bn * ctx.N_numpy),
        cores=ctx.one_core, outputs="all states",
        entries=[
            _numba_entry("numba loop, 1 thread", alg, pn, bn),
            dict(what="NumPy per-step loop (vectorised over the batch)",
                 call=lambda: run_numpy(alg, pn, bn)),
        ],
    )  # fmt: skip

    # One core: dqnav on one device, numba on one thread.
    entries = [_numba_entry("numba loop, 1 thread", alg, p, b)]
    for v in ("default", "vmap", "two-stage", "one-scan", "reference"):
        if ctx.wanted(v) and not (v == "reference" and B > 1000):
            check = f"{name} {v} vs numba max|diff| {shape}"
            f = variants.forward(v, alg)
            entries.append(_jax_entry(ctx, variants.FORWARD[v].label, f, (pj, bj), check, want_all))
    default = entries[1]["call"]
    ctx.compare("one core", **nb1, cores=ctx.one_core, outputs="all states", entries=entries)

    entries = [_numba_entry("numba loop, 1 thread, θ_N only", alg, p, b, final=True)]
    for v in ("final", "one-scan final"):
        if ctx.wanted(v):
            check = f"{name} {v} vs numba final max|diff| {shape}"
            f = variants.forward(v, alg)
            entries.append(
                _jax_entry(ctx, variants.FORWARD[v].label, f, (pj, bj), check, want_final)
            )
    ctx.compare("one core", **nb1, cores=ctx.one_core, outputs="final state", entries=entries)

    # Two cores: integrate_sharded over the devices, numba prange on as many threads.
    numba.set_num_threads(ndev)

    def sharded(**kw):
        return lambda p, b: dqnav.integrate_sharded(alg, p, b, mesh=ctx.mesh, **kw).theta

    label = f"integrate_sharded ({ndev} devices), inputs on the mesh"
    entries = [
        _numba_entry(f"numba prange, {ndev} threads", alg, p, b, parallel=True),
        _jax_entry(ctx, label, sharded(), (ps, bs), f"{name} sharded vs numba max|diff| {shape}",
                   want_all),
    ]  # fmt: skip
    sharded_all = entries[1]["call"]
    ctx.compare("two cores", **nb1, cores=ctx.mesh_cores, outputs="all states", entries=entries)
    entries = [] if not ctx.wanted("sharded final") else [
        _numba_entry(f"numba prange, {ndev} threads, θ_N only", alg, p, b, parallel=True,
                     final=True),
        _jax_entry(ctx, label + ", states='final'", sharded(states="final"), (ps, bs),
                   f"{name} sharded final vs numba final max|diff| {shape}", want_final),
    ]  # fmt: skip
    if entries:
        ctx.compare("two cores", **nb1, cores=ctx.mesh_cores, outputs="final state",
                    entries=entries)  # fmt: skip

    # Where the inputs are: integrate_sharded called as integrate is (eager, the inputs as the
    # user holds them) must not lose to integrate. Both cores free for every contender.
    host = states8(dqnav.integrate_sharded(alg, p, b).theta)
    checks[f"{name} sharded from host arrays vs integrate max|diff| {shape}"] = float(
        np.abs(host - states8(dqnav.integrate(alg, p, b).theta)).max()
    )
    ctx.compare(
        "inputs as the user holds them (eager calls)", **nb1, cores=ctx.mesh_cores,
        outputs="all states",
        entries=[
            dict(what="integrate, host (NumPy) arrays",
                 call=lambda: dqnav.integrate(alg, p, b).theta),
            dict(what="integrate, arrays on one device",
                 call=lambda: dqnav.integrate(alg, pj, bj).theta),
            dict(what=f"integrate_sharded ({ndev} devices), host (NumPy) arrays",
                 call=lambda: dqnav.integrate_sharded(alg, p, b).theta),
            dict(what=f"integrate_sharded ({ndev} devices), arrays on one device",
                 call=lambda: dqnav.integrate_sharded(alg, pj, bj).theta),
            dict(what=f"integrate_sharded ({ndev} devices), arrays on the mesh",
                 call=lambda: dqnav.integrate_sharded(alg, ps, bs).theta),
        ],
    )  # fmt: skip

    # float32 against float64, the same path and cores.
    p32, b32 = pj.astype(jnp.float32), bj.astype(jnp.float32)
    f = variants.forward("default", alg)
    if ctx.wanted("float32"):
        ctx.compare(
            "float32 against float64", **nb1, cores=ctx.one_core, outputs="all states",
            entries=[
                dict(what="integrate float64 (default path)", call=default),
                _jax_entry(ctx, "integrate float32 (default path)", f, (p32, b32),
                           f"{name} float32 vs numba float64 max|diff|", want_all),
            ],
        )  # fmt: skip
    if not ctx.smoke:
        ctx.compare(
            "float32 against float64", **nb1, cores=ctx.mesh_cores, outputs="all states",
            entries=[
                dict(what=label + ", float64", call=sharded_all),
                _jax_entry(ctx, label + ", float32", sharded(),
                           jax.device_put((p32, b32), sharding)),
            ],
        )  # fmt: skip
    if B <= 1000:
        _gradients(ctx, nb1, alg, default, (pj, bj), ["grad", "grad recursive"])


def _gradients(ctx, nb1, alg, forward_call, args, names):
    entries = [dict(what="forward, default path", call=forward_call)]
    for v in names:
        if ctx.wanted(v):
            f = variants.gradient(v, alg)
            entries.append(_jax_entry(ctx, variants.GRADIENT[v].label, f, (alg.C, *args)))
    ctx.compare(
        "gradient against forward", **nb1, cores=ctx.one_core, outputs="loss of all states",
        entries=entries,
    )  # fmt: skip


def bench_long(ctx: Context, name, alg, rng):
    """One long trajectory: numba against the three methods on one core; the gradient."""
    k, h, N = alg.k, alg.history, ctx.N_long
    p = rng.normal(size=(1, h + k * N, 3)) * 1e-3
    b = rng.normal(size=(1, h + k * N, 3)) * 1e-2
    want = run_numba(alg, p, b)[0]
    pj, bj = jnp.asarray(p[0]), jnp.asarray(b[0])
    nb1 = dict(alg=name, shape=f"1x{N}", steps=N)
    entries = [_numba_entry("numba loop, 1 thread", alg, p, b)]
    for v in ("scan", "associative", "chunked"):
        if not ctx.wanted(v):
            continue
        check = f"{name} {v} vs numba max|diff| 1x{N}"
        f = variants.forward(v, alg)
        entries.append(_jax_entry(ctx, variants.FORWARD[v].label, f, (pj, bj), check, want))
    scan = entries[1]["call"]
    ctx.compare("one trajectory", **nb1, cores=ctx.one_core, outputs="all states", entries=entries)
    if ctx.smoke:  # the rows below run code the batch rows ran
        return
    chunked = entries[-1]
    ctx.compare(
        "float32 against float64", **nb1, cores=ctx.one_core, outputs="all states",
        entries=[
            dict(what=chunked["what"] + ", float64", call=chunked["call"]),
            _jax_entry(ctx, chunked["what"] + ", float32", variants.forward("chunked", alg),
                       (pj.astype(jnp.float32), bj.astype(jnp.float32))),
        ],
    )  # fmt: skip
    if name == "k=2":
        _gradients(ctx, nb1, alg, scan, (pj, bj), ["grad", "grad recursive", "grad checkpointed"])
