"""The hand-assembled reverse mode of the blocked kernel (``dqnav.BlockedAdjoint``).

The chain θ_i = N(θ_{i−1} ∘ ϑ_i) (2.8)–(2.9), N the renormalisation, is run backwards block by
block and tile by tile, as the forward pass runs it: see :func:`_blocked_bwd`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ._blocked import blocked_forward
from ._components import IDENTITY, conj8, dqmul, materialize, normalize, swap
from ._tiles import TILE, Blocks

__all__ = ["blocked_bilinear"]


@functools.partial(jax.custom_vjp, nondiff_argnums=(4, 5, 6, 7, 8, 9))
def blocked_bilinear(C, p, b, theta0, k, h, renormalize, block, final, tile=TILE):
    """The blocked kernel with a hand-assembled reverse mode (``dqnav.BlockedAdjoint``).

    The value is that of :func:`dqnav.kernels.blocked_forward`, bit for bit:
    The batch (flattened) is cut into tiles of at most ``tile`` trajectories, all of one size,
    run one after another (a block's working set then stays in a core's L2); the last tile
    starts at B − size and may overlap the one before (see ``_tiles.tiling``). For each tile one
    ``lax.scan`` runs over blocks of ``block`` steps (after one short block of N mod ``block``
    steps, if any); each iteration reads the ``block k + history`` increment rows of the tile's
    trajectories with one dynamic slice of the user's (..., n, 3) arrays, transposes that small
    slab to put the batch axis last (for windows of ≥ ``STAGE_FROM`` rows into staging
    buffers carried from block to block, see ``_tiles.Blocks.buffers``), computes Φ, its
    transference and ϑ = exp_dual(Φ) vectorised over (block, tile), runs the chain
    θ_i = θ_{i−1} ∘ ϑ_i over the block's steps, and writes the block's states (stacked
    components last) with one swap of axes and a dynamic update into the one (..., N + 1, 4)
    output of the whole batch. No array of N factors or states in
    step-major order is ever formed, nothing large is transposed or copied, and the working set
    of an iteration is a few hundred kB.

    The factors by the same arithmetic as the two-stage path (:func:`step_factors8`); the chain
    that of :func:`chain_scan`, compensated in runs of at least ``_tiles.COMPENSATE_FROM``
    steps (θ carried with its rounding residual: long runs stay at the rounding floor of the
    factors), so the two agree to rounding.

    Reverse mode is a hand-built adjoint, blocked and tiled the same way (a ``custom_vjp``; see
    :func:`_blocked_bwd`). With all states returned, the backward pass reads the states
    before each step from the output itself; with ``final``, the forward pass keeps θ at the
    block starts only (memory (N / block) × batch × 8) and the backward pass recomputes each
    block's states from its start. It runs over the blocks in reverse, recomputes each
    block's factors, pulls the states' cotangents back through the renormalisation
    (vectorised over the block), runs the linear reverse recurrence of the chain (one
    product per step), and pulls the result through the ``jax.vjp`` of the block's factor
    map (to C, p and b). Gradients agree with autodiff of the two-stage path to rounding
    (tests: 1e-12 relative, also off the unit manifold and without renormalisation). Forward
    mode (``jax.jvp``, ``jax.jacfwd``, ``jax.hessian``) is not defined for a ``custom_vjp``:
    :func:`blocked_bilinear_checkpointed` (the default) supports every mode.

    C: the bilinear form (strict upper triangle, (W, W)); p, b: (..., h + N k, 3); theta0:
    8-tuple of (...) arrays; ``k`` onwards static. Returns (real, dual) of shape
    (..., N + 1, 4), or with ``final`` θ_N as an 8-tuple of (...) arrays.
    """
    return blocked_forward(C, p, b, theta0, k, h, renormalize, block, final, tile)


def _blocked_fwd(C, p, b, theta0, k, h, renormalize, block, final, tile):
    if final:  # keep θ at the block starts; the backward pass recomputes the states
        result, starts = blocked_forward(
            C, p, b, theta0, k, h, renormalize, block, True, tile, True
        )
        return result, (C, p, b, (starts, result, theta0))
    result = blocked_forward(C, p, b, theta0, k, h, renormalize, block, False, tile)
    # The states are the output: nothing to recompute.
    return result, (C, p, b, (result, None, theta0))


def _right_adjoint(f, lam):
    """Rᵀ(ϑ) λ: the transpose (8 × 8, Euclidean) of x ↦ x ∘ ϑ, applied to λ.

    ⟨x∘q, y⟩ = ⟨x, y∘q̄⟩ for quaternions gives (λ_r q̄_r + λ_d q̄_d) + s λ_d q̄_r, which is
    swap(swap(λ) ∘ ϑ̄) with ϑ̄ the conjugate of both parts.
    """
    return swap(dqmul(swap(lam), conj8(f)))


def _left_adjoint(x, lam):
    """Lᵀ(x) λ: the transpose of y ↦ x ∘ y, i.e. (x̄_r λ_r + x̄_d λ_d) + s x̄_r λ_d."""
    return swap(dqmul(conj8(x), swap(lam)))


def _normalize_vjp(x, ct):
    """Cotangent of x from that of normalize(x)."""
    return jax.vjp(normalize, tuple(x))[1](tuple(ct))[0]


def _blocked_bwd(k, h, renormalize, block, final, tile, res, ct):
    """Adjoint of the chain θ_i = N(θ_{i−1} ∘ ϑ_i), blocked and tiled like the forward pass.

    Renormalisation N divides by the dual norm, a dual scalar, and dual scalars commute with
    every product, so θ_i = N(Π_i) with Π_i = N(θ₀) ∘ ϑ_1 ∘ … ∘ ϑ_i unnormalised (exactly in
    real arithmetic). The adjoint of that composition needs N only where a state leaves the
    chain: each state's cotangent is pulled back through N at θ_i, vectorised over a block,
    and the sequential reverse recurrence is linear, one product per step:
    μ_{i−1} = ĝ_{i−1} + Rᵀ(ϑ_i) μ_i; the factors' cotangents Lᵀ(θ_{i−1}) μ_i are vectorised
    again. Π_i is unit to rounding, so μ is evaluated at the stored (normalised) states
    (with ``final``, recomputed from each block's start by the plain chain, which agrees with
    the forward pass's compensated chain to rounding); gradients equal those of the
    step-by-step discrete adjoint to rounding. Without
    renormalisation it is the exact discrete adjoint.
    """
    C, p, b, (saved, theta_n, theta0) = res
    g = Blocks(k, h, p, block, renormalize, tile)
    if g.Bt == 0:  # an empty batch: nothing flows back
        zeros = jax.tree_util.tree_map(jnp.zeros_like, (C, p, b, tuple(theta0)))
        return zeros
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
                e = jnp.asarray(IDENTITY[4 * part : 4 * part + 4] if unit else (0.0,) * 4)
                pad = jnp.broadcast_to(e.astype(y.dtype), (wide - size, steps, 4))
                y = jnp.concatenate([y, pad])
            y = jnp.transpose(y.reshape(wide, steps * 4)).reshape(steps, 4, wide)
            comps.extend(y[:, j] for j in range(4))
        return materialize(comps)

    def back(carry, bufs, t0, skip, s0, steps, theta_start):
        gth, galg, gp, gb = carry
        xp, xb = g.slab(p2, t0, s0, steps), g.slab(b2, t0, s0, steps)
        factors, f_vjp, bufs = jax.vjp(
            lambda C_, xp_, xb_: g.factors(C_, xp_, xb_, steps, bufs),
            C,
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
                tuple(jax.lax.dynamic_slice_in_dim(saved, i, 1)[0]), t0, IDENTITY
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

    galg = jnp.zeros_like(C)
    carry = (gtheta, galg, jnp.zeros_like(p2), jnp.zeros_like(b2))
    gth, galg, gp, gb = g.tiles(one_tile, carry)
    if renormalize:  # the chain starts from N(θ₀)
        gth = _normalize_vjp(flat(theta0), gth)
    if gout is not None:
        gth = tuple(u + gout[j // 4][:, 0, j % 4] for j, u in enumerate(gth))
    gt0 = tuple(u.reshape(g.S) for u in gth)
    return galg, gp.reshape(p.shape), gb.reshape(b.shape), gt0


blocked_bilinear.defvjp(_blocked_fwd, _blocked_bwd)
