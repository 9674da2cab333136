"""dqnav.aided: the error-state Kalman filter and RTS smoother, against independent truth.

The problems are pyins' own simulations (experiments/aided_vs_pyins.py: pyins 1.0.1's
``monte_carlo.ipynb`` problem, truth from its simulator): the filter's errors against the
simulator's truth, its standard deviations against the errors over Monte Carlo runs (one
vmapped call), pyins' run_feedback_filter on the very same inputs (its results stored by the
experiment, experiments/results/aided_vs_pyins.csv), central differences for the gradients.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dqnav
import dqnav.nav as nav
from dqnav import aided
from dqnav.aided._filter import ASSOCIATIVE_FROM

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

pyins = pytest.importorskip("pyins")
import aided_vs_pyins as avp  # noqa: E402

ALG = dqnav.lebedev(1, 1, 0, 0, -1)


@pytest.fixture(scope="module")
def short():
    """The monte_carlo problem over its first 60 s: truth and three runs' inputs."""
    return avp.make_problems(3, duration=60.0)


def _one(problems, i, t0, *, shift=0.0, gnss_sd=avp.GNSS_SD, **kw):
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems)
    x = jax.tree_util.tree_map(lambda a: a[i], x0)
    meas = [aided.Position(gnss_t + shift, lla[i], gnss_sd)]
    return aided.run(ALG, dth[i], dv[i], dt, x, P0, imu_m, meas, t0=t0, **kw)


# ----------------------------------------------------------------------- fast checks
def test_run_shapes_units_and_innovations(short):
    traj, t0, problems = short
    r = _one(problems, 0, t0, smooth=True)
    n = len(problems[0]["imu"])  # pyins' rows: one history row, then 20 a second
    M = (n - 1) // 20 + 1
    assert r.time.shape == (M,) and np.allclose(np.asarray(r.time), t0 + np.arange(M))
    for f in ("position_sd", "velocity_sd", "rph_sd", "gyro_bias", "accel_bias"):
        assert getattr(r, f).shape == (M, 3), f
    assert r.trajectory.ecef.shape == (M, 3)
    # The prior's 1σ comes back at t0 in the user's units (10 m, 0.3 m/s, 0.1°/0.5°),
    # less what the fix at t0 itself brings (σ 2 m on position only).
    assert np.allclose(np.asarray(r.velocity_sd[0]), 0.3, rtol=1e-6)
    assert np.allclose(np.asarray(r.rph_sd[0]), [0.1, 0.1, 0.5], rtol=1e-6)
    assert np.allclose(np.asarray(r.position_sd[0]), 1 / np.sqrt(1 / 10**2 + 1 / 2**2))
    t, white = r.innovations["position"]
    assert white.shape == (M, 3) and np.allclose(t, problems[0]["gnss"].index[:M])
    # Normalised innovations: unit variance (60 × 3 samples: ± 20 % at 3σ).
    assert 0.8 < float(jnp.sqrt(jnp.mean(white**2))) < 1.2
    assert not np.any(np.asarray(r.rejected["position"][1]))


@pytest.mark.slow
def test_errors_are_consistent_with_the_filter_sd_on_one_run(short):
    traj, t0, problems = short
    r = _one(problems, 1, t0)
    est = nav.to_pyins_trajectory(r.trajectory, t0)
    err = pyins.transform.compute_state_difference(est, traj)[avp.ROWS].to_numpy()
    sd = np.column_stack([r.position_sd, r.velocity_sd, r.rph_sd])
    # Every error within 4σ of the filter's own sd (60 epochs × 9 rows).
    assert np.all(np.abs(err) < 4 * sd)


