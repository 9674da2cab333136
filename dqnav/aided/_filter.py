"""``aided.run``: the error-state (feedback) Kalman filter on dqnav's mechanisation.

One ``lax.scan`` over filter epochs t0 + j·step. Each epoch:

1. compensates its block of increments with the current bias and scale estimates and
   navigates it from the epoch's nominal state with :func:`dqnav.nav.navigate` (any dqnav
   algorithm; the increments of the ``history`` rows before the block are its past data);
2. scans the covariance-propagation sub-intervals: Φ, Q_d from the error dynamics at the
   sub-interval's nominal (:mod:`._dynamics`), then the samples that fall in it, each at its
   own time (nominal interpolated there; Jacobian by ``jax.jacfwd``; Joseph update; χ²
   gating; likelihood);
3. resets: the nominal at the epoch's end is moved by the error estimate exactly (x ⊕ δx)
   and the covariance by the reset Jacobian; the next block is compensated with the new
   biases (feedback).

Nothing in the scan is Python control flow on values, so ``jit``, ``grad`` and ``vmap`` (one
call for many Monte Carlo runs) hold. The derivation: docs/theory.md, "Aided navigation".
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._jit import jit_over_algorithm
from .._quaternion import exp_rotation, qconj, qmul, quat_to_matrix
from ..kernels import Associative
from ..kernels._adjoints import check_adjoint
from ..nav import Earth, NavState, SensorErrors, navigate, rph_to_quaternion
from ..nav._frames import ecef_to_geodetic_rad, ned_to_ecef_quaternion_rad, quaternion_to_rph
from ..nav._validate import as_float_array, check_finite, check_positive_scalar
from ._dynamics import discretise, error_dynamics, gravity_ecef, propagate_covariance
from ._measurements import Measurement, measurement_times
from ._model import ImuModel, InitialCovariance
from ._result import AidedResult, outputs
from ._schedule import schedule
from ._smoother import smooth_epochs
from ._state import AidedState, Layout, Nominal, retract, skew

__all__ = ["run"]

_LOG_2PI = math.log(2.0 * math.pi)
# Sub-intervals per epoch from which method=None navigates each block as a parallel prefix
# ("associative") rather than by the sequential scan (docs/aided.md, "Performance").
ASSOCIATIVE_FROM = 40


# ------------------------------------------------------------------------------ set-up
def _steps(value: float, H: float, name: str) -> int:
    n = round(value / H)
    if n < 1 or abs(n * H - value) > 1e-6 * max(value, H):
        raise ValueError(
            f"{name} = {value} s must be a positive multiple of the algorithm's step k·dt = {H} s"
        )
    return n


def _default_propagation(s: int, H: float, target: float = 0.1) -> int:
    """The largest divisor c of s with c·H ≤ target (at least 1)."""
    best = 1
    for c in range(1, s + 1):
        if s % c == 0 and c * H <= target * (1 + 1e-9):
            best = c
    return best


def _layout(imu: ImuModel, measurements) -> Layout:
    extra = []
    names = set()
    for m in measurements:
        for name, size, *_ in m.states:
            if name in names:
                raise ValueError(f"two measurements declare the extra state {name!r}")
            names.add(name)
            extra.append((name, int(size)))
    return Layout(imu.n_gyro_scale, imu.n_accel_scale, tuple(extra))


def _names(measurements) -> tuple[str, ...]:
    seen: dict[str, int] = {}
    out = []
    for m in measurements:
        base = m.name
        seen[base] = seen.get(base, 0) + 1
        out.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return tuple(out)


def _rph_jacobian(q_nb):
    """∂ rph (degrees) / ∂ψ (rad) of a NED-frame rotation error ψ: Exp(ψ) ∘ q_nb."""
    return jax.jacfwd(lambda psi: quaternion_to_rph(qmul(exp_rotation(psi), q_nb)))(
        jnp.zeros(3, q_nb.dtype)
    )


def _initial_P(layout: Layout, P0: InitialCovariance, imu: ImuModel, x0: NavState, extra_sd):
    dtype = x0.ecef.dtype
    n = layout.n
    lat, lon, _ = ecef_to_geodetic_rad(x0.ecef, x0.earth)
    C_en = quat_to_matrix(ned_to_ecef_quaternion_rad(lat, lon))
    q_nb = qmul(qconj(ned_to_ecef_quaternion_rad(lat, lon)), x0.quaternion_eb)
    J = _rph_jacobian(q_nb)
    Jinv = jnp.linalg.inv(J)
    rph_var = jnp.diag(jnp.asarray(P0.rph_sd, dtype) ** 2)
    P_psi = Jinv @ rph_var @ Jinv.T
    P = jnp.zeros((n, n), dtype)
    P = P.at[layout.POS, layout.POS].set(
        C_en @ jnp.diag(jnp.asarray(P0.position_sd, dtype) ** 2) @ C_en.T
    )
    P = P.at[layout.VEL, layout.VEL].set(
        C_en @ jnp.diag(jnp.asarray(P0.velocity_sd, dtype) ** 2) @ C_en.T
    )
    P = P.at[layout.ATT, layout.ATT].set(C_en @ P_psi @ C_en.T)
    sq = lambda x: jnp.broadcast_to(jnp.asarray(x, dtype), (3,)) ** 2  # noqa: E731
    P = P.at[layout.BG, layout.BG].set(jnp.diag(sq(imu.gyro_bias_sd)))
    P = P.at[layout.BA, layout.BA].set(jnp.diag(sq(imu.accel_bias_sd)))
    for sl, sd, k in (
        (layout.SG, imu.gyro_scale_sd, layout.n_gyro_scale),
        (layout.SA, imu.accel_scale_sd, layout.n_accel_scale),
    ):
        if k:
            P = P.at[sl, sl].set(jnp.diag(jnp.asarray(sd, dtype).reshape(k) ** 2))
    if layout.n_extra:
        P = P.at[layout.EXTRA, layout.EXTRA].set(jnp.diag(extra_sd.astype(dtype) ** 2))
    return 0.5 * (P + P.T)


def _extra_params(measurements, dtype):
    sd, q = [], []
    for m in measurements:
        for _name, size, initial_sd, *rest in m.states:
            sd.append(jnp.broadcast_to(jnp.asarray(initial_sd, dtype), (size,)))
            noise = rest[0] if rest else 0.0
            q.append(jnp.broadcast_to(jnp.asarray(noise, dtype), (size,)) ** 2)
    if not sd:
        return jnp.zeros(0, dtype), jnp.zeros(0, dtype)
    return jnp.concatenate(sd), jnp.concatenate(q)


# ------------------------------------------------------------------------------ updates
def _aided_state(x: Nominal, dx, layout: Layout, omega, force) -> AidedState:
    """The state x ⊕ δx with the rate and force consistent with its sensor estimates."""
    y = retract(x, dx, layout)
    dtype = omega.dtype
    dSg = y.gyro_scale - x.gyro_scale
    dSa = y.accel_scale - x.accel_scale
    w = omega - (dx[layout.BG] + dSg @ omega)
    f = force - (dx[layout.BA] + dSa @ force)
    return AidedState(
        y.nav.ecef,
        y.nav.velocity_ecef,
        y.nav.quaternion_eb,
        w.astype(dtype),
        f.astype(dtype),
        y.gyro_bias,
        y.accel_bias,
        y.gyro_scale,
        y.accel_scale,
        y.extra,
        layout,
        x.nav.earth,
    )


def _residual(kind: Measurement, sample, at, dx, dmax: int):
    """One sample's residual r (measured − predicted), H = −∂r/∂δx and 1σ, each padded to
    ``dmax`` rows (r 0, H 0, σ 1: rows that change no number of the update)."""

    def residual(d):
        r, sd = kind.innovation(at(d), sample)
        return r, (r, sd)

    # The residual and its Jacobian in one forward pass (the residual is the primal).
    J, (r0, sd) = jax.jacfwd(residual, has_aux=True)(dx)
    pad = dmax - kind.dim
    sd = jnp.asarray(sd, dx.dtype)
    return (
        jnp.pad(r0, (0, pad)),
        jnp.pad(-J, ((0, pad), (0, 0))),
        jnp.pad(sd, (0, pad), constant_values=1.0),
    )


def _update(r0, Hm, sd, dim, dx, P, gate, joseph: bool):
    """The Kalman update of (δx, P) by one sample's residual r0, H and 1σ (``dim`` of their
    rows real, the rest padding); returns its outputs as well."""
    R = jnp.diag(sd * sd)
    PHt = P @ Hm.T
    S = Hm @ PHt + R
    S = 0.5 * (S + S.T)
    L = jnp.linalg.cholesky(S)
    white = jax.scipy.linalg.solve_triangular(L, r0, lower=True)
    nis = jnp.sum(white * white)
    accept = jnp.ones((), bool) if gate is None else nis <= gate
    K = jax.scipy.linalg.cho_solve((L, True), PHt.T).T
    K = jnp.where(accept, K, jnp.zeros_like(K))
    dx = dx + K @ r0
    # (I − K H) applied as rank-m corrections, O(n² m) instead of the O(n³) of a formed
    # I − K H: U P = P − K (H P), then the Joseph form (U P) Uᵀ + K R Kᵀ, or P − K H P.
    UP = P - K @ PHt.T
    if joseph:
        P = UP - (UP @ Hm.T) @ K.T + (K * (sd * sd)) @ K.T
    else:
        P = UP
    P = 0.5 * (P + P.T)
    ll = -0.5 * (nis + 2.0 * jnp.sum(jnp.log(jnp.diagonal(L))) + dim * _LOG_2PI)
    ll = jnp.where(accept, ll, jnp.zeros_like(ll))
    return dx, P, ll, white, accept


def _scan(body, carry, xs, length: int):
    """``lax.scan(body, carry, xs)``, or one direct call when there is one step.

    A one-step scan is the same arithmetic, but every scan is one more level whose carries
    reverse mode's linearisation iterates to a fixed point (re-tracing the levels inside)."""
    if length == 1:
        carry, ys = body(carry, jax.tree_util.tree_map(lambda a: a[0], xs))
        return carry, jax.tree_util.tree_map(lambda a: a[None], ys)
    return jax.lax.scan(body, carry, xs)


