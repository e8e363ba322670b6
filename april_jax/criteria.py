"""Active-ranking criteria: AEUS (the paper's Eq. (ct)) and the greedy utility.

For a candidate behaviour ``u`` and the best demonstration ``u_best``, with
``w+`` solving RankSVM (P) on the archive plus ``u ≻ u_best`` and ``w−`` on the
archive plus ``u_best ≻ u`` (SPEC §3)::

    AEUS(θ) = mean over the K trajectories u of θ of
              ⟨w+, u⟩ / F(w+)  +  ⟨w−, u_best⟩ / F(w−)          # Eq. (ct)

``F`` is the minimal primal value (the paper's "maximized" is a slip). With no
constraint in the archive the two problems have one row each, ``d = u − u_best``
and ``−d``; for ``‖d‖² ≥ 1/C`` their solutions are ``±d/‖d‖²`` with
``F = 1/(2‖d‖²)``, so ``AEUS = 2‖u − u_best‖²``: the first query is the
behaviour most unlike ``u_0`` (SPEC §1).

Maximise both criteria (APRIL maximises). The eEUS, Random and Max-Coord
baselines of the artificial study live in :mod:`april_jax.version_space`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax import ranksvm
from april_jax.archive import Ranking


class AEUSValue(NamedTuple):
    """AEUS of candidates with what it is made of (leading axes: candidates).

    Attributes:
      value: (...,) AEUS, the mean over each candidate's K trajectories.
      per_trajectory: (..., K) the bracket of Eq. (ct) for each trajectory.
      converged: (...,) bool, every one of the candidate's 2K solves converged.
    """

    value: jax.Array
    per_trajectory: jax.Array
    converged: jax.Array


def aeus(ranking: Ranking, candidates: jax.Array, C=100.0,
         config: ranksvm.SolverConfig = ranksvm.SolverConfig()) -> AEUSValue:
    """AEUS (Eq. (ct)) of candidates against a ranking with at least one vector.

    Args:
      ranking: the archive's :class:`~april_jax.archive.Ranking` (``count ≥ 1``).
      candidates: (..., K, D') behaviour vectors, K trajectories per candidate,
        ``D' ≥ ranking.dim`` (archived vectors are zero-padded: they are 0 on
        the candidates' private cluster dimensions).
      C: RankSVM soft-margin weight.
    Returns:
      :class:`AEUSValue`; ``value`` has the candidates' leading shape.

    The 2K problems per candidate warm-start from the archive's own dual
    solution and share its Gram matrix (:func:`ranksvm.solve_pair`).
    """
    dim = candidates.shape[-1]
    rows = ranking.rows(dim)
    u_best = ranking.best_vector(dim)
    flat = candidates.reshape(-1, dim)
    pair = jax.vmap(
        lambda d: ranksvm.solve_pair(rows, ranking.mask, ranking.alpha, d, C, config=config)
    )(flat - u_best[None, :])
    plus = jnp.sum(pair.plus.w * flat, axis=-1) / pair.plus.objective
    minus = (pair.minus.w @ u_best) / pair.minus.objective
    per = (plus + minus).reshape(candidates.shape[:-1])
    ok = (pair.plus.converged & pair.minus.converged).reshape(candidates.shape[:-1])
    return AEUSValue(value=jnp.mean(per, axis=-1), per_trajectory=per,
                     converged=jnp.all(ok, axis=-1))


def utility(ranking: Ranking, candidates: jax.Array) -> jax.Array:
    """The greedy criterion ``J_t(u) = ⟨w_t, u⟩`` (PPL), mean over the last-but-one axis.

    ``w_t = rowsᵀ α`` is the archive's own RankSVM solution. Args as :func:`aeus`.
    """
    dim = candidates.shape[-1]
    w = ranking.alpha @ ranking.rows(dim)
    return jnp.mean(candidates @ w, axis=-1)
