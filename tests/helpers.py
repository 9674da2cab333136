"""Helpers that several test files use (pytest fixtures and XLA flags stay in conftest.py).

Imported by name (``from helpers import ...``): pytest puts tests/ on ``sys.path``.
"""

from __future__ import annotations

import math
import pathlib
from fractions import Fraction

import jax.numpy as jnp
import numpy as np

import dqnav
import dqnav.nav as nav


def random_increments(alg, batch, N, scale=0.05, seed=0, dtype=np.float64):
    """Random increments (*batch, history + k N, 3) for ``alg``: N steps, normal with
    standard deviation ``scale`` (gyro) and ``10 * scale`` (accelerometer)."""
    rng = np.random.default_rng(seed)
    n = alg.history + alg.k * N
    p = rng.normal(size=(*batch, n, 3)) * scale
    b = rng.normal(size=(*batch, n, 3)) * 10 * scale
    return jnp.asarray(p, dtype), jnp.asarray(b, dtype)


def assert_dual_close(x, y, tol):
    """Both parts of two DualQuaternions equal to ``tol`` (absolute)."""
    np.testing.assert_allclose(np.asarray(x.real), np.asarray(y.real), rtol=0, atol=tol)
    np.testing.assert_allclose(np.asarray(x.dual), np.asarray(y.dual), rtol=0, atol=tol)


def left_matrix(a):
    """4×4 matrix L(a) with a ∘ b = L(a) b, written out from i² = j² = k² = ijk = −1."""
    w, x, y, z = a
    return np.array(
        [
            [w, -x, -y, -z],
            [x, w, -z, y],
            [y, z, w, -x],
            [z, -y, x, w],
        ]
    )


def unit(q):
    """q / |q| along the last axis (NumPy, float64)."""
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rest_imu(earth, lat, alt, rph, dt, n, dtype):
    """Ideal increments (..., n, 3) of a body at rest on the Earth, in ``dtype``: the Earth
    rate and −gravity (the specific force, pointing up), rotated into the body."""
    q_nb = nav.rph_to_quaternion(jnp.asarray(rph, dtype))
    qc = dqnav.qconj(q_nb)
    lat = jnp.asarray(lat, dtype)
    w_b = dqnav.qrotate(qc, earth.rate_ned(lat))
    f_b = dqnav.qrotate(qc, -earth.gravity_ned(lat, jnp.asarray(alt, dtype)))
    shape = (*w_b.shape[:-1], n, 3)
    return (
        jnp.broadcast_to(w_b[..., None, :] * dt, shape),
        jnp.broadcast_to(f_b[..., None, :] * dt, shape),
    )


# --- the command line's test logs (test_cli, test_cli_errors, test_cli_safety) ---

ROOT = pathlib.Path(__file__).parent.parent
BOSCH = ROOT / "tests" / "data" / "gnss-ins-sim" / "bosch"


def rest_log(path, lat=45.0, alt=100.0, n=1000, dt=0.01):
    """KF-GINS increments of a level, north-pointing body at rest on the rotating Earth."""
    from dqnav import nav

    earth = nav.Earth()
    w = earth.rate * np.array([np.cos(np.radians(lat)), 0, -np.sin(np.radians(lat))])
    f = np.array([0, 0, -float(earth.gravity(lat, alt))])  # specific force: up
    t = 86400.0 + dt * np.arange(1, n + 1)
    np.savetxt(
        path, np.column_stack([t, np.tile(w * dt, (n, 1)), np.tile(f * dt, (n, 1))]), fmt="%.17g"
    )
    return path


HEADER = "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z"


def rate_rows(n=30, dt=0.01):
    """CSV data lines of a constant-rate log (time, gyro rad/s, accel m/s²), n rows."""
    t = dt * np.arange(n)
    w = np.tile([0.01, -0.02, 0.1], (n, 1))
    a = np.tile([0.1, 0.0, -9.8], (n, 1))
    fmt = lambda v: ",".join(repr(float(x)) for x in v)
    return [f"{float(ti)!r},{fmt(wi)},{fmt(ai)}" for ti, wi, ai in zip(t, w, a, strict=True)]


def write_log(tmp_path, lines, name="log.csv", header=True):
    """``lines`` written to tmp_path/name under the CSV ``HEADER`` (unless not ``header``)."""
    f = tmp_path / name
    f.write_text("\n".join(([HEADER] if header else []) + lines) + "\n")
    return f


# --- exact coning derivations (test_tune, test_tune_precision) ---


def exact_solve(rows, rhs):
    """Exact Gauss–Jordan solve of a square Fraction system."""
    n = len(rhs)
    M = [list(r) + [b] for r, b in zip(rows, rhs, strict=True)]
    for c in range(n):
        piv = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c], strict=True)]
    return [M[r][n] for r in range(n)]


def coning_row(m, diag, k):
    """λ^m coefficient (m odd ≥ 3) of the α² drift Σ_d D_d 4 sin²(λ/2) sin(dλ) − ½(kλ − sin kλ).

    4 sin²(λ/2) sin(dλ) = 2 sin dλ − sin (d+1)λ − sin (d−1)λ (classical coning, p_a × p_b
    x-component sin²α · 4 sin²(λ/2) sin((b − a)λ)); returns ({d: coefficient}, constant).
    """
    s = Fraction((-1) ** ((m - 1) // 2), math.factorial(m))
    coeffs = {d: s * (2 * d**m - (d + 1) ** m - (d - 1) ** m) for d in diag}
    const = s * Fraction(k**m, 2)  # −½(kλ − sin kλ) contributes +½ s k^m
    return coeffs, const


def coning_optimal_cross_with_last(n, history=0):
    """Exact coning optimum of the cross-with-last family (pair (m, W−1) has d = W−1−m)."""
    W = n + history
    ds = [W - 1 - m for m in range(W - 1)]
    rows, rhs = [], []
    for j in range(W - 1):
        coeffs, const = coning_row(2 * j + 3, ds, n)
        rows.append([coeffs[d] for d in ds])
        rhs.append(-const)
    return exact_solve(rows, rhs)
