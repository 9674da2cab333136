"""Error-state dynamics of the rotating-Earth mechanisation and their discretisation.

In ECEF components, truth = nominal ⊕ δx (see :mod:`._state`), compensated rate ω̂ and
specific force f̂ (body), Ĉ = C_eb, Ω the Earth rate vector, G = ∂g/∂r the gradient of gravity
(gravitation plus centrifugal: the Earth model's normal gravity γ(φ, h) along the ellipsoid
normal, differentiated in closed form — :func:`gravity_gradient` — so the vertical channel's
instability and the horizontal Schuler terms are exact):

    δṙ  = δv
    δv̇  = G δr − 2 Ω × δv − (Ĉ f̂) × δθ − Ĉ (δb_a + δS_a f̂ + n_a)
    δθ̇  = −Ω × δθ − Ĉ (δb_g + δS_g ω̂ + n_g)
    δḃ  = 0 + w (constant + random walk)  or  −δb/τ + w (Gauss–Markov, q = 2σ²/τ)
    δṠ  = 0

In a frame fixed to the Earth there is no transport rate: the NED errors that carry it are the
outputs' rotation of these (docs/theory.md, "Aided navigation").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..nav._earth import geodetic_trig
from ._model import ImuModel
from ._state import Layout, skew

__all__ = [
    "gravity_ecef",
    "gravity_gradient",
    "error_dynamics",
    "discretise",
    "propagate_covariance",
]


def gravity_ecef(earth, r):
    """Gravity (gravitation plus centrifugal) at ECEF positions r (3,), m/s²."""
    w2 = earth.rate**2
    centrifugal = jnp.stack([w2 * r[..., 0], w2 * r[..., 1], jnp.zeros_like(r[..., 2])], -1)
    return earth.gravitation_at(r) + centrifugal


def gravity_gradient(earth, r):
    """G = ∂g/∂r (3, 3) of :func:`gravity_ecef` at one ECEF position r (3,), 1/s².

    g = −γ(φ, h) n (the centrifugal and centripetal terms cancel, and so do their
    derivatives), n = (cos φ cos λ, cos φ sin λ, sin φ) the ellipsoid normal. With the north
    and east unit vectors e_N, e_E and the radii of curvature M, N: ∂h/∂r = nᵀ,
    ∂φ/∂r = e_Nᵀ/(M + h), ∂n/∂r = e_N e_Nᵀ/(M + h) + e_E e_Eᵀ/(N + h), so

        G = −n (γ_h n + γ_s 2 sin φ cos φ e_N/(M + h))ᵀ − γ ∂n/∂r,

    γ_h, γ_s the model's derivatives in h and s = sin²φ (forward mode on the scalar model).
    The same matrix as ``jax.jacfwd(gravity_ecef)`` to rounding, at a fraction of its cost
    (and of the cost of its own derivative, which reverse mode needs).
    """
    sl, cl, clon, slon, h = geodetic_trig(r, earth)
    s2 = sl * sl
    one = jnp.ones_like(s2)
    gamma, g_s = jax.jvp(lambda s: earth.gravity_sin2(s, h), (s2,), (one,))
    g_h = jax.jvp(lambda a: earth.gravity_sin2(s2, a), (h,), (one,))[1]
    zero = jnp.zeros_like(s2)
    n = jnp.stack([cl * clon, cl * slon, sl])
    e_n = jnp.stack([-sl * clon, -sl * slon, cl])
    e_e = jnp.stack([-slon, clon, zero])
    x = 1.0 - earth.e2 * s2
    r_e = earth.a / jnp.sqrt(x)  # prime vertical N
    r_n = r_e * (1.0 - earth.e2) / x  # meridian M
    d_gamma = g_h * n + g_s * (2.0 * sl * cl / (r_n + h)) * e_n
    dn = jnp.outer(e_n, e_n) / (r_n + h) + jnp.outer(e_e, e_e) / (r_e + h)
    return -jnp.outer(n, d_gamma) - gamma * dn


def _scale_jacobian(x, n: int):
    """∂(δS x)/∂(elements of δS): (3, n) for n = 3 (diagonal) or 9 (row-major)."""
    if n == 0:
        return jnp.zeros((3, 0), x.dtype)
    if n == 3:
        return jnp.diag(x)
    return jnp.kron(jnp.eye(3, dtype=x.dtype), x[None, :])


def _bias_terms(sd, walk, tau, dtype):
    """(F diagonal, continuous noise intensity) of one triad's bias, each (3,)."""
    sd = jnp.broadcast_to(jnp.asarray(sd, dtype), (3,))
    if tau is None:
        return jnp.zeros(3, dtype), jnp.broadcast_to(jnp.asarray(walk, dtype), (3,)) ** 2
    tau = jnp.broadcast_to(jnp.asarray(tau, dtype), (3,))
    return -1.0 / tau, 2.0 * sd**2 / tau


