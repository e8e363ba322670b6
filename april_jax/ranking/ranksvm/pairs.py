"""RankSVM: the utility ``w`` of APRIL from ranking constraints (SPEC §3).

Constraint ``i`` says ``a_i ≻ b_i``; its row is ``d_i = u_{a_i} − u_{b_i}``. The
utility ``J(u) = ⟨w, u⟩`` has ``w`` solving the soft-margin problem without bias

    (P)  min_w  F(w) = ½‖w‖² + C Σ_i max(0, 1 − ⟨w, d_i⟩),

whose dual is a box-constrained QP in ``t``-space (``t`` = number of rows)

    (D)  max_α  G(α) = Σ_i α_i − ½ αᵀQα,   0 ≤ α_i ≤ C,   Q = D Dᵀ,   w = Dᵀα.

Everything the solver needs is in ``t``-space once the Gram matrix ``Q`` is formed:
the margins are ``⟨w, d_i⟩ = (Qα)_i`` and ``‖w‖² = αᵀQα``. The solver is FISTA
(accelerated projected gradient; the projection onto the box is a clip) on
``f(α) = −G(α)``, Jacobi-scaled by default (rows of unit Gram diagonal: the box
stays a box), with step ``1/L``, ``L ≥ λ_max`` from a Collatz–Wielandt bound (a
provable upper bound, see :func:`lipschitz_bound`), O'Donoghue–Candès gradient
restarts, and a relative duality-gap stopping test. The gap

    F(w(α)) − G(α) = Σ_i (C − α_i) max(0, 1 − m_i) + α_i max(0, m_i − 1),   m = Qα,

is evaluated as this sum of non-negative complementarity terms, which is exact up
to rounding of ``m`` even when ``F`` is large (``F`` can reach ``C·t``), so the
relative test stays meaningful in float32. Since ``G(α) ≤ F* ≤ F(w(α))``, the
reported ``objective`` is within ``gap`` of the optimum, and, because ``F`` is
1-strongly convex, ``‖w − w*‖ ≤ sqrt(2·gap)``.

Precision. The dual value converges much faster than the primal value of
``w = Dᵀα``: with ``C = 100`` a margin error ``δ`` on a support vector costs up to
``C·δ`` in ``F``. On behaviour-like rows (``‖d_i‖ ≤ √2``, differences of vectors on
the simplex — APRIL's case) float32 reaches relative gaps of ~1e-6. With rows of
large norm and a small optimum (e.g. ``N(0, 9)`` entries, t ≤ D, separable,
``F* ≈ 0.01``) one rounding of a free margin costs more than the tolerance, and
FISTA's gap stops halving (``SolverConfig.patience``); an exact active-set
finish then solves the free rows' equations (:func:`_finish`, at most
``finish_rounds`` Cholesky solves), which brings those problems under the
tolerance (tests/test_ranksvm_scale.py, against cvxpy). Where the margins'
own rounding, ``eps·Σ_j |Q_ij α_j|``, exceeds the tolerance (rows of large
norm with more rows than dimensions, not separable, many ``α_i = C``) t-space
cannot certify the optimum in float32, and forming ``w = Dᵀα`` (rounded at
``eps·Σ_i |α_i d_ik|``) moves ``F`` by more than the tolerance too; with many
more rows than dimensions (t = 100, D = 30; t = 200, D = 50) FISTA stays
unconverged in float64 as well (the dual is degenerate, its solution not
unique, and FISTA's ``w`` approaches ``w*`` slowly). :func:`solve` then runs
a D-space fallback (:func:`_fallback`, ``SolverConfig.fallback_steps``): a
primal–dual interior-point method that keeps ``w`` as its own variable, so
that the margins ``Dw`` round at ``eps·Σ_k |d_ik w_k|``, and an exact
active-set polish of the free rows' margins after each of its steps. Any pair
``(w, α)`` is certified by ``F(w) − G(α) = Σ_i (C − α_i) max(0, 1 − m_i) +
α_i max(0, m_i − 1) + ½‖w − Dᵀα‖²`` (``m = Dw``), in which the rounding of
``Dᵀα`` enters only squared. On ``benchmarks/ranksvm_large_norm.py``'s grid it
certifies every such problem in float32 and float64, within the tolerance of
cvxpy's ``F*``; it runs only on problems that FISTA and the finish leave
unconverged (the others keep their solution bit for bit), in
:func:`solve` only (:func:`solve_gram` has no rows; :func:`solve_pair` and
:func:`solve_pairs` do not run it). What it returns is then its own ``w``,
whose ``Dᵀα`` differs from it by the residual counted in ``gap``, and
``objective``, ``margins`` and ``gap`` computed in D-space. A problem that
still fails the test reports ``converged=False``. APRIL's own rows,
differences of behaviour vectors on the simplex, never meet this. ``w = Dᵀα``
is formed in the rows' precision, so ``F`` re-evaluated at ``w`` in D-space
can differ from a t-space ``objective`` by that rounding.

Masked rows (``mask[i] = False``) are not constraints: they are zeroed before
anything else (so they may hold any values, NaN included) and their ``α_i`` is
pinned to 0 by a zero upper bound.

Every function here solves *one* problem; batch with :func:`jax.vmap`. Inside a
batch the iteration is a fixed-shape ``while_loop``, so a batch runs until its
slowest member converges (or stops); the per-member ``iterations`` say how many
each one needed. On CPU, large batches run fastest in chunks of ~32 problems
(``jax.lax.map(f, xs, batch_size=32)``, with the batch a multiple of 32: a
remainder makes ``lax.map`` copy its whole input): a chunk's matrices stay in
cache and a chunk waits only for its own slowest member. Nothing raises inside
``jit``/``vmap``; arguments are validated eagerly (shapes always, values when they
are concrete), raising ``ValueError``.

:func:`solve_pair` serves AEUS (SPEC §3): the archive's problem plus one new
constraint ``u ≻ u_best`` (``plus``) or ``u_best ≻ u`` (``minus``), solved from the
archive's Gram matrix and warm-started from the archive's own solution.
:func:`solve_pairs` does the same for many candidates through a work queue, so
that a fast problem's slot is reused instead of waiting for the slowest.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.ranking import _linalg
from april_jax._checks import float_dtype

__all__ = [
    "DEFAULT_TOL",
    "PRECONDITIONERS",
    "RESTARTS",
    "PairSolution",
    "Solution",
    "SolverConfig",
    "WARM_STARTS",
    "gram",
    "lipschitz_bound",
    "primal_objective",
    "solve",
    "solve_gram",
    "solve_pair",
    "solve_pairs",
]

Array = jax.Array

#: Momentum restart schemes: O'Donoghue & Candès' gradient test, the
#: function-value test, or plain FISTA.
RESTARTS = ("gradient", "function", "none")

#: Diagonal preconditioners: none, or Jacobi (rows scaled to unit Gram diagonal;
#: the box stays a box, so the projection stays a clip).
PRECONDITIONERS = ("none", "jacobi")

#: Default relative duality-gap tolerance. The reported objective is within
#: ``DEFAULT_TOL · F`` of the optimum, a margin below the 1e-4 accuracy target
#: that float32 reaches reliably on behaviour-like rows.
DEFAULT_TOL = 5e-5


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Static solver settings: they fix loop structure, so they are hashable and
    changing one compiles a new program (the tolerances ``tol``/``atol`` and ``C``
    are dynamic arguments instead).

    Attributes:
      max_iter: cap on FISTA steps (rounded up to a multiple of ``check_every``).
      check_every: FISTA steps per loop body (unrolled); the restart and
        duality-gap tests run once per body. Reductions cost as much as a step
        at these sizes, so testing every step is slower; 8 was fastest on CPU
        at t = 40 (and costs ~8 % more steps than testing every step).
      lipschitz_steps: vectors tried by :func:`lipschitz_bound` (1 = Gershgorin).
      restart: one of :data:`RESTARTS`.
      precondition: one of :data:`PRECONDITIONERS`.
      patience: give up (``converged=False``) when the relative gap has not
        halved for this many steps — it sits at the working precision's floor.
      path_steps: cap on the active-set path's steps (``warm="path"`` of
        :func:`solve_pair` / :func:`solve_pairs`); FISTA goes on from where
        it stops.
      path_tolerance: the path's thresholds, relative: a multiplier within
        ``path_tolerance·C`` of a bound is at the bound, and the new row
        counts as lying in the free rows' span when its projection off them
        has a squared norm below ``path_tolerance·‖d‖²``.
      path_free: the path's free-set slots (at most ``min(t, D)`` are used:
        independent free rows cannot outnumber the dimension); the path stops
        when a row would need one more.
      finish_rounds: rounds of the exact active-set finish (:func:`_finish`)
        tried on a problem that FISTA leaves unconverged; 0 turns it off.
      fallback_steps: cap on the interior-point steps of the D-space fallback
        (:func:`_fallback`) that :func:`solve` runs on a problem FISTA and the
        finish leave unconverged (10–25 steps certified issue 17's problems);
        0 turns it off. :func:`solve_gram` (no rows), :func:`solve_pair` and
        :func:`solve_pairs` never run it.
    """

    max_iter: int = 20_000
    check_every: int = 8
    lipschitz_steps: int = 3
    restart: str = "gradient"
    precondition: str = "jacobi"
    patience: int = 4_000
    path_steps: int = 64
    path_tolerance: float = 1e-5
    path_free: int = 32
    finish_rounds: int = 4
    fallback_steps: int = 40

    def __post_init__(self):
        for name in ("max_iter", "check_every", "lipschitz_steps", "patience", "path_steps", "path_free",
                     "finish_rounds", "fallback_steps"):
            value = getattr(self, name)
            low = 0 if name in ("finish_rounds", "fallback_steps") else 1
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"SolverConfig.{name} must be an int >= {low}, got {value!r}")
        if self.restart not in RESTARTS:
            raise ValueError(f"SolverConfig.restart must be one of {RESTARTS}, got {self.restart!r}")
        tol = self.path_tolerance
        if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0.0 < tol < 0.5:
            raise ValueError(f"SolverConfig.path_tolerance must be a number in (0, 0.5), got {tol!r}")
        if self.precondition not in PRECONDITIONERS:
            raise ValueError(
                f"SolverConfig.precondition must be one of {PRECONDITIONERS}, got {self.precondition!r}"
            )


