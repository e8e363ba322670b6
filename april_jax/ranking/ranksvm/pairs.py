"""The AEUS pair problems: the archive's problem plus one new row, both signs.

:func:`solve_pair` solves the pair of one candidate row ``d = u − u_best``
(``+d`` and ``−d``, docs/design.md §3) from the archive's Gram matrix,
warm-started from the archive's own solution or from the end of the active-set
path (:mod:`~april_jax.ranking.ranksvm.path`); :func:`solve_pairs` solves many
through the work queue (:mod:`~april_jax.ranking.ranksvm.queue`). Neither runs
the D-space fallback (docs/ranksvm.md, "When each algorithm runs").
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from april_jax._checks import check_choice, check_positive_int, float_dtype
from april_jax.ranking.ranksvm.config import (
    DEFAULT_TOL,
    WARM_STARTS,
    SolverConfig,
    check_mask,
    check_rows,
    check_scalars,
    check_vector,
)
from april_jax.ranking.ranksvm.path import path_archive, path_start
from april_jax.ranking.ranksvm.problem import Archive, PairSolution, leaves, make_archive, pair_problem, record, summary
from april_jax.ranking.ranksvm.queue import work_queue
from april_jax.ranking.ranksvm.single import iterate

__all__ = ["solve_pair", "solve_pairs"]

Array = jax.Array


def _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config, where):
    t, dim = check_rows("archive_diffs", archive_diffs, where)
    check_mask(archive_mask, t, where, "archive_mask")
    check_vector("alpha_archive", alpha_archive, t, where)
    if archive_gram is not None and np.shape(archive_gram) != (t, t):
        raise ValueError(
            f"{where}: archive_gram must be None or have shape ({t}, {t}), got {np.shape(archive_gram)}"
        )
    check_scalars(C, tol, atol, config, where)
    return t, dim


def solve_pair(
    archive_diffs: Array,
    archive_mask: Array,
    alpha_archive: Array | None,
    new_diff: Array,
    C=100.0,
    *,
    archive_gram: Array | None = None,
    tol=DEFAULT_TOL,
    atol=0.0,
    config: SolverConfig = SolverConfig(),
    warm: str = "archive",
) -> PairSolution:
    """The AEUS pair: the archive's problem plus ``+d`` and, separately, ``−d``.

    With ``D_A`` the archive rows, ``Q_A = D_A D_Aᵀ`` and ``c = D_A d``, the
    augmented Gram matrix is ``[[Q_A, ±c], [±cᵀ, ‖d‖²]]``: the two directions differ
    only in the sign of the cross term. ``Q_A``, its scaling and its Lipschitz
    bound are computed once (under ``vmap`` over ``new_diff`` they stay unbatched;
    or pass ``archive_gram``), each candidate costs ``c`` (``t·D``); both solves
    warm-start from ``(α_A, 0)``. For many candidates :func:`solve_pairs` is faster.

    For AEUS (docs/design.md §3), with ``U`` the ``(K, D)`` behaviours of one candidate::

        pair = jax.vmap(solve_pair, in_axes=(None, None, None, 0))(A, m, alpha_A, U - u_best)
        aeus = jnp.mean(jnp.sum(pair.plus.w * U, -1) / pair.plus.objective
                        + pair.minus.w @ u_best / pair.minus.objective)

    Args:
      archive_diffs: ``(t, D)`` the archive's constraint rows (fixed capacity).
      archive_mask: ``(t,)`` bool, its real rows.
      alpha_archive: ``(t,)`` the archive's own dual solution (``solve(...).alpha``)
        or ``None`` for a cold start.
      new_diff: ``(D,)`` the new row ``d = u − u_best``; it is always a real row.
      C: soft-margin weight ``> 0``.
      archive_gram: optional precomputed ``(t, t)`` Gram matrix of the archive rows
        (e.g. kept by the archive); computed here otherwise.
      tol, atol, config: see :func:`solve_gram`.
      warm: static, one of :data:`WARM_STARTS`. ``"archive"`` starts FISTA at
        ``(α_A, 0)``; ``"path"`` first follows the active-set path from the
        archive's solution to the pair problem's (exact up to rounding, a few
        ``O(t·f + f²)`` steps, ``f ≤ path_free`` free rows) and starts FISTA
        there, which then usually stops at its first gap test. Same results
        up to the tolerance.

    Returns:
      A :class:`PairSolution`; each part has ``w`` ``(D,)`` and ``alpha``
      ``(t + 1,)`` (the new row last). ``iterations`` counts FISTA steps only.

    Raises:
      ValueError: a shape, the mask's dtype, a scalar's range, ``config``'s
        type or ``warm`` is wrong.
      TypeError: a scalar is not a real number.
    """
    _, dim = _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config,
                              "solve_pair")
    if np.shape(new_diff) != (dim,):
        raise ValueError(
            f"solve_pair: new_diff must have shape ({dim},) to match archive_diffs, got {np.shape(new_diff)}"
        )
    check_choice("warm", warm, WARM_STARTS, "solve_pair")
    return _solve_pair(archive_diffs, archive_mask, alpha_archive, new_diff, C, archive_gram, tol, atol, config,
                       warm)


@functools.partial(jax.jit, static_argnums=(8, 9))
def _solve_pair(archive_diffs, archive_mask, alpha_archive, new_diff, C, archive_gram, tol, atol, config, warm):
    archive_diffs = jnp.asarray(archive_diffs)
    new_diff = jnp.asarray(new_diff)
    dtype = jnp.promote_types(float_dtype(archive_diffs), float_dtype(new_diff))
    a = make_archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config)
    C, tol, atol = leaves(dtype, C, tol, atol)
    d = new_diff.astype(dtype)
    cross, sq = a.rows @ d, jnp.vdot(d, d)
    pa = path_archive(a, C, tol, config) if warm == "path" else None

    def one_direction(sign):
        p, start = pair_problem(a, cross, sq, sign, C, tol, atol, config)
        if pa is not None:
            start = path_start(a, pa, cross, sq, sign, C, config)
        alpha, q_alpha, k, done = iterate(p, start, config)
        w = alpha[:-1] @ a.rows + (sign * alpha[-1]) * d
        return record(w, alpha, q_alpha, C, p.real, k, done)

    # Two loops one after the other: under an outer vmap this keeps one batch
    # dimension, which XLA's CPU matrix-vector products handle much faster (1.5×)
    # than a nested vmap over the sign.
    plus = one_direction(jnp.asarray(1.0, dtype))
    minus = one_direction(jnp.asarray(-1.0, dtype))
    return PairSolution(plus=plus, minus=minus)


# --------------------------------------------------------------------------- #
# Many problems per call (a work queue over slots).
# --------------------------------------------------------------------------- #


def _path_pairs(a: Archive, cross, sq, solved, real, C, tol, atol, config, slots, refill, path_chunk=8):
    """The ``2n`` pair problems (plus rows, then minus rows) by the active-set
    path; the starts that fail the gap test go through the FISTA queue
    (:func:`~april_jax.ranking.ranksvm.queue.work_queue`). Returns the batched
    ``(α, Qα, FISTA steps, converged)``."""
    n, t = cross.shape
    signs = jnp.repeat(jnp.array([1.0, -1.0], cross.dtype), n)
    cross2, sq2 = jnp.concatenate([cross, cross]), jnp.concatenate([sq, sq])
    pa = path_archive(a, C, tol, config)
    k2 = signs[:, None] * cross2
    # Chunks of similar problems, sorted by the new row's margin under w_A: the
    # problems the archive already solves (margin ≥ 1, no step) come last and
    # their chunks end at once, and a chunk's paths vary less in length. A
    # chunk runs until its longest path ends; small chunks waste less (8 was
    # faster than 32, 64 or a work queue of 16 or 64 slots on Fig. 1's pools).
    # Problems past ``count`` (padding) take no step and sort last.
    by_margin = jnp.argsort(jnp.where(solved, k2 @ pa.alpha, jnp.inf))
    starts = jax.lax.map(lambda x: path_start(a, pa, x[0], x[1], 1.0, C, config, active=x[2]),
                         (k2[by_margin], sq2[by_margin], solved[by_margin]),
                         batch_size=min(path_chunk, 2 * n))  # vmapped in chunks
    starts = starts[jnp.argsort(by_margin)]  # (2n, t + 1)
    # Qα of every start: the archive rows' margins, then the new row's.
    q_alpha = jnp.concatenate([starts[:, :t] @ a.q + starts[:, t:] * k2,
                               (jnp.sum(k2 * starts[:, :t], axis=1) + sq2 * starts[:, t])[:, None]], axis=1)
    primal, _, gap = jax.vmap(lambda al, qa: summary(al, qa, C, real))(starts, q_alpha)
    passed = gap <= tol * jnp.abs(primal) + atol
    todo = solved & ~passed
    order = jnp.argsort(~todo, stable=True).astype(jnp.int32)  # the problems left, first

    def load(j):
        idx = order[j]
        p, _ = jax.vmap(lambda c, s, g: pair_problem(a, c, s, g, C, tol, atol, config))(
            cross2[idx], sq2[idx], signs[idx])
        return p, starts[idx]

    left = work_queue(load, 2 * n, config, min(slots, 16), min(refill, 4), jnp.sum(todo, dtype=jnp.int32))
    back = jnp.argsort(order)
    alpha, qa, k, done = (x[back] for x in left)
    return (jnp.where(todo[:, None], alpha, starts), jnp.where(todo[:, None], qa, q_alpha),
            jnp.where(todo, k, 0), jnp.where(todo, done, passed))


def solve_pairs(
    archive_diffs: Array,
    archive_mask: Array,
    alpha_archive: Array | None,
    new_diffs: Array,
    C=100.0,
    *,
    archive_gram: Array | None = None,
    tol=DEFAULT_TOL,
    atol=0.0,
    config: SolverConfig = SolverConfig(),
    slots: int = 64,
    refill: int = 16,
    count: Array | int | None = None,
    warm: str = "archive",
) -> PairSolution:
    """:func:`solve_pair` for ``n`` candidate rows at once, through a work queue.

    ``jax.vmap(solve_pair)`` runs a batch until its slowest member stops, and
    warm-started pair problems vary a lot (docs/ranksvm.md, "The work queue").
    Here ``slots`` problems iterate together; after every block
    of ``config.check_every`` steps the stopped ones are written out and, once
    ``refill // 2`` slots are free, up to ``refill`` of them take the next
    problems. The ``2n`` problems share the archive's Gram matrix, scaling and
    Lipschitz bound; each costs its cross term (one ``(n, D) × (D, t)`` product for
    all) and its own iterations. The results equal ``vmap(solve_pair)``'s up to
    the tolerance (the iterations are the same; only the schedule differs).

    For AEUS over ``P`` candidates × ``K`` trajectories ``U`` ``(P, K, D)``::

        pair = solve_pairs(A, m, alpha_A, (U - u_best).reshape(P * K, D))
        plus = jnp.sum(pair.plus.w * U.reshape(P * K, D), -1) / pair.plus.objective
        minus = pair.minus.w @ u_best / pair.minus.objective
        aeus = jnp.mean((plus + minus).reshape(P, K), axis=1)

    Args:
      archive_diffs, archive_mask, alpha_archive, C, archive_gram, tol, atol:
        as in :func:`solve_pair` (scalars ``C``, ``tol``, ``atol``).
      new_diffs: ``(n, D)`` candidate rows ``d = u − u_best``.
      config: static :class:`SolverConfig`.
      slots: static number of problems iterated together.
      refill: static maximum number of slots refilled at once.
      count: dynamic number of real rows (``≤ n``; default all): only rows
        ``0 … count−1`` are solved, the others' results are meaningless
        (zero iterations, ``converged=False``). Lets a caller compact the
        distinct rows of a batch to the front and solve only those.
      warm: static, as in :func:`solve_pair`; with ``"path"`` the paths of the
        ``2·count`` problems run first (vmapped in chunks of 8) and a FISTA
        queue of at most 16 slots then iterates only those whose end point
        fails the gap test.

    Returns:
      A :class:`PairSolution` whose fields have a leading ``n`` axis.

    Raises:
      ValueError, TypeError: as :func:`solve_pair`, or ``slots`` or ``refill``
        is not an int ``≥ 1``.
    """
    _, dim = _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config,
                              "solve_pairs")
    shape = np.shape(new_diffs)
    if len(shape) != 2 or shape[1] != dim or shape[0] < 1:
        raise ValueError(f"solve_pairs: new_diffs must have shape (n, {dim}) with n >= 1, got {shape}")
    check_positive_int("slots", slots, "solve_pairs")
    check_positive_int("refill", refill, "solve_pairs")
    check_choice("warm", warm, WARM_STARTS, "solve_pairs")
    if count is None:
        count = shape[0]
    return _solve_pairs(archive_diffs, archive_mask, alpha_archive, new_diffs, C, archive_gram, tol, atol,
                        config, slots, refill, count, warm)


@functools.partial(jax.jit, static_argnums=(8, 9, 10, 12))
def _solve_pairs(archive_diffs, archive_mask, alpha_archive, new_diffs, C, archive_gram, tol, atol,
                 config, slots, refill, count, warm):
    archive_diffs = jnp.asarray(archive_diffs)
    new_diffs = jnp.asarray(new_diffs)
    dtype = jnp.promote_types(float_dtype(archive_diffs), float_dtype(new_diffs))
    a = make_archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config)
    C, tol, atol = leaves(dtype, C, tol, atol)
    d = new_diffs.astype(dtype)
    n = d.shape[0]
    cross = d @ a.rows.T  # (n, t): one matrix product for all candidates
    sq = jnp.sum(d * d, axis=1)
    signs = jnp.array([1.0, -1.0], dtype)

    m = jnp.clip(jnp.asarray(count, jnp.int32), 1, n)
    rows = jnp.arange(n, dtype=jnp.int32)
    solved = jnp.concatenate([rows < m, rows < m])
    real = jnp.concatenate([a.real, jnp.ones((1,), bool)])
    if warm == "path":
        alpha, q_alpha, k, done = _path_pairs(a, cross, sq, solved, real, C, tol, atol, config, slots, refill)
    else:
        def load(idx):
            # problems 0..m-1: plus of rows 0..m-1, m..2m-1: their minus (m = count)
            cand, sign = idx % m, signs[jnp.minimum(idx // m, 1)]
            return jax.vmap(lambda c, s, g: pair_problem(a, c, s, g, C, tol, atol, config))(
                cross[cand], sq[cand], sign
            )

        alpha, q_alpha, k, done = work_queue(load, 2 * n, config, slots, refill, 2 * m)
        # Back to the (plus rows 0..n-1, minus rows 0..n-1) layout.
        order = jnp.concatenate([rows, jnp.minimum(rows + m, 2 * n - 1)])
        alpha, q_alpha, k, done = alpha[order], q_alpha[order], k[order], done[order]
    k, done = jnp.where(solved, k, 0), done & solved
    sign = jnp.repeat(signs, n)
    w = alpha[:, :-1] @ a.rows + (sign * alpha[:, -1])[:, None] * jnp.concatenate([d, d])
    real = jnp.concatenate([a.real, jnp.ones((1,), bool)])
    rec = jax.vmap(lambda w_, al, qa, k_, dn: record(w_, al, qa, C, real, k_, dn))(w, alpha, q_alpha, k, done)
    return PairSolution(
        plus=jax.tree_util.tree_map(lambda x: x[:n], rec),
        minus=jax.tree_util.tree_map(lambda x: x[n:], rec),
    )
