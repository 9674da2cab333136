"""navigate_chunks: :func:`navigate` on a log that arrives in chunks, in bounded memory.

The one-shot run's four stages (_stages.py, _low_rate.py) applied to windows of the log, so that
every number is computed from the same inputs by the same arithmetic as in one call:

* the thrust θ (stage 1) is integrated in calls of ``chunk_steps`` steps, each started from
  θ at the previous call's end with its last ``history`` increment rows as past data, in the
  one inertial frame of the run's start (i = ECEF at t = 0; T is never re-anchored);
* gravitation intervals of ``m`` steps are never cut: the low-rate recurrence (stages 2–3)
  takes whole intervals only, the rows of an unfinished one wait for the next chunk;
* the local quadrature stencils see the same neighbours as in one shot: a step's ∫ W dt uses
  W two samples back and one ahead, so the output lags the integrated steps by one sample
  and each window overlaps the previous one by three; the one-sided rules apply at the
  run's true ends only.

Rows left after the last whole step (fewer than k) are dropped, as by ``dqnav attitude``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import TooFewIncrements, check_int
from .._dual_quaternion import DualQuaternion
from .._jit import jit_over_algorithm
from ..kernels._methods import resolve_method
from ._earth import Earth
from ._low_rate import cubic_means, intervals, needs_halves
from ._stages import (
    check_increments,
    check_run,
    gravity_steps,
    inertial_start,
    prepare,
    start_point,
    thrust,
    to_ecef,
)
from ._state import NavState
from ._trajectory import NavTrajectory
from ._validate import broadcast_batch

__all__ = ["navigate_chunks"]


@jit_over_algorithm(fallback="jit")
def _integrate_call(algorithm, dtheta, dv, sensor_errors, real, dual, *, dt, method):
    """Stage 1 on one call's rows: Λ, W and θ's parts at its step boundaries."""
    if sensor_errors is not None:
        dtheta, dv = sensor_errors.compensate(dtheta, dv, dt)
    Lam, W, theta = thrust(algorithm, dtheta, dv, DualQuaternion(real, dual), method)
    return Lam, W, theta.real, theta.dual


def _segment(static, r0, W, Lam, carry, n0, s):
    """Stages 2–4 on a window of W, Λ: the states at the ends of its whole intervals.

    The window starts at sample s − 2 (at 0 for the run's first window, whose output starts
    with the initial state) and goes one sample past its last step (to the run's end for its
    last window); n0 = s / m; r0 the start position, ``carry`` the low-rate recurrence's
    start-relative state (:func:`inertial_start`).
    """
    earth, H, m, first, last = static
    lo = 0 if first else 2
    means = cubic_means(W, 0.0, 1.0, first, last)
    S = means.shape[-2]
    halves = cubic_means(W, 0.0, 0.5, first, last) if needs_halves(S, m) else None
    start = carry
    Wa = W[..., lo : lo + S + 1, :]
    dr, dV, carry = intervals(earth, r0, Wa, means, halves, H, m, n0, carry)
    t = (s + jnp.arange(1, S + 1)).astype(W.dtype) * H
    Lam = Lam[..., lo + 1 - first : lo + S + 1, :]
    if first:  # the initial state, as in one shot
        t = jnp.concatenate([jnp.zeros(1, W.dtype), t])
        dr = jnp.concatenate([start[0][..., None, :], dr], axis=-2)
        dV = jnp.concatenate([start[2][..., None, :], dV], axis=-2)
    return (t, *to_ecef(earth, t, r0, dr, dV, Lam)), carry


_segment_jit = jax.jit(_segment, static_argnums=0)


def navigate_chunks(
    algorithm,
    chunks,
    dt,
    x0: NavState,
    *,
    earth: Earth | None = None,
    sensor_errors=None,
    gravity_every: int | None = None,
    chunk_steps: int = 4096,
    method: str = "scan",
    stats: dict | None = None,
):
    """Navigate a log given in chunks; yield :class:`NavTrajectory` pieces as they are done.

    The pieces joined along the time axis equal ``navigate(algorithm, dtheta, dv, dt, x0,
    ...)`` on the whole log to rounding, whatever the chunks' sizes (see the module's
    docstring for how: θ carried with the last ``history`` rows, whole gravitation intervals,
    the quadrature stencils' neighbours kept), while memory stays bounded by the chunks and
    ``chunk_steps``.

    Args:
        algorithm: any dqnav algorithm, as for :func:`navigate`.
        chunks: an iterable of ``(dtheta, dv)`` pairs, increments (..., n_j, 3) of the body
            frame (x forward, y right, z down) in rad and m/s, one batch shape for all,
            split anywhere (n_j ≥ 0 rows each). As for :func:`navigate`, the first
            ``history`` rows of the log are past data and ``x0`` is the state at the start of
            row ``history``; rows after the last whole step (fewer than k) are dropped.
        dt: the sub-interval length, s (a concrete positive number).
        x0: the initial :class:`NavState`; its batch shape broadcasts with the chunks'.
        earth: the Earth model (default: ``x0.earth``).
        sensor_errors: optional :class:`SensorErrors` compensated for, as in :func:`navigate`.
        gravity_every: steps per gravitation update (default: about 0.1 s), as in
            :func:`navigate` (capped at the run's N steps there, so a run shorter than one
            interval is held back until its end).
        chunk_steps: steps per call of the thrust integration (every call has this size, the
            last one padded with zeros after its real steps: one compilation); the low-rate
            stage takes whole intervals, at least ``chunk_steps``, per call.
        method: the chain's method for :func:`dqnav.integrate`.
        stats: a dict filled with ``steps``, ``dropped_rows``, ``calls`` (thrust
            integrations) and ``max_buffer_steps`` (the most step samples held at once).

    Yields:
        :class:`NavTrajectory` pieces: the first starts with the initial state (time 0),
        each later one continues where the previous ended (``time`` counts from the start
        of the run, i k dt for state i). Under ``jax.grad``/``jvp`` of a function consuming
        the generator the pieces are differentiable like :func:`navigate`'s result.

    The arguments are checked when it is called; each chunk as it is read. Precision as
    for :func:`navigate` (positions carried relative to the start point, no rounding at
    |r| accumulating from chunk to chunk; float32 output ECEF rounded to half an ulp of
    |r|, ≈ 0.4 m at most).
    """
    earth, dt, k, hist = check_run(algorithm, x0, earth, dt)
    chunk_steps = check_int(chunk_steps, "chunk_steps", minimum=1)
    H = k * dt
    m_run = gravity_steps(gravity_every, H)
    chunk_steps = int(chunk_steps)
    seg_steps = m_run * max(-(-chunk_steps // m_run), -(-2 // m_run))  # whole intervals, ≥ 2
    stats = {} if stats is None else stats
    stats.update(steps=0, dropped_rows=0, calls=0, max_buffer_steps=0)

    integrate_call = _integrate_call.bind(algorithm, dt=dt, method=resolve_method(method))

    run = _Run(earth, H, k, hist, m_run, seg_steps, chunk_steps, integrate_call, stats)
    run.sensor_errors = sensor_errors
    return _pieces(run, chunks, x0, dt)


def _pieces(run, chunks, x0, dt):
    """The generator behind :func:`navigate_chunks`."""
    for item in chunks:
        dtheta, dv = _pair(item)
        dtheta, dv = check_increments(dtheta, dv, run.dtype)
        if run.dtype is None:
            run.start(dtheta, dv, x0, dt)
        yield from run.push(dtheta, dv)
    yield from run.finish()


def _start(dtheta, dv, x0, dt, batch, earth):
    """θ at the start (real, dual), the start point and the low-rate recurrence's carry: the
    arithmetic of :func:`navigate`'s, one compiled program (eagerly some twenty
    one-operation programs, each loaded from the CLI's compilation cache at ~10 ms)."""
    _, _, r0, v0, q0 = prepare(dtheta, dv, x0, None, dt, batch)
    theta = DualQuaternion.from_attitude_velocity(q0, jnp.zeros_like(r0))
    # positions are carried relative to the start point (float32: no rounding at |r0|); at
    # x0's own batch shape, so that the reference drift is formed once per start point
    return theta.real, theta.dual, start_point(x0, dtheta.dtype), inertial_start(earth, r0, v0)