class Solution(NamedTuple):
    """The record of one RankSVM solve (batched solves give batched fields).

    Attributes:
      w: ``(D,)`` the primal solution ``w = Dᵀα`` (from :func:`solve`'s D-space
        fallback, its own ``w``, within the residual counted in ``gap`` of
        ``Dᵀα``); ``None`` from :func:`solve_gram`, which never sees the rows.
      alpha: ``(t,)`` the dual solution, ``0 ≤ α ≤ C``, exactly 0 on masked rows.
      objective: the primal value ``F(w)`` of problem (P) at the returned ``w``.
      dual_objective: the dual value ``G(α) = Σα − ½αᵀQα`` (a lower bound on ``F*``).
      gap: the duality gap ``F(w) − G(α) ≥ 0`` (computed as a sum of non-negative
        terms, see the module docstring).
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
# Validation (eager, before anything is traced).
# --------------------------------------------------------------------------- #


def _check_positive_scalar(name: str, value, allow_zero: bool = False) -> None:
    if isinstance(value, jax.core.Tracer):
        return  # Traced values are not known until run time; nothing raises there.
    arr = np.asarray(value)
    real_number = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    if arr.ndim != 0 or not real_number:
        raise ValueError(f"{name} must be a real scalar, got {value!r}")
    v = float(arr)
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not (ok and math.isfinite(v)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {v!r}")


def _check_common(C, tol, atol, config) -> None:
    _check_positive_scalar("C", C)
    _check_positive_scalar("tol", tol)
    _check_positive_scalar("atol", atol, allow_zero=True)
    if not isinstance(config, SolverConfig):
        raise ValueError(f"config must be a SolverConfig, got {type(config).__name__}")


def _check_rows(name: str, x) -> tuple[int, int]:
    shape = np.shape(x)
    if len(shape) != 2 or shape[0] < 1 or shape[1] < 1:
        raise ValueError(f"{name} must be a (t, D) matrix with t, D >= 1, got shape {shape}")
    return shape


def _check_mask(mask, t: int, name: str = "mask") -> None:
    shape = np.shape(mask)
    if shape != (t,):
        raise ValueError(f"{name} must have shape ({t},) to match the rows, got {shape}")
    if jnp.result_type(mask) != jnp.bool_:
        raise ValueError(f"{name} must be boolean, got dtype {jnp.result_type(mask)}")


def _check_vector(name: str, x, n: int) -> None:
    if x is not None and np.shape(x) != (n,):
        raise ValueError(f"{name} must be None or have shape ({n},), got {np.shape(x)}")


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
    (benchmarks/throughput_ranksvm.py prints the mean bound / λ_max on its
    behaviour-like problems for one vector and for three). The minimum
    over the ``steps`` vectors tried is returned, so the bound is never looser than
    Gershgorin's, and it is provable, not estimated.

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
    """``F(w) = ½‖w‖² + C Σ_i max(0, 1 − ⟨w, d_i⟩)`` over the real rows, in D-space."""
    diffs = jnp.asarray(diffs)
    rows = jnp.where(mask[:, None], diffs, 0)
    hinge = jnp.where(mask, jnp.maximum(0.0, 1.0 - rows @ w), 0.0)
    return 0.5 * jnp.vdot(w, w) + C * jnp.sum(hinge)


def _summary(alpha, q_alpha, C, real):
    """Primal value, dual value and gap from ``α`` and ``Qα`` (t-space)."""
    hinge = jnp.where(real, jnp.maximum(0.0, 1.0 - q_alpha), 0.0)
    over = jnp.where(real, jnp.maximum(0.0, q_alpha - 1.0), 0.0)
    quad = jnp.vdot(alpha, q_alpha)
    primal = 0.5 * quad + C * jnp.sum(hinge)
    dual = jnp.sum(alpha) - 0.5 * quad
    gap = jnp.sum((C - alpha) * hinge + alpha * over)
    return primal, dual, gap


def _jacobi_scale(diagonal: Array, real: Array, precondition: str) -> Array:
    """``s_i = 1/sqrt(Q_ii)`` on real non-zero rows (Jacobi), 1 elsewhere."""
    if precondition == "none":
        return jnp.ones_like(diagonal)
    usable = real & (diagonal > 0)
    return jnp.where(usable, jax.lax.rsqrt(jnp.where(usable, diagonal, 1.0)), 1.0)


# --------------------------------------------------------------------------- #
# The iteration: a problem, its state, and one block of FISTA steps.
# --------------------------------------------------------------------------- #


class _Problem(NamedTuple):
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


class _State(NamedTuple):
    k: Array  # int32, steps taken
    b: Array  # β_k
    qb: Array  # Q̃β_k
    b_prev: Array  # β_{k−1}
    qb_prev: Array
    theta: Array  # FISTA's θ_k
    best_b: Array  # the iterate with the smallest relative gap so far
    best_qb: Array
    best_ratio: Array
    ref_ratio: Array  # the relative gap at its last halving
    since: Array  # steps since that halving
    done: Array  # the gap test passed at the last check
    best_done: Array  # ... and at the best iterate


def _make_problem(q_scaled, scale, lipschitz, real, C, tol, atol) -> _Problem:
    dtype = q_scaled.dtype
    upper = jnp.where(real, C / scale, 0.0).astype(dtype)
    step = 1.0 / jnp.maximum(lipschitz, jnp.finfo(dtype).tiny)
    return _Problem(q_scaled, scale, upper, step, C, real, tol, atol)


def _gram_problem(q, real, C, tol, atol, config) -> _Problem:
    """The scaled problem of a (masked) Gram matrix ``q``."""
    scale = _jacobi_scale(jnp.diagonal(q), real, config.precondition)
    q_scaled = q * scale[:, None] * scale[None, :]
    return _make_problem(q_scaled, scale, lipschitz_bound(q_scaled, config.lipschitz_steps), real, C, tol, atol)


def _unscale(p: _Problem, b, qb):
    # α = s ⊙ β, clipped so that rounding never puts it above C; Qα = (Q̃β) / s.
    return jnp.minimum(p.scale * b, p.C), qb / p.scale


def _measure(p: _Problem, b, qb):
    primal, _, gap = _summary(*_unscale(p, b, qb), p.C, p.real)
    ratio = gap / jnp.maximum(jnp.abs(primal), jnp.finfo(b.dtype).tiny)
    return ratio, gap <= p.tol * jnp.abs(primal) + p.atol


def _start(p: _Problem, alpha0) -> _State:
    b = jnp.clip(jnp.where(p.real, alpha0 / p.scale, 0.0), 0.0, p.upper)
    qb = p.q @ b
    ratio, done = _measure(p, b, qb)
    zero = jnp.zeros((), jnp.int32)
    return _State(zero, b, qb, b, qb, jnp.ones((), b.dtype), b, qb, ratio, ratio, zero, done, done)


def _block(p: _Problem, s: _State, check_every: int, restart: str) -> _State:
    """``check_every`` FISTA steps (unrolled), then the restart and gap tests.

    One matrix-vector product per step: the extrapolated point's gradient uses
    ``Q̃y = Q̃β_k + m (Q̃β_k − Q̃β_{k−1})`` (``m`` the momentum), so only ``Q̃β_{k+1}``
    is computed. The restart test (a reduction, costly next to a step at these
    sizes) and the gap test run on the last step of the block.
    """
    b, qb, b_prev, qb_prev, theta = s.b, s.qb, s.b_prev, s.qb_prev, s.theta
    for j in range(check_every):
        theta_next = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * theta * theta))
        momentum = (theta - 1.0) / theta_next
        y = b + momentum * (b - b_prev)
        qy = qb + momentum * (qb - qb_prev)
        b_next = jnp.clip(y - p.step * (qy - p.scale), 0.0, p.upper)
        qb_next = p.q @ b_next
        if j == check_every - 1 and restart != "none":
            if restart == "gradient":
                # O'Donoghue & Candès: restart when the step opposes the momentum.
                reset = jnp.vdot(y - b_next, b_next - b) > 0.0
            else:
                f_next = 0.5 * jnp.vdot(b_next, qb_next) - jnp.vdot(p.scale, b_next)
                f_now = 0.5 * jnp.vdot(b, qb) - jnp.vdot(p.scale, b)
                reset = f_next > f_now
            theta_next = jnp.where(reset, jnp.ones_like(theta_next), theta_next)
        b, qb, b_prev, qb_prev, theta = b_next, qb_next, b, qb, theta_next
    ratio, done = _measure(p, b, qb)
    better = ratio < s.best_ratio
    halved = ratio <= 0.5 * s.ref_ratio
    return _State(
        k=s.k + check_every,
        b=b,
        qb=qb,
        b_prev=b_prev,
        qb_prev=qb_prev,
        theta=theta,
        best_b=jnp.where(better, b, s.best_b),
        best_qb=jnp.where(better, qb, s.best_qb),
        best_ratio=jnp.where(better, ratio, s.best_ratio),
        ref_ratio=jnp.where(halved, ratio, s.ref_ratio),
        since=jnp.where(halved, 0, s.since + check_every),
        done=done,
        best_done=jnp.where(better, done, s.best_done),
    )


def _running(s: _State, config: SolverConfig):
    return (s.k < config.max_iter) & jnp.logical_not(s.done) & (s.since < config.patience)


def _outcome(p: _Problem, s: _State):
    """``(α, Qα, iterations, converged)`` of the best iterate."""
    alpha, q_alpha = _unscale(p, s.best_b, s.best_qb)
    return alpha, q_alpha, s.k, s.best_done


#: A free row joins the finish's system when its Schur complement against the
#: rows taken before it is above this fraction of its (unit) scaled diagonal;
#: the others lie in those rows' span and keep their multiplier.
_FINISH_PIVOT = 1e-5

#: Refinement steps per finish round.
_FINISH_REFINE = 2


def _greedy_cholesky(q, candidate, threshold):
    """``(L, kept)``: the Cholesky factor of ``q`` over a linearly independent
    subset ``kept`` of the ``candidate`` rows, taken greedily in order (a row is
    kept when its Schur complement against the kept rows before it exceeds
    ``threshold·q_jj``). ``L`` is lower triangular with unit diagonal on the rows
    not kept and zeros off it, so ``L Lᵀ = Q_KK ⊕ I``."""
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


def _finish_round(p: _Problem, b, qb):
    """One primal-dual active-set step (Hintermüller–Ito–Kunisch) on the scaled problem.

    The sets are read off ``z = β − ∇f(β) = β − (Q̃β − s)``: ``z ≤ 0`` at 0,
    ``z ≥ upper`` at the upper bound, free otherwise (rows with a zero Gram
    diagonal, which no ``w`` can move, go to the upper bound). The free rows
    that are linearly independent (:func:`_greedy_cholesky`; with more free
    rows than dimensions the dual's solution is not unique) then solve
    ``Q̃_KK β_K = s_K ⊙ target − Q̃_K,rest β_rest`` exactly (a Cholesky solve
    and refinement steps); the dependent free rows keep their multiplier. The
    target margin is 1 plus two roundings of the sum that computes it (as
    :func:`_margin_target`): a free margin rounded just below 1 would cost
    ``(C − α_i)(1 − m_i)`` in the gap, enough in float32 to fail the test at
    the optimum; just above 1 it costs only ``α_i(m_i − 1)``.
    """
    dtype = b.dtype
    usable = p.real & (jnp.diagonal(p.q) > 0)
    z = b - (qb - p.scale)
    free = usable & (z > 0) & (z < p.upper)
    low, kept = _greedy_cholesky(p.q, free, _FINISH_PIVOT)
    fixed = jnp.where(free, b, jnp.where(p.real & ((z >= p.upper) | ~usable), p.upper, 0.0))
    fixed = jnp.where(kept, 0.0, fixed)
    target = p.scale + 2 * jnp.finfo(dtype).eps * (jnp.abs(p.q) @ jnp.abs(b))
    q_kk = jnp.where(kept[:, None] & kept[None, :], p.q, 0.0)
    rhs = jnp.where(kept, target - p.q @ fixed, 0.0)

    def solve(r):
        y = _linalg.solve_triangular(low, r, lower=True)
        return _linalg.solve_triangular(low.T, y, lower=False)

    x = solve(rhs)
    for _ in range(_FINISH_REFINE):
        x = x + solve(rhs - jnp.where(kept, q_kk @ x, x))
    new_b = jnp.clip(jnp.where(kept, x, fixed), 0.0, p.upper)
    ok = jnp.all(jnp.isfinite(new_b))
    new_b = jnp.where(ok, new_b, b)
    return new_b, p.q @ new_b


def _finish(p: _Problem, b, qb, done, rounds: int):
    """An exact active-set finish for a problem FISTA left unconverged.

    In float32, FISTA's margins are accurate to about one rounding, and with
    rows of large norm and a small optimum a rounding of a free margin costs
    more than the gap tolerance (``C·δ`` per row against ``tol·F``): the gap
    stops halving and FISTA gives up. Starting from its best iterate, up to
    ``rounds`` active-set steps (:func:`_finish_round`) solve the free rows'
    equations exactly; the best point by relative gap is kept, so the finish
    never makes a solve worse, and ``converged`` is still the gap test
    ``gap ≤ tol·F + atol`` at the returned point. Returns ``(β, Q̃β, converged)``.
    """
    ratio0, _ = _measure(p, b, qb)

    def body(c):
        i, b_c, qb_c, best_b, best_qb, best_ratio, best_done = c
        b_c, qb_c = _finish_round(p, b_c, qb_c)
        ratio, ok = _measure(p, b_c, qb_c)
        better = ratio < best_ratio
        return (i + 1, b_c, qb_c, jnp.where(better, b_c, best_b), jnp.where(better, qb_c, best_qb),
                jnp.where(better, ratio, best_ratio), jnp.where(better, ok, best_done))

    init = (jnp.zeros((), jnp.int32), b, qb, b, qb, ratio0, done)
    *_, b, qb, _, done = jax.lax.while_loop(lambda c: (c[0] < rounds) & ~c[6], body, init)
    return b, qb, done


def _iterate(p: _Problem, alpha0, config: SolverConfig):
    """FISTA until the gap test passes, ``max_iter``, or no progress for
    ``patience``; then, if it did not pass, the exact finish (:func:`_finish`)."""
    state = jax.lax.while_loop(
        lambda s: _running(s, config),
        lambda s: _block(p, s, config.check_every, config.restart),
        _start(p, alpha0),
    )
    if config.finish_rounds:
        b, qb, done = _finish(p, state.best_b, state.best_qb, state.best_done, config.finish_rounds)
        state = state._replace(best_b=b, best_qb=qb, best_done=done)
    return _outcome(p, state)


def _queue(load, n: int, config: SolverConfig, slots: int, refill: int, count=None):
    """Solve ``n`` problems ``slots`` at a time; a stopped problem's slot takes the next.

    ``count`` (dynamic, ``≤ n``; default ``n``): only problems ``0 … count−1``
    are solved; the outputs of the others stay zero (not converged).

    A vmapped batch runs until its slowest member stops, so with iteration counts
    that vary by 2× inside a batch half of the work is wasted. Here the batch is a
    set of slots: after every block, stopped problems are written out; once
    ``refill // 2`` slots are empty, up to ``refill`` of them are loaded with the
    next problems (``load(idx)`` returns the batched ``_Problem`` and warm starts
    of problems ``idx``). Returns the batched ``(α, Qα, iterations, converged)``
    of all ``n``, each problem having taken exactly the steps it would alone.
    """
    width = min(slots, n)
    refill = min(refill, width)
    threshold = max(1, refill // 2)
    block = jax.vmap(lambda p, s: _block(p, s, config.check_every, config.restart))
    running = jax.vmap(lambda s: _running(s, config))

    def fetch(idx):
        p, alpha0 = load(idx)
        return p, jax.vmap(_start)(p, alpha0)

    count = jnp.asarray(n if count is None else count, jnp.int32)
    first = jnp.arange(width, dtype=jnp.int32)
    problems, states = fetch(jnp.minimum(first, n - 1))
    t, dtype = states.b.shape[1], states.b.dtype
    out = (jnp.zeros((n, t), dtype), jnp.zeros((n, t), dtype), jnp.zeros(n, jnp.int32), jnp.zeros(n, bool))
    slot = jnp.where(first < count, first, n)  # the problem in each slot; n = empty

    def load_into(args):
        problems, states, slot, nxt = args
        empty = slot >= n
        pos = jnp.argsort(jnp.logical_not(empty), stable=True)[:refill]  # empty slots first
        new = nxt + jnp.arange(refill, dtype=jnp.int32)
        ok = empty[pos] & (new < count)
        fresh_p, fresh_s = fetch(jnp.minimum(new, n - 1))
        target = jnp.where(ok, pos, width)  # out of range: dropped

        def put(old, value):
            return old.at[target].set(value, mode="drop")

        problems = jax.tree_util.tree_map(put, problems, fresh_p)
        states = jax.tree_util.tree_map(put, states, fresh_s)
        slot = put(slot, new)
        return problems, states, slot, nxt + jnp.sum(ok, dtype=jnp.int32)

    def body(carry):
        problems, states, slot, nxt, out = carry
        # Only running problems advance (a warm start may already be converged).
        advance = running(states)
        states = jax.tree_util.tree_map(
            lambda new, old: jnp.where(advance.reshape((-1,) + (1,) * (new.ndim - 1)), new, old),
            block(problems, states),
            states,
        )
        stop = jnp.logical_not(running(states)) & (slot < n)
        result = jax.vmap(_outcome)(problems, states)
        where = jnp.where(stop, slot, n)
        out = tuple(o.at[where].set(r, mode="drop") for o, r in zip(out, result))
        slot = jnp.where(stop, n, slot)
        # Refill once enough slots are empty (every refill costs the same few
        # dozen small gathers and scatters, whatever the number of slots filled).
        refilling = (nxt < count) & (jnp.sum(slot >= n) >= threshold)
        problems, states, slot, nxt = jax.lax.cond(
            refilling, load_into, lambda a: a, (problems, states, slot, nxt)
        )
        return problems, states, slot, nxt, out

    init = (problems, states, slot, jnp.minimum(jnp.int32(width), count), out)
    *_, out = jax.lax.while_loop(lambda c: jnp.any(c[2] < n), body, init)
    if config.finish_rounds:
        out = _finish_queue(load, out, count, width, config.finish_rounds)
    return out


def _finish_queue(load, out, count, width: int, rounds: int):
    """:func:`_finish` on the queue's unconverged problems, ``width`` at a time
    (a loop that runs zero times when every problem converged)."""
    alpha, q_alpha, k, done = out
    n = alpha.shape[0]
    todo = ~done & (jnp.arange(n) < count)
    order = jnp.argsort(~todo, stable=True).astype(jnp.int32)  # the unconverged first
    n_todo = jnp.sum(todo, dtype=jnp.int32)
    finish = jax.vmap(lambda p, b, qb: _finish(p, b, qb, jnp.zeros((), bool), rounds))

    def body(c):
        start, alpha, q_alpha, done = c
        pos = start + jnp.arange(width, dtype=jnp.int32)
        idx = order[jnp.minimum(pos, n - 1)]
        p, _ = load(idx)
        b = jnp.where(p.real, alpha[idx] / p.scale, 0.0)
        b, qb, ok = finish(p, b, jax.vmap(jnp.matmul)(p.q, b))
        new_alpha, new_qa = jax.vmap(_unscale)(p, b, qb)
        target = jnp.where(pos < n_todo, idx, n)  # out of range: dropped
        return (start + width, alpha.at[target].set(new_alpha, mode="drop"),
                q_alpha.at[target].set(new_qa, mode="drop"), done.at[target].set(ok, mode="drop"))

    _, alpha, q_alpha, done = jax.lax.while_loop(
        lambda c: c[0] < n_todo, body, (jnp.zeros((), jnp.int32), alpha, q_alpha, done))
    return alpha, q_alpha, k, done


# --------------------------------------------------------------------------- #
# The D-space fallback: an interior-point method with w as its own variable.
# --------------------------------------------------------------------------- #

#: Active-set rounds of the fallback's polish (:func:`_polish`) per interior-point step.
_POLISH_ROUNDS = 3

#: Refinement steps of the polish's solve (its first solve included).
_POLISH_REFINE = 3


def _polish_target(rows, v):
    """The margin the polish's free rows are solved to: 1 plus twice the
    typical rounding of ``⟨d_i, v⟩``, ``eps·‖d_i ⊙ v‖₂``. A free margin that
    lands below 1 costs ``(C − α_i)(1 − m_i)`` in the gap, above 1 only
    ``α_i(m_i − 1)``; the worst-case bound ``eps·Σ_k |d_ik v_k|`` of
    :func:`_finish_round`, with ``|v|`` large, costs more than the tolerance
    in float32 on issue 17's problems (t = 120, D = 60: 2 of 10 unconverged)."""
    return 1.0 + 2 * jnp.finfo(rows.dtype).eps * jnp.sqrt((rows * rows) @ (v * v))


#: Fraction of the step to the boundary that an interior-point step takes.
_INTERIOR_STEP = 0.99


def _certificate(rows, real, C, w, alpha):
    """``(F(w), gap)`` of a primal point ``w`` and a dual point ``0 ≤ α ≤ C``, in D-space.

    For any ``w`` and any ``α`` in the box, with ``m = Dw`` and ``v = Dᵀα``,

        F(w) − G(α) = Σ_i (C − α_i) max(0, 1 − m_i) + α_i max(0, m_i − 1) + ½‖w − v‖²

    exactly (expand ``G(α) = Σα − ½‖v‖²`` around ``w``). The margins are
    rounded at ``eps·Σ_k |d_ik w_k|``, and the rounding of ``v`` enters only
    through the last, quadratic term, so an ``α`` near the optimum certifies
    ``w`` even where ``v``'s rounding (``eps·Σ_i |α_i d_ik|``, with ``α_i = C``
    on many rows) moves ``F(v)`` by more than the tolerance.
    """
    m = rows @ w
    hinge = jnp.where(real, jnp.maximum(0.0, 1.0 - m), 0.0)
    over = jnp.where(real, jnp.maximum(0.0, m - 1.0), 0.0)
    r = w - alpha @ rows
    primal = 0.5 * jnp.vdot(w, w) + C * jnp.sum(hinge)
    gap = jnp.sum((C - alpha) * hinge + alpha * over) + 0.5 * jnp.vdot(r, r)
    return primal, gap


def _ratio(primal, gap, tol, atol):
    ratio = gap / jnp.maximum(jnp.abs(primal), jnp.finfo(gap.dtype).tiny)
    return ratio, gap <= tol * jnp.abs(primal) + atol


class _Interior(NamedTuple):
    """The fallback's state: the primal-dual interior point and the best
    certified pair ``(w, α)`` so far."""

    k: Array  # int32 interior-point steps
    w: Array  # (D,) the primal point, its own variable
    alpha: Array  # (t,) 0 < α < C, the multipliers of ⟨w, d_i⟩ + ξ_i ≥ 1
    nu: Array  # (t,) C − α, its own variable (C − α rounds to 0 near C)
    s: Array  # (t,) ⟨w, d_i⟩ + ξ_i − 1 ≥ 0
    xi: Array  # (t,) ξ_i ≥ 0, the hinge
    best_w: Array
    best_alpha: Array
    best_ratio: Array
    best_done: Array
    finite: Array  # the last step was finite


def _newton(rows, real, sigma):
    """A solver of the interior point's reduced Newton system.

    With ``Σ = ξ/ν + s/α`` (diagonal), ``Δα = Σ⁻¹(ρ − DΔw)`` and
    ``(I + DᵀΣ⁻¹D) Δw = −r_w + DᵀΣ⁻¹ρ``. With more rows than dimensions the
    ``D × D`` matrix is factored, otherwise the ``t × t`` one ``Q + Σ``
    (then ``(Q + Σ)Δα = ρ + D r_w``, ``Δw = DᵀΔα − r_w``); both through a QR
    factorisation of a stacked square root (``Σ⁻¹`` spans many orders of
    magnitude near the optimum, where a Cholesky factorisation of the normal
    matrix loses definiteness in float32). Returns ``solve(ρ, r_w) → (Δw, Δα)``.
    """
    t, d = rows.shape
    dtype = rows.dtype
    sigma = jnp.where(real, sigma, 1.0)

    def tri(r, v):
        y = _linalg.solve_triangular(r.T, v, lower=True)
        return _linalg.solve_triangular(r, y, lower=False)

    if t > d:
        inv = jnp.where(real, 1.0 / sigma, 0.0)
        r = _linalg.qr_r(jnp.concatenate([jnp.sqrt(inv)[:, None] * rows, jnp.eye(d, dtype=dtype)]))

        def solve(rho, r_w):
            dw = tri(r, (inv * rho) @ rows - r_w)
            return dw, jnp.where(real, inv * (rho - rows @ dw), 0.0)
    else:
        r = _linalg.qr_r(jnp.concatenate([rows.T, jnp.diag(jnp.sqrt(sigma))]))

        def solve(rho, r_w):
            da = jnp.where(real, tri(r, rho + rows @ r_w), 0.0)
            return da @ rows - r_w, da

    return solve


def _interior_step(rows, real, C, st: _Interior):
    """One Mehrotra predictor–corrector step on the primal–dual pair

        min ½‖w‖² + C Σξ  s.t.  Dw + ξ − 1 = s ≥ 0, ξ ≥ 0;   w = Dᵀα, α + ν = C, α, ν ≥ 0,

    with ``w`` a variable of its own: the margins ``Dw`` are then rounded in
    D-space, and the dual residual ``w − Dᵀα`` costs only its square in the
    gap (:func:`_certificate`). Masked rows hold dummy values (1) that never
    move. Returns ``(w, α, ν, s, ξ)`` after the step."""
    w, alpha, nu, s, xi = st.w, st.alpha, st.nu, st.s, st.xi
    dtype = w.dtype
    n = jnp.maximum(jnp.sum(real), 1).astype(dtype)
    r_p = jnp.where(real, rows @ w + xi - 1.0 - s, 0.0)
    r_w = w - jnp.where(real, alpha, 0.0) @ rows
    r_x = jnp.where(real, C - alpha - nu, 0.0)
    mu = jnp.sum(jnp.where(real, alpha * s + nu * xi, 0.0)) / (2 * n)
    solve = _newton(rows, real, xi / nu + s / alpha)

    def direction(c_l, c_u):
        rho = jnp.where(real, -r_p - (c_u + xi * r_x) / nu + c_l / alpha, 0.0)
        dw, da = solve(rho, r_w)
        ds = jnp.where(real, (c_l - s * da) / alpha, 0.0)
        dnu = jnp.where(real, -r_x - da, 0.0)
        dxi = jnp.where(real, (c_u - xi * dnu) / nu, 0.0)
        return dw, da, dnu, ds, dxi

    def longest(da, dnu, ds, dxi):
        out = jnp.asarray(1.0, dtype)
        for x, dx in ((alpha, da), (nu, dnu), (s, ds), (xi, dxi)):
            neg = real & (dx < 0)
            out = jnp.minimum(out, jnp.min(jnp.where(neg, -x / jnp.where(neg, dx, -1.0), jnp.inf)))
        return out

    dw, da, dnu, ds, dxi = direction(-alpha * s, -nu * xi)
    step = longest(da, dnu, ds, dxi)
    mu_aff = jnp.sum(jnp.where(real, (alpha + step * da) * (s + step * ds) + (nu + step * dnu) * (xi + step * dxi),
                               0.0)) / (2 * n)
    target = (mu_aff / jnp.maximum(mu, jnp.finfo(dtype).tiny)) ** 3 * mu
    dw, da, dnu, ds, dxi = direction(target - alpha * s - da * ds, target - nu * xi - dnu * dxi)
    step = _INTERIOR_STEP * longest(da, dnu, ds, dxi)
    return w + step * dw, alpha + step * da, nu + step * dnu, s + step * ds, xi + step * dxi


def _polish(rows, q, real, C, w, alpha, upper, lower, tol, atol):
    """Exact active-set steps from the interior point's sets, in D-space.

    ``upper`` (``α = C``) and ``lower`` (``α = 0``) are read off the interior
    point (``ν < ξ``, ``α < s``); the other rows are free. The free rows
    that are linearly independent (:func:`_greedy_cholesky`) solve
    ``⟨w, d_i⟩ = 1`` for ``w = w_fixed + Σ_K λ_i d_i`` (a Cholesky solve of
    ``Q_KK`` and refinement steps whose residuals are computed in D-space);
    the dependent free rows keep their multiplier. The target margin is just
    above 1 (:func:`_polish_target`). Then
    rows move between the sets (a bound row on the wrong side of margin 1
    becomes free, a free multiplier outside the box goes to that bound) for
    :data:`_POLISH_ROUNDS` rounds. Returns the best ``(w, α, ratio, done)``.
    """
    dtype = w.dtype
    zero = jnp.zeros((), dtype)
    best = (w, alpha, jnp.asarray(jnp.inf, dtype), jnp.zeros((), bool))
    for _ in range(_POLISH_ROUNDS):
        free = real & ~upper & ~lower
        low, kept = _greedy_cholesky(q, free, _FINISH_PIVOT)
        fixed = jnp.where(upper, C, jnp.where(free & ~kept, jnp.clip(alpha, 0.0, C), zero))
        v = fixed @ rows
        lam = jnp.zeros_like(alpha)
        for _ in range(_POLISH_REFINE):
            target = _polish_target(rows, v)
            r = jnp.where(kept, target - rows @ v, 0.0)
            y = _linalg.solve_triangular(low, r, lower=True)
            step = jnp.where(kept, _linalg.solve_triangular(low.T, y, lower=False), 0.0)
            lam, v = lam + step, v + step @ rows
        raw = jnp.where(kept, lam, fixed)
        alpha = jnp.where(real, jnp.clip(raw, 0.0, C), 0.0)
        ok = jnp.all(jnp.isfinite(v)) & jnp.all(jnp.isfinite(alpha))
        ratio, done = _ratio(*_certificate(rows, real, C, v, alpha), tol, atol)
        better = ok & (ratio < best[2])
        best = tuple(jnp.where(better, new, old) for new, old in zip((v, alpha, ratio, done), best))
        m = rows @ v
        upper = real & ((upper & (m < 1.0)) | (free & (raw > C)))
        lower = real & ((lower & (m > 1.0)) | (free & (raw < 0.0)))
    return best


def _fallback(rows, q, real, C, tol, atol, skip, steps: int):
    """The D-space fallback for a problem FISTA and the finish leave unconverged.

    In t-space the margins ``Qα`` round at ``eps·Σ_j |Q_ij α_j|``, and
    ``w = Dᵀα`` at ``eps·Σ_i |α_i d_ik|``; with rows of large norm, more rows
    than dimensions and many ``α_i = C`` (not separable) either rounding
    moves ``F`` by more than the tolerance in float32, and there the dual is
    degenerate, which slows FISTA in float64 too. Here a primal–dual
    interior-point method (:func:`_interior_step`, ~10–25 steps, each one QR
    factorisation) keeps ``w`` as its own variable, and after every step an
    exact active-set polish (:func:`_polish`) solves the free rows' margins
    in D-space. Every candidate ``(w, α)`` is certified by
    :func:`_certificate`; the best is kept. ``skip`` (the caller's problem
    converged) runs no step. Returns ``(w, α, converged, ratio)``.
    """
    t, _ = rows.shape
    dtype = rows.dtype
    one = jnp.ones(t, dtype)
    alpha = jnp.where(real, C / 2, 1.0) * one
    w = jnp.where(real, alpha, 0.0) @ rows
    m = rows @ w
    s = jnp.where(real, jnp.maximum(m - 1.0, 0.0) + 1.0, 1.0)
    xi = jnp.where(real, jnp.maximum(1.0 - m, 0.0) + 1.0, 1.0)
    inf = jnp.asarray(jnp.inf, dtype)
    init = _Interior(jnp.zeros((), jnp.int32), w, alpha, alpha, s, xi, w, jnp.where(real, alpha, 0.0), inf,
                     jnp.zeros((), bool), jnp.ones((), bool))

    def body(st: _Interior) -> _Interior:
        w, alpha, nu, s, xi = point = _interior_step(rows, real, C, st)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in point]))
        a = jnp.where(real, jnp.clip(alpha, 0.0, C), 0.0)
        ratio, done = _ratio(*_certificate(rows, real, C, w, a), tol, atol)
        cand = (w, a, jnp.where(finite, ratio, inf), done & finite)
        pol = _polish(rows, q, real, C, w, a, real & (nu < xi), real & (alpha < s) & (nu >= xi), tol, atol)
        pol = pol[:2] + (jnp.where(finite, pol[2], inf), pol[3] & finite)
        for c in (cand, pol):
            better = c[2] < st.best_ratio
            st = st._replace(best_w=jnp.where(better, c[0], st.best_w),
                             best_alpha=jnp.where(better, c[1], st.best_alpha),
                             best_ratio=jnp.where(better, c[2], st.best_ratio),
                             best_done=jnp.where(better, c[3], st.best_done))
        # A non-finite step ends the loop; the point before it is kept.
        w, alpha, nu, s, xi = (jnp.where(finite, new, old) for new, old in zip(point, st[1:6]))
        return st._replace(k=st.k + 1, w=w, alpha=alpha, nu=nu, s=s, xi=xi, finite=finite)

    st = jax.lax.while_loop(lambda st: ~skip & (st.k < steps) & ~st.best_done & st.finite, body, init)
    return st.best_w, st.best_alpha, st.best_done, st.best_ratio


