"""The stages that :func:`navigate` and :func:`navigate_chunks` share.

``navigate`` (_mechanisation.py) runs them on the whole log at once, ``navigate_chunks``
(_streaming.py) on windows of it, so that both compute every number from the same inputs by
the same arithmetic: the arguments' checks, the compensated and broadcast increments, stage 1
(the thrust θ by :func:`dqnav.integrate`), the low-rate recurrence's initial carry and
stage 4 (back to ECEF). Stages 2–3 are in _low_rate.py.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._algorithm import check_algorithm
from .._checks import check_int
from .._integrate import check_increments as _check_increments
from .._integrate import integrate_checked
from ._earth import Earth
from ._low_rate import default_gravity_every, gravitation_inertial, rot_z_cs
from ._state import NavState
from ._validate import check_positive_scalar


def check_run(algorithm, x0, earth, dt):
    """(earth, dt, k, history) of a run, each refused with a message naming it."""
    if not isinstance(x0, NavState):
        raise TypeError(
            f"x0 must be a NavState (dqnav.nav.initial_state(...)), got {type(x0).__name__}"
        )
    earth = x0.earth if earth is None else earth
    if not isinstance(earth, Earth):
        raise TypeError(f"earth must be a dqnav.nav.Earth, got {type(earth).__name__}")
    dt = check_positive_scalar(dt, "dt")
    check_algorithm(algorithm)
    return earth, dt, int(algorithm.k), int(algorithm.history)


def check_increments(dtheta, dv, dtype=None):
    """Gyro and accelerometer increments (..., n, 3) of one shape, finite: the check of
    :func:`dqnav.integrate` under navigation's names (``dv`` cast to ``dtheta``'s dtype,
    both to ``dtype`` when given). Stage 1 then integrates without checking them again."""
    return _check_increments(dtheta, dv, names=("dtheta", "dv"), dtype=dtype, cast=True)


def gravity_steps(gravity_every, H: float) -> int:
    """Steps per gravitation interval (before the cap at the run's N steps)."""
    if gravity_every is None:
        return default_gravity_every(H)
    return check_int(gravity_every, "gravity_every", minimum=1)


def prepare(dtheta, dv, x0, sensor_errors, dt, batch):
    """Compensated, broadcast increments and the initial ECEF state in their dtype."""
    if sensor_errors is not None:
        dtheta, dv = sensor_errors.compensate(dtheta, dv, dt)
    dtype = dtheta.dtype
    n = dtheta.shape[-2]
    dtheta = jnp.broadcast_to(dtheta, (*batch, n, 3))
    dv = jnp.broadcast_to(dv, (*batch, n, 3))
    r0 = jnp.broadcast_to(x0.ecef.astype(dtype), (*batch, 3))
    v0 = jnp.broadcast_to(x0.velocity_ecef.astype(dtype), (*batch, 3))
    q0 = jnp.broadcast_to(x0.quaternion_eb.astype(dtype), (*batch, 4))
    return dtheta, dv, r0, v0, q0


def thrust(algorithm, dtheta, dv, theta0, method=None, adjoint=None):
    """Stage 1: θ from the body increments alone (inertial frame i = ECEF at t = 0).

    The increments were checked by :func:`check_increments` (the sensor errors' compensation
    keeps their shape and dtype), so they are integrated without a second check.
    Returns Λ (..., N + 1, 4), W_I (..., N + 1, 3) and θ at the step ends."""
    traj = integrate_checked(algorithm, dtheta, dv, theta0, method=method, adjoint=adjoint)
    return traj.attitude, traj.velocity_I, traj.theta


def inertial_start(earth: Earth, r0, v0):
    """The low-rate recurrence's initial carry (dr, er, dV, eV, g_i) at t = 0.

    dr = r_i − ρ(t), dV = V_i − ρ̇(t) relative to the start point's inertial motion
    ρ(t) = R_z(ω t) r0 (so dr = 0, dV = v0 at t = 0), er, eV their compensated-summation
    residuals, g_i the inertial gravitation.
    """
    zero = jnp.zeros_like(r0)
    G_start = gravitation_inertial(earth, r0, zero, jnp.zeros((), r0.dtype))
    return zero, zero, v0, zero, G_start


def to_ecef(earth: Earth, t, r0, dr, dV, Lam):
    """Stage 4: r, V and Λ = q_ib back to ECEF at the times t (...) since the start.

    With r_i = ρ + dr, V_i = ρ̇ + dV (ρ(t) = R_z(ω t) r0): r_e = r0 + R_z(−ω t) dr and
    v_e = R_z(−ω t) (dV − ω ẑ × dr), no large terms cancelling; only the ECEF position's
    final sum rounds at |r0| (float32: half an ulp of 6.4e6 m, 0.25 m). q_eb = q_z(−ω t) ∘ Λ
    written out on the components (q_z has two zero ones). One sine and one cosine per
    step, of the half angle: cos ωt = 1 − 2 sin²(ωt/2), sin ωt = 2 sin(ωt/2) cos(ωt/2).
    """
    half = -0.5 * earth.rate * t
    ch, sh = jnp.cos(half), jnp.sin(half)
    c, s = 1.0 - 2.0 * sh * sh, 2.0 * sh * ch  # cos and sin of −ω t
    d_e = rot_z_cs(dr, c, s)
    v_e = rot_z_cs(dV, c, s)
    v_e = v_e - earth.rate * jnp.stack([-d_e[..., 1], d_e[..., 0], jnp.zeros_like(d_e[..., 2])], -1)
    w, x, y, z = (Lam[..., i] for i in range(4))
    q_eb = jnp.stack([ch * w - sh * z, ch * x - sh * y, ch * y + sh * x, ch * z + sh * w], -1)
    return r0[..., None, :] + d_e, v_e, q_eb


def start_point(x0: NavState, dtype):
    """x0's ECEF position (*x0.shape, 3) in the run's dtype, not broadcast to the batch."""
    return jnp.asarray(x0.ecef).astype(dtype)