def _propagate(F, Qc, state, gap):
    """(δx, P, acc) over ``gap`` with the error dynamics (F, Q_c); acc = (Φ, Q) accumulated
    over the sub-interval for the smoother, or None.

    A gap of zero (a sample at the end of its sub-interval, or two at one time) is skipped:
    Φ = I and Q_d = 0 exactly there, so the skip changes no number."""

    def go(state):
        dx, P, acc = state
        Phi, half = discretise(F, Qc, gap)
        P = propagate_covariance(Phi, half, P)
        if acc is not None:
            Pa, Qa = acc
            acc = (Phi @ Pa, propagate_covariance(Phi, half, Qa))
        return Phi @ dx, 0.5 * (P + P.T), acc

    return jax.lax.cond(gap > 0, go, lambda state: state, state)


def _run_slots(kinds, samples, slots, at_of, F, Qc, Dt, carry, layout, gate, joseph, dmax):
    """One sub-interval of length ``Dt``: propagate (δx, P, ll, acc) to each slot's own
    time, apply it, and propagate the rest of the way (acc: :func:`_propagate`).

    The slots (every kind's, in time order) are a ``lax.scan``; each is a ``lax.cond`` on
    whether it holds a sample and a ``lax.switch`` over the kinds for the residual (under
    ``vmap`` the layout is not batched, so both stay branches)."""

    dims = jnp.asarray([m.dim for m in kinds], Dt.dtype)

    def slot(carry, xs):
        kd, i, nd, fr, tk = xs

        def do(carry):
            dx, P, ll, acc, tc = carry
            dx, P, acc = _propagate(F, Qc, (dx, P, acc), tk - tc)
            at = at_of(nd, fr)

            def branch(kind, data):
                def residual(dx):
                    sample = jax.tree_util.tree_map(lambda a: a[i], data)
                    return _residual(kind, sample, at, dx, dmax)

                return residual

            # Only the residual and its Jacobian are the kind's own: one update for all.
            branches = [branch(kind, data) for kind, data in zip(kinds, samples, strict=True)]
            which = jnp.maximum(kd, 0)
            r0, Hm, sd = jax.lax.switch(which, branches, dx)
            dim = kinds[0].dim if len(kinds) == 1 else dims[which]
            dx, P, l1, white, accept = _update(r0, Hm, sd, dim, dx, P, gate, joseph)
            return (dx, P, ll + l1, acc, tk), (white, accept)

        def skip(carry):
            return carry, (jnp.zeros(dmax, carry[1].dtype), jnp.zeros((), bool))

        return jax.lax.cond(kd >= 0, do, skip, carry)

    dx, P, ll, acc = carry
    zero = jnp.zeros((), P.dtype)
    (dx, P, ll, acc, tc), outs = _scan(slot, (dx, P, ll, acc, zero), slots, slots[0].shape[0])
    dx, P, acc = _propagate(F, Qc, (dx, P, acc), Dt - tc)
    return (dx, P, ll, acc), outs


