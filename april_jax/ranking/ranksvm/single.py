"""One RankSVM problem per call: :func:`solve` from the rows, :func:`solve_gram`
from their Gram matrix (batch either with :func:`jax.vmap`).

Both run FISTA and, on a problem it leaves unconverged, the exact finish
(:func:`iterate`); :func:`solve` then runs the D-space fallback on a problem
still unconverged (docs/ranksvm.md, "When each algorithm runs").
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import float_dtype
from april_jax.ranking.ranksvm import fista
from april_jax.ranking.ranksvm.config import (
    DEFAULT_TOL,
    SolverConfig,
    check_mask,
    check_rows,
    check_scalars,
    check_vector,
)
from april_jax.ranking.ranksvm.finish import finish
from april_jax.ranking.ranksvm.interior import certificate, fallback
from april_jax.ranking.ranksvm.problem import Problem, Solution, gram_problem, leaves, record

__all__ = ["iterate", "solve", "solve_gram", "solve_unchecked"]

Array = jax.Array


def iterate(p: Problem, alpha0, config: SolverConfig):
    """FISTA until the gap test passes, ``max_iter``, or no progress for
    ``patience``; then, if it did not pass, the exact finish
    (:func:`~april_jax.ranking.ranksvm.finish.finish`).

    Args:
      p: the problem.
      alpha0: ``(t,)`` the warm start.
      config: static solver settings.

    Returns:
      ``(α, Qα, iterations, converged)`` of the best iterate.
    """
    state = jax.lax.while_loop(
        lambda s: fista.running(s, config),
        lambda s: fista.block(p, s, config.check_every, config.restart),
        fista.start(p, alpha0),
    )
    if config.finish_rounds:
        b, qb, done = finish(p, state.best_b, state.best_qb, state.best_done, config.finish_rounds)
        state = state._replace(best_b=b, best_qb=qb, best_done=done)
    return fista.outcome(p, state)


def solve_gram(
    gram: Array,
    mask: Array,
    C=100.0,
    alpha0: Array | None = None,
    *,
    tol=DEFAULT_TOL,
    atol=0.0,
    config: SolverConfig = SolverConfig(),
) -> Solution:
    """Solve the dual (D) from its Gram matrix ``Q = D Dᵀ``; ``w`` is not formed.

    Args:
      gram: ``(t, t)`` symmetric PSD Gram matrix of the rows.
      mask: ``(t,)`` bool, the real rows; masked rows and columns of ``gram`` are
        ignored (may hold anything).
      C: soft-margin weight ``> 0`` (dynamic: may be traced or vmapped).
      alpha0: optional ``(t,)`` warm start; it is clipped into the box.
      tol: relative gap tolerance ``> 0``: stop when ``gap ≤ tol·F + atol``.
      atol: absolute gap tolerance ``≥ 0``.
      config: static :class:`~april_jax.ranking.ranksvm.SolverConfig`.

    Returns:
      A :class:`~april_jax.ranking.ranksvm.Solution` with ``w=None``.

    Raises:
      ValueError: a shape, the mask's dtype, a scalar's range or ``config``'s
        type is wrong.
      TypeError: a scalar is not a real number.
    """
    shape = np.shape(gram)
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] < 1:
        raise ValueError(f"solve_gram: gram must be a square (t, t) matrix with t >= 1, got shape {shape}")
    check_mask(mask, shape[0], "solve_gram")
    check_vector("alpha0", alpha0, shape[0], "solve_gram")
    check_scalars(C, tol, atol, config, "solve_gram")
    return _solve_gram(gram, mask, C, alpha0, tol, atol, config)


@functools.partial(jax.jit, static_argnums=6)
def _solve_gram(gram, mask, C, alpha0, tol, atol, config):
    gram = jnp.asarray(gram)
    dtype = float_dtype(gram)
    q = jnp.where(mask[:, None] & mask[None, :], gram, 0).astype(dtype)
    C, tol, atol = leaves(dtype, C, tol, atol)
    start = jnp.zeros(q.shape[0], dtype) if alpha0 is None else jnp.asarray(alpha0, dtype)
    p = gram_problem(q, mask, C, tol, atol, config)
    alpha, q_alpha, k, done = iterate(p, start, config)
    return record(None, alpha, q_alpha, C, mask, k, done)


def solve(
    diffs: Array,
    mask: Array,
    C=100.0,
    alpha0: Array | None = None,
    *,
    tol=DEFAULT_TOL,
    atol=0.0,
    config: SolverConfig = SolverConfig(),
) -> Solution:
    """Solve RankSVM (P) for one set of constraint rows.

    Forms ``Q = D Dᵀ`` (``t × t``), runs :func:`solve_gram`, and recovers
    ``w = Dᵀα``; a problem still unconverged then goes through the D-space
    fallback. Batch with ``jax.vmap`` (over any of ``diffs``, ``mask``, ``C``,
    ``alpha0``, ``tol``, ``atol``).

    Args:
      diffs: ``(t, D)``; row ``i`` = preferred minus less-preferred behaviour.
      mask: ``(t,)`` bool, the real rows (fixed capacity; masked rows never matter).
      C: soft-margin weight ``> 0`` (docs/design.md §3: 100).
      alpha0: optional ``(t,)`` warm start (e.g. a previous solution's ``alpha``).
      tol, atol, config: see :func:`solve_gram`.

    Returns:
      A :class:`~april_jax.ranking.ranksvm.Solution` (``w`` is ``(D,)``).

    Raises:
      ValueError, TypeError: as :func:`solve_gram`.
    """
    t, _ = check_rows("diffs", diffs, "solve")
    check_mask(mask, t, "solve")
    check_vector("alpha0", alpha0, t, "solve")
    check_scalars(C, tol, atol, config, "solve")
    return solve_unchecked(diffs, mask, C, alpha0, tol, atol, config)


@functools.partial(jax.jit, static_argnums=6)
def solve_unchecked(diffs, mask, C, alpha0, tol, atol, config):
    """:func:`solve`'s jitted program, without its eager argument checks.

    The arguments are :func:`solve`'s, all positional (``config``, the last,
    static); invalid ones give undefined results instead of an error. Call
    :func:`solve` unless the arguments are known to be valid.
    """
    diffs = jnp.asarray(diffs)
    rows = jnp.where(mask[:, None], diffs, 0).astype(float_dtype(diffs))
    q = rows @ rows.T
    sol = _solve_gram(q, mask, C, alpha0, tol, atol, config)
    sol = sol._replace(w=sol.alpha @ rows)
    if not config.fallback_steps:
        return sol
    # Only a problem that FISTA and the finish left unconverged takes a step;
    # the others keep their solution bit for bit.
    C, tol, atol = leaves(rows.dtype, C, tol, atol)
    w, alpha, done, ratio = fallback(rows, q, mask, C, tol, atol, sol.converged, config.fallback_steps)
    take = ~sol.converged & (done | (ratio < sol.gap / jnp.maximum(jnp.abs(sol.objective),
                                                                   jnp.finfo(rows.dtype).tiny)))
    primal, gap = certificate(rows, mask, C, w, alpha)
    new = Solution(w=w, alpha=alpha, objective=primal, dual_objective=primal - gap, gap=gap,
                   margins=jnp.where(mask, rows @ w, 0.0), iterations=sol.iterations, converged=done)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b), new, sol)
