"""The low-rate part of :func:`dqnav.nav.navigate`: thrust quadrature, gravitation, RKN.

Stages 2–3 of the mechanisation (docs/theory.md, "The equations in the inertial frame"): the
fourth-order quadrature of the thrust velocity W (parallel), the gravitation in the inertial
frame, and one fourth-order Runge–Kutta–Nyström step per gravitation interval with cubic
Hermite interpolation between the nodes (sequential, six numbers per step), position and
velocity carried relative to the start point's inertial motion ρ(t) = R_z(ω t) r0 in
TwoSum-compensated sums. Shared by the one-shot ``navigate`` and ``navigate_chunks``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._earth import Earth


# ----------------------------------------------------------------------------- quadrature
def _lagrange_weights(nodes, a: float, b: float) -> np.ndarray:
    """Weights w with Σ w_i f(nodes_i) = ∫_a^b p(x) dx for the interpolating polynomial p."""
    nodes = np.asarray(nodes, dtype=np.float64)
    p = np.arange(len(nodes))
    V = nodes[None, :] ** p[:, None]
    moments = (b ** (p + 1) - a ** (p + 1)) / (p + 1)
    return np.linalg.solve(V, moments)


def cubic_means(W, a: float, b: float, first: bool = True, last: bool = True):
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
        # The stencil's rows sliced once as a block: in reverse mode each slice of W becomes
        # a zero-padded array of W's whole shape (a block: one, not one per row and term).
        lo_ = min(nodes)
        Wn = W[..., lo_ : max(nodes) + 1, :]
        terms = [
            float(wi * scale) * (Wn[..., i - lo_, :] - Wn[..., l - lo_, :])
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
def rot_z(v, angle):
    """R_z(angle) v for vectors (..., 3), angle broadcasting against v[..., 0]."""
    return rot_z_cs(v, jnp.cos(angle), jnp.sin(angle))


def rot_z_cs(v, c, s):
    """R_z v for vectors (..., 3), c and s the cosine and sine of the angle."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    xr, yr = c * x - s * y, s * x + c * y
    return jnp.stack([xr, yr, jnp.broadcast_to(z, xr.shape)], axis=-1)


def gravitation_inertial(earth: Earth, r0, dr, t):
    """Gravitation in the inertial frame at ρ(t) + dr (dr (..., 3), t since the start).

    ρ(t) = R_z(ω t) r0 is the start point carried by the Earth's rotation, so the ECEF
    position is r0 + R_z(−ω t) dr: formed once per evaluation, its rounding (half an ulp of
    |r0|) enters the gravitation's value at its relative precision and is not carried on.
    """
    wt = earth.rate * t
    return _gravitation_cs(earth, r0, dr, jnp.cos(wt), jnp.sin(wt))


def _gravitation_cs(earth: Earth, r0, dr, c, s):
    """:func:`gravitation_inertial` with c, s = cos ω t, sin ω t given.

    Inside the low-rate loop they come from outside it, computed for all nodes at once
    (:func:`_node_trig`): XLA:CPU otherwise fuses the scalar cos and sin into the loop's
    batch-wide fusions and evaluates them for every trajectory (about a sixth of the
    low-rate part's time on a 1 000 × 2 000-step batch).
    """
    return rot_z_cs(earth.gravitation_at(r0 + rot_z_cs(dr, c, -s)), c, s)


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
    dpos = -rot_z(a * p0 + b * jp0, angle)
    dvel = -earth.rate * rot_z(a * jp0 - s * p0, angle)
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


