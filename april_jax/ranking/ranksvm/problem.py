"""The RankSVM problem: the dual in scaled variables, its records and measures.

Problem (P) ``min_w ½‖w‖² + C Σ_i max(0, 1 − ⟨w, d_i⟩)`` and its box dual (D)
``max_α Σα − ½αᵀQα``, ``0 ≤ α ≤ C``, ``Q = D Dᵀ`` (docs/design.md §3). The
solver iterates on ``β`` with ``α = s ⊙ β`` (Jacobi scale ``s``), a
:class:`Problem`; every algorithm (FISTA, the finish, the queue, the path)
reads and measures it through the functions here. What the duality gap is and
why it is computed as a sum: docs/ranksvm.md, "The convergence test".
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import float_dtype
from april_jax.ranking.ranksvm.config import SolverConfig

__all__ = [
    "Archive",
    "PairSolution",
    "Problem",
    "Solution",
    "gram",
    "gram_problem",
    "jacobi_scale",
    "leaves",
    "lipschitz_bound",
    "make_archive",
    "make_problem",
    "measure",
    "pair_problem",
    "primal_objective",
    "record",
    "summary",
    "unscale",
]

Array = jax.Array


class Solution(NamedTuple):
    """The record of one RankSVM solve (batched solves give batched fields).

    Attributes:
      w: ``(D,)`` the primal solution ``w = Dᵀα`` (from ``solve``'s D-space
        fallback, its own ``w``, within the residual counted in ``gap`` of
        ``Dᵀα``); ``None`` from ``solve_gram``, which never sees the rows.
      alpha: ``(t,)`` the dual solution, ``0 ≤ α ≤ C``, exactly 0 on masked rows.
      objective: the primal value ``F(w)`` of problem (P) at the returned ``w``.
      dual_objective: the dual value ``G(α) = Σα − ½αᵀQα`` (a lower bound on ``F*``).
      gap: the duality gap ``F(w) − G(α) ≥ 0`` (computed as a sum of non-negative
        terms, docs/ranksvm.md, "The convergence test").
      margins: ``(t,)`` the margins ``⟨w, d_i⟩ = (Qα)_i`` (0 on masked rows).
      iterations: ``int32`` FISTA steps taken (a multiple of ``check_every``;
        the fallback's interior-point steps are not counted).
      converged: ``bool``, ``gap ≤ tol·F + atol``.
    """

    w: Array | None
    alpha: Array
    objective: Array
    dual_objective: Array
    gap: Array
    margins: Array
    iterations: Array
    converged: Array


class PairSolution(NamedTuple):
    """The two AEUS problems of one candidate row ``d = u − u_best``.

    Attributes:
      plus: the archive plus the constraint ``u ≻ u_best`` (row ``+d``).
      minus: the archive plus the constraint ``u_best ≻ u`` (row ``−d``).

    In both, ``alpha`` has ``t + 1`` entries: the archive's ``t`` rows, then the new
    row's multiplier last.
    """

    plus: Solution
    minus: Solution


# --------------------------------------------------------------------------- #
# Building blocks.
# --------------------------------------------------------------------------- #


def gram(diffs: Array, mask: Array) -> Array:
    """The masked Gram matrix ``Q = D Dᵀ`` of the real rows.

    Args:
      diffs: ``(t, D)`` constraint rows; masked rows may hold anything.
      mask: ``(t,)`` bool, the real rows.

    Returns:
      ``(t, t)`` with zero rows and columns for masked rows.
    """
    diffs = jnp.asarray(diffs)
    rows = jnp.where(mask[:, None], diffs, 0).astype(float_dtype(diffs))
    return rows @ rows.T


def lipschitz_bound(gram: Array, steps: int = 3) -> Array:
    """An upper bound on ``λ_max(Q)`` for a symmetric PSD ``Q``: the step size ``1/L``.

    ``λ_max(Q) ≤ ρ(|Q|) ≤ max_i (|Q| v)_i / v_i`` for every positive ``v``
    (Perron–Frobenius and the Collatz–Wielandt formula: the right side is the
    ``v``-weighted ∞-norm of ``|Q|``). ``v = 1`` gives Gershgorin's max absolute
    row sum; each further power-iteration step on ``|Q|`` tightens it
    (docs/ranksvm.md, "FISTA"). The minimum over the ``steps`` vectors tried
    is returned, so the bound is never looser than Gershgorin's, and it is
    provable, not estimated.

    Args:
      gram: ``(t, t)`` symmetric PSD.
      steps: static number of vectors ``v`` (``steps`` matrix-vector products).

    Returns:
      A scalar ``L ≥ λ_max(Q)`` (0 only for the zero matrix).
    """
    a = jnp.abs(gram)
    v = jnp.ones(gram.shape[0], gram.dtype)
    bound = jnp.asarray(jnp.inf, gram.dtype)
    for _ in range(steps):
        av = a @ v
        bound = jnp.minimum(bound, jnp.max(av / v))
        # Keep v strictly positive (zero rows of |Q| would otherwise zero it).
        v = av / jnp.maximum(jnp.max(av), jnp.finfo(gram.dtype).tiny) + 1e-3
    return bound


def primal_objective(w: Array, diffs: Array, mask: Array, C=100.0) -> Array:
    """``F(w) = ½‖w‖² + C Σ_i max(0, 1 − ⟨w, d_i⟩)`` over the real rows, in D-space.

    Args:
      w: ``(D,)`` a primal point.
      diffs: ``(t, D)`` constraint rows; masked rows may hold anything.
      mask: ``(t,)`` bool, the real rows.
      C: soft-margin weight.

    Returns:
      The scalar ``F(w)``.
    """
    diffs = jnp.asarray(diffs)
    rows = jnp.where(mask[:, None], diffs, 0)
    hinge = jnp.where(mask, jnp.maximum(0.0, 1.0 - rows @ w), 0.0)
    return 0.5 * jnp.vdot(w, w) + C * jnp.sum(hinge)


def summary(alpha, q_alpha, C, real):
    """Primal value, dual value and gap from ``α`` and ``Qα`` (t-space).

    The gap is the sum ``Σ_i (C − α_i) max(0, 1 − m_i) + α_i max(0, m_i − 1)``
    (``m = Qα``) over the ``real`` rows: non-negative terms, exact up to the
    rounding of ``m``.

    Returns:
      ``(F(w(α)), G(α), gap)``.
    """
    hinge = jnp.where(real, jnp.maximum(0.0, 1.0 - q_alpha), 0.0)
    over = jnp.where(real, jnp.maximum(0.0, q_alpha - 1.0), 0.0)
    quad = jnp.vdot(alpha, q_alpha)
    primal = 0.5 * quad + C * jnp.sum(hinge)
    dual = jnp.sum(alpha) - 0.5 * quad
    gap = jnp.sum((C - alpha) * hinge + alpha * over)
    return primal, dual, gap


def jacobi_scale(diagonal: Array, real: Array, precondition: str) -> Array:
    """``s_i = 1/sqrt(Q_ii)`` on real non-zero rows (Jacobi), 1 elsewhere.

    Args:
      diagonal: ``(t,)`` the Gram diagonal ``Q_ii``.
      real: ``(t,)`` bool, the real rows.
      precondition: static, one of ``PRECONDITIONERS`` (``"none"``: all ones).
    """
    if precondition == "none":
        return jnp.ones_like(diagonal)
    usable = real & (diagonal > 0)
    return jnp.where(usable, jax.lax.rsqrt(jnp.where(usable, diagonal, 1.0)), 1.0)


# --------------------------------------------------------------------------- #
# One problem in scaled variables.
# --------------------------------------------------------------------------- #


class Problem(NamedTuple):
    """One dual problem in scaled variables ``β`` (``α = s ⊙ β``, ``s = scale``):
    ``min ½βᵀQ̃β − sᵀβ`` over ``0 ≤ β ≤ upper``, with ``Q̃ = S Q S``."""

    q: Array  # (t, t) Q̃
    scale: Array  # (t,) s
    upper: Array  # (t,) C / s on real rows, 0 on masked rows
    step: Array  # () 1 / L with L ≥ λ_max(Q̃)
    C: Array
    real: Array  # (t,) bool
    tol: Array
    atol: Array


def make_problem(q_scaled, scale, lipschitz, real, C, tol, atol) -> Problem:
    """The :class:`Problem` of a scaled Gram matrix, its scale and a bound ``L ≥ λ_max``."""
    dtype = q_scaled.dtype
    upper = jnp.where(real, C / scale, 0.0).astype(dtype)
    step = 1.0 / jnp.maximum(lipschitz, jnp.finfo(dtype).tiny)
    return Problem(q_scaled, scale, upper, step, C, real, tol, atol)


def gram_problem(q, real, C, tol, atol, config: SolverConfig) -> Problem:
    """The scaled problem of a (masked) Gram matrix ``q``."""
    scale = jacobi_scale(jnp.diagonal(q), real, config.precondition)
    q_scaled = q * scale[:, None] * scale[None, :]
    return make_problem(q_scaled, scale, lipschitz_bound(q_scaled, config.lipschitz_steps), real, C, tol, atol)


def unscale(p: Problem, b, qb):
    """``(α, Qα)`` of the scaled iterate ``β`` and ``Q̃β``."""
    # α = s ⊙ β, clipped so that rounding never puts it above C; Qα = (Q̃β) / s.
    return jnp.minimum(p.scale * b, p.C), qb / p.scale


def measure(p: Problem, b, qb):
    """``(relative gap, passed)`` at ``β``: ``gap / |F|`` and ``gap ≤ tol·|F| + atol``."""
    primal, _, gap = summary(*unscale(p, b, qb), p.C, p.real)
    ratio = gap / jnp.maximum(jnp.abs(primal), jnp.finfo(b.dtype).tiny)
    return ratio, gap <= p.tol * jnp.abs(primal) + p.atol


def record(w, alpha, q_alpha, C, real, k, converged) -> Solution:
    """The :class:`Solution` of ``(w, α, Qα)`` after ``k`` FISTA steps."""
    primal, dual, gap = summary(alpha, q_alpha, C, real)
    return Solution(
        w=w,
        alpha=alpha,
        objective=primal,
        dual_objective=dual,
        gap=gap,
        margins=jnp.where(real, q_alpha, 0.0),
        iterations=k,
        converged=converged,
    )


def leaves(dtype, *values):
    """``values`` as arrays of ``dtype`` (the dynamic scalars ``C``, ``tol``, ``atol``)."""
    return tuple(jnp.asarray(v, dtype) for v in values)


# --------------------------------------------------------------------------- #
# The AEUS pair problem: the archive's problem plus one row.
# --------------------------------------------------------------------------- #


class Archive(NamedTuple):
    """What the AEUS pair problems share: the archive's rows, scaled Gram matrix,
    Jacobi scale and Lipschitz bound, and its solution."""

    rows: Array  # (t, D), masked rows zeroed
    real: Array  # (t,)
    q: Array  # (t, t) the Gram matrix, masked rows and columns zero
    q_scaled: Array  # (t, t)
    scale: Array  # (t,)
    lipschitz: Array  # ()
    alpha: Array  # (t,)


def make_archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config) -> Archive:
    """The :class:`Archive` of the rows (and, optionally, their Gram matrix) in ``dtype``."""
    real = archive_mask
    rows = jnp.where(real[:, None], archive_diffs, 0).astype(dtype)
    if archive_gram is None:
        q = rows @ rows.T
    else:
        q = jnp.where(real[:, None] & real[None, :], archive_gram, 0).astype(dtype)
    scale = jacobi_scale(jnp.diagonal(q), real, config.precondition)
    q_scaled = q * scale[:, None] * scale[None, :]
    lipschitz = lipschitz_bound(q_scaled, config.lipschitz_steps)
    t = rows.shape[0]
    alpha = jnp.zeros(t, dtype) if alpha_archive is None else jnp.where(real, alpha_archive, 0).astype(dtype)
    return Archive(rows, real, q, q_scaled, scale, lipschitz, alpha)


def pair_problem(a: Archive, cross, sq, sign, C, tol, atol, config):
    """The archive plus the row ``sign·d`` (``cross = D_A d``, ``sq = ‖d‖²``).

    ``[[Q_A, ±c], [±cᵀ, ‖d‖²]]`` is scaled with the archive's Jacobi scale and the
    new row's own; ``λ_max ≤ λ_max(Q̃_A) + s²‖d‖²`` since the scaled augmented rows
    are the archive's plus one, so ``L = L_A + s²‖d‖²``. Returns the problem and its
    warm start ``(α_A, 0)``."""
    dtype = a.q_scaled.dtype
    real = jnp.concatenate([a.real, jnp.ones((1,), bool)])
    s_new = jacobi_scale(sq[None], jnp.ones((1,), bool), config.precondition)
    col = sign * cross * a.scale * s_new[0]
    sq_scaled = sq * s_new[0] ** 2
    q = jnp.concatenate(
        [jnp.concatenate([a.q_scaled, col[:, None]], 1), jnp.concatenate([col, sq_scaled[None]])[None]], 0
    )
    scale = jnp.concatenate([a.scale, s_new])
    p = make_problem(q, scale, a.lipschitz + sq_scaled, real, C, tol, atol)
    return p, jnp.concatenate([a.alpha, jnp.zeros((1,), dtype)])
