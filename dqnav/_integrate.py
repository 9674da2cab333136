"""The strapdown update (2.8)–(2.9) as a chain of biquaternion products.

Flow: increments p, b (..., n, 3) → windows of history + k rows per step → dual rotation vector
Φ = (φ, φ°) by the transferred algorithm (2.3) → ϑ = exp_dual(Φ) = λ + s m (SPEC.md §3) →
θ_{N+1} = θ_N ∘ ϑ_{N+1}. Written out, the last product is (2.8)–(2.9):
Λ_{N+1} = Λ_N ∘ λ, W_{E,N+1} = vect(λ̄ ∘ W_{E,N} ∘ λ + 2 λ̄ ∘ m),
W_{I,N+1} = vect(W_{I,N} + Λ_N ∘ 2 m ∘ λ̄ ∘ Λ̄_N).

Everything before the chain is independent per step and runs vectorised over all steps; only
the products are sequential. The product is associative, so ``method="associative"`` computes
the same chain with ``lax.associative_scan`` (parallel in time).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import _fused
from ._checks import check_finite, check_last_axis, is_concrete
from ._coning import Bilinear
from ._dual_quaternion import DualQuaternion, exp_dual

__all__ = ["Trajectory", "integrate", "step_windows", "step_rotation_vectors", "step_factors"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """States θ_0 … θ_N of an integration.

    Attributes:
        theta: DualQuaternion of batch shape (..., N + 1).
    """

    theta: DualQuaternion

    @property
    def attitude(self) -> jax.Array:
        """Λ_0 … Λ_N, (..., N + 1, 4)."""
        return self.theta.real

    @property
    def velocity_E(self) -> jax.Array:
        """W_E at each step boundary (1.4), (..., N + 1, 3)."""
        return self.theta.velocity_E()

    @property
    def velocity_I(self) -> jax.Array:
        """W_I at each step boundary (1.4), (..., N + 1, 3)."""
        return self.theta.velocity_I()

    @property
    def final(self) -> DualQuaternion:
        """θ_N, batch shape (...)."""
        return self.theta[..., -1]

    def __len__(self) -> int:
        return self.theta.shape[-1]


def _steps(algorithm, n: int) -> int:
    k, history = algorithm.k, algorithm.history
    if n < history + k:
        raise ValueError(
            f"too few increments: the algorithm needs history + k = {history} + {k} = "
            f"{history + k} sub-intervals for one step, got n = {n}"
        )
    if (n - history) % k:
        raise ValueError(
            f"n - history = {n} - {history} = {n - history} increments is not a multiple of "
            f"k = {k}: supply history + N*k rows (the first history rows are past data)"
        )
    return (n - history) // k


def _check_increments(p, b):
    p = check_last_axis(p, 3, "p (gyro increments)")
    b = check_last_axis(b, 3, "b (accelerometer increments)")
    if p.ndim < 2:
        raise ValueError(f"p must have shape (..., n, 3), got {tuple(p.shape)}")
    if p.shape != b.shape:
        raise ValueError(
            f"gyro and accelerometer increments must have the same shape, got p "
            f"{tuple(p.shape)} and b {tuple(b.shape)}"
        )
    if p.dtype != b.dtype:
        raise ValueError(f"p and b must have the same dtype, got {p.dtype} and {b.dtype}")
    check_finite(p, "p (gyro increments)")
    check_finite(b, "b (accelerometer increments)")
    return p, b


def initial_state(theta0, batch, dtype) -> DualQuaternion:
    """θ₀ broadcast to the increments' batch shape (identity when None), checked finite."""
    if theta0 is None:
        return DualQuaternion.identity(batch, dtype)
    if not isinstance(theta0, DualQuaternion):
        raise TypeError(f"theta0 must be a DualQuaternion, got {type(theta0).__name__}")
    try:
        shape = jnp.broadcast_shapes(theta0.shape, batch)
    except ValueError:
        raise ValueError(
            f"theta0 batch shape {theta0.shape} does not broadcast with the increments' "
            f"batch shape {batch}"
        ) from None
    if shape != batch:
        raise ValueError(
            f"theta0 batch shape {theta0.shape} is larger than the increments' batch shape {batch}"
        )
    theta0 = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (*batch, 4)).astype(dtype), theta0
    )
    if is_concrete(theta0.real) and is_concrete(theta0.dual):
        check_finite(theta0.real, "theta0.real")
        check_finite(theta0.dual, "theta0.dual")
    return theta0


