"""The active-set path: an exact warm start for the AEUS pair problems.

An AEUS pair problem is the archive's problem plus one row ``h``; its solution
is followed there from the archive's by raising the new row's multiplier
``β`` from 0 with the archive's active set updated at each event (the
incremental SVM of Cauwenberghs & Poggio 2001, without a bias; docs/ranksvm.md,
"The active-set path"). :func:`path_archive` reads the archive's active set
once; :func:`path_start` follows one problem's path and returns FISTA's start,
which FISTA then certifies by its duality gap.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax.ranking.ranksvm.config import SolverConfig
from april_jax.ranking.ranksvm.problem import Archive, summary

__all__ = ["PathArchive", "path_archive", "path_start"]

Array = jax.Array


class PathArchive(NamedTuple):
    """The archive's solution as an active set, shared by every pair problem.

    The free rows (``0 < α < C``, margin 1) that are linearly independent sit in
    ``f`` slots with the inverse of their Gram matrix; free rows in their span
    (duplicates, chains of differences) are *held*: their multipliers stay as
    they are along the path."""

    alpha: Array  # (t,) α_A, re-solved on its free set when that is kept (resolved)
    margins: Array  # (t,) Qα
    upper: Array  # (t,) bool, α = C
    held: Array  # (t,) bool, free but dependent on the slotted rows
    slot_row: Array  # (f,) int32 row in each slot, t = empty
    inverse: Array  # (f, f) (Q_FF)⁻¹ over the occupied slots, 0 elsewhere
    resolved: Array  # () bool: the re-solve was kept (else α is the given solution)


def _free_slots(q, rows_in_slots):
    """``(occupied, rows)``: which slots hold a row, and the rows (empty slots,
    marked ``t``, read row ``t − 1``; mask with ``occupied``)."""
    t = q.shape[0]
    occupied = rows_in_slots < t
    return occupied, jnp.clip(rows_in_slots, 0, t - 1)


def _margin_target(magnitude):
    """The margin the archive's free rows are re-solved to: 1 plus one rounding
    of the sum ``Σ_j |Q_ij α_j|`` that computes it. Aimed at exactly 1, half
    the free margins land just below it, where each costs ``(C − α_i)·(1 − m_i)``
    in the gap — enough, at C = 100 in float32, to fail a 5e-5 relative test at
    the optimum; just above 1 each costs only ``α_i·(m_i − 1)``."""
    return 1.0 + jnp.finfo(magnitude.dtype).eps * magnitude


def path_archive(a: Archive, C, tol, config: SolverConfig) -> PathArchive:
    """Read the archive's active set off its (approximate) solution and re-solve
    its free multipliers exactly, ``Q_FF α_F = 1 − Q_F,rest α_rest``.

    Args:
      a: the archive, with its solution ``a.alpha``.
      C: soft-margin weight.
      tol: relative gap tolerance (the re-solve is kept when it passes it, or
        is as good as the given solution).
      config: static; ``path_free`` slots, ``path_tolerance`` thresholds.

    Returns:
      The :class:`PathArchive` every pair problem's path starts from.
    """
    q, real, alpha = a.q, a.real, a.alpha
    t = q.shape[0]
    f = min(t, a.rows.shape[1], config.path_free)
    tau = config.path_tolerance * C
    candidate = real & (alpha > tau) & (alpha < C - tau)
    upper = real & (alpha >= C - tau)

    def take(j, s):
        # Greedy: slot row j if it is independent of the rows slotted so far
        # (its Schur complement σ is not negligible); one rank-one update.
        slot_row, inv, used = s
        occupied, rows = _free_slots(q, slot_row)
        b = jnp.where(occupied, q[j, rows], 0.0)
        mb = inv @ b
        sigma = q[j, j] - jnp.vdot(b, mb)
        ok = candidate[j] & (used < f) & (sigma > config.path_tolerance * q[j, j]) & (q[j, j] > 0)
        u = mb - jax.nn.one_hot(used, f, dtype=q.dtype)
        inv = inv + jnp.where(ok, 1.0 / jnp.where(ok, sigma, 1.0), 0.0) * jnp.outer(u, u)
        slot_row = jnp.where(ok, slot_row.at[jnp.minimum(used, f - 1)].set(j), slot_row)
        return slot_row, inv, used + ok.astype(jnp.int32)

    slot_row, inverse, _ = jax.lax.fori_loop(
        0, t, take, (jnp.full((f,), t, jnp.int32), jnp.zeros((f, f), q.dtype), jnp.zeros((), jnp.int32)))
    occupied, rows = _free_slots(q, slot_row)
    free = jnp.zeros(t, bool).at[slot_row].set(True, mode="drop")
    held = candidate & ~free
    rest = jnp.where(upper, C, jnp.where(held, alpha, 0.0)).astype(q.dtype)
    target = _margin_target(jnp.abs(q[rows]) @ jnp.abs(alpha))
    rhs = jnp.where(occupied, target - q[rows] @ rest, 0.0)
    solved = jnp.clip(rest.at[slot_row].set(inverse @ rhs, mode="drop"), 0.0, C)
    _, _, gap_given = summary(alpha, q @ alpha, C, real)
    primal, _, gap_solved = summary(solved, q @ solved, C, real)
    # Kept when it is as good as the given solution or passes the tolerance
    # itself (an accurate given solution may beat it by rounding). Otherwise
    # the path starts from the given solution: its free margins are 1 only to
    # the given accuracy, which the path carries along and FISTA then removes.
    resolved = jnp.all(jnp.isfinite(solved)) & (gap_solved <= jnp.maximum(gap_given, tol * primal))
    alpha = jnp.where(resolved, solved, alpha)
    return PathArchive(alpha, q @ alpha, upper, held, slot_row, inverse, resolved)


class _PathState(NamedTuple):
    """One pair problem on its path: the new row ``h`` and the active set."""

    k: Array  # (t,) D_A h
    sq: Array  # () ‖h‖²
    threshold: Array  # (t,) a held row's margin moves when |dm| exceeds this
    alpha: Array  # (t,)
    beta: Array  # () the new row's multiplier
    slot_row: Array  # (f,) int32, t = empty
    free: Array  # (t,) bool, slotted
    qf: Array  # (f, t) the slotted rows' rows of Q (0 for empty slots)
    inv: Array  # (f, f) (Q_FF)⁻¹
    upper: Array  # (t,) bool
    held: Array  # (t,) bool
    m: Array  # (t,) the archive rows' margins
    mh: Array  # () the new row's margin
    n: Array  # () int32 steps
    running: Array  # () bool


def _path_init(a: Archive, pa: PathArchive, k, sq, active, config: SolverConfig) -> _PathState:
    """The path's start for the new row with ``k = D_A h``: the archive's active set, β = 0.
    ``active=False`` (a problem the caller does not want) takes no step."""
    t = a.q.shape[0]
    mh0 = jnp.vdot(k, pa.alpha)  # hᵀw_A: the archive's solution already meets h when ≥ 1
    free = jnp.zeros(t, bool).at[pa.slot_row].set(True, mode="drop")
    qf = jnp.where((pa.slot_row < t)[:, None], a.q[jnp.minimum(pa.slot_row, t - 1)], 0.0)
    return _PathState(
        k=k, sq=sq, threshold=jnp.sqrt(config.path_tolerance * jnp.diagonal(a.q) * sq),
        alpha=pa.alpha, beta=jnp.zeros((), a.q.dtype), slot_row=pa.slot_row, free=free, qf=qf,
        inv=pa.inverse, upper=pa.upper, held=pa.held, m=pa.margins, mh=mh0,
        n=jnp.zeros((), jnp.int32), running=active & (mh0 < 1.0))


def _path_step(a: Archive, s: _PathState, C, config: SolverConfig) -> _PathState:
    """One step of the path: to the next event, then the active set's update."""
    q, real = a.q, a.real
    t, f = q.shape[0], s.slot_row.shape[0]
    dtype = q.dtype
    big = jnp.asarray(jnp.inf, dtype)

    def safe_div(num, den, where):
        return jnp.where(where, num / jnp.where(where, den, 1.0), big)

    k, sq, slot_row, inv, alpha, free = s.k, s.sq, s.slot_row, s.inv, s.alpha, s.free
    occupied, rows = _free_slots(q, slot_row)
    ks = jnp.where(occupied, k[rows], 0.0)
    z = inv @ ks  # (f,), 0 on empty slots
    dm = jnp.where(free, 0.0, k - z @ s.qf)
    dmh = sq - jnp.vdot(ks, z)
    alpha_s = alpha[rows]
    d_done = safe_div(1.0 - s.mh, dmh, dmh > config.path_tolerance * sq)
    d_cap = C - s.beta
    d_leave = jnp.minimum(safe_div(alpha_s, z, occupied & (z > 0)),
                          safe_div(C - alpha_s, -z, occupied & (z < 0)))
    lower = real & ~free & ~s.upper & ~s.held
    d_join = jnp.minimum(safe_div(jnp.maximum(s.m - 1.0, 0.0), -dm, lower & (dm < 0)),
                         safe_div(jnp.maximum(1.0 - s.m, 0.0), dm, s.upper & (dm > 0)))
    # A held row is free (0 < α < C, margin 1) but was in the slotted rows'
    # span; once its margin would move (a row it depended on left), it takes
    # a slot at once.
    d_join = jnp.where(s.held & (jnp.abs(dm) > s.threshold), 0.0, d_join)
    s_out, i_in = jnp.argmin(d_leave), jnp.argmin(d_join)
    d_out, d_in = jnp.maximum(d_leave[s_out], 0.0), jnp.maximum(d_join[i_in], 0.0)
    d_end = jnp.minimum(d_done, d_cap)
    delta = jnp.minimum(jnp.minimum(d_out, d_in), d_end)
    leave = (d_out < d_end) & (d_out <= d_in)
    join = (d_in < d_end) & ~leave
    alpha = alpha.at[slot_row].add(-delta * z, mode="drop")
    beta, m, mh = s.beta + delta, s.m + delta * dm, s.mh + delta * dmh
    # A slotted row leaves (to 0 or C), or a bound row takes an empty slot:
    # one rank-one update of Q_FF⁻¹ either way.
    i_out, to_upper = rows[s_out], z[s_out] < 0
    empty = jnp.argmax(~occupied)
    q_in = q[i_in]
    b = jnp.where(occupied, q_in[rows], 0.0)
    mb = inv @ b
    sigma = q_in[i_in] - jnp.vdot(b, mb)
    join_ok = join & ~occupied[empty] & (sigma > config.path_tolerance * q_in[i_in])
    u = jnp.where(leave, inv[:, s_out], mb - jax.nn.one_hot(empty, f, dtype=dtype))
    c = jnp.where(leave, -1.0 / jnp.where(leave, inv[s_out, s_out], 1.0),
                  jnp.where(join_ok, 1.0 / jnp.where(join_ok, sigma, 1.0), 0.0))
    inv = inv + c * jnp.outer(u, u)
    slot = jnp.where(leave, s_out, empty)
    changed = leave | join_ok
    slot_row = slot_row.at[slot].set(jnp.where(leave, t, jnp.where(join_ok, i_in, slot_row[slot])))
    qf = s.qf.at[slot].set(jnp.where(leave, 0.0, jnp.where(join_ok, q_in, s.qf[slot])))
    kept = slot_row < t
    inv = jnp.where(kept[:, None] & kept[None, :], inv, 0.0)
    row = jnp.where(leave, i_out, i_in)
    free = free.at[row].set(jnp.where(changed, join_ok, free[row]))
    held = s.held.at[row].set(s.held[row] & ~changed)
    upper = s.upper.at[row].set(jnp.where(changed, leave & to_upper, s.upper[row]))
    alpha = alpha.at[row].set(jnp.where(leave, jnp.where(to_upper, C, 0.0), alpha[row]))
    beta = jnp.where(~leave & ~join & (d_cap <= d_done), C, beta)
    n = s.n + 1
    running = changed & (n < config.path_steps) & jnp.isfinite(delta)
    return _PathState(k, sq, s.threshold, alpha, beta, slot_row, free, qf, inv, upper, held, m, mh, n, running)