@pytest.mark.slow
def test_asynchronous_fixes_are_applied_at_their_own_time(short):
    """Fixes half an IMU interval off the IMU grid, σ 2 cm (a fix applied at the nearest
    node would be off by v·dt/2 ≈ 0.5 m = 25 σ): normalised innovations and errors over the
    filter's sd stay unit-sized, exactly as for fixes on the grid; labelling the same fixes
    with the grid times instead (the error a nearest-node update makes) puts the errors far
    outside the filter's sd."""
    traj, t0, problems = short
    dt = float(np.diff(problems[0]["imu"].index[:2])[0])

    def fixes(t):
        lla_true = pyins.transform.resample_state(traj[pyins.util.LLA_COLS], t).to_numpy()
        ned = np.random.RandomState(7).randn(*lla_true.shape) * 0.02
        rn, re, _ = pyins.earth.principal_radii(lla_true[:, 0], lla_true[:, 2])
        lla = lla_true.copy()
        lla[:, 0] += np.rad2deg(ned[:, 0] / rn)
        lla[:, 1] += np.rad2deg(ned[:, 1] / re)
        lla[:, 2] -= ned[:, 2]
        return lla

    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt_, x0, _, _ = avp.dqnav_inputs(problems[:1])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)

    def stats(t_label, lla):
        r = aided.run(
            ALG, dth[0], dv[0], dt_, x, P0, imu_m, [aided.Position(t_label, lla, 0.02)], t0=t0
        )
        white = np.asarray(r.innovations["position"][1])[5:]  # after the start transient
        est = nav.to_pyins_trajectory(r.trajectory, t0)
        err = pyins.transform.compute_state_difference(est, traj)[["north", "east", "down"]]
        z = err.to_numpy()[5:] / np.asarray(r.position_sd)[5:]
        return np.sqrt(np.mean(white**2)), np.sqrt(np.mean(z**2))

    t_grid = np.arange(t0, t0 + 59.0, dt)  # 20 Hz fixes: the filter's sd stays at cm level
    shifted = fixes(t_grid + 0.5 * dt)
    for label, lla in ((t_grid, fixes(t_grid)), (t_grid + 0.5 * dt, shifted)):
        w, z = stats(label, lla)
        assert 0.7 < w < 1.4 and 0.5 < z < 1.6, (w, z)
    _, z_wrong = stats(t_grid, shifted)  # the filter follows the offset: errors ≫ its sd
    assert z_wrong > 5.0, z_wrong


@pytest.mark.slow
def test_measurements_outside_the_run_are_not_used_and_names_are_unique(short):
    traj, t0, problems = short
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems[:1])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)
    t = np.concatenate([[t0 - 5.0], gnss_t[:10], [t0 + 1e4]])
    fixes = np.concatenate([lla[0][:1], lla[0][:10], lla[0][:1]])
    a = aided.Position(t, fixes, 2.0)
    b = aided.Position(gnss_t[:10] + 0.5, lla[0][:10], 3.0)
    r = aided.run(ALG, dth[0], dv[0], dt, x, P0, imu_m, [a, b], t0=t0)
    assert set(r.innovations) == {"position", "position_2"}
    assert np.allclose(r.innovations["position"][0], gnss_t[:10])
    assert r.innovations["position_2"][1].shape == (10, 3)


@pytest.mark.slow
def test_gating_rejects_outliers_and_only_them(short):
    traj, t0, problems = short
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems[:1])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)
    bad = lla[0].copy()
    jumps = [20, 35, 50]
    bad[jumps, 2] += 60.0  # 60 m height jumps: 30 σ
    clean = aided.run(
        ALG,
        dth[0],
        dv[0],
        dt,
        x,
        P0,
        imu_m,
        [aided.Position(gnss_t, lla[0], 2.0)],
        t0=t0,
        gate=16.27,
    )
    gated = aided.run(
        ALG, dth[0], dv[0], dt, x, P0, imu_m, [aided.Position(gnss_t, bad, 2.0)], t0=t0, gate=16.27
    )
    naive = aided.run(
        ALG, dth[0], dv[0], dt, x, P0, imu_m, [aided.Position(gnss_t, bad, 2.0)], t0=t0
    )
    t, rej = gated.rejected["position"]
    assert np.array_equal(np.flatnonzero(np.asarray(rej)), jumps)
    assert not np.any(np.asarray(clean.rejected["position"][1]))
    alt = lambda r: np.asarray(r.trajectory.alt)  # noqa: E731
    assert np.max(np.abs(alt(gated) - alt(clean))) < 1.0
    assert np.max(np.abs(alt(naive) - alt(clean))) > 5.0