def step_windows(x, k: int, history: int):
    """Windows (..., N, history + k, 3) of increments x (..., history + N k, 3)."""
    n = x.shape[-2]
    N = (n - history) // k
    W = history + k
    idx = np.arange(N)[:, None] * k + np.arange(W)[None, :]
    return x[..., idx, :]


def step_rotation_vectors(algorithm, p, b):
    """Dual rotation vector (φ, φ°) of every step, each (..., N, 3)."""
    p, b = _check_increments(p, b)
    _steps(algorithm, p.shape[-2])
    return algorithm.dual_rotation_vector(
        step_windows(p, algorithm.k, algorithm.history),
        step_windows(b, algorithm.k, algorithm.history),
    )


def step_factors(algorithm, p, b) -> DualQuaternion:
    """ϑ = exp_dual(Φ) of every step, batch shape (..., N)."""
    return exp_dual(*step_rotation_vectors(algorithm, p, b))


def _chain_scan(
    theta0: DualQuaternion, factors: DualQuaternion, renormalize: bool, checkpoint_every: int | None
) -> DualQuaternion:
    """θ_i = θ_{i-1} ∘ ϑ_i sequentially; factors have the step axis first."""

    def body(theta, f):
        new = theta @ f
        if renormalize:
            new = new.normalize()
        return new, new

    body = jax.checkpoint(body)
    N = factors.shape[0]
    if checkpoint_every is None or checkpoint_every >= N:
        _, states = jax.lax.scan(body, theta0, factors)
        return states

    # Two-level (√N-style) checkpointing: only block boundaries are stored for the backward pass.
    K = int(checkpoint_every)
    blocks = -(-N // K)
    pad = blocks * K - N
    ident = DualQuaternion.identity(factors.shape[1:], factors.dtype)
    padded = jax.tree_util.tree_map(
        lambda f, e: jnp.concatenate([f, jnp.broadcast_to(e, (pad, *e.shape))], axis=0),
        factors,
        ident,
    )
    blocked = jax.tree_util.tree_map(lambda f: f.reshape(blocks, K, *f.shape[1:]), padded)

    @jax.checkpoint
    def block(theta, fs):
        return jax.lax.scan(body, theta, fs)

    _, states = jax.lax.scan(block, theta0, blocked)
    states = jax.tree_util.tree_map(lambda s: s.reshape(blocks * K, *s.shape[2:])[:N], states)
    return states


def _chain_associative(
    theta0: DualQuaternion, factors: DualQuaternion, renormalize: bool
) -> DualQuaternion:
    """All prefix products ϑ_1 ∘ … ∘ ϑ_i by a parallel associative scan (step axis first)."""
    prefix = jax.lax.associative_scan(lambda a, b: a @ b, factors, axis=0)
    states = jax.tree_util.tree_map(lambda x: x, theta0[None]) @ prefix
    return states.normalize() if renormalize else states


def integrate(
    algorithm,
    p,
    b,
    theta0: DualQuaternion | None = None,
    *,
    method: str = "scan",
    renormalize: bool = True,
    checkpoint_every: int | None = None,
    fused: bool = True,
    unroll: int | None = None,
    chunk: int | None = None,
    states: str = "all",
    one_scan: bool = False,
    block: int | None = 16,
) -> Trajectory:
    """Integrate gyro and accelerometer increments with a (transferred) coning algorithm.

    Args:
        algorithm: an object with static ``k``, ``history`` and
            ``dual_rotation_vector(p_window, b_window) -> (phi, phi0)`` (e.g. ``dqnav.lebedev``).
        p, b: gyro and accelerometer increments (..., n, 3), n = history + N k; the first
            ``history`` rows are past data for the first step.
        theta0: initial state (batch shape broadcastable to (...)); identity when None.
        method: ``"scan"`` (sequential ``lax.scan``), ``"associative"``
            (``lax.associative_scan``, parallel in time) or ``"chunked"`` (a two-level
            parallel prefix: all chunks of ``chunk`` steps scanned at once, then a short scan
            across chunks; the fastest for one long trajectory). Same result to rounding.
        renormalize: project each state onto the unit biquaternions (default True).
        checkpoint_every: for ``"scan"``, store states for the backward pass only every this
            many steps (two-level checkpointing; bounded memory for very long runs).
        fused: compute on the eight biquaternion components as separate arrays with the step
            axis first (default; fast). ``False`` runs the reference path built from
            :class:`DualQuaternion` products; both give the same result to rounding.
        unroll: steps per loop iteration of the sequential scans (fused path only; default
            1, measured fastest on XLA:CPU).
        chunk: steps per chunk for ``method="chunked"`` (default about N / 512, a divisor
            of N where one is near, on the blocked path; about √(16 N) otherwise).
        states: ``"all"`` (default) returns θ_0 … θ_N; ``"final"`` returns θ_N only, as a
            :class:`Trajectory` of batch shape (..., 1) whose ``.final`` equals that of the
            full result. It skips writing and transposing the (..., N + 1) output, which is
            most of the memory traffic when only the end state is evaluated.

        one_scan: with ``fused=True``, ``method="scan"`` and a :class:`~dqnav.Bilinear`
            algorithm, run the whole step (Φ, ϑ and the product) inside one ``lax.scan`` on
            step-major slabs of the increments (:func:`dqnav._fused.scan_bilinear`) instead
            of the blocked kernel. Derivatives are those of the two-stage path. Ignored
            otherwise.
        block: steps per iteration of the blocked kernel (:func:`dqnav._fused.blocked_bilinear`),
            the default path for a :class:`~dqnav.Bilinear` algorithm with ``method="scan"``
            or ``"chunked"``: each iteration slices ``block`` steps of every trajectory's
            increments, computes their factors in cache and runs the chain over them, writing
            states straight into the (..., N + 1, 4) output. Reverse-mode derivatives
            (``jax.grad``, ``jax.vjp``) come from its blocked adjoint (a ``custom_vjp``,
            equal to autodiff to rounding, memory bounded without ``checkpoint_every``);
            forward mode (``jax.jvp``, ``jax.jacfwd``) is not defined there. ``block=None``
            selects the two-stage path (all factors first, then the chain), equal to
            rounding and differentiable in both modes.

    Returns:
        A :class:`Trajectory` with states of batch shape (..., N + 1), or (..., 1) with
        ``states="final"``.
    """
    p, b = _check_increments(p, b)
    _steps(algorithm, p.shape[-2])
    theta0 = initial_state(theta0, p.shape[:-2], p.dtype)

    if method not in ("scan", "associative", "chunked"):
        raise ValueError(f"method must be 'scan', 'associative' or 'chunked', got {method!r}")
    if checkpoint_every is not None and method != "scan":
        raise ValueError("checkpoint_every applies to method='scan' only")
    if checkpoint_every is not None and (
        not isinstance(checkpoint_every, (int, np.integer)) or checkpoint_every < 1
    ):
        raise ValueError(f"checkpoint_every must be a positive int, got {checkpoint_every!r}")
    if unroll is not None and (not isinstance(unroll, (int, np.integer)) or unroll < 1):
        raise ValueError(f"unroll must be a positive int, got {unroll!r}")
    if chunk is not None and (not isinstance(chunk, (int, np.integer)) or chunk < 1):
        raise ValueError(f"chunk must be a positive int, got {chunk!r}")
    if states not in ("all", "final"):
        raise ValueError(f"states must be 'all' or 'final', got {states!r}")
    if block is not None and (
        isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1
    ):
        raise ValueError(f"block must be a positive int or None, got {block!r}")
    if fused:
        return _integrate_fused(
            algorithm,
            p,
            b,
            theta0,
            method,
            renormalize,
            checkpoint_every,
            unroll,
            chunk,
            states,
            bool(one_scan),
            None if block is None else int(block),
        )
    if method == "chunked":
        raise ValueError("method='chunked' is implemented on the fused path only (fused=True)")
    states_opt = states

    # Recomputed in the backward pass rather than stored: only p, b are kept.
    factors = jax.checkpoint(lambda p_, b_: step_factors(algorithm, p_, b_))(p, b)
    factors = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -2, 0), factors)  # (N, ..., 4)
    if method == "scan":
        states = _chain_scan(theta0, factors, renormalize, checkpoint_every)
    else:
        states = _chain_associative(theta0, factors, renormalize)
    states = jax.tree_util.tree_map(
        lambda s0, s: jnp.concatenate([s0[None], s], axis=0), theta0, states
    )
    states = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -2), states)
    if states_opt == "final":
        states = jax.tree_util.tree_map(lambda x: x[..., -1:, :], states)
    return Trajectory(states)