def _record(w, alpha, q_alpha, C, real, k, converged) -> Solution:
    primal, dual, gap = _summary(alpha, q_alpha, C, real)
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


def _leaves(dtype, *values):
    return tuple(jnp.asarray(v, dtype) for v in values)


# --------------------------------------------------------------------------- #
# One problem per call (vmap to batch).
# --------------------------------------------------------------------------- #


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
      config: static :class:`SolverConfig`.

    Returns:
      A :class:`Solution` with ``w=None``.
    """
    shape = np.shape(gram)
    if len(shape) != 2 or shape[0] != shape[1] or shape[0] < 1:
        raise ValueError(f"gram must be a square (t, t) matrix with t >= 1, got shape {shape}")
    _check_mask(mask, shape[0])
    _check_vector("alpha0", alpha0, shape[0])
    _check_common(C, tol, atol, config)
    return _solve_gram(gram, mask, C, alpha0, tol, atol, config)


@functools.partial(jax.jit, static_argnums=6)
def _solve_gram(gram, mask, C, alpha0, tol, atol, config):
    gram = jnp.asarray(gram)
    dtype = float_dtype(gram)
    q = jnp.where(mask[:, None] & mask[None, :], gram, 0).astype(dtype)
    C, tol, atol = _leaves(dtype, C, tol, atol)
    start = jnp.zeros(q.shape[0], dtype) if alpha0 is None else jnp.asarray(alpha0, dtype)
    p = _gram_problem(q, mask, C, tol, atol, config)
    alpha, q_alpha, k, done = _iterate(p, start, config)
    return _record(None, alpha, q_alpha, C, mask, k, done)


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
    ``w = Dᵀα``. Batch with ``jax.vmap`` (over any of ``diffs``, ``mask``, ``C``,
    ``alpha0``, ``tol``, ``atol``).

    Args:
      diffs: ``(t, D)``; row ``i`` = preferred minus less-preferred behaviour.
      mask: ``(t,)`` bool, the real rows (fixed capacity; masked rows never matter).
      C: soft-margin weight ``> 0`` (SPEC default 100).
      alpha0: optional ``(t,)`` warm start (e.g. a previous solution's ``alpha``).
      tol, atol, config: see :func:`solve_gram`.

    Returns:
      A :class:`Solution` (``w`` is ``(D,)``).
    """
    t, _ = _check_rows("diffs", diffs)
    _check_mask(mask, t)
    _check_vector("alpha0", alpha0, t)
    _check_common(C, tol, atol, config)
    return _solve(diffs, mask, C, alpha0, tol, atol, config)


