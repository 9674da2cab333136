"""dqnav.nav against pyins on pyins' own simulator, and the converters to and from its tables.

The comparison code is experiments/nav_vs_pyins.py (its full run, 1 h at 100 Hz and 10 min
of high dynamics at 200 Hz, writes the table quoted in docs/navigation.md); here shorter runs
of the same two motions.
"""

from __future__ import annotations

import importlib.util
import pathlib

import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import dqnav
import dqnav.nav as nav

_path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "nav_vs_pyins.py"
_spec = importlib.util.spec_from_file_location("nav_vs_pyins", _path)
E = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(E)


def _errors(alg, ref, imu):
    earth = nav.Earth(gravity="somigliana")
    p_traj, _ = E.run_pyins(ref, imu)
    d_traj, idx, _ = E.run_dqnav(alg, ref, imu, earth)
    p_end, p_max = E.errors(p_traj.iloc[idx], ref, idx)
    d_end, d_max = E.errors(d_traj, ref, idx)
    return dict(zip(E.COLUMNS, zip(p_end, d_end, p_max, d_max, strict=True), strict=True))


@pytest.mark.slow
def test_sine_velocity_pyins_class_algorithm_no_worse_on_every_row():
    """pyins' own test motion, 300 s at 100 Hz: with pyins' algorithm (k = 1, ξ = 1/12, one
    sample plus the previous one) dqnav is no worse in any quantity, at the end or at the
    maximum over time (the Earth and transport rates are exact in the inertial frame)."""
    ref, imu = E.sine_velocity(300.0)
    rows = _errors(dqnav.lebedev(1, 1, 0, 0, -1), ref, imu)
    for col, (p_end, d_end, p_max, d_max) in rows.items():
        assert d_end <= p_end and d_max <= p_max, (col, p_end, d_end, p_max, d_max)
    # And by a wide margin in position (pyins' trapezoid and first-order rates).
    assert rows["down"][3] < 1e-2 * rows["down"][2]


@pytest.mark.slow
def test_high_dynamics_higher_order_algorithm_clearly_better():
    """Coning at 1.5 Hz with ~280 °/s peaks, 20 s at 200 Hz: the algorithm error dominates.

    pyins' class of algorithm gives the same attitude error in both (the same coning
    correction: equal to 1e-4 as a body → ECEF rotation, within 2 % in NED roll, pitch and
    heading, which also carry each navigator's own position error); the k = 2 algorithm
    (1, 0, 2, 1) with 2μ₂ − 3kμ₁ = 0 beats pyins on every row, and by more than 3× in roll,
    pitch and velocity.
    """
    ref, imu = E.high_dynamics(20.0)
    same = _errors(dqnav.lebedev(1, 1, 0, 0, -1), ref, imu)
    for col in ("roll", "pitch", "heading"):
        p_max, d_max = same[col][2], same[col][3]
        assert abs(d_max - p_max) < 0.02 * p_max, (col, p_max, d_max)
    # Read as the body → ECEF rotation (free of the NED frame's tilt by each navigator's own
    # position error) the two attitude errors are the same coning error, to 1e-4 of it.
    for j in (0, 2):
        p_att, d_att = same["attitude (ECEF)"][j], same["attitude (ECEF)"][j + 1]
        assert abs(d_att - p_att) < 1e-4 * p_att, (j, p_att, d_att)
    better = _errors(dqnav.lebedev(2, 1, 0, 2, 1), ref, imu)
    for col, (_, _, p_max, d_max) in better.items():
        assert d_max < p_max, (col, p_max, d_max)
    for col in ("roll", "pitch", "VN", "VE", "VD"):
        assert better[col][3] < better[col][2] / 3, (col, better[col])


def test_pyins_table_round_trip_and_conventions():
    rng = np.random.default_rng(0)
    table = pd.DataFrame(
        np.column_stack(
            [
                rng.uniform(-80, 80, 4),
                rng.uniform(-170, 170, 4),
                rng.uniform(0, 1e3, 4),
                rng.normal(size=(4, 3)),
                rng.uniform(-170, 170, 4),
                rng.uniform(-80, 80, 4),
                rng.uniform(-170, 170, 4),
            ]
        ),
        index=pd.Index([0.0, 0.1, 0.2, 0.3], name="time"),
        columns=["lat", "lon", "alt", "VN", "VE", "VD", "roll", "pitch", "heading"],
    )
    states = nav.from_pyins_trajectory(table)
    assert states.shape == (4,)
    traj = nav.NavTrajectory(
        jnp.asarray(table.index.to_numpy()),
        states.ecef,
        states.velocity_ecef,
        states.quaternion_eb,
        states.earth,
    )
    back = nav.to_pyins_trajectory(traj)
    np.testing.assert_allclose(back.to_numpy(), table.to_numpy(), atol=1e-9)
    np.testing.assert_allclose(back.index.to_numpy(), table.index.to_numpy())
    with pytest.raises(ValueError, match="takes one trajectory"):
        nav.to_pyins_trajectory(
            nav.NavTrajectory(
                traj.time, traj.ecef[None], traj.velocity_ecef[None], traj.quaternion_eb[None]
            )
        )
    with pytest.raises(ValueError, match="lacks the pyins columns"):
        nav.state_from_pyins(table.drop(columns="roll"))


def test_increments_from_pyins_checks_the_table():
    imu = pd.DataFrame(
        np.ones((5, 6)),
        index=pd.Index([0.0, 0.01, 0.02, 0.03, 0.04], name="time"),
        columns=["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"],
    )
    dth, dv, dt = nav.increments_from_pyins(imu)
    assert dth.shape == dv.shape == (5, 3) and dt == pytest.approx(0.01)
    bad = imu.copy()
    bad.index = pd.Index([0.0, 0.01, 0.02, 0.05, 0.06], name="time")
    with pytest.raises(ValueError, match="time index must be uniform: step 2 is 0.03"):
        nav.increments_from_pyins(bad)
    bad = imu.copy()
    bad.iloc[3, 4] = np.nan
    with pytest.raises(ValueError, match="non-finite value in row 3"):
        nav.increments_from_pyins(bad)
