"""Structure-of-arrays kernels behind :func:`dqnav.integrate` (the default, ``fused=True``).

The reference path keeps quaternions as (..., 4) arrays and builds every product from small
slices and concatenations. Here each of the eight components of a biquaternion is its own
array of shape (N, ...batch): the step axis leads, the batch axes stay contiguous, and every
operation is a plain elementwise expression that XLA fuses into a few loops vectorised over the
batch. The mathematics is unchanged (SPEC.md §2–§3):

- Φ = (φ, φ°) of the bilinear family, φ = Σ_current p + Σ_{a<b} (C_ab − C_ba) p_a × p_b, and its
  transference φ° = Σ_current b + Σ_{a<b} (C_ab − C_ba) (b_a × p_b + p_a × b_b) — the exact
  forward-mode derivative (2.6) of φ along b (the generic path computes it with ``jax.jvp``);
  any other algorithm object goes through its own ``dual_rotation_vector``;
- ϑ = λ + s m with λ₀ = cos(φ/2), λ_j = α φ_j, m₀ = −½ α d, m_j = α φ°_j − β d φ_j (SPEC.md §3),
  using the same series in |φ|² as :func:`dqnav.exp_rotation` below 1 rad²;
- θ_{i} = θ_{i−1} ∘ ϑ_i written out on components, then renormalised.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from ._coning import Bilinear
from ._quaternion import _COS_HALF, _EXP_SERIES_BELOW, _SINC_HALF, _conj_components, _series
from ._quaternion import _qmul_components as _qmul

__all__ = [
    "rotation_vectors",
    "exp_dual",
    "dqmul",
    "normalize",
    "chain_scan",
    "chain_associative",
    "chain_chunked",
    "scan_bilinear",
    "blocked_bilinear",
    "chunked_bilinear",
]

# β(x) = (sin(√x/2)/√x − ½ cos(√x/2)) / x = −2 d/dx [sin(√x/2)/√x]: the derivative series.
_BETA = tuple(-2.0 * (i + 1) * _SINC_HALF[i + 1] for i in range(len(_SINC_HALF) - 1))


def _cross(a, b):
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def _rows(x, k: int, W: int, N: int):
    """Window rows of x (n, ..., 3): rows[a][j] = x[a + i k, ..., j] for i < N, shape (N, ...)."""
    return [[x[a : a + (N - 1) * k + 1 : k, ..., j] for j in range(3)] for a in range(W)]


def rotation_vectors(algorithm, p, b):
    """(φ, φ°) of every step as two 3-tuples of arrays (N, ...) from p, b (..., n, 3)."""
    k, history = algorithm.k, algorithm.history
    W = history + k
    N = (p.shape[-2] - history) // k
    if type(algorithm) is Bilinear:
        pt = jnp.moveaxis(p, -2, 0)
        bt = jnp.moveaxis(b, -2, 0)
        P, B = _rows(pt, k, W, N), _rows(bt, k, W, N)
        C = jnp.asarray(algorithm.C).astype(p.dtype)
        return _bilinear_phi(C - C.T, k, history, P, B)
    from ._integrate import step_windows  # local: _integrate imports this module

    phi, phi0 = algorithm.dual_rotation_vector(
        step_windows(p, k, history), step_windows(b, k, history)
    )
    phi = jnp.moveaxis(phi, -2, 0)
    phi0 = jnp.moveaxis(phi0, -2, 0)
    return tuple(phi[..., j] for j in range(3)), tuple(phi0[..., j] for j in range(3))


def exp_dual(phi, phi0):
    """ϑ = exp_dual(Φ) as 8 component arrays (λ₀…λ₃, m₀…m₃), SPEC.md §3."""
    x = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    d = phi[0] * phi0[0] + phi[1] * phi0[1] + phi[2] * phi0[2]
    small = x < _EXP_SERIES_BELOW
    xs = jnp.where(small, x, jnp.zeros_like(x))
    series = (_series(xs, _COS_HALF), _series(xs, _SINC_HALF), _series(xs, _BETA))

    def mixed():
        xf = jnp.where(small, jnp.ones_like(x), x)
        n = jnp.sqrt(xf)
        ch = jnp.cos(0.5 * n)
        sf = jnp.sin(0.5 * n) / n
        return (
            jnp.where(small, series[0], ch),
            jnp.where(small, series[1], sf),
            jnp.where(small, series[2], (sf - 0.5 * ch) / xf),
        )

    # Steps of 1 rad or more are rare: the sines and cosines are computed only when present
    # (under vmap the cond becomes a select and both are computed, as before).
    c, alpha, beta = jax.lax.cond(jnp.all(small), lambda: series, mixed)
    bd = beta * d
    return (
        c,
        alpha * phi[0],
        alpha * phi[1],
        alpha * phi[2],
        -0.5 * alpha * d,
        alpha * phi0[0] - bd * phi[0],
        alpha * phi0[1] - bd * phi[1],
        alpha * phi0[2] - bd * phi[2],
    )


def dqmul(x, y):
    """Biquaternion product on 8-tuples: (Λ + sM)(Λ' + sM') = ΛΛ' + s(ΛM' + MΛ')."""
    r = _qmul(x[:4], y[:4])
    d1 = _qmul(x[:4], y[4:])
    d2 = _qmul(x[4:], y[:4])
    return (*r, *(u + v for u, v in zip(d1, d2, strict=True)))