# ------------------------------------------------------------------------------ the run
def _bias(b, name: str):
    """An initial bias estimate (3,), zero when not given."""
    if b is None:
        return np.zeros(3)
    a = as_float_array(b, name)
    if a.shape not in ((), (3,)):
        raise ValueError(f"{name} must be a scalar or (3,) array, got shape {a.shape}")
    check_finite(a, name)
    return jnp.broadcast_to(a, (3,))


def _compensate(x: Nominal, dtheta, dv, dt):
    eye = jnp.eye(3, dtype=dtheta.dtype)
    off = 1.0 - eye
    errors = SensorErrors(
        x.gyro_bias,
        x.accel_bias,
        jnp.diagonal(x.gyro_scale),
        jnp.diagonal(x.accel_scale),
        x.gyro_scale * off,
        x.accel_scale * off,
    )
    return errors.compensate(dtheta, dv, dt)


def _nlerp(q0, q1, f):
    q1 = jnp.where(jnp.sum(q0 * q1) < 0, -q1, q1)
    q = (1.0 - f) * q0 + f * q1
    return q / jnp.linalg.norm(q)


def _interpolate(traj_e, traj_v, traj_q, a, f, H):
    """Nominal ECEF state at node a + f (f in [0, 1]): Hermite position, linear velocity."""
    r0, r1 = traj_e[a], traj_e[a + 1]
    v0, v1 = traj_v[a], traj_v[a + 1]
    h00 = 2 * f**3 - 3 * f**2 + 1
    h10 = f**3 - 2 * f**2 + f
    h01 = -2 * f**3 + 3 * f**2
    h11 = f**3 - f**2
    r = h00 * r0 + h10 * H * v0 + h01 * r1 + h11 * H * v1
    v = (1.0 - f) * v0 + f * v1
    return r, v, _nlerp(traj_q[a], traj_q[a + 1], f)