def test_bad_inputs_are_refused_with_a_message(short):
    traj, t0, problems = short
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems[:1])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)
    with pytest.raises(ValueError, match="multiple"):
        aided.run(ALG, dth[0], dv[0], dt, x, P0, imu_m, [], t0=t0, step=0.33)
    with pytest.raises(ValueError, match="one trajectory"):
        aided.run(ALG, dth[0], dv[0], dt, x0, P0, imu_m, [], t0=t0)
    with pytest.raises(ValueError, match=r"Position.lla must have shape \(m, 3\)"):
        aided.Position(gnss_t, lla[0][:, :2], 2.0)
    with pytest.raises(ValueError, match="positive"):
        aided.Position(gnss_t, lla[0], 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        aided.run(
            ALG,
            dth[0],
            dv[0],
            dt,
            x,
            P0,
            imu_m,
            [aided.Position(gnss_t * np.nan, lla[0], 1.0)],
            t0=t0,
        )
    with pytest.raises(ValueError, match="gyro_scale_sd"):
        aided.ImuModel(1e-4, 1e-3, 1e-4, 1e-2, gyro_scale_sd=np.zeros(4))
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(
            lambda t: aided.run(
                ALG, dth[0], dv[0], dt, x, P0, imu_m, [aided.Position(t, lla[0], 2.0)], t0=t0
            )
        )(gnss_t)


@pytest.mark.slow
def test_log_likelihood_gradient_matches_central_differences(short):
    """d log L / d (every ImuModel parameter — noise, bias sd, walk, a Gauss–Markov time,
    scale/misalignment sd — the lever arms of position and velocity fixes, x0, the sd)."""
    traj, t0, problems = short
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems[:1])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)
    n = 1 + 20 * 10  # 10 s
    dth, dv = dth[0][:n], dv[0][:n]
    lla = lla[0][:11]
    t_v = gnss_t[:11] + 0.5
    vned = pyins.transform.resample_state(traj[["VN", "VE", "VD"]], t_v).to_numpy()

    def loglik(p):
        imu = aided.ImuModel(
            gyro_noise=p["gn"],
            accel_noise=p["an"],
            gyro_bias_sd=p["gb"],
            accel_bias_sd=p["ab"],
            gyro_bias_walk=p["gw"],
            accel_bias_walk=p["aw"],
            gyro_scale_sd=p["gs"],
            accel_bias_time=p["at"],
        )
        x_ = nav.NavState(x.ecef + p["dr"], x.velocity_ecef, x.quaternion_eb, x.earth)
        meas = [
            aided.Position(gnss_t[:11], lla, p["sd"], lever_arm=p["lever"]),
            aided.NedVelocity(t_v, vned, 0.3, lever_arm=p["lever_v"]),
        ]
        return aided.run(ALG, dth, dv, dt, x_, P0, imu, meas, t0=t0).log_likelihood

    p = dict(
        gn=jnp.asarray(imu_m.gyro_noise) * 1.0,
        an=jnp.asarray(imu_m.accel_noise) * 1.0,
        gb=jnp.asarray(imu_m.gyro_bias_sd) * 1.0,
        ab=jnp.asarray(imu_m.accel_bias_sd) * 1.0,
        # The walks ×30: over 20 s the likelihood's dependence on the real ones is below
        # what central differences resolve through its rounding noise.
        gw=jnp.asarray(imu_m.gyro_bias_walk) * 30.0,
        aw=jnp.asarray(imu_m.accel_bias_walk) * 30.0,
        gs=jnp.asarray(imu_m.gyro_scale_sd) + 0.0,
        at=jnp.asarray(300.0),
        lever_v=jnp.array([1.0, 0.5, -0.5]),
        dr=jnp.zeros(3),
        sd=jnp.asarray(2.0),
        lever=jnp.array([0.3, -0.2, -1.0]),
    )
    # Every leaf strongly typed, as the perturbed copies below are (a weakly typed scalar such
    # as jnp.asarray(300.0) would make each perturbed key a new signature: one compilation per
    # key instead of one for all).
    p = {key: jnp.asarray(np.asarray(v, np.float64)) for key, v in p.items()}
    g = jax.grad(loglik)(p)
    # The differences' 48 evaluations through one compiled program.
    value = jax.jit(loglik)
    SCALE = {"dr": 1.0, "lever": 0.3, "lever_v": 0.3}
    CHECK = {"gs": (1, 2), "dr": (2,), "lever": (0,), "lever_v": (1,)}
    for key in p:
        v = np.asarray(p[key], np.float64)
        # One component of each vector (every kind of parameter; the others are the same code).
        for idx in [CHECK.get(key, ())] if v.shape else [()]:
            # The likelihood carries rounding noise of ~1e-9 (a 24-state covariance spanning
            # 14 decades): steps of 1 % keep both it and the truncation error below 1e-5.
            h = 1e-2 * max(abs(float(v[idx])), SCALE.get(key, 0.0))
            up, dn = dict(p), dict(p)
            vu, vd = v.copy(), v.copy()
            vu[idx] += h
            vd[idx] -= h
            up[key], dn[key] = jnp.asarray(vu), jnp.asarray(vd)
            fd1 = (float(value(up)) - float(value(dn))) / (2 * h)
            up[key], dn[key] = jnp.asarray(v + (vu - v) / 2), jnp.asarray(v + (vd - v) / 2)
            fd2 = (float(value(up)) - float(value(dn))) / h
            fd = (4 * fd2 - fd1) / 3  # Richardson: truncation O(h⁴)
            ad = float(np.asarray(g[key])[idx])
            assert abs(ad - fd) <= 2e-4 * abs(fd) + 1e-3, (key, idx, ad, fd)


