"""navigate: the strapdown mechanisation on the rotating Earth, in an inertial frame.

The derivation is in docs/theory.md ("Navigation on the rotating Earth"). In short, with
i the inertial frame that coincides with ECEF at the initial time:

1. High rate, parallel in time: the paper's θ = Λ + sM from the body increments alone,
   2θ̇ = θ ∘ (ω + s a) (1.5), by any dqnav algorithm (2.2)–(2.3) and the chain (2.8)–(2.9),
   started at Λ₀ = q_eb(0), W₀ = 0: Λ is q_ib, W_I the thrust velocity ∫ f_i dt.
2. Still parallel: per step, ∫ W dt by a fourth-order quadrature of the W_I samples; per
   low-rate interval of ``gravity_every`` steps, D(τ) = ∫ (W − W(T_n)) and ΔW(τ).
3. Low rate, sequential: r̈ = f_i + g_grav(r, t) written as r(T_n + τ) = r_n + V_n τ + D(τ)
   + E(τ), Ë = g_grav(r), integrated by a fourth-order Runge–Kutta–Nyström step per interval;
   E and Ė between the nodes by cubic Hermite interpolation. r and V are carried relative
   to the start point's inertial motion ρ(t) = R_z(ω t) r0, dr = r − ρ and dV = V − ρ̇ (the
   same recurrence plus ρ's exact drift off its tangent line), in TwoSum-compensated sums:
   no rounding at |r| ≈ 6.4e6 m accumulates from node to node (float32 included).
4. Parallel again: back to ECEF at each step time, r_e = r0 + R_z(−ω t) dr,
   v_e = R_z(−ω t) (dV − ω ẑ × dr), q_eb = q_z(−ω t) ∘ Λ.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._dual_quaternion import DualQuaternion
from .._integrate import integrate
from .._quaternion import qmul
from ._earth import Earth
from ._frames import axis_quaternion
from ._state import NavState
from ._trajectory import NavTrajectory
from ._validate import broadcast_batch, check_finite, check_positive_scalar, check_vectors

__all__ = ["navigate"]


# ----------------------------------------------------------------------------- quadrature
def _lagrange_weights(nodes, a: float, b: float) -> np.ndarray:
    """Weights w with Σ w_i f(nodes_i) = ∫_a^b p(x) dx for the interpolating polynomial p."""
    nodes = np.asarray(nodes, dtype=np.float64)
    p = np.arange(len(nodes))
    V = nodes[None, :] ** p[:, None]
    moments = (b ** (p + 1) - a ** (p + 1)) / (p + 1)
    return np.linalg.solve(V, moments)


def _cubic_means(W, a: float, b: float, first: bool = True, last: bool = True):
    """(1/H) ∫ (W − W(t_l)) dt over [t_l + aH, t_l + bH] for every step l of a window of W.

    Returns (..., S, 3). The mean is formed from the differences W_i − W_l of the stencil's
    samples to the step's first one (the weights sum to 1), so that its rounding scales with
    the change of W over the stencil, not with |W| (which grows as g t at rest).

    From the samples W (..., P, 3) at the step boundaries, by the cubic through the
    samples l − 1 … l + 2 (one-sided at the run's two ends; the polynomial through all
    samples when the run has N < 3 steps): fourth order in H. ``first``/``last``: the
    window starts at the run's first sample / ends at its last one. A window that does not
    start the run begins two samples before its first step (the one-sided end stencil
    reaches two back); one that does not end it goes one sample past its last step's end
    (and, starting the run, holds at least four samples). One-shot: ``first = last = True``,
    S = N = P − 1; windows of a run split anywhere give the same rows.
    """
    P = W.shape[-2]
    scale = 1.0 / (b - a)

    def row(nodes, l):
        """The mean over the step starting at window index l, by the cubic through nodes."""
        w = _lagrange_weights(np.asarray(nodes) - l, a, b)
        terms = [
            float(wi * scale) * (W[..., i, :] - W[..., l, :])
            for i, wi in zip(nodes, w, strict=True)
            if wi and i != l
        ]
        return sum(terms) if terms else jnp.zeros_like(W[..., l, :])

    if first and last and P < 4:
        return jnp.stack([row(range(P), l) for l in range(P - 1)], axis=-2)
    lo = 0 if first else 2  # window index where the first step starts
    hi = P - 1 if last else P - 2  # window index where the last step ends
    parts = []
    s_lo, s_hi = lo, hi  # steps with the centred stencil start at s_lo … s_hi − 1
    if first:
        parts.append(row([0, 1, 2, 3], 0)[..., None, :])
        s_lo = 1
    if last:
        s_hi = hi - 1
    if s_hi > s_lo:
        w = _lagrange_weights([-1, 0, 1, 2], a, b) * scale
        W_l = W[..., s_lo:s_hi, :]
        parts.append(
            float(w[0]) * (W[..., s_lo - 1 : s_hi - 1, :] - W_l)
            + float(w[2]) * (W[..., s_lo + 1 : s_hi + 1, :] - W_l)
            + float(w[3]) * (W[..., s_lo + 2 : s_hi + 2, :] - W_l)
        )
    if last:
        parts.append(row(range(hi - 3, hi + 1), hi - 1)[..., None, :])
    return jnp.concatenate(parts, axis=-2)


def _by_interval(x, L: int, m: int):
    """(..., N, 3) → (..., L, m, 3), zero-padded at the end."""
    N = x.shape[-2]
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 2) + [(0, L * m - N), (0, 0)])
    return x.reshape(*x.shape[:-2], L, m, 3)


def _hermite(s):
    """Cubic Hermite basis h10, h01, h11 at s (NumPy)."""
    return s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2


# ------------------------------------------------------------------------------- frames
def _rot_z(v, angle):
    """R_z(angle) v for vectors (..., 3), angle broadcasting against v[..., 0]."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    xr, yr = c * x - s * y, s * x + c * y
    return jnp.stack([xr, yr, jnp.broadcast_to(z, xr.shape)], axis=-1)