_start_jit = jax.jit(_start, static_argnums=(3, 4, 5))


class _Run:
    """The state carried across chunks by :func:`navigate_chunks` (its loop, in pieces)."""

    def __init__(self, earth, H, k, hist, m_run, seg_steps, chunk_steps, integrate_call, stats):
        self.earth, self.H, self.k, self.hist = earth, H, k, hist
        self.m_run, self.seg_steps, self.chunk_steps = m_run, seg_steps, chunk_steps
        self.integrate_call, self.stats = integrate_call, stats
        self.dtype = None

    def start(self, dtheta, dv, x0, dt):
        """The batch, dtype and initial state from the first chunk and x0."""
        self.dtype = dtheta.dtype
        self.batch = broadcast_batch({"increments": dtheta.shape[:-2], "x0": x0.shape})
        self.real, self.dual, self.r0, self.carry = _start_jit(
            dtheta[..., :0, :], dv[..., :0, :], x0, dt, self.batch, self.earth
        )
        self.rows_p = np.zeros((*self.batch, 0, 3), self.dtype)  # rows not yet integrated
        self.rows_b = self.rows_p  # (the first `hist` of them past data)
        self.W = np.zeros((*self.batch, 0, 3), self.dtype)  # samples wb0 … of W, Λ
        self.Lam = np.zeros((*self.batch, 0, 4), self.dtype)
        self.wb0 = 0
        self.s = 0  # next step for the low-rate stage

    def push(self, dtheta, dv):
        shape = (*self.batch, dtheta.shape[-2], 3)
        try:
            bcast = jnp.broadcast_to if _traced(dtheta, dv) else np.broadcast_to
            dtheta, dv = bcast(_host(dtheta), shape), bcast(_host(dv), shape)
        except ValueError:
            raise ValueError(
                f"every chunk's batch shape must broadcast to the first's {self.batch}, got "
                f"{tuple(dtheta.shape[:-2])}"
            ) from None
        self.rows_p = _join(self.rows_p, dtheta)
        self.rows_b = _join(self.rows_b, dv)
        full = self.hist + self.k * self.chunk_steps
        while self.rows_p.shape[-2] >= full:
            self._integrate(self.chunk_steps)
            yield from self._low_rate(last=False)

    def finish(self):
        if self.dtype is None:
            raise TooFewIncrements("chunks yielded no increments: navigate needs history + k rows")
        n_left = (self.rows_p.shape[-2] - self.hist) // self.k
        if n_left > 0:
            self._integrate(n_left)
        self.stats["dropped_rows"] = self.rows_p.shape[-2] - self.hist
        n = self.wb0 + self.W.shape[-2] - 1  # N: the run's steps
        if n < 1:
            raise TooFewIncrements(
                f"{self.rows_p.shape[-2]} increment rows: the algorithm needs history + k = "
                f"{self.hist} + {self.k} for one step"
            )
        yield from self._low_rate(last=True)

    def _integrate(self, n_steps):
        """Integrate the next n_steps whole steps (in a call of chunk_steps steps)."""
        k, hist = self.k, self.hist
        used = hist + k * n_steps
        pad = [(0, 0)] * len(self.batch) + [(0, k * (self.chunk_steps - n_steps)), (0, 0)]
        p = _pad(self.rows_p[..., :used, :], pad)
        b = _pad(self.rows_b[..., :used, :], pad)
        Lam, W, real, dual = self.integrate_call(p, b, self.sensor_errors, self.real, self.dual)
        self.stats["calls"] += 1
        self.stats["steps"] += n_steps
        Lam, W, real, dual = (_host(x) for x in (Lam, W, real, dual))
        self.real, self.dual = real[..., n_steps, :], dual[..., n_steps, :]
        first = self.W.shape[-2] == 0  # the run's sample 0 joins the buffer
        self.W = _join(self.W, W[..., 1 - first : n_steps + 1, :])
        self.Lam = _join(self.Lam, Lam[..., 1 - first : n_steps + 1, :])
        self.rows_p = self.rows_p[..., k * n_steps :, :]
        self.rows_b = self.rows_b[..., k * n_steps :, :]
        self.stats["max_buffer_steps"] = max(self.stats["max_buffer_steps"], self.W.shape[-2])

    def _low_rate(self, last):
        """Yield the pieces of the whole intervals that the buffered samples allow."""
        n_seen = self.wb0 + self.W.shape[-2] - 1
        while True:
            first = self.s == 0
            if last:
                m = min(self.m_run, n_seen) if first else self.m_run
                S = n_seen - self.s
            else:
                m, S = self.m_run, self.seg_steps
                if self.s + S + 1 > n_seen:
                    return
            if S <= 0:
                return
            lo = 0 if first else self.s - 2
            hi = n_seen if last else self.s + S + 1
            a, b = lo - self.wb0, hi + 1 - self.wb0
            static = (self.earth, self.H, m, first, last)
            out, self.carry = _segment_jit(
                static,
                self.r0,
                self.W[..., a:b, :],
                self.Lam[..., a:b, :],
                self.carry,
                jnp.asarray(self.s // m),
                jnp.asarray(self.s),
            )
            self.s += S
            keep = self.s - 2 - self.wb0  # the next window starts two samples back
            self.W, self.Lam, self.wb0 = self.W[..., keep:, :], self.Lam[..., keep:, :], self.s - 2
            yield NavTrajectory(*out, self.earth)
            if last:
                return


# The buffers live on the host as NumPy arrays (their lengths vary from call to call: as JAX
# arrays every new length would compile its slices anew); under grad/jvp (tracers) they stay
# JAX values so that derivatives flow through.
def _traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _host(x):
    return x if _traced(x) else np.asarray(x)


def _join(a, b):
    """a and b joined along the rows axis (-2)."""
    if _traced(a, b):
        return jnp.concatenate([a, b], axis=-2)
    return np.concatenate([np.asarray(a), np.asarray(b)], axis=-2)


def _pad(x, pad):
    return jnp.pad(x, pad) if _traced(x) else np.pad(np.asarray(x), pad)


def _pair(item):
    try:
        dtheta, dv = item
    except (TypeError, ValueError):
        raise TypeError(
            "chunks must yield (dtheta, dv) pairs of increment arrays (..., n, 3), got "
            f"{type(item).__name__}"
        ) from None
    return dtheta, dv
