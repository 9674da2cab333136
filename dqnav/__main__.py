"""``python -m dqnav``: integrate a built-in coning-and-sculling motion and print an accuracy table.

For each algorithm and step count, the gyro and accelerometer increments (2.1) of the motion
are integrated with the transferred algorithm (2.3) and the update (2.8)–(2.9); the final
attitude and apparent velocity are compared with the motion's exact closed-form state.
"""

from __future__ import annotations

import argparse
import math
import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from . import _coning, _increments, _integrate, _quaternion, motions  # noqa: E402

DEFAULT_ALGORITHMS = {
    "uncompensated k=1": lambda: _coning.uncompensated(1),
    "lebedev k=1 (1,0,0,-1)": lambda: _coning.lebedev(1, 1, 0, 0, -1),
    "lebedev k=2 (1,0,2,1)": lambda: _coning.lebedev(2, 1, 0, 2, 1),
    "lebedev k=3 (1,0,3,2)": lambda: _coning.lebedev(3, 1, 0, 3, 2),
}


_integrate_jit = jax.jit(_integrate.integrate)


def accuracy_table(motion, duration: float, steps_list, algorithms=None, dtype=jnp.float64):
    """Rows (name, N, H, attitude error [rad], W_I error, W_E error) for each algorithm and N."""
    algorithms = algorithms or {name: make() for name, make in DEFAULT_ALGORITHMS.items()}
    exact = motion.theta(duration)
    rows = []
    for name, alg in algorithms.items():
        for N in steps_list:
            H = duration / N
            h = H / alg.k
            n = alg.history + N * alg.k
            p, b = _increments.increments(motion.omega, motion.accel, -alg.history * h, h, n)
            traj = _integrate_jit(alg, p.astype(dtype), b.astype(dtype))
            fin = traj.final
            dq = _quaternion.qmul(_quaternion.qconj(exact.real.astype(dtype)), fin.real)
            att = float(jnp.linalg.norm(_quaternion.log_rotation(dq)))
            wi = float(jnp.linalg.norm(fin.velocity_I() - exact.velocity_I().astype(dtype)))
            we = float(jnp.linalg.norm(fin.velocity_E() - exact.velocity_E().astype(dtype)))
            rows.append((name, N, H, att, wi, we))
    return rows


def format_table(rows) -> str:
    head = (
        f"{'algorithm':<24} {'N':>6} {'H [s]':>9} {'attitude [rad]':>15} "
        f"{'|dW_I| [m/s]':>13} {'|dW_E| [m/s]':>13} {'order':>6}"
    )
    lines = [head, "-" * len(head)]
    prev = {}
    for name, N, H, att, wi, we in rows:
        order = ""
        if name in prev and prev[name][1] > 0 and att > 0:
            order = f"{math.log(prev[name][1] / att) / math.log(prev[name][0] / H):6.2f}"
        prev[name] = (H, att)
        lines.append(
            f"{name:<24} {N:>6d} {H:>9.2e} {att:>15.3e} {wi:>13.3e} {we:>13.3e} {order:>6}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m dqnav",
        description="Integrate a built-in coning-and-sculling motion with transferred "
        "coning/sculling algorithms and print their accuracy against the exact solution.",
    )
    parser.add_argument("--half-angle", type=float, default=0.1, help="coning half-angle [rad]")
    parser.add_argument("--frequency", type=float, default=1.0, help="coning frequency [Hz]")
    parser.add_argument("--accel", type=float, default=1.0, help="linear oscillation [m/s^2]")
    parser.add_argument("--duration", type=float, default=2.0, help="integration time [s]")
    parser.add_argument(
        "--steps",
        type=int,
        nargs="+",
        default=[50, 100, 200, 400],
        help="numbers of computation steps N",
    )
    parser.add_argument("--float32", action="store_true", help="integrate in float32")
    args = parser.parse_args(argv)
    if args.duration <= 0 or any(s <= 0 for s in args.steps):
        parser.error("duration and steps must be positive")

    Om = 2 * np.pi * args.frequency
    motion = motions.coning_sculling(args.half_angle, Om, args.accel, phase=0.3).relative(0.0)
    print(
        f"dqnav: coning half-angle {args.half_angle} rad at {args.frequency} Hz with a "
        f"{args.accel} m/s^2 linear oscillation, {args.duration} s, "
        f"{'float32' if args.float32 else 'float64'}"
    )
    print("errors of the final state against the exact closed-form solution\n")
    rows = accuracy_table(
        motion, args.duration, args.steps, dtype=jnp.float32 if args.float32 else jnp.float64
    )
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
