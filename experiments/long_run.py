"""Long runs at the rounding floor: N steps whose exact product is the identity, N = 10⁴ … 10⁷.

A mirrored sequence: N/2 steps of random increments, then the same increments reversed and
negated. For a two-sample algorithm without history, F(−p₂, −p₁) = −F(p₁, p₂) and likewise
for the dual part, so each mirrored step's factor is the inverse of its partner's
((2.2), (2.3), (2.8); docs/theory.md) and the exact final state θ_N is the identity: any
departure from it is rounding. The script integrates it in float64 and float32 on three
paths of ``dqnav.integrate`` (the default, ``method="chunked"``, ``renormalize=False``; all
three on the blocked kernel, whose chain carries θ with its rounding residual) and, for
comparison, on the plain renormalised chain that rounds θ at every step (the two-stage path,
``dqnav.kernels.integrate_variant(path="two_stage")``), and reports the final attitude error
(rad), |δW_I|, the drift from the unit biquaternions (|Λ·Λ − 1|, |Λ·M|), and √N·ε for
scale. Every state is computed (``states="all"``, the default) and θ_N is read from them:
N = 10⁷ in float64 needs about 4 GB.

    python experiments/long_run.py                       # N up to 10⁷, float64 and float32
    python experiments/long_run.py --max-steps 100000    # quick

Writes experiments/results/long_run.md.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import dqnav  # noqa: E402
from dqnav.kernels import integrate_variant  # noqa: E402

PATHS = {
    "default": {},
    "method='chunked'": {"method": "chunked"},
    "renormalize=False": {"renormalize": False},
    "plain chain (two-stage)": {"path": "two_stage"},
}
OUT = pathlib.Path(__file__).resolve().parent / "results" / "long_run.md"


def mirrored(rng, N: int, scale: float):
    """Increments (2N, 3) of N two-sample steps whose exact product is the identity."""
    half = rng.normal(size=(N, 3)) * scale  # N/2 steps of two rows each
    return np.concatenate([half, -half[::-1]])


def errors(theta) -> dict:
    """How far θ_N (a DualQuaternion, batch shape ()) is from the identity it must be."""
    real = np.asarray(theta.real, np.float64)
    dual = np.asarray(theta.dual, np.float64)
    angle = 2.0 * np.arctan2(np.linalg.norm(real[1:]), abs(real[0]))
    w = np.asarray(theta.velocity_I, np.float64)
    return dict(
        attitude_rad=float(angle),
        velocity=float(np.linalg.norm(w)),
        norm=abs(float(real @ real) - 1.0),
        ortho=abs(float(real @ dual)),
    )


def run(alg, p, b, options):
    """θ_N of ``integrate(alg, p, b, **options)`` and the run's seconds (compiled before)."""
    if "path" in options:  # an implementation variant (states of batch shape (N + 1,))
        f = lambda p, b: jax.tree_util.tree_map(
            lambda x: x[-1], integrate_variant(alg, p, b, **options)
        )
    else:
        f = lambda p, b: dqnav.integrate(alg, p, b, **options).final
    compiled = jax.jit(f).lower(p, b).compile()
    t0 = time.perf_counter()
    theta = jax.block_until_ready(compiled(p, b))
    return theta, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-steps", type=int, default=10_000_000)
    ap.add_argument("--scale", type=float, default=1e-2, help="std of the increments")
    ap.add_argument("--out", type=pathlib.Path, default=OUT)
    args = ap.parse_args(argv)
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    assert (alg.k, alg.history) == (2, 0)
    rng = np.random.default_rng(0)
    sizes = [n for n in (10**4, 10**5, 10**6, 10**7) if n <= args.max_steps]
    rows = []
    for N in sizes:
        p64, b64 = mirrored(rng, N, args.scale), mirrored(rng, N, args.scale)
        for dtype in (np.float64, np.float32):
            p, b = jnp.asarray(p64.astype(dtype)), jnp.asarray(b64.astype(dtype))
            for name, opt in PATHS.items():
                theta, sec = run(alg, p, b, opt)
                e = errors(theta)
                rows.append(dict(dtype=np.dtype(dtype).name, N=N, path=name, seconds=sec, **e))
                print(rows[-1], flush=True)
            del p, b
    text = report(rows, args)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


def report(rows, args) -> str:
    lines = [
        "# Long runs: N steps of a mirrored sequence (exact product: the identity)",
        "",
        f"`python experiments/long_run.py --max-steps {args.max_steps}`; lebedev(2, 1, 0, 2, 1), "
        f"increments ~ N(0, {args.scale}²) rad and m/s, then reversed and negated; one "
        "trajectory, every state computed, θ_N read. Errors of θ_N against the identity; "
        "× best: the error over the best path's at the same N and dtype; √N·ε for scale; "
        "the plain chain (two-stage path) rounds θ at every step, the others carry its "
        "rounding residual (compensated); "
        "seconds: the compiled run alone (the machine's load enters it).",
        "",
        "| dtype | N | path | attitude error (rad) | × best | abs(δW_I) | × best "
        "| abs(Λ·Λ − 1) | abs(Λ·M) | √N·ε | seconds |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def over_best(r, key):
        best = min(q[key] for q in rows if (q["dtype"], q["N"]) == (r["dtype"], r["N"]))
        return r[key] / best if best > 0 else float("nan")

    for r in rows:
        eps = np.finfo(r["dtype"]).eps
        lines.append(
            f"| {r['dtype']} | {r['N']:,} | {r['path']} | {r['attitude_rad']:.2e} | "
            f"{over_best(r, 'attitude_rad'):.1f} | {r['velocity']:.2e} | "
            f"{over_best(r, 'velocity'):.1f} | {r['norm']:.2e} | {r['ortho']:.2e} | "
            f"{np.sqrt(r['N']) * eps:.1e} | {r['seconds']:.2f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
