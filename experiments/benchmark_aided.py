"""Speed of dqnav.aided against pyins' run_feedback_filter, side by side in one run.

Same inputs (experiments/aided_vs_pyins.py: pyins' monte_carlo problem, 600 s at 20 Hz, GNSS
at 1 Hz, covariance step 1 s in both), same outputs (the estimates and their sd at every
filter epoch), float64, the cores this process is given:

1. one run: pyins' filter against ``aided.run`` (compiled; compile time reported apart);
2. ``--mc`` Monte Carlo runs: one vmapped ``aided.run`` call against pyins running them one
   after another. pyins is timed on ``--pyins-runs`` of them and its time scaled to ``--mc``
   (its runs are independent and sequential, so its time is linear in their number);
3. the gradient of the log-likelihood (wrt the gyro noise) against the forward run of the
   log-likelihood, in reverse mode (``jax.grad``) and in forward mode (``jax.jvp``, what
   ``aided.fit`` takes for a few parameters), timed alternately (best of ``--reps`` each),
   their compile times (trace included) apart.

    python experiments/benchmark_aided.py [--mc 100] [--pyins-runs 3]

writes experiments/results/benchmark_aided.csv and .md.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))


def _best(fn, reps: int):
    times = []
    for _ in range(reps):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mc", type=int, default=100)
    ap.add_argument("--pyins-runs", type=int, default=3)
    ap.add_argument("--reps", type=int, default=3)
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
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems)

    def one(dth, dv, x, lla, arw=imu_m.gyro_noise):
        import dataclasses

        imu = dataclasses.replace(imu_m, gyro_noise=arw)
        meas = [aided.Position(gnss_t, lla, avp.GNSS_SD)]
        return aided.run(alg, dth, dv, dt, x, P0, imu, meas, t0=t0, propagate_every=1.0)

    x_0 = jax.tree_util.tree_map(lambda a: a[0], x0)
    single = jax.jit(lambda d, v, x, g: one(d, v, x, g))
    tic = time.perf_counter()
    jax.block_until_ready(single(dth[0], dv[0], x_0, lla[0]))
    compile_one = time.perf_counter() - tic
    t_one = _best(lambda: jax.block_until_ready(single(dth[0], dv[0], x_0, lla[0])), args.reps)

    batch = jax.jit(jax.vmap(one))
    tic = time.perf_counter()
    jax.block_until_ready(batch(dth, dv, x0, lla))
    compile_mc = time.perf_counter() - tic
    t_mc = _best(lambda: jax.block_until_ready(batch(dth, dv, x0, lla)), args.reps)

    def loglik(arw):
        return one(dth[0], dv[0], x_0, lla[0], arw).log_likelihood

    ll = jax.jit(loglik)
    grad = jax.jit(jax.grad(loglik))
    # The same derivative in forward mode (one tangent): what aided.fit takes for a few
    # parameters.
    tangent = jax.jit(lambda arw: jax.jvp(loglik, (arw,), (jnp.ones_like(arw),))[1])
    arw = jnp.asarray(imu_m.gyro_noise)
    compile_s = {}
    for name, f in (("fwd", ll), ("grad", grad), ("jvp", tangent)):
        tic = time.perf_counter()
        jax.block_until_ready(f(arw))
        compile_s[name] = time.perf_counter() - tic
    # Alternately, so that a change of the machine's load hits all alike.
    t_fwd = t_grad = t_jvp = float("inf")
    for _ in range(max(args.reps, 5)):
        t_fwd = min(t_fwd, _best(lambda: jax.block_until_ready(ll(arw)), 1))
        t_grad = min(t_grad, _best(lambda: jax.block_until_ready(grad(arw)), 1))
        t_jvp = min(t_jvp, _best(lambda: jax.block_until_ready(tangent(arw)), 1))

    t_pyins = []
    for p in problems[: args.pyins_runs]:
        tic = time.perf_counter()
        avp.run_pyins(p)
        t_pyins.append(time.perf_counter() - tic)
    t_py1 = float(np.min(t_pyins))
    t_py_mc = float(np.mean(t_pyins)) * args.mc

    rows = [
        dict(
            row="one run",
            dqnav_s=t_one,
            pyins_s=t_py1,
            ratio=t_py1 / t_one,
            target=">= 1",
            compile_s=compile_one,
        ),
        dict(
            row=f"{args.mc} runs (vmapped vs sequential)",
            dqnav_s=t_mc,
            pyins_s=t_py_mc,
            ratio=t_py_mc / t_mc,
            target=">= 30",
            compile_s=compile_mc,
        ),
        dict(
            row="forward run of log L (the gradient's baseline)",
            dqnav_s=t_fwd,
            pyins_s=float("nan"),
            ratio=float("nan"),
            target="",
            compile_s=compile_s["fwd"],
        ),
        dict(
            row="gradient of log L / forward",
            dqnav_s=t_grad,
            pyins_s=float("nan"),
            ratio=t_fwd / t_grad,
            target=">= 0.2",
            compile_s=compile_s["grad"],
        ),
        dict(
            row="the same derivative in forward mode (jvp) / forward",
            dqnav_s=t_jvp,
            pyins_s=float("nan"),
            ratio=t_fwd / t_jvp,
            target="",
            compile_s=compile_s["jvp"],
        ),
    ]
    write_table(
        rows,
        "benchmark_aided",
        notes=[
            f"Float64, best of {args.reps}; pyins timed on {args.pyins_runs} run(s), its "
            f"{args.mc}-run time scaled from their mean; forward and gradient of log L timed "
            "alternately; compile times include tracing."
        ],
        digits=3,
    )


if __name__ == "__main__":
    main()