def normalize(x):
    """|Λ| = 1 and Λ·M = 0 on an 8-tuple (as :meth:`DualQuaternion.normalize`)."""
    r, d = x[:4], x[4:]
    inv = 1.0 / jnp.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
    r = tuple(u * inv for u in r)
    d = tuple(u * inv for u in d)
    t = r[0] * d[0] + r[1] * d[1] + r[2] * d[2] + r[3] * d[3]
    return (*r, *(u - t * v for u, v in zip(d, r, strict=True)))


def _materialize(xs):
    """xs computed once into memory, not recomputed inside every consumer (exact: x / 1).

    XLA:CPU fuses a cheap elementwise producer (a transpose, a sum of products) into each of
    its consumers and recomputes it there; a division counts as expensive and is not
    duplicated. Dividing by a 1 that XLA cannot see at compile time (behind an optimization
    barrier) is exact and keeps the producer in one fusion, materialised once.
    """
    xs = tuple(xs)
    one = jax.lax.optimization_barrier(jnp.ones((), xs[0].dtype))
    return tuple(x / one for x in xs)


_IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # 1 + s0, component by component


def _identity8(shape, dtype):
    return tuple(jnp.full(shape, e, dtype) for e in _IDENTITY)


def _step(theta, f, renormalize: bool):
    """One update θ ∘ ϑ (2.8)–(2.9), renormalised if asked: the body of every chain here."""
    new = dqmul(theta, f)
    return normalize(new) if renormalize else new


def _chunk_starts(theta0, totals, renormalize: bool):
    """θ before each chunk, from θ₀ and the chunks' local end states (8 × (chunks, ...)).

    Returns (θ after the last chunk, the starts as 8 × (chunks, ...)).
    """
    return jax.lax.scan(lambda th, t: (_step(th, t, renormalize), th), tuple(theta0), totals)