def _gravitation_inertial(earth: Earth, r0, dr, t):
    """Gravitation in the inertial frame at ρ(t) + dr (dr (..., 3), t since the start).

    ρ(t) = R_z(ω t) r0 is the start point carried by the Earth's rotation, so the ECEF
    position is r0 + R_z(−ω t) dr: formed once per evaluation, its rounding (half an ulp of
    |r0|) enters the gravitation's value at its relative precision and is not carried on.
    """
    wt = earth.rate * t
    return _rot_z(earth.gravitation_at(r0 + _rot_z(dr, -wt)), wt)


def _rotation_defects(rate: float, tau):
    """(cos ωτ − 1, sin ωτ − ωτ, sin ωτ) for static τ (NumPy float64, no cancellation)."""
    x = rate * np.asarray(tau, np.float64)
    small = x * x * x / 6.0 * (x * x / 20.0 - 1.0)  # sin x − x to O(x⁷), for |x| < 1e-2
    return -2.0 * np.sin(0.5 * x) ** 2, np.where(np.abs(x) < 1e-2, small, np.sin(x) - x), np.sin(x)


def _reference_drift(earth: Earth, r0, T, tau):
    """The start point's motion ρ(t) = R_z(ω t) r0 against its tangent line from T.

    Returns ρ(T) + ρ̇(T) τ − ρ(T + τ) and ρ̇(T) − ρ̇(T + τ) at static offsets ``tau`` (a
    float or a NumPy array (m,)), shapes broadcasting T (...) against r0 (..., 3): the
    terms that turn the recurrence for the inertial r, V into one for dr = r − ρ, dV =
    V − ρ̇ (exact: each is O(ω² τ² |r0|), computed from the small defects of R_z(ωτ)).
    """
    a, b, s = (np.asarray(x)[..., None] for x in _rotation_defects(earth.rate, tau))
    dtype = r0.dtype
    a, b, s = (jnp.asarray(x, dtype) for x in (a, b, s))
    z = jnp.zeros_like(r0[..., 0])
    p0 = jnp.stack([r0[..., 0], r0[..., 1], z], -1)  # the equatorial part of r0
    jp0 = jnp.stack([-r0[..., 1], r0[..., 0], z], -1)  # ẑ × r0
    if np.ndim(tau):  # T (L,), tau (m,): (..., L, m, 3)
        p0, jp0 = p0[..., None, None, :], jp0[..., None, None, :]
    angle = earth.rate * (T[..., None] if np.ndim(tau) else T)
    dpos = -_rot_z(a * p0 + b * jp0, angle)
    dvel = -earth.rate * _rot_z(a * jp0 - s * p0, angle)
    return dpos, dvel


