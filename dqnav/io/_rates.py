"""Rate samples → increments (2.1): p_j = ∫ ω dt, b_j = ∫ a dt over [t_{j-1}, t_j].

Rules (``rule=``), for samples ω(t_0) … ω(t_{n-1}) at their times:

- ``"cubic"`` (default): the integral over [t_{j-1}, t_j] of the cubic through the four
  samples t_{j-2} … t_{j+1} (one-sided at the two ends: t_0 … t_3 for the first interval,
  t_{n-4} … t_{n-1} for the last). Exact for rates that are cubic polynomials in t; for
  smooth rates the error of each increment is O(h⁵), so the increments' error adds O(h⁴) to a
  fixed-time integration. Uniform spacing gives h (−ω_{j-2} + 13 ω_{j-1} + 13 ω_j − ω_{j+1})
  / 24. Irregular spacing is handled exactly (the weights use the actual times).
- ``"trapezoid"``: h (ω_{j-1} + ω_j) / 2, exact for linear rates, O(h³) per increment.
- ``"rectangular"``: h ω_j, exact when each sample is the mean rate over the interval that
  ends at it (as many IMUs output), otherwise O(h²) per increment.

n samples give n − 1 increment rows, row j at the end time t_j; the initial state applies at
t_0, the first sample.
"""

from __future__ import annotations

import numpy as np

from ._errors import LogError
from ._log import ImuLog

__all__ = ["RULES", "increments_from_rates", "RateConverter"]

RULES = ("cubic", "trapezoid", "rectangular")


def _cubic_weights(nodes, a, b):
    """Weights (m, 4) with ∫_a^b P = Σ w_k f(x_k) for the cubic P through nodes (m, 4)."""
    u = nodes - a[:, None]  # local coordinates, interval [0, h]
    h = b - a
    cols = [u[:, k] for k in range(4)]
    w = np.empty_like(u)
    for k in range(4):
        r1, r2, r3 = (cols[i] for i in range(4) if i != k)  # the roots of L_k
        e1 = (r1 + r2) + r3
        e2 = r1 * r2 + r1 * r3 + r2 * r3
        e3 = (r1 * r2) * r3
        integral = h**4 / 4 - e1 * h**3 / 3 + e2 * h**2 / 2 - e3 * h
        denom = ((cols[k] - r1) * (cols[k] - r2)) * (cols[k] - r3)
        w[:, k] = integral / denom
    return w


def _intervals(t, xs, rule, j0, j1, first, last):
    """Increments over intervals j0 … j1 - 1 (interval j = [t[j-1], t[j]]) of each buffer x
    of ``xs`` (the rule's weights formed once for all of them)."""
    j = np.arange(j0, j1)
    dt = t[j] - t[j - 1]
    if rule == "rectangular":
        return [x[j] * dt[:, None] for x in xs]
    if rule == "trapezoid":
        return [0.5 * (x[j - 1] + x[j]) * dt[:, None] for x in xs]
    lo = j - 2
    if first:
        lo = np.maximum(lo, 0)
    if last:
        lo = np.minimum(lo, len(t) - 4)
    idx = lo[:, None] + np.arange(4)
    w = _cubic_weights(t[idx], t[j - 1], t[j])
    return [np.einsum("mk,mkc->mc", w, x[idx]) for x in xs]


class RateConverter:
    """Streaming rates → increments: push consecutive chunks, get the finished increments.

    The increments equal those of :func:`increments_from_rates` on the whole log, whatever
    the chunk boundaries: the cubic rule keeps the last samples it still needs.
    """

    def __init__(self, rule: str = "cubic"):
        if rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
        self.rule = rule
        self._tail = None
        self._first = True
        self.t0 = None

    def push(self, log: ImuLog, final: bool = False) -> ImuLog:
        if log.kind != "rate":
            raise ValueError(f"RateConverter takes a rate log, got kind {log.kind!r}")
        from ._log import concatenate

        buf = log if self._tail is None else concatenate([self._tail, log])
        if self.t0 is None and len(buf):
            self.t0 = float(buf.time[0])
        m = len(buf)
        cubic = self.rule == "cubic"
        need = 4 if cubic else 2
        if final and m < need and self._first:
            raise LogError(
                log.path, None, f"{m} samples: the {self.rule} rule needs at least {need}"
            )
        if not final and m < need + 1:
            self._tail = buf
            return self._empty(buf)
        j0 = 1 if (self._first or not cubic) else 2
        j1 = m if (final or not cubic) else m - 1
        t = buf.time
        p, b = _intervals(t, (buf.gyro, buf.accel), self.rule, j0, j1, self._first, final)
        out = ImuLog(
            time=t[j0:j1],
            gyro=p,
            accel=b,
            kind="increment",
            dt=t[j0:j1] - t[j0 - 1 : j1 - 1],
            lines=buf.lines[j0:j1],
            path=buf.path,
            unit=buf.unit,
        )
        self._tail = buf.slice(j1 - 2 if cubic else j1 - 1)
        self._first = False
        return out

    @staticmethod
    def _empty(buf):
        z = np.zeros((0, 3))
        return ImuLog(
            np.zeros(0), z, z, "increment", np.zeros(0), np.zeros(0, np.int64), buf.path, buf.unit
        )


def increments_from_rates(time, gyro, accel, rule: str = "cubic"):
    """Increments (2.1) from rate samples, by ``rule`` (see the module docstring).

    Args:
        time: (n,) strictly increasing sample times [s].
        gyro: (n, 3) angular rate ω [rad/s]; accel: (n, 3) specific force a [m/s²].
        rule: ``"cubic"`` (default, O(h⁵) per increment), ``"trapezoid"``, ``"rectangular"``.

    Returns:
        (t_end, dtheta, dv): (n − 1,) end times t_1 … t_{n-1} and the (n − 1, 3) gyro and
        accelerometer increments [rad, m/s] over [t_{j-1}, t_j]; the integration starts at
        time[0].
    """
    time = np.asarray(time, dtype=np.float64)
    gyro = np.asarray(gyro, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64)
    if time.ndim != 1:
        raise ValueError(f"time must have shape (n,), got {time.shape}")
    if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
        raise ValueError("time must be finite and strictly increasing")
    log = ImuLog(time, gyro, accel, "rate", path="<arrays>", unit="row")
    out = RateConverter(rule).push(log, final=True)
    return out.time, out.gyro, out.accel
