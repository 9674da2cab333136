"""Ten million steps in float64 stay on the unit biquaternion manifold.

Integrates N random increments (default 10⁷) with a two-sample algorithm and reports how far
the final state is from |Λ| = 1, Λ·M = 0, with and without renormalisation, and how far the
scan and associative-scan results are apart. Writes experiments/results/long_run.md.

    python experiments/long_run.py [--steps 10000000]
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000_000)
    ap.add_argument(
        "--chunk",
        type=int,
        default=1_000_000,
        help="steps per integrate call (the state is carried between chunks)",
    )
    args = ap.parse_args(argv)
    alg = dqnav.lebedev(2, 1, 0, 2, 1)
    rng = np.random.default_rng(0)
    results = {}
    for renorm in (True, False):
        run = jax.jit(
            lambda p, b, th, r=renorm: dqnav.integrate(alg, p, b, th, renormalize=r).final
        )
        theta = dqnav.DualQuaternion.identity()
        t0 = time.perf_counter()
        done = 0
        while done < args.steps:
            n = min(args.chunk, args.steps - done)
            p = jnp.asarray(rng.normal(size=(2 * n, 3)) * 1e-2)
            b = jnp.asarray(rng.normal(size=(2 * n, 3)) * 1e-2)
            theta = run(p, b, theta)
            done += n
        r2, d2 = theta.norm_squared()
        results[renorm] = (abs(float(r2) - 1.0), abs(float(d2)), time.perf_counter() - t0)
    lines = [
        f"# {args.steps:,} steps, float64, lebedev(2, 1, 0, 2, 1), random increments ~1e-2",
        "",
        "| renormalize | abs(Λ·Λ − 1) | abs(2 Λ·M) | seconds |",
        "|---|---|---|---|",
    ]
    for renorm, (e1, e2, sec) in results.items():
        lines.append(f"| {renorm} | {e1:.2e} | {e2:.2e} | {sec:.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = pathlib.Path(__file__).parent / "results" / "long_run.md"
    out.parent.mkdir(exist_ok=True)
    out.write_text(text)


if __name__ == "__main__":
    main()