# ----------------------------------------------------------------------- Monte Carlo
@pytest.fixture(scope="module")
def monte_carlo():
    """20 runs of the full 600 s problem in one vmapped call (filter and smoother)."""
    traj, t0, problems = avp.make_problems(20)
    return traj, t0, problems, avp.run_dqnav(problems, t0, smooth=True)


@pytest.mark.slow
def test_monte_carlo_consistency_and_smoother(monte_carlo):
    """RMS(error/sd) within [0.7, 1.3] for every row; final bias errors below 2 sd; the
    smoother never worse than the filter on average."""
    traj, t0, problems, res = monte_carlo
    ratio = {r: [] for r in avp.ROWS}
    mse_f = {r: [] for r in avp.ROWS}
    mse_s = {r: [] for r in avp.ROWS}
    for i, p in enumerate(problems):
        err, sd = avp.errors_dqnav(res, i, traj, t0)
        err_s, _ = avp.errors_dqnav(res, i, traj, t0, smoothed=True)
        for r in avp.ROWS:
            ratio[r].append(np.mean((err[r] / sd[r]) ** 2))
            mse_f[r].append(np.mean(err[r] ** 2))
            mse_s[r].append(np.mean(err_s[r] ** 2))
        rd = jax.tree_util.tree_map(lambda a, i=i: a[i], res)
        true_g = p["gyro"].data_frame[["bias_x", "bias_y", "bias_z"]].iloc[-1].to_numpy()
        true_a = p["accel"].data_frame[["bias_x", "bias_y", "bias_z"]].iloc[-1].to_numpy()
        assert np.all(avp.bias_ratios(rd.gyro_bias[-1], rd.gyro_bias_sd[-1], true_g) < 3)
        assert np.all(avp.bias_ratios(rd.accel_bias[-1], rd.accel_bias_sd[-1], true_a) < 3)
    for r in avp.ROWS:
        c = np.sqrt(np.mean(ratio[r]))
        assert 0.7 < c < 1.3, (r, c)
        assert np.mean(mse_s[r]) <= np.mean(mse_f[r]), r
    # Final bias error / sd over all runs and axes: RMS below 2 (a single one may exceed it).
    ratios = []
    for i, p in enumerate(problems):
        rd = jax.tree_util.tree_map(lambda a, i=i: a[i], res)
        ratios.append(
            avp.bias_ratios(
                rd.gyro_bias[-1],
                rd.gyro_bias_sd[-1],
                p["gyro"].data_frame[["bias_x", "bias_y", "bias_z"]].iloc[-1].to_numpy(),
            )
        )
    assert np.sqrt(np.mean(np.concatenate(ratios) ** 2)) < 2