@functools.partial(jax.jit, static_argnums=6)
def _solve(diffs, mask, C, alpha0, tol, atol, config):
    diffs = jnp.asarray(diffs)
    rows = jnp.where(mask[:, None], diffs, 0).astype(float_dtype(diffs))
    q = rows @ rows.T
    sol = _solve_gram(q, mask, C, alpha0, tol, atol, config)
    sol = sol._replace(w=sol.alpha @ rows)
    if not config.fallback_steps:
        return sol
    # Only a problem that FISTA and the finish left unconverged takes a step;
    # the others keep their solution bit for bit.
    C, tol, atol = _leaves(rows.dtype, C, tol, atol)
    w, alpha, done, ratio = _fallback(rows, q, mask, C, tol, atol, sol.converged, config.fallback_steps)
    take = ~sol.converged & (done | (ratio < sol.gap / jnp.maximum(jnp.abs(sol.objective),
                                                                   jnp.finfo(rows.dtype).tiny)))
    primal, gap = _certificate(rows, mask, C, w, alpha)
    new = Solution(w=w, alpha=alpha, objective=primal, dual_objective=primal - gap, gap=gap,
                   margins=jnp.where(mask, rows @ w, 0.0), iterations=sol.iterations, converged=done)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b), new, sol)


class _Archive(NamedTuple):
    """What the AEUS pair problems share: the archive's rows, scaled Gram matrix,
    Jacobi scale and Lipschitz bound, and its solution."""

    rows: Array  # (t, D), masked rows zeroed
    real: Array  # (t,)
    q: Array  # (t, t) the Gram matrix, masked rows and columns zero
    q_scaled: Array  # (t, t)
    scale: Array  # (t,)
    lipschitz: Array  # ()
    alpha: Array  # (t,)