def error_dynamics(layout: Layout, imu: ImuModel, earth, r, v, C, omega, force, extra_q=None):
    """Continuous error dynamics (F, Q_c), each (n, n), at one nominal point.

    r, v (3,): ECEF position and Earth-relative velocity; C (3, 3): body → ECEF; omega, force
    (3,): compensated body rate and specific force (means over the interval).
    """
    dtype = r.dtype
    n = layout.n
    w_ie = jnp.zeros(3, dtype).at[2].set(earth.rate)
    G = gravity_gradient(earth, r)
    f_e = C @ force
    P, V, A, BG, BA, SG, SA = (
        layout.POS,
        layout.VEL,
        layout.ATT,
        layout.BG,
        layout.BA,
        layout.SG,
        layout.SA,
    )
    F = jnp.zeros((n, n), dtype)
    F = F.at[P, V].set(jnp.eye(3, dtype=dtype))
    F = F.at[V, P].set(G)
    F = F.at[V, V].set(-2.0 * skew(w_ie))
    F = F.at[V, A].set(-skew(f_e))
    F = F.at[V, BA].set(-C)
    F = F.at[V, SA].set(-C @ _scale_jacobian(force, layout.n_accel_scale))
    F = F.at[A, A].set(-skew(w_ie))
    F = F.at[A, BG].set(-C)
    F = F.at[A, SG].set(-C @ _scale_jacobian(omega, layout.n_gyro_scale))
    fg, qg = _bias_terms(imu.gyro_bias_sd, imu.gyro_bias_walk, imu.gyro_bias_time, dtype)
    fa, qa = _bias_terms(imu.accel_bias_sd, imu.accel_bias_walk, imu.accel_bias_time, dtype)
    F = F.at[BG, BG].set(jnp.diag(fg))
    F = F.at[BA, BA].set(jnp.diag(fa))

    ng = jnp.broadcast_to(jnp.asarray(imu.gyro_noise, dtype), (3,)) ** 2
    na = jnp.broadcast_to(jnp.asarray(imu.accel_noise, dtype), (3,)) ** 2
    Q = jnp.zeros((n, n), dtype)
    Q = Q.at[V, V].set((C * na) @ C.T)
    Q = Q.at[A, A].set((C * ng) @ C.T)
    Q = Q.at[BG, BG].set(jnp.diag(qg))
    Q = Q.at[BA, BA].set(jnp.diag(qa))
    if extra_q is not None and layout.n_extra:
        Q = Q.at[layout.EXTRA, layout.EXTRA].set(jnp.diag(extra_q))
    return F, Q


def discretise(F, Q, dt):
    """(Φ, ½ Q dt) over dt: Φ = exp(F dt) to third order and half the interval's noise, whose
    trapezoidal Q_d = Φ (½ Q dt) Φᵀ + ½ Q dt enters with :func:`propagate_covariance`."""
    A = F * dt
    A2 = A @ A
    eye = jnp.eye(F.shape[0], dtype=F.dtype)
    Phi = eye + A + 0.5 * A2 + (A2 @ A) / 6.0
    return Phi, 0.25 * (Q + Q.T) * dt


def propagate_covariance(Phi, half, P):
    """Φ P Φᵀ + Q_d with the trapezoidal Q_d = Φ H Φᵀ + H (H = ½ Q dt from
    :func:`discretise`), as one congruence Φ (P + H) Φᵀ + H."""
    return Phi @ (P + half) @ Phi.T + half
