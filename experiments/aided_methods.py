"""Which chain method navigates ``aided.run``'s epochs fastest: "scan" against "associative".

pyins' monte_carlo problem (experiments/aided_vs_pyins.py, 600 s, GNSS at 1 Hz, epochs of
1 s) with its 20 Hz increments split into ``u`` equal parts (20·u Hz, the same motion), so
that an epoch holds 20, 60 or 200 sub-intervals. For each method, side by side in one
process (the compiled programs timed alternately, best of ``--reps``): one forward run (every
output), the log-likelihood's gradient wrt the gyro noise in reverse mode (``jax.grad``)
and in forward mode (``jax.jvp``), each one's compile time (trace included) apart, and
100 runs in one ``vmap`` (20 sub-intervals only). What ``aided.run(method=None)`` takes
from these figures: docs/aided.md, "Performance".

    python experiments/aided_methods.py [--reps 5]

writes experiments/results/aided_methods.csv and .md.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

METHODS = ("scan", "associative")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--splits", type=int, nargs="+", default=[1, 3, 10])
    ap.add_argument("--mc", type=int, default=100)
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import aided_vs_pyins as avp
    from _results import write_table

    import dqnav
    from dqnav import aided

    _, t0, problems = avp.make_problems(args.mc)
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    imu_m, P0 = avp.dqnav_model()
    dth_all, dv_all, dt_all, x0, gnss_t, lla = avp.dqnav_inputs(problems)
    x_0 = jax.tree_util.tree_map(lambda a: a[0], x0)
    a0 = jnp.asarray(imu_m.gyro_noise)

    def measure(u):
        dth, dv, dt = avp.split_increments(dth_all, dv_all, dt_all, u)

        def one(d, v, x, g, arw, method):
            imu = dataclasses.replace(imu_m, gyro_noise=arw)
            meas = [aided.Position(gnss_t, g, avp.GNSS_SD)]
            return aided.run(alg, d, v, dt, x, P0, imu, meas, t0=t0, method=method)

        programs = {}
        for m in METHODS:
            # Distinct Python functions per variant (jax.jit of one function shares its trace
            # cache across variants).
            def fwd(a, m=m):
                return one(dth[0], dv[0], x_0, lla[0], a, m)

            def ll(a, m=m):
                return fwd(a).log_likelihood

            def grad(a, ll=ll):
                return jax.grad(ll)(a)

            def jvp(a, ll=ll):
                return jax.jvp(ll, (a,), (jnp.ones_like(a),))[1]

            variants = {"forward": fwd, "gradient (reverse)": grad, "gradient (jvp)": jvp}
            for name, f in variants.items():
                tic = time.perf_counter()
                programs[m, name] = (jax.jit(f).lower(a0).compile(), (a0,))
                programs[m, name] += (time.perf_counter() - tic,)
            if u == 1:

                def batch(d, v, x, g, m=m):
                    return jax.vmap(lambda d, v, x, g: one(d, v, x, g, a0, m))(d, v, x, g)

                tic = time.perf_counter()
                c = jax.jit(batch).lower(dth, dv, x0, lla).compile()
                programs[m, f"{args.mc} runs vmapped"] = (
                    c,
                    (dth, dv, x0, lla),
                    time.perf_counter() - tic,
                )
        best = {key: float("inf") for key in programs}
        out = []
        for _ in range(args.reps):
            for key, (c, a, _) in programs.items():
                tic = time.perf_counter()
                jax.block_until_ready(c(*a))
                best[key] = min(best[key], time.perf_counter() - tic)
        for name in dict.fromkeys(k for _, k in programs):
            s_, a_ = best["scan", name], best["associative", name]
            out.append(
                dict(
                    sub_intervals=20 * u,
                    row=name,
                    scan_s=s_,
                    associative_s=a_,
                    speedup=s_ / a_,
                    scan_compile_s=programs["scan", name][2],
                    associative_compile_s=programs["associative", name][2],
                )
            )
            print(out[-1], flush=True)
        return out

    rows = [r for u in args.splits for r in measure(u)]

    write_table(
        rows,
        "aided_methods",
        notes=[
            "Float64, best of the repetitions, timed alternately in one process; compile "
            "times include tracing."
        ],
        digits=4,
    )


if __name__ == "__main__":
    main()