def _archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config) -> _Archive:
    real = archive_mask
    rows = jnp.where(real[:, None], archive_diffs, 0).astype(dtype)
    if archive_gram is None:
        q = rows @ rows.T
    else:
        q = jnp.where(real[:, None] & real[None, :], archive_gram, 0).astype(dtype)
    scale = _jacobi_scale(jnp.diagonal(q), real, config.precondition)
    q_scaled = q * scale[:, None] * scale[None, :]
    lipschitz = lipschitz_bound(q_scaled, config.lipschitz_steps)
    t = rows.shape[0]
    alpha = jnp.zeros(t, dtype) if alpha_archive is None else jnp.where(real, alpha_archive, 0).astype(dtype)
    return _Archive(rows, real, q, q_scaled, scale, lipschitz, alpha)


def _pair_problem(a: _Archive, cross, sq, sign, C, tol, atol, config):
    """The archive plus the row ``sign·d`` (``cross = D_A d``, ``sq = ‖d‖²``).

    ``[[Q_A, ±c], [±cᵀ, ‖d‖²]]`` is scaled with the archive's Jacobi scale and the
    new row's own; ``λ_max ≤ λ_max(Q̃_A) + s²‖d‖²`` since the scaled augmented rows
    are the archive's plus one, so ``L = L_A + s²‖d‖²``. Returns the problem and its
    warm start ``(α_A, 0)``."""
    dtype = a.q_scaled.dtype
    real = jnp.concatenate([a.real, jnp.ones((1,), bool)])
    s_new = _jacobi_scale(sq[None], jnp.ones((1,), bool), config.precondition)
    col = sign * cross * a.scale * s_new[0]
    sq_scaled = sq * s_new[0] ** 2
    q = jnp.concatenate(
        [jnp.concatenate([a.q_scaled, col[:, None]], 1), jnp.concatenate([col, sq_scaled[None]])[None]], 0
    )
    scale = jnp.concatenate([a.scale, s_new])
    p = _make_problem(q, scale, a.lipschitz + sq_scaled, real, C, tol, atol)
    return p, jnp.concatenate([a.alpha, jnp.zeros((1,), dtype)])