def _path_finish(pa: PathArchive, s: _PathState, C):
    """The ``(t + 1,)`` warm start at the path's end (the archive's solution
    with ``β = 0`` if the path ended non-finite)."""
    start = jnp.concatenate([s.alpha, s.beta[None]])
    fallback = jnp.concatenate([pa.alpha, jnp.zeros((1,), start.dtype)])
    return jnp.where(jnp.all(jnp.isfinite(start)), jnp.clip(start, 0.0, C), fallback)


def path_start(a: Archive, pa: PathArchive, cross, sq, sign, C, config: SolverConfig, active=True):
    """The dual solution of the archive plus the row ``h = sign·d``, by following
    its multiplier ``β`` up from 0 (incremental SVM, Cauwenberghs & Poggio 2001).

    With the free set ``F`` fixed, raising ``β`` moves ``α_F`` by ``−z dβ``,
    ``z = Q_FF⁻¹ D_F h``, ``w`` by ``v dβ`` (``v = h − D_Fᵀz``, ``h`` projected off
    the free rows) and the other margins by ``(D h − Qz) dβ``; the new row's
    margin rises at ``hᵀv = ‖v‖²``. Each step goes to the first event — a free
    ``α_i`` reaches 0 or C (it leaves ``F``), a bound row's margin reaches 1 (it
    joins), the new margin reaches 1 or ``β`` reaches C (the end) — and updates
    ``Q_FF⁻¹`` by one rank-one term: ``O(t·f + f²)`` per step, ``f`` the free
    slots. A few steps replace hundreds of FISTA steps (docs/ranksvm.md, "The
    active-set path"); the caller's FISTA then certifies the point by its
    duality gap, so rounding, a full set of slots or a degenerate step costs
    iterations, never accuracy.

    Args:
      a: the archive.
      pa: its active set (:func:`path_archive`).
      cross: ``(t,)`` ``D_A d``.
      sq: ``‖d‖²``.
      sign: ``±1``: the new row is ``h = sign·d``.
      C: soft-margin weight.
      config: static; ``path_steps`` caps the steps, ``path_tolerance`` sets
        the thresholds.
      active: ``False`` (a problem the caller does not want) takes no step.

    Returns:
      The ``(t + 1,)`` start, the new row's multiplier last (the archive's
      solution with ``β = 0`` when the path ends non-finite or ``active`` is
      False).
    """
    s = jax.lax.while_loop(lambda s: s.running, lambda s: _path_step(a, s, C, config),
                           _path_init(a, pa, sign * cross, sq, active, config))
    return _path_finish(pa, s, C)