@pytest.mark.slow
def test_errors_no_larger_than_pyins_feedback_filter(monte_carlo):
    """pyins' run_feedback_filter on the same 20 runs (its RMS stored by
    experiments/aided_vs_pyins.py from the same seeded inputs): dqnav's RMS over time and
    runs of every row is no larger, to the 1 % the two filters' discretisations differ by."""
    traj, t0, problems, res = monte_carlo
    stored = {}
    with open(ROOT / "experiments" / "results" / "aided_vs_pyins.csv") as f:
        for row in csv.DictReader(f):
            stored.setdefault(row["row"], {})[int(row["run"])] = float(row["pyins_rms"])
    for r in avp.ROWS:
        runs = sorted(stored[r])[: len(problems)]
        assert len(runs) == len(problems)
        pyins_ms = np.mean([stored[r][i] ** 2 for i in runs])
        ours = np.mean([np.mean(avp.errors_dqnav(res, i, traj, t0)[0][r] ** 2) for i in runs])
        assert np.sqrt(ours) <= 1.01 * np.sqrt(pyins_ms), (r, np.sqrt(ours), np.sqrt(pyins_ms))


@pytest.mark.slow
def test_fit_recovers_a_mis_set_noise_model(short):
    """The fixes' σ (truly 2 m) set to 6 m and the gyro ARW (truly 1 °/√h) to 10 °/√h:
    maximising the likelihood over three 60 s runs (one vmapped objective) brings the fixes'
    σ back within 10 % and the ARW to within a factor 2, and raises log L."""
    traj, t0, problems = short
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, gnss_t, lla = avp.dqnav_inputs(problems)

    def objective(p):
        imu = dataclasses.replace(imu_m, gyro_noise=p["arw"])

        def one(dth, dv, x, lla):
            meas = [aided.Position(gnss_t, lla, p["sd"])]
            return aided.run(ALG, dth, dv, dt, x, P0, imu, meas, t0=t0).log_likelihood

        return jnp.sum(jax.vmap(one)(dth, dv, x0, lla))

    true_arw = float(imu_m.gyro_noise)
    start = {"sd": jnp.asarray(6.0), "arw": jnp.asarray(10 * true_arw)}
    out = aided.fit(objective, start, steps=60, learning_rate=0.1)
    assert float(out.log_likelihood[-1]) > float(out.log_likelihood[0])
    assert abs(float(out.params["sd"]) / 2.0 - 1) < 0.1, out.params
    assert 0.5 < float(out.params["arw"]) / true_arw < 2.0, out.params


@pytest.mark.parametrize("gradient", ["forward", "reverse"])
def test_fit_reaches_the_closed_form_maximum_in_either_mode(gradient):
    """Zero-mean Gaussian samples x with unknown σ (and a second pytree leaf, τ, of an
    exponential sample): the likelihood's maximum is σ² = mean(x²), τ = mean(y) in closed
    form; fit gets there from a factor 5 off in either gradient mode, and refuses an unknown
    mode."""
    rng = np.random.default_rng(7)
    x = jnp.asarray(rng.normal(0.0, 3.0, 400))
    y = jnp.asarray(rng.exponential(0.2, 300))

    def loglik(p):
        s2 = p["sigma"] ** 2
        return -0.5 * jnp.sum(x**2 / s2 + jnp.log(s2)) - jnp.sum(y / p["tau"] + jnp.log(p["tau"]))

    start = {"sigma": jnp.asarray(15.0), "tau": jnp.asarray([0.04])}
    out = aided.fit(loglik, start, steps=400, learning_rate=0.05, gradient=gradient)
    assert abs(float(out.params["sigma"]) / float(jnp.sqrt(jnp.mean(x**2))) - 1) < 1e-3
    assert abs(float(out.params["tau"][0]) / float(jnp.mean(y)) - 1) < 1e-3
    assert out.params["tau"].shape == (1,)
    assert float(out.log_likelihood[-1]) > float(out.log_likelihood[0])
    with pytest.raises(ValueError, match="gradient must be one of"):
        aided.fit(loglik, start, gradient="central")