def _rkn_step(earth: Earth, r0, carry, M, D_mid, D_end, dW_end, drifts, trig):
    """One Runge–Kutta–Nyström step of length M for Ë = g(r_n + V_n τ + D(τ) + E).

    In the start-relative form: ``carry`` = (dr, er, dV, eV, G0), dr = r − ρ(T) and dV =
    V − ρ̇(T) with their compensated-summation residuals er, eV (see
    :func:`_reference_drift`), G0 the inertial gravitation at the node; ``drifts`` the
    node's :func:`_node_drifts`; ``trig`` the cos and sin of ω (T + M/2) and ω (T + M)
    (:func:`_node_trig`).

    The four gravitations are evaluated two at a time, G2 with G3 (both at T + M/2, from the
    carry alone) and G4 with the next node's G1 (both at T + M; G1 needs G2 and G3, G4
    only G2): each pair is one evaluation on a (..., 2, 3) stack, the same arithmetic
    element by element, in half the sequential operations (inside the low-rate loop every
    operation is a separate kernel launch on a few numbers: the one-trajectory run's
    cost is their count).
    """
    dr, er, dV, eV, G0 = carry
    h = 0.5 * M
    c_h, c_M, cv_M = drifts
    # the pair axis: trig (...) against the stacked positions' (..., 2)
    cos_h, sin_h, cos_M, sin_M = (jnp.asarray(x)[..., None] for x in trig)
    base_h = dr + (dV * h + c_h)
    base_M = dr + (dV * M + c_M)
    origin = r0[..., None, :]

    def g_pair(a, b, cos, sin):  # the gravitations at a and b, one evaluation on their stack
        return _rows(_gravitation_cs(earth, origin, jnp.stack([a, b], axis=-2), cos, sin), 2)

    G2, G3 = g_pair(base_h + D_mid, base_h + (D_mid + 0.25 * M * M * G0), cos_h, sin_h)
    E_M = M * M / 6.0 * (G0 + G2 + G3)
    dr1, er1 = _two_sum(dr, (dV * M + c_M) + (D_end + E_M) + (er + eV * M))
    G4, G1 = g_pair(base_M + (D_end + 0.5 * M * M * G2), dr1, cos_M, sin_M)
    F_M = M / 6.0 * (G0 + 2.0 * G2 + 2.0 * G3 + G4)
    dV1, eV1 = _two_sum(dV, (dW_end + F_M) + (cv_M + eV))
    return (dr1, er1, dV1, eV1, G1), E_M, F_M


def _sequential(step, packed, xs):
    """``step(packed, xs)`` as a branch of a ``lax.cond`` on ``packed`` being finite (a
    non-finite state gives NaN, as the step's arithmetic would).

    Why: XLA:CPU runs the operations of a loop body one after another only when they form
    a chain, number at most 8, or all touch at most 512 bytes; otherwise every iteration
    pays for its asynchronous scheduler (heap state, atomic counters: about 30 ns an
    operation). The RKN step is a few dozen small operations with parallel branches, and
    the loop body also writes the (L, …) output: each iteration paid about 1 µs. In a
    branch of a conditional the step's operations of one trajectory touch only its own few
    numbers (a sequential executor of their own) and the loop body is a handful of operations; the
    low-rate stage of one 10⁶-step trajectory takes 0.06 s instead of 0.19 s (this 2-core
    host; docs/performance.md), the same arithmetic.
    """
    ok = jnp.all(jnp.isfinite(packed))
    nan = lambda packed, xs: jax.tree_util.tree_map(  # noqa: E731
        lambda a: jnp.full(a.shape, jnp.nan, a.dtype), jax.eval_shape(step, packed, xs)
    )
    # Reverse mode saves each node's inputs and recomputes its step (measured on a scan of
    # 600 blocks of 10 nodes: the gradient 3× faster than with the step's residuals saved).
    return jax.lax.cond(ok, jax.checkpoint(step), nan, packed, xs)


def _rows(x, n: int):
    """The n rows of a (..., n, 3) stack."""
    return tuple(x[..., i, :] for i in range(n))


def _node_trig(earth: Earth, T, M):
    """cos, sin of ω (T + M/2) and of ω (T + M) at the nodes T (the arguments of
    :func:`gravitation_inertial` inside :func:`_rkn_step`, the same values)."""
    wh, wM = earth.rate * (T + 0.5 * M), earth.rate * (T + M)
    return jnp.cos(wh), jnp.sin(wh), jnp.cos(wM), jnp.sin(wM)


def default_gravity_every(H: float) -> int:
    return max(1, int(round(0.1 / H)))


