"""dqnav.aided against pyins' feedback filter on pyins' own simulated GNSS/INS problems.

The problem is pyins 1.0.1's ``examples/monte_carlo.ipynb``: sine-velocity motion (600 s,
20 Hz IMU, loops of 60 m/s amplitude over a 10/−10/−1 m/s mean), a medium-grade MEMS IMU
drawn from ``inertial_sensor.EstimationModel`` (gyro bias 100 °/h, ARW 1 °/√h, bias walk,
z-column scale/misalignment 1 %; accelerometer bias 0.05 m/s², VRW 0.1 m/s/√min, walk), GNSS
position fixes σ 2 m at 1 Hz, initial errors 10 m, 0.3 m/s, 0.1° level, 0.5° azimuth, the
filter's covariance step 1 s. One change: the IMU is simulated as increments
(``sensor_type='increment'``) rather than rates, so that both filters read the very same IMU
samples (pyins' own coning/sculling preprocessing of them, dqnav's algorithm on them); run i
draws its errors from ``RandomState(SEED + i)``.

Both filters get the same increments, the same GNSS fixes and the same initial state; the
errors are taken against the simulator's truth at dqnav's epochs (every second).

    python experiments/aided_vs_pyins.py --runs 20      # the table in docs/aided.md

writes experiments/results/aided_vs_pyins.csv (one row per run and quantity) and
aided_vs_pyins.md (the summary).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

SEED = 20261221
ROWS = ["north", "east", "down", "VN", "VE", "VD", "roll", "pitch", "heading"]
GNSS_SD = 2.0
P0_SD = (10.0, 0.3, 0.1, 0.5)  # m, m/s, deg, deg


def _models():
    from pyins import inertial_sensor, transform

    gyro = inertial_sensor.EstimationModel(
        bias_sd=100.0 * transform.DH_TO_RS,
        noise=1.0 * transform.DRH_TO_RRS,
        bias_walk=10.0 * transform.DH_TO_RS / 60,
        scale_misal_sd=[[0, 0, 0.01], [0, 0, 0.01], [0, 0, 0.01]],
    )
    accel = inertial_sensor.EstimationModel(bias_sd=0.05, noise=0.1 / 60, bias_walk=0.001 / 60)
    return gyro, accel


def truth(duration: float = 600.0, dt: float = 0.05):
    """The simulator's true trajectory and ideal IMU increments (pyins tables)."""
    from pyins import sim

    return sim.generate_sine_velocity_motion(
        dt,
        duration,
        [58, 56, 0],
        [10.0, -10.0, -1.0],
        velocity_change_amplitude=60.0,
        velocity_change_period=30,
        sensor_type="increment",
    )


def problem(run: int, traj_true, imu_true):
    """Run ``run``'s inputs: IMU table with errors, GNSS fixes, initial PVA, true errors."""
    import pyins
    from pyins import inertial_sensor, sim, transform

    rng = np.random.RandomState(SEED + run)
    gyro_model, accel_model = _models()
    gp = inertial_sensor.Parameters.from_EstimationModel(gyro_model, rng=rng)
    ap = inertial_sensor.Parameters.from_EstimationModel(accel_model, rng=rng)
    imu = inertial_sensor.apply_imu_parameters(imu_true, "increment", gp, ap)
    t = np.arange(traj_true.index[0], traj_true.index[-1], 1.0)
    lla_true = transform.resample_state(traj_true[pyins.util.LLA_COLS], t)
    gnss = sim.generate_position_measurements(lla_true, GNSS_SD, rng)
    pva0 = sim.perturb_pva(traj_true.iloc[0], sim.generate_pva_error(*P0_SD, rng=rng))
    return dict(imu=imu, gnss=gnss, pva0=pva0, gyro=gp, accel=ap)


def make_problems(runs: int, duration: float = 600.0):
    """(truth, t0, [problem(i) for i < runs]): the true trajectory, its start time and the
    first ``runs`` runs' inputs (:func:`truth`, :func:`problem`)."""
    traj_true, imu_true = truth(duration)
    runs_ = [problem(i, traj_true, imu_true) for i in range(runs)]
    return traj_true, float(traj_true.index[0]), runs_


def run_pyins(p):
    """pyins' run_feedback_filter on one problem (the notebook's settings)."""
    from pyins import filters, measurements, strapdown

    gyro_model, accel_model = _models()
    increments = strapdown.compute_increments_from_imu(p["imu"], "increment")
    return filters.run_feedback_filter(
        p["pva0"],
        *P0_SD,
        increments,
        gyro_model,
        accel_model,
        measurements=[measurements.Position(p["gnss"], GNSS_SD)],
        time_step=1.0,
    )