# --------------------------------------------------------------------------- #
# The active-set path: an exact warm start for the AEUS pair.
# --------------------------------------------------------------------------- #

#: Warm starts of the pair problems (``warm=``): the archive's own solution
#: with the new multiplier at 0, or the end of the active-set path from it.
WARM_STARTS = ("archive", "path")


class _PathArchive(NamedTuple):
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


def _path_archive(a: _Archive, C, tol, config: SolverConfig) -> _PathArchive:
    """Read the archive's active set off its (approximate) solution and re-solve
    its free multipliers exactly, ``Q_FF α_F = 1 − Q_F,rest α_rest``."""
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
    _, _, gap_given = _summary(alpha, q @ alpha, C, real)
    primal, _, gap_solved = _summary(solved, q @ solved, C, real)
    # Kept when it is as good as the given solution or passes the tolerance
    # itself (an accurate given solution may beat it by rounding). Otherwise
    # the path starts from the given solution: its free margins are 1 only to
    # the given accuracy, which the path carries along and FISTA then removes.
    resolved = jnp.all(jnp.isfinite(solved)) & (gap_solved <= jnp.maximum(gap_given, tol * primal))
    alpha = jnp.where(resolved, solved, alpha)
    return _PathArchive(alpha, q @ alpha, upper, held, slot_row, inverse, resolved)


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


