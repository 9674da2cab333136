"""How fast is the reverse gradient of a textbook linear Kalman filter of aided.run's size?

A reference point for experiments/benchmark_aided.py's gradient row: 24 states, one
3-dimensional measurement an epoch, the same third-order transition, trapezoidal Q_d, Joseph
update and Cholesky factor of the innovation covariance as dqnav.aided, 600 epochs, and no
navigation, no nominal-dependent Jacobians. Prints its forward time per epoch and the
gradient / forward and jvp / forward ratios of log L wrt a process-noise scale, the three
compiled ahead of time and timed alternately in one process (float64):

    python experiments/linear_kf_gradient.py
"""

import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

N, M, EPOCHS = 24, 3, 600


def main():
    rng = np.random.default_rng(0)
    F = jnp.asarray(rng.normal(size=(N, N)) * 0.01)
    H = jnp.asarray(rng.normal(size=(M, N)))
    Qb = jnp.asarray(np.diag(rng.uniform(0.5, 1, N)))
    R = jnp.eye(M) * 4.0
    ys = jnp.asarray(rng.normal(size=(EPOCHS, M)))

    def loglik(q):
        def epoch(c, y):
            x, P, ll = c
            A2 = F @ F
            Phi = jnp.eye(N) + F + 0.5 * A2 + A2 @ F / 6
            Q = q * Qb
            P = Phi @ P @ Phi.T + 0.5 * (Phi @ Q @ Phi.T + Q)
            P = 0.5 * (P + P.T)
            x = Phi @ x
            PHt = P @ H.T
            L = jnp.linalg.cholesky(H @ PHt + R)
            r = y - H @ x
            w = jax.scipy.linalg.solve_triangular(L, r, lower=True)
            K = jax.scipy.linalg.cho_solve((L, True), PHt.T).T
            x = x + K @ r
            U = jnp.eye(N) - K @ H
            P = U @ P @ U.T + K @ R @ K.T
            P = 0.5 * (P + P.T)
            ll = ll - 0.5 * (w @ w + 2 * jnp.sum(jnp.log(jnp.diagonal(L))))
            return (x, P, ll), None

        (_, _, ll), _ = jax.lax.scan(epoch, (jnp.zeros(N), jnp.eye(N), 0.0), ys)
        return ll

    q = jnp.asarray(1.0)
    fwd = jax.jit(loglik).lower(q).compile()
    grad = jax.jit(jax.grad(loglik)).lower(q).compile()
    tangent = jax.jit(lambda q: jax.jvp(loglik, (q,), (jnp.ones_like(q),))[1]).lower(q).compile()

    def best(f, reps=20):
        times = []
        for _ in range(reps):
            tic = time.perf_counter()
            jax.block_until_ready(f(q))
            times.append(time.perf_counter() - tic)
        return min(times)

    t = {"fwd": np.inf, "grad": np.inf, "jvp": np.inf}
    for _ in range(5):
        for name, f in (("fwd", fwd), ("grad", grad), ("jvp", tangent)):
            t[name] = min(t[name], best(f))
    print(
        f"linear Kalman filter, {N} states, {EPOCHS} epochs: forward {t['fwd'] * 1e3:.2f} ms "
        f"({t['fwd'] / EPOCHS * 1e6:.1f} µs an epoch); gradient / forward "
        f"{t['fwd'] / t['grad']:.3f}; jvp / forward {t['fwd'] / t['jvp']:.3f}"
    )


if __name__ == "__main__":
    main()