def dqnav_model():
    from pyins import transform

    from dqnav import aided

    imu = aided.ImuModel(
        gyro_noise=1.0 * transform.DRH_TO_RRS,
        accel_noise=0.1 / 60,
        gyro_bias_sd=100.0 * transform.DH_TO_RS,
        accel_bias_sd=0.05,
        gyro_bias_walk=10.0 * transform.DH_TO_RS / 60,
        accel_bias_walk=0.001 / 60,
        gyro_scale_sd=np.array([[0, 0, 0.01], [0, 0, 0.01], [0, 0, 0.01]]),
    )
    return imu, aided.initial_covariance(*P0_SD)


def dqnav_inputs(problems):
    """Stacked increments (R, n, 3), initial states (R,), GNSS times and fixes (R, m, 3)."""
    import dqnav.nav as nav

    dth, dv, dts = zip(*(nav.increments_from_pyins(p["imu"]) for p in problems), strict=True)
    import pandas as pd

    x0 = nav.from_pyins_trajectory(pd.DataFrame([p["pva0"][ROWS_PVA] for p in problems]))
    gnss_t = problems[0]["gnss"].index.to_numpy()
    lla = np.stack([p["gnss"][["lat", "lon", "alt"]].to_numpy() for p in problems])
    return np.stack(dth), np.stack(dv), dts[0], x0, gnss_t, lla


ROWS_PVA = ["lat", "lon", "alt", "VN", "VE", "VD", "roll", "pitch", "heading"]


def split_increments(dth, dv, dt, parts: int):
    """The increments (..., n, 3) at ``parts`` times the rate, the same motion: each row split
    into ``parts`` equal rows (the algorithm's past-data row too: any increments will do)."""
    return (
        np.repeat(dth / parts, parts, axis=-2),
        np.repeat(dv / parts, parts, axis=-2),
        dt / parts,
    )


def run_dqnav(problems, t0: float, *, smooth: bool = False, algorithm=None):
    """dqnav.aided.run on every problem in one vmapped call; returns the batched result."""
    import jax

    import dqnav
    from dqnav import aided

    algorithm = dqnav.lebedev(1, 1, 0, 0, -1) if algorithm is None else algorithm
    imu, P0 = dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = dqnav_inputs(problems)

    def one(dth, dv, x0, lla):
        meas = [aided.Position(gnss_t, lla, GNSS_SD)]
        return aided.run(
            algorithm,
            dth,
            dv,
            dt,
            x0,
            P0,
            imu,
            meas,
            t0=t0,
            step=1.0,
            propagate_every=1.0,
            smooth=smooth,
        )

    return jax.vmap(one)(dth, dv, x0, lla)


def errors_dqnav(result, i: int, traj_true, t0: float, smoothed: bool = False):
    """(error table, sd table) of run i against the truth at dqnav's epochs (pyins rows)."""
    import jax
    import pandas as pd
    from pyins import transform

    import dqnav.nav as nav

    r = jax.tree_util.tree_map(lambda a: a[i], result)
    r = r.smoothed if smoothed else r
    est = nav.to_pyins_trajectory(r.trajectory, t0)
    err = transform.compute_state_difference(est, traj_true)
    sd = pd.DataFrame(
        np.column_stack(
            [np.asarray(r.position_sd), np.asarray(r.velocity_sd), np.asarray(r.rph_sd)]
        ),
        index=est.index,
        columns=ROWS,
    )
    return err[ROWS], sd.loc[err.index]


def errors_pyins(res, traj_true, times):
    from pyins import transform

    err = transform.compute_state_difference(res.trajectory, traj_true)[ROWS]
    sd = res.trajectory_sd[ROWS]
    idx = err.index.intersection(sd.index).intersection(times)
    return err.loc[idx], sd.loc[idx]


