"""Active-ranking criteria: AEUS (the paper's Eq. (ct)) and the greedy utility.

For a candidate behaviour ``u`` and the best demonstration ``u_best``, with
``w+`` solving RankSVM (P) on the archive plus ``u ≻ u_best`` and ``w−`` on the
archive plus ``u_best ≻ u`` (docs/design.md §3)::

    AEUS(θ) = mean over the K trajectories u of θ of
              ⟨w+, u⟩ / F(w+)  +  ⟨w−, u_best⟩ / F(w−)          # Eq. (ct)

``F`` is the minimal primal value (the paper's "maximized" is a slip). With no
constraint in the archive the two problems have one row each, ``d = u − u_best``
and ``−d``; for ``‖d‖² ≥ 1/C`` their solutions are ``±d/‖d‖²`` with
``F = 1/(2‖d‖²)``, so ``AEUS = 2‖u − u_best‖²``: the first query is the
behaviour most unlike ``u_0`` (docs/design.md §1).

Maximise both criteria (APRIL maximises). The eEUS, Random and Max-Coord
baselines of the artificial study live in :mod:`april_jax.ranking.version_space`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from april_jax._checks import check_bool, check_choice, check_int, check_real
from april_jax.ranking import ranksvm
from april_jax.ranking.archive import Ranking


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
         config: ranksvm.SolverConfig = ranksvm.SolverConfig(),
         chunk: int = 44, method: str = "chunked", dedup: bool = True,
         warm: str = "archive") -> AEUSValue:
    """AEUS (Eq. (ct)) of candidates against a ranking with at least one vector.

    Args:
      ranking: the archive's :class:`~april_jax.ranking.archive.Ranking` (``count ≥ 1``).
      candidates: (..., K, D') behaviour vectors, K trajectories per candidate,
        ``D' ≥ ranking.dim`` (archived vectors are zero-padded: they are 0 on
        the candidates' private cluster dimensions).
      C: RankSVM soft-margin weight.
      chunk: trajectories solved together (static). The problems of a chunk
        run in one vmapped loop until its slowest member converges, and the
        chunks run one after the other: small chunks waste fewer steps and
        keep their Gram matrices in cache (44: four candidates of K = 11).
      method: ``"chunked"`` (static chunks, above) or ``"queue"``: the work
        queue of :func:`ranksvm.solve_pairs`, which refills a slot as soon as
        its problem converges. The queue gains most when many problems are
        trivial (a new constraint the archive's ``w`` already meets with
        margin ≥ 1 converges at once), as on the Fig. 1 pool;
        benchmarks/speed/throughput_aeus.py times both. Same values up to the
        tolerance.
      dedup: with ``method="queue"``, solve each distinct behaviour vector
        once (static). Identical trajectories are common — on cancer, two
        trajectories of a policy that die in the same month, or survive,
        have the same vector; on mountain car, offspring that move the same
        way — and equal vectors have equal brackets, so the result is the
        same, computed from fewer problems (benchmarks/speed/throughput_loop.py
        times the loop's generation with and without).
      warm: the pair problems' warm start (static, :data:`ranksvm.WARM_STARTS`):
        ``"archive"`` (FISTA from the archive's solution) or ``"path"`` (the
        active-set path from it, then FISTA only where the path's point fails
        the gap test; benchmarks/speed/throughput_aeus.py times both). Same
        values up to the tolerance.
    Returns:
      :class:`AEUSValue`; ``value`` has the candidates' leading shape.

    The 2K problems per candidate warm-start from the archive's own dual
    solution and share its Gram matrix (:func:`ranksvm.solve_pair`).
    """
    check_int("chunk", chunk, 1, "aeus")
    check_choice("method", method, ("chunked", "queue"), "aeus")
    check_bool("dedup", dedup, "aeus")
    check_choice("warm", warm, ranksvm.WARM_STARTS, "aeus")
    if not hasattr(C, "shape"):  # an array C (traced, swept) is the caller's to check
        check_real("C", C, "aeus", low=0.0, high=float("inf"), low_open=True, high_open=True)
    dim = candidates.shape[-1]
    rows = ranking.rows(dim)
    u_best = ranking.best_vector(dim)
    flat = candidates.reshape(-1, dim)
    if method == "queue":
        if dedup:
            group, distinct, count = _distinct_rows(flat)
        else:
            group, distinct, count = None, flat, flat.shape[0]
        pair = ranksvm.solve_pairs(rows, ranking.mask, ranking.alpha,
                                   distinct - u_best[None, :], C, config=config, count=count, warm=warm)
        per = jnp.sum(pair.plus.w * distinct, axis=-1) / pair.plus.objective \
            + (pair.minus.w @ u_best) / pair.minus.objective
        ok = pair.plus.converged & pair.minus.converged
        if group is not None:
            per, ok = per[group], ok[group]
        per = per.reshape(candidates.shape[:-1])
        ok = ok.reshape(candidates.shape[:-1])
        return AEUSValue(value=jnp.mean(per, axis=-1), per_trajectory=per,
                         converged=jnp.all(ok, axis=-1))
    n = flat.shape[0]
    chunk = min(chunk, n)
    n_chunks = -(-n // chunk)
    padded = jnp.pad(flat, ((0, n_chunks * chunk - n), (0, 0)))

    def bracket(u):
        pair = ranksvm.solve_pair(rows, ranking.mask, ranking.alpha, u - u_best, C,
                                  config=config, warm=warm)
        value = (pair.plus.w @ u) / pair.plus.objective \
            + (pair.minus.w @ u_best) / pair.minus.objective
        return value, pair.plus.converged & pair.minus.converged

    per, ok = jax.lax.map(jax.vmap(bracket), padded.reshape(n_chunks, chunk, dim))
    per = per.reshape(-1)[:n].reshape(candidates.shape[:-1])
    ok = ok.reshape(-1)[:n].reshape(candidates.shape[:-1])
    return AEUSValue(value=jnp.mean(per, axis=-1), per_trajectory=per,
                     converged=jnp.all(ok, axis=-1))


def _distinct_rows(x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Group equal rows: ``(group (N,), distinct (N, D), count)``.

    ``distinct[:count]`` are rows of ``x`` (the rest zero) and
    ``x[i] == distinct[group[i]]`` exactly, for every i. Rows are sorted by a
    fixed projection and equal neighbours merged; two different rows with
    the same projection merely stay separate (never merged), so the grouping
    is exact whatever the collisions.
    """
    n, d = x.shape
    probe = jnp.cos(1.0 + 0.7548776662 * jnp.arange(d, dtype=x.dtype))  # fixed, irrational steps
    order = jnp.argsort(x @ probe, stable=True)
    s = x[order]
    new = jnp.concatenate([jnp.ones((1,), bool), jnp.any(s[1:] != s[:-1], axis=1)])
    gid = jnp.cumsum(new.astype(jnp.int32)) - 1
    group = jnp.zeros(n, jnp.int32).at[order].set(gid)
    distinct = jnp.zeros_like(x).at[jnp.where(new, gid, n)].set(s, mode="drop")
    return group, distinct, gid[-1] + 1


def utility(ranking: Ranking, candidates: jax.Array) -> jax.Array:
    """The greedy criterion ``J_t(u) = ⟨w_t, u⟩`` (PPL), mean over the last-but-one axis.

    ``w_t = rowsᵀ α`` is the archive's own RankSVM solution. Args as :func:`aeus`.
    """
    dim = candidates.shape[-1]
    w = ranking.alpha @ ranking.rows(dim)
    return jnp.mean(candidates @ w, axis=-1)




# The Bayesian family (issue 21) is reachable here too, beside AEUS and the utility.
from april_jax.ranking.bayes import eubo, thompson  # noqa: E402, F401  (re-exported)
