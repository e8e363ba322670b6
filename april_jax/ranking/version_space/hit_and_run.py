"""Hit-and-run sampling of the version space ``V``.

Rejection from the ball dies as constraints accumulate (``V`` shrinks
geometrically: an answer that splits it evenly halves it), so chains of
hit-and-run are used: from the current ``x`` pick a direction ``e``, intersect
the line ``x + s e`` with ``V`` (:mod:`~april_jax.ranking.version_space.geometry`)
and move to a uniform point of that chord. With ``‖e‖ = 1``, ``b = ⟨x, e⟩``,
``g_i = ⟨d_i, e⟩`` and ``a_i = ⟨d_i, x⟩``:

    ball:       s² + 2bs + ‖x‖² − 1 ≤ 0  ⇔  s ∈ [−b − √(b² − ‖x‖² + 1), −b + √(…)]
    halfspace:  a_i + s g_i ≥ 0          ⇔  s ≥ −a_i/g_i if g_i > 0,
                                             s ≤ −a_i/g_i if g_i < 0

(``g_i = 0``: no bound), so the chord is ``[lo, hi]`` with ``lo`` the largest lower
and ``hi`` the smallest upper bound, and ``s = lo + U (hi − lo)``. The uniform
distribution on ``V`` is invariant for *every fixed* direction (it is uniform on
each chord), so any direction law keeps it stationary. The default draws one
direction uniform on the sphere per step and shares it between all chains of
a call (``directions="shared"``): the chains still move independently (each
draws its own ``s`` on its own chord), the projections ``g = D e`` cost one
matrix-vector product instead of a ``(C, d) × (d, t_max)`` product, and one
direction instead of ``C`` is drawn, which is what dominates the cost on a CPU
(threefry normals). ``directions="independent"`` gives every chain its own
direction; tests check both against closed forms.

The running margins ``a = D x`` are updated incrementally (``a ← a + s g``) and
``‖x‖²`` is recomputed each step. Float32 rounding lets a sample sit about
``1e-7`` outside a face it lies on; the chord formulas hold for any ``x``, so a
point just outside is pulled back in on its next move, and such steps are
counted in ``num_infeasible``.

References:
  Smith (1984), "Efficient Monte Carlo procedures for generating points
  uniformly distributed over bounded regions", Operations Research 32(6);
  ``docs/design.md`` §6.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from april_jax._checks import check_int, float_dtype
from april_jax.ranking.version_space.geometry import active_rows, check_constraints, check_matrix

__all__ = [
    "DIRECTIONS",
    "HitAndRunResult",
    "check_directions",
    "hit_and_run",
    "run_chains",
]

Array = jax.Array

#: Direction laws of :func:`hit_and_run`: one uniform direction per step shared
#: by all chains, or one per chain and step. Both keep ``Uniform(V)`` invariant.
DIRECTIONS = ("shared", "independent")


class HitAndRunResult(NamedTuple):
    """What :func:`hit_and_run` returns.

    Attributes:
      samples: ``(C, K, d)``, chain ``c``'s state after its ``k``-th recorded step
        (every ``thin``-th step after the burn-in).
      num_degenerate: ``()`` int32, chain-steps whose chord was empty or of zero
        length, so the chain stayed where it was (a point at a vertex, or a
        start outside ``V`` whose line misses it).
      num_infeasible: ``()`` int32, chain-steps that began at a point violating
        an active constraint or the ball (rounding at a face, or a bad start).
    """

    samples: Array
    num_degenerate: Array
    num_infeasible: Array


def check_directions(directions: Any, where: str) -> None:
    """Raise ``ValueError`` unless ``directions`` is one of :data:`DIRECTIONS`."""
    if directions not in DIRECTIONS:
        raise ValueError(f"{where}: directions must be one of {DIRECTIONS}, got {directions!r}")


def _direction(key: Array, rows: Array, num_chains: int, dim: int, shared: bool, dtype):
    """A unit direction ``e`` and its projections ``g = D e``: ``(d,), (t_max,)`` when
    shared, else ``(C, d), (C, t_max)``."""
    z = jax.random.normal(key, (dim,) if shared else (num_chains, dim), dtype)
    e = z / jnp.linalg.norm(z, axis=-1, keepdims=True)
    return e, e @ rows.T


def _step(state, key: Array, rows: Array, active: Array, shared: bool):
    """One hit-and-run step of all chains (see the module docstring).

    ``state`` carries this step's direction ``(e, g)``, drawn at the end of the
    previous step (it does not depend on the chains).
    """
    x, a, e, g, n_degenerate, n_infeasible = state
    num_chains, dim = x.shape
    k_dir, k_s = jax.random.split(key)
    e_row = e[None, :] if shared else e  # (1 or C, d)
    g_row = g[None, :] if shared else g  # (1 or C, t_max)
    # Ball: s² + 2bs + c ≤ 0, roots from the cancellation-free pair (q, c/q).
    b = x @ e if shared else jnp.sum(x * e, axis=1)
    c = jnp.sum(x * x, axis=1) - 1.0
    disc = b * b - c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    q = -(b + jnp.where(b >= 0, root, -root))
    other = jnp.where(q != 0, c / jnp.where(q != 0, q, 1.0), 0.0)
    lo = jnp.minimum(q, other)
    hi = jnp.maximum(q, other)
    # Halfspaces: a_i + s g_i ≥ 0 bounds s below by −a_i/g_i where g_i > 0 and
    # above where g_i < 0. As multiply-adds: min_i (a_i m_i + c_i) with
    # m_i = ±1/g_i on the rows that bound that side and (m_i, c_i) = (0, +∞) elsewhere.
    act = active[None, :]
    inv_g = 1.0 / jnp.where(g_row != 0, g_row, 1.0)
    up = act & (g_row > 0)
    down = act & (g_row < 0)
    lower = -jnp.min(a * jnp.where(up, inv_g, 0.0) + jnp.where(up, 0.0, jnp.inf), axis=1)
    upper = jnp.min(a * jnp.where(down, -inv_g, 0.0) + jnp.where(down, 0.0, jnp.inf), axis=1)
    lo = jnp.maximum(lo, lower)
    hi = jnp.minimum(hi, upper)
    moves = (disc >= 0) & (hi > lo)
    u = jax.random.uniform(k_s, (num_chains,), x.dtype)
    s = jnp.where(moves, lo + u * (hi - lo), 0.0)
    # a_i < 0 on a row that bounds this line shows as lower > 0 or upper < 0.
    infeasible = (c > 0) | (lower > 0) | (upper < 0)
    x = x + s[:, None] * e_row
    a = a + s[:, None] * g_row
    e, g = _direction(k_dir, rows, num_chains, dim, shared, x.dtype)
    return (
        x, a, e, g,
        n_degenerate + jnp.sum(~moves, dtype=jnp.int32),
        n_infeasible + jnp.sum(infeasible, dtype=jnp.int32),
    )


def run_chains(key: Array, rows: Array, active: Array, start: Array, num_records: int,
               thin: int, burn_in: int, shared: bool) -> HitAndRunResult:
    """The chains of :func:`hit_and_run` on rows already masked (traceable, unchecked).

    Args:
      key: a PRNG key.
      rows, active: from :func:`~april_jax.ranking.version_space.geometry.active_rows`.
      start: ``(C, d)`` starts.
      num_records: recorded states per chain (static).
      thin: steps between records (static).
      burn_in: unrecorded steps first (static).
      shared: one direction per step for all chains, else one per chain (static).

    Returns:
      A :class:`HitAndRunResult`; ``samples`` is ``(C, num_records, d)``.
    """
    x = jnp.asarray(start, rows.dtype)
    num_chains, dim = x.shape
    zero = jnp.zeros((), jnp.int32)
    k_first, key = jax.random.split(key)
    e, g = _direction(k_first, rows, num_chains, dim, shared, x.dtype)
    state = (x, x @ rows.T, e, g, zero, zero)

    def one(i, state):
        return _step(state, jax.random.fold_in(key, i), rows, active, shared)

    state = lax.fori_loop(0, burn_in, one, state)

    def record(state, j):
        first = burn_in + j * thin
        state = lax.fori_loop(first, first + thin, one, state)
        return state, state[0]

    state, states = lax.scan(record, state, jnp.arange(num_records))
    return HitAndRunResult(jnp.swapaxes(states, 0, 1), state[4], state[5])


@functools.partial(jax.jit, static_argnames=("num_records", "thin", "burn_in", "shared"))
def _hit_and_run(key, diffs, mask, start, *, num_records, thin, burn_in, shared):
    rows, active = active_rows(diffs, mask, float_dtype(start))
    return run_chains(key, rows, active, start, num_records, thin, burn_in, shared)


def hit_and_run(
    key: Array,
    diffs: Array,
    mask: Array,
    start: Array,
    num_steps: int,
    *,
    thin: int = 1,
    burn_in: int = 0,
    directions: str = "shared",
) -> HitAndRunResult:
    """Parallel hit-and-run chains on ``V = {‖w‖ ≤ 1, ⟨w, d_i⟩ ≥ 0}``.

    Each step draws a direction ``e`` uniform on the sphere (shared by all
    chains, or one per chain), intersects the line ``x + s e`` with the ball and
    the active halfspaces in closed form (see the module docstring) and moves to
    ``s ~ U[lo, hi)``. An empty or zero-length chord leaves the chain in place.

    Args:
      key: a PRNG key.
      diffs: ``(t_max, d)`` constraint rows ``d_i`` (masked rows may hold anything).
      mask: ``(t_max,)`` bool, the real rows.
      start: ``(C, d)`` strictly feasible starts (e.g.
        :func:`~april_jax.ranking.version_space.sampler.restart_points`);
        a start outside ``V`` moves into it once its line meets ``V``
        (``num_infeasible`` counts the steps until then).
      num_steps: steps after the burn-in, a multiple of ``thin`` (static, >= 1).
      thin: record every ``thin``-th state (static, >= 1).
      burn_in: unrecorded steps first (static, >= 0).
      directions: one of :data:`DIRECTIONS` (static).

    Returns:
      A :class:`HitAndRunResult`; ``samples`` is ``(C, num_steps // thin, d)``.

    Raises:
      ValueError: a wrong shape, a non-boolean mask, a bad static setting, or
        ``num_steps`` not a multiple of ``thin``.
    """
    where = "hit_and_run"
    _, d = check_constraints(diffs, mask, where)
    check_matrix("start", start, where, cols=d)
    check_int("num_steps", num_steps, 1, where)
    check_int("thin", thin, 1, where)
    check_int("burn_in", burn_in, 0, where)
    check_directions(directions, where)
    if num_steps % thin:
        raise ValueError(f"{where}: num_steps ({num_steps}) must be a multiple of thin ({thin})")
    return _hit_and_run(
        key, diffs, mask, start, num_records=num_steps // thin, thin=thin, burn_in=burn_in,
        shared=directions == "shared",
    )