def _path_init(a: _Archive, pa: _PathArchive, k, sq, active, config: SolverConfig) -> _PathState:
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


def _path_step(a: _Archive, s: _PathState, C, config: SolverConfig) -> _PathState:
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


def _path_finish(pa: _PathArchive, s: _PathState, C):
    """The ``(t + 1,)`` warm start at the path's end (the archive's solution
    with ``β = 0`` if the path ended non-finite)."""
    start = jnp.concatenate([s.alpha, s.beta[None]])
    fallback = jnp.concatenate([pa.alpha, jnp.zeros((1,), start.dtype)])
    return jnp.where(jnp.all(jnp.isfinite(start)), jnp.clip(start, 0.0, C), fallback)


def _path_start(a: _Archive, pa: _PathArchive, cross, sq, sign, C, config: SolverConfig, active=True):
    """The dual solution of the archive plus the row ``h = sign·d``, by following
    its multiplier ``β`` up from 0 (incremental SVM, Cauwenberghs & Poggio 2001).

    With the free set ``F`` fixed, raising ``β`` moves ``α_F`` by ``−z dβ``,
    ``z = Q_FF⁻¹ D_F h``, ``w`` by ``v dβ`` (``v = h − D_Fᵀz``, ``h`` projected off
    the free rows) and the other margins by ``(D h − Qz) dβ``; the new row's
    margin rises at ``hᵀv = ‖v‖²``. Each step goes to the first event — a free
    ``α_i`` reaches 0 or C (it leaves ``F``), a bound row's margin reaches 1 (it
    joins), the new margin reaches 1 or ``β`` reaches C (the end) — and updates
    ``Q_FF⁻¹`` by one rank-one term: ``O(t·f + f²)`` per step, ``f`` the free
    slots. A few steps (5–30 on Fig. 1's problems) replace hundreds of FISTA
    steps; the caller's FISTA then certifies the point by its duality gap, so
    rounding, a full set of slots or a degenerate step costs iterations, never
    accuracy. Returns the ``(t + 1,)`` start (the archive's solution with
    ``β = 0`` when the path ends non-finite or ``active`` is False).
    """
    s = jax.lax.while_loop(lambda s: s.running, lambda s: _path_step(a, s, C, config),
                           _path_init(a, pa, sign * cross, sq, active, config))
    return _path_finish(pa, s, C)