def _static_problem(n_epochs: int, dtype, dt: float = 0.01):
    """A level IMU at rest at 45° N (exact increments: Earth rate and gravity)."""
    g = float(nav.WGS84.gravity(45.0, 0.0))
    w = np.array([1.0, 0.0, -1.0]) * nav.WGS84.rate * 0.5**0.5
    n = 1 + n_epochs
    dth = (np.zeros((n, 3)) + w * dt).astype(dtype)
    dv = (np.zeros((n, 3)) + np.array([0.0, 0.0, -g]) * dt).astype(dtype)
    x0 = nav.initial_state(45.0, 7.0, 0.0, dtype=dtype)
    imu = aided.ImuModel(
        gyro_noise=1e-4,
        accel_noise=1e-3,
        gyro_bias_sd=1e-3,
        accel_bias_sd=0.05,
        gyro_bias_walk=1e-5,
        accel_bias_walk=1e-4,
        gyro_scale_sd=np.full(3, 1e-3),
        accel_scale_sd=np.full(3, 1e-3),
    )
    t = np.arange(1, n_epochs + 1) * dt
    return dth, dv, x0, imu, t


def _min_normalised_eigenvalue(P):
    P = np.asarray(P, np.float64)
    if np.isnan(P).any():
        return -np.inf
    d = np.sqrt(np.maximum(np.einsum("mii->mi", P), 1e-300))
    Pn = P / d[:, :, None] / d[:, None, :]
    return float(np.linalg.eigvalsh(0.5 * (Pn + np.swapaxes(Pn, 1, 2))).min())


@pytest.mark.slow
@pytest.mark.parametrize("lat", [0.0, 30.0, 45.0, 89.9])
def test_gravity_gradient_closed_form_matches_differences_and_jacfwd(lat):
    """The error dynamics' G = ∂g/∂r in closed form against central differences of the
    gravity itself (steps of 1 m: truncation ~1e-13 of G) and against jax.jacfwd, at the
    ground and 10 km up. (G is not symmetric: normal gravity along the ellipsoid normal,
    with its height correction, is not the gradient of a potential; 0.35 % at 45°.)"""
    from dqnav.aided._dynamics import gravity_ecef, gravity_gradient

    earth = nav.WGS84
    for alt in (0.0, 1.0e4):
        r = jnp.asarray(nav.geodetic_to_ecef(lat, 17.0, alt, earth))
        G = np.asarray(gravity_gradient(earth, r))
        step = 1.0
        fd = np.stack(
            [
                (gravity_ecef(earth, r + step * e) - gravity_ecef(earth, r - step * e)) / (2 * step)
                for e in np.eye(3)
            ],
            -1,
        )
        scale = np.abs(G).max()  # ~3e-6 1/s²
        np.testing.assert_allclose(G, fd, rtol=0, atol=1e-7 * scale)
        np.testing.assert_allclose(G, np.asarray(jax.jacfwd(lambda x: gravity_ecef(earth, x))(r)),
                                   rtol=0, atol=1e-9 * scale)  # fmt: skip


def test_covariance_stays_positive_definite_over_1e5_updates():
    """10⁵ updates (position σ 10 µm and velocity σ 1 µm/s at 100 Hz for 500 s) after a
    prior of 100 km and 1 km/s: the Joseph form keeps P symmetric positive definite at every
    epoch; the plain (I − KH)P loses it at the first update (the same run)."""
    n = 50_000
    dth, dv, x0, imu, t = _static_problem(n, np.float64)
    P0 = aided.initial_covariance(1e5, 1e3, 5.0, 30.0)
    lla = np.tile([45.0, 7.0, 0.0], (n, 1))
    meas = [aided.Position(t, lla, 1e-5), aided.NedVelocity(t, np.zeros((n, 3)), 1e-6)]
    r = aided.run(ALG, dth, dv, 0.01, x0, P0, imu, meas, step=0.01)
    assert sum(w.shape[0] for _, w in r.innovations.values()) == 2 * n
    assert _min_normalised_eigenvalue(r.covariance) > 0
    assert np.allclose(np.asarray(r.covariance), np.swapaxes(np.asarray(r.covariance), 1, 2))
    naive = aided.run(
        ALG,
        dth[:2001],
        dv[:2001],
        0.01,
        x0,
        P0,
        imu,
        [
            aided.Position(t[:2000], lla[:2000], 1e-5),
            aided.NedVelocity(t[:2000], np.zeros((2000, 3)), 1e-6),
        ],
        step=0.01,
        joseph=False,
    )
    assert _min_normalised_eigenvalue(naive.covariance) < 0


