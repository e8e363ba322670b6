"""A strictly feasible point of the version space: the max-margin direction.

With unit normals ``n_i = d_i/‖d_i‖`` of the active constraint rows, the
max-margin (Chebyshev) direction of the cone ``{w : ⟨w, d_i⟩ ≥ 0}`` is
``ŵ = z*/‖z*‖`` with ``z*`` the minimum-norm point of the convex hull of the
``n_i``. By Gordan's alternative ``z*`` is non-zero exactly when the cone has an
interior, and then ``⟨ŵ, d_i⟩ > 0`` for every ``i``, so ``½ ŵ`` is strictly inside
``V``. The warm starts of the sampler fall back on it
(:func:`~april_jax.ranking.version_space.sampler.restart_points`).

References:
  Beck & Teboulle (2009), "A fast iterative shrinkage-thresholding algorithm
  for linear inverse problems", SIAM J. Imaging Sciences 2(1) (FISTA);
  O'Donoghue & Candès (2015), "Adaptive restart for accelerated gradient
  schemes" (the gradient restart); ``docs/design.md`` §6.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from april_jax._checks import check_int, float_dtype
from april_jax.ranking.version_space.geometry import active_rows, check_constraints

__all__ = ["MaxMargin", "max_margin_direction", "max_margin_of_rows"]

Array = jax.Array


class MaxMargin(NamedTuple):
    """The max-margin (Chebyshev) direction of the cone ``{w : ⟨w, d_i⟩ ≥ 0}``.

    Attributes:
      point: ``(d,)``, a unit vector ``ŵ`` maximising ``min_i ⟨ŵ, d_i⟩/‖d_i‖`` (as
        found in the iterations allowed); zeros when no row is active.
      margin: ``()``, ``min_i ⟨ŵ, d_i⟩/‖d_i‖`` over the active rows, the sine of
        the angle from ``ŵ`` to the nearest face (1 with no active row).
      feasible: ``()`` bool, ``⟨ŵ, d_i⟩ > 0`` for every active row, i.e.
        ``½ ŵ`` is strictly inside ``V``.
    """

    point: Array
    margin: Array
    feasible: Array


def _project_simplex(v: Array, active: Array) -> Array:
    """Euclidean projection of ``v`` onto ``{α ≥ 0, Σα = 1, α_i = 0 off active}``."""
    n = v.shape[0]
    z = jnp.where(active, v, -jnp.inf)
    s = -jnp.sort(-z)  # descending; inactive entries last
    valid = jnp.isfinite(s)
    cums = jnp.cumsum(jnp.where(valid, s, 0.0))
    k = jnp.arange(1, n + 1, dtype=v.dtype)
    ok = valid & (s * k > cums - 1.0)
    rho = jnp.maximum(jnp.max(jnp.where(ok, jnp.arange(1, n + 1), 0)), 1)
    theta = (cums[rho - 1] - 1.0) / rho.astype(v.dtype)
    return jnp.where(active, jnp.maximum(v - theta, 0.0), 0.0)


def max_margin_of_rows(rows: Array, active: Array, num_iters: int) -> MaxMargin:
    """:func:`max_margin_direction` on rows already masked (traceable, unchecked).

    FISTA (with gradient restarts) on ``min_{α ∈ simplex} ½‖Nᵀα‖²``.

    Args:
      rows, active: from :func:`~april_jax.ranking.version_space.geometry.active_rows`.
      num_iters: FISTA iterations (static, >= 1).

    Returns:
      A :class:`MaxMargin`.
    """
    dtype = rows.dtype
    norms = jnp.linalg.norm(rows, axis=1)
    unit = jnp.where(active[:, None], rows / jnp.where(active, norms, 1.0)[:, None], 0.0)
    gram = unit @ unit.T
    lipschitz = jnp.maximum(jnp.max(jnp.sum(jnp.abs(gram), axis=1)), 1.0)  # Gershgorin bound
    count = jnp.sum(active)
    alpha0 = jnp.where(active, 1.0 / jnp.maximum(count, 1).astype(dtype), 0.0)

    def margin_of(alpha):
        q_alpha = gram @ alpha
        norm = jnp.sqrt(jnp.maximum(alpha @ q_alpha, 0.0))
        worst = jnp.min(jnp.where(active, q_alpha, jnp.inf))
        return jnp.where(norm > 0, worst / jnp.where(norm > 0, norm, 1.0), -jnp.inf)

    def body(_, state):
        alpha, prev, momentum, best, best_margin = state
        nxt = (1.0 + jnp.sqrt(1.0 + 4.0 * momentum * momentum)) / 2.0
        y = alpha + ((momentum - 1.0) / nxt) * (alpha - prev)
        new = _project_simplex(y - (gram @ y) / lipschitz, active)
        restart = jnp.dot(y - new, new - alpha) > 0
        margin = margin_of(new)
        better = margin > best_margin
        return (
            new,
            alpha,
            jnp.where(restart, jnp.ones((), dtype), nxt),
            jnp.where(better, new, best),
            jnp.where(better, margin, best_margin),
        )

    state = (alpha0, alpha0, jnp.ones((), dtype), alpha0, margin_of(alpha0))
    best = lax.fori_loop(0, num_iters, body, state)[3]
    z = unit.T @ best
    norm = jnp.linalg.norm(z)
    point = jnp.where(norm > 0, z / jnp.where(norm > 0, norm, 1.0), 0.0)
    point = jnp.where(count > 0, point, 0.0)
    cosines = unit @ point
    margin = jnp.where(count > 0, jnp.min(jnp.where(active, cosines, jnp.inf)), jnp.ones((), dtype))
    feasible = jnp.all(jnp.where(active, rows @ point > 0, True))
    return MaxMargin(point, margin, feasible)


@functools.partial(jax.jit, static_argnames=("num_iters",))
def _max_margin_direction(diffs, mask, *, num_iters):
    rows, active = active_rows(diffs, mask, float_dtype(diffs))
    return max_margin_of_rows(rows, active, num_iters)


def max_margin_direction(diffs: Array, mask: Array, num_iters: int = 200) -> MaxMargin:
    """The direction deepest inside the cone ``{w : ⟨w, d_i⟩ ≥ 0}``.

    With unit normals ``n_i = d_i/‖d_i‖`` and ``z* = argmin {‖z‖ : z ∈ conv{n_i}}``
    (dual: ``min_{α ∈ simplex} ½ αᵀ(N Nᵀ)α``, ``z = Nᵀα``, solved by FISTA),
    ``ŵ = z*/‖z*‖`` maximises ``min_i ⟨ŵ, n_i⟩`` over unit vectors and
    ``⟨z*, n_i⟩ ≥ ‖z*‖² > 0`` for all ``i`` whenever the cone has an interior;
    ``z* = 0`` exactly when it has none (Gordan). The best iterate of
    ``num_iters`` is returned, with ``feasible`` checked on the rows themselves.

    Args:
      diffs: ``(t_max, d)`` constraint rows.
      mask: ``(t_max,)`` bool, the real rows.
      num_iters: FISTA iterations (static, >= 1).

    Returns:
      A :class:`MaxMargin`.

    Raises:
      ValueError: a wrong shape, a non-boolean mask or ``num_iters`` < 1.
    """
    check_constraints(diffs, mask, "max_margin_direction")
    check_int("num_iters", num_iters, 1, "max_margin_direction")
    return _max_margin_direction(diffs, mask, num_iters=num_iters)
