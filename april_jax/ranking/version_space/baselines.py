"""The baseline selection rules of the artificial study: Random and Max-Coord.

Both pick a pool point not queried yet (:func:`argmax_unqueried`, the rule
every criterion of the study ends with, eEUS included): :func:`select_random`
a uniform one, :func:`select_max_coord` the one of largest ``‖u‖_∞``.

References:
  Akrour, Schoenauer & Sebag (2012), Fig. 1; ``docs/design.md`` §6.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from april_jax.ranking.version_space.geometry import check_bool_vector, check_matrix

__all__ = ["argmax_unqueried", "select_max_coord", "select_random"]

Array = jax.Array


def argmax_unqueried(scores: Array, queried_mask: Array) -> Array:
    """Index of the largest unqueried score (lowest on ties), -1 if none is left.

    The rule every criterion of the study ends with (traceable, unchecked).

    Args:
      scores: ``(M,)`` a score per pool point.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).

    Returns:
      ``()`` int32 index into the pool, ``-1`` if every point has been queried.
    """
    scores = jnp.where(queried_mask, -jnp.inf, scores)
    index = jnp.argmax(scores).astype(jnp.int32)
    return jnp.where(jnp.all(queried_mask), jnp.int32(-1), index)


@jax.jit
def _select_random(key, queried_mask):
    return argmax_unqueried(jax.random.uniform(key, queried_mask.shape), queried_mask)


@jax.jit
def _select_max_coord(pool, queried_mask):
    return argmax_unqueried(jnp.max(jnp.abs(pool), axis=1), queried_mask)


def select_random(key: Array, queried_mask: Array) -> Array:
    """Random criterion: a pool index uniform among the unqueried points.

    The argmax of i.i.d. uniforms over the unqueried points (uniform by symmetry).

    Args:
      key: a PRNG key.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).

    Returns:
      ``()`` int32 index, ``-1`` if every point has been queried.

    Raises:
      ValueError: ``queried_mask`` is not a non-empty boolean vector.
    """
    shape = np.shape(queried_mask)
    if len(shape) != 1 or shape[0] < 1:
        raise ValueError(f"select_random: queried_mask must have shape (M,) with M >= 1, got {shape}")
    check_bool_vector("queried_mask", queried_mask, shape[0], "select_random")
    return _select_random(key, queried_mask)


def select_max_coord(pool: Array, queried_mask: Array) -> Array:
    """Max-Coord criterion: the unqueried point of largest ``‖u‖_∞`` (without replacement).

    Args:
      pool: ``(M, d)`` candidate points.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).

    Returns:
      ``()`` int32 index (ties: the lowest), ``-1`` if every point has been queried.

    Raises:
      ValueError: a wrong shape or a non-boolean mask.
    """
    m, _ = check_matrix("pool", pool, "select_max_coord")
    check_bool_vector("queried_mask", queried_mask, m, "select_max_coord")
    return _select_max_coord(pool, queried_mask)
