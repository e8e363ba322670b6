"""The exact active-set finish for a problem FISTA leaves unconverged.

When FISTA's relative gap stops halving (rows of large norm and a small
optimum, in float32, where one rounding of a free margin costs more than the
tolerance), up to ``SolverConfig.finish_rounds`` primal-dual active-set steps
(Hintermüller–Ito–Kunisch) solve the free rows' equations exactly. The best
point by relative gap is kept, so the finish never makes a solve worse
(docs/ranksvm.md, "The active-set finish").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from april_jax.ranking.ranksvm import linalg
from april_jax.ranking.ranksvm.problem import Problem, measure

__all__ = ["FINISH_PIVOT", "finish", "greedy_cholesky"]

#: A free row joins the finish's system when its Schur complement against the
#: rows taken before it is above this fraction of its (unit) scaled diagonal;
#: the others lie in those rows' span and keep their multiplier.
FINISH_PIVOT = 1e-5

#: Refinement steps per finish round.
_FINISH_REFINE = 2


def greedy_cholesky(q, candidate, threshold):
    """A Cholesky factor over a greedily chosen independent subset of rows.

    The ``candidate`` rows are taken in order; a row is kept when its Schur
    complement against the kept rows before it exceeds ``threshold·q_jj``.

    Args:
      q: ``(t, t)`` symmetric PSD.
      candidate: ``(t,)`` bool, the rows that may be kept.
      threshold: the relative pivot threshold.

    Returns:
      ``(L, kept)``: ``L`` is lower triangular with unit diagonal on the rows
      not kept and zeros off it, so ``L Lᵀ = Q_KK ⊕ I``; ``kept`` is ``(t,)`` bool.
    """
    t = q.shape[0]
    rows = jnp.arange(t)

    def column(j, c):
        low, kept = c
        v = q[:, j] - low @ low[j]
        d = v[j]
        ok = candidate[j] & (d > threshold * q[j, j])
        col = jnp.where(ok & (rows >= j), v / jnp.sqrt(jnp.where(ok, d, 1.0)), 0.0)
        return low.at[:, j].set(col), kept.at[j].set(ok)

    low, kept = jax.lax.fori_loop(0, t, column, (jnp.zeros_like(q), jnp.zeros(t, bool)))
    low = jnp.where(kept[:, None] & kept[None, :], low, 0.0) + jnp.diag((~kept).astype(q.dtype))
    return low, kept


def _finish_round(p: Problem, b, qb):
    """One primal-dual active-set step (Hintermüller–Ito–Kunisch) on the scaled problem.

    The sets are read off ``z = β − ∇f(β) = β − (Q̃β − s)``: ``z ≤ 0`` at 0,
    ``z ≥ upper`` at the upper bound, free otherwise (rows with a zero Gram
    diagonal, which no ``w`` can move, go to the upper bound). The free rows
    that are linearly independent (:func:`greedy_cholesky`; with more free
    rows than dimensions the dual's solution is not unique) then solve
    ``Q̃_KK β_K = s_K ⊙ target − Q̃_K,rest β_rest`` exactly (a Cholesky solve
    and refinement steps); the dependent free rows keep their multiplier. The
    target margin is 1 plus two roundings of the sum that computes it (as the
    path's re-solve does): a free margin rounded just below 1 would cost
    ``(C − α_i)(1 − m_i)`` in the gap, enough in float32 to fail the test at
    the optimum; just above 1 it costs only ``α_i(m_i − 1)``.
    """
    dtype = b.dtype
    usable = p.real & (jnp.diagonal(p.q) > 0)
    z = b - (qb - p.scale)
    free = usable & (z > 0) & (z < p.upper)
    low, kept = greedy_cholesky(p.q, free, FINISH_PIVOT)
    fixed = jnp.where(free, b, jnp.where(p.real & ((z >= p.upper) | ~usable), p.upper, 0.0))
    fixed = jnp.where(kept, 0.0, fixed)
    target = p.scale + 2 * jnp.finfo(dtype).eps * (jnp.abs(p.q) @ jnp.abs(b))
    q_kk = jnp.where(kept[:, None] & kept[None, :], p.q, 0.0)
    rhs = jnp.where(kept, target - p.q @ fixed, 0.0)

    def solve(r):
        y = linalg.solve_triangular(low, r, lower=True)
        return linalg.solve_triangular(low.T, y, lower=False)

    x = solve(rhs)
    for _ in range(_FINISH_REFINE):
        x = x + solve(rhs - jnp.where(kept, q_kk @ x, x))
    new_b = jnp.clip(jnp.where(kept, x, fixed), 0.0, p.upper)
    ok = jnp.all(jnp.isfinite(new_b))
    new_b = jnp.where(ok, new_b, b)
    return new_b, p.q @ new_b


def finish(p: Problem, b, qb, done, rounds: int):
    """An exact active-set finish for a problem FISTA left unconverged.

    In float32, FISTA's margins are accurate to about one rounding, and with
    rows of large norm and a small optimum a rounding of a free margin costs
    more than the gap tolerance (``C·δ`` per row against ``tol·F``): the gap
    stops halving and FISTA gives up. Starting from its best iterate, up to
    ``rounds`` active-set steps (:func:`_finish_round`) solve the free rows'
    equations exactly; the best point by relative gap is kept, so the finish
    never makes a solve worse, and ``converged`` is still the gap test
    ``gap ≤ tol·F + atol`` at the returned point.

    Args:
      p: the problem.
      b, qb: FISTA's best iterate ``β`` and ``Q̃β``.
      done: whether it passed the gap test (then no round runs).
      rounds: static cap on the rounds.

    Returns:
      ``(β, Q̃β, converged)``.
    """
    ratio0, _ = measure(p, b, qb)

    def body(c):
        i, b_c, qb_c, best_b, best_qb, best_ratio, best_done = c
        b_c, qb_c = _finish_round(p, b_c, qb_c)
        ratio, ok = measure(p, b_c, qb_c)
        better = ratio < best_ratio
        return (i + 1, b_c, qb_c, jnp.where(better, b_c, best_b), jnp.where(better, qb_c, best_qb),
                jnp.where(better, ratio, best_ratio), jnp.where(better, ok, best_done))

    init = (jnp.zeros((), jnp.int32), b, qb, b, qb, ratio0, done)
    *_, b, qb, _, done = jax.lax.while_loop(lambda c: (c[0] < rounds) & ~c[6], body, init)
    return b, qb, done
