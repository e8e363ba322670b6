"""The D-space fallback: an interior-point method with ``w`` as its own variable.

Where t-space cannot certify the optimum in float32 (rows of large norm, more
rows than dimensions, not separable, many ``α_i = C``: the margins ``Qα`` and
``w = Dᵀα`` round by more than the tolerance, and the dual is degenerate),
``solve`` runs :func:`fallback`: Mehrotra predictor–corrector steps on the
primal–dual pair with ``w`` a variable of its own, so that the margins ``Dw``
round in D-space, an exact active-set polish of the free rows' margins after
each step, and every candidate ``(w, α)`` certified by :func:`certificate`
(docs/ranksvm.md, "The D-space fallback").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax.ranking.ranksvm import linalg
from april_jax.ranking.ranksvm.finish import FINISH_PIVOT, greedy_cholesky

__all__ = ["certificate", "fallback"]

Array = jax.Array

#: Active-set rounds of the fallback's polish (:func:`_polish`) per interior-point step.
_POLISH_ROUNDS = 3

#: Refinement steps of the polish's solve (its first solve included).
_POLISH_REFINE = 3


def _polish_target(rows, v):
    """The margin the polish's free rows are solved to: 1 plus twice the
    typical rounding of ``⟨d_i, v⟩``, ``eps·‖d_i ⊙ v‖₂``. A free margin that
    lands below 1 costs ``(C − α_i)(1 − m_i)`` in the gap, above 1 only
    ``α_i(m_i − 1)``; the worst-case bound ``eps·Σ_k |d_ik v_k|`` of the
    t-space finish, with ``|v|`` large, costs more than the tolerance in
    float32 (docs/ranksvm.md, "The D-space fallback")."""
    return 1.0 + 2 * jnp.finfo(rows.dtype).eps * jnp.sqrt((rows * rows) @ (v * v))


#: Fraction of the step to the boundary that an interior-point step takes.
_INTERIOR_STEP = 0.99


def certificate(rows, real, C, w, alpha):
    """``(F(w), gap)`` of a primal point ``w`` and a dual point ``0 ≤ α ≤ C``, in D-space.

    For any ``w`` and any ``α`` in the box, with ``m = Dw`` and ``v = Dᵀα``,

        F(w) − G(α) = Σ_i (C − α_i) max(0, 1 − m_i) + α_i max(0, m_i − 1) + ½‖w − v‖²

    exactly (expand ``G(α) = Σα − ½‖v‖²`` around ``w``). The margins are
    rounded at ``eps·Σ_k |d_ik w_k|``, and the rounding of ``v`` enters only
    through the last, quadratic term, so an ``α`` near the optimum certifies
    ``w`` even where ``v``'s rounding (``eps·Σ_i |α_i d_ik|``, with ``α_i = C``
    on many rows) moves ``F(v)`` by more than the tolerance.

    Args:
      rows: ``(t, D)`` the constraint rows, masked rows zeroed.
      real: ``(t,)`` bool, the real rows.
      C: soft-margin weight.
      w: ``(D,)`` the primal point.
      alpha: ``(t,)`` the dual point, ``0 ≤ α ≤ C``, 0 on masked rows.

    Returns:
      ``(F(w), gap)``, the gap being ``F(w) − G(α) ≥ 0`` as the sum above.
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
        y = linalg.solve_triangular(r.T, v, lower=True)
        return linalg.solve_triangular(r, y, lower=False)

    if t > d:
        inv = jnp.where(real, 1.0 / sigma, 0.0)
        r = linalg.qr_r(jnp.concatenate([jnp.sqrt(inv)[:, None] * rows, jnp.eye(d, dtype=dtype)]))

        def solve(rho, r_w):
            dw = tri(r, (inv * rho) @ rows - r_w)
            return dw, jnp.where(real, inv * (rho - rows @ dw), 0.0)
    else:
        r = linalg.qr_r(jnp.concatenate([rows.T, jnp.diag(jnp.sqrt(sigma))]))

        def solve(rho, r_w):
            da = jnp.where(real, tri(r, rho + rows @ r_w), 0.0)
            return da @ rows - r_w, da

    return solve


def _interior_step(rows, real, C, st: _Interior):
    """One Mehrotra predictor–corrector step on the primal–dual pair

        min ½‖w‖² + C Σξ  s.t.  Dw + ξ − 1 = s ≥ 0, ξ ≥ 0;   w = Dᵀα, α + ν = C, α, ν ≥ 0,

    with ``w`` a variable of its own: the margins ``Dw`` are then rounded in
    D-space, and the dual residual ``w − Dᵀα`` costs only its square in the
    gap (:func:`certificate`). Masked rows hold dummy values (1) that never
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
    that are linearly independent (:func:`greedy_cholesky`) solve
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
        low, kept = greedy_cholesky(q, free, FINISH_PIVOT)
        fixed = jnp.where(upper, C, jnp.where(free & ~kept, jnp.clip(alpha, 0.0, C), zero))
        v = fixed @ rows
        lam = jnp.zeros_like(alpha)
        for _ in range(_POLISH_REFINE):
            target = _polish_target(rows, v)
            r = jnp.where(kept, target - rows @ v, 0.0)
            y = linalg.solve_triangular(low, r, lower=True)
            step = jnp.where(kept, linalg.solve_triangular(low.T, y, lower=False), 0.0)
            lam, v = lam + step, v + step @ rows
        raw = jnp.where(kept, lam, fixed)
        alpha = jnp.where(real, jnp.clip(raw, 0.0, C), 0.0)
        ok = jnp.all(jnp.isfinite(v)) & jnp.all(jnp.isfinite(alpha))
        ratio, done = _ratio(*certificate(rows, real, C, v, alpha), tol, atol)
        better = ok & (ratio < best[2])
        best = tuple(jnp.where(better, new, old) for new, old in zip((v, alpha, ratio, done), best))
        m = rows @ v
        upper = real & ((upper & (m < 1.0)) | (free & (raw > C)))
        lower = real & ((lower & (m > 1.0)) | (free & (raw < 0.0)))
    return best


def fallback(rows, q, real, C, tol, atol, skip, steps: int):
    """The D-space fallback for a problem FISTA and the finish leave unconverged.

    In t-space the margins ``Qα`` round at ``eps·Σ_j |Q_ij α_j|``, and
    ``w = Dᵀα`` at ``eps·Σ_i |α_i d_ik|``; with rows of large norm, more rows
    than dimensions and many ``α_i = C`` (not separable) either rounding
    moves ``F`` by more than the tolerance in float32, and there the dual is
    degenerate, which slows FISTA in float64 too. Here a primal–dual
    interior-point method (:func:`_interior_step`, each step one QR
    factorisation) keeps ``w`` as its own variable, and after every step an
    exact active-set polish (:func:`_polish`) solves the free rows' margins
    in D-space. Every candidate ``(w, α)`` is certified by
    :func:`certificate`; the best is kept.

    Args:
      rows: ``(t, D)`` the constraint rows, masked rows zeroed.
      q: ``(t, t)`` their Gram matrix.
      real: ``(t,)`` bool, the real rows.
      C, tol, atol: the soft-margin weight and the gap tolerances.
      skip: bool, the caller's problem converged: no step runs.
      steps: static cap on the interior-point steps.

    Returns:
      ``(w, α, converged, ratio)``: the best certified pair, whether it
      passes ``gap ≤ tol·F + atol``, and its relative gap.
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
        ratio, done = _ratio(*certificate(rows, real, C, w, a), tol, atol)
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