def intervals(earth: Earth, r0, W, means, halves, H: float, m: int, n0, carry):
    """Stages 2–3 on consecutive gravitation intervals: r, V at their step ends.

    W (..., S + 1, 3): the thrust velocity at the boundaries of S steps starting at
    interval ``n0`` (an int, possibly traced); ``means``, ``halves`` (..., S, 3): the
    :func:`cubic_means` of W over each step and over its first half (None when no interval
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
    # W at the steps' starts and ends, each taken once from W into this layout (in reverse
    # mode every slice of W is a zero-padded array of W's whole shape); the nodes' W(T_n)
    # and W(T_n + M) are read from these two.
    W_l = _by_interval(W[..., :S, :], L, m)  # W(t_l)
    W_r = _by_interval(W[..., 1:, :], L, m)  # W(t_l + H)
    W_start = W_l[..., 0, :]  # (..., L, 3): W(T_n)
    W_end = jnp.concatenate(
        [W_r[..., :L_full, m - 1, :]] + ([W_r[..., L_full:, rem - 1, :]] if rem else []), axis=-2
    )
    dW_end = W_end - W_start
    W_left = W_l - W_start[..., None, :]  # W(t_l) − W(T_n)
    c = _by_interval(means, L, m) + W_left
    Dcum = H * jnp.cumsum(c, axis=-2)  # D at the end of step i of each interval
    dW = W_r - W_start[..., None, :]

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

    # The scan's carry and its per-node output each one stacked array, (..., 5, 3) and
    # (..., 7, 3): one buffer update per node instead of one per vector (each a kernel
    # launch inside the sequential loop). The output holds the node's end values (the
    # carry after the step) and E_M, F_M; the nodes' start values are the previous row's.
    def stacked(carry1, E_M, F_M):
        new = jnp.stack(carry1, axis=-2)
        return new, jnp.concatenate([new, E_M[..., None, :], F_M[..., None, :]], axis=-2)

    batch = W.shape[:-2]

    def pack(trig, dmid, dend, dwend, drifts):
        """A node's inputs as one array (L, *batch, 22), node first: one read per node."""
        lead = dmid.shape[:1]
        t = jnp.stack(trig, axis=-1)

        def full(x):  # (L, *b, d), b a trailing part of the batch (r0's) → (L, *batch, d)
            x = x.reshape(lead + (1,) * (len(batch) + 2 - x.ndim) + x.shape[1:])
            return jnp.broadcast_to(x, lead + batch + x.shape[-1:])

        return jnp.concatenate([full(x) for x in (t, dmid, dend, dwend, *drifts)], -1)

    def unpack(x):
        trig = tuple(x[..., i] for i in range(4))
        dmid, dend, dwend, c_h, c_M, cv_M = (x[..., 4 + 3 * i : 7 + 3 * i] for i in range(6))
        return trig, dmid, dend, dwend, (c_h, c_M, cv_M)

    def step(size):
        def run(packed, x):
            trig, dmid, dend, dwend, drifts = unpack(x)
            carry = _rows(packed, 5)
            return stacked(*_rkn_step(earth, r0, carry, size * H, dmid, dend, dwend, drifts, trig))

        return run

    packed0 = jnp.stack(jnp.broadcast_arrays(*carry), axis=-2)
    xs = tuple(map(node_first, (D_mid, D_end, dW_end)))
    outs = []
    packed = packed0
    if L_full:
        drifts = tuple(map(node_first, _node_drifts(earth, r0, T[:L_full], m * H)))
        trig = _node_trig(earth, T[:L_full], m * H)
        full = pack(trig, *(x[:L_full] for x in xs), drifts)
        packed, ys = jax.lax.scan(lambda c, x: _sequential(step(m), c, x), packed, full)
        outs.append(ys)
    if rem:
        drifts = tuple(d[..., :1, :] for d in _node_drifts(earth, r0, T[L_full:], rem * H))
        trig = _node_trig(earth, T[L_full:], rem * H)
        tail = pack(trig, *(x[L_full:] for x in xs), tuple(map(node_first, drifts)))[0]
        packed, ys = step(rem)(packed, tail)
        outs.append(ys[None])
    carry = _rows(packed, 5)
    ends = jnp.moveaxis(jnp.concatenate(outs, axis=0), 0, -3)  # (..., L, 7, 3)
    starts = jnp.concatenate(
        [
            jnp.broadcast_to(packed0, ends.shape[:-3] + packed0.shape[-2:])[..., None, :, :],
            ends[..., :-1, :5, :],
        ],
        axis=-3,
    )  # (..., L, 5, 3): the carry at each node
    r_n, er_n, V_n, eV_n, G_n = (starts[..., i, :][..., None, :] for i in range(5))
    G_1, E_M, F_M = (ends[..., i, :][..., None, :] for i in (4, 5, 6))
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


def needs_halves(S: int, m: int) -> bool:
    """Whether any of the intervals of S steps (m each, the last S mod m) has an odd size."""
    L_full, rem = divmod(S, m)
    return bool((L_full and m % 2) or rem % 2)