def chain_scan(
    theta0, factors, renormalize: bool, checkpoint_every, unroll: int = 1, final: bool = False
):
    """θ_i = θ_{i−1} ∘ ϑ_i by ``lax.scan``; theta0 8-tuple (...), factors 8-tuple (N, ...).

    Returns the states (N, ...) or, with ``final``, θ_N only (no per-step output written).
    """

    def body(theta, f):
        new = _step(theta, f, renormalize)
        return new, (None if final else new)

    body = jax.checkpoint(body)
    N = factors[0].shape[0]
    if checkpoint_every is None or checkpoint_every >= N:
        thetaN, states = jax.lax.scan(body, theta0, factors, unroll=unroll)
        return thetaN if final else states

    # Two-level (√N-style) checkpointing: only block boundaries are stored for the backward pass.
    K = int(checkpoint_every)
    blocks = -(-N // K)
    pad = blocks * K - N
    blocked = tuple(
        jnp.concatenate([f, jnp.full((pad, *f.shape[1:]), e, f.dtype)]).reshape(
            blocks, K, *f.shape[1:]
        )
        for f, e in zip(factors, _IDENTITY, strict=True)
    )

    @jax.checkpoint
    def block(theta, fs):
        return jax.lax.scan(body, theta, fs, unroll=unroll)

    thetaN, states = jax.lax.scan(block, theta0, blocked)
    if final:
        return thetaN
    return tuple(s.reshape(blocks * K, *s.shape[2:])[:N] for s in states)


def _left(theta0, prefix, renormalize: bool):
    return _step(tuple(t[None] for t in theta0), prefix, renormalize)


def chain_associative(theta0, factors, renormalize: bool):
    """All prefix products by ``lax.associative_scan`` over the step axis, then θ_0 ∘ ·."""

    # One stacked (8, N, ...) operand rather than eight: a far smaller graph to compile.
    def combine(x, y):
        return jnp.stack(dqmul(tuple(x), tuple(y)))

    prefix = jax.lax.associative_scan(combine, jnp.stack(factors), axis=1)
    return _left(theta0, tuple(prefix), renormalize)


def chain_chunked(theta0, factors, renormalize: bool, chunk: int, unroll: int = 1):
    """Two-level parallel prefix: scan within chunks in parallel, then across chunk totals.

    The N steps are cut into ⌈N / chunk⌉ chunks. One ``lax.scan`` of ``chunk`` steps runs all
    chunks at once (vectorised across chunks), giving each chunk's local prefix products; a
    short sequential scan over the chunk totals gives each chunk's starting state; a last
    vectorised product applies it. Work is about two products per step.
    """
    N = factors[0].shape[0]
    L = max(1, min(int(chunk), N))
    blocks = -(-N // L)
    pad = blocks * L - N
    # (L, blocks, ...): the step within a chunk leads, chunks are a batch axis.
    fs = tuple(
        jnp.swapaxes(
            jnp.concatenate([f, jnp.full((pad, *f.shape[1:]), e, f.dtype)]).reshape(
                blocks, L, *f.shape[1:]
            ),
            0,
            1,
        )
        for f, e in zip(factors, _IDENTITY, strict=True)
    )
    start = _identity8(fs[0].shape[1:], fs[0].dtype)
    local = chain_scan(start, fs, renormalize, None, unroll)  # (L, blocks, ...)
    totals = tuple(s[-1] for s in local)  # (blocks, ...)
    _, starts = _chunk_starts(theta0, totals, renormalize)  # state before each chunk
    states = _step(tuple(s[None] for s in starts), local, renormalize)  # (L, blocks, ...)
    return tuple(jnp.swapaxes(s, 0, 1).reshape(blocks * L, *s.shape[2:])[:N] for s in states)


def _bilinear_phi(D, k: int, history: int, P, Bv):
    """(φ, φ°) of one step from its window rows P[a], Bv[a] (3-tuples), D = C − Cᵀ."""
    W = history + k
    phi = [sum(P[a][j] for a in range(history, W)) for j in range(3)]
    phi0 = [sum(Bv[a][j] for a in range(history, W)) for j in range(3)]
    for a in range(W):
        for c in range(a + 1, W):
            dac = D[a, c]
            pp = _cross(P[a], P[c])
            bp = _cross(Bv[a], P[c])
            pb = _cross(P[a], Bv[c])
            for j in range(3):
                phi[j] = phi[j] + dac * pp[j]
                phi0[j] = phi0[j] + dac * (bp[j] + pb[j])
    return tuple(phi), tuple(phi0)


def scan_bilinear(
    algorithm, p, b, theta0, renormalize: bool, checkpoint_every, unroll: int, final: bool
):
    """The whole step — Φ, ϑ = exp_dual(Φ), θ ∘ ϑ — inside one ``lax.scan`` (Bilinear only).

    p, b (..., history + N k, 3) are transposed once to step-major (N, k·3, ...) slabs; the
    ``history`` past rows a step reads are carried from the previous step. No (N, ...) array of
    rotation vectors or factors is ever stored. Returns the states θ_1 … θ_N as an 8-tuple of
    (N, ...) arrays, or, with ``final``, θ_N only as an 8-tuple of (...) arrays.
    """
    k, h = algorithm.k, algorithm.history
    S = p.shape[:-2]
    nb = len(S)
    N = (p.shape[-2] - h) // k
    C = jnp.asarray(algorithm.C).astype(p.dtype)
    D = C - C.T

    def slab(x):  # (..., h + N k, 3) → (N, k·3, ...): one transpose, no gather
        x = x[..., h:, :].reshape(*S, N, 3 * k)
        return jnp.transpose(x, (nb, nb + 1, *range(nb)))

    xs = (slab(p), slab(b))
    hist = (
        tuple(tuple(p[..., a, j] for j in range(3)) for a in range(h)),
        tuple(tuple(b[..., a, j] for j in range(3)) for a in range(h)),
    )

    def body(carry, x):
        theta, (hp, hb) = carry
        px, bx = x[:2]
        P = (*hp, *(tuple(px[3 * r + j] for j in range(3)) for r in range(k)))
        Bv = (*hb, *(tuple(bx[3 * r + j] for j in range(3)) for r in range(k)))
        new = _step(theta, exp_dual(*_bilinear_phi(D, k, h, P, Bv)), renormalize)
        if len(x) == 3:  # padding steps (beyond N) leave θ unchanged
            new = tuple(jnp.where(x[2], u, t) for u, t in zip(new, theta, strict=True))
        return (new, (P[k:], Bv[k:])), (None if final else new)

    body = jax.checkpoint(body)
    carry0 = (tuple(theta0), hist)
    if checkpoint_every is None or checkpoint_every >= N:
        (thetaN, _), states = jax.lax.scan(body, carry0, xs, unroll=unroll)
        return thetaN if final else states

    # Two-level checkpointing: only block boundaries are stored for the backward pass. Zero
    # increments pad the last block and a mask keeps θ unchanged over them (with history
    # their factor is not the identity: two past rows can still form a cross product).
    K = int(checkpoint_every)
    blocks = -(-N // K)
    pad = blocks * K - N
    xs = tuple(
        jnp.concatenate([x, jnp.zeros((pad, *x.shape[1:]), x.dtype)]).reshape(
            blocks, K, *x.shape[1:]
        )
        for x in xs
    )
    if pad:
        xs = (*xs, (jnp.arange(blocks * K) < N).reshape(blocks, K))

    @jax.checkpoint
    def block(carry, x):
        return jax.lax.scan(body, carry, x, unroll=unroll)

    (thetaN, _), states = jax.lax.scan(block, carry0, xs)
    if final:
        return thetaN
    return tuple(s.reshape(blocks * K, *s.shape[2:])[:N] for s in states)


# Trajectories per batch tile of the blocked kernel: a block's working set (slabs, factors,
# states) is then a few hundred kB and stays in a core's L2; 10 000 trajectories at once
# spilled to L3 and ran 2.6× slower per step on XLA:CPU.
_TILE = 1024
# Windows of at least this many rows transpose each block's increment slabs into staging
# buffers (``_Blocks.buffers``) before use. Left to itself XLA:CPU fuses the transpose into
# each of the dozen fusions that read a slab, and each then reads the user's (…, n, 3) array
# element by element, one trajectory's rows 96 kB (k = 4) from the next's. Measured on one
# core, k = 4: the factors took 72 ns/step, staged 42 ns/step (as fast as from input
# transposed beforehand), and the whole kernel ran 1.4 × faster; with two devices 1.3–1.6 ×
# (k = 4) and 1.4–1.5 × (k = 3). Two-row windows (k = 2): 1.05 × on one core, 0.8–1.1 × with
# two devices (no clear gain), so left as they were.
_STAGE_FROM = 3
# Windows of at least this many rows compute φ° once into memory (``_materialize``) rather
# than inside each of the four m_j that use it: measured 1.15–1.4× faster for k = 4 (four
# rows, six cross-product pairs), but 0.8× for two- and three-row windows, where XLA's
# recomputation is cheaper than the extra pass.
_MATERIALIZE_PHI0_FROM = 4


def _lanes(size: int, itemsize: int) -> int:
    """Lanes the kernel runs a tile of ``size`` trajectories on: a few more if the rows of its
    (…, size) arrays would be a multiple of 2 KiB long.

    The inner loop streams some twenty (size,) rows at once (factors, states, outputs); rows
    2 or 4 KiB long put all of them at the same offsets modulo the L1 cache's way size, and
    they evict each other: 512 and 1 024 float64 trajectories (or 1 024 float32) ran 1.5–1.8×
    slower per step than 520 or 1 040 on this machine. 128 bytes more per row (16 float64 or
    32 float32 lanes of identity steps, sliced off on output) avoid it.
    """
    row = size * itemsize
    return size + 128 // itemsize if row >= 2048 and row % 2048 == 0 else size


def _tiling(Bt: int, tile: int):
    """(size, count, overlap): ``count`` tiles of ``size`` ≤ ``tile`` trajectories.

    The last tile starts at Bt − size, so it overlaps the one before by ``overlap`` =
    count · size − Bt < count trajectories; all tiles having one size, the loops over a tile
    are compiled once (a short last tile was a second copy: twice the compile time).
    """
    count = -(-Bt // tile)
    size = -(-Bt // count)
    return size, count, count * size - Bt


class _Blocks:
    """Shapes and per-block pieces of the blocked kernel (static: plain Python ints)."""

    def __init__(self, algorithm, p, block: int, renormalize: bool, tile: int):
        self.k, self.h = algorithm.k, algorithm.history
        self.S = p.shape[:-2]
        self.n = p.shape[-2]
        self.N = (self.n - self.h) // self.k
        self.Bt = math.prod(self.S)
        self.T = max(1, min(int(block), self.N))
        self.nb, self.rem = divmod(self.N, self.T)
        self.renormalize = renormalize
        self.size, self.count, self.overlap = _tiling(self.Bt, int(tile))
        self.wide = _lanes(self.size, p.dtype.itemsize)  # lanes a tile runs on

    def flat(self, x):  # (..., n, 3) → (Bt, n, 3)
        return x.reshape(self.Bt, self.n, 3)

    def tiles(self, body, carry):
        """carry ← body(carry, t0, skip) over the batch tiles (``lax.scan`` if several).

        Tile i starts at t0 = min(i · size, Bt − size); ``skip`` = i · size − t0 is the number
        of its leading trajectories the tile before already did (non-zero for the last tile
        only, and only if ``overlap``); None when no tile overlaps.
        """
        if self.count == 1:
            return body(carry, 0, None)

        def one(c, i):
            t0 = i * self.size
            if not self.overlap:
                return body(c, t0, None), None
            start = jnp.minimum(t0, self.Bt - self.size)
            return body(c, start, t0 - start), None

        carry, _ = jax.lax.scan(one, carry, jnp.arange(self.count))
        return carry

    def fresh(self, skip, x):
        """x (…, lanes) with the lanes of trajectories an earlier tile did set to 0."""
        if skip is None:
            return x
        keep = jnp.arange(x.shape[-1]) >= skip
        return jnp.where(keep, x, jnp.zeros_like(x))

    def slab(self, x2, t0, s0, steps):
        """Rows s0 k … (s0 + steps) k + h of the tile's trajectories t0 … t0 + size − 1."""
        return jax.lax.dynamic_slice(
            x2, (t0, s0 * self.k, 0), (self.size, steps * self.k + self.h, x2.shape[2])
        )

    def tile_of(self, xs, t0, fill=None):
        """The tile's trajectories t0 … t0 + size − 1 of each (…, Bt) array in xs, on ``wide``
        lanes: padding lanes hold ``fill[j]`` for xs[j] (default 0)."""
        out = []
        for j, x in enumerate(xs):
            y = jax.lax.dynamic_slice_in_dim(x, t0, self.size, axis=x.ndim - 1)
            if self.wide > self.size:
                e = 0 if fill is None else fill[j]
                pad = jnp.full((*y.shape[:-1], self.wide - self.size), e, y.dtype)
                y = jnp.concatenate([y, pad], axis=-1)
            out.append(y)
        return tuple(out)

    def buffers(self, like, steps):
        """The staging buffers :meth:`factors` transposes a block's slabs into: two zero
        (rows · 3 + 1, lanes) arrays for windows of ≥ ``_STAGE_FROM`` rows, else ().

        Carried from block to block (padding lanes and the last row stay 0; the spare row keeps
        the update from covering the buffer, which XLA would simplify away). ``like``: the
        increments, for the dtype and, under ``shard_map``, the device-varying type a carry
        needs.
        """
        if self.h + self.k < _STAGE_FROM:
            return ()
        rows = steps * self.k + self.h
        return tuple(jnp.zeros_like(like, shape=(rows * 3 + 1, self.wide)) for _ in range(2))

    def factors(self, algorithm, xp, xb, steps, bufs):
        """ϑ of the block's steps, 8 × (steps, lanes), from slabs (size, steps k + h, 3), and
        the staging buffers (see :meth:`buffers`) updated.

        Padding lanes (see :func:`_lanes`) get zero increments: their factors are the identity.
        """
        k, h, size, wide = self.k, self.h, self.size, self.wide
        R = steps * k + h

        def rows(xt):  # rows[a][j] (steps, lanes): row a + i k of step i; the batch axis last
            xt = xt.reshape(R, 3, wide)
            return [
                [xt[a : a + (steps - 1) * k + 1 : k, j] for j in range(3)] for a in range(h + k)
            ]

        def transposed(x, lanes):  # (size, R, 3) → (R · 3, lanes), padding lanes 0
            x = x.reshape(size, R * 3)
            if lanes > size:
                x = jnp.pad(x, ((0, lanes - size), (0, 0)))
            return jnp.transpose(x)

        C = jnp.asarray(algorithm.C).astype(xp.dtype)
        D = C - C.T
        if bufs:  # the transposes written once into the buffers (lanes ≥ size stay 0)
            bufs = tuple(
                jax.lax.dynamic_update_slice(u, transposed(x, size), (0, 0))
                for u, x in zip(bufs, (xp, xb), strict=True)
            )
            P, Bv = (rows(u[: R * 3]) for u in bufs)
        else:  # XLA fuses each transpose into its consumers
            P, Bv = rows(transposed(xp, wide)), rows(transposed(xb, wide))
        phi, phi0 = _bilinear_phi(D, k, h, P, Bv)
        if h + k >= _MATERIALIZE_PHI0_FROM:
            phi0 = _materialize(phi0)
        return exp_dual(phi, phi0), bufs

    def step(self, theta, f):
        return _step(theta, f, self.renormalize)

    def chain(self, theta, factors, write: bool):
        """θ over the block; with ``write`` also the states, real and dual parts stacked
        (steps, lanes, 4) each.

        Components last: the block's write into the (…, N + 1, 4) output then moves whole
        quaternions (32 bytes in float64) rather than single components gathered 4 · lanes
        apart, 1.06–1.19 × faster for the whole kernel (k = 2 and 4, one core, one and two
        devices; the sharded k = 4 median once 0.97 ×).
        """

        def body(th, f):
            new = self.step(th, f)
            return new, ((jnp.stack(new[:4], -1), jnp.stack(new[4:], -1)) if write else None)

        return jax.lax.scan(body, theta, factors)


def _blocked_forward(algorithm, p, b, theta0, renormalize, block, final, tile, starts=False):
    """The blocked kernel; with ``starts`` also θ at every block start (blocks, 8, Bt)."""
    g = _Blocks(algorithm, p, block, renormalize, tile)
    p2, b2 = g.flat(p), g.flat(b)
    dtype = p.dtype
    N, Bt, T = g.N, g.Bt, g.T

    theta_all = tuple(jnp.reshape(t, (Bt,)).astype(dtype) for t in theta0)
    # Opaque to constant folding: with θ₀ = identity (a constant) XLA would otherwise fold the
    # whole initial output buffer at compile time (seconds for 10⁷ states).
    theta_all = jax.lax.optimization_barrier(theta_all)
    outs = None
    if not final:  # one output for the whole batch; every tile writes its rows in place
        outs = tuple(
            jax.lax.dynamic_update_slice(
                jnp.zeros((Bt, N + 1, 4), dtype), jnp.stack(part, axis=-1)[:, None, :], (0, 0, 0)
            )
            for part in (theta_all[:4], theta_all[4:])
        )
    ends = jnp.zeros((8, Bt), dtype) if final else None
    kept = jnp.zeros((int(g.rem > 0) + g.nb, 8, Bt), dtype) if starts else None

    def one_tile(results, t0, skip):
        # An overlapping last tile (skip) recomputes a few trajectories of the tile before and
        # writes the same states again: nothing to mask in the forward pass.
        outs, ends, kept = results
        size = g.size

        def run(theta, outs, bufs, s0, steps):
            """Steps s0 … s0 + steps − 1 (s0 may be traced, steps is static)."""
            xp, xb = g.slab(p2, t0, s0, steps), g.slab(b2, t0, s0, steps)
            fs, bufs = g.factors(algorithm, xp, xb, steps, bufs)
            theta, ys = g.chain(theta, fs, not final)
            if not final:
                outs = tuple(
                    jax.lax.dynamic_update_slice(o, jnp.swapaxes(y, 0, 1)[:size], (t0, 1 + s0, 0))
                    for o, y in zip(outs, ys, strict=True)
                )
            return theta, outs, bufs

        def scan_body(carry, i):
            new = run(*carry, g.rem + i * T, T)
            return new, (jnp.stack(carry[0]) if starts else None)

        theta = g.tile_of(theta_all, t0, _IDENTITY)
        # The short block (N mod block steps) runs first, on the freshly made output, so that
        # no dynamic update of the loop's output follows the loop.
        st = []
        if g.rem:
            st.append(jnp.stack(theta)[None])
            theta, outs, _ = run(theta, outs, g.buffers(p2, g.rem), 0, g.rem)
        if g.nb:
            carry = (theta, outs, g.buffers(p2, T))
            (theta, outs, _), s = jax.lax.scan(scan_body, carry, jnp.arange(g.nb))
            st.append(s)
        if final:
            ends = jax.lax.dynamic_update_slice(ends, jnp.stack(theta)[:, :size], (0, t0))
        if starts:
            kept = jax.lax.dynamic_update_slice(kept, jnp.concatenate(st)[..., :size], (0, 0, t0))
        return outs, ends, kept

    outs, ends, kept = g.tiles(one_tile, (outs, ends, kept))
    if final:
        result = tuple(ends[j].reshape(g.S) for j in range(8))
    else:
        result = tuple(o.reshape(*g.S, N + 1, 4) for o in outs)
    return (result, kept) if starts else result


@functools.partial(jax.custom_vjp, nondiff_argnums=(4, 5, 6, 7))
def blocked_bilinear(
    algorithm, p, b, theta0, renormalize: bool, block: int, final: bool, tile: int = _TILE
):
    """The whole step, ``block`` steps at a time, on (trajectory, step)-major increments.

    The default kernel of :func:`dqnav.integrate` for a :class:`~dqnav.Bilinear` algorithm.
    The batch (flattened) is cut into tiles of at most ``tile`` trajectories, all of one size,
    run one after another (a block's working set then stays in a core's L2); the last tile
    starts at B − size and may overlap the one before (see :func:`_tiling`). For each tile one
    ``lax.scan`` runs over blocks of ``block`` steps (after one short block of N mod ``block``
    steps, if any); each iteration reads the ``block k + history`` increment rows of the tile's
    trajectories with one dynamic slice of the user's (..., n, 3) arrays, transposes that small
    slab to put the batch axis last (for windows of ≥ ``_STAGE_FROM`` rows into staging
    buffers carried from block to block, see :meth:`_Blocks.buffers`), computes Φ, its
    transference and ϑ = exp_dual(Φ) vectorised over (block, tile), runs the chain
    θ_i = θ_{i−1} ∘ ϑ_i over the block's steps, and writes the block's states (stacked
    components last) with one swap of axes and a dynamic update into the one (..., N + 1, 4)
    output of the whole batch. No array of N factors or states in
    step-major order is ever formed, nothing large is transposed or copied, and the working set
    of an iteration is a few hundred kB.

    Same arithmetic, in the same order, as the two-stage path (:func:`rotation_vectors`,
    :func:`exp_dual`, :func:`chain_scan`); XLA may fuse it differently, so the two agree to
    rounding (bit for bit in most cases).

    Reverse mode is a hand-built adjoint, blocked and tiled the same way (a ``custom_vjp``; see
    :func:`_blocked_bwd`). With all states returned, the backward pass reads the states
    before each step from the output itself; with ``final``, the forward pass keeps θ at the
    block starts only (memory (N / block) × batch × 8) and the backward pass recomputes each
    block's states from its start. It runs over the blocks in reverse, recomputes each
    block's factors, pulls the states' cotangents back through the renormalisation
    (vectorised over the block), runs the linear reverse recurrence of the chain (one
    product per step), and pulls the result through the ``jax.vjp`` of the block's factor
    map (to C, p and b). Gradients agree with autodiff of the two-stage path to rounding
    (tests: 1e-12 relative, also off the unit manifold and without renormalisation). Forward mode
    (``jax.jvp``) is not defined for a ``custom_vjp``; ``integrate(..., block=None)``
    supports both modes.

    p, b: (..., history + N k, 3); theta0: 8-tuple of (...) arrays. Returns (real, dual) of
    shape (..., N + 1, 4), or with ``final`` θ_N as an 8-tuple of (...) arrays.
    """
    return _blocked_forward(algorithm, p, b, theta0, renormalize, block, final, tile)


def _blocked_fwd(algorithm, p, b, theta0, renormalize, block, final, tile):
    if final:  # keep θ at the block starts; the backward pass recomputes the states
        result, starts = _blocked_forward(
            algorithm, p, b, theta0, renormalize, block, True, tile, True
        )
        return result, (algorithm, p, b, (starts, result, theta0))
    result = _blocked_forward(algorithm, p, b, theta0, renormalize, block, False, tile)
    # The states are the output: nothing to recompute.
    return result, (algorithm, p, b, (result, None, theta0))


def _swap(x):
    """(Λ + sM) ↦ (M + sΛ) on an 8-tuple."""
    return (*x[4:], *x[:4])


def _conj(x):
    """Quaternion conjugate of both parts: Λ̄ + s M̄."""
    return (*_conj_components(x[:4]), *_conj_components(x[4:]))


def _right_adjoint(f, lam):
    """Rᵀ(ϑ) λ: the transpose (8 × 8, Euclidean) of x ↦ x ∘ ϑ, applied to λ.

    ⟨x∘q, y⟩ = ⟨x, y∘q̄⟩ for quaternions gives (λ_r q̄_r + λ_d q̄_d) + s λ_d q̄_r, which is
    swap(swap(λ) ∘ ϑ̄) with ϑ̄ the conjugate of both parts.
    """
    return _swap(dqmul(_swap(lam), _conj(f)))


def _left_adjoint(x, lam):
    """Lᵀ(x) λ: the transpose of y ↦ x ∘ y, i.e. (x̄_r λ_r + x̄_d λ_d) + s x̄_r λ_d."""
    return _swap(dqmul(_conj(x), _swap(lam)))


def _normalize_vjp(x, ct):
    """Cotangent of x from that of normalize(x)."""
    return jax.vjp(normalize, tuple(x))[1](tuple(ct))[0]


def _blocked_bwd(renormalize, block, final, tile, res, ct):
    """Adjoint of the chain θ_i = N(θ_{i−1} ∘ ϑ_i), blocked and tiled like the forward pass.

    Renormalisation N divides by the dual norm, a dual scalar, and dual scalars commute with
    every product, so θ_i = N(Π_i) with Π_i = N(θ₀) ∘ ϑ_1 ∘ … ∘ ϑ_i unnormalised (exactly in
    real arithmetic). The adjoint of that composition needs N only where a state leaves the
    chain: each state's cotangent is pulled back through N at θ_i, vectorised over a block,
    and the sequential reverse recurrence is linear, one product per step:
    μ_{i−1} = ĝ_{i−1} + Rᵀ(ϑ_i) μ_i; the factors' cotangents Lᵀ(θ_{i−1}) μ_i are vectorised
    again. Π_i is unit to rounding, so μ is evaluated at the stored (normalised) states;
    gradients equal those of the step-by-step discrete adjoint to rounding. Without
    renormalisation it is the exact discrete adjoint.
    """
    algorithm, p, b, (saved, theta_n, theta0) = res
    g = _Blocks(algorithm, p, block, renormalize, tile)
    p2, b2 = g.flat(p), g.flat(b)
    Bt, T = g.Bt, g.T
    dtype = p.dtype

    def flat_states(pair):
        return tuple(c.reshape(Bt, g.N + 1, 4).astype(dtype) for c in pair)

    def flat(x):
        return tuple(jnp.reshape(c, (Bt,)).astype(dtype) for c in x)

    if final:
        gtheta = flat(ct)
        if renormalize:
            gtheta = _normalize_vjp(flat(theta_n), gtheta)
        gout = None
    else:
        gout = flat_states(ct)
        states = flat_states(saved)
        gtheta = tuple(jnp.zeros((Bt,), dtype) for _ in range(8))

    def rows8(pair, t0, start, steps, unit=False):  # rows start … start + steps − 1
        """8 × (steps, lanes); padding lanes hold the identity (``unit``: states) or 0."""
        comps = []
        size, wide = g.size, g.wide
        for part, o in enumerate(pair):
            y = jax.lax.dynamic_slice(o, (t0, start, 0), (size, steps, 4))
            if wide > size:  # identity states keep N and its vjp finite there; cotangents 0
                e = jnp.asarray(_IDENTITY[4 * part : 4 * part + 4] if unit else (0.0,) * 4)
                pad = jnp.broadcast_to(e.astype(y.dtype), (wide - size, steps, 4))
                y = jnp.concatenate([y, pad])
            y = jnp.transpose(y.reshape(wide, steps * 4)).reshape(steps, 4, wide)
            comps.extend(y[:, j] for j in range(4))
        return _materialize(comps)

    def back(carry, bufs, t0, skip, s0, steps, theta_start):
        gth, galg, gp, gb = carry
        xp, xb = g.slab(p2, t0, s0, steps), g.slab(b2, t0, s0, steps)
        factors, f_vjp, bufs = jax.vjp(
            lambda alg, xp_, xb_: g.factors(alg, xp_, xb_, steps, bufs),
            algorithm,
            xp,
            xb,
            has_aux=True,
        )
        if final:  # the states before each step, recomputed from the block's start
            _, prev = jax.lax.scan(lambda th, f: (g.step(th, f), th), theta_start, factors)
            xs = (factors,)
        else:
            both = rows8(states, t0, s0, steps + 1, unit=True)  # θ before and after each step
            prev = tuple(x[:-1] for x in both)
            # Trajectories an earlier tile did get no cotangent here: their pullbacks are 0.
            go = tuple(g.fresh(skip, x) for x in rows8(gout, t0, 1 + s0, steps))
            if renormalize:  # the states' cotangents pulled back through N, vectorised
                go = _normalize_vjp(tuple(x[1:] for x in both), go)
            xs = (factors, go)
        if renormalize:  # N(θ₀) for the first step; the other states are unit already
            prev = normalize(prev)

        def rbody(mu, x):
            if len(x) == 2:
                mu = tuple(u + v for u, v in zip(mu, x[1], strict=True))
            return _right_adjoint(x[0], mu), mu

        gth, mus = jax.lax.scan(rbody, gth, xs, reverse=True)
        galg_b, gxp, gxb = f_vjp(_left_adjoint(prev, mus))
        galg = jax.tree_util.tree_map(jnp.add, galg, galg_b)
        # Neighbouring blocks share ``history`` rows: add into the cotangent, do not overwrite.
        at = (t0, s0 * g.k, 0)
        gp = jax.lax.dynamic_update_slice(gp, g.slab(gp, t0, s0, steps) + gxp, at)
        gb = jax.lax.dynamic_update_slice(gb, g.slab(gb, t0, s0, steps) + gxb, at)
        return (gth, galg, gp, gb), bufs

    def one_tile(carry, t0, skip):
        gt, galg, gp, gb = carry
        size = g.size
        if final:  # saved: θ at the start of the short block (if any), then of each block
            start = lambda i: g.tile_of(  # noqa: E731
                tuple(jax.lax.dynamic_slice_in_dim(saved, i, 1)[0]), t0, _IDENTITY
            )
        else:
            start = lambda i: None  # noqa: E731
        first = 1 if g.rem else 0
        c = (tuple(g.fresh(skip, x) for x in g.tile_of(gt, t0)), galg, gp, gb)
        if g.nb:

            def scan_body(cb, i):
                return back(*cb, t0, skip, g.rem + i * T, T, start(first + i)), None

            (c, _), _ = jax.lax.scan(
                scan_body, (c, g.buffers(p2, T)), jnp.arange(g.nb), reverse=True
            )
        if g.rem:
            c, _ = back(c, g.buffers(p2, g.rem), t0, skip, 0, g.rem, start(0))
        gth, galg, gp, gb = c
        if skip is not None:  # keep what the tile before wrote for the trajectories it did
            keep = jnp.arange(size) >= skip
            gth = [
                jnp.where(keep, v[:size], jax.lax.dynamic_slice_in_dim(u, t0, size))
                for u, v in zip(gt, gth, strict=True)
            ]
        gt = tuple(
            jax.lax.dynamic_update_slice(u, v[:size], (t0,)) for u, v in zip(gt, gth, strict=True)
        )
        return gt, galg, gp, gb

    galg = jax.tree_util.tree_map(jnp.zeros_like, algorithm)
    carry = (gtheta, galg, jnp.zeros_like(p2), jnp.zeros_like(b2))
    gth, galg, gp, gb = g.tiles(one_tile, carry)
    if renormalize:  # the chain starts from N(θ₀)
        gth = _normalize_vjp(flat(theta0), gth)
    if gout is not None:
        gth = tuple(u + gout[j // 4][:, 0, j % 4] for j, u in enumerate(gth))
    gt0 = tuple(u.reshape(g.S) for u in gth)
    return galg, gp.reshape(p.shape), gb.reshape(b.shape), gt0


blocked_bilinear.defvjp(_blocked_fwd, _blocked_bwd)


def chunked_bilinear(
    algorithm, p, b, theta0, renormalize: bool, block: int, chunk: int, final: bool
):
    """One long run as many short ones: :func:`blocked_bilinear` over chunks, then a fix-up.

    The first M = ⌊N / chunk⌋ · chunk steps of each trajectory are cut into chunks of
    ``chunk`` steps; every chunk, with the ``history`` rows before it, becomes one trajectory
    of a batch integrated from the identity by :func:`blocked_bilinear`. A short scan over the
    chunks' end states gives each chunk's starting state, and one vectorised product
    θ_start ∘ (local state) fixes up the states, as in :func:`chain_chunked`. The last
    N − M < ``chunk`` steps run as one short blocked integration from θ_M. (Padding the input
    to whole chunks instead made XLA:CPU fuse the padding into the kernel's slicing: 2× slower.)
    """
    k, h = algorithm.k, algorithm.history
    S = p.shape[:-2]
    N = (p.shape[-2] - h) // k
    L = max(1, min(int(chunk), N))
    nc = N // L
    M = nc * L
    dtype = p.dtype

    def chunks(x):  # (..., n, 3) → (..., nc, h + L k, 3)
        body = x[..., h : h + M * k, :].reshape(*S, nc, L * k, 3)
        if h:
            hist = jnp.concatenate([x[..., None, :h, :], body[..., :-1, L * k - h :, :]], axis=-3)
            body = jnp.concatenate([hist, body], axis=-2)
        return body

    ident = _identity8((*S, nc), dtype)
    local = blocked_bilinear(algorithm, chunks(p), chunks(b), ident, renormalize, block, False)
    local = tuple(part[..., i] for part in local for i in range(4))  # 8 × (..., nc, L + 1)
    totals = tuple(jnp.moveaxis(s[..., -1], -1, 0) for s in local)  # 8 × (nc, ...)
    theta_m, starts = _chunk_starts(theta0, totals, renormalize)
    tail = None
    if M < N:
        rows = slice(M * k, None)
        tail = blocked_bilinear(
            algorithm, p[..., rows, :], b[..., rows, :], theta_m, renormalize, block, final
        )
    if final:
        return theta_m if tail is None else tail
    starts = tuple(jnp.moveaxis(s, 0, -1)[..., None] for s in starts)  # (..., nc, 1)
    # θ_start ∘ (local state), not renormalised again: with renormalisation both factors are
    # unit (the starts by _chunk_starts, the local states by the kernel), so the product is
    # unit to rounding (|Λ| = 1 ± 2ε, Λ·M = O(ε)) and nothing chains on from it. Renormalising
    # here made XLA:CPU materialise the products in temporaries: 33–42 ms against 7–9 ms for
    # this pass over 10⁶ states, a third of the whole run.
    states = dqmul(starts, tuple(s[..., 1:] for s in local))  # (..., nc, L)
    parts = []
    for j in range(2):
        head = jnp.stack(theta0[4 * j : 4 * j + 4], -1)[..., None, :]
        main = jnp.stack(states[4 * j : 4 * j + 4], -1).reshape(*S, M, 4)
        rest = [] if tail is None else [tail[j][..., 1:, :]]
        parts.append(jnp.concatenate([head, main, *rest], axis=-2))
    return tuple(parts)