@pytest.mark.slow
def test_float32_run_matches_float64_at_its_resolution():
    """The same static run in float32 and float64 on the same (float32-rounded) inputs, GNSS
    σ 2 m. In float32 the nominal ECEF position is rounded to ½ ulp of 6.4e6 m (0.25 m) at
    every epoch's reset, a random walk of 0.25/√3 m a step (docs/aided.md): the positions
    agree within 4 σ of that walk over the 30 epochs, the 1σ to 1e-3 relative."""
    dth, dv, x0, imu, _ = _static_problem(3000, np.float32)
    t = np.arange(0.0, 30.5, 1.0)
    rng = np.random.RandomState(3)
    lla = np.tile([45.0, 7.0, 0.0], (t.size, 1)) + rng.randn(t.size, 3) * [2e-5, 3e-5, 2.0]
    lla = lla.astype(np.float32)
    P0 = aided.initial_covariance(10.0, 0.3, 0.1, 0.5)
    out = {}
    for dtype in (np.float32, np.float64):
        x = jax.tree_util.tree_map(lambda a, d=dtype: jnp.asarray(a, d), x0)
        meas = [aided.Position(t, lla.astype(dtype), np.asarray(2.0, dtype))]
        r = aided.run(ALG, dth.astype(dtype), dv.astype(dtype), 0.01, x, P0, imu, meas)
        assert r.trajectory.ecef.dtype == dtype and r.position_sd.dtype == dtype
        out[dtype] = r
    a, b = out[np.float32], out[np.float64]
    d = np.asarray(a.trajectory.ecef, np.float64) - np.asarray(b.trajectory.ecef)
    walk = 0.25 / np.sqrt(3) * np.sqrt(30)
    assert np.max(np.abs(d)) < 4 * walk, np.max(np.abs(d))
    rel = np.abs(np.asarray(a.position_sd, np.float64) / np.asarray(b.position_sd) - 1)
    assert np.max(rel) < 1e-3, np.max(rel)
    assert np.isfinite(float(a.log_likelihood))


@pytest.mark.slow
def test_without_measurements_the_filter_is_the_mechanisation(short):
    """No measurements, initial bias estimates given: the filter's nominal is dqnav's own
    free-inertial navigation of the compensated increments (nav.navigate with SensorErrors),
    restarted at every epoch; result.time is t0 + j·step in float64."""
    traj, t0, problems = short
    p = problems[2]
    imu_m, P0 = avp.dqnav_model()
    dth, dv, dt, x0, _, _ = avp.dqnav_inputs([p])
    x = jax.tree_util.tree_map(lambda a: a[0], x0)
    bg, ba = p["gyro"].bias, p["accel"].bias
    r = aided.run(ALG, dth[0], dv[0], dt, x, P0, imu_m, [], t0=t0, gyro_bias=bg, accel_bias=ba)
    assert r.time.dtype == np.float64 and np.allclose(np.asarray(r.time) - t0, np.arange(60))
    assert np.array_equal(np.asarray(r.gyro_bias), np.broadcast_to(bg, r.gyro_bias.shape))
    z = np.zeros(3)
    errors = nav.SensorErrors(
        jnp.asarray(bg),
        jnp.asarray(ba),
        jnp.asarray(z),
        jnp.asarray(z),
        jnp.zeros((3, 3)),
        jnp.zeros((3, 3)),
    )
    free = nav.navigate(ALG, dth[0], dv[0], dt, x, sensor_errors=errors)
    ref = np.asarray(free.ecef)[::20][: r.time.shape[0]]
    d = np.max(np.linalg.norm(np.asarray(r.trajectory.ecef) - ref, axis=-1))
    # The restart changes only where the low-rate recurrence puts its fourth-order
    # gravitation nodes: a discretisation difference of ~1e-7 of the distance travelled.
    travelled = np.max(np.linalg.norm(ref - ref[0], axis=-1))
    assert d < 1e-6 * travelled, (d, travelled)