def _two_sum(a, b):
    """a + b as s + err exactly (Knuth's TwoSum, in the working dtype)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


# --------------------------------------------------------------------------- low rate
def _node_drifts(earth: Earth, r0, T, M):
    """Per node T (L,): the drift terms at τ = M/2 (position) and τ = M (both), (..., L, 3)."""
    c_r, c_v = _reference_drift(earth, r0, T, np.array([0.5 * M, M]))
    return c_r[..., 0, :], c_r[..., 1, :], c_v[..., 1, :]


def _rkn_step(earth: Earth, r0, carry, T, M, D_mid, D_end, dW_end, drifts):
    """One Runge–Kutta–Nyström step of length M for Ë = g(r_n + V_n τ + D(τ) + E).

    In the start-relative form: ``carry`` = (dr, er, dV, eV, G0), dr = r − ρ(T) and dV =
    V − ρ̇(T) with their compensated-summation residuals er, eV (see
    :func:`_reference_drift`), G0 the inertial gravitation at the node; ``drifts`` the
    node's :func:`_node_drifts`.
    """
    dr, er, dV, eV, G0 = carry
    h = 0.5 * M
    c_h, c_M, cv_M = drifts
    base = lambda tau, c: dr + (dV * tau + c)  # noqa: E731
    g = lambda tau, pos: _gravitation_inertial(earth, r0, pos, T + tau)  # noqa: E731
    G2 = g(h, base(h, c_h) + D_mid)
    G3 = g(h, base(h, c_h) + (D_mid + 0.25 * M * M * G0))
    G4 = g(M, base(M, c_M) + (D_end + 0.5 * M * M * G2))
    E_M = M * M / 6.0 * (G0 + G2 + G3)
    F_M = M / 6.0 * (G0 + 2.0 * G2 + 2.0 * G3 + G4)
    dr1, er1 = _two_sum(dr, (dV * M + c_M) + (D_end + E_M) + (er + eV * M))
    dV1, eV1 = _two_sum(dV, (dW_end + F_M) + (cv_M + eV))
    G1 = _gravitation_inertial(earth, r0, dr1, T + M)
    return (dr1, er1, dV1, eV1, G1), E_M, F_M


def _default_gravity_every(H: float) -> int:
    return max(1, int(round(0.1 / H)))


# ------------------------------------------------------------------------- arguments
def _check_run(algorithm, x0, earth, dt):
    """(earth, dt, k, history) of a run, each refused with a message naming it."""
    if not isinstance(x0, NavState):
        raise TypeError(
            f"x0 must be a NavState (dqnav.nav.initial_state(...)), got {type(x0).__name__}"
        )
    earth = x0.earth if earth is None else earth
    if not isinstance(earth, Earth):
        raise TypeError(f"earth must be a dqnav.nav.Earth, got {type(earth).__name__}")
    dt = check_positive_scalar(dt, "dt")
    try:
        k, history = int(algorithm.k), int(algorithm.history)
    except AttributeError:
        raise TypeError(
            f"algorithm must be a dqnav algorithm (static k, history, dual_rotation_vector), "
            f"got {type(algorithm).__name__}"
        ) from None
    return earth, dt, k, history


def _check_increments(dtheta, dv, dtype=None):
    """Gyro and accelerometer increments (..., n, 3) of one shape, finite."""
    dtheta = check_vectors(dtheta, 3, "dtheta (gyro increments)", dtype)
    dv = check_vectors(dv, 3, "dv (accelerometer increments)", dtheta.dtype)
    if dtheta.ndim < 2 or dtheta.shape != dv.shape:
        raise ValueError(
            f"dtheta and dv must both have shape (..., n, 3), got {tuple(dtheta.shape)} "
            f"and {tuple(dv.shape)}"
        )
    check_finite(dtheta, "dtheta (gyro increments)")
    check_finite(dv, "dv (accelerometer increments)")
    return dtheta, dv


def _gravity_every(gravity_every, H: float) -> int:
    """Steps per gravitation interval (before the cap at the run's N steps)."""
    if gravity_every is None:
        return _default_gravity_every(H)
    if (
        isinstance(gravity_every, bool)
        or not isinstance(gravity_every, (int, np.integer))
        or gravity_every < 1
    ):
        raise ValueError(f"gravity_every must be a positive int, got {gravity_every!r}")
    return int(gravity_every)


def navigate(
    algorithm,
    dtheta,
    dv,
    dt,
    x0: NavState,
    *,
    earth: Earth | None = None,
    sensor_errors=None,
    gravity_every: int | None = None,
    method: str = "scan",
    adjoint=None,
) -> NavTrajectory:
    """Navigate from ``x0`` with body increments: attitude, velocity and position on the Earth.

    Args:
        algorithm: any dqnav algorithm (``dqnav.bilinear``, ``dqnav.lebedev``, a tuned one,
            a user's F): it turns the body increments into the paper's θ (2.2)–(2.3),
            (2.8)–(2.9) exactly as in :func:`dqnav.integrate`.
        dtheta, dv: gyro and accelerometer increments (..., n, 3) of the body frame (x
            forward, y right, z down): rad and m/s, ∫ω dt and ∫f dt over each sub-interval,
            f the specific force (at rest f = −gravity, pointing up). n = history + N k; the
            first ``history`` rows are past data, ``x0`` is the state at the start of row
            ``history``; state i is at the end of step i (time i k dt after ``x0``).
        dt: the sub-interval length, s (a concrete positive number).
        x0: the initial :class:`NavState` (:func:`initial_state`); its batch shape
            broadcasts with the increments'.
        earth: the Earth model (default: ``x0.earth``).
        sensor_errors: optional :class:`SensorErrors` to compensate the increments for
            (biases, scale factors, misalignments) before navigating; differentiable.
        gravity_every: steps per gravitation update of the low-rate recurrence (default:
            about 0.1 s). The thrust part is integrated at every step regardless.
        method: the chain's method for :func:`dqnav.integrate` (``"scan"``,
            ``"associative"``, ``"chunked"``).
        adjoint: passed to :func:`dqnav.integrate` when given.

    Returns:
        A :class:`NavTrajectory` of N + 1 states (views ``lat``, ``lon``, ``alt``,
        ``velocity_ned``, ``quaternion`` body → NED, ``rph``, ``ecef``).

    A log too long for memory: :func:`navigate_chunks` (the same arithmetic, chunk by chunk).

    Precision: the run works in the increments' dtype. The low-rate recurrence carries the
    inertial position and velocity relative to the start point's own inertial motion
    R_z(ω t) r0 (with compensated sums), so rounding does not accumulate at |r| ≈ 6.4e6 m
    step by step; r0 + R_z(−ω t) dr is formed only for the gravitation and the output. In
    float32 (x64 off) the output ECEF position therefore carries its own rounding, half an
    ulp of |r| (0.25–0.5 m, at most ε|r|/2 ≈ 0.4 m), and lat/lon in degrees resolve about
    0.4 m; on the Bosch 10 s log float32 stays within 0.25 m of float64 (same inputs).
    At rest, the unstable vertical channel (k² = 2g/R) grows a gravitation rounding of
    order ε g as ε g (cosh kt − 1)/k²: about 0.1 m after 10 min but tens of metres after
    an hour in float32 (float64: below a micrometre) — long unaided float32 runs need an
    altitude aid or float64.
    """
    earth, dt, k, history = _check_run(algorithm, x0, earth, dt)
    dtheta, dv = _check_increments(dtheta, dv)
    n = dtheta.shape[-2]
    if n < history + k or (n - history) % k:
        raise ValueError(
            f"dtheta has n = {n} rows; the algorithm needs history + N*k rows with history = "
            f"{history}, k = {k} and N >= 1"
        )
    N = (n - history) // k
    m = min(_gravity_every(gravity_every, k * dt), N)

    batch = broadcast_batch({"increments": dtheta.shape[:-2], "x0": x0.shape})
    leaves, treedef = jax.tree_util.tree_flatten(algorithm)
    static = (earth, dt, k, m, N, method, treedef)
    if adjoint is None and all(isinstance(leaf, (jax.Array, np.ndarray)) for leaf in leaves):
        out = _run_jit(static, leaves, dtheta, dv, x0, sensor_errors, batch)
    else:  # algorithms holding non-array leaves, or an adjoint object: trace directly
        out = _run(static, leaves, dtheta, dv, x0, sensor_errors, batch, adjoint)
    return NavTrajectory(*out, earth)


# ---------------------------------------------------------------------------- stages
# navigate runs the four stages below on the whole log at once; navigate_chunks runs the
# same functions on windows of it (_streaming.py).
def _prepare(dtheta, dv, x0, sensor_errors, dt, batch):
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


def _thrust(algorithm, dtheta, dv, theta0, method="scan", adjoint=None):
    """Stage 1: θ from the body increments alone (inertial frame i = ECEF at t = 0).

    Returns Λ (..., N + 1, 4), W_I (..., N + 1, 3) and θ at the step ends."""
    options = {} if adjoint is None else {"adjoint": adjoint}
    traj = integrate(algorithm, dtheta, dv, theta0, method=method, **options)
    return traj.attitude, traj.velocity_I, traj.theta


def _inertial_start(earth: Earth, r0, v0):
    """The low-rate recurrence's initial carry (dr, er, dV, eV, g_i) at t = 0.

    dr = r_i − ρ(t), dV = V_i − ρ̇(t) relative to the start point's inertial motion
    ρ(t) = R_z(ω t) r0 (so dr = 0, dV = v0 at t = 0), er, eV their compensated-summation
    residuals, g_i the inertial gravitation.
    """
    zero = jnp.zeros_like(r0)
    G_start = _gravitation_inertial(earth, r0, zero, jnp.zeros((), r0.dtype))
    return zero, zero, v0, zero, G_start


def _intervals(earth: Earth, r0, W, means, halves, H: float, m: int, n0, carry):
    """Stages 2–3 on consecutive gravitation intervals: r, V at their step ends.

    W (..., S + 1, 3): the thrust velocity at the boundaries of S steps starting at
    interval ``n0`` (an int, possibly traced); ``means``, ``halves`` (..., S, 3): the
    :func:`_cubic_means` of W over each step and over its first half (None when no interval
    has an odd size); r0 (..., 3) the start position; ``carry`` = (dr, er, dV, eV, g) at
    the first node (:func:`_inertial_start`). The intervals have ``m`` steps but the last,
    which has the S mod m left. Returns dr_i, dV_i (..., S, 3), the inertial position and
    velocity relative to ρ(t) = R_z(ω t) r0 and ρ̇(t), and the carry at the last node.
    """
    dtype = W.dtype
    S = W.shape[-2] - 1

    # 2. Thrust integrals per interval: D(τ) = ∫ (W − W(T_n)) dτ, ΔW(τ) = W − W(T_n).
    #    Layout (..., L, m, 3): interval n, step l = n m + i (the tail interval zero-padded).
    L_full, rem = divmod(S, m)
    L = L_full + (rem > 0)
    W_start = W[..., : L * m : m, :]  # (..., L, 3): W(T_n)
    W_end = jnp.concatenate([W[..., m : L_full * m + 1 : m, :], W[..., S:, :]], axis=-2)[..., :L, :]
    dW_end = W_end - W_start
    W_left = _by_interval(W[..., :S, :], L, m) - W_start[..., None, :]  # W(t_l) − W(T_n)
    c = _by_interval(means, L, m) + W_left
    Dcum = H * jnp.cumsum(c, axis=-2)  # D at the end of step i of each interval
    dW = _by_interval(W[..., 1:, :], L, m) - W_start[..., None, :]

    sizes = [m] * L_full + ([rem] if rem else [])

    def d_mid(x_cum, size, half):
        """D at the middle of an interval of ``size`` steps (x_cum (..., m, 3) of it)."""
        q = size // 2
        out = x_cum[..., q - 1, :] if q else jnp.zeros_like(x_cum[..., 0, :])
        return out if size % 2 == 0 else out + half

    if any(sz % 2 for sz in sizes):
        hm = _by_interval(halves, L, m) + W_left
        halves = 0.5 * H * hm  # ∫ over the first half of each step of (W − W(T_n))
    D_mid = []
    if L_full:
        half = None if m % 2 == 0 else halves[..., :L_full, m // 2, :]
        D_mid.append(d_mid(Dcum[..., :L_full, :, :], m, half))
    if rem:
        half = None if rem % 2 == 0 else halves[..., L_full, rem // 2, :]
        D_mid.append(d_mid(Dcum[..., L_full, :, :], rem, half)[..., None, :])
    D_mid = jnp.concatenate(D_mid, axis=-2)
    D_end = jnp.concatenate(
        [Dcum[..., :L_full, m - 1, :]]
        + ([Dcum[..., L_full, rem - 1, :][..., None, :]] if rem else []),
        axis=-2,
    )

    # 3. The low-rate recurrence for position and velocity under gravitation.
    T = (n0 + jnp.arange(L)).astype(dtype) * (m * H)
    node_first = lambda x: jnp.moveaxis(x, -2, 0)  # noqa: E731

    def body(carry, xs):
        Tn, dmid, dend, dwend, drifts = xs
        carry1, E_M, F_M = _rkn_step(earth, r0, carry, Tn, m * H, dmid, dend, dwend, drifts)
        return carry1, (*carry, E_M, F_M, carry1[-1])

    drifts = _node_drifts(earth, r0, T[:L_full], m * H)
    xs = (T, node_first(D_mid), node_first(D_end), node_first(dW_end))
    xs_full = jax.tree_util.tree_map(lambda x: x[:L_full], xs) + (tuple(map(node_first, drifts)),)
    outs = []
    if L_full:
        carry, ys = jax.lax.scan(body, carry, xs_full)
        outs.append(ys)
    if rem:
        tail = jax.tree_util.tree_map(lambda x: x[L_full], xs)
        drifts = tuple(d[..., 0, :] for d in _node_drifts(earth, r0, T[L_full:], rem * H))
        carry1, E_M, F_M = _rkn_step(earth, r0, carry, tail[0], rem * H, *tail[1:], drifts)
        outs.append(jax.tree_util.tree_map(lambda x: x[None], (*carry, E_M, F_M, carry1[-1])))
        carry = carry1
    nodes = jax.tree_util.tree_map(lambda *xs_: jnp.concatenate(xs_, axis=0), *outs)
    r_n, er_n, V_n, eV_n, G_n, E_M, F_M, G_1 = (jnp.moveaxis(x, 0, -2)[..., None, :] for x in nodes)
    tau_all = np.arange(1, m + 1) * H
    c_r, c_v = _reference_drift(earth, r0, T, tau_all)  # (..., L, m, 3)

    # Hermite interpolation of E, Ė inside each interval at its step ends τ = (i + 1) H.
    def interpolate(sl, size):
        tau = np.arange(1, m + 1) * H
        M = size * H
        h10, h01, h11 = _hermite(tau / M)
        col = lambda a: jnp.asarray(a, dtype)[:, None]  # noqa: E731
        E = col(h01) * E_M[..., sl, :, :] + col(h11 * M) * F_M[..., sl, :, :]
        F = (
            col(h10 * M) * G_n[..., sl, :, :]
            + col(h01) * F_M[..., sl, :, :]
            + col(h11 * M) * G_1[..., sl, :, :]
        )
        r = r_n[..., sl, :, :] + (
            (er_n[..., sl, :, :] + col(tau) * V_n[..., sl, :, :] + c_r[..., sl, :, :])
            + (Dcum[..., sl, :, :] + E)
        )
        V = V_n[..., sl, :, :] + (
            (eV_n[..., sl, :, :] + c_v[..., sl, :, :]) + (dW[..., sl, :, :] + F)
        )
        return r, V

    parts = []
    if L_full:
        parts.append(interpolate(slice(0, L_full), m))
    if rem:
        parts.append(interpolate(slice(L_full, L), rem))
    batch = W.shape[:-2]
    r_i = jnp.concatenate([p[0] for p in parts], axis=-3).reshape(*batch, L * m, 3)[..., :S, :]
    V_i = jnp.concatenate([p[1] for p in parts], axis=-3).reshape(*batch, L * m, 3)[..., :S, :]
    return r_i, V_i, carry


def _to_ecef(earth: Earth, t, r0, dr, dV, Lam):
    """Stage 4: r, V and Λ = q_ib back to ECEF at the times t (...) since the start.

    With r_i = ρ + dr, V_i = ρ̇ + dV (ρ(t) = R_z(ω t) r0): r_e = r0 + R_z(−ω t) dr and
    v_e = R_z(−ω t) (dV − ω ẑ × dr), no large terms cancelling; only the ECEF position's
    final sum rounds at |r0| (float32: half an ulp of 6.4e6 m, 0.25 m).
    """
    d_e = _rot_z(dr, -earth.rate * t)
    v_e = _rot_z(dV, -earth.rate * t)
    v_e = v_e - earth.rate * jnp.stack([-d_e[..., 1], d_e[..., 0], jnp.zeros_like(d_e[..., 2])], -1)
    q_ei = axis_quaternion(-earth.rate * t, 2)
    return r0[..., None, :] + d_e, v_e, qmul(q_ei, Lam)


def _needs_halves(S: int, m: int) -> bool:
    """Whether any of the intervals of S steps (m each, the last S mod m) has an odd size."""
    L_full, rem = divmod(S, m)
    return bool((L_full and m % 2) or rem % 2)


def _run(static, leaves, dtheta, dv, x0, sensor_errors, batch, adjoint=None):
    earth, dt, k, m, N, method, treedef = static
    algorithm = jax.tree_util.tree_unflatten(treedef, leaves)
    H = k * dt
    dtheta, dv, r0, v0, q0 = _prepare(dtheta, dv, x0, sensor_errors, dt, batch)
    dtype = dtheta.dtype

    theta0 = DualQuaternion.from_attitude_velocity(q0, jnp.zeros_like(r0))
    Lam, W, _ = _thrust(algorithm, dtheta, dv, theta0, method, adjoint)
    halves = _cubic_means(W, 0.0, 0.5) if _needs_halves(N, m) else None
    start = _inertial_start(earth, r0, v0)
    means = _cubic_means(W, 0.0, 1.0)
    dr, dV, _ = _intervals(earth, r0, W, means, halves, H, m, 0, start)
    dr = jnp.concatenate([start[0][..., None, :], dr], axis=-2)
    dV = jnp.concatenate([start[2][..., None, :], dV], axis=-2)

    t = jnp.arange(N + 1, dtype=dtype) * H
    return (t, *_to_ecef(earth, t, r0, dr, dV, Lam))


_run_jit = jax.jit(_run, static_argnums=(0, 6))
