"""eEUS: the empirical expected utility of selection, and its selection rule.

The expected utility of selection (the paper's Eq. (eus), Viappiani &
Boutilier's EUS with the two version spaces ``V± = V ∩ {±⟨w, u − u_best⟩ > 0}``
weighted by their probabilities) is, for ``w`` uniform on ``V``,

    EUS(u) = E_w[ max(⟨w, u⟩, ⟨w, u_best⟩) ],

and eEUS estimates it with N = 10,000 samples of ``w`` (:func:`eeus`; the
samples come from
:func:`~april_jax.ranking.version_space.sampler.sample_version_space`).
:func:`select_eeus` queries the unqueried pool point of largest eEUS.

Everything here handles *one* run; batch runs with ``jax.vmap``, or with
``jax.lax.map(..., batch_size=...)``, which keeps each run's arrays in cache
(``docs/fig1.md``, "Implementation").

References:
  Akrour, Schoenauer & Sebag (2012), Eq. (eus) and Fig. 1; Viappiani &
  Boutilier (2010), "Optimal Bayesian recommendation sets and myopically
  optimal choice query sets", NIPS; ``docs/design.md`` §6.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from april_jax._checks import check_int, float_dtype
from april_jax.ranking.version_space.baselines import argmax_unqueried
from april_jax.ranking.version_space.geometry import check_bool_vector, check_matrix

__all__ = ["DEFAULT_CHUNK", "eeus", "select_eeus"]

Array = jax.Array

#: Default block of samples in :func:`eeus`: blocks of about this many samples
#: keep the ``(block, M)`` utilities in cache (``docs/fig1.md``, "Implementation").
DEFAULT_CHUNK = 1000


def _check_pool(pool: Any, u_best: Any, where: str) -> tuple[int, int]:
    m, d = check_matrix("pool", pool, where)
    if np.shape(u_best) != (d,):
        raise ValueError(f"{where}: u_best must have shape ({d},), got {np.shape(u_best)}")
    return m, d


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def _eeus(samples, pool, u_best, *, chunk_size):
    dtype = jnp.promote_types(float_dtype(samples), float_dtype(pool))
    samples = jnp.asarray(samples, dtype)
    pool = jnp.asarray(pool, dtype)
    u_best = jnp.asarray(u_best, dtype)
    num = samples.shape[0]

    def block_sum(w):  # (n, d) -> (M,): Σ_w max(<w, u>, <w, u_best>)
        return jnp.sum(jnp.maximum(w @ pool.T, (w @ u_best)[:, None]), axis=0)

    if chunk_size >= num:
        return block_sum(samples) / num
    blocks = samples.reshape(num // chunk_size, chunk_size, samples.shape[1])
    total, _ = lax.scan(lambda acc, w: (acc + block_sum(w), None), jnp.zeros(pool.shape[0], dtype), blocks)
    return total / num


def eeus(samples: Array, pool: Array, u_best: Array, *, chunk_size: int | None = None) -> Array:
    """Empirical expected utility of selection of every pool point, ``(M,)``.

        eEUS(u) = (1/N) Σ_n max(⟨w_n, u⟩, ⟨w_n, u_best⟩),   w_n ~ Uniform(V),

    the paper's Eq. (eus) estimated with N samples: ``max`` picks the utility
    of whichever of ``u`` and ``u_best`` wins under ``w``. One ``(N, d) × (d, M)``
    product.

    Args:
      samples: ``(N, d)`` samples of the version space.
      pool: ``(M, d)`` candidate points.
      u_best: ``(d,)`` the current best point.
      chunk_size: static, a divisor of N: the samples are processed
        ``chunk_size`` at a time (a ``lax.scan``), so that no ``(N, M)`` matrix
        is formed (under ``jax.vmap`` over R runs that would be ``R · N · M``
        floats). Default: the largest divisor of N up to :data:`DEFAULT_CHUNK`
        (all N at once if that divisor is below a tenth of it).

    Returns:
      ``(M,)`` eEUS values.

    Raises:
      ValueError: a wrong shape, or a ``chunk_size`` that does not divide N.
    """
    where = "eeus"
    n, d = check_matrix("samples", samples, where)
    check_matrix("pool", pool, where, cols=d)
    _check_pool(pool, u_best, where)
    return _eeus(samples, pool, u_best, chunk_size=_resolve_chunk(chunk_size, n, where))


def _resolve_chunk(chunk_size: Any, n: int, where: str) -> int:
    if chunk_size is None:  # the largest divisor of n up to DEFAULT_CHUNK, if not tiny
        best = max(c for c in range(1, min(n, DEFAULT_CHUNK) + 1) if n % c == 0)
        return best if best >= DEFAULT_CHUNK // 10 else n
    check_int("chunk_size", chunk_size, 1, where)
    if chunk_size < n and n % chunk_size:
        raise ValueError(f"{where}: chunk_size ({chunk_size}) must divide the number of samples ({n})")
    return min(chunk_size, n)


@functools.partial(jax.jit, static_argnames=("chunk_size", "screen", "finalists"))
def _select_eeus(samples, pool, u_best, queried_mask, *, chunk_size, screen, finalists):
    if screen is None:
        return argmax_unqueried(_eeus(samples, pool, u_best, chunk_size=chunk_size), queried_mask)
    num, dim = samples.shape
    coarse = samples.reshape(screen, num // screen, dim)[:, 0]  # every (N/screen)-th sample
    rough = jnp.where(queried_mask, -jnp.inf, _eeus(coarse, pool, u_best, chunk_size=screen))
    _, top = lax.top_k(rough, finalists)
    fine = _eeus(samples, pool[top], u_best, chunk_size=chunk_size)
    fine = jnp.where(queried_mask[top], -jnp.inf, fine)
    best = top[jnp.argmax(fine)].astype(jnp.int32)
    return jnp.where(jnp.all(queried_mask), jnp.int32(-1), best)


def select_eeus(
    samples: Array,
    pool: Array,
    u_best: Array,
    queried_mask: Array,
    *,
    chunk_size: int | None = None,
    screen: int | None = None,
    finalists: int = 64,
) -> Array:
    """eEUS criterion: the unqueried pool point of largest :func:`eeus`.

    With ``screen=None`` (default) every pool point is scored with all N
    samples, an ``N × M × d`` product. With ``screen = n`` the argmax is taken in
    two stages: every ``(N/n)``-th sample scores the whole pool, and only its
    ``finalists`` best unqueried points are scored with all N samples, about
    ``(n + finalists·N/M)/N`` of the work. The result is the exact argmax
    whenever that argmax is among the finalists (ties among the finalists: the
    best-ranked by the screen).

    Args:
      samples, pool, u_best, chunk_size: as in :func:`eeus`.
      queried_mask: ``(M,)`` bool, the points already queried (excluded).
      screen: static; ``None`` or a divisor of N, the samples of the first stage.
      finalists: static, ``1 <= finalists <= M``, the points scored in full.

    Returns:
      ``()`` int32 index into ``pool`` (ties: the lowest), ``-1`` if every point
      has been queried.

    Raises:
      ValueError: a wrong shape, a non-boolean mask, or a ``chunk_size``,
        ``screen`` or ``finalists`` out of range.
    """
    where = "select_eeus"
    n, d = check_matrix("samples", samples, where)
    m, _ = check_matrix("pool", pool, where, cols=d)
    _check_pool(pool, u_best, where)
    check_bool_vector("queried_mask", queried_mask, m, where)
    chunk_size = _resolve_chunk(chunk_size, n, where)
    if screen is not None:
        check_int("screen", screen, 1, where)
        if n % screen:
            raise ValueError(f"{where}: screen ({screen}) must divide the number of samples ({n})")
        check_int("finalists", finalists, 1, where)
        if finalists > m:
            raise ValueError(f"{where}: finalists must be <= the pool size {m}, got {finalists}")
    return _select_eeus(
        samples, pool, u_best, queried_mask, chunk_size=chunk_size, screen=screen, finalists=finalists
    )