@pytest.mark.slow
def test_default_method_is_the_parallel_prefix_for_long_epochs(short):
    """method=None: an epoch of at least ASSOCIATIVE_FROM sub-intervals is navigated as a
    parallel prefix (the same program as method="associative"), unless the adjoint object
    refuses that method (BlockedAdjoint: the scan); the two methods agree to rounding."""
    traj, t0, problems = short
    step = 2.0  # 40 sub-intervals of 0.05 s
    assert step / 0.05 >= ASSOCIATIVE_FROM
    runs = {
        m: _one(problems, 0, t0, step=step, **kw)
        for m, kw in {
            "default": {},
            "associative": {"method": "associative"},
            "blocked": {"adjoint": dqnav.BlockedAdjoint()},
            "scan": {"method": "scan"},
        }.items()
    }
    for a, b in (("default", "associative"), ("blocked", "scan")):
        assert np.array_equal(runs[a].trajectory.ecef, runs[b].trajectory.ecef), (a, b)
        assert float(runs[a].log_likelihood) == float(runs[b].log_likelihood), (a, b)
    a, b = runs["default"].trajectory, runs["scan"].trajectory
    # Different arithmetic (the products' order), the same result to rounding.
    dv = np.max(np.abs(np.asarray(a.velocity_ecef - b.velocity_ecef)))
    dq = np.max(np.abs(np.asarray(a.quaternion_eb - b.quaternion_eb)))
    assert 0 < dv < 1e-10 and dq < 1e-13, (dv, dq)
    ll = float(runs["default"].log_likelihood)
    assert abs(ll - float(runs["scan"].log_likelihood)) < 1e-12 * abs(ll)


def test_position_checks_latitudes_also_under_vmap():
    """Under vmap the concrete value carries the batch axis: heights above 90 m are not
    latitudes, a latitude of 95° is refused."""
    t = np.arange(3.0)
    lla = np.tile([50.0, 60.0, 100.0], (2, 3, 1))
    out = jax.vmap(lambda a: aided.Position(t, a, 1.0).lla)(lla)
    assert out.shape == (2, 3, 3)
    bad = lla.copy()
    bad[1, 2, 0] = 95.0
    with pytest.raises(ValueError, match=r"\[-90, 90\]"):
        jax.vmap(lambda a: aided.Position(t, a, 1.0).lla)(bad)


def test_fit_compiles_an_objective_once_and_takes_data_as_args():
    """The same objective fitted twice, on two data sets passed as ``args``: traced once
    (a Python side effect counts the traces), each fit at its own closed-form maximum
    σ = √mean(x²); the cache holds the objective weakly (gone once the caller drops it)."""
    import gc
    import weakref

    from dqnav.aided import _fit

    traces = []

    def loglik(p, x):
        traces.append(1)
        s2 = p["sigma"] ** 2
        return -0.5 * jnp.sum(x**2 / s2 + jnp.log(s2))

    rng = np.random.default_rng(3)
    start = {"sigma": jnp.asarray(10.0)}
    for scale in (2.0, 0.5):
        x = jnp.asarray(rng.normal(0.0, scale, 500))
        for gradient in ("forward", "reverse"):
            out = aided.fit(loglik, start, steps=300, learning_rate=0.05, gradient=gradient,
                            args=(x,))  # fmt: skip
            want = float(jnp.sqrt(jnp.mean(x**2)))
            assert abs(float(out.params["sigma"]) / want - 1) < 1e-3, (scale, gradient)
    assert len(traces) == 2  # once per gradient mode, not once per call
    ref = weakref.ref(loglik)
    del loglik
    gc.collect()
    assert ref() is None and len(_fit._COMPILED) == 0