def bias_ratios(est, sd, true):
    """|error| / sd of the final estimates of the states whose sd is positive."""
    est, sd, true = (np.asarray(a, np.float64).reshape(-1) for a in (est, sd, true))
    live = sd > 0
    return np.abs(est[live] - true[live]) / sd[live]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from _results import RESULTS

    traj_true, t0, problems = make_problems(args.runs)
    tic = time.perf_counter()
    res_d = run_dqnav(problems, t0, smooth=True)
    jax.block_until_ready(res_d.trajectory.ecef)
    t_dqnav = time.perf_counter() - tic

    rows = []
    sums = {key: {r: [] for r in ROWS} for key in ("pyins", "dqnav", "smoothed")}
    ratios = {key: {r: [] for r in ROWS} for key in ("pyins", "dqnav")}
    bias = {"pyins": [], "dqnav": []}
    t_pyins = []
    for i, p in enumerate(problems):
        tic = time.perf_counter()
        res_p = run_pyins(p)
        t_pyins.append(time.perf_counter() - tic)
        err_d, sd_d = errors_dqnav(res_d, i, traj_true, t0)
        err_s, _ = errors_dqnav(res_d, i, traj_true, t0, smoothed=True)
        err_p, sd_p = errors_pyins(res_p, traj_true, err_d.index)
        for r in ROWS:
            sums["pyins"][r].append(np.mean(err_p[r] ** 2))
            sums["dqnav"][r].append(np.mean(err_d[r] ** 2))
            sums["smoothed"][r].append(np.mean(err_s[r] ** 2))
            ratios["pyins"][r].append(np.mean((err_p[r] / sd_p[r]) ** 2))
            ratios["dqnav"][r].append(np.mean((err_d[r] / sd_d[r]) ** 2))
            rows.append(
                dict(
                    run=i,
                    row=r,
                    pyins_rms=np.sqrt(np.mean(err_p[r] ** 2)),
                    dqnav_rms=np.sqrt(np.mean(err_d[r] ** 2)),
                    smoothed_rms=np.sqrt(np.mean(err_s[r] ** 2)),
                )
            )
        rd = jax.tree_util.tree_map(lambda a, i=i: a[i], res_d)
        gp, apar = p["gyro"], p["accel"]
        true_g = np.concatenate([gp.bias, (gp.transform - np.eye(3))[:, 2]])
        est_g = np.concatenate([np.asarray(rd.gyro_bias[-1]), np.asarray(rd.gyro_scale[-1])[:, 2]])
        sd_g = np.concatenate(
            [np.asarray(rd.gyro_bias_sd[-1]), np.asarray(rd.gyro_scale_sd[-1])[:, 2]]
        )
        # The walk moves the true bias: compare with its value at the end.
        true_g[:3] = gp.data_frame[["bias_x", "bias_y", "bias_z"]].iloc[-1].to_numpy()
        true_a = apar.data_frame[["bias_x", "bias_y", "bias_z"]].iloc[-1].to_numpy()
        bias["dqnav"].append(
            np.concatenate(
                [
                    bias_ratios(est_g, sd_g, true_g),
                    bias_ratios(rd.accel_bias[-1], rd.accel_bias_sd[-1], true_a),
                ]
            )
        )
        pg = res_p.gyro.iloc[-1]
        pgs = res_p.gyro_sd.iloc[-1]
        true_pg = gp.data_frame.iloc[-1][pg.index]
        pa, pas = res_p.accel.iloc[-1], res_p.accel_sd.iloc[-1]
        true_pa = apar.data_frame.iloc[-1][pa.index]
        bias["pyins"].append(
            np.concatenate([bias_ratios(pg, pgs, true_pg), bias_ratios(pa, pas, true_pa)])
        )
        print(f"run {i}: pyins {t_pyins[-1]:.1f} s", flush=True)

    import csv

    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / "aided_vs_pyins.csv", "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"# dqnav.aided vs pyins run_feedback_filter: {args.runs} runs of the monte_carlo problem",
        "",
        "RMS over time (every second, 600 s) and over runs; consistency = RMS of error/sd.",
        "",
        "| row | pyins RMS | dqnav RMS | dqnav / pyins | dqnav smoothed RMS | "
        "pyins error/sd | dqnav error/sd |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ROWS:
        p_, d_, s_ = (np.sqrt(np.mean(sums[k][r])) for k in ("pyins", "dqnav", "smoothed"))
        cp, cd = (np.sqrt(np.mean(ratios[k][r])) for k in ("pyins", "dqnav"))
        lines.append(
            f"| {r} | {p_:.4g} | {d_:.4g} | {d_ / p_:.3f} | {s_:.4g} | {cp:.3f} | {cd:.3f} |"
        )
    bd, bp = np.concatenate(bias["dqnav"]), np.concatenate(bias["pyins"])
    lines += [
        "",
        f"Final sensor-error estimates, |error|/sd: dqnav max {bd.max():.2f}, RMS "
        f"{np.sqrt(np.mean(bd**2)):.2f}; pyins max {bp.max():.2f}, RMS "
        f"{np.sqrt(np.mean(bp**2)):.2f} (biases and the z-column scale/misalignment).",
        "",
        f"Time: dqnav {t_dqnav:.1f} s for all {args.runs} runs in one vmapped call "
        f"(compilation included); pyins {np.sum(t_pyins):.1f} s "
        f"({np.mean(t_pyins):.2f} s a run). Units: m, m/s, degrees.",
    ]
    (RESULTS / "aided_vs_pyins.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