def _integrate_fused(
    algorithm,
    p,
    b,
    theta0,
    method,
    renormalize,
    checkpoint_every,
    unroll,
    chunk,
    states,
    one_scan,
    block,
):
    """The same chain on eight component arrays (N, ...): see :mod:`dqnav._fused`."""
    if unroll is None:
        unroll = 1  # XLA:CPU measured slower and far slower to compile with unrolling
    N = (p.shape[-2] - algorithm.history) // algorithm.k
    if chunk is None:
        if block is not None and type(algorithm) is Bilinear:
            chunk = _default_chunk(N)
        else:
            chunk = max(1, int(round((16 * N) ** 0.5)))
    options = (
        method,
        bool(renormalize),
        checkpoint_every,
        int(unroll),
        int(chunk),
        states,
        one_scan,
        block,
    )
    leaves = jax.tree_util.tree_leaves(algorithm)
    if all(isinstance(x, (jax.Array, np.ndarray)) for x in leaves):
        # A pytree of arrays (e.g. Bilinear): compiled once per shape, also when called eagerly.
        return _fused_core_jit(algorithm, p, b, theta0, options)
    return _fused_core(algorithm, p, b, theta0, options)


def _default_chunk(N: int) -> int:
    """Steps per chunk for the blocked ``method="chunked"``: about N / 512, dividing N if it can.

    The blocked kernel vectorises over (batch × chunks): a few hundred chunks keep its vectors
    wide, and the sequential pass over the chunk totals stays short. A chunk length that
    divides N lets the chunks be a reshape of the increments; otherwise the last N mod chunk
    steps are integrated separately from a slice, which XLA:CPU runs about 1.5× slower.
    """
    target = max(1, -(-N // 512))
    for d in range(0, target // 2 + 1):  # the nearest divisor within a factor of about 2
        for L in (target - d, target + d):
            if 1 <= L <= N and N % L == 0:
                return L
    return target


def _fused_core(algorithm, p, b, theta0, options):
    method, renormalize, checkpoint_every, unroll, chunk, which, one_scan, block = options
    t0 = tuple(theta0.real[..., i] for i in range(4)) + tuple(theta0.dual[..., i] for i in range(4))
    if block is not None and type(algorithm) is Bilinear and method in ("scan", "chunked"):
        if not (one_scan and method == "scan"):
            out = _blocked(algorithm, p, b, t0, options)
            if which == "final":
                return _final_trajectory(out)
            return Trajectory(DualQuaternion(*out))
    return _unblocked(algorithm, p, b, t0, options)


def _blocked(algorithm, p, b, t0, options):
    """The blocked kernels (:func:`dqnav._fused.blocked_bilinear`, with its own adjoint).

    Returns (real, dual) arrays (..., N + 1, 4), or θ_N as an 8-tuple with ``states="final"``.
    """
    method, renormalize, _, _, chunk, which, _, block = options
    if method == "scan":
        return _fused.blocked_bilinear(algorithm, p, b, t0, renormalize, block, which == "final")
    return _fused.chunked_bilinear(algorithm, p, b, t0, renormalize, block, chunk, which == "final")


def _unblocked(algorithm, p, b, t0, options):
    method, renormalize, checkpoint_every, unroll, chunk, which, one_scan, _ = options
    if one_scan and method == "scan" and type(algorithm) is Bilinear:
        out = _one_scan(algorithm, p, b, t0, (renormalize, checkpoint_every, unroll, which))
        if which == "final":
            return _final_trajectory(out)
        return _full_trajectory(t0, out)

    factors = _factors(algorithm, p, b)
    if method == "scan":
        states = _fused.chain_scan(
            t0, factors, renormalize, checkpoint_every, unroll, which == "final"
        )
        if which == "final":
            return _final_trajectory(states)
    elif method == "associative":
        states = _fused.chain_associative(t0, factors, renormalize)
    else:
        states = _fused.chain_chunked(t0, factors, renormalize, chunk, unroll)
    if which == "final":
        return _final_trajectory(tuple(s[-1] for s in states))
    return _full_trajectory(t0, states)


def _factors(algorithm, p, b):
    """ϑ of every step, 8 arrays (N, ...), vectorised over all steps."""

    def factors_of(p_, b_):
        return _fused.exp_dual(*_fused.rotation_vectors(algorithm, p_, b_))

    # Recomputed in the backward pass rather than stored: only p, b are kept.
    return jax.checkpoint(factors_of)(p, b)


def _two_stage(algorithm, p, b, t0, opts):
    """All factors vectorised over the steps, then the chain: the derivative of _one_scan."""
    renormalize, checkpoint_every, unroll, which = opts
    states = _fused.chain_scan(t0, _factors(algorithm, p, b), renormalize, checkpoint_every, unroll)
    return tuple(s[-1] for s in states) if which == "final" else states


@functools.partial(jax.custom_jvp, nondiff_argnums=(4,))
def _one_scan(algorithm, p, b, t0, opts):
    """The states by :func:`dqnav._fused.scan_bilinear` (one scan doing the whole step).

    Its derivative is that of :func:`_two_stage`, the same function computed in two stages:
    differentiated, the per-step map runs vectorised over all steps (large fused loops, much
    faster on XLA:CPU than its derivative inside the scan body), only the chain is sequential.
    """
    renormalize, checkpoint_every, unroll, which = opts
    return _fused.scan_bilinear(
        algorithm, p, b, t0, renormalize, checkpoint_every, unroll, which == "final"
    )


@_one_scan.defjvp
def _one_scan_jvp(opts, primals, tangents):
    return jax.jvp(lambda *a: _two_stage(*a, opts), primals, tangents)


def _final_trajectory(theta):
    """Trajectory of batch shape (..., 1) holding θ_N from an 8-tuple of (...) arrays."""
    real = jnp.stack(theta[:4], axis=-1)[..., None, :]
    dual = jnp.stack(theta[4:], axis=-1)[..., None, :]
    return Trajectory(DualQuaternion(real, dual))


def _full_trajectory(t0, states):
    """Trajectory (..., N + 1) from θ_0 and the states θ_1 … θ_N (8-tuples, step axis first)."""
    full = [jnp.concatenate([s0[None], s], axis=0) for s0, s in zip(t0, states, strict=True)]
    real = jnp.moveaxis(jnp.stack(full[:4], axis=-1), 0, -2)
    dual = jnp.moveaxis(jnp.stack(full[4:], axis=-1), 0, -2)
    return Trajectory(DualQuaternion(real, dual))


_fused_core_jit = jax.jit(_fused_core, static_argnames=("options",))
