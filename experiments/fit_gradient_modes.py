"""``aided.fit``'s gradient: forward mode (``jax.jacfwd``) against reverse mode, by parameter count.

pyins' monte_carlo problem (experiments/aided_vs_pyins.py, 600 s, GNSS at 1 Hz, epochs of
1 s, covariance steps of 0.1 s) at its 20 Hz and with its increments split into ``u`` parts
(20·u Hz, the same motion). The objective is the log-likelihood as a function of the first
``n`` of the noise model's parameters (the fixes' sd, the gyro and accelerometer noise, the
biases' sd, their random walks), exactly as ``aided.fit`` differentiates it (logarithms of
the parameters; the value with the gradient), compiled once per mode and count and timed
alternately in one process, best of ``--reps``; first call (trace + compile + one run) apart.
What ``aided.fit(gradient="auto")`` takes from these figures: docs/aided.md.

    python experiments/fit_gradient_modes.py [--reps 5] [--splits 1 10] [--counts 2 4 7]

writes experiments/results/fit_gradient_modes.csv and .md.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

NAMES = (
    "sd",
    "gyro_noise",
    "accel_noise",
    "gyro_bias_sd",
    "accel_bias_sd",
    "gyro_bias_walk",
    "accel_bias_walk",
)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--splits", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--counts", type=int, nargs="+", default=[2, 4, 7])
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    import aided_vs_pyins as avp
    from _results import write_table

    import dqnav
    from dqnav import aided

    _, t0, problems = avp.make_problems(1)
    alg = dqnav.lebedev(1, 1, 0, 0, -1)
    imu_m, P0 = avp.dqnav_model()
    dth1, dv1, dt1, x0, gnss_t, lla = avp.dqnav_inputs(problems)
    x_0 = jax.tree_util.tree_map(lambda a: a[0], x0)
    start = {k: float(getattr(imu_m, k)) for k in NAMES[1:]} | {"sd": avp.GNSS_SD}

    def measure(u):
        dth, dv, dt = avp.split_increments(dth1[0], dv1[0], dt1, u)

        def loglik(p):
            imu = dataclasses.replace(imu_m, **{k: v for k, v in p.items() if k != "sd"})
            sd = p.get("sd", avp.GNSS_SD)
            meas = [aided.Position(gnss_t, lla[0], sd)]
            return aided.run(alg, dth, dv, dt, x_0, P0, imu, meas, t0=t0).log_likelihood

        programs = {}
        for n in args.counts:
            names = NAMES[:n]
            lp = jnp.log(jnp.asarray([start[k] for k in names]))

            def objective(v, names=names):
                return loglik(dict(zip(names, jnp.exp(v), strict=True)))

            def reverse(v, objective=objective):
                return jax.value_and_grad(objective)(v)

            def forward(v, objective=objective):
                g, value = jax.jacfwd(lambda w: (objective(w),) * 2, has_aux=True)(v)
                return value, g

            for mode, f in (("forward", forward), ("reverse", reverse)):
                tic = time.perf_counter()
                c = jax.jit(f)
                jax.block_until_ready(c(lp))
                programs[n, mode] = (c, lp, time.perf_counter() - tic)
        best = {key: float("inf") for key in programs}
        for _ in range(args.reps):
            for key, (c, a, _) in programs.items():
                tic = time.perf_counter()
                jax.block_until_ready(c(a))
                best[key] = min(best[key], time.perf_counter() - tic)
        out = []
        for n in args.counts:
            f_, r_ = best[n, "forward"], best[n, "reverse"]
            out.append(
                dict(
                    sub_intervals=20 * u,
                    parameters=n,
                    forward_s=f_,
                    reverse_s=r_,
                    reverse_over_forward=r_ / f_,
                    forward_first_s=programs[n, "forward"][2],
                    reverse_first_s=programs[n, "reverse"][2],
                )
            )
            print(out[-1], flush=True)
        return out

    rows = [r for u in args.splits for r in measure(u)]
    write_table(
        rows,
        "fit_gradient_modes",
        notes=[
            "Float64, best of the repetitions, timed alternately in one process; first "
            "call = trace + compile + one run."
        ],
        digits=4,
    )


if __name__ == "__main__":
    main()