@jit_over_algorithm
def _core(
    algorithm, dtheta, dv, x0, P0, imu, kinds, slot_arrays, start_arrays, gate, bias0, *, static
):
    """The filter (and smoother), compiled over the algorithm's array leaves, ``static``
    (a hashable tuple of the run's options) in the key."""
    (
        earth,
        dt,
        k,
        history,
        s,
        c,
        E,
        layout,
        method,
        gravity_every,
        joseph,
        smooth,
        t0,
        step,
        adjoint,
    ) = static
    dtype = dtheta.dtype
    H = k * dt
    Qn = s // c
    samples = [m.samples() for m in kinds]
    dmax = max((m.dim for m in kinds), default=0)
    extra_sd, extra_q = _extra_params(kinds, dtype)
    w_ie = jnp.zeros(3, dtype).at[2].set(earth.rate)

    def rates(dth_rows, dv_rows):
        """Per-step mean body rate and force (s, 3) from a block's compensated rows."""
        wb = dth_rows[history:].reshape(s, k, 3).sum(1) / H
        fb = dv_rows[history:].reshape(s, k, 3).sum(1) / H
        return wb, fb

    x_start = Nominal(
        NavState(
            x0.ecef.astype(dtype),
            x0.velocity_ecef.astype(dtype),
            x0.quaternion_eb.astype(dtype),
            earth,
        ),
        jnp.asarray(bias0[0], dtype),
        jnp.asarray(bias0[1], dtype),
        jnp.zeros((3, 3), dtype),
        jnp.zeros((3, 3), dtype),
        jnp.zeros(layout.n_extra, dtype),
    )
    P = _initial_P(layout, P0, imu, x_start.nav, extra_sd)
    n = layout.n
    zero_dx = jnp.zeros(n, dtype)

    def reset(x_end: Nominal, dx, P):
        x_new = retract(x_end, dx, layout)
        # P ← G P Gᵀ, G the identity but for its attitude block I + ½[δθ×]: only the
        # attitude rows and columns change.
        A = layout.ATT
        G = jnp.eye(3, dtype=dtype) + 0.5 * skew(dx[A])
        P = P.at[A, :].set(G @ P[A, :])
        P = P.at[:, A].set(P[:, A] @ G.T)
        return x_new, 0.5 * (P + P.T)

    # Samples at t0: applied to x0 before the first epoch (no propagation: F = 0, Δt = 0).
    dth0, dv0 = _compensate(x_start, dtheta[: history + k], dv[: history + k], dt)
    w0, f0 = dth0[history:].sum(0) / H, dv0[history:].sum(0) / H

    def at_start(_node, _frac):
        return lambda d: _aided_state(x_start, d, layout, w0, f0)

    eye = jnp.eye(n, dtype=dtype)
    zeros = jnp.zeros((n, n), dtype)
    zero = jnp.zeros((), dtype)
    if kinds and start_arrays[0].shape[0]:
        (dx, P, ll, _), start_out = _run_slots(
            kinds,
            samples,
            start_arrays,
            at_start,
            zeros,
            zeros,
            zero,
            (zero_dx, P, zero, None),
            layout,
            gate,
            joseph,
            dmax,
        )
    else:
        dx, ll = zero_dx, zero
        start_out = (jnp.zeros((0, dmax), dtype), jnp.zeros((0,), bool))
    x_first, P_first = reset(x_start, dx, P)

    # The epoch's filter part, from its navigated block (nominal re, ve, qe at the nodes,
    # per-step rates wb, fb): propagation and updates, then the reset. Checkpointed: reverse
    # mode stores its inputs per epoch and recomputes it, instead of stacking the hundreds of
    # small intermediates of its quaternion, geodetic and matrix algebra over the epochs
    # (faster to run and to compile; the same values).
    @jax.checkpoint
    def update(x, P, ll, re, ve, qe, wb, fb, slots_j):
        x_end = Nominal(
            NavState(re[-1], ve[-1], qe[-1], earth),
            x.gyro_bias,
            x.accel_bias,
            x.gyro_scale,
            x.accel_scale,
            x.extra,
        )

        def sub(carry, xs):
            q, slots_q = xs
            dx_start, P_start, ll_start = carry
            # Φ, Q of this sub-interval, accumulated for the smoother.
            carry = (dx_start, P_start, ll_start, (eye, zeros) if smooth else None)
            a0 = q * c
            a1 = a0 + c
            r_mid = 0.5 * (re[a0] + re[a1])
            v_mid = 0.5 * (ve[a0] + ve[a1])
            Dt = c * H
            f_e = (ve[a1] - ve[a0]) / Dt - gravity_ecef(earth, r_mid) + 2.0 * jnp.cross(w_ie, v_mid)
            C = quat_to_matrix(_nlerp(qe[a0], qe[a1], 0.5))
            w_mean = jax.lax.dynamic_slice_in_dim(wb, a0, c, 0).mean(0)
            f_b = C.T @ f_e
            F, Qc = error_dynamics(layout, imu, earth, r_mid, v_mid, C, w_mean, f_b, extra_q)

            def at(node, frac):
                r, v, qq = _interpolate(re, ve, qe, node, frac, H)
                xm = Nominal(
                    NavState(r, v, qq, earth),
                    x.gyro_bias,
                    x.accel_bias,
                    x.gyro_scale,
                    x.accel_scale,
                    x.extra,
                )
                return lambda d: _aided_state(xm, d, layout, wb[node], fb[node])

            if not kinds:
                dx, P, ll, acc = carry
                dx, P, acc = _propagate(F, Qc, (dx, P, acc), jnp.asarray(Dt, dtype))
                carry = (dx, P, ll, acc)
                outs = (jnp.zeros((0, dmax), dtype), jnp.zeros((0,), bool))
            else:
                carry, outs = _run_slots(
                    kinds,
                    samples,
                    slots_q,
                    at,
                    F,
                    Qc,
                    jnp.asarray(Dt, dtype),
                    carry,
                    layout,
                    gate,
                    joseph,
                    dmax,
                )
            dx, P, ll, acc = carry
            track = None
            if smooth:
                # For the smoother: this sub-interval's transition, the prediction over it
                # without its updates, and the estimate at its end.
                Pa, Qa = acc
                P_pred = Pa @ P_start @ Pa.T + Qa
                track = (a1, Pa @ dx_start, dx, P, Pa, 0.5 * (P_pred + P_pred.T))
            return (dx, P, ll), (outs, track)

        (dx, P_end, ll), (outs, track) = _scan(sub, (zero_dx, P, ll), (jnp.arange(Qn), slots_j), Qn)
        x_new, P_new = reset(x_end, dx, P_end)
        saved = None
        if smooth:
            node, dx_pred, dx_end, P_sub, Phi_sub, P_pred_sub = track

            def at_node(i, d):
                xm = Nominal(
                    NavState(re[i], ve[i], qe[i], earth),
                    x.gyro_bias,
                    x.accel_bias,
                    x.gyro_scale,
                    x.accel_scale,
                    x.extra,
                )
                return retract(xm, d, layout)

            x_plus = jax.vmap(at_node)(node, dx_end)
            x_minus = jax.vmap(at_node)(node, dx_pred)
            # The epoch's last point is the reset state itself (the same estimate; its
            # covariance in the reset's error coordinates).
            x_plus = jax.tree_util.tree_map(lambda a, b: a.at[-1].set(b), x_plus, x_new)
            P_sub = P_sub.at[-1].set(P_new)
            saved = (x_plus, P_sub, Phi_sub, P_pred_sub, x_minus)
        return (x_new, P_new, ll), (x_new, P_new, saved, outs)

    def epoch(carry, xs):
        x, P, ll = carry
        j, slots_j = xs
        rows = history + s * k
        dth = jax.lax.dynamic_slice_in_dim(dtheta, j * s * k, rows, 0)
        dvb = jax.lax.dynamic_slice_in_dim(dv, j * s * k, rows, 0)
        dth, dvb = _compensate(x, dth, dvb, dt)
        traj = navigate(
            algorithm,
            dth,
            dvb,
            dt,
            x.nav,
            earth=earth,
            gravity_every=gravity_every,
            method=method,
            **({} if adjoint is None else {"adjoint": adjoint}),
        )
        re, ve, qe = traj.ecef, traj.velocity_ecef, traj.quaternion_eb
        wb, fb = rates(dth, dvb)
        return update(x, P, ll, re, ve, qe, wb, fb, slots_j)

    (_, _, ll), (x_f, P_f, saved, outs) = jax.lax.scan(
        epoch, (x_first, P_first, ll), (jnp.arange(E), slot_arrays)
    )
    stack = lambda first, rest: jax.tree_util.tree_map(  # noqa: E731
        lambda a, b: jnp.concatenate([a[None], b]), first, rest
    )
    xs = stack(x_first, x_f)
    Ps = stack(P_first, P_f)
    times = jnp.arange(E + 1, dtype=dtype) * step  # since t0 (absolute times: run())
    filtered = outputs(times, xs, Ps, layout, earth)
    smoothed = None
    if smooth:
        # Backwards over every propagation sub-interval (E·Q points after t0), reported at
        # the epochs (every Q-th point).
        flat = jax.tree_util.tree_map(lambda a: a.reshape(E * Qn, *a.shape[2:]), saved)
        x_plus, P_plus, Phi, P_pred, x_minus = flat
        xs_all = stack(x_first, x_plus)
        Ps_all = stack(P_first, P_plus)
        xs_s, Ps_s = smooth_epochs(xs_all, Ps_all, Phi, P_pred, x_minus, layout)
        pick = lambda a: a[::Qn]  # noqa: E731
        smoothed = outputs(times, jax.tree_util.tree_map(pick, xs_s), Ps_s[::Qn], layout, earth)
    return filtered, smoothed, ll, start_out, outs


