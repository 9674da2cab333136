"""Inertial sensor errors: biases, scale factors, misalignments, and noise for Monte Carlo.

Model of one sensor triad (gyros on increments dθ, accelerometers on dv), per sub-interval
of length dt:

    measured = (I + diag(scale) + misalignment) · true + bias · dt + noise,

``misalignment`` a 3 × 3 matrix with zero diagonal (small non-orthogonality and mounting
angles). :meth:`SensorErrors.compensate` inverts the deterministic part; :func:`sensor_noise`
draws white noise (angle / velocity random walk) and bias instability (first-order
Gauss–Markov) increments.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from ._validate import as_float_array, check_finite

__all__ = ["SensorErrors", "sensor_errors", "sensor_noise"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SensorErrors:
    """Deterministic errors of the gyro and accelerometer triads (every field a leaf).

    Attributes:
        gyro_bias: (..., 3) rad/s. accel_bias: (..., 3) m/s².
        gyro_scale, accel_scale: (..., 3) scale-factor errors (dimensionless, 1e-6 = 1 ppm).
        gyro_misalignment, accel_misalignment: (..., 3, 3), zero diagonal (radians).

    Leading axes broadcast against the increments' batch axes (..., n, 3).
    """

    gyro_bias: jax.Array
    accel_bias: jax.Array
    gyro_scale: jax.Array
    accel_scale: jax.Array
    gyro_misalignment: jax.Array
    accel_misalignment: jax.Array

    def _matrices(self):
        eye = jnp.eye(3, dtype=self.gyro_scale.dtype)
        mg = eye + self.gyro_scale[..., :, None] * eye + self.gyro_misalignment * (1 - eye)
        ma = eye + self.accel_scale[..., :, None] * eye + self.accel_misalignment * (1 - eye)
        return mg, ma

    def corrupt(self, dtheta, dv, dt):
        """Measured increments from true ones, (..., n, 3) each: the model above without noise."""
        mg, ma = self._matrices()
        dtheta = _apply3(mg, dtheta) + self.gyro_bias[..., None, :] * dt
        dv = _apply3(ma, dv) + self.accel_bias[..., None, :] * dt
        return dtheta, dv

    def compensate(self, dtheta, dv, dt):
        """True increments from measured ones: the exact inverse of :meth:`corrupt`."""
        mg, ma = self._matrices()
        g = dtheta - self.gyro_bias[..., None, :] * dt
        a = dv - self.accel_bias[..., None, :] * dt
        return _apply3(_inverse3(mg), g), _apply3(_inverse3(ma), a)


def _apply3(m, x):
    """m x for matrices (..., 3, 3) and rows x (..., n, 3), as three products and sums.

    Written out rather than as an einsum: XLA:CPU then fuses it with the bias term into one
    elementwise pass over the rows (an einsum is a separate matrix-product pass over the
    whole (..., n, 3) array, ~10 ms for 1 000 × 2 000 rows).
    """
    col = lambda j: m[..., None, :, j] * x[..., j : j + 1]  # noqa: E731
    return col(0) + col(1) + col(2)


def _inverse3(m):
    """Inverse of 3 × 3 matrices (..., 3, 3) by the adjugate (near-identity here; smooth)."""
    c0 = jnp.cross(m[..., 1, :], m[..., 2, :])
    c1 = jnp.cross(m[..., 2, :], m[..., 0, :])
    c2 = jnp.cross(m[..., 0, :], m[..., 1, :])
    det = jnp.sum(m[..., 0, :] * c0, axis=-1)
    return jnp.stack([c0, c1, c2], axis=-1) / det[..., None, None]


def sensor_errors(
    gyro_bias=0.0,
    accel_bias=0.0,
    gyro_scale=0.0,
    accel_scale=0.0,
    gyro_misalignment=0.0,
    accel_misalignment=0.0,
    *,
    dtype=None,
) -> SensorErrors:
    """A :class:`SensorErrors`; scalars broadcast (biases, scales: (3,); misalignments: (3, 3))."""
    vals = {}
    for name, v, tail in (
        ("gyro_bias", gyro_bias, (3,)),
        ("accel_bias", accel_bias, (3,)),
        ("gyro_scale", gyro_scale, (3,)),
        ("accel_scale", accel_scale, (3,)),
        ("gyro_misalignment", gyro_misalignment, (3, 3)),
        ("accel_misalignment", accel_misalignment, (3, 3)),
    ):
        a = as_float_array(v, name, dtype)
        if a.ndim and a.shape[-len(tail) :] != tail:
            raise ValueError(
                f"{name} must be a scalar or have shape (..., {', '.join(map(str, tail))}), "
                f"got {a.shape}"
            )
        check_finite(a, name)
        lead = a.shape[: a.ndim - len(tail)] if a.ndim else ()
        vals[name] = jnp.broadcast_to(a, (*lead, *tail))
    dtypes = {v.dtype for v in vals.values()}
    dt = jnp.result_type(*dtypes) if len(dtypes) > 1 else dtypes.pop()
    return SensorErrors(**{k: v.astype(dt) for k, v in vals.items()})


def _gauss_markov(key, shape, dt, sigma, tau, dtype):
    """Samples b_i of a first-order Gauss–Markov process, stationary std ``sigma``, time ``tau``."""
    a = jnp.exp(-dt / tau)
    w = jax.random.normal(key, shape, dtype) * (sigma * jnp.sqrt(1 - a * a))
    b0 = jax.random.normal(jax.random.fold_in(key, 1), (*shape[:-2], 1, 3), dtype) * sigma
    w = w.at[..., :1, :].set(b0)
    a_arr = jnp.full(shape[-2:-1], a, dtype).at[0].set(0.0)[:, None]

    def combine(x, y):
        ax, bx = x
        ay, by = y
        return ax * ay, ay * bx + by

    _, b = jax.lax.associative_scan(combine, (jnp.broadcast_to(a_arr, shape), w), axis=-2)
    return b


def sensor_noise(
    key,
    shape,
    dt: float,
    *,
    gyro_white: float = 0.0,
    accel_white: float = 0.0,
    gyro_bias_instability: float = 0.0,
    accel_bias_instability: float = 0.0,
    correlation_time: float = 100.0,
    dtype=None,
):
    """Noise increments (dθ_noise, dv_noise), each ``shape`` = (..., n, 3), to add to ideal ones.

    Args:
        key: a JAX PRNG key (one realisation per key; split it for a Monte Carlo batch, or
            pass a batch ``shape``).
        dt: sub-interval length, s.
        gyro_white: angle random walk, rad/√s (increment std gyro_white·√dt).
        accel_white: velocity random walk, m/s/√s.
        gyro_bias_instability, accel_bias_instability: stationary std of a first-order
            Gauss–Markov bias, rad/s and m/s², with ``correlation_time`` s; it enters each
            increment as bias·dt.
    """
    shape = tuple(shape)
    if len(shape) < 2 or shape[-1] != 3:
        raise ValueError(f"shape must be (..., n, 3), got {shape}")
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    levels = (float(gyro_white), float(accel_white), float(gyro_bias_instability))
    levels += (float(accel_bias_instability), float(correlation_time))
    return _noise(key, shape, float(dt), levels, dtype)


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _noise(key, shape, dt, levels, dtype):
    gyro_white, accel_white, gyro_bias_instability, accel_bias_instability, correlation_time = (
        levels
    )
    k1, k2, k3, k4 = jax.random.split(key, 4)
    sq = dt**0.5
    dth = jax.random.normal(k1, shape, dtype) * (gyro_white * sq)
    dvn = jax.random.normal(k2, shape, dtype) * (accel_white * sq)
    if gyro_bias_instability:
        dth = (
            dth + _gauss_markov(k3, shape, dt, gyro_bias_instability, correlation_time, dtype) * dt
        )
    if accel_bias_instability:
        dvn = (
            dvn + _gauss_markov(k4, shape, dt, accel_bias_instability, correlation_time, dtype) * dt
        )
    return dth, dvn