def _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config):
    t, dim = _check_rows("archive_diffs", archive_diffs)
    _check_mask(archive_mask, t, "archive_mask")
    _check_vector("alpha_archive", alpha_archive, t)
    if archive_gram is not None and np.shape(archive_gram) != (t, t):
        raise ValueError(
            f"archive_gram must be None or have shape ({t}, {t}), got {np.shape(archive_gram)}"
        )
    _check_common(C, tol, atol, config)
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

    For AEUS (SPEC §3), with ``U`` the ``(K, D)`` behaviours of one candidate::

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
    """
    _, dim = _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config)
    if np.shape(new_diff) != (dim,):
        raise ValueError(
            f"new_diff must have shape ({dim},) to match archive_diffs, got {np.shape(new_diff)}"
        )
    _check_warm(warm)
    return _solve_pair(archive_diffs, archive_mask, alpha_archive, new_diff, C, archive_gram, tol, atol, config,
                       warm)


def _check_warm(warm) -> None:
    if warm not in WARM_STARTS:
        raise ValueError(f"warm must be one of {WARM_STARTS}, got {warm!r}")


@functools.partial(jax.jit, static_argnums=(8, 9))
def _solve_pair(archive_diffs, archive_mask, alpha_archive, new_diff, C, archive_gram, tol, atol, config, warm):
    archive_diffs = jnp.asarray(archive_diffs)
    new_diff = jnp.asarray(new_diff)
    dtype = jnp.promote_types(float_dtype(archive_diffs), float_dtype(new_diff))
    a = _archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config)
    C, tol, atol = _leaves(dtype, C, tol, atol)
    d = new_diff.astype(dtype)
    cross, sq = a.rows @ d, jnp.vdot(d, d)
    pa = _path_archive(a, C, tol, config) if warm == "path" else None

    def one_direction(sign):
        p, start = _pair_problem(a, cross, sq, sign, C, tol, atol, config)
        if pa is not None:
            start = _path_start(a, pa, cross, sq, sign, C, config)
        alpha, q_alpha, k, done = _iterate(p, start, config)
        w = alpha[:-1] @ a.rows + (sign * alpha[-1]) * d
        return _record(w, alpha, q_alpha, C, p.real, k, done)

    # Two loops one after the other: under an outer vmap this keeps one batch
    # dimension, which XLA's CPU matrix-vector products handle much faster (1.5×)
    # than a nested vmap over the sign.
    plus = one_direction(jnp.asarray(1.0, dtype))
    minus = one_direction(jnp.asarray(-1.0, dtype))
    return PairSolution(plus=plus, minus=minus)


# --------------------------------------------------------------------------- #
# Many problems per call (a work queue over slots).
# --------------------------------------------------------------------------- #


def _path_pairs(a: _Archive, cross, sq, solved, real, C, tol, atol, config, slots, refill, path_chunk=8):
    """The ``2n`` pair problems (plus rows, then minus rows) by the active-set
    path; the starts that fail the gap test go through the FISTA queue.
    Returns the batched ``(α, Qα, FISTA steps, converged)``."""
    n, t = cross.shape
    signs = jnp.repeat(jnp.array([1.0, -1.0], cross.dtype), n)
    cross2, sq2 = jnp.concatenate([cross, cross]), jnp.concatenate([sq, sq])
    pa = _path_archive(a, C, tol, config)
    k2 = signs[:, None] * cross2
    # Chunks of similar problems, sorted by the new row's margin under w_A: the
    # problems the archive already solves (margin ≥ 1, no step) come last and
    # their chunks end at once, and a chunk's paths vary less in length. A
    # chunk runs until its longest path ends; small chunks waste less (8 was
    # faster than 32, 64 or a work queue of 16 or 64 slots on Fig. 1's pools).
    # Problems past ``count`` (padding) take no step and sort last.
    by_margin = jnp.argsort(jnp.where(solved, k2 @ pa.alpha, jnp.inf))
    starts = jax.lax.map(lambda x: _path_start(a, pa, x[0], x[1], 1.0, C, config, active=x[2]),
                         (k2[by_margin], sq2[by_margin], solved[by_margin]),
                         batch_size=min(path_chunk, 2 * n))  # vmapped in chunks
    starts = starts[jnp.argsort(by_margin)]  # (2n, t + 1)
    # Qα of every start: the archive rows' margins, then the new row's.
    q_alpha = jnp.concatenate([starts[:, :t] @ a.q + starts[:, t:] * k2,
                               (jnp.sum(k2 * starts[:, :t], axis=1) + sq2 * starts[:, t])[:, None]], axis=1)
    primal, _, gap = jax.vmap(lambda al, qa: _summary(al, qa, C, real))(starts, q_alpha)
    passed = gap <= tol * jnp.abs(primal) + atol
    todo = solved & ~passed
    order = jnp.argsort(~todo, stable=True).astype(jnp.int32)  # the problems left, first

    def load(j):
        idx = order[j]
        p, _ = jax.vmap(lambda c, s, g: _pair_problem(a, c, s, g, C, tol, atol, config))(
            cross2[idx], sq2[idx], signs[idx])
        return p, starts[idx]

    left = _queue(load, 2 * n, config, min(slots, 16), min(refill, 4), jnp.sum(todo, dtype=jnp.int32))
    back = jnp.argsort(order)
    alpha, qa, k, done = (x[back] for x in left)
    return (jnp.where(todo[:, None], alpha, starts), jnp.where(todo[:, None], qa, q_alpha),
            jnp.where(todo, k, 0), jnp.where(todo, done, passed))


def _check_queue(slots, refill) -> None:
    for name, value in (("slots", slots), ("refill", refill)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")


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
    warm-started pair problems vary a lot (on the benchmark the slowest of 32 took
    twice the mean). Here ``slots`` problems iterate together; after every block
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
    """
    _, dim = _check_pair_args(archive_diffs, archive_mask, alpha_archive, archive_gram, C, tol, atol, config)
    shape = np.shape(new_diffs)
    if len(shape) != 2 or shape[1] != dim or shape[0] < 1:
        raise ValueError(f"new_diffs must have shape (n, {dim}) with n >= 1, got {shape}")
    _check_queue(slots, refill)
    _check_warm(warm)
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
    a = _archive(archive_diffs, archive_mask, alpha_archive, archive_gram, dtype, config)
    C, tol, atol = _leaves(dtype, C, tol, atol)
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
            return jax.vmap(lambda c, s, g: _pair_problem(a, c, s, g, C, tol, atol, config))(
                cross[cand], sq[cand], sign
            )

        alpha, q_alpha, k, done = _queue(load, 2 * n, config, slots, refill, 2 * m)
        # Back to the (plus rows 0..n-1, minus rows 0..n-1) layout.
        order = jnp.concatenate([rows, jnp.minimum(rows + m, 2 * n - 1)])
        alpha, q_alpha, k, done = alpha[order], q_alpha[order], k[order], done[order]
    k, done = jnp.where(solved, k, 0), done & solved
    sign = jnp.repeat(signs, n)
    w = alpha[:, :-1] @ a.rows + (sign * alpha[:, -1])[:, None] * jnp.concatenate([d, d])
    real = jnp.concatenate([a.real, jnp.ones((1,), bool)])
    rec = jax.vmap(lambda w_, al, qa, k_, dn: _record(w_, al, qa, C, real, k_, dn))(w, alpha, q_alpha, k, done)
    return PairSolution(
        plus=jax.tree_util.tree_map(lambda x: x[:n], rec),
        minus=jax.tree_util.tree_map(lambda x: x[n:], rec),
    )