def run(
    algorithm,
    dtheta,
    dv,
    dt,
    x0: NavState,
    P0: InitialCovariance,
    imu: ImuModel,
    measurements=(),
    *,
    earth: Earth | None = None,
    t0: float = 0.0,
    step: float = 1.0,
    smooth: bool = False,
    propagate_every: float | None = None,
    gate: float | None = None,
    joseph: bool = True,
    gravity_every: int | None = None,
    method=None,
    adjoint=None,
    mounting_rph=None,
    gyro_bias=None,
    accel_bias=None,
) -> AidedResult:
    """Aided navigation: an error-state Kalman filter (feedback) with an optional RTS smoother.

    Args:
        algorithm, dtheta, dv, dt, x0, earth: exactly :func:`dqnav.nav.navigate`'s — the
            first ``algorithm.history`` rows of ``dtheta, dv`` (n, 3) are past data, ``x0``
            (batch shape ()) is the state at ``t0``, the start of row ``history``.
        P0: the initial uncertainty (:func:`initial_covariance`).
        imu: the sensors' error model (:class:`ImuModel`).
        measurements: a sequence of measurement kinds (:class:`Position`,
            :class:`NedVelocity`, ... any :class:`Measurement`), times on the IMU's clock.
        t0: the time of ``x0`` (s, the measurements' clock).
        step: the filter epoch, s (a multiple of k·dt): the results are reported at
            t0 + j·step, and the nominal state is reset and the biases fed back there.
        smooth: also run the Rauch–Tung–Striebel smoother (``result.smoothed``).
        propagate_every: the covariance-propagation interval, s (a divisor of ``step``;
            default the largest one ≤ 0.1 s).
        gate: reject a sample whose normalised innovation squared νᵀS⁻¹ν exceeds this
            (χ² threshold for the kind's dimension, e.g. 16.27 for 3 at 0.1 %); None: none.
        joseph: Joseph-form covariance update (default); False: the plain (I − KH)P.
        gravity_every, method, adjoint: passed to :func:`dqnav.nav.navigate` for each
            epoch's block. ``method=None`` (default): ``"associative"`` (the block's chain
            as a parallel prefix) for epochs of at least 40 sub-intervals (k·dt each) where
            ``adjoint`` allows it, else ``"scan"``: on one run 1.7–2.5 × faster at 60–200
            sub-intervals per epoch, the same in a vmapped batch; below, its derivatives
            compile much longer for a small gain (docs/aided.md, "Performance").
        gyro_bias, accel_bias: initial bias estimates (3,), rad/s and m/s² (default zero; their
            1σ is the model's ``bias_sd``).
        mounting_rph: (3,) roll, pitch, yaw (degrees, z-y-x as ``rph``) of the IMU axes in
            the vehicle's body axes, or None: the increments are rotated into the body axes
            (dθ_b = C_bi dθ_i, dv_b = C_bi dv_i) before anything else, so "body" in the
            results (attitude, biases, scale factors, lever arms, NHC, odometer) is then the
            vehicle's body, not the IMU's axes.

    Returns:
        :class:`AidedResult` at the epochs t0 + j·step, j = 0 … ⌊N/s⌋ (steps past the last
        epoch are not used).

    Monte Carlo: ``jax.vmap`` over runs (increments, x0, measurement values); the
    measurement *times* are structure and must be concrete (close over them).
    """
    if not isinstance(x0, NavState):
        raise TypeError(f"x0 must be a dqnav.nav.NavState, got {type(x0).__name__}")
    if x0.shape != ():
        raise ValueError(
            f"aided.run takes one trajectory (x0 batch shape ()), got {x0.shape}: "
            "use jax.vmap for many"
        )
    if not isinstance(P0, InitialCovariance):
        raise TypeError("P0 must come from dqnav.aided.initial_covariance(...)")
    if not isinstance(imu, ImuModel):
        raise TypeError(f"imu must be a dqnav.aided.ImuModel, got {type(imu).__name__}")
    earth = x0.earth if earth is None else earth
    measurements = tuple(measurements)
    for m in measurements:
        if not isinstance(m, Measurement):
            raise TypeError(
                f"measurements must be dqnav.aided measurements, got {type(m).__name__}"
            )
    dt = check_positive_scalar(dt, "dt")
    step = check_positive_scalar(step, "step")
    t0 = float(t0)
    k, history = int(algorithm.k), int(algorithm.history)
    dtheta = jnp.asarray(dtheta)
    dv = jnp.asarray(dv, dtheta.dtype)
    if dtheta.ndim != 2 or dtheta.shape[-1] != 3 or dtheta.shape != dv.shape:
        raise ValueError(
            f"dtheta and dv must both have shape (n, 3) (vmap for many runs), got "
            f"{tuple(dtheta.shape)} and {tuple(dv.shape)}"
        )
    if mounting_rph is not None:
        rph_m = np.asarray(mounting_rph, np.float64)
        if rph_m.shape != (3,) or not np.all(np.isfinite(rph_m)):
            raise ValueError(f"mounting_rph must be 3 finite angles, degrees; got {mounting_rph!r}")
        C_bi = quat_to_matrix(rph_to_quaternion(jnp.asarray(rph_m, dtheta.dtype)))
        dtheta, dv = dtheta @ C_bi.T, dv @ C_bi.T
    n_rows = dtheta.shape[0]
    if n_rows < history + k or (n_rows - history) % k:
        raise ValueError(
            f"dtheta has n = {n_rows} rows; the algorithm needs history + N*k rows with "
            f"history = {history}, k = {k}"
        )
    N = (n_rows - history) // k
    H = k * dt
    s = _steps(step, H, "step")
    c = (
        _default_propagation(s, H)
        if propagate_every is None
        else _steps(propagate_every, H, "propagate_every")
    )
    if s % c:
        raise ValueError(f"propagate_every ({c * H} s) must divide step ({step} s)")
    E = N // s
    if E < 1:
        raise ValueError(f"the log has {N} steps, fewer than one filter epoch ({s} steps)")
    if gate is not None:
        gate = float(gate)
        if not gate > 0:
            raise ValueError(f"gate must be a positive χ² threshold, got {gate}")
    layout = _layout(imu, measurements)
    if method is None:
        ok = adjoint is None or check_adjoint(adjoint).accepts(Associative())
        method = "associative" if ok and s * k >= ASSOCIATIVE_FROM else "scan"

    times = [measurement_times(m) for m in measurements]
    plan = schedule(times, t0, H, s, c, E)
    fdtype = np.dtype(dtheta.dtype)
    slot_arrays = (
        plan.kind,
        plan.index,
        plan.node,
        plan.frac.astype(fdtype),
        plan.tau.astype(fdtype),
    )
    K0 = plan.start_kind.size
    start_arrays = (
        plan.start_kind,
        plan.start_index,
        np.zeros(K0, np.int64),
        np.zeros(K0, fdtype),
        np.zeros(K0, fdtype),
    )
    static = (
        earth,
        dt,
        k,
        history,
        s,
        c,
        E,
        layout,
        method,
        gravity_every,
        bool(joseph),
        bool(smooth),
        t0,
        step,
        adjoint,
    )
    gate_arg = None if gate is None else gate
    filtered, smoothed, ll, start_out, outs = _core(
        algorithm,
        dtheta,
        dv,
        x0,
        P0,
        imu,
        measurements,
        slot_arrays,
        start_arrays,
        gate_arg,
        (_bias(gyro_bias, "gyro_bias"), _bias(accel_bias, "accel_bias")),
        static=static,
    )
    # Absolute epoch times in the widest float (t0 may be ~6e5 s of GPS week: float32 of the
    # increments would resolve it to 0.06 s).
    absolute = jnp.asarray(t0 + np.arange(E + 1) * step)
    filtered["time"] = absolute
    if smoothed is not None:
        smoothed["time"] = absolute
    names = _names(measurements)
    innovations, rejected = {}, {}
    if measurements:
        dmax = max(m.dim for m in measurements)
        white = jnp.concatenate([start_out[0].reshape(-1, dmax), outs[0].reshape(-1, dmax)])
        accept = jnp.concatenate([start_out[1].reshape(-1), outs[1].reshape(-1)])
    for i, (name, m) in enumerate(zip(names, measurements, strict=True)):
        used, where = plan.used[i], plan.where[i][plan.used[i]]
        innovations[name] = (times[i][used], white[where][:, : m.dim])
        rejected[name] = (times[i][used], ~accept[where])
    return AidedResult.build(filtered, smoothed, ll, innovations, rejected, t0)
